"""Forward-mode dual numbers over arrays: values with directional derivatives, optionally mixed second ones.

A :class:`Dual` ``a`` carries the value ``a.v`` (a float, or an array of shape S: one
entry per circuit node or valve edge), the derivatives ``a.d`` (shape S + (n,), one
entry per seed direction) and, optionally, a block of mixed second derivatives
``a.e[..., r, c] = ∂²a/∂s_r∂s_c`` (shape S + (|R|, |C|)) between two groups of
directions, the rows ``R`` and the columns ``C`` of a :class:`MixedPairs` layout (for
the cylinder: the interface directions x_n, v_n against the design directions, so that
the interface Jacobian carries its design tangent).  Every operation is elementwise
over S (numpy broadcasting: a scalar dual meets an array of them) and applies the
chain rule exactly, so the circuit equations, written once over node arrays, give
their values (called with float arrays), their Newton Jacobian, their tangents and
(with ``e``) the tangents of that Jacobian:

    (a b).e  = a e_b + b e_a + a_R ⊗ b_C + b_R ⊗ a_C
    f(a).e   = f'(a) e_a + f''(a) a_R ⊗ a_C
    (A a)    = A a.v, A a.d, A a.e       for a constant matrix A acting on S (``A @ a``)

Plain floats and float arrays mix freely with duals (constants), and first-order duals
with second-order ones (their ``e`` is zero).
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np


@dataclass(frozen=True, eq=False)
class MixedPairs:
    """Which derivative slots form the rows R and the columns C of the mixed block ``e``
    (slices or integer index arrays)."""

    rows: slice | np.ndarray
    cols: slice | np.ndarray

    def zeros(self, n: int, shape: tuple = ()) -> np.ndarray:
        """An empty block for derivative vectors of length n (values of shape ``shape``)."""
        slots = np.arange(n)
        return np.zeros(shape + (slots[self.rows].size, slots[self.cols].size))

    def outer(self, a: np.ndarray, b: np.ndarray) -> np.ndarray:
        """a_R ⊗ b_C + b_R ⊗ a_C (symmetrised product term), per value."""
        r, c = self.rows, self.cols
        return a[..., r, None] * b[..., None, c] + b[..., r, None] * a[..., None, c]

    def square(self, a: np.ndarray, weight=1.0) -> np.ndarray:
        """weight a_R ⊗ a_C, per value (``weight`` of the values' shape)."""
        return a[..., self.rows, None] * (per_block(weight) * a[..., None, self.cols])


def per_slot(v):
    """v broadcast against derivative vectors (one trailing axis)."""
    return v[..., None] if isinstance(v, np.ndarray) else v


def per_block(v):
    """v broadcast against mixed blocks (two trailing axes)."""
    return v[..., None, None] if isinstance(v, np.ndarray) else v


class Dual:
    """Value ``v`` with directional derivatives ``d`` (and mixed second derivatives ``e`` on ``pairs``)."""

    __slots__ = ("v", "d", "e", "pairs")
    #: numpy arrays on the left of an operator defer to Dual's reflected operators
    __array_ufunc__ = None

    def __init__(self, v, d: np.ndarray, e: np.ndarray | None = None, pairs: MixedPairs | None = None):
        self.v = v
        self.d = d
        self.e = e
        self.pairs = pairs

    def __repr__(self) -> str:
        return f"Dual({self.v!r}, {self.d!r}{'' if self.e is None else f', e={self.e!r}'})"

    def __getitem__(self, index) -> "Dual":
        """Entries of an array dual (index over the values' shape)."""
        return Dual(self.v[index], self.d[index], None if self.e is None else self.e[index], self.pairs)

    def _unary(self, f, df, d2f) -> "Dual":
        """f(self) from f, f' and f'' at self.v."""
        d, e = self.d, self.e
        if e is None:
            return Dual(f, d * per_slot(df))
        return Dual(f, d * per_slot(df), e * per_block(df) + self.pairs.square(d, d2f), self.pairs)

    def __add__(self, o):
        if isinstance(o, Dual):
            v = self.v + o.v
            return Dual(v, self.d + o.d, *_sum_e(self, o, 1.0, v))
        v = self.v + o
        return Dual(v, _broadcast(self.d, v), *_sum_e(self, None, 1.0, v))

    __radd__ = __add__

    def __sub__(self, o):
        if isinstance(o, Dual):
            v = self.v - o.v
            return Dual(v, self.d - o.d, *_sum_e(self, o, -1.0, v))
        v = self.v - o
        return Dual(v, _broadcast(self.d, v), *_sum_e(self, None, 1.0, v))

    def __rsub__(self, o):
        return -self + o

    def __neg__(self):
        return Dual(-self.v, -self.d, None if self.e is None else -self.e, self.pairs)

    def __mul__(self, o):
        if isinstance(o, Dual):
            a, b = self.d, o.d
            v = self.v * o.v
            d = a * per_slot(o.v) + b * per_slot(self.v)
            pairs = self.pairs or o.pairs
            if pairs is None:
                return Dual(v, d)
            e = pairs.outer(a, b)
            if self.e is not None:
                e += self.e * per_block(o.v)
            if o.e is not None:
                e += o.e * per_block(self.v)
            return Dual(v, d, e, pairs)
        return Dual(self.v * o, self.d * per_slot(o), None if self.e is None else self.e * per_block(o),
                    self.pairs)

    __rmul__ = __mul__

    def __matmul__(self, o):
        raise TypeError("a dual acts on a constant matrix only from the right: A @ dual")

    def __rmatmul__(self, matrix: np.ndarray) -> "Dual":
        """A a for a constant matrix A acting on the values' (first) axis."""
        e = self.e
        return Dual(matrix @ self.v, matrix @ self.d,
                    None if e is None else (matrix @ e.reshape(len(e), -1)).reshape((len(matrix),) + e.shape[1:]),
                    self.pairs)

    def reciprocal(self) -> "Dual":
        """1/a: f' = -1/a², f'' = 2/a³."""
        r = 1.0 / self.v
        return self._unary(r, -r * r, 2.0 * r * r * r)

    def __truediv__(self, o):
        if isinstance(o, Dual):
            if self.pairs is None and o.pairs is None:
                q = self.v / o.v
                return Dual(q, (self.d - o.d * per_slot(q)) / per_slot(o.v))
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


def _broadcast(d: np.ndarray, v) -> np.ndarray:
    """Derivatives d (one trailing axis) broadcast to the values' shape v."""
    return d if d.ndim - 1 == np.ndim(v) else np.broadcast_to(d, np.shape(v) + d.shape[-1:])


def _sum_e(a: Dual, b: Dual | None, sign: float, v):
    """(e, pairs) of a + sign b (b None: a constant), the block broadcast to the values' shape v."""
    ae, be = a.e, None if b is None else b.e
    if be is None:
        e, pairs = ae, a.pairs
    elif ae is None:
        e, pairs = (be if sign > 0.0 else -be), b.pairs
    else:
        return (ae + be if sign > 0.0 else ae - be), a.pairs
    if e is not None and e.ndim - 2 < np.ndim(v):
        e = np.broadcast_to(e, np.shape(v) + e.shape[-2:])
    return e, pairs


def stack(items) -> Dual | np.ndarray:
    """One array (dual if any item is) from floats and scalar duals of the same slots (no mixed blocks)."""
    duals = [y for y in items if isinstance(y, Dual)]
    if not duals:
        return np.array(items, dtype=float)
    if any(y.e is not None for y in duals):
        raise ValueError("stack() takes first-order duals only")
    zero = np.zeros_like(duals[0].d)
    return Dual(np.array([value(y) for y in items]), np.array([y.d if isinstance(y, Dual) else zero for y in items]))


def value(x):
    """Value part of a dual, or the float (array) itself."""
    return x.v if isinstance(x, Dual) else x


def tanh(x):
    """tanh(x): f' = 1 - tanh², f'' = -2 tanh (1 - tanh²)."""
    r = np.tanh(value(x))
    if isinstance(x, Dual):
        return x._unary(r, 1.0 - r * r, -2.0 * r * (1.0 - r * r))
    return r


def _sigma(w):
    """1 / (1 + exp(-w)), the exponent bounded (sigma < 1e-304 below w = -700)."""
    return 1.0 / (1.0 + np.exp(-np.maximum(w, -700.0)))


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
    r = np.maximum(wv, 0.0) + np.log1p(np.exp(-np.abs(wv)))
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
