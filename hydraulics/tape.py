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
        """The tape with copies of ``outputs`` (Vars) appended, so that they are its last slots."""
        for o in outputs:
            o._emit(K.SCALE, param=1.0)
        program = np.column_stack((np.array(self.rows, dtype=float).reshape(-1, 4), self.params))
        return CompiledTape(np.ascontiguousarray(program), len(self.inputs), self.n_slots, len(outputs))


class CompiledTape:
    """A recorded tape: its program (rows opcode, out, a, b, parameter), the numbers of input slots (the first),
    of slots and of output slots (the last)."""

    def __init__(self, program: np.ndarray, n_inputs: int, n_slots: int, n_outputs: int):
        self.program, self.n_inputs, self.n_slots, self.n_outputs = program, n_inputs, n_slots, n_outputs

    def jets(self, n: int, nc: int = 0) -> "Jets":
        """Jets of every slot for n derivative slots and nc mixed columns (0: first order)."""
        return Jets(self, n, nc)


class Jets:
    """The jets of every slot of a tape for one layout, kept between evaluations: values ``v``, derivatives ``d``
    (n_slots, n) and mixed blocks ``e`` (n_slots, kernels.MIXED_ROWS, nc).  The caller fills the input slots
    (the first ``tape.n_inputs``; the tape never writes them, so constants are written once); `evaluate`
    returns views of the outputs, valid until the next evaluation."""

    def __init__(self, tape: CompiledTape, n: int, nc: int):
        self.tape = tape
        self.v = np.zeros(tape.n_slots)
        self.d = np.zeros((tape.n_slots, n))
        self.e = np.zeros((tape.n_slots, K.MIXED_ROWS if nc else 0, nc))
        out = slice(tape.n_slots - tape.n_outputs, None)
        self.outputs = (self.v[out], self.d[out], self.e[out])

    def evaluate(self, eos: np.ndarray):
        """(values, d, e) of the outputs; eos: the equation of state at the nodes (kernels.EOS_COLUMNS)."""
        K.evaluate(self.tape.program, eos, self.v, self.d, self.e)
        return self.outputs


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
