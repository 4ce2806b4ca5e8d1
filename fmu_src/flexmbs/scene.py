"""Scene build: a validated scene (`scene_schema.SceneDescription`) for a design vector, design → mesh →
invariants → the engine's `System`.

`load_scene(path_or_dict)` reads and checks the whole scene and returns a `Scene`;
`Scene.build(design)` turns it into the `System` through the `Model` builder.  Assembly
problems found there (a joint point that is not a beam node) are reported as a `SceneError`
with the key path as well, still before any time step.

The FE meshes are a pure function of the scene and the design vector (`Scene.mesh`),
so the invariants (`Scene.body_invariants`) can be finite-differenced in the design.
"""
from contextlib import contextmanager
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from . import outputs as out
from .fe.mesh import BeamMesh
from .invariants import compute_invariants
from .model import Model, node_at_point
from .reduction import ReductionError, TrackedReduction
from .scene_schema import SceneDescription, SceneError, read_toml, reported_at


@dataclass
class BuiltScene:
    """A scene built for one design: the engine system, its initial state and the outputs."""
    scene: 'Scene'
    system: object
    q0: np.ndarray
    qd0: np.ndarray
    model: Model
    outputs: list
    solver: dict
    design: list
    design_values: np.ndarray
    meshes: dict
    inputs: list          # actuators marked `input = true` (driven by a co-simulation master)


class Scene(SceneDescription):
    """A validated scene; `build(design)` assembles it for a design vector."""

    def __init__(self, data, default_name='scene'):
        super().__init__(data, default_name)
        self._reductions = {}                 # body name → TrackedReduction (its reference modes)
        for name, b in self.bodies.items():
            if b.reduction is not None:
                nodes = self._mesh(b, self.sections(self.start)).nodes
                b.interface_dofs = interface_dofs(b, nodes, self.joints + self.forces, self.outputs)
                b.interface_nodes = (b.reference_node, *sorted({d // 6 for d in b.interface_dofs}))
                self._reductions[name] = TrackedReduction(b.reduction, b.reference_node, b.interface_dofs)
                self.reduction_basis(name)            # the reference modes, and the checks of `modes`

    def mesh(self, body_name, design=None):
        """FE mesh of a flexible body: each member split into its `elements`; the defined nodes keep
        their indices, the intermediate nodes follow member by member (pure in the design)."""
        return self._mesh(self._flexible(body_name), self.sections(design))

    def _mesh(self, body, sections):
        nodes, elements, secs, mats, vrefs = [body.nodes], [], [], [], []
        nxt = len(body.nodes)
        for m in body.members:
            a, b = body.nodes[m.start], body.nodes[m.end]
            t = np.arange(1, m.elements)[:, None] / m.elements
            nodes.append(a + t * (b - a))
            chain = np.concatenate([[m.start], np.arange(nxt, nxt + m.elements - 1), [m.end]])
            nxt += m.elements - 1
            elements.append(np.column_stack([chain[:-1], chain[1:]]))
            secs += [sections[m.section]] * m.elements
            mats += [self.materials[m.material]] * m.elements
            vrefs += [m.vref] * m.elements
        with reported_at(f"bodies.{body.name}"):
            return BeamMesh(np.vstack(nodes), np.vstack(elements), secs, mats, vrefs)

    def _flexible(self, body_name):
        b = self.bodies.get(body_name)
        if b is None or not b.flexible:
            raise SceneError(f"{body_name!r} is not a flexible body of the scene "
                             f"(flexible: {[n for n, x in self.bodies.items() if x.flexible]})")
        return b

    def body_variables(self, body_name):
        """Indices of the design variables that drive a section of the flexible body's members."""
        used = {m.section for m in self._flexible(body_name).members}
        return [j for j, v in enumerate(self.design) if v.section in used]

    def body_invariants(self, body_name, design=None):
        """Invariants of a flexible body for a design vector (pure; for finite differences); of a
        reduced body its reduced invariants (`reduction.reduce_invariants`)."""
        body = self._flexible(body_name)
        mesh = self.mesh(body_name, design)
        if body.reduction is None:
            return compute_invariants(mesh, body.reference_node)
        return self._reduced(body, mesh)[0]

    # ----------------------------------------------------------------------------- reduction
    def reduction_basis(self, body_name, design=None):
        """The Craig–Bampton basis (`reduction.CraigBamptonBasis`) of a reduced body for a design; its
        fixed-interface modes tracked to those of the start design (module docstring of reduction.py)."""
        body = self._flexible(body_name)
        if body.reduction is None:
            raise SceneError(f"bodies.{body_name}: has no reduction")
        mesh = self.mesh(body_name, design)
        with _reduction_reported(body):
            return self._reductions[body_name].basis(mesh)

    def _reduced(self, body, mesh):
        """Reduced invariants of a body and its basis BΦ over the FE DOFs."""
        with _reduction_reported(body):
            return self._reductions[body.name].reduced(mesh)

    def structural_mass(self, design=None):
        """Mass of all beams [kg] (rigid bodies excluded) for a design vector."""
        sections = self.sections(design)
        return sum(self._mesh(b, sections).structural_mass() for b in self.bodies.values() if b.flexible)

    # ----------------------------------------------------------------------------- build
    def build(self, design=None):
        """Assemble the System for a design vector (start values if None), checked against the bounds."""
        d = self.check_design(design)
        sections = self.sections(d)
        s = self.solver
        model = Model(gravity=tuple(self.gravity), baumgarte=(s['baumgarte_alpha'], s['baumgarte_beta']))
        meshes = {}
        for name, b in self.bodies.items():
            if b.flexible:
                meshes[name] = self._mesh(b, sections)
                inv, basis = self._reduced(b, meshes[name]) if b.reduction is not None else (None, None)
                model.add_flexible_body(name, meshes[name], b.reference_node, rayleigh=b.rayleigh,
                                        geometric_stiffening=b.geometric_stiffening, invariants=inv, basis=basis,
                                        **b.placement)
            else:
                model.add_rigid_body(name, b.mass, b.inertia, b.com, **b.placement)
        inputs = []
        for item in self.joints + self.forces:
            with reported_at(item.path):
                element = getattr(model, item.method)(item.name, **item.kwargs)
            if item.is_input:
                inputs.append(element)
        system, q0, qd0 = model.build()
        outputs = [out.make_output(spec, model, system) for spec in self.outputs]
        return BuiltScene(self, system, q0, qd0, model, outputs, dict(s), list(self.design), d, meshes, inputs)


@contextmanager
def _reduction_reported(body):
    """Re-raise a ReductionError as a SceneError naming the body's `reduction.modes`."""
    try:
        yield
    except ReductionError as exc:
        raise SceneError(f"bodies.{body.name}.reduction.modes: {exc}") from None


#: the DOFs the markers of an item read at its nodes: kind → (translations, rotations)
MARKER_DOFS = {'spherical': (True, False), 'revolute': (True, True), 'fixed': (True, True),
               'prismatic': (True, True), 'actuator': (True, False), 'point': (True, False),
               'torque': (False, True)}


def interface_dofs(body, nodes, items, outputs):
    """The FE DOFs of a flexible `body` (mesh node positions `nodes`) its reduction keeps as coordinates:
    those the markers of every joint, actuator end and force of `items` read (the translations of the node,
    and its rotations where the item carries axes: revolute, fixed and prismatic joints, torques), and the
    translations of every node output's node; the reference node's are left out."""
    p0 = body.placement['orientation'] / np.linalg.norm(body.placement['orientation'])
    dofs = set()
    for item in items:
        translations, rotations = MARKER_DOFS[item.kind]
        for body_key, point_key in (('body1', 'point'), ('body2', 'point'), ('body1', 'point1'),
                                    ('body2', 'point2'), ('body', 'point')):
            if item.kwargs.get(body_key) == body.name and item.kwargs.get(point_key) is not None:
                with reported_at(item.path):
                    n = node_at_point(nodes, body.placement['position'], p0, item.kwargs[point_key], body.name)
                dofs.update(6 * n + k for k in (0, 1, 2) * translations + (3, 4, 5) * rotations)
    for o in outputs:
        if o.get('body') == body.name and 'node' in o:
            dofs.update(6 * o['node'] + k for k in (0, 1, 2))
    return tuple(sorted(dofs - set(range(6 * body.reference_node, 6 * body.reference_node + 6))))


def load_scene(source):
    """Read and validate a scene from a TOML file path or an already parsed dict.  The hydraulic start values
    are kept as written (`scene_schema` docstring): driver/scenes.py adds the hydraulic side's check."""
    if isinstance(source, dict):
        return Scene(source)
    path = Path(source)
    scene = Scene(read_toml(path), default_name=path.stem)
    scene.source = path.resolve()
    return scene
