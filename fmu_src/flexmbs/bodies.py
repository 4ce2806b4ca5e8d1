"""FFRF bodies: equations of motion in residual form and their exact Jacobians.

Coordinates of a body: R (3, global), Euler parameters p (4), elastic q_f (nf, body
frame).  A rigid body is the same object with nf = 0.  With ω = Ḡ(p)ṗ, ω̇ = Ḡ(p)p̈,
the body-frame field ū = ū0 + S q_f and the invariants of `invariants.py`
(St = I1 + S̄ q_f, Π_kl = ∫ρ ū_k ū_l, G_kl = ∫ρ S_kᵀ ū_l = h_kl + S_kl q_f,
Γ_kl = G_kl·q̇_f, T_kl = G_kl·q̈_f, I_θθ = tr(Π) I − Π + J0), virtual power gives

  translation (global)  R_R = m R̈ + A[ω̇×St + ω×(ω×St) + 2ω×S̄q̇_f + S̄q̈_f] − m g
  rotation (body)       Rot = St×g_b + I_θθ ω̇ + ω×I_θθ ω + 2(tr Γ ω − Γ ω) + ω×J1 q̇_f
                              + ε:T + J1 q̈_f ,       R_p = Ḡ(p)ᵀ Rot
  elastic               R_f = S̄ᵀ g_b + Σ_kl W_kl G_kl + 2 Σ_kl ω̃_kl S_kl q̇_f + M_ff q̈_f
                              + J1ᵀ ω̇ + K q_f + D q̇_f

with g_b = Aᵀ(R̈ − g), W = ω̇̃ + ω̃ω̃, (ε:T)_i = Σ ε_ijk T_kj and Rayleigh damping
D = a M_ff + b K.  With geometric (stress) stiffening on, every element gets the
geometric stiffness of its current axial force: R_f += Σ_e N_e(q_e) K_G,e q_e with
N_e = a_e·q_e (a_e = EA/L times the axial strain of element e) and K_G,e the geometric
stiffness per unit force; the Jacobian gets Σ_e [N_e K_G,e + K_G,e q_e a_eᵀ].  The
axial force follows the elastic axial coordinates, so the centrifugal tension of a
spinning beam stiffens its bending (Southwell).  The term ½(q_eᵀK_G,e q_e) a_e that
would make the force a potential is left out on purpose: with the linear axial
interpolation it locks (spurious membrane tension under large deflection; the
spin-up beam then fails to converge at t = 1.45 s), so the option is not exactly
energy-conserving.  This is M q̈ − Q_v − Q_e + K q + D q̇ of eq. (1) written out; it is
linear in the invariants, so `residual(dI, ...)` with invariant tangents dI is the
design pseudo-load of eq. (3).
"""
from typing import NamedTuple

import numpy as np
import scipy.sparse as sp

from .compiled import kernels
from .kinematics import cross, d_rot_transpose_times, d_rot_times, gbar, gbar_transpose_jacobian, skew
from .numerics import sum_by
from .reduction import interface_columns

EPS = np.zeros((3, 3, 3))
EPS[0, 1, 2] = EPS[1, 2, 0] = EPS[2, 0, 1] = 1.0
EPS[0, 2, 1] = EPS[2, 1, 0] = EPS[1, 0, 2] = -1.0
I3 = np.eye(3)


EPS9 = EPS.reshape(3, 9)                       # ε_i,(jk)
EPS_T9 = np.transpose(EPS, (0, 2, 1)).reshape(3, 9)   # ε_i,(kj)


def _vec_eps(T):
    """(ε:T)_i = Σ_jk ε_ijk T_kj."""
    return EPS_T9 @ T.ravel()


def _contract(c, G):
    """Σ_kl c[i, k, l] G[k, l, :] for c (3, 3, 3), G (3, 3, nf) -> (3, nf)."""
    return c.reshape(3, 9) @ G.reshape(9, -1)


class BodyTerms(NamedTuple):
    """Output of `kernels.body_terms`: the residual r and the terms its Jacobian reuses."""
    r: np.ndarray
    A: np.ndarray
    Gp: np.ndarray
    w: np.ndarray
    wd: np.ndarray
    gb: np.ndarray
    G: np.ndarray        # G_kl (3, 3, nf)
    Sqd: np.ndarray      # S_kl q̇_f (3, 3, nf)
    Sqdd: np.ndarray     # S_kl q̈_f (3, 3, nf)
    St: np.ndarray
    Std: np.ndarray      # S̄ q̇_f
    Ith: np.ndarray
    Gam: np.ndarray
    J1qd: np.ndarray
    a_c: np.ndarray      # body-frame acceleration term of R_R: R_R = m(R̈ − g) + A a_c
    rot: np.ndarray      # Rot, R_p = Ḡᵀ Rot
    W: np.ndarray        # ω̇̃ + ω̃ω̃


class Body:
    """A floating-frame body; `inv` are its invariants, `offset` its first global coordinate."""

    def __init__(self, name, inv, offset, gravity=(0.0, 0.0, -9.81), rayleigh=(0.0, 0.0),
                 mesh=None, reference_node=None, elastic_map=None, geometric_stiffening=False, basis=None):
        self.name = name
        self.nf = inv.nf
        self.n = 7 + self.nf
        self.offset = offset
        self.R_idx = np.arange(offset, offset + 3)
        self.p_idx = np.arange(offset + 3, offset + 7)
        self.f_idx = np.arange(offset + 7, offset + 7 + self.nf)
        self.idx = np.arange(offset, offset + self.n)
        self.gravity = np.asarray(gravity, dtype=float)
        self.rayleigh = tuple(float(c) for c in rayleigh)
        self.mesh, self.reference_node = mesh, reference_node
        self.elastic_map = elastic_map          # full FE DOF -> global coordinate index (-1: clamped or interior)
        self.basis = basis                      # reduced body: u = basis q_f over the FE DOFs (reduction.py)
        self.geometric_stiffening = bool(geometric_stiffening) and self.nf > 0
        self._edofs = None
        if self.geometric_stiffening:
            emap = elastic_map[mesh.element_dofs]
            self._edofs = np.where(emap >= 0, emap - (offset + 7), self.nf)     # slot nf: clamped DOF
        self._basis = self._sparse_basis(inv) if self.nf else None
        self.inv = inv.for_compute()
        if self.nf:
            full = np.arange(mesh.n_dof)
            emap = elastic_map[full[full % 6 < 3]]
            self.translation_idx = emap[emap >= 0]            # global indices of nodal translations
            self.extent = float(np.max(np.ptp(mesh.nodes, axis=0)))

    @property
    def is_flexible(self):
        return self.nf > 0

    def node_elastic_idx(self, node, rotations=False):
        """Global indices of a node's 3 translations (or rotations); None at the reference node.
        On a reduced body they are read through the node's rows of the basis, which must be unit
        rows (an interface node of the Craig–Bampton basis)."""
        dofs = np.arange(self.mesh.n_dof)[self.mesh.node_dofs(node)]
        sel = dofs[3:6] if rotations else dofs[0:3]
        if self.basis is not None:
            cols = interface_columns(self.basis[sel])
            if cols is None:
                raise ValueError(f"node {node} of reduced body '{self.name}' is not one of its interface nodes")
            return None if np.all(cols < 0) else self.offset + 7 + cols
        gi = self.elastic_map[sel]
        if np.all(gi < 0):
            return None
        return gi

    # ----------------------------------------------------------------------------- sparse block
    def _sparse_basis(self, inv):
        """Union pattern of S_kl, K, M_ff (and full element blocks with geometric stiffening) and
        each matrix's data on it (11 × nnz)."""
        nf = self.nf
        mats = [inv.S[(3 * k + l) * nf:(3 * k + l + 1) * nf] for k in range(3) for l in range(3)] + [inv.K, inv.Mff]
        pattern = sum(abs(m) for m in mats).tocsr()
        if self.geometric_stiffening:
            r, c, ok = self._element_pairs()
            pattern = (pattern + sp.csr_matrix((np.ones(ok.sum()), (r[ok], c[ok])), shape=(nf, nf))).tocsr()
        pattern.sort_indices()
        rows = np.repeat(np.arange(nf), np.diff(pattern.indptr))
        keys = rows * nf + pattern.indices
        data = np.zeros((len(mats), len(keys)))
        for i, m in enumerate(mats):
            c = sp.coo_matrix(m)
            data[i, np.searchsorted(keys, c.row * nf + c.col)] += c.data
        if self.geometric_stiffening:
            r, c, ok = self._element_pairs()
            self._geo_pos, self._geo_ok = np.searchsorted(keys, r[ok] * nf + c[ok]), ok
        return rows, pattern.indices.copy(), data

    def _element_pairs(self):
        """Reduced row/column of every (element, i, j) DOF pair and whether both are elastic."""
        e = self._edofs
        r, c = np.repeat(e[:, :, None], 12, axis=2).ravel(), np.repeat(e[:, None, :], 12, axis=1).ravel()
        return r, c, (r < self.nf) & (c < self.nf)

    def _geometric(self, inv, qf):
        """Element quantities of the second-order strain: q_e, N_e, g_e = K_G,e q_e, s_e = q_eᵀ g_e."""
        Q = np.append(qf, 0.0)[self._edofs]
        g = (self.inv.Kg @ Q[:, :, None])[:, :, 0]        # K_G is section-free: never a design tangent
        return Q, np.sum(inv.axial * Q, axis=1), g, np.sum(Q * g, axis=1)

    def _geometric_force(self, inv, qf):
        """Σ_e N_e K_G,e q_e scattered to the elastic coordinates."""
        _, N, g, _ = self._geometric(inv, qf)
        return sum_by(self._edofs.ravel(), (N[:, None] * g).ravel(), self.nf + 1)[:self.nf]

    # ----------------------------------------------------------------------------- residual
    def motion(self, q, qd, qdd):
        """The body's slices of (q, q̇, q̈), in one common dtype: the kernel's state arguments."""
        dt = np.result_type(q, qd, qdd)
        return tuple(np.ascontiguousarray(x[idx], dtype=dt) for x, idx in
                     ((qdd, self.R_idx), (q, self.p_idx), (qd, self.p_idx), (qdd, self.p_idx),
                      (q, self.f_idx), (qd, self.f_idx), (qdd, self.f_idx)))

    def terms(self, inv, q, qd, qdd, motion=None):
        """`BodyTerms` (residual and the terms the Jacobian reuses) from the compiled kernel."""
        state = self.motion(q, qd, qdd) if motion is None else motion
        a, b = self.rayleigh
        out = BodyTerms(*kernels.body_terms(*state, self.gravity, *inv.kernel_arrays(), a, b))
        if self.geometric_stiffening:
            out.r[7:] += self._geometric_force(inv, state[4])
        return out

    def residual(self, inv, q, qd, qdd, motion=None):
        """Body residual [R_R, R_p, R_f] (linear in `inv`); `motion` reuses `motion(q, q̇, q̈)`."""
        return self.terms(inv, q, qd, qdd, motion).r

    # ----------------------------------------------------------------------------- Jacobian
    def residual_and_jacobian(self, q, qd, qdd):
        """Residual and its exact partials w.r.t. q, q̇, q̈ of the body's own coordinates.

        Returns r, (Jq, Jqd, Jqdd) as dense `n × n` arrays whose elastic–elastic
        block is zero, and that block's data (3 × nnz) on the pattern of `_sparse_basis`.
        """
        inv = self.inv
        Rdd, p, pd, pdd, qf, _, _ = self.motion(q, qd, qdd)
        t = self.terms(inv, q, qd, qdd)
        r = t.r
        n, nf = self.n, self.nf
        A, Gp, w, wd, St = t.A, t.Gp, t.w, t.wd, t.St
        Wp, Wdp = -gbar(pd), -gbar(pdd)           # ∂ω/∂p, ∂ω̇/∂p
        dgb_dp = d_rot_transpose_times(p, Rdd - self.gravity)
        Jq, Jqd, Jqdd = (np.zeros((n, n)) for _ in range(3))
        R, P, F = slice(0, 3), slice(3, 7), slice(7, n)

        # translation
        a_c, rot, W = t.a_c, t.rot, t.W
        da_dw = (w @ St) * I3 + np.outer(w, St) - 2.0 * np.outer(St, w) - 2.0 * skew(t.Std)
        da_dwd = -skew(St)
        Jqdd[R, R] = inv.m * I3
        Jq[R, P] = d_rot_times(p, a_c) + A @ (da_dw @ Wp + da_dwd @ Wdp)
        Jqd[R, P] = A @ da_dw @ Gp
        Jqdd[R, P] = A @ da_dwd @ Gp
        if nf:
            Jq[R, F] = A @ W @ inv.Sbar
            Jqd[R, F] = 2.0 * A @ skew(w) @ inv.Sbar
            Jqdd[R, F] = A @ inv.Sbar

        # rotation, projected by Ḡᵀ
        Ith, Gam, G = t.Ith, t.Gam, t.G
        drot_dw = skew(w) @ Ith - skew(Ith @ w) + 2.0 * (np.trace(Gam) * I3 - Gam) - skew(t.J1qd)
        StT = skew(St)
        Jqdd[P, R] = Gp.T @ StT @ A.T
        Jq[P, P] = Gp.T @ (StT @ dgb_dp + drot_dw @ Wp + Ith @ Wdp) + gbar_transpose_jacobian(rot)
        Jqd[P, P] = Gp.T @ drot_dw @ Gp
        Jqdd[P, P] = Gp.T @ Ith @ Gp
        if nf:
            cPi = (np.einsum('kl,i->ikl', I3, wd) - np.einsum('ik,l->ikl', I3, wd)
                   - np.einsum('l,ik->ikl', w, skew(w)))      # ∂Rot_i/∂Π_kl ; (ω×e_k)_i = ω̃_ik
            cGam = 2.0 * (np.einsum('kl,i->ikl', I3, w) - np.einsum('ik,l->ikl', I3, w))
            cT = np.transpose(EPS, (0, 2, 1))                  # ∂(ε:T)_i/∂T_kl = ε_ilk
            Sqd_t = np.transpose(t.Sqd, (1, 0, 2))
            Sqdd_t = np.transpose(t.Sqdd, (1, 0, 2))
            drot_dq = (-skew(t.gb) @ inv.Sbar + _contract(cPi, G + np.transpose(G, (1, 0, 2)))
                       + _contract(cGam, Sqd_t) + _contract(cT, Sqdd_t))
            Jq[P, F] = Gp.T @ drot_dq
            Jqd[P, F] = Gp.T @ (_contract(cGam, G) + skew(w) @ inv.J1)
            Jqdd[P, F] = Gp.T @ (_contract(cT, G) + inv.J1)

            # elastic rows
            drf_dwd = -(EPS9 @ G.reshape(9, -1)).T + inv.J1.T
            drf_dw = (np.einsum('mln,l->nm', G, w) + np.einsum('kmn,k->nm', G, w)
                      - 2.0 * np.outer(G[0, 0] + G[1, 1] + G[2, 2], w)
                      - 2.0 * (EPS9 @ t.Sqd.reshape(9, -1)).T)
            Jqdd[F, R] = inv.Sbar.T @ A.T
            Jq[F, P] = inv.Sbar.T @ dgb_dp + drf_dw @ Wp + drf_dwd @ Wdp
            Jqd[F, P] = drf_dw @ Gp
            Jqdd[F, P] = drf_dwd @ Gp
            a, b = self.rayleigh
            coef = np.zeros((3, 11))
            coef[0, :9] = W.ravel()
            coef[0, 9] = 1.0
            coef[1, :9] = 2.0 * skew(w).ravel()
            coef[1, 9], coef[1, 10] = b, a
            coef[2, 10] = 1.0
            ff = coef @ self._basis[2]
            if self.geometric_stiffening:
                _, N, g, _ = self._geometric(inv, qf)
                ax = inv.axial
                He = N[:, None, None] * inv.Kg + g[:, :, None] * ax[:, None, :]
                ff[0] += np.bincount(self._geo_pos, He.ravel()[self._geo_ok], ff.shape[1])
        else:
            ff = None
        return r, (Jq, Jqd, Jqdd), ff

    # ----------------------------------------------------------------------------- outputs
    def _velocity_terms(self, q, qd):
        """Terms at q̈ = 0 and Ω_q = ε:Γ + J1 q̇_f (= I_θf q̇_f)."""
        t = self.terms(self.inv, q, qd, np.zeros_like(qd))
        return t, _vec_eps(t.Gam) + self.inv.J1 @ qd[self.f_idx]

    def energy(self, q, qd):
        """(kinetic, gravitational, elastic) energy [J]:
        T = ½ m Ṙ² + Ṙ·A(ω×St + S̄q̇_f) + ½ ω·I_θθ ω + ω·I_θf q̇_f + ½ q̇_fᵀ M_ff q̇_f,
        V_g = −g·(m R + A St), V_e = ½ q_fᵀ K q_f."""
        inv = self.inv
        t, Iqf = self._velocity_terms(q, qd)
        Rd, w, qf, qfd = qd[self.R_idx], t.w, q[self.f_idx], qd[self.f_idx]
        kin = (0.5 * inv.m * Rd @ Rd + Rd @ (t.A @ (cross(w, t.St) + t.Std)) + 0.5 * w @ t.Ith @ w
               + w @ Iqf + 0.5 * qfd @ (inv.Mff @ qfd))
        grav = -self.gravity @ (inv.m * q[self.R_idx] + t.A @ t.St)
        elastic = 0.5 * qf @ (inv.K @ qf)
        if self.geometric_stiffening:            # ½ Σ N_e s_e: the work of the axial forces (approximate)
            _, N, _, s = self._geometric(inv, qf)
            elastic += 0.5 * N @ s
        return kin, grav, elastic

    def momentum(self, q, qd):
        """Linear momentum P = m Ṙ + A(ω×St + S̄q̇_f) and angular momentum about the global
        origin H = R×P + A[St×AᵀṘ + I_θθ ω + I_θf q̇_f] (global)."""
        inv = self.inv
        t, Iqf = self._velocity_terms(q, qd)
        A, Rd, w, St = t.A, qd[self.R_idx], t.w, t.St
        P = inv.m * Rd + A @ (cross(w, St) + t.Std)
        H = cross(q[self.R_idx], P) + A @ (cross(St, A.T @ Rd) + t.Ith @ w + Iqf)
        return P, H

    def stresses(self, inv, q):
        """Normal and torsional shear stress at every recovery point [Pa]."""
        qf = q[self.f_idx]
        return inv.S_sigma @ qf, inv.S_tau @ qf
