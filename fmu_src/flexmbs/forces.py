"""Applied forces acting through markers: residual contribution −Q and its partials.

* `PointForce`: global force F(t) at a point marker, Q = Jᵀ F, ∂Q/∂q = H(F).
* `BodyTorque`: global torque τ(t) on a body frame (or at a beam node), virtual
  rotation δθ = A Ḡ δp (+ A δψ_node): Q_p = Ḡᵀ Aᵀ τ, Q_ψ = Aᵀ τ.
* `Actuator`: spring–damper–actuator between two point markers, length ℓ = |r2 − r1|,
  axial force F = −k(ℓ − ℓ0) − c ℓ̇ + u(t) (positive pushes the points apart),
  Q = F ∂ℓ/∂q with ∂ℓ/∂q = eᵀ J_d, ∂²ℓ/∂q² = J_dᵀ (I − e eᵀ)/ℓ J_d + H_d(e).
  The external part u is `force_function(t)` plus `input_force` (set by a co-simulation
  master, e.g. the hydraulic FMU's cylinder force), whose design tangent enters the
  pseudo-load as −du ∂ℓ/∂q.
"""
import numpy as np

from .kinematics import d_rot_transpose_times, gbar, gbar_transpose_jacobian, rotation_homogeneous


def _union(*markers):
    idx = np.unique(np.concatenate([m.idx for m in markers]).astype(int))
    return idx, [np.searchsorted(idx, m.idx) for m in markers]


class PointForce:
    def __init__(self, name, marker, function_xyz):
        self.name, self.marker, self.f = name, marker, function_xyz
        self.idx = marker.idx

    def evaluate(self, t, jets, q, qd):
        F = np.array([f(t)[0] for f in self.f])
        jt = jets[id(self.marker)]
        n = len(self.idx)
        return -(jt.J.T @ F), -self.marker.hessian(q, F), np.zeros((n, n))


class BodyTorque:
    def __init__(self, name, body, function_xyz, node_rot_idx=None):
        self.name, self.body, self.f = name, body, function_xyz
        self.node_rot_idx = node_rot_idx
        self.idx = np.concatenate([body.p_idx, [] if node_rot_idx is None else node_rot_idx]).astype(int)

    def evaluate(self, t, jets, q, qd):
        tau = np.array([f(t)[0] for f in self.f])
        p = q[self.body.p_idx]
        A = rotation_homogeneous(p)
        Gp = gbar(p)
        tb = A.T @ tau
        n = len(self.idx)
        r = np.zeros(n, dtype=q.dtype)
        Jq = np.zeros((n, n), dtype=q.dtype)
        r[:4] = -(Gp.T @ tb)
        dtb = d_rot_transpose_times(p, tau)
        Jq[:4, :4] = -(gbar_transpose_jacobian(tb) + Gp.T @ dtb)
        if self.node_rot_idx is not None:
            r[4:] = -tb
            Jq[4:, :4] = -dtb
        return r, Jq, np.zeros((n, n))


class Actuator:
    def __init__(self, name, marker1, marker2, stiffness=0.0, damping=0.0, free_length=None, force_function=None):
        self.name, self.m1, self.m2 = name, marker1, marker2
        self.k, self.c, self.l0 = float(stiffness), float(damping), free_length
        self.force_function = force_function
        self.input_force = 0.0
        self.idx, (self.p1, self.p2) = _union(marker1, marker2)

    def kinematics(self, jets):
        """ℓ, ℓ̇, e, d, ḋ and the difference jet's Jacobians (J_d, ∂ḋ/∂q) over `idx`."""
        j1, j2 = jets[id(self.m1)], jets[id(self.m2)]
        n = len(self.idx)
        dt = np.result_type(j1.y, j2.y)
        Jd = np.zeros((3, n), dtype=dt)
        Jdd_q = np.zeros((3, n), dtype=dt)
        Jd[:, self.p2] += j2.J
        Jd[:, self.p1] -= j1.J
        Jdd_q[:, self.p2] += j2.yd_q
        Jdd_q[:, self.p1] -= j1.yd_q
        d, dd = j2.y - j1.y, j2.yd - j1.yd
        length = np.sqrt(d @ d)
        e = d / length
        return length, e @ dd, e, d, dd, Jd, Jdd_q

    def external_force(self, t):
        u = self.input_force
        if self.force_function is not None:
            u = u + self.force_function(t)[0]
        return u

    def force(self, t, length, velocity):
        return -self.k * (length - self.l0) - self.c * velocity + self.external_force(t)

    def length_gradient(self, jets):
        """∂ℓ/∂q over `idx` (the generalized direction of the actuator force)."""
        length, _, e, _, _, Jd, _ = self.kinematics(jets)
        return e @ Jd

    def evaluate(self, t, jets, q, qd):
        length, vel, e, d, dd, Jd, Jdd_q = self.kinematics(jets)
        F = self.force(t, length, vel)
        P = (np.eye(3) - np.outer(e, e)) / length
        l_q = e @ Jd
        ld_q = dd @ P @ Jd + e @ Jdd_q
        H = np.zeros((len(self.idx), len(self.idx)), dtype=l_q.dtype)
        H[np.ix_(self.p2, self.p2)] += self.m2.hessian(q, e)
        H[np.ix_(self.p1, self.p1)] -= self.m1.hessian(q, e)
        l_qq = Jd.T @ P @ Jd + H
        F_q = -self.k * l_q - self.c * ld_q
        F_qd = -self.c * l_q
        r = -F * l_q
        Jq = -(np.outer(l_q, F_q) + F * l_qq)
        Jqd = -np.outer(l_q, F_qd)
        return r, Jq, Jqd
