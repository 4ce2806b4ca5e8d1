"""Two-node 3D Euler-Bernoulli beam element (12 DOF), straight, any orientation.

DOFs per node ``[ux, uy, uz, thx, thy, thz]``; element vector ``[node 1 (6), node 2 (6)]``.
Local frame: ``ex`` along the axis (node 1 -> node 2), ``ey``, ``ez`` the section axes
(see :func:`element_frame`).  Sign conventions (right-handed rotations):

* bending in the x-y plane (stiffness ``E Iz``): ``thz = dv/dx``;
* bending in the x-z plane (stiffness ``E Iy``): ``thy = -dw/dx``.

Interpolation (``xi = x / L``): axial and twist linear; transverse cubic Hermite,
``v = H1 v1 + L H2 thz1 + H3 v2 + L H4 thz2`` and
``w = H1 w1 - L H2 thy1 + H3 w2 - L H4 thy2`` with
``H1 = 1 - 3xi^2 + 2xi^3``, ``H2 = xi - 2xi^2 + xi^3``, ``H3 = 3xi^2 - 2xi^3``, ``H4 = xi^3 - xi^2``.

Body-frame quantities use ``u_local = T u_body`` with ``T = transformation(frame)``;
the body-frame displacement of a centreline point is ``N u_body`` with
``N = frame.T @ centreline_shape @ T``.  See docs/fe.md.
"""

from __future__ import annotations

import numpy as np

from .sections import Section

_GAUSS_XI, _GAUSS_W = np.polynomial.legendre.leggauss(4)
_GAUSS_XI = 0.5 * (_GAUSS_XI + 1.0)  # on [0, 1]; exact for polynomials of degree <= 7
_GAUSS_W = 0.5 * _GAUSS_W

_BEND_XY = np.array([1, 5, 7, 11])  # (v1, thz1, v2, thz2)
_BEND_XZ = np.array([2, 4, 8, 10])  # (w1, thy1, w2, thy2)
_BEND_XZ_SIGN = np.array([1.0, -1.0, 1.0, -1.0])  # thy = -dw/dx
_ROT1, _ROT2 = slice(3, 6), slice(9, 12)
_ROT = np.r_[_ROT1, _ROT2]


def element_frame(x1, x2, vref) -> np.ndarray:
    """Local axes of the element as the rows of a (3, 3) matrix.

    ``ex = (x2 - x1) / L``; ``ey`` = normalised part of ``vref`` orthogonal to ``ex``
    (so ``ey`` lies in the plane of ``ex`` and ``vref``); ``ez = ex x ey``.
    Raises ValueError for a zero length or a ``vref`` (nearly) parallel to ``ex``.
    """
    d = np.asarray(x2, float) - np.asarray(x1, float)
    L = np.linalg.norm(d)
    if not L > 0.0:
        raise ValueError(f"element has zero length (x1 = {x1}, x2 = {x2})")
    ex = d / L
    v = np.asarray(vref, float)
    vn = np.linalg.norm(v)
    vperp = v - (v @ ex) * ex
    if not np.linalg.norm(vperp) > 1e-8 * vn:
        raise ValueError(f"vref = {vref} is zero or parallel to the element axis {ex}")
    ey = vperp / np.linalg.norm(vperp)
    return np.array([ex, ey, np.cross(ex, ey)])


def _bending_stiffness(EI: float, L: float) -> np.ndarray:
    """4x4 Hermite bending stiffness for the DOFs (v1, dv/dx at 1, v2, dv/dx at 2)."""
    return EI / L**3 * np.array([[12.0, 6 * L, -12.0, 6 * L],
                                 [6 * L, 4 * L**2, -6 * L, 2 * L**2],
                                 [-12.0, -6 * L, 12.0, -6 * L],
                                 [6 * L, 2 * L**2, -6 * L, 4 * L**2]])


def _two_node_block(value: float) -> np.ndarray:
    """value * [[1, -1], [-1, 1]] (linear bar stiffness)."""
    return value * np.array([[1.0, -1.0], [-1.0, 1.0]])


def local_stiffness(E: float, G: float, sec: Section, L: float) -> np.ndarray:
    """12x12 local stiffness: axial EA/L, torsion GJ/L, Hermite bending EIz (x-y) and EIy (x-z)."""
    k = np.zeros((12, 12))
    k[np.ix_([0, 6], [0, 6])] = _two_node_block(E * sec.A / L)
    k[np.ix_([3, 9], [3, 9])] = _two_node_block(G * sec.J / L)
    k[np.ix_(_BEND_XY, _BEND_XY)] = _bending_stiffness(E * sec.Iz, L)
    s = _BEND_XZ_SIGN
    k[np.ix_(_BEND_XZ, _BEND_XZ)] = s[:, None] * _bending_stiffness(E * sec.Iy, L) * s[None, :]
    return k


def local_geometric_stiffness(L: float) -> np.ndarray:
    """12x12 geometric stiffness per unit axial force, ``integral (v'^T v' + w'^T w') dx`` with the
    Hermite interpolation of :func:`centreline_shape` (independent of the section)."""
    g = np.array([[36.0, 3 * L, -36.0, 3 * L],
                  [3 * L, 4 * L**2, -3 * L, -L**2],
                  [-36.0, -3 * L, 36.0, -3 * L],
                  [3 * L, -L**2, -3 * L, 4 * L**2]]) / (30.0 * L)
    k = np.zeros((12, 12))
    k[np.ix_(_BEND_XY, _BEND_XY)] = g
    s = _BEND_XZ_SIGN
    k[np.ix_(_BEND_XZ, _BEND_XZ)] = s[:, None] * g * s[None, :]
    return k


def centreline_shape(xi, L: float) -> np.ndarray:
    """Local displacement (u, v, w) of the centreline point at ``xi = x/L`` from local DOFs.

    Returns (3, 12), or ``xi.shape + (3, 12)`` for an array ``xi``.
    Axial ``u`` linear; ``v``, ``w`` cubic Hermite with ``thz = dv/dx``, ``thy = -dw/dx``.
    """
    xi = np.asarray(xi, float)
    H = np.stack([1 - 3 * xi**2 + 2 * xi**3, L * (xi - 2 * xi**2 + xi**3),
                  3 * xi**2 - 2 * xi**3, L * (xi**3 - xi**2)], axis=-1)
    S = np.zeros(xi.shape + (3, 12))
    S[..., 0, 0] = 1.0 - xi
    S[..., 0, 6] = xi
    S[..., 1, _BEND_XY] = H
    S[..., 2, _BEND_XZ] = H * _BEND_XZ_SIGN
    return S


def transformation(frame) -> np.ndarray:
    """12x12 block-diagonal of the (3, 3) frame: ``u_local = T u_body`` ((..., 3, 3) -> (..., 12, 12))."""
    return np.kron(np.eye(4), np.asarray(frame, float))


def _body_shape_at_gauss(L: float, frame) -> np.ndarray:
    """(G, 3, 12) body-frame centreline shape ``frame.T @ centreline_shape @ T`` at the Gauss points."""
    frame = np.asarray(frame, float)
    return frame.T @ centreline_shape(_GAUSS_XI, L) @ transformation(frame)


def _translational_mass(rhoA: float, L: float, N: np.ndarray) -> np.ndarray:
    """(3, 3, 12, 12) blocks ``integral rhoA N_k^T N_l dx`` from shapes N (G, 3, 12) at the Gauss points."""
    return rhoA * L * np.einsum("g,gki,glj->klij", _GAUSS_W, N, N)


def _torsion_rotary(rho: float, sec: Section, L: float) -> np.ndarray:
    """2x2 twist rotary inertia ``rho Ip L / 6 [[2, 1], [1, 2]]`` (linear twist)."""
    return rho * sec.Ip * L / 6.0 * np.array([[2.0, 1.0], [1.0, 2.0]])


def local_mass(rho: float, sec: Section, L: float) -> np.ndarray:
    """12x12 consistent local mass.

    Translational ``integral rho A S^T S dx`` (S = centreline_shape: linear axial,
    Hermite transverse; this is the classical rho A L / 420 matrix) plus the
    twist rotary inertia ``rho Ip L / 6 [[2, 1], [1, 2]]`` on (thx1, thx2).
    Bending rotary inertia is neglected (Euler-Bernoulli).
    """
    S = centreline_shape(_GAUSS_XI, L)
    m = np.einsum("kkij->ij", _translational_mass(rho * sec.A, L, S))
    m[np.ix_([3, 9], [3, 9])] += _torsion_rotary(rho, sec, L)
    return m


def field_mass_blocks(rho: float, sec: Section, L: float, frame) -> np.ndarray:
    """(3, 3, 12, 12) ``Mkl = integral rho A N_k^T N_l dx`` in the body frame (4-point Gauss, exact)."""
    return _translational_mass(rho * sec.A, L, _body_shape_at_gauss(L, frame))


def field_mass_vector(rho: float, sec: Section, L: float, frame) -> np.ndarray:
    """(3, 12) ``s_k = integral rho A N_k dx`` in the body frame (4-point Gauss, exact)."""
    return rho * sec.A * L * np.einsum("g,gki->ki", _GAUSS_W, _body_shape_at_gauss(L, frame))


def torsion_inertia(rho: float, sec: Section, L: float, frame):
    """Rotary inertia of the sections about the beam axis ``e = ex`` (body frame).

    With the linear interpolation ``N_theta`` of the nodal rotation vectors:
    ``J0 = rho Ip L e e^T`` (3, 3); ``J1 = integral rho Ip e (e^T N_theta) dx
    = rho Ip L / 2 e [e^T on thx..thz of each node]`` (3, 12);
    ``Mrot = integral rho Ip N_theta^T e e^T N_theta dx = rho Ip L / 6 [[2, 1], [1, 2]] (x) e e^T``
    on the rotation DOFs (12, 12).  ``Mrot == T^T (twist part of local_mass) T``.
    """
    e = np.asarray(frame, float)[0]
    ee = np.outer(e, e)
    J0 = rho * sec.Ip * L * ee
    J1 = np.zeros((3, 12))
    J1[:, _ROT1] = J1[:, _ROT2] = 0.5 * J0
    Mrot = np.zeros((12, 12))
    Mrot[np.ix_(_ROT, _ROT)] = np.kron(_torsion_rotary(rho, sec, L), ee)
    return J0, J1, Mrot


def stress_matrices(E: float, G: float, sec: Section, L: float, frame):
    """Stress recovery matrices at the section points of both element ends.

    End forces ``f = k_local T u`` (u the body-frame element vector); section
    resultants ``R = [N, Vy, Vz, Mx, My, Mz]`` are ``-f[:6]`` at end 1 and ``f[6:]``
    at end 2 (force of the x+ part on the x- part).  At point (y, z):
    ``sigma = N/A + My z/Iy - Mz y/Iz`` and ``tau = Mx * torsion_factor``.
    Returns ``S_sigma, S_tau`` of shape (2P, 12), rows [end 1 points, end 2 points].
    """
    y, z = sec.points[:, 0], sec.points[:, 1]
    P = len(y)
    C_sigma = np.zeros((P, 6))
    C_sigma[:, 0] = 1.0 / sec.A
    C_sigma[:, 4] = z / sec.Iy
    C_sigma[:, 5] = -y / sec.Iz
    C_tau = np.zeros((P, 6))
    C_tau[:, 3] = sec.torsion_factor
    f = local_stiffness(E, G, sec, L) @ transformation(frame)
    R1, R2 = -f[:6], f[6:]
    return (np.vstack([C_sigma @ R1, C_sigma @ R2]),
            np.vstack([C_tau @ R1, C_tau @ R2]))
