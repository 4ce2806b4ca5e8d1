"""Programmatic model building: bodies placed in space, joints and forces given in the
initial (global) configuration, turned into a `System` with initial coordinates.

Joint geometry is given globally (a point, an axis); the builder converts it into
markers in the body frames, attaching to the beam node at the point on flexible
bodies (a joint on a flexible body must sit on a node).
"""
from dataclasses import dataclass, field

import numpy as np

from . import joints as J
from .bodies import Body
from .compiled import kernels
from .forces import Actuator, BodyTorque, PointForce
from .invariants import compute_invariants, reduction_matrix, rigid_invariants
from .markers import Marker
from .system import System

GROUND = 'ground'


def euler_parameters(axis=(0.0, 0.0, 1.0), angle=0.0):
    """Euler parameters of a rotation by `angle` [rad] about `axis`."""
    a = np.asarray(axis, dtype=float)
    a = a / np.linalg.norm(a)
    return np.concatenate([[np.cos(0.5 * angle)], np.sin(0.5 * angle) * a])


def perpendicular_pair(a):
    """Two unit vectors b, c with (a, b, c) right-handed orthonormal."""
    a = a / np.linalg.norm(a)
    t = np.eye(3)[np.argmin(np.abs(a))]
    b = np.cross(a, t)
    b /= np.linalg.norm(b)
    return b, np.cross(a, b)


def node_at_point(nodes, position, orientation, point, body_name, tol=1e-6):
    """Index of the node (body-frame `nodes`) at a global point of a flexible body placed at
    `position` with Euler parameters `orientation` (ValueError if none)."""
    local = kernels.rotation_homogeneous(orientation).T @ (np.asarray(point, float) - position)
    d = np.linalg.norm(nodes - local, axis=1)
    i = int(np.argmin(d))
    if d[i] > tol * max(1.0, np.max(np.abs(nodes))):
        raise ValueError(f"point {list(np.round(point, 6))} is not a node of flexible body '{body_name}' "
                         f"(nearest node {i} at distance {d[i]:.3g} m)")
    return i


@dataclass
class _Placed:
    name: str
    body: Body
    R0: np.ndarray
    p0: np.ndarray
    v0: np.ndarray
    w0: np.ndarray          # initial angular velocity, global [rad/s]


@dataclass
class Model:
    """Collects bodies, joints and forces; `build()` returns the System and q0, q̇0."""
    gravity: tuple = (0.0, 0.0, -9.81)
    baumgarte: tuple = (10.0, 10.0)
    placed: dict = field(default_factory=dict)
    markers: list = field(default_factory=list)
    joints: list = field(default_factory=list)
    forces: list = field(default_factory=list)
    _offset: int = 0

    # ----------------------------------------------------------------------------- bodies
    def _place(self, name, inv, position, orientation, velocity, angular_velocity, **kw):
        if name in self.placed or name == GROUND:
            raise ValueError(f"body '{name}': name already used")
        body = Body(name, inv, self._offset, gravity=self.gravity, **kw)
        self._offset += body.n
        p0 = np.asarray(orientation, dtype=float)
        p0 = p0 / np.linalg.norm(p0)
        self.placed[name] = _Placed(name, body, np.asarray(position, float), p0,
                                    np.asarray(velocity, float), np.asarray(angular_velocity, float))
        return body

    def add_rigid_body(self, name, mass, inertia, com=(0, 0, 0), position=(0, 0, 0), orientation=(1, 0, 0, 0),
                       velocity=(0, 0, 0), angular_velocity=(0, 0, 0)):
        """Rigid body: `inertia` about its centre of mass `com` (body frame) [kg m²]."""
        return self._place(name, rigid_invariants(mass, com, inertia), position, orientation, velocity,
                           angular_velocity)

    def add_flexible_body(self, name, mesh, reference_node=0, position=(0, 0, 0), orientation=(1, 0, 0, 0),
                          velocity=(0, 0, 0), angular_velocity=(0, 0, 0), rayleigh=(0.0, 0.0), invariants=None,
                          geometric_stiffening=False, basis=None):
        """FFRF beam body clamped to `reference_node` (frame = mesh frame placed at position/orientation).

        With `basis` (n_dof × n_η, the FE DOFs per reduced coordinate: `reduction.full_basis`) the
        body is reduced, q_f = η, and `invariants` must be its reduced invariants."""
        inv = invariants if invariants is not None else compute_invariants(mesh, reference_node)
        emap = -np.ones(mesh.n_dof, dtype=int)
        if basis is None:
            _, keep = reduction_matrix(mesh.n_dof, mesh.node_dofs(reference_node))
            emap[keep] = self._offset + 7 + np.arange(len(keep))
        else:
            if basis.shape != (mesh.n_dof, inv.nf):
                raise ValueError(f"body '{name}': basis shape {basis.shape} does not match "
                                 f"({mesh.n_dof}, {inv.nf}) (FE DOFs, reduced coordinates)")
            unit = (np.count_nonzero(basis, axis=1) == 1) & (np.max(basis, axis=1) == 1.0)
            emap[unit] = self._offset + 7 + np.argmax(basis[unit], axis=1)
        return self._place(name, inv, position, orientation, velocity, angular_velocity, rayleigh=rayleigh,
                           mesh=mesh, reference_node=reference_node, elastic_map=emap,
                           geometric_stiffening=geometric_stiffening, basis=basis)

    def body(self, name):
        if name == GROUND:
            return None
        if name not in self.placed:
            raise ValueError(f"unknown body '{name}' (defined: {sorted(self.placed)} and 'ground')")
        return self.placed[name]

    # ----------------------------------------------------------------------------- markers
    def _marker(self, kind, body_name, vector, label, node=None):
        """Marker at a global point (kind='point') or along a global axis, on `body_name`."""
        v = np.asarray(vector, dtype=float)
        pl = self.body(body_name)
        if pl is None:
            m = Marker(label, kind, v)
        else:
            A0 = kernels.rotation_homogeneous(pl.p0)
            local = A0.T @ (v - pl.R0) if kind == 'point' else A0.T @ v
            eidx = None
            if pl.body.is_flexible:
                if node is None:
                    node = self.node_at(body_name, v) if kind == 'point' else None
                if node is None:
                    raise ValueError(f"{label}: an axis on flexible body '{body_name}' needs a node")
                eidx = pl.body.node_elastic_idx(node, rotations=(kind == 'axis'))
            m = Marker(label, kind, local, pl.body, eidx)
        self.markers.append(m)
        return m

    def node_at(self, body_name, point):
        """Index of the node of a flexible body at a global point (ValueError if none)."""
        pl = self.body(body_name)
        return node_at_point(pl.body.mesh.nodes, pl.R0, pl.p0, point, body_name)

    def _ground_axes(self, label):
        return [self._marker('axis', GROUND, e, f'{label}.e{i}') for i, e in enumerate(np.eye(3))]

    # ----------------------------------------------------------------------------- joints
    def _frame(self, label, body1, body2, point):
        """Point markers of both bodies at `point` (and the node used on flexible bodies)."""
        n1 = self.node_at(body1, point) if self.body(body1) and self.body(body1).body.is_flexible else None
        n2 = self.node_at(body2, point) if self.body(body2) and self.body(body2).body.is_flexible else None
        r1 = self._marker('point', body1, point, f'{label}.r1', n1)
        r2 = self._marker('point', body2, point, f'{label}.r2', n2)
        return r1, r2, n1, n2

    def add_spherical(self, name, body1, body2, point):
        r1, r2, _, _ = self._frame(name, body1, body2, point)
        return self._joint(name, 'spherical', J.point_coincidence(r1, r2, self._ground_axes(name)), [r1, r2])

    def add_revolute(self, name, body1, body2, point, axis, angle=None):
        """Revolute about global `axis` through `point`; `angle` (time function) drives it."""
        r1, r2, n1, n2 = self._frame(name, body1, body2, point)
        a = np.asarray(axis, float) / np.linalg.norm(axis)
        b, c = perpendicular_pair(a)
        a1 = self._marker('axis', body1, a, f'{name}.a1', n1)
        b2 = self._marker('axis', body2, b, f'{name}.b2', n2)
        c2 = self._marker('axis', body2, c, f'{name}.c2', n2)
        eqs = J.point_coincidence(r1, r2, self._ground_axes(name)) + [J.perpendicular(a1, b2), J.perpendicular(a1, c2)]
        if angle is not None:
            x1 = self._marker('axis', body1, b, f'{name}.x1', n1)
            y1 = self._marker('axis', body1, c, f'{name}.y1', n1)
            eqs.append(J.driven_angle(x1, y1, b2, angle))
        return self._joint(name, 'revolute', eqs, [r1, r2])

    def add_fixed(self, name, body1, body2, point):
        r1, r2, n1, n2 = self._frame(name, body1, body2, point)
        ax1 = [self._marker('axis', body1, e, f'{name}.a1{i}', n1) for i, e in enumerate(np.eye(3))]
        ax2 = [self._marker('axis', body2, e, f'{name}.a2{i}', n2) for i, e in enumerate(np.eye(3))]
        eqs = J.point_coincidence(r1, r2, self._ground_axes(name)) + [
            J.perpendicular(ax1[0], ax2[1]), J.perpendicular(ax1[0], ax2[2]), J.perpendicular(ax1[1], ax2[2])]
        return self._joint(name, 'fixed', eqs, [r1, r2])

    def add_prismatic(self, name, body1, point1, body2, point2, axis, displacement=None):
        """Prismatic along global `axis` between points on body1 and body2; `displacement` drives it."""
        n1 = self.node_at(body1, point1) if self.body(body1) and self.body(body1).body.is_flexible else None
        n2 = self.node_at(body2, point2) if self.body(body2) and self.body(body2).body.is_flexible else None
        r1 = self._marker('point', body1, point1, f'{name}.r1', n1)
        r2 = self._marker('point', body2, point2, f'{name}.r2', n2)
        a = np.asarray(axis, float) / np.linalg.norm(axis)
        b, c = perpendicular_pair(a)
        t1 = [self._marker('axis', body1, v, f'{name}.t1{i}', n1) for i, v in enumerate((a, b, c))]
        t2 = [self._marker('axis', body2, v, f'{name}.t2{i}', n2) for i, v in enumerate((a, b, c))]
        d0 = np.asarray(point2, float) - np.asarray(point1, float)
        eqs = [J.perpendicular(t1[0], t2[1]), J.perpendicular(t1[0], t2[2]), J.perpendicular(t1[1], t2[2]),
               J.transverse(r1, r2, t1[1], d0 @ b), J.transverse(r1, r2, t1[2], d0 @ c)]
        if displacement is not None:
            eqs.append(J.driven_translation(r1, r2, t1[0], d0 @ a, displacement))
        return self._joint(name, 'prismatic', eqs, [r1, r2])

    def _joint(self, name, kind, eqs, markers):
        if any(j.name == name for j in self.joints):
            raise ValueError(f"joint '{name}': name already used")
        j = J.Joint(name, kind, eqs, markers)
        self.joints.append(j)
        return j

    # ----------------------------------------------------------------------------- forces
    def _loaded_body(self, label, body):
        pl = self.body(body)
        if pl is None:
            raise ValueError(f"{label}: a load cannot act on 'ground'")
        return pl

    def add_point_force(self, name, body, point, functions):
        node = self.node_at(body, point) if self._loaded_body(name, body).body.is_flexible else None
        m = self._marker('point', body, point, f'{name}.r', node)
        f = PointForce(name, m, functions)
        self.forces.append(f)
        return f

    def add_torque(self, name, body, functions, point=None):
        pl = self._loaded_body(name, body)
        rot = None
        if point is not None and not pl.body.is_flexible:
            raise ValueError(f"{name}: a torque on rigid body '{body}' acts on its frame; give no point")
        if point is not None:
            rot = pl.body.node_elastic_idx(self.node_at(body, point), rotations=True)
        f = BodyTorque(name, pl.body, functions, rot)
        self.forces.append(f)
        return f

    def add_actuator(self, name, body1, point1, body2, point2, stiffness=0.0, damping=0.0, free_length=None,
                     force=None):
        n1 = self.node_at(body1, point1) if self.body(body1) and self.body(body1).body.is_flexible else None
        n2 = self.node_at(body2, point2) if self.body(body2) and self.body(body2).body.is_flexible else None
        m1 = self._marker('point', body1, point1, f'{name}.r1', n1)
        m2 = self._marker('point', body2, point2, f'{name}.r2', n2)
        length0 = float(np.linalg.norm(np.asarray(point2, float) - np.asarray(point1, float)))
        if length0 <= 0.0:
            raise ValueError(f"actuator '{name}': the two points coincide")
        f = Actuator(name, m1, m2, stiffness, damping, length0 if free_length is None else free_length, force)
        self.forces.append(f)
        return f

    # ----------------------------------------------------------------------------- build
    def build(self):
        bodies = [pl.body for pl in self.placed.values()]
        system = System(bodies, self.markers, self.joints, self.forces, self.baumgarte)
        q0, qd0 = np.zeros(system.n), np.zeros(system.n)
        for pl in self.placed.values():
            b = pl.body
            q0[b.R_idx], q0[b.p_idx] = pl.R0, pl.p0
            A0 = kernels.rotation_homogeneous(pl.p0)
            w_body = A0.T @ pl.w0
            # Ṙ of the frame origin; ṗ = ¼ Ḡᵀ ω̄ = ½ Ēᵀ ω̄ (|p| = 1)
            qd0[b.R_idx] = pl.v0
            qd0[b.p_idx] = 0.25 * kernels.gbar(pl.p0).T @ w_body
        return system, q0, qd0
