"""The compiled kernels (`kernels.py`), imported through `kernel_loader` so that numba's disk cache
holds across runs, processes and FMU instances.

`kernel_loader.load` copies `kernels.py` once, named by its content digest, to
`<base>/flexmbs_kernels-<digest>/flexmbs_kernels.py` and imports it from there (base:
`FLEXMBS_CACHE_DIR`, else `$XDG_CACHE_HOME/flexdesign`, else `~/.cache/flexdesign`; see
`kernel_loader` for why).  The float64 variants of the kernels the engine calls
(`float64_signatures`) are compiled or loaded from the cache on import, one file lock per
kernel, so that processes starting together on an empty cache share the compile; the time
this took is `LOAD_SECONDS` (wall; `LOAD_CPU_SECONDS` CPU: compile time is reported apart
from run time).  Other argument types (complex128 in the complex-step checks) compile on
first use and are cached as well.
"""
from pathlib import Path

import kernel_loader

SOURCE = Path(__file__).resolve().parent / 'kernels.py'


def float64_signatures():
    """The float64 argument types of the kernels the engine calls from Python: state, packed bodies, state
    slices, dense invariants, marker jets and the tables of `System` C-contiguous (`bodies.BodySet`, `Body.motion`,
    `Invariants.kernel_arrays`, `ConstraintSet`, `forces.ForceTables`), CSR, table and marker indices int64, the
    iteration matrix's LU as LAPACK getrf gives it (Fortran order, int32 pivots).
    (numba types, not strings: numba files a kernel compiled for a string signature under another
    cache key than the same kernel compiled as a callee.)"""
    from numba import types as t
    V, M, T, I, I2 = t.float64[::1], t.float64[:, ::1], t.float64[:, :, ::1], t.int64[::1], t.int64[:, ::1]
    B = t.boolean[:, ::1]
    MF, I32 = t.float64[::1, :], t.int32[::1]          # LAPACK getrf's LU (Fortran order) and pivots
    csr = (V, I, I)
    #: the tables of `system_residual` between the state (q, q̇, q̈, λ) and F (`System.residual_tables`)
    residual_tables = (V, I, I2, I2, I2, I2, V, M, T, B, I2, I, I, I, V, V, V, M, I2, I, t.float64, t.float64,
                       I, M, I2, I2, M, I2, M)
    return {                 # the most expensive first (bodies_jacobian: about half of the compile)
        'bodies_jacobian': [(V, V, V, V, I, I2, V, V, V, V)],
        'body_terms': [(V,) * 8 + (t.float64, V, M, M, T) + csr * 3 + (M, M, t.float64, t.float64)],
        'bodies_residual': [(V, V, V, V, I, I2, V)],
        'marker_jets': [(V, V, V, I2, I2, I2, V, M, T, B)],
        'gbar_transpose_jacobian': [(V,)],
        'levi_civita': [()],
        'marker_hessian': [(V, V, M, t.boolean[::1], V)],
        'joint_phi': [(M, M, M, I, I, I, V, V, V, M)],
        'constraint_terms': [(M, M, M, T, T, T, M, M, T, B, I, I, I, V, V, V, M, M, M, M, V, t.float64, t.float64,
                              t.boolean)],
        'actuator_kinematics': [(M, M, T, T, t.int64, t.int64)],
        'actuator_length_hessian': [(M, T, M, M, T, B, t.int64, t.int64)],
        'system_residual': [(V, V, V, V) + residual_tables + (V,)],
        'modified_newton': [(V, V, t.float64, t.float64, V, MF, I32, V, t.int64, t.int64, t.float64, t.boolean,
                             t.float64) + residual_tables],
        'newton_verdict': [(V, t.int64, t.boolean, t.boolean, t.boolean, t.float64, t.int64, t.float64)],
        'lu_solve_into': [(MF, I32, V, V)],
        'stress_with_tangents': [(I, I, V, V, M, M, V, M, V, M)],
        'actuator_force': [(t.float64,) * 6],
        'newton_update': [(V, V, V, t.int64)],
        'scaled_correction': [(V, V, t.int64)],
        'scatter_add': [(V, I, V)],
        'weighted_scatter': [(V, I, V, V, V, t.float64, t.float64)],
        **{fn: [(V,)] for fn in ('skew', 'gbar', 'rotation_homogeneous')},
        **{fn: [(V, V)] for fn in ('cross', 'd_rot_times', 'd_rot_transpose_times')},
    }


_loaded = kernel_loader.load(SOURCE, 'flexmbs_kernels', float64_signatures)
kernels = _loaded.module
LOAD_SECONDS = _loaded.seconds
LOAD_CPU_SECONDS = _loaded.cpu_seconds
