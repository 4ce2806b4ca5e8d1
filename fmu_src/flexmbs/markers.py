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

All partial derivatives are exact.  `MarkerSet` evaluates every marker of a system
at once (arrays over markers); local coordinates of a marker are always the ten
columns [R (3) | p (4) | e (3)], unused columns carry zeros.
"""
from dataclasses import dataclass

import numpy as np

from .compiled import kernels

N_LOCAL = kernels.N_LOCAL
_EXT = 7          # appended coordinates: identity quaternion (4) + zeros (3)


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
        self.elastic_idx = None if elastic_idx is None else np.asarray(elastic_idx, dtype=int)
        self.L = np.zeros((3, 3)) if elastic_idx is None else (np.eye(3) if kind == 'point' else -kernels.skew(self.y0))


@dataclass
class Jets:
    """Jets of all markers: values (M, 3) and partials (M, 3, 10) over local columns."""
    y: np.ndarray
    yd: np.ndarray
    ydd: np.ndarray
    J: np.ndarray        # ∂y/∂q = ∂ẏ/∂q̇ = ∂ÿ/∂q̈
    yd_q: np.ndarray     # ∂ẏ/∂q
    ydd_q: np.ndarray    # ∂ÿ/∂q   (∂ÿ/∂q̇ = 2 ∂ẏ/∂q)
    p: np.ndarray        # (M, 4) Euler parameters of the carrying body
    ub: np.ndarray       # (M, 3) ū = y0 + L e


class MarkerSet:
    """All markers of a system, evaluated together."""

    def __init__(self, markers, n):
        self.markers = list(markers)
        self.index = {id(m): i for i, m in enumerate(self.markers)}
        M = len(self.markers)
        self.n = n
        self._extended = {}
        self.R_idx = np.tile(np.arange(n + 4, n + 7), (M, 1))
        self.p_idx = np.tile(np.arange(n, n + 4), (M, 1))
        self.e_idx = np.tile(np.arange(n + 4, n + 7), (M, 1))
        self.delta = np.zeros(M)
        self.y0 = np.zeros((M, 3))
        self.L = np.zeros((M, 3, 3))
        self.cols = np.zeros((M, N_LOCAL), dtype=np.int64)   # global columns (0 where unused)
        self.valid = np.zeros((M, N_LOCAL), dtype=bool)
        self._subsets = {}
        for i, m in enumerate(self.markers):
            self.y0[i], self.L[i] = m.y0, m.L
            if m.body is None:
                continue
            self.p_idx[i] = m.body.p_idx
            self.cols[i, 3:7], self.valid[i, 3:7] = m.body.p_idx, True
            if m.kind == 'point':
                self.delta[i] = 1.0
                self.R_idx[i] = m.body.R_idx
                self.cols[i, 0:3], self.valid[i, 0:3] = m.body.R_idx, True
            if m.elastic_idx is not None:
                self.e_idx[i] = m.elastic_idx
                self.cols[i, 7:10], self.valid[i, 7:10] = m.elastic_idx, True
        self.record = self._record(slice(None))

    def _record(self, rows):
        """The `kernels.Markers` record of the markers `rows` (a slice or a list of indices)."""
        return kernels.pack(kernels.Markers, **{name: np.ascontiguousarray(getattr(self, name)[rows])
                                                for name in kernels.Markers._fields})

    def _extend(self, q, qd, qdd):
        """q, q̇, q̈ followed by the coordinates of ground markers: identity quaternion, zero translations.
        One buffer per dtype, overwritten by every call (the jets kernel returns new arrays)."""
        dt = np.result_type(q, qd, qdd)
        ext = self._extended.get(dt)
        if ext is None:
            ext = self._extended[dt] = np.zeros((3, self.n + _EXT), dtype=dt)
            ext[0, self.n] = 1.0
        ext[0, :self.n], ext[1, :self.n], ext[2, :self.n] = q, qd, qdd
        return ext[0], ext[1], ext[2]

    def jets(self, q, qd, qdd, rows=None):
        """Jets of all markers at global q, q̇, q̈, or of the markers `rows` (a tuple of indices) only, in that
        order."""
        record = self.record
        if rows is not None:
            if rows not in self._subsets:
                self._subsets[rows] = self._record(list(rows))
            record = self._subsets[rows]
        return Jets(*kernels.marker_jets(*self._extend(q, qd, qdd), record, True))
