"""Both FMUs in every FMI host we have: fmpy, libcosimpy, ecospy, our C host and fmusim.

    python benchmarks/host_matrix.py [--fmusim PATH] [--cross-check DIR] [--steps N] [--fmu FILE ...]

Each run is a host process of its own (a crash or an abort is its exit code, not a lost run).
Sequences per FMU:

* ``stand-alone``    setup, initialisation, N steps of the default experiment's step, the main
                     output (force, stroke), terminate, free;
* ``cross-check``    the FMU of a cross-check folder (``python -m driver cosim --cross-check DIR``)
                     driven by its ``<Model>_in.csv``, compared with ``<Model>_ref.csv`` (the hosts
                     that read an input file: fmpy, our C host, fmusim);
* ``bad parameter``  a bad parameter (``BAD_PARAMETER``) must give Error at
                     fmi2ExitInitializationMode with a log line naming it; the instance is freed and
                     a good instance runs in the same process where the host allows it;
* ``discard``        a step that must be discarded (``DISCARD``: the hydraulics' inputs empty a
                     chamber, the mechanism's step is more than 1000 solver steps): Discard with a log
                     line, and a host that stops must say so (fmusim: exit code not 0).

Prints one line per FMU, sequence and host: the host's exit code and what it reported.  A host
that is not installed, and fmusim without ``--fmusim``, is skipped.  fmusim (Reference-FMUs) is
not built by this project: pass the path of a binary you have.
"""
from __future__ import annotations

import argparse
import csv
import json
import math
import os
import shutil
import subprocess
import sys
import tempfile
import textwrap
import zipfile
from pathlib import Path

from fmpy import read_model_description

ROOT = Path(__file__).resolve().parents[1]
#: main output, bad parameter (name, value, what the Error line must contain), per model
MAIN_OUTPUT = {"HydraulicCylinder": "force", "FlexibleMechanism": "stroke"}
BAD_PARAMETER = {"HydraulicCylinder": ("bore", 0.0), "FlexibleMechanism": ("stress_limit", -1.0)}
#: (inputs set in initialisation mode, step size or None for the default step) that must be discarded
DISCARD = {"HydraulicCylinder": ({"stroke": 0.45, "velocity": 100.0}, None), "FlexibleMechanism": ({}, 1e3)}
#: environment of the C hosts: nothing but PATH (no LD_PRELOAD, PYTHONHOME, PYTHONPATH)
C_ENV = {"PATH": "/usr/bin:/bin"}
TIMEOUT = 1800

#: fmpy in the child: ARGS (JSON) = fmu, sequence, output, bad, discard, steps
FMPY = textwrap.dedent("""
    import json, math, sys
    from ctypes import CDLL
    from ctypes.util import find_library
    from fmpy import extract, read_model_description
    from fmpy.fmi1 import FMICallException
    from fmpy.fmi2 import (FMU2Slave, fmi2CallbackAllocateMemoryTYPE, fmi2CallbackFreeMemoryTYPE,
                           fmi2CallbackFunctions, fmi2CallbackLoggerTYPE)
    a = json.loads(sys.argv[1])
    md = read_model_description(a['fmu'])
    unzipped = extract(a['fmu'])
    vr = {v.name: v.valueReference for v in md.modelVariables}
    h = float(md.defaultExperiment.stepSize)
    log = []
    callbacks = fmi2CallbackFunctions()
    callbacks.logger = fmi2CallbackLoggerTYPE(lambda e, n, s, c, m: log.append((s, m.decode(errors='replace'))))
    libc = CDLL(find_library('c'))
    callbacks.allocateMemory = fmi2CallbackAllocateMemoryTYPE(libc.calloc)
    callbacks.freeMemory = fmi2CallbackFreeMemoryTYPE(libc.free)

    def status(f, *args):
        try:
            f(*args)
            return 0
        except FMICallException as exc:
            return exc.status

    def instance(name, sets=()):
        fmu = FMU2Slave(guid=md.guid, unzipDirectory=unzipped, modelIdentifier=md.coSimulation.modelIdentifier,
                        instanceName=name)
        fmu.instantiate(callbacks=callbacks, loggingOn=True)
        fmu.setupExperiment(startTime=0.0)
        fmu.enterInitializationMode()
        for n, v in sets:
            fmu.setReal([vr[n]], [v])
        return fmu, status(fmu.exitInitializationMode)

    def run_good(name):
        fmu, s = instance(name)
        for k in range(a['steps']):
            fmu.doStep(k * h, h)
        value = fmu.getReal([vr[a['output']]])[0]
        fmu.terminate()
        fmu.freeInstance()
        return value

    r = {}
    if a['sequence'] == 'stand-alone':
        r['value'] = run_good('good')
    elif a['sequence'] == 'bad parameter':
        fmu, r['exit'] = instance('bad', [a['bad']])
        fmu.freeInstance()
        r['then good'] = run_good('good')
    elif a['sequence'] == 'discard':
        inputs, step = a['discard']
        fmu, r['exit'] = instance('discard', inputs.items())
        r['doStep'] = status(fmu.doStep, 0.0, step or h)
        r['retry smaller step'] = status(fmu.doStep, 0.0, h / 4) if step else None
        fmu.freeInstance()
    elif a['sequence'] == 'cross-check':
        from fmpy import simulate_fmu
        from fmpy.util import read_csv
        res = simulate_fmu(a['fmu'], stop_time=a['stop'], step_size=a['step'], output_interval=a['step'],
                           input=read_csv(a['input']), output=a['columns'])
        r['rows'] = [[float(x) for x in row] for row in res]
    r['log'] = [m for s, m in log if s >= 2][:3]
    print('RESULT', json.dumps(r))
""")

#: libcosimpy and ecospy in the child, same ARGS
LIBCOSIM = textwrap.dedent("""
    import json, sys
    from fmpy import read_model_description
    from libcosimpy.CosimExecution import CosimExecution
    from libcosimpy.CosimObserver import CosimObserver
    from libcosimpy.CosimSlave import CosimLocalSlave
    a = json.loads(sys.argv[1])
    md = read_model_description(a['fmu'])
    vr = {v.name: v.valueReference for v in md.modelVariables}
    h = float(md.defaultExperiment.stepSize)

    def run(name, sets, step, steps):
        ex = CosimExecution.from_step_size(step_size=int(round(step * 1e9)))
        index = ex.add_local_slave(CosimLocalSlave(fmu_path=a['fmu'], instance_name=name))
        observer = CosimObserver.create_last_value()
        ex.add_observer(observer=observer)
        for n, v in sets:
            ex.real_initial_value(index, vr[n], v)
        ran = bool(ex.simulate_until(target_time=int(round(steps * step * 1e9))))
        value = observer.last_real_values(index, [vr[a['output']]])[0]
        del ex
        return ran, value

    r = {}
    if a['sequence'] == 'stand-alone':
        r['ran'], r['value'] = run('good', [], h, a['steps'])
    elif a['sequence'] == 'bad parameter':
        print('BAD PARAMETER SET', flush=True)
        r['ran'], _ = run('bad', [a['bad']], h, a['steps'])
        r['then good'] = run('good', [], h, a['steps'])[1]
    elif a['sequence'] == 'discard':
        inputs, step = a['discard']
        r['ran'], _ = run('discard', inputs.items(), step or h, 2)
        r['then good'] = run('good', [], h, a['steps'])[1]
    print('RESULT', json.dumps(r))
""")

ECOS = textwrap.dedent("""
    import json, sys
    from ecospy import EcosSimulation, EcosSimulationStructure
    a = json.loads(sys.argv[1])

    def run(name, sets, step, steps):
        structure = EcosSimulationStructure()
        structure.add_model(name, a['fmu'])
        if sets:
            structure.add_parameter_set('sequence', {f'{name}::{n}': float(v) for n, v in sets})
        sim = EcosSimulation(structure=structure, step_size=step)
        ok = bool(sim.init(parameter_set='sequence' if sets else None))
        if ok:
            sim.step(steps)
        value = sim.get_real(f'{name}::' + a['output'])
        t = sim.get_time()
        sim.terminate()
        sim.free()
        return ok, t, value

    r = {}
    if a['sequence'] == 'stand-alone':
        r['init'], r['time'], r['value'] = run('good', [], a['h'], a['steps'])
    elif a['sequence'] == 'bad parameter':
        r['init'], r['time'], _ = run('bad', [a['bad']], a['h'], a['steps'])
        r['then good'] = run('good', [], a['h'], a['steps'])[2]
    elif a['sequence'] == 'discard':
        inputs, step = a['discard']
        r['init'], r['time'], _ = run('discard', inputs.items(), step or a['h'], 2)
        r['then good'] = run('good', [], a['h'], a['steps'])[2]
    print('RESULT', json.dumps(r))
""")


def _python(code, args):
    env = {k: v for k, v in os.environ.items() if k != "PYTHONPATH"}
    return subprocess.run([sys.executable, "-c", code, json.dumps(args)], capture_output=True, text=True,
                          timeout=TIMEOUT, cwd="/", env=env)


def _result(proc):
    lines = [line for line in proc.stdout.splitlines() if line.startswith("RESULT ")]
    return json.loads(lines[-1][len("RESULT "):]) if lines else None


def _named(log_text, name, value):
    return any(name in line and (repr(value) in line or f"{value:g}" in line) for line in log_text.splitlines())


def _stderr_tail(proc, n=1):
    lines = [line for line in proc.stderr.splitlines() if line.strip()]
    return " | ".join(lines[-n:])[:200]


def run_fmpy(case):
    proc = _python(FMPY, case)
    r = _result(proc)
    if r is None:
        return proc.returncode, f"no result: {_stderr_tail(proc)}"
    log = "\n".join(r.get("log", []))
    if case["sequence"] == "stand-alone":
        return proc.returncode, f"OK, {case['output']} = {r['value']:.10g}"
    if case["sequence"] == "bad parameter":
        name, value = case["bad"]
        return proc.returncode, (f"exitInitializationMode {r['exit']}, log names {name}: {_named(log, name, value)}; "
                                 f"freed; a good instance then: {case['output']} = {r['then good']:.10g}")
    if case["sequence"] == "discard":
        retry = "" if r["retry smaller step"] is None else f", retry with h/4: {r['retry smaller step']}"
        return proc.returncode, f"doStep {r['doStep']} ({r['log'][0][:70]}...){retry}"
    return proc.returncode, r


def run_libcosim(case):
    proc = _python(LIBCOSIM, case)
    r = _result(proc)
    if r is None:
        named = _named(proc.stdout + proc.stderr, *case["bad"]) if case["sequence"] == "bad parameter" else None
        return proc.returncode, (f"process ended by libcosim (exit {proc.returncode}); FMU's Error line naming "
                                 f"{case['bad'][0]} on the output: {named}; {_stderr_tail(proc)}"
                                 if named is not None else f"no result: {_stderr_tail(proc)}")
    if case["sequence"] == "stand-alone":
        return proc.returncode, f"simulate_until {r['ran']}, {case['output']} = {r['value']:.10g}"
    return proc.returncode, f"simulate_until {r['ran']}; then a good execution: {case['output']} = {r['then good']:.10g}"


def run_ecos(case):
    proc = _python(ECOS, case)
    r = _result(proc)
    if r is None:
        return proc.returncode, f"no result: {_stderr_tail(proc)}"
    if case["sequence"] == "stand-alone":
        return proc.returncode, f"init {r['init']}, t = {r['time']:g} s, {case['output']} = {r['value']:.10g}"
    return proc.returncode, (f"init {r['init']}, t = {r['time']:g} s; then a good simulation: "
                             f"{case['output']} = {r['then good']:.10g}")


def run_c_host(case, host, unzipped, md, workdir):
    """tests/c_host/fmi2_host.c on the unzipped FMU; with settings it frees the instance and runs a second one;
    for the cross-check it is driven by the `_in.csv` file."""
    model = md.coSimulation.modelIdentifier
    vr = {v.name: v.valueReference for v in md.modelVariables}
    if case["sequence"] == "cross-check":
        with open(case["input"]) as f:
            inputs = next(csv.reader(f))[1:]
        steps = round(case["stop"] / case["step"])
        proc = subprocess.run([str(host), str(unzipped), model, md.guid, ",".join(str(vr[c]) for c in case["columns"]),
                               str(steps), repr(case["step"]), "--input", case["input"],
                               ",".join(str(vr[c]) for c in inputs)],
                              capture_output=True, text=True, timeout=TIMEOUT, env=C_ENV)
        if proc.returncode != 0:
            return proc.returncode, f"failed: {proc.stdout.strip().splitlines()[-1:]}"
        out = workdir / f"{model}_c_host.csv"
        with out.open("w", newline="") as f:
            w = csv.writer(f)
            w.writerow(["time", *case["columns"]])
            w.writerows(line.split()[1:] for line in proc.stdout.splitlines() if line.startswith("row "))
        return proc.returncode, f"max deviation from _ref.csv: {_deviation(out, case['ref'], case['columns'])}"
    steps, step, sets = case["steps"], case["h"], []
    if case["sequence"] == "bad parameter":
        sets = [case["bad"]]
    elif case["sequence"] == "discard":
        inputs, bad_step = case["discard"]
        steps, step = 1, bad_step or case["h"]
        sets = list(inputs.items()) or [(UNCHANGED_INPUT[model], 0.0)]
    proc = subprocess.run([str(host), str(unzipped), model, md.guid, str(vr[case["output"]]), str(steps), repr(step),
                           *(f"{vr[n]}={v!r}" for n, v in sets)],
                          capture_output=True, text=True, timeout=TIMEOUT, env=C_ENV)
    lines = {}
    for line in proc.stdout.splitlines():
        key, _, value = line.rpartition(" ")
        lines[key] = value
    value = float(lines.get("value", "nan"))
    if case["sequence"] == "stand-alone":
        calls = [v for k, v in lines.items() if k not in ("value", "freed")]
        return proc.returncode, f"every call 0: {set(calls) == {'0'}}, {case['output']} = {value:.10g}"
    said = f"exit {lines.get('exit')}" + (f", doStep {lines['step']}" if "step" in lines else "")
    if case["sequence"] == "bad parameter":
        said += f", log names {case['bad'][0]}: {_named(proc.stderr, *case['bad'])}"
    second = (f"{case['output']} = {float(lines['second value']):.10g}" if "second value" in lines else
              f"the same step: doStep {lines.get('second step')}")
    return proc.returncode, f"{said}; freed; second instance (no settings): {second}"


#: an input the C host sets to its start value, so that the discard runs the free-then-second-instance sequence
UNCHANGED_INPUT = {"HydraulicCylinder": "valve_command", "FlexibleMechanism": "actuator_force"}


def run_fmusim(case, fmusim, md, workdir):
    h = float(md.defaultExperiment.stepSize)
    args = [str(fmusim), "--logging-on", "--interface-type", "cs"]
    out = workdir / f"{md.coSimulation.modelIdentifier}_{case['sequence'].replace(' ', '_')}.csv"
    if case["sequence"] == "cross-check":
        args += ["--input-file", case["input"], "--stop-time", repr(case["stop"]), "--output-interval",
                 repr(case["step"])] + [x for c in case["columns"] for x in ("--output-variable", c)]
    else:
        steps, step = case["steps"], h
        sets = []
        if case["sequence"] == "bad parameter":
            sets = [case["bad"]]
        elif case["sequence"] == "discard":
            inputs, bad_step = case["discard"]
            sets, steps, step = list(inputs.items()), 1, bad_step or h
        args += ["--stop-time", repr(steps * step), "--output-interval", repr(step)]
        args += [x for n, v in sets for x in ("--start-value", n, repr(v))]
    proc = subprocess.run(args + ["--output-file", str(out), case["fmu"]], capture_output=True, text=True,
                          timeout=TIMEOUT, env=C_ENV)
    text = proc.stdout + proc.stderr
    if case["sequence"] == "cross-check":
        if proc.returncode != 0:
            return proc.returncode, f"failed: {text.strip().splitlines()[-1:]}"
        return proc.returncode, f"max deviation from _ref.csv: {_deviation(out, case['ref'], case['columns'])}"
    if case["sequence"] == "stand-alone":
        rows = list(csv.DictReader(out.open())) if out.is_file() else []
        value = float(rows[-1][case["output"]]) if rows else math.nan
        return proc.returncode, f"t = {float(rows[-1]['time']) if rows else math.nan:g} s, {case['output']} = {value:.10g}"
    if case["sequence"] == "bad parameter":
        return proc.returncode, f"log names {case['bad'][0]}: {_named(text, *case['bad'])}; " + _last_lines(text)
    return proc.returncode, _last_lines(text)


def _last_lines(text, n=2):
    lines = [line for line in text.strip().splitlines() if line.startswith("[")]
    return " | ".join(line[:90] for line in lines[-n:])


def _deviation(result_csv, ref_csv, columns):
    """max over columns of max|x - x_ref| / max|x_ref| (rows matched by time)."""
    def read(path):
        rows = list(csv.DictReader(Path(path).open()))
        return {round(float(r["time"]), 9): r for r in rows}
    got, ref = read(result_csv), read(ref_csv)
    worst = {}
    for c in columns:
        scale = max(abs(float(r[c])) for r in ref.values()) or 1.0
        worst[c] = max(abs(float(got[t][c]) - float(ref[t][c])) / scale for t in ref if t in got)
    return ", ".join(f"{c} {v:.1e}" for c, v in worst.items())


def cross_check_case(folder, model):
    """fmu, input, ref, stop, step, output columns of a cross-check model folder."""
    opt = dict(line.split(", ") for line in (folder / f"{model}_ref.opt").read_text().splitlines())
    with (folder / f"{model}_ref.csv").open() as f:
        columns = next(csv.reader(f))[1:]
    return dict(fmu=str(folder / f"{model}.fmu"), input=str(folder / f"{model}_in.csv"),
                ref=str(folder / f"{model}_ref.csv"), stop=float(opt["StopTime"]), step=float(opt["StepSize"]),
                columns=columns)


def main(argv=None):
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--fmu", nargs="*", type=Path,
                        default=[ROOT / "build" / "HydraulicCylinder.fmu", ROOT / "build" / "FlexibleMechanism.fmu"])
    parser.add_argument("--fmusim", type=Path, help="an fmusim binary (Reference-FMUs); skipped without it")
    parser.add_argument("--cross-check", type=Path, help="a folder written by python -m driver cosim --cross-check")
    parser.add_argument("--steps", type=int, default=3, help="steps of the stand-alone runs (default 3)")
    parser.add_argument("--hosts", nargs="*", default=["fmpy", "libcosimpy", "ecospy", "c_host", "fmusim"])
    args = parser.parse_args(argv)
    hosts = [h for h in args.hosts if h != "fmusim" or (args.fmusim and args.fmusim.is_file())]
    for module, name in (("libcosimpy", "libcosimpy"), ("ecospy", "ecospy")):
        if name in hosts and subprocess.run([sys.executable, "-c", f"import {module}"]).returncode != 0:
            hosts.remove(name)
    if "c_host" in hosts and shutil.which("gcc") is None:
        hosts.remove("c_host")
    print(f"hosts: {', '.join(hosts)}" + ("" if "fmusim" in hosts else " (fmusim skipped: no --fmusim binary)"))
    print("| FMU | sequence | host | exit code | reported |\n|---|---|---|---|---|")
    with tempfile.TemporaryDirectory() as tmp:
        tmp = Path(tmp)
        c_host = tmp / "fmi2_host"
        if "c_host" in hosts:
            subprocess.run(["gcc", "-O1", "-o", str(c_host), str(ROOT / "tests" / "c_host" / "fmi2_host.c")],
                           check=True)
        for fmu in args.fmu:
            md = read_model_description(fmu)
            model = md.coSimulation.modelIdentifier
            unzipped = tmp / model
            zipfile.ZipFile(fmu).extractall(unzipped)
            base = dict(fmu=str(fmu), output=MAIN_OUTPUT[model], bad=BAD_PARAMETER[model], discard=DISCARD[model],
                        steps=args.steps, h=float(md.defaultExperiment.stepSize))
            for sequence in ("stand-alone", "bad parameter", "discard", "cross-check"):
                case = dict(base, sequence=sequence)
                if sequence == "cross-check":
                    folder = args.cross_check and next(args.cross_check.glob(f"fmus/2.0/cs/linux64/*/*/{model}"), None)
                    if folder is None:
                        continue
                    case |= cross_check_case(folder, model)
                for host in hosts:
                    if sequence == "cross-check" and host not in ("fmpy", "c_host", "fmusim"):
                        continue
                    if host == "fmpy":
                        code, said = run_fmpy(case)
                        if sequence == "cross-check":
                            out = tmp / f"{model}_fmpy.csv"
                            with out.open("w", newline="") as f:
                                w = csv.writer(f)
                                w.writerow(["time", *case["columns"]])
                                w.writerows(said["rows"])
                            said = f"max deviation from _ref.csv: {_deviation(out, case['ref'], case['columns'])}"
                    elif host == "libcosimpy":
                        code, said = run_libcosim(case)
                    elif host == "ecospy":
                        code, said = run_ecos(case)
                    elif host == "c_host":
                        code, said = run_c_host(case, c_host, unzipped, md, tmp)
                    else:
                        code, said = run_fmusim(case, args.fmusim, md, tmp)
                    print(f"| {model} | {sequence} | {host} | {code} | {said} |", flush=True)
    return 0


if __name__ == "__main__":
    sys.exit(main())
