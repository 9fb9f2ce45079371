"""Kernel call sites without numba's type dispatch (direct), for the per-step kernels.

numba's dispatcher types every argument of every call (4-8 us a call with tuples of arrays, the
QP assembly's and the safety filter's); a kernel compiled to one signature (the kernels' rule:
float64 C-contiguous arrays, floats, ints, bools) can be called through that signature's entry
point instead (about 1.5 us). Imports nothing of smfbench: every kernel module may use it.
"""

from __future__ import annotations

import os
from collections.abc import Callable
from types import ModuleType
from typing import Any

# whether direct() call sites skip numba's type dispatch (SMFBENCH_DIRECT=0: every call through
# the dispatcher, which compiles a new signature for arguments of another type; test_warm_up.py)
DIRECT = os.environ.get("SMFBENCH_DIRECT", "1") != "0"


def direct(module: ModuleType, name: str) -> Callable[..., Any]:
    """A call site of the kernel module.name that, once the kernel is compiled to its one
    signature, calls its compiled code through the entry point of that signature: no type
    dispatch (about 1.5 us a call instead of 4-8 with tuples of arrays). For call sites whose
    arguments are always of the kernel's one signature (float64 C-contiguous arrays, floats,
    ints, bools: the kernels' rule): an argument of another type would be misread there, not
    compiled anew, so the tests run episodes with DIRECT off too and compare (test_kernels.py).
    module.name is looked up at every call: a replaced kernel (a test's numpy reference, a
    benchmark's timer) is called as it is."""
    kernel = getattr(module, name)
    entry = None

    def call(*args):
        nonlocal entry
        f = getattr(module, name)
        if f is not kernel or not DIRECT:
            return f(*args)
        if entry is not None:
            return entry(*args)
        out = kernel(*args)
        if len(kernel.signatures) == 1:
            entry = kernel.overloads[kernel.signatures[0]].entry_point
        return out

    call.__name__ = call.__qualname__ = name
    call.__doc__ = f"{module.__name__}.{name} through dispatch.direct"
    return call
