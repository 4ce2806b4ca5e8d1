"""The compiled kernels of the time step (numba), written once for float64 and complex128.

Every function here is compiled in nopython mode on its first call for the argument types
it gets: float64 for the runs, complex128 for the complex-step Jacobian checks, so those
checks run through the very code the runs use.  All kernels live in this one file and
import nothing from the package: numba validates a cached kernel by the contents of its
own source file only, and `compiled.py` imports this file from a per-user copy named by
its content digest (never import it directly: see `compiled.py`).

* small dense algebra: `csr_times`, `mat_vec`, `mat_mat`, `mat_t_vec`, `cross`;
* Euler-parameter kinematics (`kinematics.py` explains A(p), C(p, w) and Ḡ(p)): `skew`,
  `rotation_homogeneous`, `bilinear`, `d_rot_times`, `d_rot_transpose_times`, `gbar`;
* `body_terms`: the FFRF body residual [R_R, R_p, R_f] of `bodies.py` and the terms its
  Jacobian reuses;
* `marker_jets`: y, ẏ, ÿ and their partials of every marker (`markers.py`);
* `marker_hessian`, `marker_hessians`: ∂²(f·y)/∂q² of a marker (`markers.py`);
* `joint_phi`, `constraint_terms`: Φ, Φ̇, Φ̈ of the joint equations, the constraint rows
  g, the forces Φ_qᵀλ and the Jacobian values of `joints.ConstraintSet`.
"""
import numba
import numpy as np

N_LOCAL = 10      # local columns of a marker: [R (3) | p (4) | e (3)]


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
def bilinear(p, w):
    """C(p, w) = (p0 w0 − θ_p·θ_w) I + θ_p θ_wᵀ + θ_w θ_pᵀ + p0 θ̃_w + w0 θ̃_p, the symmetric
    bilinear form with C(p, p) = A(p); ∂(A(p) v)/∂p_a = 2 C(p, e_a) v."""
    C = np.empty((3, 3), dtype=(p[:1] * w[:1]).dtype)
    s = p[0] * w[0] - p[1] * w[1] - p[2] * w[2] - p[3] * w[3]
    for i in range(3):
        for j in range(3):
            C[i, j] = p[1 + i] * w[1 + j] + w[1 + i] * p[1 + j]
        C[i, i] += s
    C[0, 1] -= p[0] * w[3] + w[0] * p[3]
    C[1, 0] += p[0] * w[3] + w[0] * p[3]
    C[0, 2] += p[0] * w[2] + w[0] * p[2]
    C[2, 0] -= p[0] * w[2] + w[0] * p[2]
    C[1, 2] -= p[0] * w[1] + w[0] * p[1]
    C[2, 1] += p[0] * w[1] + w[0] * p[1]
    return C


@kernel
def d_rot_times(p, v):
    """∂(A(p) v)/∂p (3×4) = 2 [C(p, e_a) v]_a:  2(p0 v + θ×v) and, for a = k = 1..3,
    2(−θ_k v + θ v_k + e_k (θ·v) + p0 e_k×v)."""
    D = np.empty((3, 4), dtype=(p[:1] * v[:1]).dtype)
    th_v = p[1] * v[0] + p[2] * v[1] + p[3] * v[2]
    D[0, 0] = 2.0 * (p[0] * v[0] + p[2] * v[2] - p[3] * v[1])
    D[1, 0] = 2.0 * (p[0] * v[1] + p[3] * v[0] - p[1] * v[2])
    D[2, 0] = 2.0 * (p[0] * v[2] + p[1] * v[1] - p[2] * v[0])
    for k in range(3):
        for i in range(3):
            D[i, 1 + k] = 2.0 * (p[1 + i] * v[k] - p[1 + k] * v[i])
        D[k, 1 + k] += 2.0 * th_v
    # p0 e_k × v: e_0×v = (0, −v2, v1), e_1×v = (v2, 0, −v0), e_2×v = (−v1, v0, 0)
    D[1, 1] -= 2.0 * p[0] * v[2]
    D[2, 1] += 2.0 * p[0] * v[1]
    D[0, 2] += 2.0 * p[0] * v[2]
    D[2, 2] -= 2.0 * p[0] * v[0]
    D[0, 3] -= 2.0 * p[0] * v[1]
    D[1, 3] += 2.0 * p[0] * v[0]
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


@kernel
def marker_jets(q, qd, qdd, R_idx, p_idx, e_idx, delta, y0, L, valid):
    """y, ẏ, ÿ, J, ∂ẏ/∂q, ∂ÿ/∂q, p, ū of every marker (the formulas of the module docstring) on
    the extended coordinates; columns that are not `valid` carry zeros."""
    M = len(delta)
    zero = 0.0 * q[0]
    y, yd, ydd, P, UB = (np.zeros((M, 3)) + zero, np.zeros((M, 3)) + zero, np.zeros((M, 3)) + zero,
                         np.zeros((M, 4)) + zero, np.zeros((M, 3)) + zero)
    J, yd_q, ydd_q = (np.zeros((M, 3, N_LOCAL)) + zero, np.zeros((M, 3, N_LOCAL)) + zero,
                      np.zeros((M, 3, N_LOCAL)) + zero)
    for m in range(M):
        p, pd, pdd = q[p_idx[m]], qd[p_idx[m]], qdd[p_idx[m]]
        Lm = L[m] + zero
        ub = y0[m] + mat_vec(Lm, q[e_idx[m]])
        ud, udd = mat_vec(Lm, qd[e_idx[m]]), mat_vec(Lm, qdd[e_idx[m]])
        A = rotation_homogeneous(p)
        B_pd, B_pdd, A_pd = bilinear(p, pd), bilinear(p, pdd), bilinear(pd, pd)
        d = delta[m]
        y[m] = d * q[R_idx[m]] + mat_vec(A, ub)
        yd[m] = d * qd[R_idx[m]] + 2.0 * mat_vec(B_pd, ub) + mat_vec(A, ud)
        ydd[m] = (d * qdd[R_idx[m]] + 2.0 * mat_vec(B_pdd, ub) + 2.0 * mat_vec(A_pd, ub)
                  + 4.0 * mat_vec(B_pd, ud) + mat_vec(A, udd))
        P[m], UB[m] = p, ub
        J[m, :, 0:3] = d * np.eye(3)
        J[m, :, 3:7] = d_rot_times(p, ub)
        J[m, :, 7:10] = mat_mat(A, Lm)
        yd_q[m, :, 3:7] = d_rot_times(pd, ub) + d_rot_times(p, ud)
        yd_q[m, :, 7:10] = 2.0 * mat_mat(B_pd, Lm)
        ydd_q[m, :, 3:7] = d_rot_times(pdd, ub) + 2.0 * d_rot_times(pd, ud) + d_rot_times(p, udd)
        ydd_q[m, :, 7:10] = mat_mat(2.0 * B_pdd + 2.0 * A_pd, Lm)
        for c in range(N_LOCAL):
            if not valid[m, c]:
                J[m, :, c] = zero
                yd_q[m, :, c] = zero
                ydd_q[m, :, c] = zero
    return y, yd, ydd, J, yd_q, ydd_q, P, UB


@kernel
def marker_hessian(p, ub, L, valid, f):
    """∂²(f·y)/∂q² (10×10) of one marker y = δR + A(p) ū, ū = y0 + L e, over its local columns.
    ∂(A v)/∂p = D(p, v) (`d_rot_times`) is linear in p and in v, so
    H_pp[a, b] = Σ_i f_i D(e_b, ū)[i, a] and H_pe[a, k] = Σ_i f_i D(p, L[:, k])[i, a];
    the R rows and columns are zero, columns that are not `valid` carry zeros."""
    H = np.zeros((N_LOCAL, N_LOCAL), dtype=(p[:1] * f[:1]).dtype)
    e = np.zeros(4, dtype=p.dtype)
    for b in range(4):
        e[:] = 0.0
        e[b] = 1.0
        H[3:7, 3 + b] = mat_t_vec(d_rot_times(e, ub), f)
    Lt = L.T.copy()
    for k in range(3):
        Hpe = mat_t_vec(d_rot_times(p, Lt[k]), f)
        H[3:7, 7 + k] = Hpe
        H[7 + k, 3:7] = Hpe
    for i in range(N_LOCAL):
        for j in range(N_LOCAL):
            if not (valid[i] and valid[j]):
                H[i, j] = 0.0
    return H


@kernel
def marker_hessians(P, UB, L, valid, which, F):
    """`marker_hessian` of markers `which` (T,) with vectors F (T, 3): (T, 10, 10)."""
    H = np.empty((len(which), N_LOCAL, N_LOCAL), dtype=(P[:1, :1] * F[:1, :1]).dtype)
    for t in range(len(which)):
        m = which[t]
        H[t] = marker_hessian(P[m], UB[m], L[m], valid[m], F[t])
    return H


@kernel
def joint_phi(y, yd, ydd, eq, a, b, c, cd, cdd, offset):
    """Φ, Φ̇, Φ̈ (3, mj) of the equations Φ_k = Σ_{t: eq_t = k} c_t D_t + c0_k with D_t = y_a·y_b
    (a, b: marker of each term t): Ḋ = ẏ_a·y_b + y_a·ẏ_b, D̈ = ÿ_a·y_b + 2 ẏ_a·ẏ_b + y_a·ÿ_b;
    `offset` holds c0, ċ0, c̈0."""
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
def constraint_terms(y, yd, ydd, J, yd_q, ydd_q, P, UB, L, valid, eq, a, b, c, cd, cdd, offset,
                     p_norm, pd_norm, pdd_norm, lam, alpha, beta, jacobian):
    """The constraint rows g = Φ̈ + 2αΦ̇ + β²Φ (joint equations of `joint_phi`, then the
    normalisations Φ = p·p − 1 of every body), the forces Φ_qᵀλ and, with `jacobian`, the values
    of ∂g/∂q, ∂g/∂q̇, ∂g/∂z, ∂(Φ_qᵀλ)/∂q in the order of `joints.ConstraintSet` (its docstring).

    Per term t and side s (o the other marker): D_q = y_oᵀ J_s, Ḋ_q = y_oᵀ ẏ_q,s + ẏ_oᵀ J_s,
    D̈_q = y_oᵀ ÿ_q,s + ÿ_oᵀ J_s + 2 ẏ_oᵀ ẏ_q,s, ∂D̈/∂q̇ = 2 Ḋ_q; Φ_q = c D_q;
    ∂²D/∂q² = J_aᵀ J_b + J_bᵀ J_a + H_a(y_b) + H_b(y_a), weighted by λ c."""
    T, mj, nb = len(eq), offset.shape[1], p_norm.shape[0]
    dt = y.dtype
    zero = np.zeros(1, dtype=dt)[0]
    phi = joint_phi(y, yd, ydd, eq, a, b, c, cd, cdd, offset)
    g = np.empty(mj + nb, dtype=dt)
    bb = beta * beta
    for k in range(mj):
        g[k] = phi[2, k] + 2.0 * alpha * phi[1, k] + bb * phi[0, k]
    forces = np.empty(2 * T * N_LOCAL + 4 * nb, dtype=dt)
    n_q, n_qd, n_z = (2 * T * N_LOCAL + 4 * T * N_LOCAL * N_LOCAL + 8 * nb, 2 * T * N_LOCAL + 4 * nb,
                      4 * T * N_LOCAL + 8 * nb)
    if not jacobian:
        n_q, n_qd, n_z = 0, 0, 0
    vq, vqd, vz = np.empty(n_q, dtype=dt), np.empty(n_qd, dtype=dt), np.empty(n_z, dtype=dt)
    for side in range(2):
        for t in range(T):
            s, o = (a[t], b[t]) if side == 0 else (b[t], a[t])
            lt = lam[eq[t]]
            base = (side * T + t) * N_LOCAL
            for j in range(N_LOCAL):
                D_q, Dd_q, Ddd_q = zero, zero, zero
                for i in range(3):
                    D_q += y[o, i] * J[s, i, j]
                    Dd_q += y[o, i] * yd_q[s, i, j] + yd[o, i] * J[s, i, j]
                    Ddd_q += y[o, i] * ydd_q[s, i, j] + ydd[o, i] * J[s, i, j] + 2.0 * yd[o, i] * yd_q[s, i, j]
                phi_q = c[t] * D_q
                forces[base + j] = lt * phi_q
                if jacobian:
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
    return g, forces, vq, vqd, vz
