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

from .compiled import kernels
from .functions import Constant


class Equation:
    """One scalar constraint: terms [(coef_fn, marker_a, marker_b)] and an offset function c0."""

    def __init__(self, terms, offset=None, name=''):
        self.terms, self.offset, self.name = terms, offset or Constant(value=0.0), name


class ConstraintSet:
    """All joint equations and the Euler-parameter normalisations, as the `kernels.Joints` record of
    `kernels.constraint_terms_into` (`at(t)`): the constraint rows, the forces Φ_qᵀλ and their Jacobian values
    are computed inside one kernel call of an evaluation (`kernels.joints_and_forces`).

    Terms of all equations are stacked (T terms); marker jets come from the
    `MarkerSet`; the forces Φ_qᵀλ enter the rows `force_rows`, the Jacobian values are COO data on fixed
    index arrays, in the kernel's order: ∂g/∂q = [side a, side b (T×10 each), the Hessian blocks λc (J_aᵀJ_b,
    J_bᵀJ_a, H_a(y_b), H_b(y_a)) (T×10×10 each), normalisation rows, 2λ_n I];
    ∂g/∂q̇ = [side a, side b, normalisation rows]; ∂F/∂z = [Φ_q and Φ_qᵀ of side a, of
    side b, then 2p and 2pᵀ of the normalisations].
    """

    def __init__(self, equations, markerset, n, bodies, baumgarte=(10.0, 10.0)):
        self.equations = list(equations)
        ms = markerset
        eq, a, b, coefs = [], [], [], []
        for i, e in enumerate(self.equations):
            for cf, ma, mb in e.terms:
                eq.append(i)
                a.append(ms.index[id(ma)])
                b.append(ms.index[id(mb)])
                coefs.append(cf)
        self.eq, self.a, self.b = (np.array(x, dtype=np.int64) for x in (eq, a, b))
        self.mj = len(self.equations)
        self.n = n
        self.c_const = np.array([cf(0.0)[0] if isinstance(cf, Constant) else 0.0 for cf in coefs])
        self.c_timed = [(t, cf) for t, cf in enumerate(coefs) if not isinstance(cf, Constant)]
        self.o_const = np.array([e.offset(0.0)[0] if isinstance(e.offset, Constant) else 0.0 for e in self.equations])
        self.o_timed = [(i, e.offset) for i, e in enumerate(self.equations) if not isinstance(e.offset, Constant)]
        self.p_idx = np.array([bd.p_idx for bd in bodies], dtype=np.int64).reshape(-1, 4)
        self.m = self.mj + len(bodies)
        rows = ((n + self.eq)[:, None] * np.ones(10, int)).ravel()
        ca, cb = ms.cols[self.a], ms.cols[self.b]
        sq = lambda r, c: (np.repeat(r[:, :, None], 10, axis=2).ravel(), np.repeat(c[:, None, :], 10, axis=1).ravel())
        h_blocks = [sq(ca, cb), sq(cb, ca), sq(ca, ca), sq(cb, cb)]
        ca, cb = ca.ravel(), cb.ravel()
        norm_rows, pc = ((n + self.mj + np.arange(len(bodies)))[:, None] * np.ones(4, int)).ravel(), self.p_idx.ravel()
        cat = np.concatenate
        self.pattern = {'q': (cat([rows, rows] + [r for r, _ in h_blocks] + [norm_rows, pc]),
                              cat([ca, cb] + [c for _, c in h_blocks] + [pc, pc])),
                        'qd': (cat([rows, rows, norm_rows]), cat([ca, cb, pc])),
                        'z': (cat([rows, ca, rows, cb, norm_rows, pc]), cat([ca, rows, cb, rows, pc, norm_rows]))}
        self.force_rows = cat([ca, cb, pc])
        T = len(self.eq)
        self.record = kernels.pack(kernels.Joints, eq=self.eq, a=self.a, b=self.b, c=np.zeros(T), cd=np.zeros(T),
                                   cdd=np.zeros(T), offset=np.zeros((3, self.mj)), norm_p=self.p_idx,
                                   force_rows=self.force_rows, baumgarte=np.array(baumgarte, dtype=float))
        self._t = None

    def at(self, t):
        """The record with c, ċ, c̈ of every term and c0, ċ0, c̈0 of every equation at t, written in place (for
        the last t asked only: Newton evaluates several times at one t; the kernels only read them)."""
        if t != self._t:
            r = self.record
            r.c[:], r.cd[:], r.cdd[:] = self.c_const, 0.0, 0.0
            for k, cf in self.c_timed:
                r.c[k], r.cd[k], r.cdd[k] = cf(t)
            r.offset[:] = 0.0
            r.offset[0] = self.o_const
            for i, fn in self.o_timed:
                r.offset[:, i] = fn(t)
            self._t = t
        return self.record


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
