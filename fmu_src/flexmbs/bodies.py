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
energy-conserving.  On a Craig–Bampton reduced body (q_f = η, u_e = Φ_e η) the same terms
run with K̄_G,e = Φ_eᵀK_G,eΦ_e and ā_e = Φ_eᵀa_e over all of η (`reduction.reduce_invariants`).
This is M q̈ − Q_v − Q_e + K q + D q̇ of eq. (1) written out; it is linear in the
invariants, so `residual(dI, ...)` with invariant tangents dI is the design pseudo-load
of eq. (3).
"""
from typing import NamedTuple

import numpy as np
import scipy.sparse as sp

from .compiled import kernels
from .numerics import sum_by
from .reduction import interface_columns

EPS_T9 = np.transpose(kernels.levi_civita(), (0, 2, 1)).reshape(3, 9)   # ε_i,(kj)


def _vec_eps(T):
    """(ε:T)_i = Σ_jk ε_ijk T_kj."""
    return EPS_T9 @ T.ravel()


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
        self._motion_n = None                   # `motion`'s gather indices are built for this len(q)
        if self.geometric_stiffening and basis is None:
            emap = elastic_map[mesh.element_dofs]
            self._edofs = np.where(emap >= 0, emap - (offset + 7), self.nf)     # slot nf: clamped DOF
        elif self.geometric_stiffening:          # reduced: K̄_G,e = Φ_eᵀK_G,eΦ_e acts on every η
            self._edofs = np.tile(np.arange(self.nf), (len(mesh.elements), 1))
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
        rows (boundary coordinates of the Craig–Bampton basis: `scene.Scene._interfaces`)."""
        dofs = np.arange(self.mesh.n_dof)[self.mesh.node_dofs(node)]
        sel = dofs[3:6] if rotations else dofs[0:3]
        if self.basis is not None:
            cols = interface_columns(self.basis[sel])
            if cols is None:
                kind = 'rotations' if rotations else 'translations'
                raise ValueError(f"node {node} of reduced body '{self.name}': its {kind} are not coordinates of the "
                                 f"reduction (a joint, actuator end, force or output at the node keeps them)")
            return None if np.all(cols < 0) else self.offset + 7 + cols
        gi = self.elastic_map[sel]
        if np.all(gi < 0):
            return None
        return gi

    # ----------------------------------------------------------------------------- sparse block
    @property
    def elastic_pattern(self):
        """(rows, cols) of the elastic–elastic Jacobian block's entries, in elastic coordinates."""
        rows, cols, _ = self._basis
        return rows, cols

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
        e, width = self._edofs, self._edofs.shape[1]
        r, c = np.repeat(e[:, :, None], width, axis=2).ravel(), np.repeat(e[:, None, :], width, axis=1).ravel()
        return r, c, (r < self.nf) & (c < self.nf)

    def _geometric(self, inv, qf):
        """Element quantities of the second-order strain: q_e, N_e = a_e·q_e (a_e from `inv`),
        g_e = K_G,e q_e, s_e = q_eᵀ g_e (K_G,e of the body's own invariants)."""
        Q = np.append(qf, 0.0)[self._edofs]
        g = (self.inv.Kg @ Q[:, :, None])[:, :, 0]
        return Q, np.sum(inv.axial * Q, axis=1), g, np.sum(Q * g, axis=1)

    def _geometric_force(self, inv, qf):
        """Σ_e N_e K_G,e q_e scattered to the elastic coordinates.  With invariant tangents `inv`
        (anything but the body's own invariants) the tangent of this force, which is bilinear in
        (a_e, K_G,e): Σ_e (dN_e K_G,e + N_e dK_G,e) q_e.  dK_G,e = 0 on a nodal body (K_G is
        section-free); on a reduced one K̄_G,e = Φ_eᵀK_G,eΦ_e moves with the basis."""
        Q, N, g, _ = self._geometric(inv, qf)
        force = N[:, None] * g
        if inv is not self.inv and self.basis is not None:
            force += np.sum(self.inv.axial * Q, axis=1)[:, None] * (inv.Kg @ Q[:, :, None])[:, :, 0]
        return sum_by(self._edofs.ravel(), force.ravel(), self.nf + 1)[:self.nf]

    # ----------------------------------------------------------------------------- residual
    def motion(self, q, qd, qdd):
        """The body's slices of (q, q̇, q̈), in one common dtype: the kernel's state arguments
        (R̈, p, ṗ, p̈, q_f, q̇_f, q̈_f; one gather from [q; q̇; q̈], then contiguous views)."""
        n = len(q)
        if self._motion_n != n:
            picks = (2 * n + self.R_idx, self.p_idx, n + self.p_idx, 2 * n + self.p_idx,
                     self.f_idx, n + self.f_idx, 2 * n + self.f_idx)
            self._motion_gather = np.concatenate(picks)
            ends = np.cumsum([len(x) for x in picks])
            self._motion_slices = [slice(e - len(x), e) for e, x in zip(ends, picks)]
            self._motion_n = n
        x = np.concatenate([q, qd, qdd])[self._motion_gather]
        return tuple(x[s] for s in self._motion_slices)

    def _kernel_arguments(self, inv, state):
        a, b = self.rayleigh
        return (*state, self.gravity, *inv.kernel_arrays(), a, b)

    def packed_fields(self, inv):
        """The body's fields with invariants `inv` as `kernels.body_arguments` reads them, by table column
        (`BodySet`); the elastic block's data on its pattern are the body's own (the Jacobian is taken with
        them only)."""
        k = kernels
        m, I1, Sbar, P0, h, S_data, S_ind, S_ptr, M_data, M_ind, M_ptr, K_data, K_ind, K_ptr, J0, J1 = \
            inv.kernel_arrays()
        basis_data = self._basis[2] if self.nf else np.zeros((11, 0))
        floats = {k.GRAVITY: self.gravity, k.RAYLEIGH: self.rayleigh, k.MASS: m, k.I1: I1, k.P0: P0, k.J0: J0,
                  k.SBAR: Sbar, k.H: h, k.J1: J1, k.S_DATA: S_data, k.M_DATA: M_data, k.K_DATA: K_data,
                  k.BASIS_DATA: basis_data}
        indices = {k.S_IND: S_ind, k.S_PTR: S_ptr, k.M_IND: M_ind, k.M_PTR: M_ptr, k.K_IND: K_ind, k.K_PTR: K_ptr}
        return floats, indices

    def _add_geometric_force(self, inv, state, r):
        if self.geometric_stiffening:
            r[7:] += self._geometric_force(inv, state[4])
        return r

    def geometric_stiffness_data(self, qf):
        """∂(Σ_e N_e K_G,e q_e)/∂q_f = Σ_e [N_e K_G,e + K_G,e q_e a_eᵀ] on the elastic pattern (nnz,)."""
        inv = self.inv
        _, N, g, _ = self._geometric(inv, qf)
        He = N[:, None, None] * inv.Kg + g[:, :, None] * inv.axial[:, None, :]
        return np.bincount(self._geo_pos, He.ravel()[self._geo_ok], self._basis[2].shape[1])

    def terms(self, inv, q, qd, qdd):
        """`BodyTerms` (residual and the terms the Jacobian reuses) from the compiled kernel."""
        state = self.motion(q, qd, qdd)
        out = BodyTerms(*kernels.body_terms(*self._kernel_arguments(inv, state)))
        self._add_geometric_force(inv, state, out.r)
        return out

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
        kin = (0.5 * inv.m * Rd @ Rd + Rd @ (t.A @ (kernels.cross(w, t.St) + t.Std)) + 0.5 * w @ t.Ith @ w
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
        P = inv.m * Rd + A @ (kernels.cross(w, St) + t.Std)
        H = kernels.cross(q[self.R_idx], P) + A @ (kernels.cross(St, A.T @ Rd) + t.Ith @ w + Iqf)
        return P, H

    def stresses(self, inv, q):
        """Normal and torsional shear stress at every recovery point [Pa]."""
        qf = q[self.f_idx]
        return inv.S_sigma @ qf, inv.S_tau @ qf


def common_state(q, qd, qdd):
    """q, q̇, q̈ C-contiguous and of one dtype, as the kernels of `BodySet` take them."""
    dt = np.result_type(q, qd, qdd)
    return tuple(np.ascontiguousarray(x, dtype=dt) for x in (q, qd, qdd))


def _pack(fields, first, end, row, parts, start):
    """Append fields[first], …, fields[end − 1] (flattened) to `parts`, starting at `start`; row[c] = where field c
    starts, row[end] = where the last one ends."""
    for column in range(first, end):
        part = np.ravel(fields[column])
        row[column] = start
        parts.append(part)
        start += part.size
    row[end] = start
    return start


class BodySet:
    """All bodies of a system, evaluated by one kernel call per residual (`kernels.bodies_residual`,
    `kernels.bodies_jacobian`: loops over the bodies; a `Body` alone is a `BodySet` of one).  Every body's
    fields (`Body.packed_fields`) are packed into one float and one index array; row b of `table` says where
    body b's fields start (the columns of `kernels.body_arguments`); the three form the `kernels.Bodies` record
    `record`.  Geometric stiffening is added per body afterwards, in numpy.

    The Jacobian data of all bodies come as one array per kind (∂/∂q, ∂/∂q̇, ∂/∂q̈) on one pattern: per body
    the reference rows × all its columns, the elastic rows × the reference columns, the elastic–elastic
    entries (`Body.elastic_pattern`)."""

    def __init__(self, bodies, invariants=None):
        self.bodies = list(bodies)
        self.invariants = [b.inv for b in self.bodies] if invariants is None else list(invariants)
        k = kernels
        self.table = np.zeros((len(self.bodies), k.BODY_COLUMNS), dtype=np.int64)
        floats, indices, rows, cols = [], [], [], []
        n_floats = n_indices = size = 0
        self._geometric = []                    # (body, invariants, where its elastic–elastic data start)
        for body, inv, row in zip(self.bodies, self.invariants, self.table):
            row[k.BODY_OFFSET], row[k.BODY_NF], row[k.BODY_JACOBIAN] = body.offset, body.nf, size
            fl, ix = body.packed_fields(inv)
            n_floats = _pack(fl, k.GRAVITY, k.FLOATS_END, row, floats, n_floats)
            n_indices = _pack(ix, k.S_IND, k.INDICES_END, row, indices, n_indices)
            idx = body.idx
            ref, el = idx[:7], idx[7:]
            blocks = [np.meshgrid(ref, idx, indexing='ij'), np.meshgrid(el, ref, indexing='ij')]
            if body.nf:
                er, ec = body.elastic_pattern
                blocks.append((el[er], el[ec]))
            for r, c in blocks:
                rows.append(r.ravel())
                cols.append(c.ravel())
            if body.geometric_stiffening:
                self._geometric.append((body, inv, size + 7 * body.n + 7 * body.nf))
            size += sum(len(r) for r in rows[-len(blocks):])
        self.record = kernels.pack(kernels.Bodies, floats=np.concatenate(floats).astype(float),
                                   indices=np.concatenate(indices).astype(np.int64), table=self.table)
        self.pattern = np.concatenate(rows), np.concatenate(cols)

    def residual(self, q, qd, qdd, out):
        """out[:n] += the residual of every body at (q, q̇, q̈): C-contiguous, of one dtype (that of `out`)."""
        kernels.bodies_residual(q, qd, qdd, self.record, out)
        return self.add_geometric_forces(q, out)

    @property
    def geometric_stiffening(self):
        """Whether a body of the set has geometric stiffening."""
        return bool(self._geometric)

    def add_geometric_forces(self, q, out):
        """out[elastic coordinates] += Σ_e N_e K_G,e q_e of every body with geometric stiffening (numpy), the part
        of the residual the kernels leave out."""
        for body, inv, _ in self._geometric:
            out[body.f_idx] += body._geometric_force(inv, q[body.f_idx])
        return out

    def add_geometric_stiffness(self, q, out, data_q):
        """`add_geometric_forces` and their partials ∂/∂q_f added into the bodies' Jacobian data data_q (on
        `pattern`), after `kernels.bodies_jacobian` wrote the rest."""
        for body, inv, start in self._geometric:
            qf = q[body.f_idx]
            out[body.f_idx] += body._geometric_force(inv, qf)
            data_q[start:start + body.elastic_pattern[0].size] += body.geometric_stiffness_data(qf)
        return out
