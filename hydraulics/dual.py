"""Forward-mode dual numbers: a value with directional derivatives, optionally mixed second ones.

A :class:`Dual` ``a`` carries the value ``a.v`` (float), the derivatives ``a.d``
(1-D numpy array, one entry per seed direction) and, optionally, a block of mixed
second derivatives ``a.e[r, c] = ∂²a/∂s_r∂s_c`` between two groups of directions,
the rows ``R`` and the columns ``C`` of a :class:`MixedPairs` layout (for the
cylinder: the interface directions x_n, v_n against the design directions, so that
the interface Jacobian carries its design tangent).  Every operation applies the
chain rule exactly, so the circuit equations, written once, give their values, their
Newton Jacobian, their tangents and (with ``e``) the tangents of that Jacobian:

    (a b).e  = a e_b + b e_a + a_R ⊗ b_C + b_R ⊗ a_C
    f(a).e   = f'(a) e_a + f''(a) a_R ⊗ a_C

Plain floats mix freely with duals (constants), and first-order duals with
second-order ones (their ``e`` is zero).
"""
from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np


@dataclass(frozen=True, eq=False)
class MixedPairs:
    """Which derivative slots form the rows R and the columns C of the mixed block ``e``
    (slices or integer index arrays)."""

    rows: slice | np.ndarray
    cols: slice | np.ndarray

    def zeros(self, n: int) -> np.ndarray:
        """An empty block for derivative vectors of length n."""
        slots = np.arange(n)
        return np.zeros((slots[self.rows].size, slots[self.cols].size))

    def outer(self, a: np.ndarray, b: np.ndarray) -> np.ndarray:
        """a_R ⊗ b_C + b_R ⊗ a_C (symmetrised product term)."""
        r, c = self.rows, self.cols
        return a[r, None] * b[c] + b[r, None] * a[c]

    def square(self, a: np.ndarray) -> np.ndarray:
        """a_R ⊗ a_C."""
        return a[self.rows, None] * a[self.cols]


class Dual:
    """Value ``v`` with directional derivatives ``d`` (and mixed second derivatives ``e`` on ``pairs``)."""

    __slots__ = ("v", "d", "e", "pairs")

    def __init__(self, v: float, d: np.ndarray, e: np.ndarray | None = None, pairs: MixedPairs | None = None):
        self.v = v
        self.d = d
        self.e = e
        self.pairs = pairs

    def __repr__(self) -> str:
        return f"Dual({self.v!r}, {self.d!r}{'' if self.e is None else f', e={self.e!r}'})"

    def _unary(self, f: float, df: float, d2f: float) -> "Dual":
        """f(self) from f, f' and f'' at self.v."""
        d, e = self.d, self.e
        if e is None:
            return Dual(f, d * df)
        pairs = self.pairs
        return Dual(f, d * df, e * df + d[pairs.rows, None] * (d2f * d[pairs.cols]), pairs)

    def __add__(self, o):
        if isinstance(o, Dual):
            return Dual(self.v + o.v, self.d + o.d, *_sum_e(self, o, 1.0))
        return Dual(self.v + o, self.d, self.e, self.pairs)

    __radd__ = __add__

    def __sub__(self, o):
        if isinstance(o, Dual):
            return Dual(self.v - o.v, self.d - o.d, *_sum_e(self, o, -1.0))
        return Dual(self.v - o, self.d, self.e, self.pairs)

    def __rsub__(self, o):
        return Dual(o - self.v, -self.d, None if self.e is None else -self.e, self.pairs)

    def __neg__(self):
        return Dual(-self.v, -self.d, None if self.e is None else -self.e, self.pairs)

    def __mul__(self, o):
        if isinstance(o, Dual):
            a, b = self.d, o.d
            pairs = self.pairs or o.pairs
            if pairs is None:
                return Dual(self.v * o.v, a * o.v + b * self.v)
            r, c = pairs.rows, pairs.cols
            e = a[r, None] * b[c] + b[r, None] * a[c]
            if self.e is not None:
                e += o.v * self.e
            if o.e is not None:
                e += self.v * o.e
            return Dual(self.v * o.v, a * o.v + b * self.v, e, pairs)
        return Dual(self.v * o, self.d * o, None if self.e is None else self.e * o, self.pairs)

    __rmul__ = __mul__

    def reciprocal(self) -> "Dual":
        """1/a: f' = -1/a², f'' = 2/a³."""
        r = 1.0 / self.v
        return self._unary(r, -r * r, 2.0 * r * r * r)

    def __truediv__(self, o):
        if isinstance(o, Dual):
            if self.pairs is None and o.pairs is None:
                q = self.v / o.v
                return Dual(q, (self.d - o.d * q) / o.v)
            return self * o.reciprocal()
        return self * (1.0 / o)

    def __rtruediv__(self, o):
        """o/a for a constant o: f' = -o/a², f'' = 2 o/a³."""
        r = o / self.v
        return self._unary(r, -r / self.v, 2.0 * r / (self.v * self.v))

    def __pow__(self, a: float):
        """x**a for a constant exponent a: f' = a x**(a-1), f'' = a (a-1) x**(a-2)."""
        if a == 1.0:
            return self
        r = self.v ** a
        df = a * r / self.v
        return self._unary(r, df, (a - 1.0) * df / self.v)


def _sum_e(a: Dual, b: Dual, sign: float):
    """(e, pairs) of a + sign b."""
    ae, be = a.e, b.e
    if be is None:
        return ae, a.pairs
    if ae is None:
        return (be if sign > 0.0 else -be), b.pairs
    return (ae + be if sign > 0.0 else ae - be), a.pairs


def value(x) -> float:
    """Value part of a dual, or the float itself."""
    return x.v if isinstance(x, Dual) else float(x)


def tanh(x):
    """tanh(x): f' = 1 - tanh², f'' = -2 tanh (1 - tanh²)."""
    if isinstance(x, Dual):
        r = math.tanh(x.v)
        return x._unary(r, 1.0 - r * r, -2.0 * r * (1.0 - r * r))
    return math.tanh(x)


def _sigma(w: float) -> float:
    return 1.0 / (1.0 + math.exp(-w)) if w > -700.0 else 0.0


def _logistic(w):
    """sigma(w) = 1 / (1 + exp(-w)): f' = sigma (1 - sigma), f'' = f' (1 - 2 sigma)."""
    s = _sigma(value(w))
    if isinstance(w, Dual):
        ds = s * (1.0 - s)
        return w._unary(s, ds, ds * (1.0 - 2.0 * s))
    return s


def _softplus(w):
    """ln(1 + exp(w)) without overflow: f' = sigma(w), f'' = sigma (1 - sigma)."""
    wv = value(w)
    r = max(wv, 0.0) + math.log1p(math.exp(-abs(wv)))
    if isinstance(w, Dual):
        s = _sigma(wv)
        return w._unary(r, s, s * (1.0 - s))
    return r


def logistic(z, eps):
    """Smooth step sigma(z/eps) -> H(z) as eps -> 0."""
    return _logistic(z / eps)


def softplus(z, eps):
    """Smooth ramp eps ln(1 + exp(z/eps)) -> max(z, 0) as eps -> 0; d/dz = sigma(z/eps)."""
    return eps * _softplus(z / eps)
