"""The circuit kernels (`kernels.py`), loaded by `kernel_loader` so that numba's disk cache holds across runs,
processes and FMU instances (a per-user copy named by the content digest; see `kernel_loader`).

The float64 variants that the model calls (`float64_signatures`) are compiled or loaded from the cache on
import; the time this took is `LOAD_SECONDS` (wall) and `LOAD_CPU_SECONDS` (CPU), apart from any run time.
"""
from pathlib import Path

from fmu_common import kernel_loader

SOURCE = Path(__file__).resolve().parent / 'kernels.py'


def float64_signatures():
    """The argument types of the entry points as `tape.Jets` and `StageSolver` pass them: C-contiguous
    float64 arrays and ints (numba types, not strings: numba files a kernel compiled for a string
    signature under another cache key than the same kernel compiled for a call).  Every hydraulic run
    calls all three, so they are compiled on import, shared by processes that start together."""
    from numba import types as t
    i, V, M, T = t.int64, t.float64[::1], t.float64[:, ::1], t.float64[:, :, ::1]
    return {
        'evaluate': [(M, M, V, M, T)],
        'implicit_tangents': [(M, T, i)],
        'newton_on_expansion': [(M, V, M, V, M, T, i, V, t.float64, t.float64, i, t.float64)],
    }


_loaded = kernel_loader.load(SOURCE, 'hydraulics_kernels', float64_signatures)
kernels = _loaded.module
LOAD_SECONDS = _loaded.seconds
LOAD_CPU_SECONDS = _loaded.cpu_seconds
