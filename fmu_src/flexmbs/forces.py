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

`evaluate(t, jets, ms, q, qd, jacobian)` returns the residual part −Q over the force's
columns `idx` and, with `jacobian`, its partials −∂Q/∂q, −∂Q/∂q̇ (None otherwise: the
residual-only evaluations of Newton need no Hessians; −∂Q/∂q̇ is None also where it is zero,
for every state, as for `PointForce` and `BodyTorque`).  A force's time functions are
evaluated once per time t (`_VectorOfTime`): Newton evaluates the residual several times
at one t.
"""
from dataclasses import dataclass

import numpy as np

from .compiled import kernels
from .kinematics import d_rot_transpose_times, gbar, gbar_transpose_jacobian, rotation_homogeneous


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

    def evaluate(self, t, jets, ms, q, qd, jacobian):
        F = self._value(t)
        r = -(jets.J[self.i].T @ F)
        if not jacobian:
            return r, None, None
        return r, -ms.hessian(jets, self.i, F), None


class BodyTorque:
    """Global torque τ(t) on a body frame or, with `node_rot_idx`, at a beam node."""

    def __init__(self, name, body, function_xyz, node_rot_idx=None):
        self.name, self.body, self.f = name, body, function_xyz
        self.node_rot_idx = node_rot_idx
        self._value = _VectorOfTime(function_xyz)
        self.idx = np.concatenate([body.p_idx, [] if node_rot_idx is None else node_rot_idx]).astype(int)

    def bind(self, ms):
        pass

    def evaluate(self, t, jets, ms, q, qd, jacobian):
        tau = self._value(t)
        p = q[self.body.p_idx]
        tb = rotation_homogeneous(p).T @ tau
        n = len(self.idx)
        r = np.zeros(n, dtype=q.dtype)
        r[:4] = -(gbar(p).T @ tb)
        if self.node_rot_idx is not None:
            r[4:] = -tb
        if not jacobian:
            return r, None, None
        Jq = np.zeros((n, n), dtype=q.dtype)
        dtb = d_rot_transpose_times(p, tau)
        Jq[:4, :4] = -(gbar_transpose_jacobian(tb) + gbar(p).T @ dtb)
        if self.node_rot_idx is not None:
            Jq[4:, :4] = -dtb
        return r, Jq, None


class Actuator:
    """Spring–damper–actuator between two point markers (local columns [marker1 | marker2])."""

    def __init__(self, name, marker1, marker2, stiffness=0.0, damping=0.0, free_length=None, force_function=None):
        self.name, self.m1, self.m2 = name, marker1, marker2
        self.k, self.c, self.l0 = float(stiffness), float(damping), free_length
        self.force_function = force_function
        self.input_force = 0.0

    def bind(self, ms):
        self.i1, self.i2 = ms.index[id(self.m1)], ms.index[id(self.m2)]
        self.idx = np.concatenate([ms.cols[self.i1], ms.cols[self.i2]])

    def kinematics(self, jets):
        """ℓ, ℓ̇ and their partials ℓ_q (= ℓ̇_q̇), ℓ̇_q over `idx` (`kernels.actuator_kinematics`)."""
        return kernels.actuator_kinematics(jets.y, jets.yd, jets.J, jets.yd_q, self.i1, self.i2)

    def external_force(self, t):
        u = self.input_force
        if self.force_function is not None:
            u = u + self.force_function(t)[0]
        return u

    def force(self, t, length, velocity):
        return -self.k * (length - self.l0) - self.c * velocity + self.external_force(t)

    def parameter_pseudo_load(self, jets, tangents):
        """−∇F ∂ℓ/∂q over `idx` (k × len(idx)) for the tangents of u, k, c at fixed motion."""
        length, velocity, l_q, _ = self.kinematics(jets)
        return -np.outer(tangents.force(self, length, velocity), l_q)

    def length_tangents(self, jets, dq, dqd):
        """∇ℓ = ℓ_q ∇q and ∇ℓ̇ = ℓ̇_q ∇q + ℓ_q ∇q̇ for tangents dq, dqd (k × n)."""
        _, _, l_q, ld_q = self.kinematics(jets)
        return dq[:, self.idx] @ l_q, dq[:, self.idx] @ ld_q + dqd[:, self.idx] @ l_q

    def evaluate(self, t, jets, ms, q, qd, jacobian):
        length, vel, l_q, ld_q = self.kinematics(jets)
        F = self.force(t, length, vel)
        if not jacobian:
            return -F * l_q, None, None
        l_qq = kernels.actuator_length_hessian(jets.y, jets.J, jets.p, jets.ub, ms.L, ms.valid, self.i1, self.i2)
        F_q = -self.k * l_q - self.c * ld_q
        F_qd = -self.c * l_q
        return -F * l_q, -(np.outer(l_q, F_q) + F * l_qq), -np.outer(l_q, F_qd)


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
