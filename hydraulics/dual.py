"""Forward-mode dual numbers: a value with a vector of directional derivatives.

A :class:`Dual` ``a = a.v + a.d·ε`` carries the value ``a.v`` (float) and the
derivatives ``a.d`` (1-D numpy array, one entry per seed direction).  Every
operation applies the chain rule exactly, so the circuit equations, written
once, give their values, their Newton Jacobian and their tangents.  Plain
floats mix freely with duals (they are constants, derivative zero).
"""
from __future__ import annotations

import math

import numpy as np


class Dual:
    """Value ``v`` with directional derivatives ``d`` (chain rule on every operation)."""

    __slots__ = ("v", "d")

    def __init__(self, v: float, d: np.ndarray):
        self.v = v
        self.d = d

    def __repr__(self) -> str:
        return f"Dual({self.v!r}, {self.d!r})"

    def __add__(self, o):
        if isinstance(o, Dual):
            return Dual(self.v + o.v, self.d + o.d)
        return Dual(self.v + o, self.d)

    __radd__ = __add__

    def __sub__(self, o):
        if isinstance(o, Dual):
            return Dual(self.v - o.v, self.d - o.d)
        return Dual(self.v - o, self.d)

    def __rsub__(self, o):
        return Dual(o - self.v, -self.d)

    def __neg__(self):
        return Dual(-self.v, -self.d)

    def __mul__(self, o):
        if isinstance(o, Dual):
            return Dual(self.v * o.v, self.d * o.v + o.d * self.v)
        return Dual(self.v * o, self.d * o)

    __rmul__ = __mul__

    def __truediv__(self, o):
        if isinstance(o, Dual):
            q = self.v / o.v
            return Dual(q, (self.d - o.d * q) / o.v)
        return Dual(self.v / o, self.d / o)

    def __rtruediv__(self, o):
        q = o / self.v
        return Dual(q, self.d * (-q / self.v))

    def __pow__(self, a: float):
        """x**a for a constant exponent a: d(x**a) = a x**(a-1) dx."""
        r = self.v ** a
        return Dual(r, self.d * (a * r / self.v))


def value(x) -> float:
    """Value part of a dual, or the float itself."""
    return x.v if isinstance(x, Dual) else float(x)


def tanh(x):
    """tanh(x), d tanh(x) = (1 - tanh(x)^2) dx."""
    if isinstance(x, Dual):
        r = math.tanh(x.v)
        return Dual(r, x.d * (1.0 - r * r))
    return math.tanh(x)


def _logistic(w):
    """sigma(w) = 1 / (1 + exp(-w)), d sigma = sigma (1 - sigma) dw."""
    wv = value(w)
    s = 1.0 / (1.0 + math.exp(-wv)) if wv > -700.0 else 0.0
    if isinstance(w, Dual):
        return Dual(s, w.d * (s * (1.0 - s)))
    return s


def _softplus(w):
    """ln(1 + exp(w)) without overflow, d = sigma(w) dw."""
    wv = value(w)
    r = max(wv, 0.0) + math.log1p(math.exp(-abs(wv)))
    if isinstance(w, Dual):
        return Dual(r, w.d * _logistic(wv))
    return r


def logistic(z, eps):
    """Smooth step sigma(z/eps) -> H(z) as eps -> 0."""
    return _logistic(z / eps)


def softplus(z, eps):
    """Smooth ramp eps ln(1 + exp(z/eps)) -> max(z, 0) as eps -> 0; d/dz = sigma(z/eps)."""
    return eps * _softplus(z / eps)
