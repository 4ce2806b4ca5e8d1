"""FMI 2.0 co-simulation FMU ``HydraulicCylinder``: a thin pythonfmu adapter over hydraulics.cylinder.

The number of design directions ``ndir`` is fixed when the FMU is built: build.py
passes it to pythonfmu as the new default of ``__init__(ndir=...)`` (environment
variable ``HYDRAULICS_NDIR``, default 8).  Arrays use the structured name ``name[i]``,
i = 0 .. ndir-1.  Outputs are ``initial="calculated"`` and listed in
ModelStructure/InitialUnknowns; units are declared in UnitDefinitions.  The FMI boundary
(call order, value checks, transactional steps, FMU state) is fmu_common.fmu_boundary.CheckedSlave;
build.py bundles the package fmu_common next to this script.
"""
from dataclasses import fields
from pathlib import Path
from xml.etree.ElementTree import Element

from fmu_common.fmu_boundary import CheckedSlave, check_runtime

check_runtime(Path(__file__).parent)             # before the packages it names are imported

import numpy as np  # noqa: E402
from pythonfmu import Boolean, Fmi2Causality, Fmi2Variability, Integer, Real, String  # noqa: E402
from pythonfmu.default_experiment import DefaultExperiment  # noqa: E402

from fmu_common.fmi_xml import add_initial_unknowns, add_units, set_bounds, tangent_unit  # noqa: E402
from hydraulics.circuit import DIFFERENTIABLE, FORCE, CircuitParameters, ParameterError  # noqa: E402
from hydraulics.cylinder import HydraulicCylinder  # noqa: E402
from hydraulics.fluid import Fluid, FluidError  # noqa: E402
from hydraulics.integrator import StepError  # noqa: E402

#: the valve command's range: the spool fully open towards B (-1) or A (+1)
VALVE_COMMAND_RANGE = (-1.0, 1.0)


class UnitReal(Real):
    """pythonfmu Real with a ``unit`` attribute."""

    def __init__(self, name: str, unit: str = "", **kwargs):
        super().__init__(name, **kwargs)
        self.unit = unit

    def to_xml(self) -> Element:
        node = super().to_xml()
        if self.unit:
            node.find("Real").set("unit", self.unit)
        return node


class HydraulicCylinderSlave(CheckedSlave):
    """Hydraulic cylinder circuit (pump, relief, proportional valve, two chambers) with tangents."""

    author = "flexdesign"
    description = ("Double-acting hydraulic cylinder circuit with CoolProp fluid properties; "
                   "rod force and its directional derivatives from stroke and velocity with tangents")
    step_errors = (StepError, ValueError)

    def __init__(self, ndir: int = 8, **kwargs):
        super().__init__(**kwargs)
        self.modelName = "HydraulicCylinder"
        self.ndir = ndir
        self.params = CircuitParameters()
        self.parameter_seed = [""] * ndir
        self.stroke = self.velocity = self.valve_command = 0.0
        self.stroke_tangent = np.zeros(ndir)
        self.velocity_tangent = np.zeros(ndir)
        self.holding_force = 0.0
        self.holding_force_tangent = np.zeros(ndir)
        self.model = None
        self.out = None
        #: min/max of every bounded parameter (its CircuitParameters range; an open end is refused by
        #: CircuitParameters.validate), of the valve command and of the holding force
        self.bounds = {f.name: f.metadata["range"][:2] for f in fields(CircuitParameters) if f.metadata["range"]}
        self.bounds["valve_command"] = VALVE_COMMAND_RANGE
        self.bounds["holding_force"] = FORCE[:2]
        self.default_experiment = DefaultExperiment(0.0, 1.0, 5e-3)
        self._register_parameters()
        self._register_inputs()
        self._register_outputs()
        self.apply_start_values()

    def _register_parameters(self):
        kinds = {"float": UnitReal, "int": Integer, "str": String, "bool": Boolean}
        for f in fields(CircuitParameters):
            meta, limits = f.metadata, f.metadata["range"]
            extra = {"unit": meta["unit"]} if f.type == "float" else {}
            self.register_variable(kinds[f.type](
                f.name, causality=Fmi2Causality.parameter, variability=Fmi2Variability.fixed,
                description=meta["doc"] + (f", range {limits.interval()}, maximum {limits.origin}" if limits else ""),
                getter=lambda n=f.name: getattr(self.params, n),
                setter=lambda v, n=f.name: setattr(self.params, n, v), **extra))
        for i in range(self.ndir):
            self.register_variable(String(
                f"parameter_seed[{i}]", causality=Fmi2Causality.parameter, variability=Fmi2Variability.fixed,
                description=f"circuit parameter whose derivative in direction {i} is 1 "
                            f"('' for none; one of: {', '.join(DIFFERENTIABLE)})",
                getter=lambda i=i: self.parameter_seed[i],
                setter=lambda v, i=i: self.parameter_seed.__setitem__(i, v)))

    def _register_inputs(self):
        for name, unit, doc in (("stroke", "m", "cylinder stroke, 0 = retracted [m]"),
                                ("velocity", "m/s", "stroke velocity [m/s]"),
                                ("valve_command", "", "proportional valve command, > 0 extends [-], range [-1, 1] (+-1: the "
                                                      "spool fully open)"),
                                ("holding_force", "N", "rod force that chamber A's initial pressure balances when "
                                                       "initial_force_balance is true (the mechanism FMU's output "
                                                       "holding_force); read at initialisation only [N], range "
                                                       f"{FORCE.interval()}, maximum {FORCE.origin}")):
            self.register_variable(UnitReal(name, unit, causality=Fmi2Causality.input, description=doc))
        for name, arr, unit, doc in (("stroke_tangent", self.stroke_tangent, "m", "stroke"),
                                     ("velocity_tangent", self.velocity_tangent, "m/s", "velocity"),
                                     ("holding_force_tangent", self.holding_force_tangent, "N",
                                      "holding force (initialisation only)")):
            for i in range(self.ndir):
                self.register_variable(UnitReal(
                    f"{name}[{i}]", tangent_unit(unit), causality=Fmi2Causality.input,
                    description=f"derivative of the {doc} in direction {i} [{unit} per design unit]",
                    getter=lambda a=arr, i=i: a[i], setter=lambda v, a=arr, i=i: a.__setitem__(i, v)))

    def _register_outputs(self):
        scalars = (("force", "N", "rod force on the mechanism, positive extending [N]"),
                   ("pressure_p", "Pa", "pump line pressure, absolute [Pa]"),
                   ("pressure_a", "Pa", "piston chamber pressure, absolute [Pa]"),
                   ("pressure_b", "Pa", "rod chamber pressure, absolute [Pa]"),
                   ("flow_a", "m3/s", "net valve flow into chamber A [m^3/s]"),
                   ("flow_b", "m3/s", "net valve flow into chamber B [m^3/s]"),
                   ("flow_relief", "m3/s", "relief valve flow to tank [m^3/s]"),
                   ("flow_leakage", "m3/s", "piston leakage flow A to B [m^3/s]"),
                   ("dforce_dstroke", "N/m", "interface Jacobian dF(t+dt)/d stroke(t) [N/m]"),
                   ("dforce_dvelocity", "N.s/m", "interface Jacobian dF(t+dt)/d velocity(t) [N s/m]"))
        self.output_fields = [name for name, _, _ in scalars]
        for name, unit, doc in scalars:
            self.register_variable(UnitReal(name, unit, causality=Fmi2Causality.output, description=doc,
                                            getter=lambda n=name: getattr(self.out, n) if self.out else 0.0))
        for name, unit, what in (("force_tangent", "N", "rod force"),
                                 ("dforce_dstroke_tangent", "N/m", "interface Jacobian dforce_dstroke"),
                                 ("dforce_dvelocity_tangent", "N.s/m", "interface Jacobian dforce_dvelocity"),
                                 ("pressure_a_tangent", "Pa", "chamber A pressure"),
                                 ("pressure_b_tangent", "Pa", "chamber B pressure")):
            self.output_fields.append(name)
            for i in range(self.ndir):
                self.register_variable(UnitReal(
                    f"{name}[{i}]", tangent_unit(unit), causality=Fmi2Causality.output,
                    description=f"derivative of the {what} in direction {i} [{unit} per design unit]",
                    getter=lambda n=name, i=i: getattr(self.out, n)[i] if self.out else 0.0))

    def outputs_finite(self):
        """Every Real output reads a field of `out` in `output_fields` (0 before initialisation): all
        finite if those fields are."""
        return self.out is None or all(np.isfinite(getattr(self.out, name)).all() for name in self.output_fields)

    def to_xml(self, model_options=None) -> Element:
        """pythonfmu's description plus bounds, UnitDefinitions, InitialUnknowns and get/set FMU state."""
        root = super().to_xml(model_options or {})
        root.find("CoSimulation").set("canGetAndSetFMUstate", "true")
        set_bounds(root, self.bounds)
        add_units(root, {v.unit for v in self.vars.values() if getattr(v, "unit", "")})
        add_initial_unknowns(root, self.vars.values())
        return root

    def _set_inputs(self):
        self.model.set_inputs(self.stroke, self.velocity, self.valve_command,
                              self.stroke_tangent, self.velocity_tangent)

    def initialize(self):
        """Validate the parameters, fill the chambers, compute the initial outputs."""
        for i, s in enumerate(self.parameter_seed):
            if s and s not in DIFFERENTIABLE:
                raise ParameterError(f"parameter_seed[{i}]", f"unknown circuit parameter {s!r}")
        self.params.validate()
        try:
            Fluid(self.params.fluid)
        except FluidError as exc:
            raise ParameterError("fluid", str(exc).removeprefix("fluid: ")) from None
        seeds = [{s: 1.0} if s else {} for s in self.parameter_seed]
        self.model = HydraulicCylinder(self.params, self.ndir, seeds)
        self._set_inputs()
        self.model.set_holding_force(self.holding_force, self.holding_force_tangent)
        try:
            self.out = self.model.initialize(self.time)
        except StepError as exc:
            raise ValueError(f"(initial state) {exc} (stroke = {self.stroke!r} m)") from None

    def advance(self, current_time, step_size):
        self._set_inputs()
        self.out = self.model.do_step(current_time, step_size)

    def save(self):
        """Model state, outputs and inputs (everything that determines the continuation)."""
        return dict(model=self.model.get_state(), out=self.out,
                    inputs=(self.stroke, self.velocity, self.valve_command,
                            self.stroke_tangent.copy(), self.velocity_tangent.copy()))

    def restore(self, state):
        self.model.set_state(state["model"])
        self.out = state["out"]
        self.stroke, self.velocity, self.valve_command, st, vt = state["inputs"]
        self.stroke_tangent[:] = st
        self.velocity_tangent[:] = vt
