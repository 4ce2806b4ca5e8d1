"""Component-mode (Craig–Bampton) reduction of an FFRF beam body.

The nodal elastic coordinates q_f (after the reference condition) are split into the
boundary set b, the FE DOFs the markers of joints, actuator ends and forces read and the
translations of output nodes (`scene.interface_dofs`; the reference node is clamped
already), and the interior set i.
Craig & Bampton (1968):

    q_f = Φ η,   Φ = [[ I        0  ],      η = [u_b; η_n]
                      [ Ψ_c      Ψ_n ]]

with the static constraint modes Ψ_c = −K_ii⁻¹ K_ib (unit displacement of one boundary
DOF, the others held) and the first `modes` fixed-interface normal modes Ψ_n of
K_ii ψ = ω² M_ii ψ (M_ii-orthonormal).  The boundary rows of Φ are unit rows, so the
interface displacements stay coordinates: markers, forces and outputs read η_b directly
(`Body.node_elastic_idx` checks the rows).  The constraint modes of a point load's DOFs are
its static load modes, so the static response to loads at b is exact.

The FFRF equations are linear in the invariants (`invariants.py`), so the reduced body
is the nodal body with every invariant projected: S̄Φ, hΦ, ΦᵀS_klΦ, ΦᵀM_ffΦ, ΦᵀKΦ,
J1Φ, S_σΦ, S_τΦ (`reduce_invariants`).

Design partials of the reduced invariants are central differences of this pure step
(`invariants.design_partials`), which now contains an eigen-solution.  An eigensolver
returns each mode up to its sign and a degenerate pair up to a rotation, so the
differences are taken on a *tracked* basis: Ψ_n Q with Q the orthogonal polar factor of
Ψ_nᵀ M_ii Ψ_ref (orthogonal Procrustes onto a fixed reference basis Ψ_ref, the modes of
the scene's start design).  Ψ_n Q depends only on the subspace span(Ψ_n) — Ψ_n R Q(Ψ_n R)
= Ψ_n Q(Ψ_n) for every orthogonal R — so it is smooth in the design whenever the
subspace is, i.e. when ω_modes < ω_modes+1 (checked: `MIN_GAP`).  The responses of the
reduced model depend on span(Φ) only, so this change of modal coordinates changes no
result, and Q = I at the reference design.
"""
from dataclasses import dataclass

import numpy as np
import scipy.linalg as sla
import scipy.sparse as sp

from .invariants import Invariants, compute_invariants, reduction_matrix

METHODS = ('craig_bampton',)

#: smallest relative gap (ω_{m+1} − ω_m)/ω_m between the last kept and the first dropped
#: fixed-interface mode: below it the kept subspace is not a smooth function of the design
#: over a finite-difference step (δ = 1e-5 d moves the frequencies by about 1e-5 relative)
MIN_GAP = 1e-4


#: smallest cosine of the principal angles between the kept subspace and the reference one for
#: which the tracking (polar factor of Ψ_nᵀ M_ii Ψ_ref) is accepted: it is singular at 0
MIN_OVERLAP = 0.05


@dataclass(frozen=True)
class Reduction:
    """The reduction of one flexible body: method and number of fixed-interface modes."""
    method: str
    modes: int


class ReductionError(ValueError):
    """A reduction that cannot be built as asked (the message says why and what to choose)."""


@dataclass
class CraigBamptonBasis:
    """Φ (nf × (n_b + modes)) over the elastic coordinates and the fixed-interface modes."""
    Phi: np.ndarray
    boundary: np.ndarray        # elastic coordinate indices of the interface DOFs (η_b order)
    modes: np.ndarray           # Ψ_n (n_i × modes), tracked (see module docstring)
    frequencies: np.ndarray     # fixed-interface eigenfrequencies of the kept modes [Hz]


def boundary_coordinates(keep, dofs):
    """Elastic coordinate indices (positions in `keep`, the kept FE DOFs) of the FE DOFs `dofs`, in the
    order of `keep`; DOFs not in `keep` (the clamped reference node's) are left out."""
    return np.flatnonzero(np.isin(keep, dofs))


def craig_bampton(K, M, boundary, modes, reference=None):
    """Craig–Bampton basis of the elastic coordinates for stiffness K and mass M (nf × nf).

    `reference` (n_i × modes) is the basis the fixed-interface modes are tracked to
    (None: the modes as the eigensolver returns them, for the reference design itself)."""
    K = K.toarray() if sp.issparse(K) else np.asarray(K)
    M = M.toarray() if sp.issparse(M) else np.asarray(M)
    nf = K.shape[0]
    interior = np.setdiff1d(np.arange(nf), boundary)
    n_i = len(interior)
    if not 0 <= modes <= n_i:
        raise ReductionError(f"modes = {modes}: the body has {n_i} fixed-interface modes "
                             f"({nf} elastic coordinates, {len(boundary)} at interface nodes); choose 0 to {n_i}")
    Kii, Kib, Mii = K[np.ix_(interior, interior)], K[np.ix_(interior, boundary)], M[np.ix_(interior, interior)]
    constraint = -sla.solve(Kii, Kib, assume_a='pos') if len(boundary) else np.zeros((n_i, 0))
    if modes:
        top = min(modes + 1, n_i)
        lam, psi = sla.eigh(Kii, Mii, subset_by_index=[0, top - 1])
        if top > modes and not _separated(lam, modes):
            f = np.sqrt(lam[modes - 1:modes + 1]) / (2 * np.pi)
            every = sla.eigvalsh(Kii, Mii)
            below = max((m for m in range(modes) if m == 0 or _separated(every, m)), default=0)
            above = next((m for m in range(modes + 1, n_i) if _separated(every, m)), n_i)
            raise ReductionError(
                f"modes = {modes} cuts between two (nearly) equal fixed-interface frequencies "
                f"{f[0]:.9g} Hz and {f[1]:.9g} Hz: the kept subspace is not defined; choose "
                f"modes = {below} or {above}")
        lam, psi = lam[:modes], psi[:, :modes]
        if reference is not None:
            U, cosines, Vt = np.linalg.svd(psi.T @ Mii @ reference)
            if cosines.min() < MIN_OVERLAP:
                raise ReductionError(
                    f"modes = {modes}: the kept fixed-interface subspace has turned away from that of the "
                    f"start design (smallest principal cosine {cosines.min():.3g} < {MIN_OVERLAP}): the "
                    f"mode tracking is lost; start the scene nearer this design or keep more modes")
            psi = psi @ (U @ Vt)
    else:
        lam, psi = np.zeros(0), np.zeros((n_i, 0))
    nb = len(boundary)
    Phi = np.zeros((nf, nb + modes))
    Phi[boundary, np.arange(nb)] = 1.0
    Phi[np.ix_(interior, np.arange(nb))] = constraint
    Phi[np.ix_(interior, np.arange(nb, nb + modes))] = psi
    return CraigBamptonBasis(Phi, np.asarray(boundary), psi, np.sqrt(np.maximum(lam, 0.0)) / (2 * np.pi))


def _separated(lam, m):
    """Whether eigenvalue m (0-based, the first dropped) is MIN_GAP above eigenvalue m − 1 in frequency."""
    return np.sqrt(lam[m]) - np.sqrt(lam[m - 1]) >= MIN_GAP * np.sqrt(lam[m - 1])


def reduce_invariants(inv, Phi, element_basis):
    """The invariants of the body with q_f = Φ η (the FFRF terms are linear in them):
    S̄Φ, hΦ, ΦᵀS_klΦ, ΦᵀM_ffΦ, ΦᵀKΦ, J1Φ, S_σΦ, S_τΦ; m, I1, P0, J0 and the mass unchanged.
    `element_basis` (n_el × 12 × n_η): Φ_e, the rows of BΦ at each element's DOFs, u_e = Φ_e η;
    the second-order strain of element e in η: K̄_G,e = Φ_eᵀ K_G,e Φ_e and ā_e = Φ_eᵀ a_e
    (axial force N_e = ā_e·η), which, unlike the nodal K_G,e, move with the design through Φ."""
    nf = inv.nf

    def project(A):
        return sp.csr_matrix(Phi.T @ (A @ Phi))
    S = sp.vstack([project(inv.S[(3 * k + l) * nf:(3 * k + l + 1) * nf]) for k in range(3) for l in range(3)])
    return Invariants(
        m=inv.m, I1=inv.I1, Sbar=np.asarray(inv.Sbar @ Phi), P0=inv.P0, h=np.asarray(inv.h @ Phi),
        S=S.tocsr(), Mff=project(inv.Mff), K=project(inv.K), J0=inv.J0, J1=np.asarray(inv.J1 @ Phi),
        S_sigma=sp.csr_matrix(inv.S_sigma @ Phi), S_tau=sp.csr_matrix(inv.S_tau @ Phi), mass=inv.mass,
        Kg=np.einsum('eki,ekl,elj->eij', element_basis, inv.Kg, element_basis, optimize=True),
        axial=np.einsum('ek,ekj->ej', inv.axial, element_basis))


def full_basis(Phi, keep, n_dof):
    """B Φ: the FE DOF vector u = (BΦ) η of a reduced body (zero rows at the reference node)."""
    full = np.zeros((n_dof, Phi.shape[1]))
    full[keep] = Phi
    return full


def interface_columns(rows):
    """Columns of η that rows of BΦ read when they are unit rows (interface DOFs); None if any
    row is not a unit row (an interior node), all −1 for zero rows (the reference node)."""
    cols = np.argmax(np.abs(rows), axis=1)
    unit = np.zeros_like(rows)
    unit[np.arange(len(rows)), cols] = 1.0
    if np.array_equal(rows, unit):
        return cols
    if not np.any(rows):
        return -np.ones(len(rows), dtype=int)
    return None


class TrackedReduction:
    """The Craig–Bampton reduction of one flexible body for any design: boundary `interface_dofs` (FE DOFs,
    the reference node's left out), `reduction.modes` fixed-interface modes tracked to those of the first
    design it is built for (the scene's start design; module docstring)."""

    def __init__(self, reduction, reference_node, interface_dofs):
        self.modes, self.reference_node, self.interface_dofs = reduction.modes, reference_node, interface_dofs
        self.reference = None

    def basis(self, mesh):
        """The CraigBamptonBasis of the body's mesh; the first call sets the reference modes."""
        return self._basis(mesh)[0]

    def reduced(self, mesh):
        """Reduced invariants of the body's mesh (`reduce_invariants`) and its basis BΦ over the FE DOFs."""
        basis, nodal, keep = self._basis(mesh)
        full = full_basis(basis.Phi, keep, mesh.n_dof)
        return reduce_invariants(nodal, basis.Phi, full[mesh.element_dofs]), full

    def _basis(self, mesh):
        """The basis, the nodal invariants and the FE DOFs of the elastic coordinates (all but the clamped
        reference node's)."""
        nodal = compute_invariants(mesh, self.reference_node)
        keep = reduction_matrix(mesh.n_dof, mesh.node_dofs(self.reference_node))[1]
        basis = craig_bampton(nodal.K, nodal.Mff, boundary_coordinates(keep, self.interface_dofs), self.modes,
                              self.reference)
        if self.reference is None:
            self.reference = basis.modes
        return basis, nodal, keep
