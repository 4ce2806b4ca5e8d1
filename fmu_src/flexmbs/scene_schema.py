"""Scene file format: a TOML description of a flexible mechanism, read and checked before anything runs.

`read_toml(path)` parses a scene file; `SceneDescription(data)` checks every table of it
(format, types, physical values, references between items; see docs/scene_format.md).
`scene.Scene` adds the build (design → mesh → invariants → System).  Every error is a
`SceneError` whose message starts with the key path, e.g.
``bodies.crank.members[2].section: unknown section 'arm2' (defined: ['rod'])``.

The `[cosimulation] hydraulics` table and each load case's `hydraulics` are carried as data:
the engine checks only that each value is a number, a boolean or a string; the hydraulic
side checks names and ranges (`hydraulics.circuit.check_parameters`, called by the driver's
scene load, driver/scenes.py, and by the hydraulic FMU at instantiation).
"""
import math
import tomllib
from contextlib import contextmanager
from dataclasses import dataclass, field

import numpy as np

from .fe.mesh import Material
from .fe.sections import SECTION_DIMS, make_section
from .functions import make_function
from .model import GROUND, euler_parameters
from .outputs import KINDS as OUTPUT_KINDS
from .reduction import METHODS as REDUCTION_METHODS, Reduction


class SceneError(ValueError):
    """An invalid scene; the message starts with the key path of the offending entry."""


_REQUIRED = object()


# --------------------------------------------------------------------------------- value checks
def _fail(path, problem, value):
    raise SceneError(f"{path}: {problem}, got {_plain(value)!r}")


def _plain(v):
    """A value as the user wrote it (numpy arrays and scalars as lists and floats) for messages."""
    return v.tolist() if isinstance(v, (np.ndarray, np.generic)) else v


def number(v, path):
    if isinstance(v, bool) or not isinstance(v, (int, float)) or not math.isfinite(v):
        _fail(path, "must be a finite number", v)
    return float(v)


def positive(v, path):
    if number(v, path) <= 0.0:
        _fail(path, "must be positive", v)
    return float(v)


def nonnegative(v, path):
    if number(v, path) < 0.0:
        _fail(path, "must be >= 0", v)
    return float(v)


def integer(v, path, minimum=0):
    if isinstance(v, bool) or not isinstance(v, int) or v < minimum:
        _fail(path, f"must be an integer >= {minimum}", v)
    return v


def count(v, path):
    return integer(v, path, 1)


def string(v, path):
    if not isinstance(v, str) or not v:
        _fail(path, "must be a non-empty string", v)
    return v


def text(v, path):
    if not isinstance(v, str):
        _fail(path, "must be a string", v)
    return v


def boolean(v, path):
    if not isinstance(v, bool):
        _fail(path, "must be true or false", v)
    return v


def array(minimum, what):
    """Check for a list of at least `minimum` items."""
    def check(v, path):
        if not isinstance(v, list) or len(v) < minimum:
            _fail(path, f"must be a list of {what} (at least {minimum})", v)
        return v
    return check


def vector(v, path, n=3):
    if not isinstance(v, list) or len(v) != n:
        _fail(path, f"must be a list of {n} numbers", v)
    return np.array([number(x, f"{path}[{i}]") for i, x in enumerate(v)])


def direction(v, path):
    a = vector(v, path)
    if not np.linalg.norm(a) > 0.0:
        _fail(path, "must be a non-zero vector", v)
    return a


def time_function(v, path):
    if isinstance(v, bool):
        _fail(path, "must be a number or a time function table", v)
    try:
        return make_function(v, path)
    except ValueError as exc:
        raise SceneError(str(exc)) from None


def function_vector(v, path):
    if not isinstance(v, list) or len(v) != 3:
        _fail(path, "must be a list of 3 numbers or time functions", v)
    return [time_function(x, f"{path}[{i}]") for i, x in enumerate(v)]


def one_of(*choices):
    def check(v, path):
        if v not in choices:
            _fail(path, f"must be one of {list(choices)}", v)
        return v
    return check


class Table:
    """A TOML table being read: typed access by key; `close()` rejects the keys not read."""

    def __init__(self, value, path):
        if not isinstance(value, dict):
            _fail(path, "must be a table", value)
        self.d, self.path, self.used = value, path, []

    def at(self, key):
        return f"{self.path}.{key}" if self.path else key

    def has(self, key):
        return key in self.d

    def get(self, key, check, default=_REQUIRED):
        self.used.append(key)
        if key not in self.d:
            if default is _REQUIRED:
                raise SceneError(f"{self.at(key)}: missing (required)")
            return default
        return check(self.d[key], self.at(key))

    def table(self, key, default=_REQUIRED):
        return self.get(key, Table, Table({}, self.at(key)) if default is None else default)

    def tables(self, key):
        """An array of tables (empty if absent)."""
        items = self.get(key, array(0, 'tables'), [])
        return [Table(v, f"{self.at(key)}[{i}]") for i, v in enumerate(items)]

    def named(self, key):
        """A table of tables keyed by name, e.g. [materials.steel]."""
        t = self.table(key, None)
        return {name: Table(v, t.at(name)) for name, v in t.d.items()}

    def close(self):
        unknown = [k for k in self.d if k not in self.used]
        if unknown:
            raise SceneError(f"{self.at(unknown[0])}: unknown key (allowed here: {self.used})")


@contextmanager
def reported_at(path):
    """Re-raise engine ValueErrors as SceneErrors naming `path`."""
    try:
        yield
    except SceneError:
        raise
    except ValueError as exc:
        raise SceneError(f"{path}: {exc}") from None


def _reference(names, what, allow_ground=False):
    """Check for a name in `names` (and 'ground' if allowed)."""
    def check(v, path):
        string(v, path)
        if v == GROUND and allow_ground:
            return v
        if v not in names:
            _fail(path, f"unknown {what} (defined: {sorted(names)}{' and ground' if allow_ground else ''})", v)
        return v
    return check


def _node(n):
    """Check for a node index in 0..n-1."""
    def check(v, path):
        if integer(v, path) >= n:
            _fail(path, f"node {v} is not defined (nodes 0..{n - 1})", v)
        return v
    return check


def _unique_names(tables, kind):
    """The `name` of each table in a list, rejecting duplicates."""
    names = []
    for t in tables:
        name = t.get('name', string)
        if name in names:
            _fail(t.at('name'), f"duplicate {kind} name", name)
        names.append(name)
    return names


# --------------------------------------------------------------------------------- scene items
@dataclass(frozen=True)
class DesignVariable:
    """A cross-section dimension as design variable: value in [lower, upper] [unit]."""
    name: str
    unit: str
    lower: float
    upper: float
    start: float
    section: str
    dimension: str


@dataclass
class Member:
    start: int
    end: int
    elements: int
    section: str
    material: str
    vref: np.ndarray


@dataclass
class BodySpec:
    """A rigid or flexible body; `placement` holds the Model keyword arguments of its initial state."""
    name: str
    flexible: bool
    placement: dict
    nodes: np.ndarray = None
    members: list = field(default_factory=list)
    reference_node: int = 0
    rayleigh: tuple = (0.0, 0.0)
    geometric_stiffening: bool = False
    reduction: Reduction = None         # component-mode reduction (None: the nodal body)
    interface_nodes: tuple = ()         # nodes with DOFs kept as coordinates by the reduction (reference first)
    interface_dofs: tuple = ()          # FE DOFs kept as coordinates by the reduction (set by `scene.Scene`)
    mass: float = 0.0
    inertia: np.ndarray = None
    com: np.ndarray = None

    @property
    def n_mesh_nodes(self):
        return len(self.nodes) + sum(m.elements - 1 for m in self.members)


@dataclass
class Item:
    """A joint or force: the Model method and its keyword arguments; `path` for error messages."""
    name: str
    kind: str
    method: str
    kwargs: dict
    path: str
    is_input: bool = False


def _orientation(v, path):
    """Euler parameters from [p0, p1, p2, p3] (unit norm) or {axis, angle [rad]}."""
    if isinstance(v, dict):
        t = Table(v, path)
        p = euler_parameters(t.get('axis', direction), t.get('angle', number))
        t.close()
        return p
    p = vector(v, path, 4)
    if abs(np.linalg.norm(p) - 1.0) > 1e-6:
        _fail(path, "Euler parameters must have unit norm (or give {axis = [...], angle = ...})", v)
    return p


def _placement(t):
    zero = np.zeros(3)
    return dict(position=t.get('position', vector, zero), orientation=t.get('orientation', _orientation,
                                                                            np.array([1.0, 0, 0, 0])),
                velocity=t.get('velocity', vector, zero), angular_velocity=t.get('angular_velocity', vector, zero))


def _rayleigh(v, path):
    """Rayleigh damping coefficients [a_M [1/s], b_K [s]], both >= 0."""
    vector(v, path, 2)
    return tuple(nonnegative(c, f"{path}[{i}]") for i, c in enumerate(v))


def _inertia(v, path):
    """[Ixx, Iyy, Izz] or a symmetric 3x3 list; positive definite and physically realisable."""
    if isinstance(v, list) and len(v) == 3 and all(isinstance(r, list) for r in v):
        I = np.array([vector(r, f"{path}[{i}]") for i, r in enumerate(v)])
        if not np.allclose(I, I.T, rtol=1e-9, atol=1e-12 * np.max(np.abs(I))):
            _fail(path, "inertia matrix must be symmetric", v)
    else:
        I = np.diag(vector(v, path))
    ev = np.linalg.eigvalsh(I)
    if not ev[0] > 0.0:
        _fail(path, f"inertia must be positive definite (principal moments {ev.tolist()})", v)
    if ev[0] + ev[1] < ev[2] * (1.0 - 1e-12):
        _fail(path, f"principal moments {ev.tolist()} violate the triangle inequality I1 + I2 >= I3", v)
    return I


def _material(name, t):
    E = t.get('E', positive)
    if t.has('G') == t.has('nu'):
        given = [k for k in ('G', 'nu') if t.has(k)]
        raise SceneError(f"{t.path}: give exactly one of G [Pa] or nu, got {given}")
    G = t.get('G', positive, None)
    nu = t.get('nu', number, None)
    if nu is not None:
        if not -1.0 < nu < 0.5:
            _fail(t.at('nu'), "Poisson's ratio must be in (-1, 0.5)", nu)
        G = E / (2.0 * (1.0 + nu))
    mat = Material(name, E, G, t.get('rho', positive))
    t.close()
    return mat


def _section(t):
    kind = t.get('kind', one_of(*SECTION_DIMS))
    dims = {k: t.get(k, positive, None) for k in SECTION_DIMS[kind]}
    t.close()
    return kind, dims


def _design(t, sections, taken):
    name = t.get('name', string)
    sec = t.get('section', _reference(sections, 'section'))
    kind, dims = sections[sec]
    dim = t.get('dimension', one_of(*SECTION_DIMS[kind]))
    if (sec, dim) in taken:
        _fail(t.at('dimension'), f"dimension of section '{sec}' already driven by design variable "
                                 f"'{taken[(sec, dim)]}'", dim)
    if dims[dim] is not None:
        raise SceneError(f"sections.{sec}.{dim}: this dimension is the design variable '{name}'; "
                         f"remove it here and give its value as start, got {dims[dim]!r}")
    taken[(sec, dim)] = name
    dv = DesignVariable(name, t.get('unit', string, 'm'), t.get('lower', positive), t.get('upper', positive),
                        t.get('start', positive), sec, dim)
    t.close()
    if not dv.lower < dv.upper:
        _fail(t.path, f"lower = {dv.lower} must be < upper", dv.upper)
    if not dv.lower <= dv.start <= dv.upper:
        _fail(t.at('start'), f"must lie in [lower, upper] = [{dv.lower}, {dv.upper}]", dv.start)
    return dv


def _members(body, t, sections, materials):
    """Members of a flexible body, checked for references, zero length and orientation."""
    nodes = body.nodes
    node = _node(len(nodes))
    seen = {}
    for j, m in enumerate(t.tables('members')):
        a, b = m.get('from', node), m.get('to', node)
        mem = Member(a, b, m.get('elements', count, 1), m.get('section', _reference(sections, 'section')),
                     m.get('material', _reference(materials, 'material')), m.get('orientation', direction))
        m.close()
        axis = nodes[b] - nodes[a]
        if a == b or not np.linalg.norm(axis) > 0.0:
            _fail(m.path, f"zero-length member: nodes {a} and {b} are both at {nodes[a].tolist()}", [a, b])
        if np.linalg.norm(np.cross(axis, mem.vref)) <= 1e-8 * np.linalg.norm(axis) * np.linalg.norm(mem.vref):
            _fail(m.at('orientation'), f"must not be parallel to the member axis {axis.tolist()}", mem.vref.tolist())
        key = (min(a, b), max(a, b))
        if key in seen:
            _fail(m.path, f"duplicates members[{seen[key]}] (same nodes)", [a, b])
        seen[key] = j
        body.members.append(mem)
    if not body.members:
        raise SceneError(f"{t.at('members')}: a flexible body needs at least one member")
    _check_connected(body, t)


def _check_connected(body, t):
    """Every defined node is distinct and linked to the reference node through members."""
    nodes = body.nodes
    for i in range(len(nodes)):
        d = np.linalg.norm(nodes[:i] - nodes[i], axis=1)
        if np.any(d == 0.0):
            _fail(t.at(f'nodes[{i}]'), f"coincides with nodes[{int(np.argmin(d))}]", nodes[i].tolist())
    reached, front = {body.reference_node}, [body.reference_node]
    while front:
        i = front.pop()
        for m in body.members:
            for a, b in ((m.start, m.end), (m.end, m.start)):
                if a == i and b not in reached:
                    reached.add(b)
                    front.append(b)
    loose = sorted(set(range(len(nodes))) - reached)
    if loose:
        _fail(t.at(f'nodes[{loose[0]}]'), f"not connected by members to the reference node {body.reference_node}",
              nodes[loose[0]].tolist())


def _reduction(v, path):
    """`reduction = { method = "craig_bampton", modes = N }` (N ≥ 0 fixed-interface modes)."""
    t = Table(v, path)
    r = Reduction(t.get('method', one_of(*REDUCTION_METHODS)), t.get('modes', integer))
    t.close()
    return r


def _body(name, t, sections, materials):
    kind = t.get('type', one_of('rigid', 'flexible'))
    if kind == 'rigid' and t.has('reduction'):
        _fail(t.at('reduction'), "a reduction applies to flexible bodies only; this body is rigid", t.d['reduction'])
    if kind == 'rigid':
        body = BodySpec(name, False, {}, mass=t.get('mass', positive), inertia=t.get('inertia', _inertia),
                        com=t.get('com', vector, np.zeros(3)))
    else:
        nodes = t.get('nodes', array(2, 'points [x, y, z]'))
        body = BodySpec(name, True, {}, nodes=np.array([vector(x, t.at(f'nodes[{i}]')) for i, x in enumerate(nodes)]))
        body.reference_node = t.get('reference_node', _node(len(nodes)), 0)
        body.rayleigh = t.get('rayleigh', _rayleigh, (0.0, 0.0))
        body.geometric_stiffening = t.get('geometric_stiffening', boolean, False)
        body.reduction = t.get('reduction', _reduction, None)
        _members(body, t, sections, materials)
    body.placement = _placement(t)
    t.close()
    return body


# joint and force types: Model method and fields (scene key, Model keyword, check, default)
def _schemas(body_names):
    any_body = _reference(body_names, 'body', allow_ground=True)
    real_body = _reference(body_names, 'body')
    pair = [('body1', 'body1', any_body, _REQUIRED), ('body2', 'body2', any_body, _REQUIRED)]
    point = ('point', 'point', vector, _REQUIRED)
    ends = [('point1', 'point1', vector, _REQUIRED), ('point2', 'point2', vector, _REQUIRED)]
    joints = {
        'spherical': ('add_spherical', pair + [point]),
        'fixed': ('add_fixed', pair + [point]),
        'revolute': ('add_revolute', pair + [point, ('axis', 'axis', direction, _REQUIRED),
                                             ('angle', 'angle', time_function, None)]),
        'prismatic': ('add_prismatic', pair + ends + [('axis', 'axis', direction, _REQUIRED),
                                                      ('displacement', 'displacement', time_function, None)]),
    }
    forces = {
        'point': ('add_point_force', [('body', 'body', real_body, _REQUIRED), point,
                                      ('force', 'functions', function_vector, _REQUIRED)]),
        'torque': ('add_torque', [('body', 'body', real_body, _REQUIRED),
                                  ('torque', 'functions', function_vector, _REQUIRED),
                                  ('point', 'point', vector, None)]),
        'actuator': ('add_actuator', pair + ends + [
            ('stiffness', 'stiffness', nonnegative, 0.0), ('damping', 'damping', nonnegative, 0.0),
            ('free_length', 'free_length', positive, None), ('force', 'force', time_function, None)]),
    }
    return joints, forces


def _item(t, name, schemas):
    kind = t.get('type', one_of(*schemas))
    method, fields_ = schemas[kind]
    kwargs = {kw: t.get(key, check, default) for key, kw, check, default in fields_}
    if 'body1' in kwargs and kwargs['body1'] == kwargs['body2']:
        _fail(t.at('body2'), "must differ from body1", kwargs['body2'])
    return Item(name, kind, method, kwargs, t.path)


def _output(t, bodies, joints, actuators):
    """An output spec: dict with type, name and the resolved reference names."""
    kind = t.get('type', one_of(*OUTPUT_KINDS))
    flex = _reference([b for b in bodies if bodies[b].flexible], 'flexible body')
    spec = {'type': kind}
    if kind in ('node_position', 'node_displacement'):
        spec['body'] = t.get('body', flex)
        spec['node'] = t.get('node', _node(bodies[spec['body']].n_mesh_nodes))
        default = f"{spec['body']}.node{spec['node']}"
    elif kind == 'element_stress':
        spec['body'] = default = t.get('body', flex)
    elif kind == 'body_position':
        spec['body'] = default = t.get('body', _reference(bodies, 'body'))
    elif kind == 'joint_reaction':
        spec['joint'] = default = t.get('joint', _reference(joints, 'joint'))
    else:
        spec['actuator'] = default = t.get('actuator', _reference(actuators, 'actuator'))
    spec['name'] = t.get('name', string, default)
    t.close()
    return spec


#: `[solver] start`: the scene's q0 as given, or the static equilibrium at t0 (flexmbs/statics.py)
START_OPTIONS = ('given', 'static')


def _solver(t):
    s = dict(step_size=t.get('step_size', positive), end_time=t.get('end_time', positive),
             rho_inf=t.get('rho_inf', number, 0.8), baumgarte_alpha=t.get('baumgarte_alpha', nonnegative, 10.0),
             baumgarte_beta=t.get('baumgarte_beta', nonnegative, 10.0),
             newton_tol=t.get('newton_tol', positive, 1e-10), max_iterations=t.get('max_iterations', count, 25),
             output_every=t.get('output_every', count, 1), start=t.get('start', one_of(*START_OPTIONS), 'given'))
    t.close()
    if not 0.0 <= s['rho_inf'] <= 1.0:
        _fail(t.at('rho_inf'), "must be in [0, 1]", s['rho_inf'])
    if s['step_size'] > s['end_time']:
        _fail(t.at('step_size'), f"must not exceed end_time = {s['end_time']}", s['step_size'])
    return s


#: correction passes per communication step of the coupled run (driver/master.py): chosen from the
#: measured error table of the coarse weir (docs/fmu_and_master.md, "Converged coupling")
COUPLING_CORRECTIONS = 2
MAX_COUPLING_CORRECTIONS = 20


def correction_count(v, path):
    """Correction passes per step: an integer 0 .. MAX_COUPLING_CORRECTIONS (bounded work per step)."""
    if integer(v, path) > MAX_COUPLING_CORRECTIONS:
        _fail(path, f"must be at most {MAX_COUPLING_CORRECTIONS}", v)
    return v


def _cosimulation(t, solver):
    """Coupling with the hydraulic cylinder FMU: communication step [s] (default: the solver step),
    valve command u(t) ∈ [-1, 1], stabilised or plain, correction passes per step, start values of hydraulic
    FMU parameters (`_hydraulic_parameters`)."""
    c = dict(step=t.get('step', positive, None), valve_command=t.get('valve_command', time_function, None),
             stabilise=t.get('stabilise', boolean, True),
             corrections=t.get('corrections', correction_count, COUPLING_CORRECTIONS),
             hydraulics=_hydraulic_parameters(t.get('hydraulics', Table, Table({}, t.at('hydraulics')))))
    t.close()
    if c['corrections'] and not c['stabilise']:
        _fail(t.at('corrections'), "needs stabilise = true (a correction pass runs the stabilised force law)",
              c['corrections'])
    if c['step'] is not None and c['step'] > solver['end_time']:
        _fail(t.at('step'), f"must not exceed solver.end_time = {solver['end_time']:g} s", c['step'])
    if c['valve_command'] is not None:
        _check_valve_command(c['valve_command'], solver['end_time'], t.at('valve_command'))
    return c


def _check_valve_command(u, end_time, path, samples=4001):
    """|u(t)| ≤ 1 on [0, end_time], sampled at `samples` equidistant times."""
    for t in np.linspace(0.0, end_time, samples):
        value = u(float(t))[0]
        if abs(value) > 1.0:
            raise SceneError(f"{path}: the valve command must stay in [-1, 1], got {value:g} at t = {t:g} s")


def _hydraulic_parameters(t):
    """Start values of the hydraulic cylinder FMU's parameters: numbers, booleans or strings, kept as data (their
    names and ranges are the hydraulic side's to check: module docstring)."""
    for key, v in t.d.items():
        if not isinstance(v, (bool, int, float, str)):
            _fail(t.at(key), "must be a number, a boolean or a string (a hydraulic FMU parameter)", v)
    return dict(t.d)


@dataclass(frozen=True)
class LoadCase:
    """One `[[load_cases]]` entry: the scene with these loads and hydraulics (docs/scene_format.md).

    force_scale: factor ≥ 0 per point or torque force (its components times the factor);
    valve_command: the TOML value of a time function replacing `[cosimulation] valve_command`
    (None: the scene's); hydraulics: start values of hydraulic FMU parameters over
    `[cosimulation] hydraulics` (the merged table, checked as the scene's)."""
    name: str
    description: str
    force_scale: dict
    valve_command: object
    hydraulics: dict


def _time_function_as_written(v, path):
    """A valid time function, returned as its TOML value (a derived scene file writes it back)."""
    time_function(v, path)
    return v


def _load_case(t, name, scene):
    """A `[[load_cases]]` table, checked against the scene's forces and end time; its hydraulic start values
    merged over the scene's."""
    scalable = [f.name for f in scene.forces if f.kind in ('point', 'torque')]
    scales = t.get('force_scale', Table, Table({}, t.at('force_scale')))
    for force, factor in scales.d.items():
        if force not in scalable:
            _fail(scales.at(force), f"unknown force (point and torque forces: {scalable})", force)
        nonnegative(factor, scales.at(force))
    command = t.get('valve_command', _time_function_as_written, None)
    if command is not None:
        _check_valve_command(time_function(command, t.at('valve_command')), scene.solver['end_time'],
                             t.at('valve_command'))
    own = t.get('hydraulics', Table, Table({}, t.at('hydraulics')))
    hydraulics = _hydraulic_parameters(Table(dict(scene.cosimulation['hydraulics'], **own.d), own.path))
    case = LoadCase(name, t.get('description', text, ''), {k: float(v) for k, v in scales.d.items()}, command,
                    hydraulics)
    t.close()
    return case


# --------------------------------------------------------------------------------- the scene
class SceneDescription:
    """Every table of a scene, checked (docs/scene_format.md); `scene.Scene` adds the build."""

    def __init__(self, data, default_name='scene'):
        self.source = None                   # the file it was read from (scene.load_scene)
        root = Table(data, '')
        head = root.table('scene', None)
        self.name = head.get('name', string, default_name)
        self.description = head.get('description', text, '')
        self.gravity = head.get('gravity', vector, np.array([0.0, 0.0, -9.81]))
        head.close()
        self.solver = _solver(root.table('solver'))
        self.cosimulation = _cosimulation(root.table('cosimulation', None), self.solver)
        self.materials = {n: _material(n, t) for n, t in root.named('materials').items()}
        self.section_specs = {n: _section(t) for n, t in root.named('sections').items()}
        taken, tables = {}, root.tables('design')
        _unique_names(tables, 'design variable')
        self.design = [_design(t, self.section_specs, taken) for t in tables]
        for sec, (kind, dims) in self.section_specs.items():
            missing = [k for k, v in dims.items() if v is None and (sec, k) not in taken]
            if missing:
                raise SceneError(f"sections.{sec}.{missing[0]}: missing (required for kind '{kind}')")
        self.sections(self.start)
        bodies = root.named('bodies')
        if not bodies:
            raise SceneError("bodies: a scene needs at least one body")
        if GROUND in bodies:
            _fail(f'bodies.{GROUND}', "'ground' is reserved for the fixed frame", GROUND)
        self.bodies = {n: _body(n, t, self.section_specs, self.materials) for n, t in bodies.items()}
        joint_schemas, force_schemas = _schemas(list(self.bodies))
        joints, forces = root.tables('joints'), root.tables('forces')
        self.joints = [_item(t, n, joint_schemas) for t, n in zip(joints, _unique_names(joints, 'joint'))]
        self.forces = [_item(t, n, force_schemas) for t, n in zip(forces, _unique_names(forces, 'force'))]
        for t, f in zip(forces, self.forces):
            if f.kind == 'actuator':
                f.is_input = t.get('input', boolean, False)
            if f.kind == 'torque' and f.kwargs['point'] is not None and not self.bodies[f.kwargs['body']].flexible:
                _fail(t.at('point'), "a torque acts on a rigid body's frame: give a point only on a flexible body",
                      f.kwargs['point'].tolist())
        for t in joints + forces:
            t.close()
        actuators = [f.name for f in self.forces if f.kind == 'actuator']
        self.outputs = [_output(t, self.bodies, [j.name for j in self.joints], actuators)
                        for t in root.tables('outputs')]
        names = [o['name'] for o in self.outputs]
        for i, n in enumerate(names):
            if n in names[:i]:
                _fail(f'outputs[{i}].name', "duplicate output name", n)
        cases = root.tables('load_cases')
        self.load_cases = [_load_case(t, n, self)
                           for t, n in zip(cases, _unique_names(cases, 'load case'))]
        root.close()

    def hydraulic_tables(self):
        """(key path, start values) of every hydraulic parameter table: `[cosimulation] hydraulics` and each
        load case's (merged over it), for the hydraulic side's check (module docstring)."""
        return [('cosimulation.hydraulics', self.cosimulation['hydraulics'])] + [
            (f'load_cases[{i}].hydraulics', case.hydraulics) for i, case in enumerate(self.load_cases)]

    # ----------------------------------------------------------------------------- design
    @property
    def start(self):
        return np.array([d.start for d in self.design])

    def _design_vector(self, design):
        d = self.start if design is None else np.asarray(design, dtype=float)
        if d.shape != (len(self.design),) or not np.all(np.isfinite(d)):
            raise SceneError(f"design: expected {len(self.design)} finite values "
                             f"{[v.name for v in self.design]}, got {_plain(design)!r}")
        return d

    def check_design(self, design=None):
        """The design vector (start values if None), checked against the bounds."""
        d = self._design_vector(design)
        for v, x in zip(self.design, d):
            if not v.lower <= x <= v.upper:
                raise SceneError(f"design.{v.name}: {x:g} {v.unit} is outside its bounds [{v.lower:g}, {v.upper:g}]")
        return d

    def sections(self, design):
        """Section objects for a design vector (no bound check: finite differences may step past a bound)."""
        dims = {n: dict(d) for n, (_, d) in self.section_specs.items()}
        for v, x in zip(self.design, self._design_vector(design)):
            dims[v.section][v.dimension] = float(x)
        result = {}
        for n, (kind, _) in self.section_specs.items():
            with reported_at(f"sections.{n}"):
                result[n] = make_section(kind, **dims[n])
        return result


def read_toml(path):
    """The parsed TOML of a scene file (a dict), or a SceneError naming the file."""
    try:
        with path.open('rb') as fh:
            return tomllib.load(fh)
    except OSError as exc:
        raise SceneError(f"{path}: cannot read the scene file ({exc.strerror})") from None
    except tomllib.TOMLDecodeError as exc:
        raise SceneError(f"{path}: invalid TOML: {exc}") from None
