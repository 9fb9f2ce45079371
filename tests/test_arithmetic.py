"""The portable arithmetic (smfbench/arithmetic.py): when it is chosen, and that a portable
process computes numpy's float64 functions as libm does, whatever the processor has."""

from __future__ import annotations

import json
import subprocess
import sys

import pytest

from smfbench import arithmetic
from smfbench.arithmetic import CHOICE_VAR, PORTABLE_ENV

V3_FLAGS = set(arithmetic.X86_V3_FLAGS)


def _fresh(code: str, **env: str | None) -> dict:
    """Run code in a fresh interpreter with env changed (None: unset); its JSON output."""
    import os

    child = {k: v for k, v in {**os.environ, **env}.items() if v is not None}
    out = subprocess.run(
        [sys.executable, "-c", code], env=child, capture_output=True, text=True, timeout=120
    )
    assert out.returncode == 0, out.stderr
    return json.loads(out.stdout.strip().splitlines()[-1])


PROBE = """
import json, math, sys
{first}
import numpy as np
import smfbench
from smfbench.store.results import cpu
x = np.random.default_rng(7).normal(0.0, 2.0, 100000)
libm = np.array([math.tan(v) for v in x]), np.array([math.atan2(v, 1.5) for v in x])
ours = np.tan(x), np.arctan2(x, 1.5)
unequal = sum(int(np.count_nonzero(a != b)) for a, b in zip(ours, libm))
print(json.dumps({{"choice": smfbench.ARITHMETIC, "cpu": cpu(), "unequal_to_libm": unequal}}))
"""

NO_ENV = {k: None for k in (*PORTABLE_ENV, CHOICE_VAR)}
portable_machine = pytest.mark.skipif(
    not arithmetic.can_be_portable(), reason="not an x86-64-v3 machine: nothing to choose"
)


def test_the_choice_follows_what_was_asked_and_what_can_still_take_effect(monkeypatch):
    """A fake environment: native when asked; portable when inherited; a dispatch set from
    outside left alone; too late once numpy is loaded (it is, in this process)."""
    monkeypatch.setattr(arithmetic, "can_be_portable", lambda flags=None: True)
    env = {CHOICE_VAR: "native"}
    assert arithmetic.choose(env) == "native" and env == {CHOICE_VAR: "native"}
    env = dict(PORTABLE_ENV)
    assert arithmetic.choose(env) == "portable" and env == PORTABLE_ENV
    env = {"NPY_ENABLE_CPU_FEATURES": "X86_V2"}
    assert arithmetic.choose(env) == "custom" and env == {"NPY_ENABLE_CPU_FEATURES": "X86_V2"}
    assert "numpy" in sys.modules
    env = {}
    assert arithmetic.choose(env) == "late" and env == {}
    monkeypatch.setattr(arithmetic, "can_be_portable", lambda flags=None: False)
    assert arithmetic.choose({}) == "native"


def test_only_an_x86_64_v3_processor_is_portable(monkeypatch, tmp_path):
    """Every x86-64-v3 flag is needed (numpy refuses a dispatch the processor lacks); another
    machine type never is; the flags are read as Linux lists them."""
    monkeypatch.setattr(arithmetic.platform, "machine", lambda: "x86_64")
    assert arithmetic.can_be_portable(frozenset(V3_FLAGS | {"sse2", "avx512f"}))
    for missing in sorted(V3_FLAGS):
        assert not arithmetic.can_be_portable(frozenset(V3_FLAGS - {missing}))
    monkeypatch.setattr(arithmetic.platform, "machine", lambda: "aarch64")
    assert not arithmetic.can_be_portable(frozenset(V3_FLAGS))
    info = tmp_path / "cpuinfo"
    info.write_text("processor\t: 0\nflags\t\t: fpu sse2 avx avx2\nbogomips\t: 1\n")
    assert arithmetic.cpu_flags(str(info)) == {"fpu", "sse2", "avx", "avx2"}
    assert arithmetic.cpu_flags(str(tmp_path / "absent")) == frozenset()


@portable_machine
def test_a_fresh_process_computes_as_libm_and_records_the_avx2_kind():
    """Importing smfbench first: numpy's tan and arctan2 equal libm's on 100,000 values each,
    and the run records the AVX2 kind it computes as (so an AVX2 machine re-runs it natively)."""
    out = _fresh(PROBE.format(first="import smfbench"), **NO_ENV)
    assert out["choice"] == "portable" and out["unequal_to_libm"] == 0
    assert out["cpu"]["numpy_simd"] == ["AVX2", "FMA3"]


@portable_machine
def test_native_is_the_processors_own_dispatch_and_is_recorded_as_such():
    """SMFBENCH_ARITHMETIC=native, or numpy loaded before smfbench: the processor's own
    dispatch, recorded as it is (on AVX-512: SVML's tan and arctan2, unequal to libm's)."""
    native = _fresh(PROBE.format(first=""), **{**NO_ENV, CHOICE_VAR: "native"})
    late = _fresh(PROBE.format(first="import numpy"), **NO_ENV)
    assert native["choice"] == "native" and late["choice"] == "late"
    assert native["cpu"] == late["cpu"]
    if "AVX512_SKX" in native["cpu"]["numpy_simd"]:
        assert native["unequal_to_libm"] > 0
    else:
        assert native["cpu"]["numpy_simd"] == ["AVX2", "FMA3"]
