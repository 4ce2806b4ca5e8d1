"""Beam meshes of a flexible body: validation, vectorised assembly, mass field integrals.

A :class:`BeamMesh` holds the nodes (body-frame reference coordinates), two-node
elements with their section, material and orientation vector, and assembles

* the stiffness ``K`` and consistent mass ``M`` (scipy CSR, 6 DOF per node),
* the mass field integrals needed by the floating frame of reference
  formulation (:class:`MassField`), and
* the stress recovery matrices of all elements.

Element matrices are built once per call with a light per-element loop and
scattered with one vectorised COO -> CSR conversion.  Global DOF ``6 i + j``
is DOF ``j`` (ux, uy, uz, thx, thy, thz) of node ``i``.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import scipy.sparse as sp

from . import beam
from .sections import Section


@dataclass(frozen=True)
class Material:
    """Linear elastic isotropic material: E, G [Pa], rho [kg/m^3], all positive."""

    name: str
    E: float
    G: float
    rho: float

    def __post_init__(self):
        for field in ("E", "G", "rho"):
            v = getattr(self, field)
            if not (isinstance(v, (int, float, np.floating, np.integer)) and np.isfinite(v) and v > 0):
                raise ValueError(f"material {self.name!r}: {field} = {v!r} must be a positive finite number")


@dataclass(frozen=True)
class MassField:
    """Mass field integrals of a body, ``N(x)`` the body-frame displacement interpolation.

    ``m = integral rho A dx``; ``s[k] = integral rho A N_k dx`` (3, n_dof);
    ``Mkl[k][l] = integral rho A N_k^T N_l dx`` (CSR);
    section rotary inertia about the beam axes e: ``J0 = integral rho Ip e e^T dx`` (3, 3),
    ``J1 = integral rho Ip e e^T N_theta dx`` (3, n_dof), ``Mrot = integral rho Ip N_theta^T e e^T N_theta dx`` (CSR).
    ``sum_k Mkl[k][k] + Mrot`` is the consistent mass matrix.
    """

    m: float
    s: np.ndarray
    Mkl: list
    J0: np.ndarray
    J1: np.ndarray
    Mrot: sp.csr_matrix


def _float_rows(name: str, value) -> np.ndarray:
    """Float array of shape (n, 3)."""
    a = np.asarray(value, dtype=float)
    if a.ndim != 2 or a.shape[1] != 3:
        raise ValueError(f"{name} must have shape (n, 3), got {a.shape}")
    return a


class BeamMesh:
    """Two-node 3D Euler-Bernoulli beam mesh of one body (body-frame coordinates)."""

    def __init__(self, nodes, elements, sections, materials, vrefs):
        self.nodes = _float_rows("nodes", nodes)
        self.elements = self._check_elements(elements, len(self.nodes))
        ne = len(self.elements)
        self.vrefs = _float_rows("vrefs", vrefs)
        for name, items in (("sections", sections), ("materials", materials), ("vrefs", self.vrefs)):
            if len(items) != ne:
                raise ValueError(f"{name} has {len(items)} entries for {ne} elements")
        for name, items, cls in (("sections", sections, Section), ("materials", materials, Material)):
            for e, item in enumerate(items):
                if not isinstance(item, cls):
                    raise ValueError(f"element {e}: {name}[{e}] is a {type(item).__name__}, "
                                     f"expected {cls.__name__}")
        self.sections = list(sections)
        self.materials = list(materials)
        x1, x2 = self.nodes[self.elements[:, 0]], self.nodes[self.elements[:, 1]]
        self.lengths = np.linalg.norm(x2 - x1, axis=1)
        frames = []
        for e in range(ne):
            where = f"element {e} {self.elements[e].tolist()}"
            if not np.isfinite(np.concatenate([x1[e], x2[e], self.vrefs[e]])).all():
                raise ValueError(f"{where}: non-finite node coordinates {x1[e]}, {x2[e]} or vref {self.vrefs[e]}")
            if not self.lengths[e] > 0.0:
                raise ValueError(f"{where} has zero length")
            try:
                frames.append(beam.element_frame(x1[e], x2[e], self.vrefs[e]))
            except ValueError as err:
                raise ValueError(f"{where}: {err}") from None
        self.frames = np.array(frames)
        self.element_dofs = (6 * self.elements[:, :, None] + np.arange(6)).reshape(ne, 12)
        self._rows = np.repeat(self.element_dofs, 12, axis=1).ravel()
        self._cols = np.tile(self.element_dofs, (1, 12)).ravel()

    @staticmethod
    def _check_elements(elements, n_nodes: int) -> np.ndarray:
        """Integer (Ne, 2) connectivity; ValueError with the element index for bad entries
        (and for a node without element, whose DOFs would have no mass and stiffness)."""
        conn = np.asarray(elements)
        if conn.ndim != 2 or conn.shape[1] != 2 or len(conn) == 0:
            raise ValueError(f"elements must have shape (Ne >= 1, 2), got {conn.shape}")
        if conn.dtype.kind not in "iuf":
            raise ValueError(f"elements must hold node indices, got dtype {conn.dtype}")
        valid = np.isfinite(conn) & (conn == np.round(conn)) & (conn >= 0) & (conn < n_nodes)
        bad = np.flatnonzero(~valid.all(axis=1))
        if bad.size:
            raise ValueError(f"element {bad[0]}: node indices {conn[bad[0]].tolist()} "
                             f"are not all integers in 0..{n_nodes - 1}")
        conn = conn.astype(int)
        bad = np.flatnonzero(conn[:, 0] == conn[:, 1])
        if bad.size:
            raise ValueError(f"element {bad[0]} {conn[bad[0]].tolist()} connects a node to itself (zero length)")
        _, first, inverse = np.unique(np.sort(conn, axis=1), axis=0, return_index=True, return_inverse=True)
        original = first[inverse.ravel()]
        dup = np.flatnonzero(original != np.arange(len(conn)))
        if dup.size:
            e = dup[0]
            raise ValueError(f"element {e} {conn[e].tolist()} duplicates element {original[e]}")
        unused = np.setdiff1d(np.arange(n_nodes), conn)
        if unused.size:
            raise ValueError(f"node {unused[0]} is not connected to any element")
        return conn

    @property
    def n_nodes(self) -> int:
        return len(self.nodes)

    @property
    def n_dof(self) -> int:
        return 6 * self.n_nodes

    @property
    def x0(self) -> np.ndarray:
        """(n_dof,) reference positions: node coordinates in the translation slots, 0 in rotations."""
        x = np.zeros((self.n_nodes, 6))
        x[:, :3] = self.nodes
        return x.ravel()

    def node_dofs(self, i: int) -> slice:
        """The 6 global DOF indices of node i."""
        if not 0 <= i < self.n_nodes:
            raise ValueError(f"node {i} is not in 0..{self.n_nodes - 1}")
        return slice(6 * i, 6 * i + 6)

    def _elements(self):
        """Iterate (rho, E, G, section, L, frame) per element."""
        for mat, sec, L, frame in zip(self.materials, self.sections, self.lengths, self.frames):
            yield mat.rho, mat.E, mat.G, sec, L, frame

    def _assemble(self, blocks: np.ndarray) -> sp.csr_matrix:
        """Scatter (Ne, 12, 12) element matrices into an (n_dof, n_dof) CSR matrix."""
        return sp.coo_matrix((blocks.ravel(), (self._rows, self._cols)),
                             shape=(self.n_dof, self.n_dof)).tocsr()

    def _assemble_rows(self, blocks: np.ndarray) -> np.ndarray:
        """Scatter (Ne, r, 12) element row blocks into a dense (r, n_dof) array."""
        out = np.zeros((blocks.shape[1], self.n_dof))
        np.add.at(out, (slice(None), self.element_dofs), blocks.transpose(1, 0, 2))
        return out

    def _body_blocks(self, local) -> np.ndarray:
        """(Ne, 12, 12) body-frame element matrices T^T local T."""
        T = beam.transformation(self.frames)  # (Ne, 12, 12)
        return np.swapaxes(T, 1, 2) @ local @ T

    def stiffness(self) -> sp.csr_matrix:
        """Global stiffness ``K = sum_e T_e^T k_e T_e``."""
        k = np.array([beam.local_stiffness(E, G, sec, L) for _, E, G, sec, L, _ in self._elements()])
        return self._assemble(self._body_blocks(k))

    def mass(self) -> sp.csr_matrix:
        """Global consistent mass ``M = sum_e T_e^T m_e T_e`` (no bending rotary inertia)."""
        m = np.array([beam.local_mass(rho, sec, L) for rho, _, _, sec, L, _ in self._elements()])
        return self._assemble(self._body_blocks(m))

    def mass_field(self) -> MassField:
        """Mass field integrals of the whole mesh (see :class:`MassField`)."""
        Mkl, s, J0, J1, Mrot = [], [], [], [], []
        for rho, _, _, sec, L, frame in self._elements():
            Mkl.append(beam.field_mass_blocks(rho, sec, L, frame))
            s.append(beam.field_mass_vector(rho, sec, L, frame))
            j0, j1, mr = beam.torsion_inertia(rho, sec, L, frame)
            J0.append(j0)
            J1.append(j1)
            Mrot.append(mr)
        Mkl = np.array(Mkl)
        return MassField(m=self.structural_mass(),
                         s=self._assemble_rows(np.array(s)),
                         Mkl=[[self._assemble(Mkl[:, k, l]) for l in range(3)] for k in range(3)],
                         J0=np.sum(J0, axis=0),
                         J1=self._assemble_rows(np.array(J1)),
                         Mrot=self._assemble(np.array(Mrot)))

    def stress_matrices(self):
        """Stress recovery of all elements from the global body-frame DOF vector.

        Returns ``(S_sigma, S_tau, stress_rows)``: CSR (Ne * 2P, n_dof) normal and
        torsional shear stress at the P = sections.N_POINTS recovery points of both
        ends of every element, and ``stress_rows`` (Ne, 2P) with the row indices of
        element e (``[end 1 points, end 2 points]``, i.e. rows ``2P e ... 2P e + 2P - 1``).
        """
        pairs = [beam.stress_matrices(E, G, sec, L, frame) for _, E, G, sec, L, frame in self._elements()]
        Ss, St = (np.array(x) for x in zip(*pairs))
        ne, rows_per_el = Ss.shape[:2]
        stress_rows = np.arange(ne * rows_per_el).reshape(ne, rows_per_el)
        rows = np.repeat(stress_rows, 12, axis=1).ravel()
        cols = np.tile(self.element_dofs, (1, rows_per_el)).ravel()
        shape = (ne * rows_per_el, self.n_dof)
        S_sigma, S_tau = (sp.coo_matrix((S.ravel(), (rows, cols)), shape=shape).tocsr() for S in (Ss, St))
        return S_sigma, S_tau, stress_rows

    def geometric_stiffness(self):
        """Second-order axial strain of every element: ``(Kg (Ne, 12, 12), axial (Ne, 12))``.

        ``Kg`` is the body-frame geometric stiffness per unit axial force (section-free),
        ``axial`` gives the element's axial force ``N = axial . u_e = EA/L (u_x2 - u_x1)``
        from its body-frame DOF vector.
        """
        kg = np.array([beam.local_geometric_stiffness(L) for L in self.lengths])
        T = beam.transformation(self.frames)
        ea_l = np.array([mat.E * sec.A / L for mat, sec, L in zip(self.materials, self.sections, self.lengths)])
        axial = ea_l[:, None] * (T[:, 6, :] - T[:, 0, :])
        return self._body_blocks(kg), axial

    def structural_mass(self) -> float:
        """``sum_e rho_e A_e L_e``."""
        return float(sum(mat.rho * sec.A * L for mat, sec, L in zip(self.materials, self.sections, self.lengths)))

    def refined(self, n: int) -> "BeamMesh":
        """Each element split into n equal elements (same section, material, vref).

        The original nodes keep their indices; the n - 1 new nodes of element e
        follow in element order.  Element e becomes elements n e ... n e + n - 1,
        ordered from its node 1 to its node 2.
        """
        if int(n) != n or n < 1:
            raise ValueError(f"refinement n = {n!r} must be a positive integer")
        n = int(n)
        ne = len(self.elements)
        t = np.arange(1, n) / n
        x1, x2 = self.nodes[self.elements[:, 0]], self.nodes[self.elements[:, 1]]
        inner = x1[:, None, :] + t[None, :, None] * (x2 - x1)[:, None, :]  # (Ne, n-1, 3)
        inner_ids = self.n_nodes + np.arange(ne * (n - 1)).reshape(ne, n - 1)
        chain = np.column_stack([self.elements[:, 0], inner_ids, self.elements[:, 1]])  # (Ne, n+1)
        elements = np.stack([chain[:, :-1], chain[:, 1:]], axis=-1).reshape(ne * n, 2)
        parent = np.repeat(np.arange(ne), n)
        return BeamMesh(np.vstack([self.nodes, inner.reshape(-1, 3)]), elements,
                        [self.sections[e] for e in parent], [self.materials[e] for e in parent],
                        self.vrefs[parent])
