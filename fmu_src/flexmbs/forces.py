"""Applied forces acting through markers: residual contribution −Q and its partials.

* `PointForce`: global force F(t) at a point marker, Q = Jᵀ F, ∂Q/∂q = H(F).
* `BodyTorque`: global torque τ(t) on a body frame (or at a beam node), virtual
  rotation δθ = A Ḡ δp (+ A δψ_node): Q_p = Ḡᵀ Aᵀ τ, Q_ψ = Aᵀ τ.
* `Actuator`: spring–damper–actuator between two point markers, length ℓ = |r2 − r1|,
  axial force F = −k(ℓ − ℓ0) − c ℓ̇ + u(t) (positive pushes the points apart),
  Q = F ∂ℓ/∂q with ∂ℓ/∂q = eᵀ J_d, ∂²ℓ/∂q² = J_dᵀ (I − e eᵀ)/ℓ J_d + H_d(e).
  The external part u is `force_function(t)` plus `input_force` (set by a co-simulation
  master, e.g. the hydraulic FMU's cylinder force).  Design tangents of u, k and c
  (`ActuatorTangents`, e.g. a co-simulation force law whose gains depend on the design)
  enter the pseudo-load as −∇F ∂ℓ/∂q, ∇F = ∇u − ∇k (ℓ − ℓ0) − ∇c ℓ̇.

The residual part −Q of every force and its partials −∂Q/∂q, −∂Q/∂q̇ are computed by
`kernels.applied_forces_add`, inside one kernel call of an evaluation (`kernels.joints_and_forces`), from
the `kernels.Forces` record `ForceTables` packs once at System build: the markers, bodies and parameters of
each force, with the time-dependent values (F(t), τ(t), u) filled in per call.  A force's time functions
are evaluated once per time t (`_VectorOfTime`): Newton evaluates the residual several times at one t.
"""
from dataclasses import dataclass

import numpy as np

from .compiled import kernels


class _VectorOfTime:
    """(f_x(t), f_y(t), f_z(t)) of three time functions, kept for the last t asked."""

    def __init__(self, functions):
        self.functions, self._t, self._value = functions, None, None

    def __call__(self, t):
        if t != self._t:
            self._value, self._t = np.array([f(t)[0] for f in self.functions]), t
        return self._value


class PointForce:
    """Global force F(t) at a point marker."""

    def __init__(self, name, marker, function_xyz):
        self.name, self.marker, self.f = name, marker, function_xyz
        self._value = _VectorOfTime(function_xyz)

    def bind(self, ms):
        self.i = ms.index[id(self.marker)]
        self.idx = ms.cols[self.i]

    def value(self, t):
        """F(t) (3,)."""
        return self._value(t)


class BodyTorque:
    """Global torque τ(t) on a body frame or, with `node_rot_idx`, at a beam node."""

    def __init__(self, name, body, function_xyz, node_rot_idx=None):
        self.name, self.body, self.f = name, body, function_xyz
        self.node_rot_idx = node_rot_idx
        self._value = _VectorOfTime(function_xyz)
        self.idx = np.concatenate([body.p_idx, [] if node_rot_idx is None else node_rot_idx]).astype(int)

    def bind(self, ms):
        pass

    def value(self, t):
        """τ(t) (3,)."""
        return self._value(t)


class Actuator:
    """Spring–damper–actuator between two point markers (local columns [marker1 | marker2])."""

    def __init__(self, name, marker1, marker2, stiffness=0.0, damping=0.0, free_length=None, force_function=None):
        self.name, self.m1, self.m2 = name, marker1, marker2
        self.k, self.c, self.l0 = float(stiffness), float(damping), free_length
        self.force_function = force_function
        self._function_value = None if force_function is None else _VectorOfTime([force_function])
        self.input_force = 0.0

    def bind(self, ms):
        self.markerset = ms
        self.i1, self.i2 = ms.index[id(self.m1)], ms.index[id(self.m2)]
        self.idx = np.concatenate([ms.cols[self.i1], ms.cols[self.i2]])

    def kinematics(self, jets):
        """ℓ, ℓ̇ and their partials ℓ_q (= ℓ̇_q̇), ℓ̇_q over `idx` from the jets of all markers
        (`kernels.actuator_kinematics`)."""
        return kernels.actuator_kinematics(jets.y, jets.yd, jets.J, jets.yd_q, self.i1, self.i2)

    def motion(self, q, qd, qdd):
        """`kinematics` at global q, q̇, q̈ from the jets of the actuator's two markers only."""
        jets = self.markerset.jets(q, qd, qdd, rows=(self.i1, self.i2))
        return kernels.actuator_kinematics(jets.y, jets.yd, jets.J, jets.yd_q, 0, 1)

    def external_force(self, t):
        """u = input_force + force_function(t) (the function's value kept for the last t asked)."""
        u = self.input_force
        if self.force_function is not None:
            u = u + self._function_value(t)[0]
        return u

    def force(self, t, length, velocity):
        """F = −k(ℓ − ℓ0) − c ℓ̇ + u(t) (`kernels.actuator_force`)."""
        return kernels.actuator_force(self.k, self.c, self.l0, self.external_force(t), length, velocity)

    def parameter_pseudo_load(self, motion, tangents):
        """−∇F ∂ℓ/∂q over `idx` (k × len(idx)) for the tangents of u, k, c at fixed motion (`motion`, the
        result of `kinematics`)."""
        length, velocity, l_q, _ = motion
        return -np.outer(tangents.force(self, length, velocity), l_q)

    def length_tangents(self, motion, dq, dqd):
        """∇ℓ = ℓ_q ∇q and ∇ℓ̇ = ℓ̇_q ∇q + ℓ_q ∇q̇ for tangents dq, dqd (k × n) at `motion` (`kinematics`)."""
        _, _, l_q, ld_q = motion
        return dq[:, self.idx] @ l_q, dq[:, self.idx] @ ld_q + dqd[:, self.idx] @ l_q


class ForceTables:
    """The applied forces of a system as the `kernels.Forces` record of `kernels.applied_forces_add`: point forces
    (marker, F(t)), torques (Euler-parameter columns, node-rotation columns or −1, τ(t)), actuators (markers, a
    row of k, c, ℓ0, u).  Indices are fixed at build; `at(t)` fills in the values that may change.  `pattern`:
    (rows, cols) of the kernel's Jacobian data per kind ('q', 'qd'), each force's columns × its columns, row by
    row: point forces, then torques, then actuators (the kernel's order)."""

    def __init__(self, forces, markerset):
        ms, k = markerset, kernels
        self.points = [f for f in forces if isinstance(f, PointForce)]
        self.torques = [f for f in forces if isinstance(f, BodyTorque)]
        self.actuators = [f for f in forces if isinstance(f, Actuator)]
        unknown = [f for f in forces if not isinstance(f, (PointForce, BodyTorque, Actuator))]
        if unknown:
            raise TypeError(f"unknown force type {type(unknown[0]).__name__} of force '{unknown[0].name}'")
        self.record = k.pack(
            k.Forces, point_marker=np.array([ms.index[id(f.marker)] for f in self.points], dtype=np.int64),
            point_value=np.zeros((len(self.points), 3)),
            torque_p=np.array([f.body.p_idx for f in self.torques], dtype=np.int64).reshape(-1, 4),
            torque_node=np.array([-np.ones(3) if f.node_rot_idx is None else f.node_rot_idx
                                  for f in self.torques], dtype=np.int64).reshape(-1, 3),
            torque_value=np.zeros((len(self.torques), 3)),
            act_markers=np.array([[ms.index[id(f.m1)], ms.index[id(f.m2)]] for f in self.actuators],
                                 dtype=np.int64).reshape(-1, 2),
            act_table=np.zeros((len(self.actuators), k.ACT_COLUMNS)))
        square = lambda idx: [x.ravel() for x in np.meshgrid(idx, idx, indexing='ij')]
        blocks_q = ([square(ms.cols[i]) for i in self.record.point_marker] + [square(f.idx) for f in self.torques]
                    + [square(f.idx) for f in self.actuators])
        blocks_qd = [square(f.idx) for f in self.actuators]
        self.pattern = {kind: tuple(np.concatenate([b[i] for b in blocks] or [np.zeros(0, np.int64)]).astype(np.int64)
                                    for i in (0, 1))
                        for kind, blocks in (('q', blocks_q), ('qd', blocks_qd))}
        self._t = None

    def at(self, t):
        """The record with F(t) and τ(t) (for the last t asked) and the actuators' k, c, ℓ0 and u, read on every
        call (a co-simulation slave sets u and, with its interface gains, k and c before every step:
        `cosim.py`)."""
        r, k = self.record, kernels
        if t != self._t:
            self._t = t
            _values_at(self.points, t, r.point_value)
            _values_at(self.torques, t, r.torque_value)
        for row, f in zip(r.act_table, self.actuators):
            row[k.ACT_STIFFNESS], row[k.ACT_DAMPING], row[k.ACT_FREE_LENGTH] = f.k, f.c, f.l0
            row[k.ACT_EXTERNAL] = f.external_force(t)
        return r


def _values_at(forces, t, values):
    """The vectors value(t) of `forces` into the rows of `values` (len(forces), 3)."""
    for row, f in zip(values, forces):
        row[:] = f.value(t)


@dataclass
class ActuatorTangents:
    """Design tangents (k directions each) of an actuator's external force u, stiffness k, damping c."""
    du: np.ndarray
    dk: np.ndarray
    dc: np.ndarray

    @classmethod
    def zeros(cls, k):
        return cls(np.zeros(k), np.zeros(k), np.zeros(k))

    def nonzero(self):
        return bool(self.du.any() or self.dk.any() or self.dc.any())

    def force(self, actuator, length, velocity):
        """∇F at fixed motion: ∇u − ∇k (ℓ − ℓ0) − ∇c ℓ̇ (k,)."""
        return self.du - self.dk * (length - actuator.l0) - self.dc * velocity
