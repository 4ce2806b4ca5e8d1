"""Markers: material points and material axes of bodies, with second-order kinematics.

Joints and forces reach bodies only through markers (Exudyn's item model): a body
provides coordinate indices, a marker turns them into a vector jet.

A marker vector is

    y = δ R + A(p) (y0 + L e)

where R, p are the body's reference position and Euler parameters, y0 the vector in
the body frame, e the nodal elastic coordinates it follows (3 translations for a
point, L = I; 3 small rotations for an axis, L = −ỹ0 since y = A(I + ψ̃)y0 to first
order) and δ = 1 for points, 0 for axes.  With A(p) = C(p, p) quadratic in p:

    ẏ = δṘ + 2C(p, ṗ)ū + A u̇
    ÿ = δR̈ + 2C(p, p̈)ū + 2C(ṗ, ṗ)ū + 4C(p, ṗ)u̇ + A ü ,      ū = y0 + L e

All partial derivatives below are exact; local coordinates are ordered [R | p | e].
"""
from dataclasses import dataclass

import numpy as np

from .kinematics import C_ROT, d_rot_times, hessian_rot, mixed_rot, rotation_homogeneous, skew


@dataclass
class Jet:
    """Value, first and second time derivative of a marker vector, and their partials."""
    y: np.ndarray        # (3,)
    yd: np.ndarray       # (3,)
    ydd: np.ndarray      # (3,)
    J: np.ndarray        # ∂y/∂q = ∂ẏ/∂q̇ = ∂ÿ/∂q̈    (3, nl)
    yd_q: np.ndarray     # ∂ẏ/∂q                     (3, nl)
    ydd_q: np.ndarray    # ∂ÿ/∂q                     (3, nl)
    ydd_qd: np.ndarray   # ∂ÿ/∂q̇ (= 2 ∂ẏ/∂q)          (3, nl)


class Marker:
    """A point (``kind='point'``) or a unit axis (``kind='axis'``) attached to a body.

    ``body=None`` gives a ground marker: a constant vector with no coordinates.
    ``elastic_idx`` are the 3 global coordinate indices of the nodal translations
    (point) or rotations (axis) the marker follows, or None on rigid material.
    """

    def __init__(self, name, kind, y0, body=None, elastic_idx=None):
        if kind not in ('point', 'axis'):
            raise ValueError(f"marker '{name}': kind must be 'point' or 'axis', got {kind!r}")
        self.name, self.kind, self.body = name, kind, body
        self.y0 = np.asarray(y0, dtype=float)
        if kind == 'axis':
            n = np.linalg.norm(self.y0)
            if n == 0.0:
                raise ValueError(f"marker '{name}': axis vector must be non-zero")
            self.y0 = self.y0 / n
        self.delta = 1.0 if kind == 'point' else 0.0
        idx = []
        if body is not None:
            if kind == 'point':
                idx += list(body.R_idx)
            idx += list(body.p_idx)
        self.n_ref = len(idx)
        self.L = None
        if elastic_idx is not None:
            idx += list(elastic_idx)
            self.L = np.eye(3) if kind == 'point' else -skew(self.y0)
        self.idx = np.array(idx, dtype=int)
        self.nl = len(idx)
        np_ = 3 if kind == 'point' else 0
        self._sl_R = slice(0, np_) if body is not None else slice(0, 0)
        self._sl_p = slice(np_, np_ + 4) if body is not None else slice(0, 0)
        self._sl_e = slice(np_ + 4, self.nl) if self.L is not None else slice(0, 0)

    def jet(self, q, qd, qdd):
        """Evaluate the marker's jet at global coordinates q, q̇, q̈."""
        nl = self.nl
        if self.body is None:
            z3 = np.zeros(3)
            zJ = np.zeros((3, 0))
            return Jet(self.y0.copy(), z3, z3, zJ, zJ, zJ, zJ)
        b = self.body
        p, pd, pdd = q[b.p_idx], qd[b.p_idx], qdd[b.p_idx]
        ub, ud, udd = self.y0, 0.0 * self.y0, 0.0 * self.y0
        if self.L is not None:
            ei = self.idx[self._sl_e]
            ub = self.y0 + self.L @ q[ei]
            ud = self.L @ qd[ei]
            udd = self.L @ qdd[ei]
        A = rotation_homogeneous(p)
        B_pd = np.einsum('ijab,a,b->ij', C_ROT, p, pd)      # C(p, ṗ)
        B_pdd = np.einsum('ijab,a,b->ij', C_ROT, p, pdd)    # C(p, p̈)
        A_pd = rotation_homogeneous(pd)                      # C(ṗ, ṗ)
        y = A @ ub
        yd = 2.0 * B_pd @ ub + A @ ud
        ydd = 2.0 * B_pdd @ ub + 2.0 * A_pd @ ub + 4.0 * B_pd @ ud + A @ udd
        J = np.zeros((3, nl), dtype=np.result_type(q, qd, qdd))
        yd_q = np.zeros_like(J)
        ydd_q = np.zeros_like(J)
        ydd_qd = np.zeros_like(J)
        if self.delta:
            rs = self._sl_R
            y = y + q[self.idx[rs]]
            yd = yd + qd[self.idx[rs]]
            ydd = ydd + qdd[self.idx[rs]]
            J[:, rs] = np.eye(3)
        ps = self._sl_p
        J[:, ps] = d_rot_times(p, ub)
        yd_q[:, ps] = d_rot_times(pd, ub) + d_rot_times(p, ud)
        ydd_q[:, ps] = d_rot_times(pdd, ub) + 2.0 * d_rot_times(pd, ud) + d_rot_times(p, udd)
        if self.L is not None:
            es = self._sl_e
            J[:, es] = A @ self.L
            yd_q[:, es] = 2.0 * B_pd @ self.L
            ydd_q[:, es] = (2.0 * B_pdd + 2.0 * A_pd) @ self.L
        ydd_qd[:] = 2.0 * yd_q
        return Jet(y, yd, ydd, J, yd_q, ydd_q, ydd_qd)

    def hessian(self, q, f):
        """∂²(f · y)/∂q² over the local coordinates (nl × nl), exact."""
        H = np.zeros((self.nl, self.nl), dtype=np.result_type(q, f))
        if self.body is None:
            return H
        p = q[self.body.p_idx]
        ub = self.y0 if self.L is None else self.y0 + self.L @ q[self.idx[self._sl_e]]
        ps = self._sl_p
        H[ps, ps] = hessian_rot(f, ub)
        if self.L is not None:
            es = self._sl_e
            Hpe = mixed_rot(f, p) @ self.L
            H[ps, es] = Hpe
            H[es, ps] = Hpe.T
        return H
