"""Tangents of the whole discrete run against central finite differences (relative error <= 1e-6)."""
import math

import numpy as np
import pytest

from hydraulics.circuit import CircuitParameters
from hydraulics.cylinder import HydraulicCylinder, simulate

DT, N = 5e-3, 51
T = DT * np.arange(N)
#: blocked (relief opens), extending, valve reversed and retracting
COMMAND = np.where(T < 0.18, 1.0, -0.6)
VELOCITY = np.select([T < 0.1, T < 0.18], [0.0, 0.06], -0.05)
STROKE = 0.05 + np.concatenate(([0.0], np.cumsum(VELOCITY[:-1]) * DT))
#: FD steps move each output by about its TARGET: well above the noise (EOS pressures resolve
#: ~3e-7 Pa) and small against the valve edges' 1e4 Pa laminar zone, in which a blocked
#: cylinder's edge P->A works (strong curvature).  The step of each output comes from a rough
#: central difference (rounded down to a power of ten, so outputs share runs), then the central
#: differences are Richardson-extrapolated.
#: The interface Jacobian (the coupling gains, ~1e9 N/m) is checked the same way: its tangents are
#: mixed second derivatives.  Its differences resolve ~1e-10 relative while it is strongly curved in
#: the stroke (d F_x / d temperature: 1.8e-6 with a 1e-3 K step, 2e-7 with 1e-2 K; along a stroke
#: tangent: 6.6e-6 with a 1e-5 step, 1e-7 with 1e-6, 7.5e-7 with 1e-7).
TARGET = {"force": 0.1, "pressure_a": 30.0, "pressure_b": 30.0, "dforce_dstroke": 1e4, "dforce_dvelocity": 1.0}
PARAMS = ("bore", "rod", "pump_flow", "relief_pressure", "valve_flow_coefficient", "temperature",
          "air_fraction", "dead_volume_a", "coulomb_friction", "piston_leakage", "initial_pressure_b")
BASE = CircuitParameters(initial_pressure_b=3e5, line_volume_a=1e-4, line_volume_b=1e-4, substeps=2)


def run(par, stroke=STROKE, velocity=VELOCITY, **kwargs):
    seeds, tangents = kwargs.pop("seeds", None), kwargs
    ndir = len(seeds) if seeds else (len(tangents["stroke_tangent"][0]) if tangents else 0)
    return simulate(HydraulicCylinder(par, ndir, seeds), DT, stroke, velocity, COMMAND, **tangents)


def finite_difference(f, h0):
    """Per output k: (4 D(h/2) - D(h))/3, D(h) = (f(h) - f(-h))/2h, h from a rough D(h0) and TARGET[k]."""
    runs = {}

    def central(h, k):
        for s in (h, -h):
            if s not in runs:
                runs[s] = f(s)
        return (np.asarray(runs[h][k]) - np.asarray(runs[-h][k])) / (2 * h)

    fd = {}
    for k, target in TARGET.items():
        rough = central(h0, k)
        scale = np.abs(rough).max()
        if scale == 0.0:  # output independent of this direction
            fd[k] = rough
            continue
        h = 10.0 ** math.floor(math.log10(target / scale))
        fd[k] = (4 * central(h / 2, k) - central(h, k)) / 3
    return fd


def assert_tangent(tangent, fd, what):
    """||tangent - fd|| <= 1e-6 ||fd|| over the run (exactly zero where fd is zero)."""
    norm = np.linalg.norm(fd)
    err = np.linalg.norm(tangent - fd) / norm if norm else np.linalg.norm(tangent)
    assert err <= 1e-6, f"{what}: relative error {err:.2e}"


def test_relief_valve_and_reversal_are_exercised():
    out = run(BASE)
    assert out["flow_relief"].max() > 0.5 * BASE.pump_flow and out["flow_relief"][-1] < 0.5 * BASE.pump_flow
    assert out["flow_a"].min() < 0 < out["flow_a"].max()


@pytest.fixture(scope="module")
def parameter_tangents():
    """One run with a direction per parameter of PARAMS."""
    return run(BASE, seeds=[{name: 1.0} for name in PARAMS])


@pytest.mark.parametrize("name", PARAMS)
def test_parameter_tangents_match_central_differences(parameter_tangents, name):
    i, value = PARAMS.index(name), getattr(BASE, name)
    fd = finite_difference(lambda s: run(BASE.replace(**{name: value + s})), 1e-6 * value)
    for key in TARGET:
        assert_tangent(parameter_tangents[f"{key}_tangent"][:, i], fd[key], f"d {key} / d {name}")


def test_input_tangents_match_central_differences():
    rng = np.random.default_rng(4)
    dx = np.column_stack([1e-2 * rng.standard_normal(N), np.zeros(N)])
    dv = np.column_stack([np.zeros(N), 1e-2 * rng.standard_normal(N)])
    dx[0] = dv[0] = 0.0  # the initial fill uses the initial stroke
    tangent = run(BASE, stroke_tangent=dx, velocity_tangent=dv)
    for i, (sx, sv) in enumerate(((dx[:, 0], 0.0), (0.0, dv[:, 1]))):
        fd = finite_difference(lambda s: run(BASE, STROKE + s * sx, VELOCITY + s * sv), 1e-4)
        for key in TARGET:
            assert_tangent(tangent[f"{key}_tangent"][:, i], fd[key], f"{key}, input direction {i}")


@pytest.mark.parametrize("k", [10, 20, 40])
def test_interface_jacobian_matches_one_step_differences(k):
    """dforce_dstroke, dforce_dvelocity: one step from a saved state, inputs perturbed."""
    model = HydraulicCylinder(BASE)
    simulate(model, DT, STROKE[:k], VELOCITY[:k], COMMAND[:k])
    state = model.get_state()

    def force(x, v):
        model.set_state(state)
        model.set_inputs(x, v, COMMAND[k])
        return model.do_step(state.time, DT)

    ref = force(STROKE[k], VELOCITY[k])
    dfdx = finite_difference(lambda s: vars(force(STROKE[k] + s, VELOCITY[k])), 1e-6)["force"]
    dfdv = finite_difference(lambda s: vars(force(STROKE[k], VELOCITY[k] + s)), 1e-4)["force"]
    assert ref.dforce_dstroke == pytest.approx(dfdx, rel=1e-6)
    assert ref.dforce_dvelocity == pytest.approx(dfdv, rel=1e-6)
