"""The transfer calls' prebuilt arguments (master/instance.py, ``InstanceAdapter._arguments``) pass
what the ctypes instances they replace pass (issue 29): the same component, value-reference
array, count and value pointer reach the FMI function, call after call."""
from __future__ import annotations

import ctypes

import numpy as np

from wmr_cosim.master.instance import InstanceAdapter, _address

SIGNATURE = (ctypes.c_int, ctypes.c_void_p, ctypes.POINTER(ctypes.c_uint), ctypes.c_size_t,
             ctypes.POINTER(ctypes.c_double))


def fmi_like(seen: list):
    """A C function (a ctypes callback) with fmi2GetReal's signature that records its arguments
    and reads the value references and writes the values, as an FMU does."""
    def get_real(comp, vrs, n, values):
        seen.append((comp, [vrs[i] for i in range(n)]))
        for i in range(n):
            values[i] = 10.0 * vrs[i]
        return 0
    return ctypes.CFUNCTYPE(*SIGNATURE)(get_real)


def adapter(comp: int):
    a = InstanceAdapter.__new__(InstanceAdapter)
    a.comp, a.keep = comp, []
    return a


def test_prebuilt_arguments_equal_the_ctypes_instances():
    seen: list = []
    callback = fmi_like(seen)
    address = ctypes.cast(callback, ctypes.c_void_p).value
    untyped = ctypes.CDLL(None)._FuncPtr(address)          # as raw_untyped's: no argtypes
    typed = ctypes.CFUNCTYPE(*SIGNATURE)(address)         # as raw's fallback: argtypes
    assert untyped.argtypes is None
    values = np.zeros(8)
    for fn, offset in ((untyped, 2), (typed, 5)):
        a = adapter(0x7f00_1234_5678)
        vrs = (ctypes.c_uint * 3)(7, 300, 2**31 + 5)
        args = a._arguments(fn, vrs, _address(values, offset), ctypes.c_double)
        del vrs   # the adapter keeps what the prebuilt arguments point to
        for _ in range(3):
            assert fn(*args) == 0
        assert list(values[offset:offset + 3]) == [70.0, 3000.0, 10.0 * (2**31 + 5)]
    assert seen == [(0x7f00_1234_5678, [7, 300, 2**31 + 5])] * 6
    assert type(adapter(1)._arguments(untyped, (ctypes.c_uint * 1)(1), 0, ctypes.c_double)[0]).__name__ == "CArgObject"
