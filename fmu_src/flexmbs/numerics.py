"""Small numerical helpers shared by the assembly code."""
import os

import numpy as np

_BLAS_LIMITED = False


def limit_blas_threads():
    """Run BLAS/LAPACK single-threaded (process-wide, once), unless FLEXMBS_BLAS_THREADS says otherwise.

    The engine factorises matrices of a few hundred unknowns many times per second;
    multi-threaded OpenBLAS gains nothing there and, on a loaded 2-core machine, a
    215 × 215 LU was measured at 0.3 s instead of 0.5 ms.
    """
    global _BLAS_LIMITED
    if _BLAS_LIMITED:
        return
    _BLAS_LIMITED = True
    from threadpoolctl import threadpool_limits
    threadpool_limits(limits=int(os.environ.get('FLEXMBS_BLAS_THREADS', '1')), user_api='blas')


def sum_by(index, w, size):
    """out[i] = Σ w[index == i] for i < size (np.bincount, complex-safe for complex-step checks)."""
    if np.iscomplexobj(w):
        return np.bincount(index, w.real, size) + 1j * np.bincount(index, w.imag, size)
    return np.bincount(index, w, size)

