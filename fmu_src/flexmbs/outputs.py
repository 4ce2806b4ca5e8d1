"""Recorded outputs of a run: one class per output type.

An output is resolved once against the built system (coordinate indices, node
positions, equation rows) and then evaluated from the stepper state:
`columns` lists (name, unit) and `values(stepper, built)` returns the matching 1-D
array; `tangents(stepper, built)` returns its design tangents (k × columns) from the
stepper's direct-differentiation state (`stepper.tangents`: ∇q, ∇q̇, ∇λ).
"""
import numpy as np

from .compiled import kernels
from .responses import StressOperator, element_peak_stress

_XYZ = ('x', 'y', 'z')


class Output:
    """Base class: `name`, `columns` [(name, unit)], `values(stepper, built) -> (len(columns),)`."""
    kind = ''

    def __init__(self, name, columns):
        self.name, self.columns = name, columns

    def values(self, stepper, built):
        raise NotImplementedError

    def tangents(self, stepper, built):
        raise NotImplementedError


class _NodeOutput(Output):
    """A node of a flexible body: its reference position and elastic translation indices."""

    def __init__(self, name, body, node, columns):
        super().__init__(name, columns)
        self.body = body
        self.x0 = body.mesh.nodes[node]
        self.idx = body.node_elastic_idx(node)        # None at the reference node

    def displacement(self, q):
        return np.zeros(3) if self.idx is None else q[self.idx]

    def displacement_tangents(self, dq):
        return np.zeros((len(dq), 3)) if self.idx is None else dq[:, self.idx]


class NodePosition(_NodeOutput):
    """Global position R + A(p)(x0 + u) of a beam node's material point [m]."""
    kind = 'node_position'

    def __init__(self, name, body, node):
        super().__init__(name, body, node, [(f'{name}.{c}', 'm') for c in _XYZ])

    def values(self, stepper, built):
        q = stepper.q
        return q[self.body.R_idx] + kernels.rotation_homogeneous(q[self.body.p_idx]) @ (self.x0 + self.displacement(q))

    def tangents(self, stepper, built):
        """∇r = ∇R + ∂(A ū)/∂p ∇p + A ∇u."""
        q, dq, b = stepper.q, stepper.tangents.dq, self.body
        p = q[b.p_idx]
        return (dq[:, b.R_idx] + dq[:, b.p_idx] @ kernels.d_rot_times(p, self.x0 + self.displacement(q)).T
                + self.displacement_tangents(dq) @ kernels.rotation_homogeneous(p).T)


class NodeDisplacement(_NodeOutput):
    """Elastic displacement of a beam node in the body frame [m]."""
    kind = 'node_displacement'

    def __init__(self, name, body, node):
        super().__init__(name, body, node, [(f'{name}.u{c}', 'm') for c in _XYZ])

    def values(self, stepper, built):
        return self.displacement(stepper.q)

    def tangents(self, stepper, built):
        return self.displacement_tangents(stepper.tangents.dq)


class BodyPosition(Output):
    """Body frame origin R [m] and Euler parameters p [-]."""
    kind = 'body_position'

    def __init__(self, name, body):
        super().__init__(name, [(f'{name}.R{c}', 'm') for c in _XYZ] + [(f'{name}.p{i}', '-') for i in range(4)])
        self.idx = np.concatenate([body.R_idx, body.p_idx])

    def values(self, stepper, built):
        return stepper.q[self.idx]

    def tangents(self, stepper, built):
        return stepper.tangents.dq[:, self.idx]


class JointReaction(Output):
    """Lagrange multipliers of a joint's equations: [N] for point equations, [N m] for axis ones."""
    kind = 'joint_reaction'

    def __init__(self, name, joint, system):
        start = 0                         # λ holds the joints' equations in order, then the normalisations
        for j in system.joints:
            if j is joint:
                break
            start += len(j.equations)
        self.rows = start + np.arange(len(joint.equations))
        units = ['N' if any(m.kind == 'point' for _, a, b in e.terms for m in (a, b)) else 'N m'
                 for e in joint.equations]
        super().__init__(name, [(f'{name}.lambda{i}', u) for i, u in enumerate(units)])

    def values(self, stepper, built):
        return stepper.lam[self.rows]

    def tangents(self, stepper, built):
        return stepper.tangents.dlam[:, self.rows]


class ActuatorState(Output):
    """Length [m], lengthening velocity [m/s] and axial force [N] (positive pushes apart)."""
    kind = 'actuator'

    def __init__(self, name, actuator):
        super().__init__(name, [(f'{name}.length', 'm'), (f'{name}.velocity', 'm/s'), (f'{name}.force', 'N')])
        self.actuator = actuator

    def values(self, stepper, built):
        length, velocity = self.actuator.motion(stepper.q, stepper.qd, stepper.qdd)[:2]
        return np.array([length, velocity, self.actuator.force(stepper.t, length, velocity)])

    def tangents(self, stepper, built):
        """∇ℓ = ℓ_q ∇q, ∇ℓ̇ = ℓ̇_q ∇q + ℓ_q ∇q̇, ∇F = −k∇ℓ − c∇ℓ̇ + ∇u − ∇k (ℓ − ℓ0) − ∇c ℓ̇."""
        a, tg = self.actuator, stepper.tangents
        motion = a.motion(stepper.q, stepper.qd, stepper.qdd)
        length, velocity = motion[:2]
        dl, dld = a.length_tangents(motion, tg.dq, tg.dqd)
        dF = -a.k * dl - a.c * dld
        if a in tg.actuator_tangents:
            dF = dF + tg.actuator_tangents[a].force(a, length, velocity)
        return np.column_stack([dl, dld, dF])


class ElementStress(Output):
    """Maximum von Mises equivalent stress sqrt(σ² + 3τ²) over each element's recovery points [Pa]."""
    kind = 'element_stress'

    def __init__(self, name, body):
        ne = len(body.mesh.elements)
        super().__init__(name, [(f'{name}.e{e}', 'Pa') for e in range(ne)])
        self.body, self.ne = body, ne
        self._operator = None             # (the invariant tangents it was gathered for, StressOperator)

    def values(self, stepper, built):
        return element_peak_stress(self.body, stepper.q)

    def tangents(self, stepper, built):
        """Tangent of the stress at each element's most stressed point (the max is piecewise smooth); the
        stress operator is gathered once per set of invariant tangents (they are fixed for a run)."""
        tg = stepper.tangents
        if self._operator is None or self._operator[0] is not tg.dinv:
            bi = built.system.bodies.index(self.body)
            self._operator = tg.dinv, StressOperator(self.body, self.body.inv, [d[bi] for d in tg.dinv])
        seq, dseq = self._operator[1](stepper.q, tg.dq)
        arg = seq.reshape(self.ne, -1).argmax(axis=1) + np.arange(self.ne) * (len(seq) // self.ne)
        return dseq[:, arg]


def node_positions(body, q):
    """Global positions R + A(p)(x0 + u) of every node of a flexible body at state q [m], (n_nodes, 3):
    u from the elastic coordinates (nodal body) or u = Φ η (reduced body)."""
    if body.basis is None:
        u = np.zeros(body.mesh.n_dof)
        free = body.elastic_map >= 0
        u[free] = q[body.elastic_map[free]]
    else:
        u = body.basis @ q[body.f_idx]
    return q[body.R_idx] + (body.mesh.nodes + u.reshape(-1, 6)[:, :3]) @ kernels.rotation_homogeneous(q[body.p_idx]).T


KINDS = {c.kind: c for c in (NodePosition, NodeDisplacement, BodyPosition, JointReaction, ActuatorState,
                             ElementStress)}


def make_output(spec, model, system):
    """Resolve a validated output spec (see scene.py) against the built model."""
    kind, name = spec['type'], spec['name']
    if kind in ('node_position', 'node_displacement'):
        return KINDS[kind](name, model.body(spec['body']).body, spec['node'])
    if kind in ('element_stress', 'body_position'):
        return KINDS[kind](name, model.body(spec['body']).body)
    if kind == 'joint_reaction':
        return JointReaction(name, next(j for j in model.joints if j.name == spec['joint']), system)
    return ActuatorState(name, next(f for f in model.forces if f.name == spec['actuator']))
