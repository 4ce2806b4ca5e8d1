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
from .numerics import sum_by


class Equation:
    """One scalar constraint: terms [(coef_fn, marker_a, marker_b)] and an offset function c0."""

    def __init__(self, terms, offset=None, name=''):
        self.terms, self.offset, self.name = terms, offset or Constant(value=0.0), name


class ConstraintSet:
    """All joint equations and the Euler-parameter normalisations, evaluated together.

    Terms of all equations are stacked (T terms); marker jets come from the
    `MarkerSet`; contributions are returned as COO data on fixed index arrays.
    """

    def __init__(self, equations, markerset, n, bodies):
        self.equations = list(equations)
        ms = markerset
        eq, a, b, coefs = [], [], [], []
        for i, e in enumerate(self.equations):
            for cf, ma, mb in e.terms:
                eq.append(i)
                a.append(ms.index[id(ma)])
                b.append(ms.index[id(mb)])
                coefs.append(cf)
        self.eq, self.a, self.b = np.array(eq, int), np.array(a, int), np.array(b, int)
        self.mj = len(self.equations)
        self.n = n
        self.c_const = np.array([cf(0.0)[0] if isinstance(cf, Constant) else 0.0 for cf in coefs])
        self.c_timed = [(t, cf) for t, cf in enumerate(coefs) if not isinstance(cf, Constant)]
        self.o_const = np.array([e.offset(0.0)[0] if isinstance(e.offset, Constant) else 0.0 for e in self.equations])
        self.o_timed = [(i, e.offset) for i, e in enumerate(self.equations) if not isinstance(e.offset, Constant)]
        rows = (n + self.eq)[:, None] * np.ones(10, int)
        ca, cb = ms.cols[self.a], ms.cols[self.b]
        self.rows, self.cols_a, self.cols_b = rows, ca, cb
        sq = lambda r, c: (np.repeat(r[:, :, None], 10, axis=2), np.repeat(c[:, None, :], 10, axis=1))
        self.h_blocks = [sq(ca, cb), sq(cb, ca), sq(ca, ca), sq(cb, cb)]
        self.p_idx = np.array([bd.p_idx for bd in bodies], int).reshape(-1, 4)
        self.m = self.mj + len(bodies)
        self.norm_rows = (n + self.mj + np.arange(len(bodies)))[:, None] * np.ones(4, int)

    def _coefficients(self, t):
        T = len(self.eq)
        c, cd, cdd = self.c_const.copy(), np.zeros(T), np.zeros(T)
        for k, cf in self.c_timed:
            c[k], cd[k], cdd[k] = cf(t)
        o = np.zeros((3, self.mj))
        o[0] = self.o_const
        for i, fn in self.o_timed:
            o[:, i] = fn(t)
        return c, cd, cdd, o

    def phi(self, t, jets):
        """Φ, Φ̇, Φ̈ of the joint equations (3, mj)."""
        c, cd, cdd, o = self._coefficients(t)
        a, b = self.a, self.b
        D = np.sum(jets.y[a] * jets.y[b], axis=1)
        Dd = np.sum(jets.yd[a] * jets.y[b] + jets.y[a] * jets.yd[b], axis=1)
        Ddd = np.sum(jets.ydd[a] * jets.y[b] + 2.0 * jets.yd[a] * jets.yd[b] + jets.y[a] * jets.ydd[b], axis=1)
        bc = lambda w: sum_by(self.eq, w, self.mj)
        return np.array([bc(c * D), bc(cd * D + c * Dd), bc(cdd * D + 2.0 * cd * Dd + c * Ddd)]) + o, (c, cd, cdd)

    def evaluate(self, t, jets, markerset, q, qd, qdd, lam, alpha, beta, add=None):
        """g = Φ̈ + 2α Φ̇ + β² Φ (m,), the forces Φ_qᵀλ as (rows, values), and Jacobian data via `add`."""
        (phi, (c, cd, cdd)) = self.phi(t, jets)
        g = np.empty(self.m, dtype=phi.dtype)
        g[:self.mj] = phi[2] + 2.0 * alpha * phi[1] + beta * beta * phi[0]
        lam_t = lam[self.eq]
        force_rows, force_vals = [], []
        for s, o, cols in ((self.a, self.b, self.cols_a), (self.b, self.a, self.cols_b)):
            D_q = np.einsum('ti,tij->tj', jets.y[o], jets.J[s])
            phi_q = c[:, None] * D_q
            force_rows.append(cols.ravel())
            force_vals.append((lam_t[:, None] * phi_q).ravel())
            if add is None:
                continue
            Dd_q = np.einsum('ti,tij->tj', jets.y[o], jets.yd_q[s]) + np.einsum('ti,tij->tj', jets.yd[o], jets.J[s])
            Ddd_q = (np.einsum('ti,tij->tj', jets.y[o], jets.ydd_q[s]) + np.einsum('ti,tij->tj', jets.ydd[o], jets.J[s])
                     + 2.0 * np.einsum('ti,tij->tj', jets.yd[o], jets.yd_q[s]))
            C, Cd, Cdd = c[:, None], cd[:, None], cdd[:, None]
            g_q = (Cdd * D_q + 2.0 * Cd * Dd_q + C * Ddd_q + 2.0 * alpha * (Cd * D_q + C * Dd_q)
                   + beta * beta * C * D_q)
            g_qd = 2.0 * Cd * D_q + 2.0 * C * Dd_q + 2.0 * alpha * C * D_q      # ∂D̈/∂q̇ = 2 ∂Ḋ/∂q
            add('q', self.rows.ravel(), cols.ravel(), g_q.ravel())
            add('qd', self.rows.ravel(), cols.ravel(), g_qd.ravel())
            add('z', self.rows.ravel(), cols.ravel(), phi_q.ravel())
            add('z', cols.ravel(), self.rows.ravel(), phi_q.ravel())
        if add is not None:
            w = (lam_t * c)[:, None, None]
            cross = np.einsum('tia,tib->tab', jets.J[self.a], jets.J[self.b])
            Ha = markerset.hessians(jets, self.a, jets.y[self.b])
            Hb = markerset.hessians(jets, self.b, jets.y[self.a])
            for (r, cl), blk in zip(self.h_blocks, (cross, np.transpose(cross, (0, 2, 1)), Ha, Hb)):
                add('q', r.ravel(), cl.ravel(), (w * blk).ravel())
        # Euler-parameter normalisation Φ = p·p − 1 of every body
        p, pd, pdd = q[self.p_idx], qd[self.p_idx], qdd[self.p_idx]
        phin = np.array([np.sum(p * p, 1) - 1.0, 2.0 * np.sum(p * pd, 1), 2.0 * np.sum(p * pdd + pd * pd, 1)])
        g[self.mj:] = phin[2] + 2.0 * alpha * phin[1] + beta * beta * phin[0]
        lam_n = lam[self.mj:, None]
        force_rows.append(self.p_idx.ravel())
        force_vals.append((2.0 * lam_n * p).ravel())
        if add is not None:
            r, cl = self.norm_rows.ravel(), self.p_idx.ravel()
            add('q', r, cl, (2.0 * pdd + 4.0 * alpha * pd + 2.0 * beta * beta * p).ravel())
            add('qd', r, cl, (4.0 * pd + 4.0 * alpha * p).ravel())
            add('z', r, cl, (2.0 * p).ravel())
            add('z', cl, r, (2.0 * p).ravel())
            add('q', cl, cl, (2.0 * lam_n * np.ones_like(p)).ravel())
        return g, np.concatenate(force_rows), np.concatenate(force_vals)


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
