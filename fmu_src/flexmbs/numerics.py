"""Small numerical helpers shared by the assembly code."""
import os

import numpy as np

from .compiled import kernel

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


@kernel
def csr_times(data, indices, indptr, x):
    """M x for M in CSR form (data, indices, indptr)."""
    y = np.zeros(len(indptr) - 1, dtype=x.dtype)
    for i in range(len(y)):
        acc = y[i]
        for k in range(indptr[i], indptr[i + 1]):
            acc += data[k] * x[indices[k]]
        y[i] = acc
    return y


@kernel
def mat_vec(M, x):
    """M x for a dense M, in the dtype of x."""
    y = np.zeros(M.shape[0], dtype=x.dtype)
    for i in range(M.shape[0]):
        acc = y[i]
        for j in range(M.shape[1]):
            acc += M[i, j] * x[j]
        y[i] = acc
    return y


@kernel
def mat_mat(A, B):
    """A B for small dense matrices of one dtype (explicit loops: numba's BLAS call costs more)."""
    C = np.zeros((A.shape[0], B.shape[1]), dtype=A.dtype)
    for i in range(A.shape[0]):
        for k in range(A.shape[1]):
            a = A[i, k]
            for j in range(B.shape[1]):
                C[i, j] += a * B[k, j]
    return C


@kernel
def mat_t_vec(M, x):
    """Mᵀ x for a dense M, in the dtype of x."""
    y = np.zeros(M.shape[1], dtype=x.dtype)
    for j in range(M.shape[0]):
        for i in range(M.shape[1]):
            y[i] += M[j, i] * x[j]
    return y


@kernel
def cross(a, b):
    """a × b for 3-vectors (np.cross is slow on small arrays)."""
    c = np.empty(3, dtype=(a[:1] * b[:1]).dtype)
    c[0], c[1], c[2] = a[1] * b[2] - a[2] * b[1], a[2] * b[0] - a[0] * b[2], a[0] * b[1] - a[1] * b[0]
    return c
