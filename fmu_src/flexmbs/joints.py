"""Joints as sets of scalar constraint equations over marker jets.

Every scalar constraint is  Φ = Σ_t c_t(t) (y_a,t · y_b,t) + c0(t),  a sum of dot
products of marker vectors (points, axes, or constant ground vectors) with time
coefficients.  Spherical, revolute, prismatic, fixed joints and the driving
constraints are such sums.  The index-1 constraint row with Baumgarte stabilisation
(eq. 1 of the method) is

    g = Φ̈ + 2 α_B Φ̇ + β_B² Φ = 0 ,

and the dynamics rows receive Φ_qᵀ λ.  With D = y_a·y_b:

    Ḋ = ẏ_a·y_b + y_a·ẏ_b ,   D̈ = ÿ_a·y_b + 2 ẏ_a·ẏ_b + y_a·ÿ_b ,
    ∂²D/∂q² = J_aᵀ J_b + J_bᵀ J_a + H_a(y_b) + H_b(y_a)

and every partial of g follows exactly from the marker jets.
"""
import numpy as np

from .functions import Constant


class Equation:
    """One scalar constraint: terms [(coef_fn, marker_a, marker_b)], offset function c0."""

    def __init__(self, terms, offset=None, name=''):
        self.terms, self.offset, self.name = terms, offset or Constant(value=0.0), name
        idx = np.unique(np.concatenate([np.concatenate([a.idx, b.idx]) for _, a, b in terms]).astype(int))
        self.idx = idx
        self.pos = [(np.searchsorted(idx, a.idx), np.searchsorted(idx, b.idx)) for _, a, b in terms]

    def evaluate(self, t, jets, q, qd, qdd, alpha, beta, lam=None):
        """g and its partials over the local coordinates; H = λ ∂²Φ/∂q² if λ is given."""
        nl = len(self.idx)
        dt = np.result_type(q, *(jets[id(a)].y for _, a, _ in self.terms))
        phi = np.zeros(3, dtype=dt)                      # Φ, Φ̇, Φ̈
        phi_q = np.zeros(nl, dtype=dt)
        phid_q = np.zeros(nl, dtype=dt)
        phidd_q = np.zeros(nl, dtype=dt)
        phidd_qd = np.zeros(nl, dtype=dt)
        H = np.zeros((nl, nl), dtype=dt) if lam is not None else None
        for (cf, ma, mb), (pa, pb) in zip(self.terms, self.pos):
            c, cd, cdd = cf(t)
            ja, jb = jets[id(ma)], jets[id(mb)]
            D = ja.y @ jb.y
            Dd = ja.yd @ jb.y + ja.y @ jb.yd
            Ddd = ja.ydd @ jb.y + 2.0 * ja.yd @ jb.yd + ja.y @ jb.ydd
            D_q, Dd_q, Ddd_q, Ddd_qd = (np.zeros(nl, dtype=dt) for _ in range(4))
            for (j1, j2, p1) in ((ja, jb, pa), (jb, ja, pb)):
                np.add.at(D_q, p1, j2.y @ j1.J)
                np.add.at(Dd_q, p1, j2.y @ j1.yd_q + j2.yd @ j1.J)
                np.add.at(Ddd_q, p1, j2.y @ j1.ydd_q + j2.ydd @ j1.J + 2.0 * j2.yd @ j1.yd_q)
                np.add.at(Ddd_qd, p1, j2.y @ j1.ydd_qd + 2.0 * j2.yd @ j1.J)
            phi += np.array([c * D, cd * D + c * Dd, cdd * D + 2.0 * cd * Dd + c * Ddd])
            phi_q += c * D_q
            phid_q += cd * D_q + c * Dd_q
            phidd_q += cdd * D_q + 2.0 * cd * Dd_q + c * Ddd_q
            phidd_qd += 2.0 * cd * D_q + c * Ddd_qd
            if H is not None and c != 0.0:
                s = lam * c
                cross = ja.J.T @ jb.J
                H[np.ix_(pa, pb)] += s * cross
                H[np.ix_(pb, pa)] += s * cross.T
                H[np.ix_(pa, pa)] += s * ma.hessian(q, jb.y)
                H[np.ix_(pb, pb)] += s * mb.hessian(q, ja.y)
        o, od, odd = self.offset(t)
        phi += np.array([o, od, odd])
        g = phi[2] + 2.0 * alpha * phi[1] + beta * beta * phi[0]
        g_q = phidd_q + 2.0 * alpha * phid_q + beta * beta * phi_q
        g_qd = phidd_qd + 2.0 * alpha * phi_q
        return g, phi, phi_q, g_q, g_qd, H


def _const(v):
    return Constant(value=v)


class Joint:
    """A named group of equations; `kind` is informative (reactions are reported per joint)."""

    def __init__(self, name, kind, equations, markers):
        self.name, self.kind, self.equations, self.markers = name, kind, equations, markers


def point_coincidence(r1, r2, ground_axes):
    """(r1 − r2)·e_i = 0, i = x, y, z."""
    return [Equation([(_const(1.0), r1, e), (_const(-1.0), r2, e)], name=f'r·e{i}')
            for i, e in enumerate(ground_axes)]


def perpendicular(u, v, value=0.0):
    """u·v − value = 0 (value: the initial dot product, so the joint is assembled as placed)."""
    return Equation([(_const(1.0), u, v)], offset=_const(-value), name='u·v')


def transverse(r1, r2, axis, value=0.0):
    """(r2 − r1)·axis − value = 0."""
    return Equation([(_const(1.0), r2, axis), (_const(-1.0), r1, axis)], offset=_const(-value), name='d·a')


class _Scaled:
    """s·f(t) for a time function f, with derivatives."""

    def __init__(self, f, s=1.0, trig=None):
        self.f, self.s, self.trig = f, s, trig

    def __call__(self, t):
        th, thd, thdd = self.f(t)
        if self.trig == 'cos':
            return (self.s * np.cos(th), -self.s * np.sin(th) * thd,
                    self.s * (-np.cos(th) * thd * thd - np.sin(th) * thdd))
        if self.trig == 'sin':
            return (self.s * np.sin(th), self.s * np.cos(th) * thd,
                    self.s * (-np.sin(th) * thd * thd + np.cos(th) * thdd))
        return self.s * th, self.s * thd, self.s * thdd


def driven_angle(x1, y1, x2, angle):
    """x2·y1 cos θ(t) − x2·x1 sin θ(t) = 0: x2 rotated by θ(t) from x1 towards y1."""
    return Equation([(_Scaled(angle, 1.0, 'cos'), x2, y1), (_Scaled(angle, -1.0, 'sin'), x2, x1)],
                    name='driven angle')


class _NegatedShift:
    """−(offset0 + s(t)) with derivatives."""

    def __init__(self, s, offset0):
        self.s, self.offset0 = s, offset0

    def __call__(self, t):
        s, sd, sdd = self.s(t)
        return -(self.offset0 + s), -sd, -sdd


def driven_translation(r1, r2, axis, offset0, displacement):
    """(r2 − r1)·axis − offset0 − s(t) = 0."""
    return Equation([(_const(1.0), r2, axis), (_const(-1.0), r1, axis)],
                    offset=_NegatedShift(displacement, offset0), name='driven translation')
