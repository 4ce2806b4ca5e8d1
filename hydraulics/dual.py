"""Forward-mode dual numbers: a value with directional derivatives, and the mixed second derivatives of the stage data.

A :class:`Dual` ``a`` carries the value ``a.v`` (float), the derivatives ``a.d``
(1-D numpy array, one entry per seed direction) and, optionally, a block of mixed
second derivatives ``a.e[r, c] = ∂²a/∂s_r∂s_c`` between two groups of directions,
the rows ``R`` and the columns ``C`` of a :class:`MixedPairs` layout (for the
cylinder: the interface directions x_n, v_n against the design directions, so that
the interface Jacobian carries its design tangent).  The value may also be an array of
values (then ``d`` and ``e`` carry the same leading axis): a vector of duals, one per node,
for the linear operations between the stages (``a[i]`` is its dual i).

Duals compute the circuit constants once per parameter set (first order, through
every operation here) and carry the stage data between the stages: masses, inflows,
the stroke, whose mixed blocks pass through the linear operations (sums, differences,
products with a float).  The nonlinear circuit equations with their mixed second
derivatives run compiled (`circuit.py`, `kernels.py`); a nonlinear operation on a dual
with a mixed block is refused.  Plain floats mix freely with duals (constants).
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np


@dataclass(frozen=True, eq=False)
class MixedPairs:
    """Which derivative slots form the rows R and the columns C of the mixed block ``e`` (slices)."""

    rows: slice
    cols: slice

    def zeros(self, n: int) -> np.ndarray:
        """An empty block for derivative vectors of length n."""
        slots = np.arange(n)
        return np.zeros((slots[self.rows].size, slots[self.cols].size))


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

    def __getitem__(self, i: int) -> "Dual":
        """Dual i of a vector of duals."""
        return Dual(float(self.v[i]), self.d[i], None if self.e is None else self.e[i], self.pairs)

    def _first_order(self) -> "Dual":
        if self.e is not None:
            raise TypeError("a nonlinear operation on a dual with mixed second derivatives: "
                            "these pass through linear operations only (the equations run in kernels.py)")
        return self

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
            self._first_order(), o._first_order()
            return Dual(self.v * o.v, self.d * o.v + o.d * self.v)
        return Dual(self.v * o, self.d * o, None if self.e is None else self.e * o, self.pairs)

    __rmul__ = __mul__

    def __truediv__(self, o):
        if isinstance(o, Dual):
            self._first_order(), o._first_order()
            q = self.v / o.v
            return Dual(q, (self.d - o.d * q) / o.v)
        return self * (1.0 / o)

    def __rtruediv__(self, o):
        """o/a for a constant o: f' = -o/a²."""
        r = o / self.v
        return Dual(r, self._first_order().d * (-r / self.v))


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
