"""The compiled kernels of the time step (numba), written once for float64 and complex128.

Every function here is compiled in nopython mode on its first call for the argument types
it gets: float64 for the runs, complex128 for the complex-step Jacobian checks, so those
checks run through the very code the runs use.  All kernels live in this one file and
import nothing from the package: numba validates a cached kernel by the contents of its
own source file only, and `compiled.py` imports this file from a per-user copy named by
its content digest (never import it directly: see `compiled.py`).

The tables of a system reach the kernels as a few typed records (`RECORD_FIELDS`: `Bodies`, `Markers`,
`Joints`, `Forces` and the `Jacobian` data views), named tuples of arrays packed once per system by `pack`,
which refuses a field of another type: numba compiles a kernel once per combination of argument types
(dtype, dimensions, layout, and the value of a literal argument), so each kernel is called with one type
per argument (matrices C-contiguous, flags as run-time values) and compiles once per state dtype.  numba
re-optimises a kernel's callees inside every kernel that calls them, so an evaluation is two entry kernels,
the bodies' and `joints_and_forces`, each with the Jacobian or without.

* small dense algebra: `csr_times`, `mat_vec`, `mat_t_vec`, `mat_mat`, `mat_t_mat`, `cross`;
* Euler-parameter kinematics (docs/engine.md explains A(p), C(p, w) and Ḡ(p)): `skew`,
  `rotation_homogeneous`, `bilinear_times_add`, `bilinear`, `d_rot_times_add`, `d_rot_times`,
  `d_rot_transpose_times`, `gbar` (the `_add` forms accumulate into a given array: no allocation);
* `body_terms`: the FFRF body residual [R_R, R_p, R_f] of `bodies.py` and the terms its
  Jacobian reuses; `bodies_residual`: r of every body of a system in one call, on invariants packed into
  one float and one index array (`body_arguments`, `bodies.BodySet`); `bodies_jacobian`: the same with the
  partials, written straight into the Jacobian data (with `contract`, `levi_civita`,
  `gbar_transpose_jacobian`, `write_body_blocks`);
* `marker_jets` (`new_jets`, `marker_jets_into`, `marker_partials_add`): y, ẏ, ÿ and their partials of every
  marker (`markers.py`);
* `marker_hessian`: ∂²(f·y)/∂q² of a marker (`markers.py`);
* `joint_phi`, `constraint_terms_into`: Φ, Φ̇, Φ̈ of the joint equations, the constraint rows g, the forces
  Φ_qᵀλ and the Jacobian values of `joints.ConstraintSet`;
* `actuator_length`, `actuator_kinematics`, `actuator_length_hessian`: ℓ, ℓ̇ and their partials of an
  actuator between two markers; `actuator_force`: its force law; `applied_forces_add`: −Q of all point
  forces, torques and actuators and its partials (`forces.py`);
* `joints_and_forces`: the residual F of `system.System` after the bodies (marker jets, applied forces,
  constraint rows and forces), with its Jacobian data or without;
* `scatter_add`, `weighted_scatter`: sums into a vector and into the iteration matrix
  (`system.System`);
* `scaled_correction`, `newton_update`, `newton_state`: the Newton update, its convergence measure and the
  state at an iterate (`integrator.py`);
* `newton_verdict`, `modified_newton`, `lu_solve_into`: the rule of the Newton iteration, and its iterations
  with a kept matrix in one call (`integrator.py`);
* `von_mises`, `stress_with_tangents`: the von Mises stress, and at the recovery points with its design
  tangents (`responses.py`).
"""
from collections import namedtuple

import numba
import numpy as np

N_LOCAL = 10      # local columns of a marker: [R (3) | p (4) | e (3)]

#: The typed records the kernels take, packed once per system (`pack`): name -> its fields (name, dtype,
#: dimensions), every field a C-contiguous writable array.  Each kernel compiles once per state dtype
#: because every call passes the same record types.
RECORD_FIELDS = {
    # packed bodies (`bodies.BodySet`): the columns of `table` are below (BODY_OFFSET, ...)
    'Bodies': (('floats', 'float64', 1), ('indices', 'int64', 1), ('table', 'int64', 2)),
    # markers (`markers.MarkerSet`): coordinate indices on the extended coordinates, δ, y0, L, valid and
    # global columns of the local columns
    'Markers': (('R_idx', 'int64', 2), ('p_idx', 'int64', 2), ('e_idx', 'int64', 2), ('delta', 'float64', 1),
                ('y0', 'float64', 2), ('L', 'float64', 3), ('valid', 'bool', 2), ('cols', 'int64', 2)),
    # joint equations (`joints.ConstraintSet`): terms (equation, markers), their coefficients c, ċ, c̈ and the
    # offsets c0, ċ0, c̈0 at the time of the call (filled in place), the Euler-parameter columns of the
    # normalisations, the rows of the forces Φ_qᵀλ, Baumgarte's (α, β)
    'Joints': (('eq', 'int64', 1), ('a', 'int64', 1), ('b', 'int64', 1), ('c', 'float64', 1), ('cd', 'float64', 1),
               ('cdd', 'float64', 1), ('offset', 'float64', 2), ('norm_p', 'int64', 2), ('force_rows', 'int64', 1),
               ('baumgarte', 'float64', 1)),
    # applied forces (`forces.ForceTables`): point forces, torques, actuators; values at the time of the call
    'Forces': (('point_marker', 'int64', 1), ('point_value', 'float64', 2), ('torque_p', 'int64', 2),
               ('torque_node', 'int64', 2), ('torque_value', 'float64', 2), ('act_markers', 'int64', 2),
               ('act_table', 'float64', 2)),
    # the Jacobian data of a system evaluation (`system.System`), views per part and kind (empty: residual only)
    'Jacobian': tuple((f'{part}_{kind}', None, 1) for part, kinds in (('bodies', 'q qd z'), ('forces', 'q qd'),
                                                                      ('joints', 'q qd z'))
                      for kind in kinds.split()),
}
Bodies, Markers, Joints, Forces, Jacobian = (namedtuple(name, [f[0] for f in RECORD_FIELDS[name]])
                                             for name in ('Bodies', 'Markers', 'Joints', 'Forces', 'Jacobian'))


def pack(record, dtype=None, **fields):
    """record(**fields), each field checked against its declaration in RECORD_FIELDS (dtype, dimensions,
    C-contiguous, writable; the Jacobian's fields: `dtype`): a field of another type would make numba compile
    another variant of every kernel that takes the record, silently, so it is refused here, naming the field."""
    name = record.__name__
    values = []
    for field, declared, ndim in RECORD_FIELDS[name]:
        if field not in fields:
            raise TypeError(f"{name}: field '{field}' missing")
        value = fields.pop(field)
        want = np.dtype(declared or dtype)
        if not (isinstance(value, np.ndarray) and value.dtype == want and value.ndim == ndim
                and value.flags.c_contiguous and value.flags.writeable):
            got = (f'a {value.ndim}-d {value.dtype} array (C-contiguous: {value.flags.c_contiguous}, writable: '
                   f'{value.flags.writeable})' if isinstance(value, np.ndarray) else type(value).__name__)
            raise TypeError(f"{name}.{field}: expected a C-contiguous writable {ndim}-d {want} array, got {got}")
        values.append(value)
    if fields:
        raise TypeError(f"{name}: unknown fields {sorted(fields)}")
    return record(*values)


def no_jacobian(dtype):
    """The `Jacobian` record of an evaluation without the Jacobian (empty arrays of the state's dtype)."""
    return pack(Jacobian, dtype, **{f: np.zeros(0, dtype) for f, _, _ in RECORD_FIELDS['Jacobian']})


def kernel(fn):
    """`fn` compiled in nopython mode, cached on disk; IEEE semantics on division by zero
    (inf/NaN as numpy gives them, which the stepper reports as a failed residual)."""
    return numba.njit(cache=True, error_model='numpy')(fn)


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
    """A B for small dense matrices (C-contiguous; explicit loops: numba's BLAS call costs more).  Every
    product here sums innermost (C_ij = Σ_k A_ik B_kj in order of k): LLVM does not vectorise such a loop (that
    would reorder the sum), so it compiles to little code, and these matrices are 3 or 4 wide."""
    C = np.zeros((A.shape[0], B.shape[1]), dtype=(A[:1, :1] * B[:1, :1]).dtype)
    for i in range(A.shape[0]):
        for j in range(B.shape[1]):
            acc = C[i, j]
            for k in range(A.shape[1]):
                acc += A[i, k] * B[k, j]
            C[i, j] = acc
    return C


@kernel
def mat_t_mat(A, B):
    """Aᵀ B: `mat_mat` of a C-contiguous copy of Aᵀ (a transposed view would be another argument type, and so
    another compiled variant of `mat_mat`)."""
    return mat_mat(np.ascontiguousarray(A.T), B)


@kernel
def mat_t_vec(M, x):
    """Mᵀ x for a dense M, in the dtype of x."""
    y = np.zeros(M.shape[1], dtype=x.dtype)
    for i in range(M.shape[1]):
        acc = y[i]
        for j in range(M.shape[0]):
            acc += M[j, i] * x[j]
        y[i] = acc
    return y


@kernel
def cross(a, b):
    """a × b for 3-vectors (np.cross is slow on small arrays)."""
    c = np.empty(3, dtype=(a[:1] * b[:1]).dtype)
    c[0], c[1], c[2] = a[1] * b[2] - a[2] * b[1], a[2] * b[0] - a[0] * b[2], a[0] * b[1] - a[1] * b[0]
    return c


@kernel
def skew(v):
    """Cross-product matrix ṽ with ṽ w = v × w."""
    S = np.zeros((3, 3)) + 0.0 * v[0]        # element-wise fill: numba builds nested lists slowly
    S[0, 1], S[0, 2], S[1, 2] = -v[2], v[1], -v[0]
    S[1, 0], S[2, 0], S[2, 1] = v[2], -v[1], v[0]
    return S


@kernel
def rotation_homogeneous(p):
    """A(p) = (p0² − θ·θ) I + 2 θ θᵀ + 2 p0 θ̃ (rotation matrix times |p|²) = C(p, p)."""
    return bilinear(p, p)


@kernel
def bilinear_times_add(p, w, v, s, out):
    """out += s C(p, w) v,  C(p, w) v = (p0 w0 − θ_p·θ_w) v + θ_p (θ_w·v) + θ_w (θ_p·v) + p0 θ_w×v + w0 θ_p×v:
    the symmetric bilinear form with C(p, p) = A(p) (docs/engine.md); ∂(A(p) v)/∂p_a = 2 C(p, e_a) v."""
    c0 = p[0] * w[0] - p[1] * w[1] - p[2] * w[2] - p[3] * w[3]
    tw_v = w[1] * v[0] + w[2] * v[1] + w[3] * v[2]
    tp_v = p[1] * v[0] + p[2] * v[1] + p[3] * v[2]
    out[0] += s * (c0 * v[0] + p[1] * tw_v + w[1] * tp_v + p[0] * (w[2] * v[2] - w[3] * v[1])
                   + w[0] * (p[2] * v[2] - p[3] * v[1]))
    out[1] += s * (c0 * v[1] + p[2] * tw_v + w[2] * tp_v + p[0] * (w[3] * v[0] - w[1] * v[2])
                   + w[0] * (p[3] * v[0] - p[1] * v[2]))
    out[2] += s * (c0 * v[2] + p[3] * tw_v + w[3] * tp_v + p[0] * (w[1] * v[1] - w[2] * v[0])
                   + w[0] * (p[1] * v[1] - p[2] * v[0]))


@kernel
def bilinear(p, w):
    """The matrix C(p, w) of `bilinear_times_add`, column j = C(p, w) e_j."""
    C = np.zeros((3, 3), dtype=(p[:1] * w[:1]).dtype)
    e = np.zeros(3)
    for j in range(3):
        e[:] = 0.0
        e[j] = 1.0
        bilinear_times_add(p, w, e, 1.0, C[:, j])
    return C


@kernel
def d_rot_times_add(p, v, s, D):
    """D += s ∂(A(p) v)/∂p (3×4);  ∂(A v)/∂p = 2 [C(p, e_a) v]_a:  2(p0 v + θ×v) and, for
    a = k = 1..3, 2(−θ_k v + θ v_k + e_k (θ·v) + p0 e_k×v).  Linear in p and in v."""
    s2 = 2.0 * s
    th_v = p[1] * v[0] + p[2] * v[1] + p[3] * v[2]
    D[0, 0] += s2 * (p[0] * v[0] + p[2] * v[2] - p[3] * v[1])
    D[1, 0] += s2 * (p[0] * v[1] + p[3] * v[0] - p[1] * v[2])
    D[2, 0] += s2 * (p[0] * v[2] + p[1] * v[1] - p[2] * v[0])
    for k in range(3):
        for i in range(3):
            D[i, 1 + k] += s2 * (p[1 + i] * v[k] - p[1 + k] * v[i])
        D[k, 1 + k] += s2 * th_v
    # p0 e_k × v: e_0×v = (0, −v2, v1), e_1×v = (v2, 0, −v0), e_2×v = (−v1, v0, 0)
    D[1, 1] -= s2 * p[0] * v[2]
    D[2, 1] += s2 * p[0] * v[1]
    D[0, 2] += s2 * p[0] * v[2]
    D[2, 2] -= s2 * p[0] * v[0]
    D[0, 3] -= s2 * p[0] * v[1]
    D[1, 3] += s2 * p[0] * v[0]


@kernel
def d_rot_times(p, v):
    """∂(A(p) v)/∂p (3×4) (`d_rot_times_add`)."""
    D = np.zeros((3, 4), dtype=(p[:1] * v[:1]).dtype)
    d_rot_times_add(p, v, 1.0, D[:, :])      # a strided view's type, as every other call: one compiled variant
    return D


@kernel
def d_rot_transpose_times(p, v):
    """∂(A(p)ᵀ v)/∂p (3×4) = ∂(A(p̄) v)/∂p̄ with p̄ = (p0, −θ) (Aᵀ(p) = A(p̄)), columns 1..3 negated."""
    pbar = p.copy()
    pbar[1:] = -pbar[1:]
    D = d_rot_times(pbar, v)
    D[:, 1:] = -D[:, 1:]
    return D


@kernel
def gbar(p):
    """Ḡ(p) = 2 [−θ, −θ̃ + p0 I] (3×4), ω̄ = Ḡ(p) ṗ."""
    G = np.empty((3, 4), dtype=p.dtype)
    G[0, 0], G[0, 1], G[0, 2], G[0, 3] = -p[1], p[0], p[3], -p[2]
    G[1, 0], G[1, 1], G[1, 2], G[1, 3] = -p[2], -p[3], p[0], p[1]
    G[2, 0], G[2, 1], G[2, 2], G[2, 3] = -p[3], p[2], -p[1], p[0]
    return 2.0 * G


@kernel
def gbar_transpose_jacobian(v):
    """∂(Ḡ(p)ᵀ v)/∂p (4×4), constant in p: column a is Ḡ(e_a)ᵀ v (Ḡ is linear in p)."""
    D = np.empty((4, 4), dtype=v.dtype)
    e = np.zeros(4)
    for a in range(4):
        e[:] = 0.0
        e[a] = 1.0
        D[:, a] = mat_t_vec(gbar(e), v)
    return D


@kernel
def levi_civita():
    """ε_ijk (3×3×3)."""
    eps = np.zeros((3, 3, 3))
    for i in range(3):
        eps[i, (i + 1) % 3, (i + 2) % 3] = 1.0
        eps[i, (i + 2) % 3, (i + 1) % 3] = -1.0
    return eps


@kernel
def contract(c, G):
    """Σ_kl c[i, k, l] G[k, l, :] for c (3, 3, 3), G (3, 3, nf) -> (3, nf)."""
    out = np.zeros((3, G.shape[2]), dtype=(c[:1, :1, :1] * G[:1, :1, :1]).dtype)
    for i in range(3):
        for n in range(G.shape[2]):
            acc = out[i, n]
            for k in range(3):
                for l in range(3):
                    acc += c[i, k, l] * G[k, l, n]
            out[i, n] = acc
    return out


@kernel
def body_terms(Rdd, p, pd, pdd, qf, qfd, qfdd, gravity, m, I1, Sbar, P0, h, S_data, S_ind, S_ptr,
                 M_data, M_ind, M_ptr, K_data, K_ind, K_ptr, J0, J1, ray_a, ray_b):
    """The residual [R_R, R_p, R_f] of the module docstring and its intermediate terms (`bodies.BodyTerms`);
    matrices S (stacked S_kl), M_ff, K in CSR form, everything else dense."""
    nf = len(qf)
    dt = qf.dtype
    A = rotation_homogeneous(p)
    Gp = gbar(p)
    w, wd = mat_vec(Gp, pd), mat_vec(Gp, pdd)
    gb = mat_t_vec(A, Rdd - gravity)
    G = np.empty((3, 3, nf), dtype=dt)
    Sqd, Sqdd = np.empty((3, 3, nf), dtype=dt), np.empty((3, 3, nf), dtype=dt)
    sq, sqd, sqdd = (csr_times(S_data, S_ind, S_ptr, qf), csr_times(S_data, S_ind, S_ptr, qfd),
                     csr_times(S_data, S_ind, S_ptr, qfdd))
    Pi, Gam, Tdd = P0 + 0.0 * A, np.zeros((3, 3), dtype=dt), np.zeros((3, 3), dtype=dt)
    for k in range(3):
        for l in range(3):
            o = (3 * k + l) * nf
            acc_pi, acc_g, acc_t = Pi[k, l], Gam[k, l], Tdd[k, l]
            for n in range(nf):
                g = h[k, l, n] + sq[o + n]
                G[k, l, n] = g
                Sqd[k, l, n], Sqdd[k, l, n] = sqd[o + n], sqdd[o + n]
                acc_pi += (h[l, k, n] + g) * qf[n]
                acc_g += g * qfd[n]
                acc_t += g * qfdd[n]
            Pi[k, l], Gam[k, l], Tdd[k, l] = acc_pi, acc_g, acc_t
    St = I1 + mat_vec(Sbar, qf)
    Std, Stdd, J1qd = mat_vec(Sbar, qfd), mat_vec(Sbar, qfdd), mat_vec(J1, qfd)
    Ith = (Pi[0, 0] + Pi[1, 1] + Pi[2, 2]) * np.eye(3) - Pi + J0
    a_c = cross(wd, St) + cross(w, cross(w, St)) + 2.0 * cross(w, Std) + Stdd
    r = np.zeros(7 + nf, dtype=dt)
    r[0:3] = m * (Rdd - gravity) + mat_vec(A, a_c)
    eps_T = np.empty(3, dtype=dt)                    # (ε:T)_i = ε_ijk T_kj
    eps_T[0], eps_T[1], eps_T[2] = Tdd[2, 1] - Tdd[1, 2], Tdd[0, 2] - Tdd[2, 0], Tdd[1, 0] - Tdd[0, 1]
    tr_gam = Gam[0, 0] + Gam[1, 1] + Gam[2, 2]
    rot = (cross(St, gb) + mat_vec(Ith, wd) + cross(w, mat_vec(Ith, w)) + 2.0 * (tr_gam * w - mat_vec(Gam, w))
           + cross(w, J1qd) + eps_T + mat_vec(J1, qfdd))
    r[3:7] = mat_t_vec(Gp, rot)
    W = skew(wd) + np.outer(w, w) - (w[0] * w[0] + w[1] * w[1] + w[2] * w[2]) * np.eye(3)
    if nf:
        Wt = skew(w)
        rf = mat_t_vec(Sbar, gb) + mat_t_vec(J1, wd)
        for k in range(3):
            for l in range(3):
                c1, c2 = W[k, l], 2.0 * Wt[k, l]
                for n in range(nf):
                    rf[n] += c1 * G[k, l, n] + c2 * Sqd[k, l, n]
        rf += (csr_times(M_data, M_ind, M_ptr, qfdd + ray_a * qfd)
               + csr_times(K_data, K_ind, K_ptr, qf + ray_b * qfd))
        r[7:] = rf
    return r, A, Gp, w, wd, gb, G, Sqd, Sqdd, St, Std, Ith, Gam, J1qd, a_c, rot, W


# Columns of the table of packed bodies (`bodies.BodySet`): row b holds body b's first coordinate, its nf, where
# its Jacobian data start, then where each of its packed fields starts in `floats` (float fields) or in `indices`
# (index fields); the next column is where the field ends.
BODY_OFFSET, BODY_NF, BODY_JACOBIAN = 0, 1, 2
(GRAVITY, RAYLEIGH, MASS, I1, P0, J0, SBAR, H, J1, S_DATA, M_DATA, K_DATA, BASIS_DATA,
 FLOATS_END) = range(3, 17)
S_IND, S_PTR, M_IND, M_PTR, K_IND, K_PTR, INDICES_END = range(17, 24)
BODY_COLUMNS = 24


@kernel
def body_arguments(q, qd, qdd, bodies, b):
    """The arguments of `body_terms` for body b of packed bodies (a `Bodies` record): its slices of (q, q̇, q̈)
    and views of its fields in `floats`, `indices` (`table`, above)."""
    floats, indices = bodies.floats, bodies.indices
    row = bodies.table[b]
    o, nf = row[BODY_OFFSET], row[BODY_NF]
    f = o + 7
    e = f + nf
    return (qdd[o:o + 3], q[o + 3:f], qd[o + 3:f], qdd[o + 3:f], q[f:e], qd[f:e], qdd[f:e],
            floats[row[GRAVITY]:row[RAYLEIGH]], floats[row[MASS]], floats[row[I1]:row[P0]],
            floats[row[SBAR]:row[H]].reshape((3, nf)), floats[row[P0]:row[J0]].reshape((3, 3)),
            floats[row[H]:row[J1]].reshape((3, 3, nf)),
            floats[row[S_DATA]:row[M_DATA]], indices[row[S_IND]:row[S_PTR]], indices[row[S_PTR]:row[M_IND]],
            floats[row[M_DATA]:row[K_DATA]], indices[row[M_IND]:row[M_PTR]], indices[row[M_PTR]:row[K_IND]],
            floats[row[K_DATA]:row[BASIS_DATA]], indices[row[K_IND]:row[K_PTR]], indices[row[K_PTR]:row[INDICES_END]],
            floats[row[J0]:row[SBAR]].reshape((3, 3)), floats[row[J1]:row[S_DATA]].reshape((3, nf)),
            floats[row[RAYLEIGH]], floats[row[RAYLEIGH] + 1])


@kernel
def bodies_residual(q, qd, qdd, bodies, out):
    """out[body coordinates] += r (`body_terms`) for every body of packed bodies (`body_arguments`)."""
    for b in range(bodies.table.shape[0]):
        (Rdd, p, pd, pdd, qf, qfd, qfdd, gravity, m, I1_, Sbar, P0_, h, S_data, S_ind, S_ptr, M_data, M_ind, M_ptr,
         K_data, K_ind, K_ptr, J0_, J1_, ray_a, ray_b) = body_arguments(q, qd, qdd, bodies, b)
        r = body_terms(Rdd, p, pd, pdd, qf, qfd, qfdd, gravity, m, I1_, Sbar, P0_, h, S_data, S_ind, S_ptr,
                       M_data, M_ind, M_ptr, K_data, K_ind, K_ptr, J0_, J1_, ray_a, ray_b)[0]
        o = bodies.table[b, BODY_OFFSET]
        for i in range(len(r)):
            out[o + i] += r[i]


@kernel
def write_body_blocks(J, elastic, data, c):
    """data[c:] = [J[:7, :], J[7:, :7], elastic] (row by row), the order of `bodies.BodySet.pattern`."""
    n = J.shape[0]
    for i in range(7):
        for j in range(n):
            data[c] = J[i, j]
            c += 1
    for i in range(7, n):
        for j in range(7):
            data[c] = J[i, j]
            c += 1
    for j in range(len(elastic)):
        data[c + j] = elastic[j]


@kernel
def new_jets(M, dt, partials):
    """Zero arrays y, ẏ, ÿ (M, 3), J (M, 3, 10), ∂ẏ/∂q, ∂ÿ/∂q (M, 3, 10, or 0 rows without `partials`), p (M, 4),
    ū (M, 3) of dtype dt for `marker_jets_into`."""
    K = M if partials else 0
    return (np.zeros((M, 3), dtype=dt), np.zeros((M, 3), dtype=dt), np.zeros((M, 3), dtype=dt),
            np.zeros((M, 3, N_LOCAL), dtype=dt), np.zeros((K, 3, N_LOCAL), dtype=dt),
            np.zeros((K, 3, N_LOCAL), dtype=dt), np.zeros((M, 4), dtype=dt), np.zeros((M, 3), dtype=dt))


@kernel
def marker_jets(q, qd, qdd, markers, partials):
    """y, ẏ, ÿ, J, ∂ẏ/∂q, ∂ÿ/∂q, p, ū of every marker (`marker_jets_into`; ∂ẏ/∂q, ∂ÿ/∂q empty without
    `partials`) as new arrays."""
    y, yd, ydd, J, yd_q, ydd_q, P, UB = new_jets(len(markers.delta), q.dtype, partials)
    marker_jets_into(q, qd, qdd, markers, y, yd, ydd, J, yd_q, ydd_q, P, UB, partials)
    return y, yd, ydd, J, yd_q, ydd_q, P, UB


@kernel
def marker_jets_into(q, qd, qdd, markers, y, yd, ydd, J, yd_q, ydd_q, P, UB, partials):
    """y, ẏ, ÿ, J, ∂ẏ/∂q, ∂ÿ/∂q, p, ū of every marker (the formulas of `markers.py`, a `Markers` record) on the
    extended coordinates, written into the given arrays (`new_jets`); columns that are not `valid` carry zeros.
    With B = C(p, ṗ) etc.:
    J = [δI | ∂(Aū)/∂p | A L], ∂ẏ/∂q = [0 | D(ṗ, ū) + D(p, u̇) | 2C(p, ṗ) L],
    ∂ÿ/∂q = [0 | D(p̈, ū) + 2D(ṗ, u̇) + D(p, ü) | (2C(p, p̈) + 2C(ṗ, ṗ)) L], D = ∂(A v)/∂p.
    Without `partials` ∂ẏ/∂q and ∂ÿ/∂q are not touched (the residual needs y, ẏ, ÿ and J only; they may then
    be empty).  (`partials` is passed on as a run-time value by every caller: a literal True or False would
    compile this kernel once for each.)"""
    R_idx, p_idx, e_idx, delta, y0, L, valid = (markers.R_idx, markers.p_idx, markers.e_idx, markers.delta,
                                                markers.y0, markers.L, markers.valid)
    M = len(delta)
    dt = q.dtype
    pd, pdd, ud, udd = np.empty(4, dtype=dt), np.empty(4, dtype=dt), np.empty(3, dtype=dt), np.empty(3, dtype=dt)
    Lt = np.empty(3)
    for m in range(M):
        p, ub = P[m], UB[m]
        for k in range(4):
            p[k], pd[k], pdd[k] = q[p_idx[m, k]], qd[p_idx[m, k]], qdd[p_idx[m, k]]
        for i in range(3):
            ub[i], ud[i], udd[i] = y0[m, i], 0.0, 0.0
            for j in range(3):
                ub[i] += L[m, i, j] * q[e_idx[m, j]]
                ud[i] += L[m, i, j] * qd[e_idx[m, j]]
                udd[i] += L[m, i, j] * qdd[e_idx[m, j]]
        d = delta[m]
        for i in range(3):
            y[m, i], yd[m, i], ydd[m, i] = d * q[R_idx[m, i]], d * qd[R_idx[m, i]], d * qdd[R_idx[m, i]]
            J[m, i, i] = d
        # strided views (::1), the type of the column views below: one compiled variant of bilinear_times_add
        ym, ydm, yddm = y[m, ::1], yd[m, ::1], ydd[m, ::1]
        bilinear_times_add(p, p, ub, 1.0, ym)
        bilinear_times_add(p, pd, ub, 2.0, ydm)
        bilinear_times_add(p, p, ud, 1.0, ydm)
        bilinear_times_add(p, pdd, ub, 2.0, yddm)
        bilinear_times_add(pd, pd, ub, 2.0, yddm)
        bilinear_times_add(p, pd, ud, 4.0, yddm)
        bilinear_times_add(p, p, udd, 1.0, yddm)
        d_rot_times_add(p, ub, 1.0, J[m, :, 3:7])
        for k in range(3):
            for i in range(3):
                Lt[i] = L[m, i, k]
            bilinear_times_add(p, p, Lt, 1.0, J[m, :, 7 + k])
        if partials:
            marker_partials_add(p, pd, pdd, ub, ud, udd, L[m], yd_q[m], ydd_q[m])
        for c in range(N_LOCAL):
            if not valid[m, c]:
                for i in range(3):
                    J[m, i, c] = 0.0
                    if partials:
                        yd_q[m, i, c], ydd_q[m, i, c] = 0.0, 0.0


@kernel
def marker_partials_add(p, pd, pdd, ub, ud, udd, L, yd_q, ydd_q):
    """∂ẏ/∂q and ∂ÿ/∂q of one marker (`marker_jets_into`) added into yd_q, ydd_q (3, 10)."""
    Lt = np.empty(3)
    d_rot_times_add(pd, ub, 1.0, yd_q[:, 3:7])
    d_rot_times_add(p, ud, 1.0, yd_q[:, 3:7])
    d_rot_times_add(pdd, ub, 1.0, ydd_q[:, 3:7])
    d_rot_times_add(pd, ud, 2.0, ydd_q[:, 3:7])
    d_rot_times_add(p, udd, 1.0, ydd_q[:, 3:7])
    for k in range(3):
        for i in range(3):
            Lt[i] = L[i, k]
        bilinear_times_add(p, pd, Lt, 2.0, yd_q[:, 7 + k])
        bilinear_times_add(p, pdd, Lt, 2.0, ydd_q[:, 7 + k])
        bilinear_times_add(pd, pd, Lt, 2.0, ydd_q[:, 7 + k])


@kernel
def marker_hessian(p, ub, L, valid, f):
    """∂²(f·y)/∂q² (10×10) of one marker y = δR + A(p) ū, ū = y0 + L e, over its local columns.
    From ∂(A v)/∂p = D(p, v) (`d_rot_times_add`), linear in p and in v, with θ = p[1:]:
    H_p0p0 = 2 f·ū, H_p0pk = 2 (ū×f)_k, H_pkpl = 2(−δ_kl f·ū + f_k ū_l + f_l ū_k);
    H_p0e_j = 2(p0 f·v + f·(θ×v)), H_pke_j = 2(−θ_k f·v + (f·θ) v_k + f_k (θ·v) + p0 (v×f)_k), v = L[:, j].
    The R rows and columns are zero, columns that are not `valid` carry zeros."""
    H = np.zeros((N_LOCAL, N_LOCAL), dtype=(p[:1] * f[:1]).dtype)
    fu = f[0] * ub[0] + f[1] * ub[1] + f[2] * ub[2]
    H[3, 3] = 2.0 * fu
    uxf = cross(ub, f)
    for k in range(3):
        H[3, 4 + k] = H[4 + k, 3] = 2.0 * uxf[k]
        for l in range(3):
            H[4 + k, 4 + l] = 2.0 * (f[k] * ub[l] + f[l] * ub[k])
        H[4 + k, 4 + k] -= 2.0 * fu
    f_th = f[0] * p[1] + f[1] * p[2] + f[2] * p[3]
    for j in range(3):
        v0, v1, v2 = L[0, j], L[1, j], L[2, j]
        fv = f[0] * v0 + f[1] * v1 + f[2] * v2
        th_v = p[1] * v0 + p[2] * v1 + p[3] * v2
        # θ×v and v×f
        c0, c1, c2 = p[2] * v2 - p[3] * v1, p[3] * v0 - p[1] * v2, p[1] * v1 - p[2] * v0
        x0, x1, x2 = v1 * f[2] - v2 * f[1], v2 * f[0] - v0 * f[2], v0 * f[1] - v1 * f[0]
        H[3, 7 + j] = 2.0 * (p[0] * fv + f[0] * c0 + f[1] * c1 + f[2] * c2)
        H[4, 7 + j] = 2.0 * (-p[1] * fv + f_th * v0 + f[0] * th_v + p[0] * x0)
        H[5, 7 + j] = 2.0 * (-p[2] * fv + f_th * v1 + f[1] * th_v + p[0] * x1)
        H[6, 7 + j] = 2.0 * (-p[3] * fv + f_th * v2 + f[2] * th_v + p[0] * x2)
        for a in range(4):
            H[7 + j, 3 + a] = H[3 + a, 7 + j]
    for i in range(N_LOCAL):
        for j in range(N_LOCAL):
            if not (valid[i] and valid[j]):
                H[i, j] = 0.0
    return H


@kernel
def joint_phi(y, yd, ydd, joints):
    """Φ, Φ̇, Φ̈ (3, mj) of the equations Φ_k = Σ_{t: eq_t = k} c_t D_t + c0_k with D_t = y_a·y_b
    (a, b: marker of each term t; a `Joints` record): Ḋ = ẏ_a·y_b + y_a·ẏ_b, D̈ = ÿ_a·y_b + 2 ẏ_a·ẏ_b + y_a·ÿ_b;
    `offset` holds c0, ċ0, c̈0."""
    eq, a, b, c, cd, cdd, offset = joints.eq, joints.a, joints.b, joints.c, joints.cd, joints.cdd, joints.offset
    phi = np.zeros(offset.shape, dtype=y.dtype)
    zero = np.zeros(1, dtype=y.dtype)[0]
    for t in range(len(eq)):
        ia, ib, k = a[t], b[t], eq[t]
        D, Dd, Ddd = zero, zero, zero
        for i in range(3):
            D += y[ia, i] * y[ib, i]
            Dd += yd[ia, i] * y[ib, i] + y[ia, i] * yd[ib, i]
            Ddd += ydd[ia, i] * y[ib, i] + 2.0 * yd[ia, i] * yd[ib, i] + y[ia, i] * ydd[ib, i]
        phi[0, k] += c[t] * D
        phi[1, k] += cd[t] * D + c[t] * Dd
        phi[2, k] += cdd[t] * D + 2.0 * cd[t] * Dd + c[t] * Ddd
    return phi + offset


@kernel
def constraint_terms_into(y, yd, ydd, J, yd_q, ydd_q, P, UB, markers, joints, p_norm, pd_norm, pdd_norm, lam,
                          jacobian, g, forces, vq, vqd, vz):
    """The constraint rows g = Φ̈ + 2αΦ̇ + β²Φ (joint equations of `joint_phi`, then the
    normalisations Φ = p·p − 1 of every body), the forces Φ_qᵀλ and, with `jacobian`, the values
    of ∂g/∂q, ∂g/∂q̇, ∂g/∂z, ∂(Φ_qᵀλ)/∂q in the order of `joints.ConstraintSet` (its docstring),
    written into g, forces, vq, vqd, vz (without `jacobian` yd_q, ydd_q, vq, vqd, vz are not touched).

    Per term t and side s (o the other marker): D_q = y_oᵀ J_s, Ḋ_q = y_oᵀ ẏ_q,s + ẏ_oᵀ J_s,
    D̈_q = y_oᵀ ÿ_q,s + ÿ_oᵀ J_s + 2 ẏ_oᵀ ẏ_q,s, ∂D̈/∂q̇ = 2 Ḋ_q; Φ_q = c D_q;
    ∂²D/∂q² = J_aᵀ J_b + J_bᵀ J_a + H_a(y_b) + H_b(y_a), weighted by λ c."""
    eq, a, b, c, cd, cdd, offset = joints.eq, joints.a, joints.b, joints.c, joints.cd, joints.cdd, joints.offset
    L, valid = markers.L, markers.valid
    alpha, beta = joints.baumgarte[0], joints.baumgarte[1]
    T, mj, nb = len(eq), offset.shape[1], p_norm.shape[0]
    dt = y.dtype
    zero = np.zeros(1, dtype=dt)[0]
    phi = joint_phi(y, yd, ydd, joints)
    bb = beta * beta
    for k in range(mj):
        g[k] = phi[2, k] + 2.0 * alpha * phi[1, k] + bb * phi[0, k]
    for side in range(2):
        for t in range(T):
            s, o = (a[t], b[t]) if side == 0 else (b[t], a[t])
            lt = lam[eq[t]]
            base = (side * T + t) * N_LOCAL
            for j in range(N_LOCAL):
                D_q = zero
                for i in range(3):
                    D_q += y[o, i] * J[s, i, j]
                phi_q = c[t] * D_q
                forces[base + j] = lt * phi_q
                if jacobian:
                    Dd_q, Ddd_q = zero, zero
                    for i in range(3):
                        Dd_q += y[o, i] * yd_q[s, i, j] + yd[o, i] * J[s, i, j]
                        Ddd_q += y[o, i] * ydd_q[s, i, j] + ydd[o, i] * J[s, i, j] + 2.0 * yd[o, i] * yd_q[s, i, j]
                    vq[base + j] = (cdd[t] * D_q + 2.0 * cd[t] * Dd_q + c[t] * Ddd_q
                                    + 2.0 * alpha * (cd[t] * D_q + c[t] * Dd_q) + bb * c[t] * D_q)
                    vqd[base + j] = 2.0 * cd[t] * D_q + 2.0 * c[t] * Dd_q + 2.0 * alpha * c[t] * D_q
                    zb = (2 * side * T + t) * N_LOCAL          # the block, then its transpose
                    vz[zb + j] = phi_q
                    vz[zb + T * N_LOCAL + j] = phi_q
    if jacobian:
        nn = N_LOCAL * N_LOCAL
        h0 = 2 * T * N_LOCAL
        for t in range(T):
            ia, ib = a[t], b[t]
            w = lam[eq[t]] * c[t]
            Ha = marker_hessian(P[ia], UB[ia], L[ia], valid[ia], y[ib])
            Hb = marker_hessian(P[ib], UB[ib], L[ib], valid[ib], y[ia])
            for r in range(N_LOCAL):
                for cl in range(N_LOCAL):
                    cr = zero
                    for i in range(3):
                        cr += J[ia, i, r] * J[ib, i, cl]
                    k = t * nn + r * N_LOCAL + cl
                    vq[h0 + k] = w * cr
                    vq[h0 + T * nn + cl * N_LOCAL + r + t * nn] = w * cr
                    vq[h0 + 2 * T * nn + k] = w * Ha[r, cl]
                    vq[h0 + 3 * T * nn + k] = w * Hb[r, cl]
    # Euler-parameter normalisation Φ = p·p − 1: Φ̇ = 2 p·ṗ, Φ̈ = 2 (p·p̈ + ṗ·ṗ)
    fn, qn, zn = 2 * T * N_LOCAL, 2 * T * N_LOCAL + 4 * T * N_LOCAL * N_LOCAL, 4 * T * N_LOCAL
    for k in range(nb):
        pp, ppd, ppdd = zero, zero, zero
        for i in range(4):
            p, pd, pdd = p_norm[k, i], pd_norm[k, i], pdd_norm[k, i]
            pp += p * p
            ppd += p * pd
            ppdd += p * pdd + pd * pd
        ph0, ph1, ph2 = pp - 1.0, 2.0 * ppd, 2.0 * ppdd
        g[mj + k] = ph2 + 2.0 * alpha * ph1 + bb * ph0
        ln = lam[mj + k]
        for i in range(4):
            p, pd, pdd = p_norm[k, i], pd_norm[k, i], pdd_norm[k, i]
            forces[fn + 4 * k + i] = 2.0 * ln * p
            if jacobian:
                vq[qn + 4 * k + i] = 2.0 * pdd + 4.0 * alpha * pd + 2.0 * bb * p
                vq[qn + 4 * nb + 4 * k + i] = 2.0 * ln
                vqd[fn + 4 * k + i] = 4.0 * pd + 4.0 * alpha * p
                vz[zn + 4 * k + i] = 2.0 * p
                vz[zn + 4 * nb + 4 * k + i] = 2.0 * p


@kernel
def bodies_jacobian(q, qd, qdd, bodies, out, data_q, data_qd, data_z):
    """`bodies_residual` and the exact partials of every body's residual w.r.t. q, q̇, q̈ of its own coordinates,
    written into data_q, data_qd, data_z from the body's BODY_JACOBIAN entry on (`write_body_blocks`): the
    reference rows × all the body's columns, the elastic rows × the reference columns, and the elastic–elastic
    block as data on the body's sparse pattern, coef @ basis_data with basis_data the rows S_kl (9), K, M_ff.
    The formulas are the partials of the module docstring of `bodies.py`, term by term
    (ω = Ḡ(p)ṗ: ∂ω/∂p = −Ḡ(ṗ), ∂ω̇/∂p = −Ḡ(p̈))."""
    floats = bodies.floats
    for b in range(bodies.table.shape[0]):
        row = bodies.table[b]
        (Rdd, p, pd, pdd, qf, qfd, qfdd, gravity, m, I1, Sbar, P0, h, S_data, S_ind, S_ptr, M_data, M_ind, M_ptr,
         K_data, K_ind, K_ptr, J0, J1, ray_a, ray_b) = body_arguments(q, qd, qdd, bodies, b)
        basis_data = floats[row[BASIS_DATA]:row[FLOATS_END]].reshape((11, (row[FLOATS_END] - row[BASIS_DATA]) // 11))
        (r, A, Gp, w, wd, gb, G, Sqd, Sqdd, St, Std, Ith, Gam, J1qd, a_c, rot,
         W) = body_terms(Rdd, p, pd, pdd, qf, qfd, qfdd, gravity, m, I1, Sbar, P0, h, S_data, S_ind, S_ptr,
                         M_data, M_ind, M_ptr, K_data, K_ind, K_ptr, J0, J1, ray_a, ray_b)
        nf = len(qf)
        n = 7 + nf
        dt = r.dtype
        I3 = np.eye(3)
        Wp, Wdp = -gbar(pd), -gbar(pdd)
        dgb_dp = d_rot_transpose_times(p, Rdd - gravity)
        Jq, Jqd, Jqdd = np.zeros((n, n), dtype=dt), np.zeros((n, n), dtype=dt), np.zeros((n, n), dtype=dt)

        # translation
        da_dw = ((w[0] * St[0] + w[1] * St[1] + w[2] * St[2]) * I3 + np.outer(w, St) - 2.0 * np.outer(St, w)
                 - 2.0 * skew(Std))
        da_dwd = -skew(St)
        Jqdd[0:3, 0:3] = m * I3
        Jq[0:3, 3:7] = d_rot_times(p, a_c) + mat_mat(A, mat_mat(da_dw, Wp) + mat_mat(da_dwd, Wdp))
        Jqd[0:3, 3:7] = mat_mat(mat_mat(A, da_dw), Gp)
        Jqdd[0:3, 3:7] = mat_mat(mat_mat(A, da_dwd), Gp)

        # rotation, projected by Ḡᵀ
        drot_dw = (mat_mat(skew(w), Ith) - skew(mat_vec(Ith, w)) + 2.0 * ((Gam[0, 0] + Gam[1, 1] + Gam[2, 2]) * I3 - Gam)
                   - skew(J1qd))
        StT = skew(St)
        Jqdd[3:7, 0:3] = mat_mat(A, mat_t_mat(StT, Gp)).T            # Ḡᵀ S̃t Aᵀ
        Jq[3:7, 3:7] = (mat_t_mat(Gp, mat_mat(StT, dgb_dp) + mat_mat(drot_dw, Wp) + mat_mat(Ith, Wdp))
                        + gbar_transpose_jacobian(rot))
        Jqd[3:7, 3:7] = mat_mat(mat_t_mat(Gp, drot_dw), Gp)
        Jqdd[3:7, 3:7] = mat_mat(mat_t_mat(Gp, Ith), Gp)
        ff = np.zeros((3, basis_data.shape[1]), dtype=dt)
        if nf:
            Ws = skew(w)
            Jq[0:3, 7:] = mat_mat(mat_mat(A, W), Sbar)
            Jqd[0:3, 7:] = 2.0 * mat_mat(mat_mat(A, Ws), Sbar)
            Jqdd[0:3, 7:] = mat_mat(A, Sbar)
            eps = levi_civita()
            cPi = np.zeros((3, 3, 3), dtype=dt)          # ∂Rot_i/∂Π_kl = δ_kl ω̇_i − δ_ik ω̇_l − ω_l ω̃_ik
            cGam = np.zeros((3, 3, 3), dtype=dt)         # 2(δ_kl ω_i − δ_ik ω_l)
            cT = np.zeros((3, 3, 3))                     # ∂(ε:T)_i/∂T_kl = ε_ilk
            for i in range(3):
                for k in range(3):
                    for l in range(3):
                        cPi[i, k, l] = I3[k, l] * wd[i] - I3[i, k] * wd[l] - w[l] * Ws[i, k]
                        cGam[i, k, l] = 2.0 * (I3[k, l] * w[i] - I3[i, k] * w[l])
                        cT[i, k, l] = eps[i, l, k]
            G_sym, Sqd_t, Sqdd_t = np.empty_like(G), np.empty_like(Sqd), np.empty_like(Sqdd)
            for k in range(3):
                for l in range(3):
                    G_sym[k, l] = G[k, l] + G[l, k]
                    Sqd_t[k, l], Sqdd_t[k, l] = Sqd[l, k], Sqdd[l, k]
            drot_dq = -mat_mat(skew(gb), Sbar) + contract(cPi, G_sym) + contract(cGam, Sqd_t) + contract(cT, Sqdd_t)
            Jq[3:7, 7:] = mat_t_mat(Gp, drot_dq)
            Jqd[3:7, 7:] = mat_t_mat(Gp, contract(cGam, G) + mat_mat(Ws, J1))
            Jqdd[3:7, 7:] = mat_t_mat(Gp, contract(cT, G) + J1)

            # elastic rows: ∂R_f/∂ω̇ = −ε:G + J1ᵀ, ∂R_f/∂ω = Σ_l G_ml w_l + Σ_k G_km w_k − 2 tr G ω − 2 ε:S q̇_f
            drf_dwd_t = J1 - contract(eps, G)                 # (∂R_f/∂ω̇)ᵀ
            drf_dw = np.zeros((nf, 3), dtype=dt)
            eSqd = contract(eps, Sqd)
            for mm in range(3):
                for nn in range(nf):
                    acc = -2.0 * (G[0, 0, nn] + G[1, 1, nn] + G[2, 2, nn]) * w[mm] - 2.0 * eSqd[mm, nn]
                    for l in range(3):
                        acc += G[mm, l, nn] * w[l] + G[l, mm, nn] * w[l]
                    drf_dw[nn, mm] = acc
            Jqdd[7:, 0:3] = mat_mat(A, Sbar).T                 # S̄ᵀ Aᵀ
            Jq[7:, 3:7] = mat_t_mat(Sbar, dgb_dp) + mat_mat(drf_dw, Wp) + mat_t_mat(drf_dwd_t, Wdp)
            Jqd[7:, 3:7] = mat_mat(drf_dw, Gp)
            Jqdd[7:, 3:7] = mat_t_mat(drf_dwd_t, Gp)
            # elastic–elastic: Σ W_kl S_kl + K, Σ 2ω̃_kl S_kl + b K + a M_ff, M_ff
            for j in range(basis_data.shape[1]):
                acc0 = basis_data[9, j] + 0.0 * W[0, 0]
                acc1 = ray_b * basis_data[9, j] + ray_a * basis_data[10, j] + 0.0 * W[0, 0]
                for k in range(3):
                    for l in range(3):
                        acc0 += W[k, l] * basis_data[3 * k + l, j]
                        acc1 += 2.0 * Ws[k, l] * basis_data[3 * k + l, j]
                ff[0, j], ff[1, j], ff[2, j] = acc0, acc1, basis_data[10, j]
        o, c = row[BODY_OFFSET], row[BODY_JACOBIAN]
        for i in range(n):
            out[o + i] += r[i]
        write_body_blocks(Jq, ff[0], data_q, c)
        write_body_blocks(Jqd, ff[1], data_qd, c)
        write_body_blocks(Jqdd, ff[2], data_z, c)


@kernel
def actuator_length(y, yd, J, i1, i2):
    """Length ℓ = |d|, rate ℓ̇ = e·ḋ, direction e and ℓ_q = eᵀ J_d (= ℓ̇_q̇) over the local columns
    [marker i1 | marker i2] (20,) of d = y2 − y1, e = d/ℓ, J_d = [−J1 | J2]."""
    dt = y.dtype
    d, dd = y[i2] - y[i1], yd[i2] - yd[i1]
    length = np.sqrt(d[0] * d[0] + d[1] * d[1] + d[2] * d[2])
    e = d / length
    velocity = e[0] * dd[0] + e[1] * dd[1] + e[2] * dd[2]
    l_q = np.zeros(2 * N_LOCAL, dtype=dt)
    for side in range(2):
        m, s = (i1, -1.0) if side == 0 else (i2, 1.0)
        for c in range(N_LOCAL):
            l_q[side * N_LOCAL + c] = s * (e[0] * J[m, 0, c] + e[1] * J[m, 1, c] + e[2] * J[m, 2, c])
    return length, velocity, e, l_q


@kernel
def actuator_kinematics(y, yd, J, yd_q, i1, i2):
    """ℓ, ℓ̇, ℓ_q of `actuator_length` and ℓ̇_q = ḋᵀ (I − e eᵀ)/ℓ J_d + eᵀ ∂ḋ/∂q (20,)."""
    dt = y.dtype
    length, velocity, e, l_q = actuator_length(y, yd, J, i1, i2)
    pdd = (yd[i2] - yd[i1] - velocity * e) / length      # (I − e eᵀ) ḋ / ℓ
    ld_q = np.zeros(2 * N_LOCAL, dtype=dt)
    zero = np.zeros(1, dtype=dt)[0]
    for side in range(2):
        m, s = (i1, -1.0) if side == 0 else (i2, 1.0)
        for c in range(N_LOCAL):
            acc_d = zero
            for i in range(3):
                acc_d += pdd[i] * J[m, i, c] + e[i] * yd_q[m, i, c]
            ld_q[side * N_LOCAL + c] = s * acc_d
    return length, velocity, l_q, ld_q


@kernel
def actuator_length_hessian(y, J, P, UB, L, valid, i1, i2):
    """ℓ_qq = J_dᵀ (I − e eᵀ)/ℓ J_d + H_d(e) (20×20) over [marker i1 | marker i2]: H_d(e) holds
    −H_1(e) and H_2(e) (`marker_hessian`) on the diagonal blocks."""
    d = y[i2] - y[i1]
    length = np.sqrt(d[0] * d[0] + d[1] * d[1] + d[2] * d[2])
    e = d / length
    n = 2 * N_LOCAL
    Jd = np.empty((3, n), dtype=y.dtype)
    Jd[:, :N_LOCAL], Jd[:, N_LOCAL:] = -J[i1], J[i2]
    eJ = np.zeros(n, dtype=y.dtype)
    for c in range(n):
        eJ[c] = e[0] * Jd[0, c] + e[1] * Jd[1, c] + e[2] * Jd[2, c]
    H = np.empty((n, n), dtype=y.dtype)
    for a in range(n):
        for b in range(n):
            H[a, b] = (Jd[0, a] * Jd[0, b] + Jd[1, a] * Jd[1, b] + Jd[2, a] * Jd[2, b] - eJ[a] * eJ[b]) / length
    H[:N_LOCAL, :N_LOCAL] -= marker_hessian(P[i1], UB[i1], L[i1], valid[i1], e)
    H[N_LOCAL:, N_LOCAL:] += marker_hessian(P[i2], UB[i2], L[i2], valid[i2], e)
    return H


@kernel
def actuator_force(stiffness, damping, free_length, external, length, velocity):
    """Axial force of a spring–damper–actuator, positive pushing its points apart:
    F = −k(ℓ − ℓ0) − c ℓ̇ + u."""
    return -stiffness * (length - free_length) - damping * velocity + external


# Columns of the actuator table (`forces.ForceTables`): stiffness, damping, free length, external force u
ACT_STIFFNESS, ACT_DAMPING, ACT_FREE_LENGTH, ACT_EXTERNAL, ACT_COLUMNS = range(5)


@kernel
def applied_forces_add(q, y, yd, J, yd_q, P, UB, markers, forces, out, jacobian, data_q, data_qd):
    """out += −Q of every applied force (`forces.py`, a `Forces` record), scattered to the global columns `cols`
    of the markers: point forces Q = J_iᵀ F (marker point_marker[k], force point_value[k]); torques
    Q_p = Ḡ(p)ᵀ A(p)ᵀ τ on the body's Euler parameters torque_p[k] and Q_ψ = A(p)ᵀ τ on the node rotations
    torque_node[k] (−1: none); actuators Q = F ℓ_q (`actuator_force`, `actuator_length` between act_markers[k]).
    With `jacobian` also −∂Q/∂q into data_q and −∂Q/∂q̇ into data_qd, row by row over each force's columns, in
    the order of `forces.ForceTables.pattern`: point forces −H_i(F) (`marker_hessian`, 10×10); torques over
    [p | node rotations]: −(∂(Ḡᵀ t)/∂p + Ḡ(p)ᵀ ∂t/∂p) and −∂t/∂p, t = A(p)ᵀ τ; actuators (20×20 each)
    −(ℓ_q F_qᵀ + F ℓ_qq) and −ℓ_q F_q̇ᵀ with F_q = −k ℓ_q − c ℓ̇_q, F_q̇ = −c ℓ_q (`actuator_kinematics`,
    `actuator_length_hessian`)."""
    cols, point_marker, point_value = markers.cols, forces.point_marker, forces.point_value
    torque_p, torque_node, torque_value = forces.torque_p, forces.torque_node, forces.torque_value
    act_markers, act_table = forces.act_markers, forces.act_table
    cq = cqd = 0
    for k in range(len(point_marker)):
        i = point_marker[k]
        for c in range(N_LOCAL):
            acc = out[cols[i, c]]
            for d in range(3):
                acc -= J[i, d, c] * point_value[k, d]
            out[cols[i, c]] = acc
        if jacobian:
            H = marker_hessian(P[i], UB[i], markers.L[i], markers.valid[i], point_value[k])
            for r in range(N_LOCAL):
                for c in range(N_LOCAL):
                    data_q[cq] = -H[r, c]
                    cq += 1
    p = np.empty(4, dtype=q.dtype)
    for k in range(torque_p.shape[0]):
        for a in range(4):
            p[a] = q[torque_p[k, a]]
        tb = mat_t_vec(rotation_homogeneous(p), torque_value[k] + 0.0 * p[0])
        Gp = gbar(p)
        Qp = mat_t_vec(Gp, tb)
        node = torque_node[k, 0] >= 0
        for a in range(4):
            out[torque_p[k, a]] -= Qp[a]
        if node:
            for d in range(3):
                out[torque_node[k, d]] -= tb[d]
        if jacobian:
            dtb = d_rot_transpose_times(p, torque_value[k])
            Jp = gbar_transpose_jacobian(tb) + mat_t_mat(Gp, dtb)
            n = 7 if node else 4
            for r in range(n):
                for c in range(n):
                    data_q[cq] = -Jp[r, c] if r < 4 and c < 4 else (-dtb[r - 4, c] if r >= 4 and c < 4 else 0.0)
                    cq += 1
    for k in range(act_markers.shape[0]):
        i1, i2 = act_markers[k, 0], act_markers[k, 1]
        row = act_table[k]
        if jacobian:
            length, velocity, l_q, ld_q = actuator_kinematics(y, yd, J, yd_q, i1, i2)
        else:
            length, velocity, _, l_q = actuator_length(y, yd, J, i1, i2)
        F = actuator_force(row[ACT_STIFFNESS], row[ACT_DAMPING], row[ACT_FREE_LENGTH], row[ACT_EXTERNAL], length,
                           velocity)
        for c in range(N_LOCAL):
            out[cols[i1, c]] -= F * l_q[c]
            out[cols[i2, c]] -= F * l_q[N_LOCAL + c]
        if jacobian:
            l_qq = actuator_length_hessian(y, J, P, UB, markers.L, markers.valid, i1, i2)
            stiffness, damping = row[ACT_STIFFNESS], row[ACT_DAMPING]
            for r in range(2 * N_LOCAL):
                for c in range(2 * N_LOCAL):
                    F_q = -stiffness * l_q[c] - damping * ld_q[c]
                    data_q[cq] = -(l_q[r] * F_q + F * l_qq[r, c])
                    data_qd[cqd] = -(l_q[r] * (-damping * l_q[c]))
                    cq += 1
                    cqd += 1


@kernel
def extended(x, first):
    """x followed by the 7 coordinates of ground markers: [first, 0, 0, 0] (a quaternion) and 3 zeros."""
    n = len(x)
    out = np.zeros(n + 7, dtype=x.dtype)
    out[:n] = x
    out[n] = first
    return out


@kernel
def joints_and_forces(q, qd, qdd, lam, markers, joints, forces, out, jac):
    """out += F(z; q, q̇, t) of `system.System` after the bodies' part (`bodies_residual`, `bodies_jacobian`):
    −Q of the applied forces (`applied_forces_add`) on the marker jets (`marker_jets_into`) and the constraint
    rows with the forces Φ_qᵀλ (`constraint_terms_into`), on the records of the system; out has n + m entries,
    the time functions are evaluated by the caller into the records (c, ċ, c̈, offset, point and torque
    values, the actuators' external forces).  With the Jacobian when `jac` (a `Jacobian` record) holds data
    (`no_jacobian`: F only): the partials of every part written into its views.  (Two kernel calls per
    evaluation, the bodies and this: numba compiles a kernel's callees into it, so a kernel calling both
    `bodies_jacobian` and this would compile everything once more.)"""
    n = len(q)
    dt = out.dtype
    jacobian = jac.bodies_q.shape[0] > 0              # a run-time value (see `marker_jets_into`)
    y, yd, ydd, J, yd_q, ydd_q, P, UB = new_jets(len(markers.delta), dt, jacobian)
    marker_jets_into(extended(q, 1.0), extended(qd, 0.0), extended(qdd, 0.0), markers, y, yd, ydd, J, yd_q, ydd_q,
                     P, UB, jacobian)
    applied_forces_add(q, y, yd, J, yd_q, P, UB, markers, forces, out, jacobian, jac.forces_q, jac.forces_qd)
    norm_p = joints.norm_p
    nb = norm_p.shape[0]
    p_norm, pd_norm, pdd_norm = np.empty((nb, 4), dtype=dt), np.empty((nb, 4), dtype=dt), np.empty((nb, 4), dtype=dt)
    for k in range(nb):
        for i in range(4):
            p_norm[k, i], pd_norm[k, i], pdd_norm[k, i] = q[norm_p[k, i]], qd[norm_p[k, i]], qdd[norm_p[k, i]]
    constraint_rows = joints.force_rows
    forces_lam = np.empty(len(constraint_rows), dtype=dt)
    constraint_terms_into(y, yd, ydd, J, yd_q, ydd_q, P, UB, markers, joints, p_norm, pd_norm, pdd_norm, lam,
                          jacobian, out[n:], forces_lam, jac.joints_q, jac.joints_qd, jac.joints_z)
    for k in range(len(forces_lam)):
        out[constraint_rows[k]] += forces_lam[k]


@kernel
def scatter_add(out, rows, values):
    """out[rows[k]] += values[k]; repeated rows accumulate (np.add.at without its per-call cost)."""
    for k in range(len(rows)):
        out[rows[k]] += values[k]


@kernel
def weighted_scatter(out, positions, data_q, data_qd, data_z, beta, gamma):
    """out[positions[k]] += w_k for w = [β data_q, γ data_qd, data_z]: the COO data of J_q, J_q̇, J_z
    summed into S = J_z + γ' J_q̇ + β' J_q, with `out` the flat dense matrix or the CSC data array."""
    nq, nqd = len(data_q), len(data_qd)
    for k in range(nq):
        out[positions[k]] += beta * data_q[k]
    for k in range(nqd):
        out[positions[nq + k]] += gamma * data_qd[k]
    for k in range(len(data_z)):
        out[positions[nq + nqd + k]] += data_z[k]


@kernel
def scaled_correction(dz, z, n):
    """The Newton convergence measure max(max|Δq̈|/(1 + max|q̈|), max|Δλ|/(1 + max|λ|)) of a correction dz of
    z = [q̈, λ] (n accelerations)."""
    d_acc = acc = d_lam = lam = 0.0
    for i in range(n):
        d_acc, acc = max(d_acc, abs(dz[i])), max(acc, abs(z[i]))
    for i in range(n, len(z)):
        d_lam, lam = max(d_lam, abs(dz[i])), max(lam, abs(z[i]))
    return max(d_acc / (1.0 + acc), d_lam / (1.0 + lam))


@kernel
def all_finite(x):
    """Whether every entry of x is finite."""
    for v in x:
        if not np.isfinite(v):
            return False
    return True


@kernel
def newton_update(F, dz, z, n):
    """z += dz for the Newton correction dz = −S⁻¹F of z = [q̈, λ] at the residual F; returns the scaled
    correction (`scaled_correction`), or NaN (z untouched) if F or dz is not finite."""
    if not (all_finite(F) and all_finite(dz)):
        return np.nan
    for i in range(len(z)):
        z[i] += dz[i]
    return scaled_correction(dz, z, n)


@kernel
def newton_state(q_pred, qd_pred, beta_p, gamma_p, z, q, qd):
    """The state at a Newton iterate z = [q̈, λ] of generalized-α, into q, qd:
    q = q_pred + β′q̈, q̇ = q̇_pred + γ′q̈ (`integrator.GeneralizedAlpha`)."""
    for i in range(len(q_pred)):
        q[i] = q_pred[i] + beta_p * z[i]
        qd[i] = qd_pred[i] + gamma_p * z[i]


@kernel
def lu_solve_into(lu, piv, b, x):
    """x = S⁻¹ b from LAPACK getrf's factors of S: `lu` Fortran-ordered with the unit lower L below the
    diagonal and U on and above it, `piv` the 0-based row interchanges (S = P L U); forward and back
    substitution column by column, skipping zero entries as the reference BLAS dtrsv does.  (Each column
    update runs over slices from index 0, which numba compiles without wraparound checks, so that LLVM
    vectorises it: about as fast as getrs at N = 245, 3.5x faster than indexing lu[i, j].)"""
    N = len(b)
    for i in range(N):
        x[i] = b[i]
    for i in range(N):
        p = piv[i]
        if p != i:
            x[i], x[p] = x[p], x[i]
    for j in range(N):
        xj = x[j]
        if xj != 0.0:
            column, below = lu[j + 1:, j], x[j + 1:]
            for i in range(column.shape[0]):
                below[i] -= column[i] * xj
    for j in range(N - 1, -1, -1):
        if x[j] != 0.0:
            x[j] /= lu[j, j]
            xj = x[j]
            column = lu[:j, j]
            for i in range(column.shape[0]):
                x[i] -= column[i] * xj


#: what a Newton iteration leads to (`newton_verdict`)
NEWTON_CONTINUE, NEWTON_REFRESH, NEWTON_CONVERGED, NEWTON_FAILED, NEWTON_NONFINITE = 0, 1, 2, 3, 4


@kernel
def newton_verdict(errors, it, fresh, exact_wanted, reuse, tol, max_iter, slowest):
    """The rule of the generalized-α Newton iteration (`integrator.GeneralizedAlpha._newton`) after iteration
    `it` (1-based) with scaled corrections errors[:it], made with a `fresh` matrix or a kept one:
    CONVERGED if e ≤ tol (with tangents wanted, on a fresh iteration only, or at the last allowed one) or if a
    fresh iteration stagnates (e ≥ e_prev/2) below √tol; REFRESH for one more iteration with a fresh matrix if
    e ≤ tol on a kept one (tangents wanted), if a kept matrix makes e grow, without `reuse`, or if
    θ = e/e_prev > `slowest` (contracting too slowly) or, with tangents wanted, θ e ≤ tol (the expected last
    iteration); FAILED after max_iter iterations or if e > 1e3 e_1 from the 4th on; else CONTINUE."""
    err = errors[it - 1]
    previous = errors[it - 2] if it > 1 else np.inf
    converged = err <= tol
    if (converged and (fresh or not exact_wanted or it == max_iter)) or \
            (fresh and it > 1 and err >= 0.5 * previous and err <= np.sqrt(tol)):
        return NEWTON_CONVERGED
    if converged or (not fresh and it > 1 and err > previous):
        return NEWTON_REFRESH
    if it == max_iter or (it >= 4 and err > 1e3 * errors[0]):
        return NEWTON_FAILED
    if not reuse:
        return NEWTON_REFRESH
    if it > 1:
        theta = err / previous
        if theta > slowest or (exact_wanted and theta * err <= tol):
            return NEWTON_REFRESH
    return NEWTON_CONTINUE


@kernel
def modified_newton(q_pred, qd_pred, beta_p, gamma_p, z, lu, piv, errors, it, max_iter, tol, exact_wanted, slowest,
                    bodies, markers, joints, forces):
    """Newton iterations on z = [q̈, λ] with the kept factorised iteration matrix (lu, piv of getrf), from
    iteration it + 1 on, until `newton_verdict` says other than CONTINUE: each one q, q̇ = `newton_state`,
    F = `bodies_residual` + `joints_and_forces` (the system's records), z += −S⁻¹F (`newton_update`), its scaled correction into
    errors.  Returns (verdict, it); NONFINITE (z untouched) if F or the correction is not finite."""
    n, N = len(q_pred), len(z)
    q, qd, qdd, lam = np.empty(n), np.empty(n), np.empty(n), np.empty(N - n)
    F, dz = np.empty(N), np.empty(N)
    residual_only = no_jacobian_record()
    fresh, reuse = it < 0, it >= 0       # False and True as run-time values (literals: another compiled variant)
    while True:
        newton_state(q_pred, qd_pred, beta_p, gamma_p, z, q, qd)
        for i in range(n):
            qdd[i] = z[i]
        for i in range(N - n):
            lam[i] = z[n + i]
        F[:] = 0.0
        bodies_residual(q, qd, qdd, bodies, F)
        joints_and_forces(q, qd, qdd, lam, markers, joints, forces, F, residual_only)
        lu_solve_into(lu, piv, F, dz)
        for i in range(N):
            dz[i] = -dz[i]
        err = newton_update(F, dz, z, n)
        it += 1
        if err != err:
            return NEWTON_NONFINITE, it
        errors[it - 1] = err
        verdict = newton_verdict(errors, it, fresh, exact_wanted, reuse, tol, max_iter, slowest)
        if verdict != NEWTON_CONTINUE:
            return verdict, it


@kernel
def no_jacobian_record():
    """`no_jacobian(float64)` inside a kernel."""
    e = np.zeros(0)
    return Jacobian(e, e.copy(), e.copy(), e.copy(), e.copy(), e.copy(), e.copy(), e.copy())


@kernel
def von_mises(sigma, tau):
    """σ_eq = √(σ² + 3τ²), the von Mises stress of normal stress σ and shear τ (numbers or arrays): the one
    implementation of every stress output (`responses.py`)."""
    return np.sqrt(sigma * sigma + 3.0 * tau * tau)


@kernel
def stress_with_tangents(indptr, indices, s_sigma, s_tau, ds_sigma, ds_tau, qf, dqf, seq, dseq):
    """Von Mises stress at the recovery points p and its tangents in k directions, on one CSR pattern
    (indptr, indices) of S_σ, S_τ (values s_sigma, s_tau) and of their design tangents (ds_sigma, ds_tau,
    (k, nnz), zero rows for directions that leave the body's invariants unchanged):
    σ = S_σ q_f, τ = S_τ q_f, σ_eq = √(σ² + 3τ²) into seq; ∇σ = S_σ ∇q_f + ∇S_σ q_f (∇τ alike),
    ∇σ_eq = (σ∇σ + 3τ∇τ)/σ_eq (0 where σ_eq = 0) into dseq (k, P); ∇q_f = dqf (k, nf)."""
    k = dqf.shape[0]
    for p in range(len(indptr) - 1):
        sig = tau = 0.0
        for c in range(indptr[p], indptr[p + 1]):
            sig += s_sigma[c] * qf[indices[c]]
            tau += s_tau[c] * qf[indices[c]]
        e = von_mises(sig, tau)
        seq[p] = e
        for d in range(k):
            dsig = dtau = 0.0
            for c in range(indptr[p], indptr[p + 1]):
                i = indices[c]
                dsig += s_sigma[c] * dqf[d, i] + ds_sigma[d, c] * qf[i]
                dtau += s_tau[c] * dqf[d, i] + ds_tau[d, c] * qf[i]
            dseq[d, p] = (sig * dsig + 3.0 * tau * dtau) / e if e > 0.0 else 0.0
