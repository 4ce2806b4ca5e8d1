"""Each bad circuit parameter is rejected with a message that names it; fluids by name."""
import math

import pytest

from hydraulics.circuit import DIFFERENTIABLE, CircuitParameters, ParameterError
from hydraulics.cylinder import HydraulicCylinder
from hydraulics.integrator import StepError


@pytest.mark.parametrize("name, value, words", [
    ("fluid", "NoSuchFluid", "unknown CoolProp fluid"),
    ("fluid", "INCOMP::T66", "incompressible"),
    ("fluid", "Nitrogen", "not a liquid"),
    ("temperature", -10.0, "> 0"),
    ("air_fraction", 0.0, "(0, 0.5)"),
    ("air_fraction", 0.7, "(0, 0.5)"),
    ("air_polytropic_exponent", 2.0, "[1, 1.4]"),
    ("bore", 0.0, "> 0"),
    ("bore", -0.05, "> 0"),
    ("rod", 0.05, "smaller than bore"),
    ("rod", 0.08, "smaller than bore"),
    ("rod", -0.01, ">= 0"),
    ("stroke_length", 0.0, "> 0"),
    ("dead_volume_a", -1e-5, ">= 0"),
    ("dead_volume_b", -1e-5, ">= 0"),
    ("line_volume_a", -1e-5, ">= 0"),
    ("line_volume_b", -1e-5, ">= 0"),
    ("pump_line_volume", 0.0, "> 0"),
    ("pump_flow", -1e-4, ">= 0"),
    ("relief_pressure", math.nan, "finite"),
    ("valve_flow_coefficient", -1.0, ">= 0"),
    ("piston_leakage", -1e-14, ">= 0"),
    ("friction_velocity", 0.0, "> 0"),
    ("initial_pressure_a", 0.0, "> 0"),
    ("substeps", 0, "integer >= 1"),
    ("newton_tolerance", 0.1, "< 1e-3"),
])
def test_bad_parameter_message_names_it(name, value, words):
    with pytest.raises(ParameterError) as info:
        HydraulicCylinder(CircuitParameters(**{name: value}))
    assert info.value.parameter == name
    assert str(info.value).startswith(f"{name}: ") and words in str(info.value)


def test_zero_dead_and_line_volume_is_rejected_per_chamber():
    with pytest.raises(ParameterError, match="dead_volume_b: dead_volume_b \\+ line_volume_b must be > 0"):
        HydraulicCylinder(CircuitParameters(dead_volume_b=0.0, line_volume_b=0.0))


def test_unknown_seed_parameter_is_rejected():
    with pytest.raises(ParameterError, match="^fluid: is not a differentiable"):
        HydraulicCylinder(CircuitParameters(), 1, [{"fluid": 1.0}])
    assert "bore" in DIFFERENTIABLE and "substeps" not in DIFFERENTIABLE


@pytest.mark.parametrize("fluid", ["n-Dodecane", "HEOS::Water", "n-Decane"])
def test_equation_of_state_fluids_by_name(fluid):
    """Valve open, cylinder held at x = 0.2 m: in 10 ms the pump delivers Q_p Δt = 2e-6 m³ into the
    pump line P and chamber A.  Nearly all of it compresses the free air (fraction α of each volume
    at tank pressure, isothermal): α Σ V_i (1 − p_T/p_i) is 95–100 % of the delivered volume, the
    rest compresses the liquid (V Δp / K, K ≈ 1–2 GPa: at most 4 %)."""
    p = CircuitParameters(fluid=fluid)
    model = HydraulicCylinder(p)
    model.set_inputs(0.2, 0.0, 1.0)
    model.initialize()
    out = model.do_step(0.0, 1e-2)
    volume_p = p.pump_line_volume
    volume_a = p.dead_volume_a + p.line_volume_a + math.pi / 4 * p.bore ** 2 * 0.2
    air = p.air_fraction * (volume_p * (1 - p.tank_pressure / out.pressure_p)
                            + volume_a * (1 - p.tank_pressure / out.pressure_a))
    assert 0.95 <= air / (p.pump_flow * 1e-2) <= 1.0
    assert out.pressure_p > out.pressure_a > p.tank_pressure          # the flow runs P -> A


def test_step_before_initialize_and_bad_step_size_raise_step_error():
    model = HydraulicCylinder()
    with pytest.raises(StepError, match="initialize"):
        model.do_step(0.0, 1e-3)
    model.initialize()
    with pytest.raises(StepError, match="> 0"):
        model.do_step(0.0, 0.0)
