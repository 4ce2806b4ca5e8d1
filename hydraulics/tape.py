"""The circuit equations recorded once as a tape of jet operations, which `kernels.evaluate` runs compiled.

`circuit.py` writes each equation once, in ordinary arithmetic on :class:`Var` operands (``+``, ``-``,
``*``, ``/``, ``**`` a float, `tanh`, `softplus`, `logistic`, `eos_pressure`).  Evaluated on the inputs
of a :class:`Tape`, it records one row (opcode, out, a, b) and a float parameter per operation.  A tape is
a straight line: the equations take no branch on their values (a valve edge that is closed has opening 0,
so its orifice term is exactly zero).
"""
from __future__ import annotations

import numpy as np

from .compiled import kernels as K


class Tape:
    """Rows of jet operations on numbered slots; the first ``n_inputs`` slots are the inputs."""

    def __init__(self, n_inputs: int):
        self.rows: list[tuple[int, int, int, int]] = []
        self.params: list[float] = []
        self.n_slots = n_inputs
        self.inputs = [Var(self, i) for i in range(n_inputs)]

    def emit(self, op: int, a: "Var", b: "Var | None" = None, param: float = 0.0) -> "Var":
        """Record out = op(a, b; param) into a new slot."""
        out = Var(self, self.n_slots)
        self.n_slots += 1
        self.rows.append((op, out.slot, a.slot, a.slot if b is None else b.slot))
        self.params.append(float(param))
        return out

    def compiled(self, outputs) -> "CompiledTape":
        """The tape as arrays for `kernels.evaluate`, with the slots of ``outputs`` (Vars) to return."""
        return CompiledTape(np.array(self.rows, dtype=np.int64).reshape(-1, 4), np.array(self.params),
                            self.n_slots, np.array([o.slot for o in outputs], dtype=np.int64))


class CompiledTape:
    """A recorded tape: rows, parameters, number of slots and the output slots."""

    def __init__(self, rows: np.ndarray, params: np.ndarray, n_slots: int, outputs: np.ndarray):
        self.rows, self.params, self.n_slots, self.outputs = rows, params, n_slots, outputs

    def evaluate(self, eos, inputs, inputs_d, inputs_e, nc: int = 0):
        """(values, d, e) of the outputs (see `kernels.evaluate`)."""
        return K.evaluate(self.rows, self.params, self.n_slots, eos, inputs, inputs_d, inputs_e, self.outputs, nc)


class Var:
    """A slot of a tape; arithmetic records operations."""

    __slots__ = ("tape", "slot")

    def __init__(self, tape: Tape, slot: int):
        self.tape = tape
        self.slot = slot

    def _emit(self, op, b=None, param=0.0):
        return self.tape.emit(op, self, b, param)

    def __add__(self, o):
        return self._emit(K.ADD, o) if isinstance(o, Var) else self._emit(K.SHIFT, param=o)

    __radd__ = __add__

    def __sub__(self, o):
        return self._emit(K.SUB, o) if isinstance(o, Var) else self._emit(K.SHIFT, param=-o)

    def __rsub__(self, o):
        return (-self) + o

    def __neg__(self):
        return self._emit(K.SCALE, param=-1.0)

    def __mul__(self, o):
        return self._emit(K.MUL, o) if isinstance(o, Var) else self._emit(K.SCALE, param=o)

    __rmul__ = __mul__

    def reciprocal(self) -> "Var":
        return self._emit(K.RECIPROCAL)

    def __truediv__(self, o):
        return self * o.reciprocal() if isinstance(o, Var) else self * (1.0 / o)

    def __rtruediv__(self, o):
        return self.reciprocal() * o

    def __pow__(self, k: float):
        return self if k == 1.0 else self._emit(K.POWER, param=k)


def tanh(x: Var) -> Var:
    """tanh x."""
    return x._emit(K.TANH)


def logistic(z: Var, eps) -> Var:
    """Smooth step σ(z/ε) → H(z) as ε → 0, σ(w) = 1/(1 + e^-w)."""
    return (z / eps)._emit(K.LOGISTIC)


def softplus(z: Var, eps) -> Var:
    """Smooth ramp ε ln(1 + e^(z/ε)) → max(z, 0) as ε → 0; d/dz = σ(z/ε)."""
    return eps * (z / eps)._emit(K.SOFTPLUS)


def eos_pressure(rho: Var, temperature: Var, node: int) -> Var:
    """p_EOS(ρ_l, T) at a node: its value and partials are the node's row of the equation-of-state input."""
    return rho.tape.emit(K.EOS, rho, temperature, node)
