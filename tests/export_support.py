"""Shared helpers of the export tests: compiling C once and calling it through ctypes."""

from __future__ import annotations

import ctypes
from pathlib import Path

import numpy as np

from ehservo.export.build import compile_shared
from ehservo.export.csource import layout_header, template

HERE = Path(__file__).parent
_D = ctypes.POINTER(ctypes.c_double)


def ptr(a: np.ndarray):
    """A ``double *`` to a contiguous float64 array."""
    assert a.dtype == np.float64 and a.flags.c_contiguous
    return a.ctypes.data_as(_D)


def build_probe(folder: Path) -> ctypes.CDLL:
    """The package's kernel templates plus tests/c/ehs_probe.c as one shared library."""
    for name in ("ehs_kernels.h", "ehs_plant.h"):
        (folder / name).write_text(template(name), encoding="utf-8")
    (folder / "ehs_layout.h").write_text(layout_header(), encoding="utf-8")
    lib = ctypes.CDLL(str(compile_shared([HERE / "c" / "ehs_probe.c"], folder / "libprobe.so", include=[folder])))
    for name in ("probe_quantize", "probe_switch", "probe_pid", "probe_smc", "probe_dsvsc"):
        getattr(lib, name).restype = ctypes.c_double
    lib.probe_quantize.argtypes = [ctypes.c_double] * 3
    lib.probe_switch.argtypes = [ctypes.c_double, ctypes.c_int, ctypes.c_double]
    for name in ("probe_pid", "probe_smc", "probe_dsvsc"):
        getattr(lib, name).argtypes = [_D, _D, _D, _D, ctypes.c_double, _D]
    lib.probe_observer.argtypes = [_D, _D, ctypes.c_double, ctypes.c_double, ctypes.c_double, _D]
    lib.probe_fd.argtypes = [_D, _D, ctypes.c_double, ctypes.c_double, _D]
    lib.probe_levant.argtypes = [_D, _D, ctypes.c_double, ctypes.c_double, _D]
    lib.probe_bench_derivs.argtypes = [_D, _D, ctypes.c_double, ctypes.c_double, _D]
    lib.probe_bench_step.argtypes = [_D, _D, ctypes.c_double, ctypes.c_double, ctypes.c_double, ctypes.c_int]
    lib.probe_linear_step.argtypes = [_D, _D, ctypes.c_double]
    return lib


def same_bits(a, b) -> bool:
    """Bitwise equality of two float64 arrays (NaN equal to NaN)."""
    a = np.ascontiguousarray(a, dtype=np.float64)
    b = np.ascontiguousarray(b, dtype=np.float64)
    if a.shape != b.shape:
        return False
    return bool(np.all((a.view(np.int64) == b.view(np.int64)) | (np.isnan(a) & np.isnan(b))))
