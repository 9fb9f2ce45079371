"""smfbench.array_boxing: arrays returned by numba kernels, boxed without unpickling their type.

The boxer changes where the C call gets np.ndarray from, nothing else: the arrays a kernel
returns must be the ones numba's own box_array returns (checked against a process without it),
the reference counts must not drift, and the kernels must not go through numba's unpickler.
"""

from __future__ import annotations

import json
import subprocess
import sys
import textwrap

import numpy as np
from numba import njit

from smfbench import array_boxing

_KERNELS = """
import numpy as np
from numba import njit

@njit(cache=False)
def shapes(a):
    return a.copy(), a.reshape(2, 3) * 2.0, (a > 2.0), a.astype(np.int64), a[::2], a.copy()[1:]

@njit(cache=False)
def same(a):
    return a

@njit(cache=False)
def empty():
    return np.empty((0, 4))
"""


def _results(install: bool) -> str:
    """The kernels' results, as JSON, from a fresh process with or without the boxer, and how
    often numba's unpickler ran in 1,000 calls (counted from before numba first looks it up)."""
    code = (
        textwrap.dedent(
            """
            from numba.core import serialize
            calls = []
            real = serialize._numba_unpickle
            def counting(*args):
                calls.append(1)
                return real(*args)
            serialize._numba_unpickle = counting
            """
        )
        + ("from smfbench import array_boxing\nassert array_boxing.install()\n" if install else "")
        + textwrap.dedent(_KERNELS)
        + textwrap.dedent(
            """
            import json
            a = np.arange(6.0)
            out = [*shapes(a), empty()]
            is_itself = same(a) is a
            del calls[:]
            for _ in range(1000):
                shapes(a)
            print(json.dumps([[type(o).__name__, str(o.dtype), o.shape, o.flags.writeable,
                               o.flags.c_contiguous, o.tolist()] for o in out]
                             + [is_itself]))
            print(len(calls))
            """
        )
    )
    done = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True)
    assert done.returncode == 0, done.stderr
    return done.stdout


def test_returned_arrays_are_numbas_own_without_unpickling():
    """Values, dtypes, shapes, layout flags, and an argument returned as itself: the same with
    the boxer as with numba's box_array (a second process that never installs it); numba's
    unpickler runs for each array returned without the boxer (6,000 times), never with it."""
    (with_boxer, calls), (without, calls_before) = (
        _results(True).splitlines(),
        _results(False).splitlines(),
    )
    assert with_boxer == without
    assert json.loads(with_boxer)[-1] is True  # the argument itself, not a copy
    assert (int(calls), int(calls_before)) == (0, 6000)


def test_no_reference_drift():
    """300,000 calls returning three arrays each: np.ndarray's and the dtype's reference counts
    as before (a reference too many or too few per call would show by the thousands)."""
    assert array_boxing.install()

    @njit(cache=False)
    def three(a):
        return a.copy(), a.copy(), a.copy()

    a = np.arange(5.0)
    three(a)  # compiled now, with the boxer registered
    before = sys.getrefcount(np.ndarray), sys.getrefcount(a.dtype)
    for _ in range(300_000):
        x, y, z = three(a)
    np.testing.assert_array_equal(z, a)
    del x, y, z
    assert (sys.getrefcount(np.ndarray), sys.getrefcount(a.dtype)) == before
