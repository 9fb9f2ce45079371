"""The floating-point arithmetic every smfbench process computes with: portable by default.

numpy picks its float64 transcendental loops (tan, arctan2, power, exp, ...) and OpenBLAS its
kernels by the processor: on AVX-512 numpy takes SVML's, which differ from libm's by an ulp, and
a closed loop amplifies an ulp into another trajectory. So a study made on one processor kind
reproduced bit for bit only on that kind. A *portable* process cuts both down to x86-64-v3 (AVX2,
FMA3) whatever the processor has: numpy's dispatch to X86_V3 (NPY_ENABLE_CPU_FEATURES) and
OpenBLAS's kernels to Haswell's (OPENBLAS_CORETYPE), both read once, when numpy loads. Every
x86-64 processor from Haswell on then computes the same bits, and numpy's float64 functions are
libm's, as compiled code calls them.

`choose()` runs first thing on importing smfbench: it sets that environment when numpy has not
been loaded yet, the processor runs x86-64-v3 code (Linux: /proc/cpuinfo) and nothing chose
otherwise (SMFBENCH_ARITHMETIC=native keeps the processor's own dispatch; an explicit
NPY_ENABLE_CPU_FEATURES or OPENBLAS_CORETYPE is left as it is). Child processes (joblib's
workers, the check's re-runs) inherit it. Whatever was chosen, store.results.cpu() records the
kind a run computed as. This module must not import numpy.
"""

from __future__ import annotations

import os
import platform
import sys

PORTABLE_ENV = {"NPY_ENABLE_CPU_FEATURES": "X86_V2 X86_V3", "OPENBLAS_CORETYPE": "Haswell"}
CHOICE_VAR = "SMFBENCH_ARITHMETIC"  # "portable" (the default) or "native"
# the cpuinfo flags of the x86-64-v3 level (AVX, AVX2, BMI1, BMI2, F16C, FMA, LZCNT, MOVBE, XSAVE)
X86_V3_FLAGS = frozenset({"avx", "avx2", "bmi1", "bmi2", "f16c", "fma", "abm", "movbe", "xsave"})


def cpu_flags(path: str = "/proc/cpuinfo") -> frozenset[str]:
    """The processor's feature flags as Linux lists them (empty where it cannot be read)."""
    try:
        with open(path, encoding="ascii", errors="replace") as fh:
            for line in fh:
                if line.startswith("flags"):
                    return frozenset(line.partition(":")[2].split())
    except OSError:
        pass
    return frozenset()


def can_be_portable(flags: frozenset[str] | None = None) -> bool:
    """Whether this machine runs the portable arithmetic: x86-64 with every x86-64-v3 flag."""
    if platform.machine().lower() not in ("x86_64", "amd64"):
        return False
    return (cpu_flags() if flags is None else flags) >= X86_V3_FLAGS


def choose(environ: dict | None = None) -> str:
    """Set the portable environment if it can still take effect; what this process computes
    with: "portable", "native" (asked for, or not an x86-64-v3 machine), "late" (numpy was
    loaded before smfbench) or "custom" (a dispatch or core type set from outside)."""
    env = os.environ if environ is None else environ
    if env.get(CHOICE_VAR, "portable") == "native":
        return "native"
    if all(env.get(k) == v for k, v in PORTABLE_ENV.items()):
        return "portable"  # inherited (a worker, a child): numpy loads with it
    if any(k in env for k in PORTABLE_ENV):
        return "custom"
    if not can_be_portable():
        return "native"
    if "numpy" in sys.modules:
        return "late"
    env.update(PORTABLE_ENV)
    return "portable"


def native_env() -> dict[str, str | None]:
    """The environment changes for a child that computes with the processor's own dispatch
    (None: unset the variable)."""
    return {CHOICE_VAR: "native", **{k: None for k in PORTABLE_ENV}}
