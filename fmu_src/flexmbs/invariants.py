"""Inertia shape integrals (invariants) of an FFRF body, computed once before the run.

The displacement field of a beam body in its frame is ū(ξ) = N(ξ) x with the full FE
vector x = x0 + B q_f (x0: node positions, B: removes the 6 DOFs of the clamped
reference node, q_f: elastic coordinates).  With the FE field integrals
M_kl = ∫ρ N_kᵀ N_l dV and s_k = ∫ρ N_k dV (k, l = x, y, z) every integral the FFRF
equations need is (Shabana, ch. 5):

    m     = ∫ρ dV                          I1   = ∫ρ ū0 dV = s x0
    S̄     = ∫ρ S dV = s B                  P0   = [x0ᵀ M_kl x0]       (3×3)
    h_kl  = Bᵀ M_kl x0                     S_kl = Bᵀ M_kl B            (9 sparse nf×nf)
    M_ff  = Σ_k S_kk + Bᵀ M_rot B          K_ff = Bᵀ K B

plus the torsional rotary inertia of the sections J0 = ∫ρ I_p e eᵀ, J1 = ∫ρ I_p e eᵀ N_θ B.
From them ∫ρ ū ūᵀ dV = P0 + ..., ∫ρ S_kᵀ ū_l dV = h_kl + S_kl q_f.  The equations of
motion are *linear* in these arrays, which is what makes the design sensitivities
cheap: the pseudo-load of a design direction is the body residual evaluated with
the invariant tangents (see `bodies.py`).

`compute_invariants` is pure: the same mesh gives the same numbers; its design
partials are taken by central differences of this function (`design_partials`).
"""
from dataclasses import dataclass, fields

import numpy as np
import scipy.sparse as sp


@dataclass
class Invariants:
    """Reduced invariants of one body (elastic coordinates after the reference condition)."""
    m: float
    I1: np.ndarray          # (3,)
    Sbar: np.ndarray        # (3, nf)
    P0: np.ndarray          # (3, 3)
    h: np.ndarray           # (3, 3, nf)
    S: sp.csr_matrix        # (9 nf, nf) stacked S_kl, block 3k+l
    Mff: sp.csr_matrix      # (nf, nf)
    K: sp.csr_matrix        # (nf, nf)
    J0: np.ndarray          # (3, 3)
    J1: np.ndarray          # (3, nf)
    S_sigma: sp.csr_matrix  # (n_stress, nf) normal stress at recovery points per q_f
    S_tau: sp.csr_matrix    # (n_stress, nf) torsional shear at recovery points per q_f
    mass: float             # structural mass [kg]
    Kg: np.ndarray          # (n_el, 12, 12) geometric stiffness per unit axial force (body frame)
    axial: np.ndarray       # (n_el, 12) axial force N_e = axial_e · u_e of element e

    @property
    def nf(self):
        return self.Sbar.shape[1]

    def kernel_arrays(self):
        """(m, I1, S̄, P0, h, S, M_ff, K, J0, J1) as `kernels.body_terms` takes them, computed once:
        dense fields C-contiguous, S, M_ff and K as CSR (data, indices, indptr) with int64 indices
        (one memory layout per argument, so one compiled variant of the kernel)."""
        if '_kernel_arrays' not in self.__dict__:
            def csr(M):
                M = sp.csr_matrix(M)
                M.sort_indices()
                return np.ascontiguousarray(M.data), M.indices.astype(np.int64), M.indptr.astype(np.int64)
            dense = [np.ascontiguousarray(x) for x in (self.I1, self.Sbar, self.P0, self.h)]
            self._kernel_arrays = (float(self.m), *dense, *csr(self.S), *csr(self.Mff), *csr(self.K),
                                   np.ascontiguousarray(self.J0), np.ascontiguousarray(self.J1))
        return self._kernel_arrays

    def for_compute(self, dense_limit=150):
        """The same invariants with the matrices dense when nf ≤ `dense_limit`: scipy's sparse
        products cost tens of µs each, dense ones of that size a few."""
        if self.nf > dense_limit or not sp.issparse(self.K):
            return self
        return Invariants(**{f.name: getattr(self, f.name).toarray() if sp.issparse(getattr(self, f.name))
                             else getattr(self, f.name) for f in fields(self)})

    def combine(self, other, a=1.0, b=1.0):
        """a·self + b·other, field by field (invariants form a vector space)."""
        return Invariants(**{f.name: a * getattr(self, f.name) + b * getattr(other, f.name)
                             for f in fields(self)})


def reduction_matrix(n_dof, removed):
    """Boolean B (n_dof × nf) that keeps every DOF not in `removed`."""
    keep = np.setdiff1d(np.arange(n_dof), np.arange(n_dof)[removed])
    return sp.csr_matrix((np.ones(len(keep)), (keep, np.arange(len(keep)))), shape=(n_dof, len(keep))), keep


def compute_invariants(mesh, reference_node):
    """Invariants of a beam mesh whose frame is clamped to `reference_node`."""
    field = mesh.mass_field()
    B, keep = reduction_matrix(mesh.n_dof, mesh.node_dofs(reference_node))
    x0 = mesh.x0
    Bt = B.T.tocsr()
    nf = B.shape[1]
    blocks = [[(Bt @ field.Mkl[k][l] @ B).tocsr() for l in range(3)] for k in range(3)]
    S = sp.vstack([blocks[k][l] for k in range(3) for l in range(3)]).tocsr()
    h = np.array([[Bt @ (field.Mkl[k][l] @ x0) for l in range(3)] for k in range(3)])
    P0 = np.array([[x0 @ (field.Mkl[k][l] @ x0) for l in range(3)] for k in range(3)])
    Mff = (blocks[0][0] + blocks[1][1] + blocks[2][2] + Bt @ field.Mrot @ B).tocsr()
    S_sigma, S_tau = mesh.stress_matrices()[:2]
    Kg, axial = mesh.geometric_stiffness()
    return Invariants(
        Kg=Kg, axial=axial, m=float(field.m), I1=field.s @ x0, Sbar=np.asarray(field.s @ B), P0=P0, h=h.reshape(3, 3, nf),
        S=S, Mff=Mff, K=(Bt @ mesh.stiffness() @ B).tocsr(), J0=np.asarray(field.J0),
        J1=np.asarray(field.J1 @ B), S_sigma=(S_sigma @ B).tocsr(), S_tau=(S_tau @ B).tocsr(),
        mass=float(mesh.structural_mass()))


def rigid_invariants(mass, com, inertia_com):
    """Invariants of a rigid body: mass, centre of mass and inertia tensor about it (body frame).

    P0 = ∫ρ ū ūᵀ dV = ½ tr(I_c) I − I_c + m c cᵀ, so that tr(P0) I − P0 is the inertia
    tensor about the frame origin.
    """
    c = np.asarray(com, dtype=float)
    Ic = np.asarray(inertia_com, dtype=float)
    z = sp.csr_matrix((0, 0))
    return Invariants(m=float(mass), I1=mass * c, Sbar=np.zeros((3, 0)),
                      P0=0.5 * np.trace(Ic) * np.eye(3) - Ic + mass * np.outer(c, c),
                      h=np.zeros((3, 3, 0)), S=z, Mff=z, K=z, J0=np.zeros((3, 3)), J1=np.zeros((3, 0)),
                      S_sigma=z, S_tau=z, mass=0.0, Kg=np.zeros((0, 12, 12)), axial=np.zeros((0, 12)))


def design_partials(build_invariants, design, rel_step=1e-5, variables=None):
    """∂I/∂d_j for the design variables `variables` (default: all; None for the others, which the caller
    knows do not change I) by central differences of the pure invariant step.

    `build_invariants(design) -> Invariants`.  Step δ_j = rel_step·|d_j|: the
    truncation error is O(δ²) (~1e-10 relative), round-off O(ε/δ) (~1e-11); the
    measured error is reported by the test suite.
    """
    design = np.asarray(design, dtype=float)
    partials = []
    for j in range(len(design)):
        if variables is not None and j not in variables:
            partials.append(None)
            continue
        step = rel_step * max(abs(design[j]), 1e-12)
        up, dn = design.copy(), design.copy()
        up[j] += step
        dn[j] -= step
        partials.append(build_invariants(up).combine(build_invariants(dn), 0.5 / step, -0.5 / step))
    return partials
