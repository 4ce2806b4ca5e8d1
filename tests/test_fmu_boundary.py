"""The FMU boundary of both FMUs as built by build.py (corrected pythonfmu wrapper, fmu_boundary.CheckedSlave):
a quick bad-input sweep in child processes, the strict FMI 2.0 items, transactional steps and FMU state that
reproduce the continuation bit for bit, free after a failed initialisation, and the instantiate/free leak.

Every host runs in a child process (`in_child`): a crash of the host is a failed test, not a lost session.
"""
import json
import math
import os
import re
import subprocess
import sys
import textwrap
from pathlib import Path

import pytest
from fmpy import read_model_description

from benchmarks.fmu import QUICK_BAD as QUICK, bad_input_cases as cases, classify, run_cases as run

ROOT = Path(__file__).resolve().parents[1]
NDIR = 8

#: fmpy in a child: `open_fmu(path, name)` -> (FMU2Slave, log list, model description), `refs(md, names)`
PRELUDE = textwrap.dedent("""
    import json, math, sys
    from ctypes import CDLL
    from ctypes.util import find_library
    from fmpy import extract, read_model_description
    from fmpy.fmi1 import FMICallException
    from fmpy.fmi2 import (FMU2Slave, fmi2CallbackAllocateMemoryTYPE, fmi2CallbackFreeMemoryTYPE,
                           fmi2CallbackFunctions, fmi2CallbackLoggerTYPE)
    libc = CDLL(find_library('c'))
    LOG = []
    CALLBACKS = fmi2CallbackFunctions()
    CALLBACKS.logger = fmi2CallbackLoggerTYPE(lambda env, n, status, c, m: LOG.append((status, m.decode())))
    CALLBACKS.allocateMemory = fmi2CallbackAllocateMemoryTYPE(libc.calloc)
    CALLBACKS.freeMemory = fmi2CallbackFreeMemoryTYPE(libc.free)
    UNZIPPED = {}

    def open_fmu(path, name='probe', guid=None, keep_library=False):
        if path not in UNZIPPED:
            UNZIPPED[path] = (extract(path), read_model_description(path))
        unzipped, md = UNZIPPED[path]
        fmu = FMU2Slave(guid=guid or md.guid, unzipDirectory=unzipped,
                        modelIdentifier=md.coSimulation.modelIdentifier, instanceName=name)
        fmu.instantiate(callbacks=CALLBACKS, loggingOn=True)
        return fmu, md

    def refs(md, *names):
        by_name = {v.name: v.valueReference for v in md.modelVariables}
        return [by_name[n] for n in names]

    def status(f, *args):
        try:
            f(*args)
            return 0
        except FMICallException as exc:
            return exc.status

    def initialised(path, name='probe', start=()):
        fmu, md = open_fmu(path, name)
        fmu.setupExperiment(startTime=0.0)
        fmu.enterInitializationMode()
        for n, v in start:
            fmu.setReal(refs(md, n), [v])
        fmu.exitInitializationMode()
        return fmu, md
""")


def in_child(code, timeout=600, helpers=""):
    """Run PRELUDE + helpers + code in a fresh interpreter without the repository on the path; its last stdout
    line is JSON."""
    env = {k: v for k, v in os.environ.items() if k != "PYTHONPATH"}
    out = subprocess.run([sys.executable, "-c", PRELUDE + helpers + textwrap.dedent(code)], capture_output=True,
                         text=True,
                         timeout=timeout, cwd="/", env=env)
    assert out.returncode == 0, f"host exited with {out.returncode}:\n{out.stderr[-3000:]}"
    return json.loads(out.stdout.strip().splitlines()[-1])


@pytest.fixture(scope="module")
def fmus():
    """(HydraulicCylinder.fmu, FlexibleMechanism.fmu) of build.py's default build in build/."""
    subprocess.run([sys.executable, str(ROOT / "build.py"), "--dest", str(ROOT / "build"), "--ndir", str(NDIR)],
                   check=True, cwd=ROOT, capture_output=True)
    return str(ROOT / "build" / "HydraulicCylinder.fmu"), str(ROOT / "build" / "FlexibleMechanism.fmu")


def quick_cases(fmu):
    """One case per kind of variable and bad value: every input, and the first parameters of each type."""
    todo, seen = [], {}
    md = {v.name: v for v in read_model_description(fmu).modelVariables}
    for case in cases(fmu, QUICK):
        v = md[case["name"]]
        key = (v.causality, v.type, case["name"].partition("[")[0], repr(case["value"]))
        if v.causality == "input" and "[" not in case["name"] or seen.setdefault(key, case) is case:
            todo.append(case)
    return todo


@pytest.mark.parametrize("which", [0, 1], ids=["HydraulicCylinder", "FlexibleMechanism"])
def test_quick_bad_input_sweep_is_refused_by_name_or_accepted_with_finite_outputs(fmus, which):
    results = run(fmus[which], quick_cases(fmus[which]), timeout=300)
    bad = [(r["name"], r["value"], classify(r), r.get("log", [])[-2:]) for r in results
           if classify(r) not in ("accepted", "refused")]
    assert not bad, bad
    assert sum(classify(r) == "refused" for r in results) >= len(results) // 2


def test_model_descriptions_declare_units_bounds_and_default_experiment(fmus):
    from fmpy.validation import validate_fmu
    from flexmbs.scene import load_scene
    hydraulic, mechanism = (read_model_description(f) for f in fmus)
    for md, fmu in zip((hydraulic, mechanism), fmus):
        assert validate_fmu(fmu) == []
        assert md.defaultExperiment.startTime == "0.0" and float(md.defaultExperiment.stepSize) > 0.0
        assert md.coSimulation.canGetAndSetFMUstate
        units = {u.name: u for u in md.unitDefinitions}
        for v in md.modelVariables:
            if "_tangent[" in v.name:
                assert v.unit.endswith("/design_unit") and units[v.unit].baseUnit is None, v.name
    h = {v.name: v for v in hydraulic.modelVariables}
    assert h["valve_flow_coefficient"].unit == "m3/(s.Pa0.5)"
    assert (h["substeps"].min, h["substeps"].max) == ("1", "1000")
    assert h["force_tangent[0]"].unit == "N/design_unit" and h["force"].unit == "N"
    m = {v.name: v for v in mechanism.modelVariables}
    for d in load_scene(ROOT / "models" / "tyrolean_weir.toml").design:
        assert (float(m[f"design.{d.name}"].min), float(m[f"design.{d.name}"].max)) == (d.lower, d.upper)
    assert [(m[n].min, m[n].max) for n in ("solver.rho_inf", "solver.newton_tol", "solver.step_size", "ks_rho",
                                           "stress_limit", "solver.baumgarte_alpha")] == [
        ("0.0", "1.0"), ("0.0", "0.001"), ("0.0", None), ("0.0", None), ("0.0", None), ("0.0", None)]


def test_strict_fmi_calls_are_answered_with_error_and_the_host_survives(fmus):
    r = in_child(f"""
        r = {{}}
        fmu, md = open_fmu({fmus[0]!r})
        bore, force = refs(md, 'bore', 'force')
        r['doStep before initialisation'] = status(fmu.doStep, 0.0, 5e-3)
        fmu.setupExperiment(startTime=0.0)
        fmu.enterInitializationMode()
        fmu.exitInitializationMode()
        r['fixed parameter after initialisation'] = status(fmu.setReal, [bore], [0.06])
        r['bore unchanged'] = fmu.getReal([bore])[0]
        r['set an output'] = status(fmu.setReal, [force], [1.0])
        r['get unknown value reference'] = status(fmu.getReal, [10 ** 6])
        r['set unknown value reference'] = status(fmu.setReal, [10 ** 6], [1.0])
        r['Integer setter on a Real'] = status(fmu.setInteger, [bore], [1])
        r['step of inf'] = status(fmu.doStep, 0.0, math.inf)
        r['Terminated after Discard'] = fmu.getBooleanStatus(3)
        r['step after Discard'] = status(fmu.doStep, 0.0, 5e-3)
        r['terminate'] = status(fmu.terminate)
        r['second terminate'] = status(fmu.terminate)
        fmu.freeInstance()
        try:
            open_fmu({fmus[0]!r}, guid='{{00000000-0000-0000-0000-000000000000}}')
            r['wrong GUID instantiated'] = True
        except Exception:
            r['wrong GUID instantiated'] = False
        r['GUID logged'] = any('fmuGUID' in m for s, m in LOG)
        print(json.dumps(r))""")
    assert r == {"doStep before initialisation": 3, "fixed parameter after initialisation": 3, "bore unchanged": 0.05,
                 "set an output": 3, "get unknown value reference": 3, "set unknown value reference": 3,
                 "Integer setter on a Real": 3, "step of inf": 2, "Terminated after Discard": False,
                 "step after Discard": 0, "terminate": 0, "second terminate": 3, "wrong GUID instantiated": False,
                 "GUID logged": True}


#: parameters of the hydraulic FMU that were accepted at 1e300 before they declared a finite maximum
UNBOUNDED_BEFORE = ("stroke_length", "dead_volume_a", "dead_volume_b", "line_volume_a", "line_volume_b",
                    "coulomb_friction", "viscous_friction", "end_stop_stiffness", "end_stop_damping",
                    "end_stop_smoothing", "friction_velocity")


def test_out_of_range_values_are_refused_naming_them_and_the_host_goes_on(fmus):
    """A parameter above its maximum fails fmi2ExitInitializationMode, a valve command outside [-1, 1] or a
    holding force beyond 1e10 N fails fmi2SetReal, each with an Error naming the variable and the value; in the
    same process a good instance initialises and steps."""
    r = in_child(f"""
        r = {{}}
        for k, name in enumerate({UNBOUNDED_BEFORE!r}):
            fmu, md = open_fmu({fmus[0]!r}, f'p{{k}}')
            fmu.setupExperiment(startTime=0.0)
            fmu.enterInitializationMode()
            fmu.setReal(refs(md, name), [1e300])
            r[name] = status(fmu.exitInitializationMode)
            fmu.freeInstance()
        fmu, md = initialised({fmus[0]!r}, 'valve')
        for value in (1e300, -1e300, 1.5):
            r[f'valve_command = {{value!r}}'] = status(fmu.setReal, refs(md, 'valve_command'), [value])
        r['valve_command = 1.0'] = status(fmu.setReal, refs(md, 'valve_command'), [1.0])
        r['holding_force = 1e+300'] = status(fmu.setReal, refs(md, 'holding_force'), [1e300])
        r['step'] = status(fmu.doStep, 0.0, float(md.defaultExperiment.stepSize))
        r['force finite'] = math.isfinite(fmu.getReal(refs(md, 'force'))[0])
        print(json.dumps(dict(r, log=[(s, m) for s, m in LOG if s == 3])))""")
    log = r.pop("log")
    assert r == dict({name: 3 for name in UNBOUNDED_BEFORE}, **{
        "valve_command = 1e+300": 3, "valve_command = -1e+300": 3, "valve_command = 1.5": 3,
        "valve_command = 1.0": 0, "holding_force = 1e+300": 3, "step": 0, "force finite": True})
    for name in UNBOUNDED_BEFORE:
        assert any(m.startswith(f"invalid parameter {name}: must be in [") and m.endswith("got 1e+300")
                   for s, m in log), name
    for value in ("1e+300", "-1e+300", "1.5"):
        assert [3, f"valve_command: must be in [-1, 1], got {value}"] in log, value
    assert [3, "holding_force: must be in [-1e+10, 1e+10], got 1e+300"] in log


def test_hydraulic_model_description_declares_every_range_with_where_its_maximum_comes_from(fmus):
    """Every Real and Integer parameter of the cylinder declares a finite min and max (read from the XML with
    xml.etree), and its description gives the range and why that maximum; so do the valve command, in [-1, 1],
    and the holding force."""
    import xml.etree.ElementTree as ET
    import zipfile
    with zipfile.ZipFile(fmus[0]) as z:
        root = ET.fromstring(z.read("modelDescription.xml"))
    declared = {}
    for sv in root.iter("ScalarVariable"):
        node = sv.find("Real") if sv.find("Real") is not None else sv.find("Integer")
        if node is not None and (sv.get("causality") == "parameter" or sv.get("name") in ("valve_command",
                                                                                          "holding_force")):
            declared[sv.get("name")] = (node.get("min"), node.get("max"), sv.get("description"))
    assert len(declared) == 34
    for name, (low, high, description) in declared.items():
        assert low is not None and high is not None and math.isfinite(float(high)), name
        assert "range [" in description or "range (" in description, (name, description)
    limits = {name: (float(low), float(high)) for name, (low, high, _) in declared.items()}
    assert limits["valve_command"] == (-1.0, 1.0) and limits["holding_force"] == (-1e10, 1e10)
    assert {n: limits[n] for n in ("stroke_length", "dead_volume_a", "line_volume_b", "coulomb_friction",
                                   "end_stop_stiffness", "temperature", "relief_pressure", "substeps")} == {
        "stroke_length": (0.0, 10.0), "dead_volume_a": (0.0, 100.0), "line_volume_b": (0.0, 100.0),
        "coulomb_friction": (0.0, 1e10), "end_stop_stiffness": (0.0, 1e15), "temperature": (0.0, 800.0),
        "relief_pressure": (0.0, 1e9), "substeps": (1.0, 1000.0)}
    assert "maximum 10 m: a longer chamber or line is not lumped" in declared["stroke_length"][2]


@pytest.mark.parametrize("which", [0, 1], ids=["HydraulicCylinder", "FlexibleMechanism"])
def test_a_communication_point_that_jumps_ahead_or_back_is_discarded(fmus, which):
    """A step from another time than the FMU's is Discarded before any work with a log line naming
    currentCommunicationPoint; the same step repeated is an Error; the step from the FMU's time then runs, as
    does a step from the time of an FMU state set, and from a start time that is not 0."""
    r = in_child(f"""
        fmu, md = initialised({fmus[which]!r})
        h = float(md.defaultExperiment.stepSize)
        r = [status(fmu.doStep, 0.0, h), status(fmu.doStep, 3 * h, h), status(fmu.doStep, 3 * h, h),
             status(fmu.doStep, 0.0, h)]
        state = fmu.getFMUstate()
        r += [status(fmu.doStep, h, h), status(fmu.doStep, 2 * h, h)]
        fmu.setFMUstate(state)
        r += [status(fmu.doStep, h, h)]
        fmu.terminate()
        fmu.freeInstance()
        late, md = open_fmu({fmus[which]!r}, 'late')
        late.setupExperiment(startTime=1.0)
        late.enterInitializationMode()
        late.exitInitializationMode()
        r += [status(late.doStep, 0.0, h), status(late.doStep, 1.0, h)]
        print(json.dumps(dict(statuses=r, log=[(s, m) for s, m in LOG if s in (2, 3)])))""")
    assert r["statuses"] == [0, 2, 3, 2, 0, 0, 0, 2, 0]
    discards = [m for s, m in r["log"] if s == 2]
    assert len(discards) == 3 and all("currentCommunicationPoint = " in m for m in discards), discards
    assert "currentCommunicationPoint = 0.015 s is not the FMU's time" in discards[0] or which == 1, discards


CONTINUATION = textwrap.dedent("""
    def steps(fmu, md, t, n, h, inputs):
        '''n steps of h from t with the inputs of each step; all Real outputs after the last.'''
        outputs = [v.valueReference for v in md.modelVariables if v.causality == 'output' and v.type == 'Real']
        for k in range(n):
            for name, f in inputs.items():
                fmu.setReal(refs(md, name), [f(t)])
            fmu.doStep(t, h)
            t += h
        return fmu.getReal(outputs)
""")
#: inputs per FMU: a valve that opens against a moving rod; a force ramp on the mechanism
INPUTS = ("{'stroke': lambda t: 0.1 + 0.02 * t, 'velocity': lambda t: 0.02, 'valve_command': lambda t: 0.8, "
          "'stroke_tangent[0]': lambda t: 1.0 + t}",
          "{'actuator_force': lambda t: 1000.0 + 2e4 * t, 'actuator_force_tangent[0]': lambda t: 10.0}")


@pytest.mark.parametrize("which", [0, 1], ids=["HydraulicCylinder", "FlexibleMechanism"])
def test_state_restore_and_discarded_step_reproduce_the_continuation_bit_for_bit(fmus, which):
    r = in_child(helpers=CONTINUATION, code=f"""
        path, inputs = {fmus[which]!r}, {INPUTS[which]}
        fmu, md = initialised(path)
        h = float(md.defaultExperiment.stepSize)
        steps(fmu, md, 0.0, 2, h, inputs)
        state = fmu.getFMUstate()
        first = steps(fmu, md, 2 * h, 3, h, inputs)
        fmu.setFMUstate(state)
        again = steps(fmu, md, 2 * h, 3, h, inputs)
        fmu.freeFMUstate(state)
        fmu.terminate()
        fmu.freeInstance()
        fmu, md = initialised(path, 'retry')
        steps(fmu, md, 0.0, 2, h, inputs)
        discards = [status(fmu.doStep, 2 * h, dt) for dt in (1e3, math.inf, -h)]
        retried = steps(fmu, md, 2 * h, 3, h, inputs)
        print(json.dumps(dict(first=first, again=again, retried=retried, discards=discards,
                              finite=all(map(math.isfinite, first)))))""")
    assert r["discards"] == [2, 2, 2] or which == 0 and r["discards"][1:] == [2, 2]
    assert r["finite"] and r["again"] == r["first"] and r["retried"] == r["first"]


BAD_PARAMETER = ("bore", 0.0), ("stress_limit", -1.0)


@pytest.mark.parametrize("which", [0, 1], ids=["HydraulicCylinder", "FlexibleMechanism"])
def test_free_after_failed_initialisation_then_good_runs_in_fmpy(fmus, which):
    name, value = BAD_PARAMETER[which]
    r = in_child(f"""
        statuses, finite = [], []
        for k in range(7):
            fmu, md = open_fmu({fmus[which]!r}, f'bad{{k}}')
            fmu.setupExperiment(startTime=0.0)
            fmu.enterInitializationMode()
            fmu.setReal(refs(md, {name!r}), [{value!r}])
            statuses.append(status(fmu.exitInitializationMode))
            fmu.freeInstance()
            good, md = initialised({fmus[which]!r}, f'good{{k}}')
            good.doStep(0.0, float(md.defaultExperiment.stepSize))
            finite.append(all(map(math.isfinite, good.getReal(
                [v.valueReference for v in md.modelVariables if v.causality == 'output' and v.type == 'Real']))))
            good.terminate()
            good.freeInstance()
        named = any(s == 3 and {name!r} in m and {repr(value)!r} in m for s, m in LOG)
        print(json.dumps(dict(statuses=statuses, finite=finite, named=named)))""")
    assert r == dict(statuses=[3] * 7, finite=[True] * 7, named=True)


#: a discarded first step in libcosim: inputs that empty a chamber; a step of 1000 s (more than 1000 substeps)
BAD_STEP = ({"stroke": 0.45, "velocity": 100.0}, None), ({}, 1e3)


@pytest.mark.parametrize("which", [0, 1], ids=["HydraulicCylinder", "FlexibleMechanism"])
def test_discarded_step_then_free_then_good_runs_in_libcosimpy(fmus, which):
    """libcosim ends the simulation on a Discard and frees the instance; the process goes on.  (libcosim 0.0.6
    calls std::terminate on any non-OK status during initialisation, Error as Fatal: see docs/fmu_and_master.md.)"""
    import libcosimpy  # noqa: F401  (a test requirement, pyproject [test]: missing is a failure, not a skip)
    inputs, bad_step = BAD_STEP[which]
    r = in_child(f"""
        from libcosimpy.CosimExecution import CosimExecution
        from libcosimpy.CosimSlave import CosimLocalSlave
        md = read_model_description({fmus[which]!r})
        h = float(md.defaultExperiment.stepSize)
        ran = []
        for k in range(3):
            for bad in (True, False):
                step = {bad_step!r} if bad and {bad_step!r} else h
                ex = CosimExecution.from_step_size(step_size=int(step * 1e9))
                index = ex.add_local_slave(CosimLocalSlave(fmu_path={fmus[which]!r}, instance_name=f's{{k}}{{bad}}'))
                for name, value in ({inputs!r} if bad else {{}}).items():
                    ex.real_initial_value(index, refs(md, name)[0], value)
                ran.append(bool(ex.simulate_until(target_time=int(2 * step * 1e9))))
                del ex
        print(json.dumps(ran))""")
    assert r == [False, True] * 3


#: instantiate/free cycles of the leak check: 300 for the hydraulics, 100 for the mechanism; cycles of warm-up
#: before them: the resident set of a fresh host grows once, by about 0.75 MiB over the first 250 cycles
#: (HydraulicCylinder: 4.9 KiB per cycle over cycles 100-250, none over 250-400; Python heap +0.03 KiB per cycle;
#: FlexibleMechanism, which builds its scene once per process (mechanism_fmu.scene_interface): 0.0 KiB per cycle
#: over 250-350), while the leak of the stock wrapper is linear, 35-44 KiB per cycle
CYCLES, WARMUP = (300, 100), (250, 250)


@pytest.mark.parametrize("which", [0, 1], ids=["HydraulicCylinder", "FlexibleMechanism"])
def test_instantiate_free_cycles_do_not_leak(fmus, which):
    """Instantiate/free cycles on one loaded library grow the resident set by < 5 KiB per cycle (after warm-up)."""
    r = in_child(f"""
        import gc, os
        def rss():
            gc.collect()
            with open('/proc/self/statm') as f:
                return int(f.read().split()[1]) * os.sysconf('SC_PAGE_SIZE')
        fmu, md = open_fmu({fmus[which]!r})
        fmu.fmi2FreeInstance(fmu.component)
        for k in range({WARMUP[which]} + {CYCLES[which]}):
            if k == {WARMUP[which]}:
                start = rss()
            fmu.instantiate(callbacks=CALLBACKS, loggingOn=False)
            fmu.fmi2FreeInstance(fmu.component)
        print(json.dumps((rss() - start) / {CYCLES[which]}))""", timeout=1200)
    print(f"{r / 1024:.2f} KiB per cycle")
    assert r < 5 * 1024, f"{r / 1024:.1f} KiB per cycle"


def test_missing_runtime_package_is_named_when_the_fmu_is_loaded(fmus, tmp_path):
    r = in_child(f"""
        import json as j, pathlib
        unzipped, md = extract({fmus[0]!r}), read_model_description({fmus[0]!r})
        req = pathlib.Path(unzipped, 'resources', 'requirements.json')
        req.write_text(j.dumps(dict(j.loads(req.read_text()), packages={{'no_such_package': '1.0'}})))
        fmu = FMU2Slave(guid=md.guid, unzipDirectory=unzipped, modelIdentifier='HydraulicCylinder', instanceName='x')
        try:
            fmu.instantiate(callbacks=CALLBACKS, loggingOn=True)
            print(json.dumps('instantiated'))
        except Exception:
            print(json.dumps([m for s, m in LOG]))""")
    assert any("missing runtime requirements: package no_such_package" in m for m in r), r


@pytest.mark.parametrize("which, output", [(0, "force"), (1, "stroke")], ids=["HydraulicCylinder", "FlexibleMechanism"])
def test_c_host_runs_the_fmu_with_an_empty_environment_as_fmpy_does(fmus, which, output, tmp_path, c_host):
    """A C host (tests/c_host/fmi2_host.c, no Python in the process) with only PATH set: no LD_PRELOAD,
    PYTHONHOME or PYTHONPATH; its result equals fmpy's for the same steps."""
    import zipfile
    unzipped = tmp_path / "fmu"
    zipfile.ZipFile(fmus[which]).extractall(unzipped)
    md = read_model_description(fmus[which])
    vr = {v.name: v.valueReference for v in md.modelVariables}[output]
    h = float(md.defaultExperiment.stepSize)
    run = subprocess.run([str(c_host), str(unzipped), md.coSimulation.modelIdentifier, md.guid, str(vr), "2", repr(h)],
                         capture_output=True, text=True, timeout=600, env={"PATH": "/usr/bin:/bin"})
    lines = dict(line.split(" ", 1) for line in run.stdout.splitlines())
    assert run.returncode == 0, run.stdout + run.stderr[-2000:]
    assert [lines[k] for k in ("setup", "enter", "exit", "get", "terminate")] == ["0"] * 5
    fmpy_value = in_child(f"""
        fmu, md = initialised({fmus[which]!r})
        for k in range(2):
            fmu.doStep(k * {h!r}, {h!r})
        print(json.dumps(fmu.getReal(refs(md, {output!r}))[0]))""")
    assert float(lines["value"]) == fmpy_value


@pytest.mark.parametrize("name, value", [("temperature", 1e300), ("tank_pressure", 1e300)])
def test_fluid_state_outside_the_equation_of_state_names_the_parameter_not_the_fluid(fmus, name, value):
    (result,) = run(fmus[0], [dict(name=name, value=value)], timeout=300)
    assert classify(result) == "refused"
    assert any(m.startswith(f"invalid parameter {name}: ") for s, m in result["log"]), result["log"]


def test_libcosim_aborts_its_process_after_the_fmus_named_error_at_initialisation(fmus):
    """libcosim 0.0.6 throws cosim::error in its worker thread for the FMU's Error at fmi2ExitInitializationMode,
    and nothing catches it: std::terminate ends the process (SIGABRT).  The FMU's part is a named Error."""
    import libcosimpy  # noqa: F401  (a test requirement, pyproject [test]: missing is a failure, not a skip)
    code = textwrap.dedent(f"""
        from fmpy import read_model_description
        from libcosimpy.CosimExecution import CosimExecution
        from libcosimpy.CosimLogging import CosimLogLevel, log_output_level
        from libcosimpy.CosimSlave import CosimLocalSlave
        md = read_model_description({fmus[0]!r})
        log_output_level(CosimLogLevel.DEBUG)          # libcosim turns on the FMU's logging at this level
        ex = CosimExecution.from_step_size(step_size=5000000)
        index = ex.add_local_slave(CosimLocalSlave(fmu_path={fmus[0]!r}, instance_name='bad'))
        ex.real_initial_value(index, {{v.name: v.valueReference for v in md.modelVariables}}['bore'], 0.0)
        print('simulate_until returned', ex.simulate_until(target_time=10000000))""")
    env = {k: v for k, v in os.environ.items() if k != "PYTHONPATH"}
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=600, cwd="/", env=env)
    assert out.returncode == -6 and "simulate_until returned" not in out.stdout, (out.returncode, out.stdout)
    aborted = out.stderr.partition("terminate called after throwing an instance of 'cosim::error'")
    assert aborted[1], out.stderr[-2000:]
    assert "invalid parameter bore: must be > 0, got 0.0" in aborted[2], out.stderr[-2000:]   # libcosim's what()


def test_c_host_exit_does_not_finalise_the_interpreter_the_wrapper_started(fmus, tmp_path, c_host):
    """Py_Finalize at process exit runs after the C++ static destructors of CoolProp and numpy and corrupted the
    heap (SIGABRT after fmi2FreeInstance in fmusim): the wrapper leaves its interpreter to the OS.  Probe: a
    sitecustomize on PYTHONPATH that marks its import and registers an atexit hook (run by Py_Finalize only)."""
    import zipfile
    (tmp_path / "probe").mkdir()
    (tmp_path / "probe" / "sitecustomize.py").write_text(textwrap.dedent(f"""
        import atexit, pathlib
        pathlib.Path({str(tmp_path / 'imported')!r}).touch()
        atexit.register(pathlib.Path({str(tmp_path / 'finalised')!r}).touch)"""))
    unzipped = tmp_path / "fmu"
    zipfile.ZipFile(fmus[0]).extractall(unzipped)
    md = read_model_description(fmus[0])
    force = {v.name: v.valueReference for v in md.modelVariables}["force"]
    run = subprocess.run([str(c_host), str(unzipped), "HydraulicCylinder", md.guid, str(force), "1", "0.005"],
                         capture_output=True, text=True, timeout=600,
                         env={"PATH": "/usr/bin:/bin", "PYTHONPATH": str(tmp_path / "probe")})
    assert run.returncode == 0 and "terminate 0" in run.stdout, run.stdout + run.stderr[-2000:]
    assert (tmp_path / "imported").exists() and not (tmp_path / "finalised").exists()


def wrapper_errors(valgrind_log: str) -> list[str]:
    """valgrind error records with a frame in the FMU's binary (binaries/linux64/...so)."""
    records = re.split(r"\n==\d+== \n", valgrind_log)
    return [r for r in records if re.search(r"(Invalid|uninitialised|Mismatched|free\(\))", r)
            and "binaries/linux64/" in r]


#: the slave module of the probe FMU for memcheck: build.py's wrapper and packaging, a slave without imports
#: beyond pythonfmu (the real slaves' imports of numpy and CoolProp take minutes under valgrind)
PROBE_SLAVE = """
from pythonfmu import Fmi2Slave


class HydraulicCylinder(Fmi2Slave):
    def do_step(self, current_time, step_size):
        return step_size == 0.5
"""


def test_the_wrapper_makes_no_invalid_memory_access_up_to_process_exit(fmus, tmp_path):
    """memcheck over a whole fmpy host: instantiate, a good and a discarded step, free, the same again and the
    process exit, where the library destructor runs (pythonfmu 0.7 released its PyState there a second time:
    "corrupted double-linked list" in 1 of about 30 fresh-clone CI runs).  The FMU is HydraulicCylinder.fmu as built, with
    its slave module replaced by PROBE_SLAVE: the wrapper binary is the same in both FMUs.  valgrind runs
    sys.executable as it is named, not its target: a venv's interpreter finds the venv's site-packages by
    that path (pyvenv.cfg beside it), the base interpreter it links to would not import fmpy (issue 29)."""
    import shutil
    import zipfile
    valgrind = shutil.which("valgrind")
    assert valgrind, "valgrind is on every machine kind of this project's CI"
    probe = tmp_path / "probe.fmu"
    with zipfile.ZipFile(fmus[0]) as src, zipfile.ZipFile(probe, "w") as dst:
        module = src.read("resources/slavemodule.txt").decode().strip()
        for item in src.infolist():
            data = PROBE_SLAVE.encode() if item.filename == f"resources/{module}.py" else src.read(item)
            dst.writestr(item, data)
    script = tmp_path / "host.py"
    script.write_text(PRELUDE + textwrap.dedent(f"""
        assert sys.prefix == {sys.prefix!r}, f'the child runs in {{sys.prefix}}, not in this environment'
        steps = []
        for k in range(2):
            fmu, md = initialised({str(probe)!r}, f'probe{{k}}')
            steps += [status(fmu.doStep, 0.0, 0.5), status(fmu.doStep, 0.5, 0.25)]
            fmu.terminate()
            fmu.freeInstance()
        print(json.dumps(steps))"""))
    log = tmp_path / "memcheck.log"
    env = {k: v for k, v in os.environ.items() if k != "PYTHONPATH"} | {"PYTHONMALLOC": "malloc"}
    run = subprocess.run([valgrind, "--undef-value-errors=no", f"--log-file={log}", "--num-callers=20",
                          sys.executable, str(script)],
                         capture_output=True, text=True, timeout=1200, cwd="/", env=env)
    assert run.returncode == 0 and json.loads(run.stdout.strip().splitlines()[-1]) == [0, 2, 0, 2], run.stderr[-3000:]
    errors = wrapper_errors(log.read_text())
    assert not errors, "\n\n".join(errors)


def test_set_real_checks_a_batch_at_once_and_refuses_as_the_value_by_value_path(tmp_path):
    """CheckedSlave.set_real checks a whole fmi2SetReal at once; any refusal takes the value-by-value path: the
    values before the bad one are set, the error names the variable and the value, nothing after it is set.
    (The slave class in this process, no FMU host: its calls are the ones the wrapper makes.)"""
    from fmu_common.fmu_boundary import FmiCallError
    from hydraulics.hydraulic_cylinder_fmu import HydraulicCylinderSlave
    fmu = HydraulicCylinderSlave(instance_name="probe", resources=str(tmp_path))
    vr = {v.name: r for r, v in fmu.vars.items()}
    batch = [vr["stroke"], vr["velocity"], vr["stroke_tangent[3]"]]
    fmu.set_real(batch, [0.1, 0.2, 0.3])
    assert fmu.get_real(batch) == [0.1, 0.2, 0.3]
    with pytest.raises(FmiCallError, match=r"^velocity: must be a finite number, got nan$"):
        fmu.set_real(batch, [1.0, float("nan"), 2.0])
    assert fmu.get_real(batch) == [1.0, 0.2, 0.3]
    refused = {(vr["valve_command"], 2.0): r"^valve_command: must be in \[-1, 1\], got 2.0$",
               (vr["force"], 1.0): r"^force \(causality output\) cannot be set; only parameters and inputs can$",
               (vr["fluid"], 1.0): r"^fluid \(value reference \d+\) is not of type Real$",
               (len(fmu.vars), 1.0): rf"^unknown value reference {len(fmu.vars)} \(this FMU has 0 \.\. ",
               (-1, 1.0): r"^unknown value reference -1 "}
    for (ref, value), message in refused.items():
        with pytest.raises(FmiCallError, match=message):
            fmu.set_real([vr["stroke"], ref], [0.5, value])
        assert fmu.get_real([vr["stroke"]]) == [0.5]
        fmu.set_real([vr["stroke"]], [0.1])
    for ref, message in ((vr["fluid"], r"is not of type Real"), (-1, r"unknown value reference -1")):
        with pytest.raises(FmiCallError, match=message):
            fmu.get_real([vr["stroke"], ref])
    fmu.set_real([vr["bore"]], [0.05])                   # a fixed parameter, before initialisation
    fmu.setup_experiment(0.0)
    fmu.enter_initialization_mode()
    fmu.exit_initialization_mode()
    with pytest.raises(FmiCallError, match=r"^bore is a fixed parameter: it can only be set before "):
        fmu.set_real([vr["bore"]], [0.05])
    fmu.discarded = (0.0, 1e-3)                          # a discarded step stays refused until an input changes
    fmu.set_real(batch, fmu.get_real(batch))
    assert fmu.discarded == (0.0, 1e-3)
    fmu.set_real(batch, [0.1, 0.2, 0.4])
    assert fmu.discarded is None
