"""HydraulicCylinder FMU built by build.py: fmpy validate, stand-alone simulation = library, failures."""
import os
import subprocess
import sys
import zipfile
from dataclasses import fields
from pathlib import Path

import fmpy
import numpy as np
import pytest
from fmpy.fmi1 import FMICallException
from fmpy.validation import validate_fmu

from hydraulics.circuit import CircuitParameters
from hydraulics.cylinder import HydraulicCylinder, simulate

ROOT = Path(__file__).resolve().parents[1]
NDIR = 8       # directions of the build (build.py's default)
ACTIVE = 2     # directions the tests drive (the others get zero tangents)
DT, N = 5e-3, 41


@pytest.fixture(scope="module")
def fmu():
    """The project's build (build/, default directions): pythonfmu imports an FMU's slave module once
    per process, so every test of a session must load the same build of a model."""
    dest = ROOT / "build"
    subprocess.run([sys.executable, str(ROOT / "build.py"), "--dest", str(dest), "--ndir", str(NDIR)],
                   check=True, cwd=ROOT, capture_output=True)
    return str(dest / "HydraulicCylinder.fmu")


def test_build_is_idempotent(fmu):
    dest = str(Path(fmu).parent)
    run = subprocess.run([sys.executable, str(ROOT / "build.py"), "--dest", dest, "--ndir", str(NDIR)],
                         check=True, cwd=ROOT, capture_output=True, text=True)
    assert "up to date" in run.stdout


def test_fmu_runs_on_its_bundled_package_alone(fmu, tmp_path):
    """In a fresh interpreter without the repository on the path, the FMU imports resources/hydraulics and the
    shared package resources/fmu_common, which it bundles (no loose modules of the mechanism's folder)."""
    script = ("import sys, fmpy; r = fmpy.simulate_fmu(sys.argv[1], stop_time=0.01, output_interval=0.005);"
              "print(r['force'][-1]); print(sys.modules['hydraulics.cylinder'].__file__);"
              "print(sys.modules['fmu_common.fmu_boundary'].__file__)")
    env = {k: v for k, v in os.environ.items() if k != "PYTHONPATH"}
    run = subprocess.run([sys.executable, "-c", script, fmu], cwd=tmp_path, env=env, check=True,
                         capture_output=True, text=True)
    force, module, boundary = run.stdout.split()[-3:]
    assert np.isfinite(float(force))
    assert Path(module).parts[-3:] == ("resources", "hydraulics", "cylinder.py")
    assert Path(boundary).parts[-3:] == ("resources", "fmu_common", "fmu_boundary.py")
    assert not Path(module).is_relative_to(ROOT) and not Path(boundary).is_relative_to(ROOT)
    with zipfile.ZipFile(fmu) as z:
        resources = {n.split("/")[1] for n in z.namelist() if n.startswith("resources/")}
    assert {"hydraulics", "fmu_common"} <= resources
    assert not resources & {"fmu_boundary.py", "fmi_xml.py", "kernel_loader.py", "flexmbs"}


def test_fmpy_validate_reports_no_problems(fmu):
    assert validate_fmu(fmu) == []


def test_model_description_names_units_and_directions(fmu):
    md = fmpy.read_model_description(fmu)
    names = {v.name: v for v in md.modelVariables}
    assert all(v.description for v in md.modelVariables)
    for i in range(NDIR):
        for name in ("stroke_tangent", "velocity_tangent", "force_tangent", "parameter_seed"):
            assert f"{name}[{i}]" in names
    assert f"force_tangent[{NDIR}]" not in names
    assert not [v.name for v in md.modelVariables if "design variable" in v.description]
    assert names["force_tangent[3]"].description == "derivative of the rod force in direction 3 [N per design unit]"
    assert names["parameter_seed[3]"].description.startswith("circuit parameter whose derivative in direction 3 is 1")
    units = {"stroke": "m", "velocity": "m/s", "force": "N", "pressure_a": "Pa", "flow_a": "m3/s",
             "dforce_dstroke": "N/m", "dforce_dvelocity": "N.s/m", "bore": "m", "temperature": "K"}
    assert {k: names[k].unit for k in units} == units
    assert {f.name for f in fields(CircuitParameters)} <= set(names)


def inputs():
    t = DT * np.arange(N)
    v = 0.04 * np.sin(20 * t)
    x = 0.1 + np.concatenate(([0.0], np.cumsum(v[:-1]) * DT))
    u = 0.8 * np.cos(15 * t)
    dx = np.column_stack([np.cos(7 * t), np.zeros(N)])
    dv = np.column_stack([np.zeros(N), 1e-2 * np.sin(5 * t)])
    return t, x, v, u, dx, dv


def test_fmu_simulation_equals_library_model(fmu):
    t, x, v, u, dx, dv = inputs()
    sig = np.zeros(N, dtype=[("time", float), ("stroke", float), ("velocity", float), ("valve_command", float)]
                   + [(f"{n}[{i}]", float) for n in ("stroke_tangent", "velocity_tangent") for i in range(NDIR)])
    sig["time"], sig["stroke"], sig["velocity"], sig["valve_command"] = t, x, v, u
    for i in range(ACTIVE):
        sig[f"stroke_tangent[{i}]"], sig[f"velocity_tangent[{i}]"] = dx[:, i], dv[:, i]
    names = ["force", "pressure_a", "pressure_b", "dforce_dstroke", "dforce_dvelocity"] + [
        f"{n}[{i}]" for n in ("force_tangent", "pressure_a_tangent") for i in range(ACTIVE)]
    res = fmpy.simulate_fmu(fmu, stop_time=t[-1], output_interval=DT, input=sig, output=names,
                            start_values={"parameter_seed[1]": "pump_flow", "substeps": 2, "bore": 0.063})
    par = CircuitParameters(substeps=2, bore=0.063)
    ref = simulate(HydraulicCylinder(par, ACTIVE, [{}, {"pump_flow": 1.0}]), DT, x, v, u, dx, dv)
    assert np.allclose(res["time"], t)
    for name in names:
        key, _, index = name.partition("[")
        expected = ref[key][:, int(index[:-1])] if index else ref[key]
        assert res[name] == pytest.approx(expected, rel=1e-12, abs=1e-9 * np.abs(expected).max()), name
    assert np.abs(ref["force_tangent"]).max(axis=0).min() > 0  # both directions carry tangents


def simulate_logged(fmu, **kwargs):
    """fmpy.simulate_fmu with debug logging; returns (result or exception, [(status, message)])."""
    log = []
    try:
        res = fmpy.simulate_fmu(fmu, debug_logging=True, output_interval=DT,
                                logger=lambda env, name, status, category, msg: log.append((status, msg.decode())),
                                **kwargs)
    except FMICallException as exc:
        res = exc
    return res, log


@pytest.mark.parametrize("name, value", [
    ("fluid", "NoSuchFluid"), ("fluid", "INCOMP::T66"), ("bore", 0.0), ("bore", -0.05), ("rod", 0.05),
    ("dead_volume_a", -1e-5), ("line_volume_b", -1e-5), ("pump_line_volume", 0.0),
    ("parameter_seed[0]", "not_a_parameter")])
def test_bad_parameter_fails_initialisation_naming_it(fmu, name, value):
    res, log = simulate_logged(fmu, stop_time=0.02, start_values={name: value})
    assert isinstance(res, FMICallException) and res.function == "fmi2ExitInitializationMode"
    assert any(status == 3 and f"invalid parameter {name}:" in msg for status, msg in log), log


def test_failed_step_returns_discard_with_message_then_error_on_an_unchanged_retry(fmu):
    """fmpy retries a Discard that does not set fmi2Terminated with the same step: answered with Error."""
    t = DT * np.arange(8)
    sig = np.array(list(zip(t, np.where(t < 0.02, 0.1, 5.0))), dtype=[("time", float), ("stroke", float)])
    res, log = simulate_logged(fmu, stop_time=t[-1], input=sig, output=["force", "pressure_a", "stroke"])
    discards = [msg for status, msg in log if status == 2]
    assert len(discards) == 1 and "rejected" in discards[0] and "empties a chamber" in discards[0]
    assert isinstance(res, FMICallException) and res.function == "fmi2DoStep" and res.status == 3
    assert any(status == 3 and "repeats the step discarded before" in msg for status, msg in log), log


def test_the_output_field_check_covers_every_real_output(tmp_path):
    """CheckedSlave.do_step answers OK only with finite outputs; the hydraulic FMU checks the fields of its
    outputs at once (`outputs_finite`) instead of reading each output.  A NaN in any of those fields fails the
    check and is named by the outputs that read it: every Real output reads one of them."""
    from pythonfmu import Fmi2Causality, Real

    from hydraulics.hydraulic_cylinder_fmu import HydraulicCylinderSlave
    fmu = HydraulicCylinderSlave(instance_name="probe", resources=str(tmp_path))
    fmu.setup_experiment(0.0)
    fmu.enter_initialization_mode()
    fmu.exit_initialization_mode()
    assert fmu.outputs_finite() and fmu.non_finite_outputs() == []
    named = []
    for field in fmu.output_fields:
        value = getattr(fmu.out, field)
        setattr(fmu.out, field, np.full_like(value, np.nan) if isinstance(value, np.ndarray) else float("nan"))
        assert not fmu.outputs_finite()
        named += fmu.non_finite_outputs()
        setattr(fmu.out, field, value)
    outputs = [v for v in fmu.vars.values() if v.causality == Fmi2Causality.output and isinstance(v, Real)]
    assert len(outputs) > 10 and sorted(named) == sorted(f"{v.name} = nan" for v in outputs)
