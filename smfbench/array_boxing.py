"""Returning an array from a numba kernel without unpickling its type at every call.

numba boxes each array a compiled function returns through NRT_adapt_ndarray_to_python_acqref,
and its box_array hands that C function the array's Python type (np.ndarray) by unpickling it
at run time: numba's helper builds two bytes objects and calls serialize._numba_unpickle, a
memoised Python function, for every array returned (about 0.6 of the 0.9 us an array costs).
install() registers a boxer that passes the type the way box_array already passes the dtype: a
constant of the function's environment, read by a list lookup. The C call, its other arguments
and the references are box_array's own; only where the type pointer comes from changes, so the
arrays returned are the same objects with the same values (tests/test_array_boxing.py).

Kernel modules import this before their first compile (a kernel's wrapper is generated, and
cached, with the boxer registered then); smfbench/compiled.py counts this file among the
kernel sources, so that cached wrappers compiled without it are dropped. On a numba whose
internals differ (no boxer registry, no such C function), install() leaves numba as it is.
"""

from __future__ import annotations

import inspect

_C_CALL = "NRT_adapt_ndarray_to_python_acqref"
_INSTALLED = False


def _box_array(typ, val, c):
    """numba.core.boxing.box_array with the Python type read from the environment's constants."""
    from llvmlite import ir
    from numba.core import boxing, cgutils, types
    from numba.np import numpy_support

    if not c.context.enable_nrt:
        return boxing.box_array(typ, val, c)
    env = c.env_manager
    dtype_ptr = env.read_const(env.add_const(numpy_support.as_dtype(typ.dtype)))
    type_ptr = env.read_const(env.add_const(typ.box_type))
    api = c.pyapi
    int32 = ir.IntType(32)
    fnty = ir.FunctionType(api.pyobj, [api.voidptr, api.pyobj, int32, int32, api.pyobj])
    fn = api._get_function(fnty, name=_C_CALL)
    fn.args[0].add_attribute("captures(none)")
    ndim = c.context.get_constant(types.int32, typ.ndim)
    writable = c.context.get_constant(types.int32, int(typ.mutable))
    ary_ptr = cgutils.alloca_once_value(c.builder, val)
    args = [c.builder.bitcast(ary_ptr, api.voidptr), type_ptr, ndim, writable, dtype_ptr]
    boxed = c.builder.call(fn, args)
    c.context.nrt.decref(c.builder, typ, val)  # steals the NRT reference, as box_array does
    return boxed


def install() -> bool:
    """Register the boxer for numba's Array type (once); whether it is in place."""
    global _INSTALLED
    if _INSTALLED:
        return True
    try:
        from numba.core import boxing, types
        from numba.core.pythonapi import PythonAPI, _boxers
    except ImportError:
        return False
    known = getattr(_boxers, "functions", None)
    if not isinstance(known, dict) or known.get(types.Array) is not boxing.box_array:
        return False  # another numba, or another boxer already: leave it
    try:  # box_array's C call, which _box_array makes too
        if _C_CALL not in inspect.getsource(PythonAPI.nrt_adapt_ndarray_to_python):
            return False
    except (AttributeError, OSError, TypeError):
        return False
    known[types.Array] = _box_array
    _INSTALLED = True
    return True


install()
