"""FMI 2.0 co-simulation FMU ``HydraulicCylinder``: a thin pythonfmu adapter over hydraulics.cylinder.

The number of design directions ``ndir`` is fixed when the FMU is built: build.py
passes it to pythonfmu as the new default of ``__init__(ndir=...)`` (environment
variable ``HYDRAULICS_NDIR``, default 8).  Arrays use the structured name ``name[i]``,
i = 0 .. ndir-1.  Outputs are ``initial="calculated"`` and listed in
ModelStructure/InitialUnknowns; units are declared in UnitDefinitions.
"""
from dataclasses import fields
from xml.etree.ElementTree import Element, SubElement

import numpy as np
from pythonfmu import Fmi2Causality, Fmi2Slave, Fmi2Variability, Integer, Real, String
from pythonfmu.enums import Fmi2Status

from hydraulics.circuit import DIFFERENTIABLE, CircuitParameters, ParameterError
from hydraulics.cylinder import HydraulicCylinder
from hydraulics.integrator import StepError

#: SI base-unit exponents (kg, m, s, K) of every unit name used below.
UNITS = {
    "m": (0, 1, 0, 0), "m/s": (0, 1, -1, 0), "N": (1, 1, -2, 0), "N/m": (1, 0, -2, 0),
    "N.s/m": (1, 0, -1, 0), "Pa": (1, -1, -2, 0), "m3": (0, 3, 0, 0), "m3/s": (0, 3, -1, 0),
    "m3/(s.Pa)": (-1, 4, 1, 0), "K": (0, 0, 0, 1),
}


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


class HydraulicCylinderSlave(Fmi2Slave):
    """Hydraulic cylinder circuit (pump, relief, proportional valve, two chambers) with tangents."""

    author = "flexdesign"
    description = ("Double-acting hydraulic cylinder circuit with CoolProp fluid properties; "
                   "rod force and its directional derivatives from stroke and velocity with tangents")

    def __init__(self, ndir: int = 8, **kwargs):
        super().__init__(**kwargs)
        self.modelName = "HydraulicCylinder"
        self.ndir = ndir
        self.params = CircuitParameters()
        self.parameter_seed = [""] * ndir
        self.stroke = self.velocity = self.valve_command = 0.0
        self.stroke_tangent = np.zeros(ndir)
        self.velocity_tangent = np.zeros(ndir)
        self.model = None
        self.out = None
        self._register_parameters()
        self._register_inputs()
        self._register_outputs()

    def _register_parameters(self):
        kinds = {"float": UnitReal, "int": Integer, "str": String}
        for f in fields(CircuitParameters):
            meta = f.metadata
            extra = {"unit": meta["unit"]} if f.type == "float" else {}
            self.register_variable(kinds[f.type](
                f.name, causality=Fmi2Causality.parameter, variability=Fmi2Variability.fixed,
                description=meta["doc"], getter=lambda n=f.name: getattr(self.params, n),
                setter=lambda v, n=f.name: setattr(self.params, n, v), **extra))
        for i in range(self.ndir):
            self.register_variable(String(
                f"parameter_seed[{i}]", causality=Fmi2Causality.parameter, variability=Fmi2Variability.fixed,
                description=f"circuit parameter whose derivative w.r.t. design variable {i} is 1 "
                            f"('' for none; one of: {', '.join(DIFFERENTIABLE)})",
                getter=lambda i=i: self.parameter_seed[i],
                setter=lambda v, i=i: self.parameter_seed.__setitem__(i, v)))

    def _register_inputs(self):
        for name, unit, doc in (("stroke", "m", "cylinder stroke, 0 = retracted [m]"),
                                ("velocity", "m/s", "stroke velocity [m/s]"),
                                ("valve_command", "", "proportional valve command, -1..1, > 0 extends [-]")):
            self.register_variable(UnitReal(name, unit, causality=Fmi2Causality.input, description=doc))
        for name, arr, unit, doc in (("stroke_tangent", self.stroke_tangent, "m", "stroke"),
                                     ("velocity_tangent", self.velocity_tangent, "m/s", "velocity")):
            for i in range(self.ndir):
                self.register_variable(UnitReal(
                    f"{name}[{i}]", causality=Fmi2Causality.input,
                    description=f"derivative of the {doc} w.r.t. design variable {i} [{unit} per design unit]",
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
        for name, unit, doc in scalars:
            self.register_variable(UnitReal(name, unit, causality=Fmi2Causality.output, description=doc,
                                            getter=lambda n=name: getattr(self.out, n) if self.out else 0.0))
        for name, unit, what in (("force_tangent", "N", "rod force"),
                                 ("dforce_dstroke_tangent", "N/m", "interface Jacobian dforce_dstroke"),
                                 ("dforce_dvelocity_tangent", "N.s/m", "interface Jacobian dforce_dvelocity"),
                                 ("pressure_a_tangent", "Pa", "chamber A pressure"),
                                 ("pressure_b_tangent", "Pa", "chamber B pressure")):
            for i in range(self.ndir):
                self.register_variable(UnitReal(
                    f"{name}[{i}]", causality=Fmi2Causality.output,
                    description=f"derivative of the {what} w.r.t. design variable {i} [{unit} per design unit]",
                    getter=lambda n=name, i=i: getattr(self.out, n)[i] if self.out else 0.0))

    def to_xml(self, model_options=None) -> Element:
        """pythonfmu's description plus UnitDefinitions and ModelStructure/InitialUnknowns."""
        root = super().to_xml(model_options or {})
        used = sorted({v.unit for v in self.vars.values() if getattr(v, "unit", "")})
        units = Element("UnitDefinitions")
        for name in used:
            base = {k: str(e) for k, e in zip(("kg", "m", "s", "K"), UNITS[name]) if e}
            SubElement(SubElement(units, "Unit", name=name), "BaseUnit", base)
        root.insert(list(root).index(root.find("CoSimulation")) + 1, units)
        initial = SubElement(root.find("ModelStructure"), "InitialUnknowns")
        for i, v in enumerate(self.vars.values()):
            if v.causality == Fmi2Causality.output:
                SubElement(initial, "Unknown", index=str(i + 1))
        return root

    def _set_inputs(self):
        self.model.set_inputs(self.stroke, self.velocity, self.valve_command,
                              self.stroke_tangent, self.velocity_tangent)

    def exit_initialization_mode(self):
        """Validate the parameters, fill the chambers, compute the initial outputs."""
        try:
            unknown = [s for s in self.parameter_seed if s and s not in DIFFERENTIABLE]
            if unknown:
                raise ParameterError("parameter_seed", f"unknown circuit parameter {unknown[0]!r}")
            seeds = [{s: 1.0} if s else {} for s in self.parameter_seed]
            self.model = HydraulicCylinder(self.params, self.ndir, seeds)
            self._set_inputs()
            self.out = self.model.initialize()
        except ParameterError as exc:
            self.log(f"invalid parameter {exc}", Fmi2Status.error)
            raise
        except (StepError, ValueError) as exc:
            self.log(f"initialisation failed: {exc}", Fmi2Status.error)
            raise

    def do_step(self, current_time, step_size):
        """One communication step; on failure log, keep the previous outputs and return Discard."""
        self._set_inputs()
        try:
            self.out = self.model.do_step(current_time, step_size)
        except (StepError, ValueError) as exc:
            self.log(f"step at t={current_time:g} s, dt={step_size:g} s rejected: {exc}", Fmi2Status.discard)
            return False
        return True
