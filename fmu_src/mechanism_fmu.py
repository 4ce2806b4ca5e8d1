"""FMI 2.0 co-simulation FMU ``FlexibleMechanism``: a thin pythonfmu adapter over flexmbs.cosim.

The variables are laid out from the scene file the FMU is built for, bundled as
``resources/scene.toml`` (build.py; it also passes ``ndir``, the number of directions).
The FMU carries ``models/`` and ``flexmbs`` in its resources; the string parameter
``scene`` ('' = the bundled scene) may name another shipped scene or a scene file with
the same interface (design variables, flexible bodies and elements, recorded columns,
input actuator); anything else is refused with an Error naming it.
Arrays use the structured names ``name[i]`` / ``name[e,i]`` (i: direction, e: element);
see docs/fmu_and_master.md for the full list.  Numerics live in MechanismStepper; the FMI
boundary (call order, value checks, transactional steps) in fmu_common.fmu_boundary.CheckedSlave.
"""
import hashlib
from pathlib import Path
from typing import NamedTuple

from fmu_common.fmu_boundary import CheckedSlave, check_runtime

check_runtime(Path(__file__).parent)             # before the packages it names are imported

import numpy as np  # noqa: E402
from pythonfmu import Boolean, Fmi2Causality, Fmi2Variability, Real, String  # noqa: E402
from pythonfmu.default_experiment import DefaultExperiment  # noqa: E402

from fmu_common.fmi_xml import add_initial_unknowns, add_units, set_bounds, tangent_unit  # noqa: E402
from fmu_common.progress import step_count  # noqa: E402
from flexmbs.cosim import SOLVER_KEYS, MechanismStepper  # noqa: E402
from flexmbs.integrator import SolverError  # noqa: E402
from flexmbs.scene import Scene, load_scene  # noqa: E402
from flexmbs.scene_schema import SceneError  # noqa: E402
from flexmbs.sensitivity import DesignPartials  # noqa: E402
from flexmbs.statics import StaticError  # noqa: E402

#: the scene file this FMU is built for, in its resources (build.py)
BUNDLED_SCENE = "scene.toml"

_SCENE_UNITS = {"N m": "N.m", "-": ""}        # scene output units -> FMI unit names

#: most generalized-alpha substeps ceil(dt/h) of one communication step (bounded work per doStep)
MAX_SUBSTEPS = 1000


def layout(scene, built):
    """What fixes the variable list: design variables, flexible bodies with element counts, columns, inputs."""
    return ([(d.name, d.unit) for d in scene.design],
            [(b.name, len(b.mesh.elements)) for b in built.system.bodies if b.is_flexible],
            [c for o in built.outputs for c in o.columns], len(built.inputs))


def initial_actuator_motion(built):
    """Actuator stroke ℓ − ℓ0 [m] and velocity ℓ̇ [m/s] of the scene's initial state (0, 0 without an input)."""
    if not built.inputs:
        return 0.0, 0.0
    a = built.inputs[0]
    length, velocity = a.kinematics(built.system.jets(built.q0, built.qd0, np.zeros_like(built.q0)))[:2]
    return float(length - a.l0), float(velocity)


class SceneInterface(NamedTuple):
    """What every instance of this FMU for one scene file shares within a process (read it, never change it)."""
    scene: Scene
    layout: tuple
    stroke: float                      # initial actuator stroke ℓ − ℓ0 [m]
    velocity: float                    # initial actuator velocity ℓ̇ [m/s]
    partials: dict                     # design (tuple) -> DesignPartials, filled by `shared_design_partials`


#: scene file content digest -> SceneInterface, per process; the oldest of more than INTERFACES_KEPT is dropped
_INTERFACES = {}
INTERFACES_KEPT = 8
#: designs whose invariant partials one SceneInterface keeps (the oldest dropped)
PARTIALS_KEPT = 4


def scene_interface(path):
    """The SceneInterface of the scene file at `path`, built once per process and file content: every
    instance of this FMU (and every unpacked copy of it) shares it, so an instantiation does not rebuild
    the scene."""
    digest = hashlib.sha256(Path(path).read_bytes()).hexdigest()
    if digest not in _INTERFACES:
        scene = load_scene(path)                # its hydraulic values unchecked: the hydraulic FMU checks its own
        built = scene.build()
        if len(_INTERFACES) >= INTERFACES_KEPT:
            _INTERFACES.pop(next(iter(_INTERFACES)))
        _INTERFACES[digest] = SceneInterface(scene, layout(scene, built), *initial_actuator_motion(built), {})
    return _INTERFACES[digest]


def shared_design_partials(interface, design):
    """The invariant partials ∂I/∂d of the interface's scene at `design` (flexmbs.sensitivity.DesignPartials),
    computed once per process, scene content and design: instances that initialise at one design (a host
    that re-instantiates, a parameter sweep) share them.  They are a pure function of the scene and the
    design, so a shared copy is the same numbers as a new one."""
    key = tuple(interface.scene.check_design(design).tolist())
    memo = interface.partials
    if key not in memo:
        if len(memo) >= PARTIALS_KEPT:
            memo.pop(next(iter(memo)))
        memo[key] = DesignPartials(interface.scene, key)
    return memo[key]


class FlexibleMechanism(CheckedSlave):
    """Flexible multibody mechanism (FFRF beams, generalized-α) with design-sensitivity outputs."""

    author = "flexdesign"
    description = ("Flexible multibody mechanism driven through one actuator force; stroke, velocity, "
                   "structural mass, KS stress aggregates and their directional design derivatives")
    step_errors = (SolverError, ValueError)

    def __init__(self, ndir: int = 8, **kwargs):
        super().__init__(**kwargs)
        self.modelName = "FlexibleMechanism"
        self.models = Path(self.resources) / "models"
        self.ndir = ndir
        self.scene_name = ""
        base, self.layout, stroke, velocity, _ = scene_interface(Path(self.resources) / BUNDLED_SCENE)
        designs, bodies, columns, _ = self.layout
        self.p = dict(design={d.name: d.start for d in base.design}, ks_rho=100.0, stress_limit=100e6,
                      sensitivities=True, **{k: base.solver[k] for k in SOLVER_KEYS})
        self.seed = np.eye(ndir, len(designs))
        self.inp = dict(force=0.0, tangent=np.zeros(ndir), dstroke=0.0, dvelocity=0.0,
                        dstroke_tangent=np.zeros(ndir), dvelocity_tangent=np.zeros(ndir), rate=0.0,
                        rate_tangent=np.zeros(ndir))
        self.units = {}
        #: min/max of the bounded parameters; an open end (step size, tolerance, KS parameter and stress limit
        #: > 0, tolerance < 1e-3) is refused by `_check`
        self.bounds = {f"design.{d.name}": (d.lower, d.upper) for d in base.design} | {
            "solver.rho_inf": (0.0, 1.0), "solver.baumgarte_alpha": (0.0, None), "solver.baumgarte_beta": (0.0, None),
            "solver.step_size": (0.0, None), "solver.newton_tol": (0.0, 1e-3), "ks_rho": (0.0, None),
            "stress_limit": (0.0, None)}
        self.default_experiment = DefaultExperiment(0.0, base.solver["end_time"],
                                                    (base.cosimulation or {}).get("step") or base.solver["step_size"])
        self.stepper = None
        self.values, self.out = self._output_arrays(bodies, columns)      # before initialisation: the initial
        self.out["stroke"][...], self.out["velocity"][...] = stroke, velocity       # motion (a host may propagate it)
        self._register_parameters(base)
        self._register_inputs()
        self._register_outputs(bodies, columns)
        self.apply_start_values()

    # ----------------------------------------------------------------------------- registration
    def _add(self, var, unit=""):
        self.register_variable(var, nested=False)
        self.units[var.name] = unit

    def _parameter(self, name, unit, doc, get, set_, kind=Real):
        self._add(kind(name, causality=Fmi2Causality.parameter, variability=Fmi2Variability.fixed,
                       description=doc, getter=get, setter=set_), unit)

    def _register_parameters(self, base):
        p = self.p
        for d in base.design:
            self._parameter(f"design.{d.name}", d.unit,
                            f"design variable: {d.dimension} of section '{d.section}' [{d.unit}], "
                            f"bounds [{d.lower:g}, {d.upper:g}]",
                            lambda n=d.name: p["design"][n], lambda v, n=d.name: p["design"].__setitem__(n, v))
        for key, unit, doc in (("step_size", "s", "generalized-alpha step size h [s] (substeps of a communication step), > 0"),
                               ("rho_inf", "", "generalized-alpha spectral radius at infinity [-], range [0, 1]"),
                               ("baumgarte_alpha", "1/s", "Baumgarte stabilisation alpha_B [1/s], >= 0"),
                               ("baumgarte_beta", "1/s", "Baumgarte stabilisation beta_B [1/s], >= 0"),
                               ("newton_tol", "", "Newton-Raphson tolerance, scaled correction [-], range (0, 1e-3)"),
                               ("ks_rho", "", "KS aggregation parameter rho [-], > 0"),
                               ("stress_limit", "Pa", "stress limit sigma_lim normalising the KS aggregates [Pa], "
                                                      "> 0")):
            name = key if key in ("ks_rho", "stress_limit") else f"solver.{key}"
            self._parameter(name, unit, doc, lambda k=key: p[k], lambda v, k=key: p.__setitem__(k, v))
        self._parameter("sensitivities", "", "compute the directional design derivatives (false: all tangents 0)",
                        lambda: p["sensitivities"], lambda v: p.__setitem__("sensitivities", v), Boolean)
        self._parameter("scene", "", f"scene to run: '' = the bundled build scene '{base.name}', or a shipped scene "
                                     f"name (models/<name>.toml in the resources) or a scene file path with this "
                                     f"FMU's interface",
                        lambda: self.scene_name, lambda v: setattr(self, "scene_name", v), String)
        for i in range(self.ndir):
            for j, d in enumerate(base.design):
                self._parameter(f"seed[{i},{j}]", "", f"component {d.name} of design direction {i} "
                                                      f"[design unit per direction unit]",
                                lambda i=i, j=j: self.seed[i, j], lambda v, i=i, j=j: self.seed.__setitem__((i, j), v))

    def _register_inputs(self):
        inp = self.inp
        for key, name, unit, doc in (
                ("force", "actuator_force", "N", "input actuator force, positive pushes the ends apart [N]"),
                ("dstroke", "actuator_force_dstroke", "N/m",
                 "stabilised coupling: interface Jacobian dF/dstroke of the force source's last step (0 = hold) [N/m]"),
                ("dvelocity", "actuator_force_dvelocity", "N.s/m",
                 "stabilised coupling: interface Jacobian dF/dvelocity of the force source's last step [N s/m]"),
                ("rate", "actuator_force_rate", "N/s",
                 "corrected coupling: drift rho of the force law over the step, F += rho (t - t_n) (0 = none) [N/s]")):
            self._add(Real(name, causality=Fmi2Causality.input, description=doc, start=0.0,
                           getter=lambda k=key: inp[k], setter=lambda v, k=key: inp.__setitem__(k, v)), unit)
        for key, name, unit, what in (("tangent", "actuator_force_tangent", "N", "the actuator force"),
                                      ("dstroke_tangent", "actuator_force_dstroke_tangent", "N/m",
                                       "actuator_force_dstroke (the design-dependent coupling gain)"),
                                      ("dvelocity_tangent", "actuator_force_dvelocity_tangent", "N.s/m",
                                       "actuator_force_dvelocity (the design-dependent coupling gain)"),
                                      ("rate_tangent", "actuator_force_rate_tangent", "N/s",
                                       "actuator_force_rate (the corrected coupling's drift)")):
            for i in range(self.ndir):
                self._add(Real(f"{name}[{i}]", causality=Fmi2Causality.input, start=0.0,
                               description=f"derivative of {what} in direction {i} [{unit} per design unit]",
                               getter=lambda k=key, i=i: inp[k][i],
                               setter=lambda v, k=key, i=i: inp[k].__setitem__(i, v)), tangent_unit(unit))

    def _output(self, name, unit, doc, key, index=()):
        position = self.offsets[key] + int(np.ravel_multi_index(index, self.out[key].shape))
        self._add(Real(name, causality=Fmi2Causality.output, description=doc,
                       getter=lambda: self.values.item(position)), unit)

    def _register_outputs(self, bodies, columns):
        for key, unit, doc in (("stroke", "m", "actuator stroke, length minus retracted length [m]"),
                               ("velocity", "m/s", "actuator stroke velocity [m/s]"),
                               ("mass", "kg", "structural mass of the flexible bodies [kg]"),
                               ("holding_force", "N", "force of the input actuator in the static start ([solver] start "
                                                      "= \"static\", the actuator held at its initial length): the "
                                                      "force source's initial force for a start at rest; 0 for start "
                                                      "= \"given\" [N]")):
            self._output(key, unit, doc, key)
            for i in range(self.ndir):
                self._output(f"{key}_tangent[{i}]", tangent_unit(unit), f"derivative of the {key} in direction "
                                                                       f"{i} [{unit} per design unit]",
                             f"{key}_tangent", (i,))
        for body, ne in bodies:
            for e in range(ne):
                self._output(f"ks_{body}[{e}]", "", f"KS aggregate over time of sigma_eq/sigma_lim, element {e} "
                                                    f"of {body} [-]", f"ks_{body}", (e,))
                self._output(f"stress_{body}[{e}]", "Pa", f"current peak equivalent stress, element {e} of {body} "
                                                          f"[Pa]", f"stress_{body}", (e,))
                for i in range(self.ndir):
                    self._output(f"ks_{body}_tangent[{e},{i}]", tangent_unit(""),
                                 f"derivative of ks_{body}[{e}] in direction {i} [per design unit]",
                                 f"ks_{body}_tangent", (e, i))
        for c, (name, unit) in enumerate(columns):
            self._output(name, _SCENE_UNITS.get(unit, unit), f"recorded output {name} [{unit}]", "recorded", (c,))

    def _output_arrays(self, bodies, columns):
        """All Real outputs in one array `values` (zeros: the outputs before initialisation) and the named
        views into it, {output: array}; `offsets`: {output: its first position}; `tangent_outputs`: the outputs
        of shape (..., ndir)."""
        n = self.ndir
        shapes = dict(stroke=(), velocity=(), mass=(), holding_force=(), stroke_tangent=(n,), velocity_tangent=(n,),
                      mass_tangent=(n,), holding_force_tangent=(n,), recorded=(len(columns),))
        for body, ne in bodies:
            shapes |= {f"ks_{body}": (ne,), f"stress_{body}": (ne,), f"ks_{body}_tangent": (ne, n)}
        self.tangent_outputs = {"stroke_tangent", "velocity_tangent", "mass_tangent", "holding_force_tangent",
                                *(f"ks_{body}_tangent" for body, _ in bodies)}
        sizes = [int(np.prod(shape)) for shape in shapes.values()]
        self.offsets = dict(zip(shapes, np.cumsum([0, *sizes[:-1]]).tolist()))
        values = np.zeros(sum(sizes))
        return values, {key: values[self.offsets[key]:self.offsets[key] + size].reshape(shape)
                        for (key, shape), size in zip(shapes.items(), sizes)}

    def to_xml(self, model_options=None):
        """pythonfmu's description plus units, bounds, UnitDefinitions, InitialUnknowns and get/set FMU state."""
        root = super().to_xml(model_options or {})
        root.find("CoSimulation").set("canGetAndSetFMUstate", "true")
        for sv in root.find("ModelVariables"):
            unit = self.units[sv.get("name")]
            if unit:
                sv.find("Real").set("unit", unit)
        set_bounds(root, self.bounds)
        add_units(root, {u for u in self.units.values() if u})
        add_initial_unknowns(root, self.vars.values())
        return root

    # ----------------------------------------------------------------------------- FMI calls
    def _scene(self):
        """The SceneInterface of the scene named by the `scene` parameter, checked against this FMU's."""
        name = self.scene_name
        path = Path(self.resources) / BUNDLED_SCENE if not name else self.models / f"{name}.toml"
        if name and not path.is_file():
            path = Path(name)
        if not path.is_file():
            shipped = sorted(p.stem for p in self.models.glob("*.toml"))
            raise SceneError(f"scene: {name!r} is neither a shipped scene (shipped: {', '.join(shipped)}) "
                             f"nor a scene file")
        interface = scene_interface(path)
        if interface.layout != self.layout:
            raise SceneError(f"scene: {self.scene_name!r} has another interface than this FMU's build scene; "
                             f"build the FMU for it (build scene's interface: {self.layout})")
        return interface

    def _check(self):
        """The open ends of the ranges (min/max in `bounds`, checked by CheckedSlave)."""
        p = self.p
        checks = (("solver.step_size", p["step_size"] > 0.0, "must be > 0"),
                  ("solver.newton_tol", 0.0 < p["newton_tol"] < 1e-3, "must be in (0, 1e-3)"),
                  ("ks_rho", p["ks_rho"] > 0.0, "must be > 0"),
                  ("stress_limit", p["stress_limit"] > 0.0, "must be > 0"))
        for name, ok, what in checks:
            if not ok:
                raise SceneError(f"{name}: {what}, got {p[name.removeprefix('solver.')]!r}")

    def initialize(self):
        """Check the parameters, build the scene for the design, compute the initial outputs."""
        self._check()
        interface = self._scene()
        scene = interface.scene
        design = [self.p["design"][d.name] for d in scene.design]
        seeds = self.seed if self.p["sensitivities"] else np.zeros((0, len(design)))
        partials = shared_design_partials(interface, design) if len(seeds) else None
        solver = {k: self.p[k] for k in SOLVER_KEYS}
        try:
            self.stepper = MechanismStepper(scene, design, seeds, self.p["ks_rho"], self.p["stress_limit"], solver,
                                            t0=self.time, partials=partials)
        except (SolverError, StaticError) as exc:
            raise ValueError(f"(initial state) {exc}") from None
        self._set_inputs()
        self._update()

    def _set_inputs(self):
        inp = self.inp
        self.stepper.set_inputs(inp["force"], inp["tangent"], inp["dstroke"], inp["dvelocity"],
                                inp["dstroke_tangent"], inp["dvelocity_tangent"], inp["rate"], inp["rate_tangent"])

    def _update(self):
        """All outputs after initialisation or a step, written into `values` (the getters read it); the
        tangent columns past the stepper's k directions stay 0 (tangents off)."""
        m = self.stepper
        stroke, velocity, stroke_tangent, velocity_tangent = m.interface_outputs()
        stress = m.element_stress()
        holding_force, holding_force_tangent = m.holding_force()
        computed = dict(stroke=stroke, velocity=velocity, mass=m.mass, holding_force=holding_force,
                        stroke_tangent=stroke_tangent, velocity_tangent=velocity_tangent, mass_tangent=m.mass_tangent,
                        holding_force_tangent=holding_force_tangent, recorded=m.recorded(stress))
        for body, (ks, dks) in m.ks_values().items():
            computed |= {f"ks_{body}": ks, f"stress_{body}": stress[body], f"ks_{body}_tangent": dks.T}
        for key, value in computed.items():
            target = self.out[key]
            if key in self.tangent_outputs:
                target = target[..., :m.k]
            target[...] = value

    def outputs_finite(self):
        """Every Real output reads `values` (`_output`): all finite if it is."""
        return bool(np.isfinite(self.values).all())

    def step_limit(self, step_size):
        n = step_count(step_size, self.stepper.h)
        if n > MAX_SUBSTEPS:
            return (f"dt={step_size:g} s needs {n} substeps of solver.step_size={self.stepper.h:g} s, "
                    f"more than {MAX_SUBSTEPS}")
        return ""

    def advance(self, current_time, step_size):
        self._set_inputs()
        self.stepper.do_step(current_time, step_size)
        self._update()

    def save(self):
        """Stepper state (incl. tangents and KS sums), outputs and inputs, copied."""
        return dict(stepper=self.stepper.get_state(), values=self.values.copy(),
                    inp={key: value.copy() if isinstance(value, np.ndarray) else value
                         for key, value in self.inp.items()})

    def restore(self, state):
        self.stepper.set_state(state["stepper"])
        self.values[:] = state["values"]                         # in place: `out` views it
        for key, value in state["inp"].items():
            if isinstance(value, np.ndarray):
                self.inp[key][:] = value
            else:
                self.inp[key] = value
