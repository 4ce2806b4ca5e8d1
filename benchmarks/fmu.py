"""The FMUs and the co-simulation: adapter overhead, bad-input sweep, FMI hosts, the hydraulic cylinder's
cost and work-precision, the co-simulation's work-precision.

    python benchmarks/fmu.py overhead --before DIR|REV [--after DIR|REV] [--label TEXT] [--end-time T]
        [--repeats 3] [--scene FILE]
    python benchmarks/fmu.py bad-input [--fmu FILE ...] [--before DIR] [--fresh] [--quick] [--only REGEX]
    python benchmarks/fmu.py hosts [--fmusim PATH] [--cross-check DIR] [--steps N] [--fmu FILE ...]
    python benchmarks/fmu.py hydraulics-cost [--quick] [--repeats 3] [--refs REV ...] [--scenes-at REV]
    python benchmarks/fmu.py hydraulics-work-precision [--quick] [--repeats 3]
    python benchmarks/fmu.py cosim-work-precision [--end-time 0.192]
    python benchmarks/fmu.py split [--scene tyrolean_weir] [--directions 0 8] [--hydraulic-substeps S ...]
        [--end-time T]
    python benchmarks/fmu.py substep-gradients [--hydraulic-substeps 4 1] [--columns 0 1] [--end-time 0.4]

`bad-input` and `hosts` take the FMUs of `python build.py` (build/HydraulicCylinder.fmu,
build/FlexibleMechanism.fmu) unless --fmu names others.  Each subcommand prints its tables and writes
them to benchmarks/results/ (`python benchmarks/fmu.py COMMAND --help` names the files).
"""
import argparse
import csv
import json
import math
import os
import pickle
import re
import select
import shutil
import statistics
import subprocess
import sys
import tempfile
import textwrap
import time
import zipfile
from collections import Counter
from pathlib import Path

import numpy as np
from fmpy import read_model_description

sys.path.insert(0, str(Path(__file__).resolve().parent))          # harness, also when imported as benchmarks.fmu
import harness as H  # noqa: E402

#: the FMUs `python build.py` writes (the default scene's mechanism and the hydraulic cylinder)
BUILT_FMUS = [H.ROOT / 'build' / 'HydraulicCylinder.fmu', H.ROOT / 'build' / 'FlexibleMechanism.fmu']


def fmu_files(files):
    """The FMU files given, as absolute paths (some hosts run in another folder); SystemExit naming the build
    command if one is missing."""
    missing = [str(f) for f in files if not Path(f).is_file()]
    if missing:
        raise SystemExit(f"no FMU at {', '.join(missing)}: build them first (python build.py --dest build) or "
                         f"name others with --fmu")
    return [Path(f).resolve() for f in files]


# -------------------------------------------------------------------------------------- bad-input sweep
BAD = {"Real": [math.nan, math.inf, -math.inf, 0.0, -1.0, 1e300, -1e300],
       "Integer": [0, -1, 2147483647, -2147483647],
       "String": ["", "no_such_thing"],
       "Boolean": [False, True]}
QUICK_BAD = {"Real": [math.nan, 1e300], "Integer": [2147483647], "String": ["no_such_thing"], "Boolean": [False]}
CLASSES = ("accepted", "refused", "unnamed", "NaN with OK", "Fatal", "crash", "hang")

#: imported by the child before it forks a process per case (``--fresh``), so that each case starts warm: the
#: libraries the two FMUs import (the FMU's own modules, its wrapper and its instance are loaded in the case's process)
PRELOAD = ("numpy", "scipy.linalg", "scipy.sparse.linalg", "scipy.special", "CoolProp.CoolProp")

#: run by each child: cases as JSON lines on stdin, one JSON result line per case on stdout; with argv[2] = TIMEOUT
#: each case runs in a process forked for it, and the child reports its crash (a signal) or hang (killed after
#: TIMEOUT s) as the outcome of the case
SWEEP_CHILD = textwrap.dedent(r"""
    import importlib, json, math, os, shutil, signal, sys, time
    from ctypes import CDLL
    from ctypes.util import find_library
    from fmpy import extract, read_model_description
    from fmpy.fmi1 import FMICallException
    from fmpy.fmi2 import (FMU2Slave, fmi2CallbackAllocateMemoryTYPE, fmi2CallbackFreeMemoryTYPE,
                           fmi2CallbackFunctions, fmi2CallbackLoggerTYPE)

    fmu = sys.argv[1]
    fork_timeout = float(sys.argv[2]) if len(sys.argv) > 2 else None
    md = read_model_description(fmu)
    unzipped = extract(fmu)
    by_name = {v.name: v for v in md.modelVariables}
    outputs = [v.valueReference for v in md.modelVariables if v.causality == 'output' and v.type == 'Real']
    step = float(md.defaultExperiment.stepSize) if md.defaultExperiment and md.defaultExperiment.stepSize else 1e-3
    log = []
    libc = CDLL(find_library('c'))
    callbacks = fmi2CallbackFunctions()
    callbacks.logger = fmi2CallbackLoggerTYPE(
        lambda env, name, status, category, message: log.append((status, message.decode(errors='replace'))))
    callbacks.allocateMemory = fmi2CallbackAllocateMemoryTYPE(libc.calloc)
    callbacks.freeMemory = fmi2CallbackFreeMemoryTYPE(libc.free)

    def run_case(case):
        log.clear()
        calls = {}
        slave = FMU2Slave(guid=md.guid, unzipDirectory=unzipped, modelIdentifier=md.coSimulation.modelIdentifier,
                          instanceName='sweep')
        def call(name, f, *args):
            try:
                r = f(*args)
                calls[name] = 0
                return r
            except FMICallException as exc:
                calls[name] = exc.status
                return None
        var = by_name[case['name']]
        setter = {'Real': slave.setReal, 'Integer': slave.setInteger, 'String': slave.setString,
                  'Boolean': slave.setBoolean}[var.type]
        value = case['value']
        slave.instantiate(loggingOn=True, callbacks=callbacks)
        finite = True
        call('setupExperiment', slave.setupExperiment, None, 0.0)
        call('enterInitializationMode', slave.enterInitializationMode)
        if var.causality == 'parameter':
            call('set', setter, [var.valueReference], [value])
        call('exitInitializationMode', slave.exitInitializationMode)
        if calls['exitInitializationMode'] == 0:
            if var.causality == 'input':
                call('set', setter, [var.valueReference], [value])
            t = 0.0
            for k in range(2):
                call(f'doStep{k}', slave.doStep, t, step)
                if calls[f'doStep{k}'] != 0:
                    break
                t += step
                values = call(f'getReal{k}', slave.getReal, outputs)
                finite = finite and (values is None or all(math.isfinite(x) for x in values))
            call('terminate', slave.terminate)
        slave.freeInstance()
        return dict(case, calls=calls, finite=finite, log=log[-20:])

    def run_forked(case):
        pid = os.fork()
        if pid == 0:
            print(json.dumps(run_case(case)), flush=True)
            os._exit(0)
        deadline = time.monotonic() + fork_timeout
        while time.monotonic() < deadline:
            done, status = os.waitpid(pid, os.WNOHANG)
            if done:
                return None if os.WIFEXITED(status) and os.WEXITSTATUS(status) == 0 else dict(case, outcome='crash')
            time.sleep(0.02)
        os.kill(pid, signal.SIGKILL)
        os.waitpid(pid, 0)
        return dict(case, outcome='hang')

    if fork_timeout is not None:
        for module in PRELOAD:
            try:
                importlib.import_module(module)
            except ImportError:
                pass
    print(json.dumps({'ready': True}), flush=True)
    for line in sys.stdin:
        case = json.loads(line)
        if fork_timeout is None:
            print(json.dumps(run_case(case)), flush=True)
        else:
            outcome = run_forked(case)
            if outcome is not None:
                print(json.dumps(outcome), flush=True)
    shutil.rmtree(unzipped, ignore_errors=True)
""").replace("PRELOAD", repr(PRELOAD))


def bad_input_cases(fmu, values=BAD, only=None):
    """One case per settable variable (parameters, inputs; ``only``: those whose name matches that regular
    expression) and bad value of its type."""
    md = read_model_description(fmu)
    return [dict(name=v.name, value=x) for v in md.modelVariables if v.causality in ("parameter", "input")
            and (only is None or re.search(only, v.name)) for x in values[v.type]]


def _formats(value):
    if isinstance(value, str):
        return [repr(value)]
    if isinstance(value, bool):
        return [str(value), str(int(value)), str(value).lower()]
    return list({repr(value), str(value), f"{value:g}", repr(float(value)), f"{float(value):g}"})


def classify(result):
    """Outcome class (CLASSES) of one case result."""
    if result.get("outcome") in ("crash", "hang"):
        return result["outcome"]
    statuses = result["calls"].values()
    if 4 in statuses:
        return "Fatal"
    if not any(s in (2, 3) for s in statuses):
        return "accepted" if result["finite"] else "NaN with OK"
    values = _formats(result["value"])
    named = any(status in (2, 3) and result["name"] in message and any(v in message for v in values)
                for status, message in result["log"])
    return "refused" if named else "unnamed"


def fmu_env():
    return dict(os.environ, PYTHONPATH="")      # the FMU imports its own bundled packages


def run_cases(fmu, todo, fresh=False, timeout=120.0, progress=False):
    """Results of the cases ``todo`` on ``fmu`` (list of dicts; see SWEEP_CHILD), children as in the module doc."""
    results = []
    todo = list(todo)
    fork = [repr(timeout)] if fresh else []
    answer_within = timeout + 60.0 if fresh else timeout      # a forked case is timed by the child itself
    while todo:
        child = subprocess.Popen([sys.executable, "-c", SWEEP_CHILD, str(fmu), *fork], stdin=subprocess.PIPE,
                                 stdout=subprocess.PIPE, stderr=subprocess.DEVNULL, text=True, env=fmu_env())
        ready = child.stdout.readline()
        if not ready:
            raise RuntimeError(f"the sweep child could not load {fmu}")
        for case in list(todo):
            try:
                child.stdin.write(json.dumps(case) + "\n")
                child.stdin.flush()
            except BrokenPipeError:
                pass
            line = ""
            if select.select([child.stdout], [], [], answer_within)[0]:
                line = child.stdout.readline()
            todo.pop(0)
            if line:
                results.append(json.loads(line))
                if progress:
                    print(f"  {case['name']} = {case['value']!r}: {classify(results[-1])}", file=sys.stderr)
                continue
            outcome = "hang" if child.poll() is None and not select.select([child.stdout], [], [], 0)[0] else "crash"
            child.kill()
            child.wait()
            results.append(dict(case, outcome=outcome))
            if progress:
                print(f"  {case['name']} = {case['value']!r}: {outcome}", file=sys.stderr)
            break
        else:
            child.stdin.close()
            child.wait(timeout=timeout)
    return results


def counts_table(title, counts):
    """Counts per class and FMU."""
    names = list(counts)
    rows = [f"{title}", f"{'class':<14}" + "".join(f"{n:>20}" for n in names)]
    for c in CLASSES:
        rows.append(f"{c:<14}" + "".join(f"{counts[n][c]:>20}" for n in names))
    rows.append(f"{'cases':<14}" + "".join(f"{sum(counts[n].values()):>20}" for n in names))
    return "\n".join(rows)


def bad_input_sweep(fmus, values, fresh, timeout, progress=False, only=None):
    counts, worst = {}, {}
    for fmu in fmus:
        t0 = time.perf_counter()
        results = run_cases(fmu, bad_input_cases(fmu, values, only), fresh, timeout, progress)
        classes = [classify(r) for r in results]
        counts[Path(fmu).stem] = Counter(classes)
        worst[Path(fmu).stem] = [(r["name"], r["value"], c) for r, c in zip(results, classes)
                                 if c not in ("accepted", "refused")][:12]
        print(f"{fmu}: {len(results)} cases in {time.perf_counter() - t0:.0f} s", file=sys.stderr)
    return counts, worst


def bad_input_arguments(p):
    p.add_argument("--fmu", nargs="*", type=Path, default=BUILT_FMUS)
    p.add_argument("--before", type=Path, help="folder with an earlier build of the same FMUs (python build.py --dest DIR)")
    p.add_argument("--fresh", action="store_true", help="one process per case")
    p.add_argument("--quick", action="store_true", help="the quick subset of bad values (what tests/test_fmu_boundary.py runs)")
    p.add_argument("--progress", action="store_true", help="one line per case on stderr")
    p.add_argument("--only", help="only the variables whose name matches this regular expression")
    p.add_argument("--timeout", type=float, default=120.0, help="seconds without answer that count as a hang")


def bad_input(a):
    """Bad-input sweep over every parameter and input of an FMU, as an FMI host would try it.

    Each case sets one variable to one bad value (Real: NaN, ±inf, 0, -1, ±1e300; Integer: 0, -1, ±2^31-1;
    String: '', an unknown name; Boolean: false, true) in a new instance: a parameter before
    fmi2ExitInitializationMode, an input after it; then two doSteps of the default experiment's step, all
    outputs read, terminate, free.  Cases run in child processes (fmpy's FMU2Slave), several per process; a
    crash or a hang (no answer within --timeout s) ends that child and is the outcome of its case.
    --fresh runs every case in its own process, forked from a child that has imported the libraries the
    FMUs use.  Outcome classes: accepted (every call OK, outputs finite), refused (Error or Discard with a
    log line naming the variable and the value), unnamed, NaN with OK, Fatal, crash, hang.  Prints one
    table of counts per class and FMU (with --before DIR the same for those FMUs first).
    Writes benchmarks/results/fmu_bad_input_sweep.{txt,json}.
    """
    values = QUICK_BAD if a.quick else BAD
    report = H.Report('fmu_bad_input_sweep')
    for title, fmus in ((f"before ({a.before})", [a.before / f.name for f in a.fmu]) if a.before else (None, None),
                        ("after (this build)", a.fmu)):
        if fmus is None:
            continue
        counts, worst = bad_input_sweep(fmu_files(fmus), values, a.fresh, a.timeout, a.progress, a.only)
        report.line(counts_table(title, counts))
        report.data[title] = dict(counts={n: dict(c) for n, c in counts.items()}, examples=worst)
        for name, examples in worst.items():
            for example in examples:
                report.line(f"  {name}: {example[0]} = {example[1]!r} -> {example[2]}")
        report.line('')
    report.write()


# ----------------------------------------------------------------------------------------------- FMI hosts
MAIN_OUTPUT = {"HydraulicCylinder": "force", "FlexibleMechanism": "stroke"}
BAD_PARAMETER = {"HydraulicCylinder": ("bore", 0.0), "FlexibleMechanism": ("stress_limit", -1.0)}
#: (inputs set in initialisation mode, step size or None for the default step) that must be discarded
DISCARD = {"HydraulicCylinder": ({"stroke": 0.45, "velocity": 100.0}, None), "FlexibleMechanism": ({}, 1e3)}
#: environment of the C hosts: nothing but PATH (no LD_PRELOAD, PYTHONHOME, PYTHONPATH)
C_ENV = {"PATH": "/usr/bin:/bin"}
HOST_TIMEOUT = 1800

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
                          timeout=HOST_TIMEOUT, cwd="/", env=env)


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
                              capture_output=True, text=True, timeout=HOST_TIMEOUT, env=C_ENV)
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
                          capture_output=True, text=True, timeout=HOST_TIMEOUT, env=C_ENV)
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
                          timeout=HOST_TIMEOUT, env=C_ENV)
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


def hosts_arguments(p):
    p.add_argument("--fmu", nargs="*", type=Path, default=BUILT_FMUS)
    p.add_argument("--fmusim", type=Path, help="an fmusim binary (Reference-FMUs); skipped without it")
    p.add_argument("--cross-check", type=Path, help="a folder written by python -m driver cosim --cross-check")
    p.add_argument("--steps", type=int, default=3, help="steps of the stand-alone runs (default 3)")
    p.add_argument("--hosts", nargs="*", default=["fmpy", "libcosimpy", "ecospy", "c_host", "fmusim"])


def hosts(a):
    """Both FMUs in every FMI host we have: fmpy, libcosimpy, ecospy, our C host and fmusim.

    Each run is a host process of its own (a crash or an abort is its exit code, not a lost run).
    Sequences per FMU: stand-alone (setup, initialisation, N steps of the default experiment's step, the
    main output, terminate, free); cross-check (the FMU of a `python -m driver cosim --cross-check DIR`
    folder driven by its <Model>_in.csv, compared with <Model>_ref.csv: fmpy, our C host, fmusim); bad
    parameter (Error at fmi2ExitInitializationMode with a log line naming it, then a good instance in the
    same process where the host allows it); discard (a step that must be discarded: Discard with a log
    line, and a host that stops must say so).  Prints one line per FMU, sequence and host.  A host that is
    not installed, and fmusim without --fmusim, is skipped.  Writes benchmarks/results/host_matrix.{txt,json}.
    """
    fmus = fmu_files(a.fmu)
    hosts = [h for h in a.hosts if h != "fmusim" or (a.fmusim and a.fmusim.is_file())]
    for module, name in (("libcosimpy", "libcosimpy"), ("ecospy", "ecospy")):
        if name in hosts and subprocess.run([sys.executable, "-c", f"import {module}"]).returncode != 0:
            hosts.remove(name)
    if "c_host" in hosts and shutil.which("gcc") is None:
        hosts.remove("c_host")
    report = H.Report('host_matrix')
    report.line(f"hosts: {', '.join(hosts)}" + ("" if "fmusim" in hosts else " (fmusim skipped: no --fmusim binary)"),
                "| FMU | sequence | host | exit code | reported |", "|---|---|---|---|---|")
    rows = []
    with tempfile.TemporaryDirectory() as tmp:
        tmp = Path(tmp)
        c_host = tmp / "fmi2_host"
        if "c_host" in hosts:
            subprocess.run(["gcc", "-O1", "-o", str(c_host), str(H.ROOT / "tests" / "c_host" / "fmi2_host.c")],
                           check=True)
        for fmu in fmus:
            md = read_model_description(fmu)
            model = md.coSimulation.modelIdentifier
            unzipped = tmp / model
            zipfile.ZipFile(fmu).extractall(unzipped)
            base = dict(fmu=str(fmu), output=MAIN_OUTPUT[model], bad=BAD_PARAMETER[model], discard=DISCARD[model],
                        steps=a.steps, h=float(md.defaultExperiment.stepSize))
            for sequence in ("stand-alone", "bad parameter", "discard", "cross-check"):
                case = dict(base, sequence=sequence)
                if sequence == "cross-check":
                    folder = a.cross_check and next(a.cross_check.glob(f"fmus/2.0/cs/linux64/*/*/{model}"), None)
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
                        code, said = run_fmusim(case, a.fmusim, md, tmp)
                    report.line(f"| {model} | {sequence} | {host} | {code} | {said} |")
                    rows.append([model, sequence, host, code, said])
    report.data['rows'] = rows
    report.write()


# ---------------------------------------------------------------------------------------- adapter overhead
#: the per-step FMI calls, as fmpy's functions (fmpy/fmi2.py) that the master's FmuSlave calls
FMI_CALLS = ('fmi2DoStep', 'fmi2SetReal', 'fmi2GetReal', 'fmi2GetFMUstate', 'fmi2SetFMUstate', 'fmi2FreeFMUstate')
#: the engines' steps inside fmi2DoStep: (file name ending, function)
ENGINE_STEPS = (('flexmbs/cosim.py', 'do_step'), ('hydraulics/cylinder.py', 'do_step'))

#: the child's answers start with this (other lines on its stdout, e.g. the FMU builds, are passed on)
ANSWER = 'answer: '
#: the child: reads commands (eval, profile, result) on stdin, answers one line ANSWER + JSON each
OVERHEAD_CHILD = r'''
import cProfile, json, pstats, sys, time
from pathlib import Path
scene_file, end_time, fmi_calls, engine_steps, marker = json.loads(sys.argv[1])
from flexmbs.scene import load_scene
from flexmbs.cosim import MechanismStepper
from hydraulics.cylinder import HydraulicCylinder
from driver.fmu_slave import FmuSlave
from driver.evaluators import CoupledEvaluator
seconds = {}

def timed(cls, method, key=None):
    """cls.method accumulating its wall time in seconds[key or its first argument] (the FMUs import these
    modules from this tree's sys.path: the same classes)."""
    plain = getattr(cls, method)
    def wrapper(self, *args):
        t0 = time.perf_counter()
        try:
            return plain(self, *args)
        finally:
            name = key or args[0]
            seconds[name] = seconds.get(name, 0.0) + time.perf_counter() - t0
    setattr(cls, method, wrapper)

timed(FmuSlave, '_call')
for cls, (end, method) in zip((MechanismStepper, HydraulicCylinder), engine_steps):
    timed(cls, method, 'engines')
scene = load_scene(scene_file)
design = [d.start for d in scene.design]
evaluate = CoupledEvaluator(scene, 100e6, 100.0, end_time=end_time)
last = None

def run():
    global last
    seconds.clear()
    t0 = time.perf_counter()
    last = evaluate(design)
    wall = time.perf_counter() - t0
    return dict(total=wall, calls={name: seconds.get(name, 0.0) for name in fmi_calls},
                engines=seconds.get('engines', 0.0))

def cumulative(stats, test):
    return sum(entry[3] for key, entry in stats.stats.items() if test(*key))

def profile():
    profiler = cProfile.Profile()
    profiler.enable()
    wall = run()['total']
    profiler.disable()
    stats = pstats.Stats(profiler)
    calls = {name: cumulative(stats, lambda f, line, fn: f.endswith('fmpy/fmi2.py') and fn == name)
             for name in fmi_calls}
    engines = sum(cumulative(stats, lambda f, line, fn: f.endswith(end) and fn == fn_name)
                  for end, fn_name in engine_steps)
    return dict(total=wall, calls=calls, engines=engines)

run()
print(marker + json.dumps('ready'), flush=True)
for command in sys.stdin:
    command = command.strip()
    if command == 'eval':
        answer = run()
    elif command == 'profile':
        answer = profile()
    else:
        answer = dict(mass=float(last.mass), mass_grad=last.mass_grad.tolist(), ks=last.ks.tolist(),
                      ks_grad=last.ks_grad.tolist())
    print(marker + json.dumps(answer), flush=True)
'''


class OverheadChild:
    """One tree's evaluator in its own interpreter."""

    def __init__(self, tree, scene_file, end_time):
        env = dict(os.environ, PYTHONPATH=f"{tree}{os.pathsep}{tree / 'fmu_src'}")
        self.process = subprocess.Popen(
            [sys.executable, '-c', OVERHEAD_CHILD, json.dumps([str(scene_file), end_time, FMI_CALLS, ENGINE_STEPS, ANSWER])],
            cwd=tree, env=env, stdin=subprocess.PIPE, stdout=subprocess.PIPE, text=True)
        self.ready = self._answer()

    def _answer(self):
        for line in self.process.stdout:
            if line.startswith(ANSWER):
                return json.loads(line.removeprefix(ANSWER))
            print(line, end='', file=sys.stderr)
        raise RuntimeError(f"child exited with {self.process.wait()}")

    def ask(self, command):
        self.process.stdin.write(command + '\n')
        self.process.stdin.flush()
        return self._answer()

    def close(self):
        self.process.stdin.close()
        self.process.wait()


def overhead_split(run):
    """{quantity: seconds} of one evaluation: total, engines' steps, adapter overhead (the per-step FMI
    calls outside the engines' steps) and its parts by FMI call."""
    parts = dict(run['calls'], fmi2DoStep=run['calls']['fmi2DoStep'] - run['engines'])
    return dict(total=run['total'], engines=run['engines'], overhead=sum(parts.values()), **parts)


def overhead_table(title, before, after):
    """Lines of the median split of the evaluations `before` and `after` (lists of runs)."""
    medians = [{key: statistics.median(overhead_split(run)[key] for run in runs) for key in overhead_split(runs[0])}
               for runs in (before, after)]
    labels = dict(total=title, engines="  engines' steps", overhead='  adapter overhead',
                  fmi2DoStep='    fmi2DoStep minus engines', **{c: f'    {c}' for c in FMI_CALLS[1:]})
    lines = [f"{label:30s}{medians[0][key]:10.3f} s{medians[1][key]:12.3f} s{medians[1][key] / medians[0][key]:8.2f}"
             for key, label in labels.items()]
    share = [100 * m['overhead'] / m['total'] for m in medians]
    return lines + [f"{'  overhead share of the total':30s}{share[0]:10.1f} %{share[1]:12.1f} %"]


def overhead_listing(runs):
    return ' '.join(f"{run['total']:.2f}" for run in runs)


def overhead_arguments(p):
    p.add_argument('--before', required=True, help='tree of the code to compare with: a folder (a checkout) or a '
                                                   'git revision of this repository (then git archive\'d)')
    p.add_argument('--after', help='the tree compared with it, a folder or a git revision (default: this tree)')
    p.add_argument('--scene', type=Path, default=Path('models/tyrolean_weir.toml'),
                   help='scene file, relative to each tree (default: the weir)')
    p.add_argument('--end-time', type=float, default=None, help="stop the master at T s (default: the scene's)")
    p.add_argument('--repeats', type=int, default=3)
    p.add_argument('--label', help="what the tree --before is (default: its git HEAD or the revision)")


def overhead(a):
    """Per-call overhead of the two FMUs and the master's FMU slave in one coupled evaluation, two trees side by side.

    --after names the other tree (default: this one). Each tree runs in its own child process (its own
    sys.path, its own FMU builds in <tree>/build): one coupled evaluation of the weir
    (driver.evaluators.CoupledEvaluator at the scene's start design, stress limit 100 MPa, KS rho 100, all
    design directions) to warm up, then the two children take turns, one evaluation at a time, --repeats
    times each (wall time, median), then one evaluation each under cProfile. The profile splits the per-step
    FMI calls (fmi2DoStep, fmi2SetReal, fmi2GetReal, fmi2Get/Set/FreeFMUstate, from the master's side) into
    the engines' steps and the rest, the adapter overhead. The last unprofiled evaluations of the two trees
    are compared: mass, KS and their gradients (max |difference|). Writes
    benchmarks/results/fmu_overhead.{txt,json}.
    """
    with tempfile.TemporaryDirectory() as tmp:
        trees, labels = {}, {}
        for name, given in (('before', a.before), ('this branch', a.after)):
            if given is None:
                trees[name], labels[name] = H.ROOT, H.git('rev-parse', '--short', 'HEAD')
            elif Path(given).is_dir():
                trees[name], labels[name] = Path(given).resolve(), H.git('rev-parse', '--short', 'HEAD', tree=given)
            else:
                trees[name], labels[name] = H.checkout(given, [], Path(tmp) / name.replace(' ', '_')), given
        children = {name: OverheadChild(tree, tree / a.scene, a.end_time) for name, tree in trees.items()}
        runs = {name: [] for name in trees}
        for _ in range(a.repeats):
            for name, child in children.items():
                runs[name].append(child.ask('eval'))
        results = {name: child.ask('result') for name, child in children.items()}
        profiles = {name: child.ask('profile') for name, child in children.items()}
        for child in children.values():
            child.close()
    flat = {name: np.concatenate([[r['mass']], r['mass_grad'], r['ks'], np.ravel(r['ks_grad'])])
            for name, r in results.items()}
    difference = float(np.max(np.abs(flat['before'] - flat['this branch'])))
    end = f"{a.end_time:g} s" if a.end_time else "the scene's end time"
    report = H.Report('fmu_overhead')
    report.line(f"coupled evaluation of {a.scene} to {end}, {a.repeats} evaluations per tree taken in turns",
                f"before: {a.before} ({a.label or labels['before']})", f"this branch: {labels['this branch']}", "",
                f"{'':30s}{'before':>12s}{'this branch':>14s}{'ratio':>8s}",
                *overhead_table(f'evaluation, median of {a.repeats}', runs['before'], runs['this branch']),
                *(f"  the evaluations, {name} [s]: {overhead_listing(runs[name])}" for name in trees),
                *overhead_table('under cProfile', [profiles['before']], [profiles['this branch']]),
                f"max |difference| of mass, KS and their gradients: {difference:.3g}")
    report.data.update(runs=runs, profiles=profiles, max_difference=difference)
    report.write()


# ------------------------------------------------------------------------------ co-simulation work-precision
COSIM_STEPS = [0.5e-3, 1e-3, 2e-3, 4e-3, 8e-3, 16e-3, 32e-3]
COSIM_COMMON = 32e-3


def cosim_pair(scene, k):
    from flexmbs.cosim import MechanismStepper
    from hydraulics.circuit import CircuitParameters
    from hydraulics.cylinder import HydraulicCylinder
    seeds = np.eye(k, len(scene.design))
    return MechanismStepper(scene, seeds=seeds), HydraulicCylinder(CircuitParameters(), k)


def cosim_in_process(scene, step, end_time, stabilise, k=0):
    from driver.library_slaves import LibraryHydraulic, LibraryMechanism
    from driver.master import cosimulate
    m, c = cosim_pair(scene, k)
    t0 = time.perf_counter()
    try:
        r = cosimulate(LibraryMechanism(m), LibraryHydraulic(c), step, end_time, k, stabilise=stabilise)
    except Exception as exc:                       # a diverging coupling ends in a solver failure
        return None, time.perf_counter() - t0, str(exc).splitlines()[0][:120]
    return r, time.perf_counter() - t0, ''




def cosim_work_precision_arguments(p):
    p.add_argument('--end-time', type=float, default=0.192)


def cosim_work_precision(a):
    """Co-simulation work-precision: plain vs Jacobian-stabilised Gauss–Seidel (lever_cylinder).

    For communication steps H = 0.5 .. 32 ms: error of the stroke at the common points (every 32 ms)
    against the reference coupling at 0.5 ms (driver.monolithic), and wall time, in process.  A run that
    fails (solver divergence) or whose force history oscillates from step to step (max |ΔF| > 10 × the
    stabilised run's at the same H) counts as unstable; the threshold is the smallest unstable H.
    FMU-boundary overhead: the same stabilised run through both FMUs (fmpy master) over the in-process
    coupling, with sensitivities off (k = 0) and with the 3 design directions; and the cost of
    `sensitivities = false` against the plain engine loop (simulate).  (The weir's coupled cycle against a
    fine reference: benchmarks/coupling_convergence.py.)
    Writes benchmarks/results/cosim_work_precision.{txt,json,png}.
    """
    from driver.fmu_slave import open_pair
    from driver.fmus import build_pair
    from driver.library_slaves import LibraryHydraulic, LibraryMechanism
    from driver.master import cosimulate
    from driver.monolithic import monolithic
    from flexmbs.cosim import MechanismStepper
    from flexmbs.scene import load_scene
    from flexmbs.simulation import simulate
    T = a.end_time
    scene_file = H.MODELS / 'lever_cylinder.toml'
    scene = load_scene(scene_file)
    report = H.Report('cosim_work_precision')
    m0, c0 = cosim_pair(scene, 0)
    ref_time, _, reference = H.timed(lambda: monolithic(LibraryMechanism(m0), LibraryHydraulic(c0), 0.5e-3, T))
    x_ref = reference.stroke
    rows = []
    for step in COSIM_STEPS:
        runs = {s: cosim_in_process(scene, step, T, s) for s in (True, False)}
        row = dict(step=step)
        for stab, (r, wall, failure) in runs.items():
            key = 'stabilised' if stab else 'plain'
            if r is None:
                row[key] = dict(wall=wall, error=None, stable=False, failure=failure)
                continue
            every = round(COSIM_COMMON / step)
            err = float(np.abs(r.stroke[::every] - x_ref[::round(COSIM_COMMON / 0.5e-3)]).max())
            row[key] = dict(wall=wall, error=err, dF=float(np.abs(np.diff(r.force)).max()), stable=True)
        if row['plain']['stable'] and row['stabilised']['stable']:
            row['plain']['stable'] = row['plain']['dF'] <= 10 * row['stabilised']['dF']
        rows.append(row)
        report.line(f"H = {step * 1e3:5.1f} ms  " + '  '.join(
            f"{k}: {'err %.2e' % row[k]['error'] if row[k]['error'] is not None else 'FAILED   '} "
            f"({row[k]['wall']:.1f} s{'' if row[k]['stable'] else ', unstable'})" for k in ('plain', 'stabilised')))
    threshold = {k: min([r['step'] for r in rows if not r[k]['stable']], default=None) for k in ('plain', 'stabilised')}
    report.line('building the lever_cylinder FMUs (or taking them from the build cache) ...')
    hyd_fmu, mech_fmu = build_pair(scene_file)
    H_o, T_o = 4e-3, 0.1
    overhead = {}
    for k in (0, 3):
        _, lib_wall, _ = cosim_in_process(scene, H_o, T_o, True, k)
        mech, hyd = open_pair(hyd_fmu, mech_fmu, k)
        fmu_wall, _, _ = H.timed(lambda: cosimulate(mech, hyd, H_o, T_o, k, stabilise=True))
        mech.close()
        hyd.close()
        overhead[k] = dict(in_process=lib_wall, fmu=fmu_wall, ratio=fmu_wall / lib_wall)
        report.line(f"k = {k}: in-process {lib_wall:.2f} s, FMUs {fmu_wall:.2f} s, ratio {fmu_wall / lib_wall:.3f}")
    built = scene.build()
    built.inputs[0].input_force = 2500.0
    plain_engine, _, _ = H.timed(lambda: simulate(built, end_time=T_o))
    m = MechanismStepper(scene, seeds=np.zeros((0, 3)))
    m.set_inputs(2500.0)

    def stepper_run():
        for n in range(round(T_o / H_o)):
            m.do_step(n * H_o, H_o)
    stepper_k0, _, _ = H.timed(stepper_run)
    report.line(f"mechanism alone over {T_o} s: engine simulate() {plain_engine:.2f} s, MechanismStepper k = 0 "
                f"{stepper_k0:.2f} s (ratio {stepper_k0 / plain_engine:.3f})", '',
                f"instability threshold (smallest unstable H): plain {threshold['plain']}, "
                f"stabilised {threshold['stabilised']} (largest H tried {COSIM_STEPS[-1]})",
                *(f"FMU overhead k={k}: ratio {v['ratio']:.3f}" for k, v in overhead.items()),
                f"sensitivities off: stepper/engine ratio {stepper_k0 / plain_engine:.3f}")
    report.data.update(end_time=T, reference=dict(step=0.5e-3, wall=ref_time), rows=rows,
                       instability_threshold=threshold, fmu_overhead=overhead,
                       sensitivities_off=dict(engine=plain_engine, stepper_k0=stepper_k0, ratio=stepper_k0 / plain_engine))
    report.write()
    fig, ax = H.figure(figsize=(6, 4.5))
    for key, mark in (('plain', 'o-'), ('stabilised', 's-')):
        pts = [(r[key]['wall'], r[key]['error'], r['step']) for r in rows if r[key]['stable']]
        if pts:
            ax.loglog([p[0] for p in pts], [p[1] for p in pts], mark, label=key)
            for w, e, h in pts:
                ax.annotate(f'{h * 1e3:g} ms', (w, e), fontsize=7)
    ax.set_xlabel('wall time [s]')
    ax.set_ylabel('max stroke error vs monolithic [m]')
    ax.grid(alpha=0.3, which='both')
    ax.legend()
    H.save_plot(fig, 'cosim_work_precision', dpi=110)


# --------------------------------------------------------------------------- hydraulics work-precision
HYD_T_END = 0.6
HYD_SAMPLE = 0.02


def stroke_motion(t):
    """Stroke and velocity: smooth rise 0.05 -> 0.35 m over 0.3 s, hold, then retract at 0.1 m/s."""
    s = np.clip(t / 0.3, 0.0, 1.0)
    x = 0.05 + 0.3 * (s - np.sin(2 * np.pi * s) / (2 * np.pi))
    v = np.where(t < 0.3, 0.3 / 0.3 * (1 - np.cos(2 * np.pi * s)), 0.0)
    x = np.where(t > 0.45, 0.35 - 0.1 * (t - 0.45), x)
    v = np.where(t > 0.45, -0.1, v)
    u = np.where(t < 0.45, 1.0, -1.0)
    return x, v, u


def hydraulic_run(h_comm: float, substeps: int, ndir: int = 0):
    """Force at the sample times, wall time and CoolProp calls of one run."""
    from hydraulics.circuit import CircuitParameters
    from hydraulics.cylinder import HydraulicCylinder, simulate
    n = int(round(HYD_T_END / h_comm)) + 1
    x, v, u = stroke_motion(h_comm * np.arange(n))
    model = HydraulicCylinder(CircuitParameters(substeps=substeps), ndir,
                              [{"bore": 1.0}] + [{}] * (ndir - 1) if ndir else None)
    t0 = time.perf_counter()
    out = simulate(model, h_comm, x, v, u)
    elapsed = time.perf_counter() - t0
    every = int(round(HYD_SAMPLE / h_comm))
    return out["force"][::every], elapsed, model.circuit.fluid.property_calls


def property_call_cost(repeats: int) -> dict:
    """Median cost [s] of one pressure(rho, T) call (float, dual), of a p-T flash and of PropsSI."""
    from CoolProp.CoolProp import PropsSI
    from hydraulics.dual import Dual
    from hydraulics.fluid import Fluid
    fluid = Fluid("n-Dodecane")
    rho0, temperature, n = 735.0, 313.15, 20000
    calls = {"p(rho,T), floats": lambda r: fluid.pressure(r, temperature),
             "p(rho,T) + derivatives (dual)": lambda r: fluid.pressure(Dual(r, np.ones(3)), temperature),
             "rho(p,T) flash": lambda r: fluid.liquid_density(1e5 + (r - rho0) * 1e6, temperature),
             "PropsSI('P', 'D', rho, 'T', T) (not used)": lambda r: PropsSI("P", "D", r, "T", temperature,
                                                                             "n-Dodecane")}
    cost = {}
    for name, call in calls.items():
        samples = []
        for _ in range(repeats):
            t0 = time.perf_counter()
            for i in range(n):
                call(rho0 + 1e-3 * (i % 100))
            samples.append((time.perf_counter() - t0) / n)
        cost[name] = statistics.median(samples)
    return cost


def hydraulics_work_precision_arguments(p):
    p.add_argument('--quick', action='store_true', help='smaller grid, coarser reference')
    p.add_argument('--repeats', type=int, default=3, help='timing repeats (median)')


def hydraulics_work_precision(a):
    """Work-precision of the hydraulic cylinder model: run time against error over H and sub-steps.

    Scenario: a cleaning stroke under a prescribed, mechanism-like motion (valve opens, the rod accelerates,
    decelerates into a hold at 0.35 m while the relief valve opens, the valve reverses).  Inputs are the
    exact stroke and velocity at the communication points.  Errors: max |F - F_ref| / max |F_ref| at the
    common output times (every 20 ms), with F_ref from H = 0.5 ms and 16 sub-steps (total error), and
    against the 16-sub-step run of the same H (integration error only).  Times are medians of --repeats
    runs.  Also measured: the cost of one CoolProp property call and the overhead of 8 tangent directions.
    Writes benchmarks/results/hydraulics_work_precision.{txt,json,png}.
    """
    comm = [0.02, 0.01, 0.005] if a.quick else [0.02, 0.01, 0.005, 0.002, 0.001]
    subs = [1, 2, 4, 8, 16]
    ref_h = 0.001 if a.quick else 0.0005
    ref, _, _ = hydraulic_run(ref_h, 16)
    scale = np.abs(ref).max()
    report = H.Report('hydraulics_work_precision')
    cost = property_call_cost(a.repeats)
    report.table(['call', 'cost [us]'], [[name, f'{c * 1e6:.2f}'] for name, c in cost.items()],
                 title=f'CoolProp n-Dodecane, one property call (median of {a.repeats} x 20000)')
    rows, table_rows = [], []
    for h_comm in comm:
        steps = int(round(HYD_T_END / h_comm))
        runs = {}
        for s in subs:
            results = [hydraulic_run(h_comm, s) for _ in range(a.repeats)]
            runs[s] = results[0][0], statistics.median(r[1] for r in results), results[0][2]
        for s, (f, t_med, calls) in runs.items():
            err = np.abs(f - ref).max() / scale
            integ = np.abs(f - runs[16][0]).max() / scale
            share = calls * cost["p(rho,T) + derivatives (dual)"] / t_med
            table_rows.append([f'{h_comm * 1e3:.1f}', s, f'{h_comm / s * 1e3:.3f}', f'{t_med:.3f}',
                               f'{t_med / steps * 1e3:.3f}', f'{share:.1%}', f'{err:.2e}',
                               f'{integ:.2e}' if s != 16 else '(16 sub-steps)'])
            print('  ' + '  '.join(str(c) for c in table_rows[-1]), flush=True)
            rows.append((h_comm, s, t_med, err, integ))
    report.table(['H [ms]', 'sub', 'h [ms]', 'run [s]', 'per step [ms]', 'CoolProp share', 'err total',
                  'err integration'], table_rows, title='work-precision')
    h_t, s_t = 0.005, 4
    base = statistics.median(hydraulic_run(h_t, s_t)[1] for _ in range(a.repeats))
    tang = statistics.median(hydraulic_run(h_t, s_t, ndir=8)[1] for _ in range(a.repeats))
    report.line('', f"Tangent overhead, H = {h_t * 1e3:g} ms, {s_t} sub-steps: ndir = 0 {base:.3f} s, "
                    f"ndir = 8 {tang:.3f} s (x{tang / base:.2f}; the interface Jacobian is always computed)")
    report.write()
    fig, axes = H.figure(1, 2, figsize=(11, 4.5), sharex=True)
    for ax, col, what in ((axes[0], 3, "total error (vs H = %g ms, 16 sub-steps)" % (ref_h * 1e3)),
                          (axes[1], 4, "integration error (vs 16 sub-steps, same H)")):
        for h_comm in comm:
            sel = [r for r in rows if r[0] == h_comm and (col == 3 or r[1] != 16)]  # 16 is its own reference
            ax.loglog([r[2] for r in sel], [r[col] for r in sel], "o-", label=f"H = {h_comm * 1e3:g} ms")
            for r in sel:
                ax.annotate(str(r[1]), (r[2], r[col]), fontsize=7, textcoords="offset points", xytext=(3, 3))
        ax.set_xlabel("run time for 0.6 s simulated [s] (median)")
        ax.set_ylabel("max |F - F_ref| / max |F_ref|")
        ax.set_title(what, fontsize=10)
        ax.grid(True, which="both", alpha=0.3)
    axes[0].legend()
    fig.suptitle("HydraulicCylinder work-precision (labels: sub-steps per communication step)")
    H.save_plot(fig, 'hydraulics_work_precision')


# ------------------------------------------------------------------------------------- hydraulics cost
#: hydraulics/ as on main before issue 13 (186e73a, the baseline), on main before the compiled tape
#: (77d275b: the difference matrix, the extrapolated guess, one tangent pass in Python duals) and on main
#: before Newton on the expanded equation of state (682a616: the compiled tape, chord Newton with CoolProp at
#: every iterate; the last ref, the "vs" column).  Earlier versions to pass with --refs: 4b9f395 (chord
#: Newton with the merged tangent pass) and 32d001c (the balance over node arrays in numpy, measured and
#: reverted).
HYD_COST_REFS = ('186e73a', '77d275b', '682a616')
HYD_COST_SCENES = {'tyrolean_weir_coarse': 8, 'lever_cylinder': 3}      # scene -> design directions k
FLUID = 'n-Dodecane'
TEMPERATURES = (303.15, 313.15, 323.15)                         # K
PRESSURES = (1.0e5, 1.0e6, 5.0e6, 1.0e7, 1.9e7)                 # Pa, tank to relief line


# ------------------------------------------------------------------------------- recording and replay
def record_hydraulic_calls(scene_name: str, k: int, end_time: float | None, models: Path = H.MODELS) -> dict:
    """The hydraulic calls of one coupled run of models/SCENE.toml under `models`: [('set', inputs) |
    ('get_state',) | ('set_state',) | ('step', t, h)]."""
    from driver.library_slaves import library_pair
    from driver.master import communication_step, cosimulate, valve_command
    from flexmbs.scene import load_scene
    scene = load_scene(models / f'{scene_name}.toml')
    mechanism, hydraulic = library_pair(scene, k=k)
    calls = []
    for name in ('set', 'step', 'get_state', 'set_state'):
        method = getattr(hydraulic, name)

        def recorded(*args, _name=name, _method=method):
            calls.append((_name,) + tuple(np.array(a) if _name == 'set' else a for a in args
                                          if _name in ('set', 'step')))
            return _method(*args)
        setattr(hydraulic, name, recorded)
    cos = scene.cosimulation
    cosimulate(mechanism, hydraulic, communication_step(scene), end_time or scene.solver['end_time'], k,
               valve_command(scene), stabilise=cos['stabilise'], corrections=cos['corrections'])
    return dict(calls=calls, k=k, hydraulics=dict(cos['hydraulics']), step=communication_step(scene))


def replay_hydraulic_calls(recording: dict) -> dict:
    """Replay the calls into a HydraulicCylinder (the `hydraulics` first on sys.path): CPU [s] and CoolProp
    calls per step, the outputs after every step [F, F_x, F_v, tangents]."""
    from hydraulics.circuit import CircuitParameters
    from hydraulics.cylinder import HydraulicCylinder
    k = recording['k']
    cyl = HydraulicCylinder(CircuitParameters(**recording['hydraulics']), k)
    fluid = cyl.circuit.fluid
    cpu, calls, outputs, saved, started = [], [], [], None, False
    for call in recording['calls']:
        if call[0] == 'set':
            v = call[1]
            cyl.set_inputs(v[0], v[1], v[2], v[3:3 + k], v[3 + k:3 + 2 * k])
            if not started:
                cyl.initialize()
                started = True
        elif call[0] == 'get_state':
            saved = cyl.get_state()
        elif call[0] == 'set_state':
            cyl.set_state(saved)
        else:
            n0, c0 = fluid.property_calls, time.process_time()
            o = cyl.do_step(call[1], call[2])
            cpu.append(time.process_time() - c0)
            calls.append(fluid.property_calls - n0)
            outputs.append(np.concatenate([[o.force, o.dforce_dstroke, o.dforce_dvelocity], o.force_tangent,
                                           o.dforce_dstroke_tangent, o.dforce_dvelocity_tangent]).tolist())
    return dict(cpu=cpu, calls=calls, outputs=outputs, module=sys.modules['hydraulics.cylinder'].__file__)


def relative_difference(outputs, reference) -> float:
    """max over the outputs of max_steps |outputs - reference| / max_steps |reference|."""
    outputs, reference = np.array(outputs), np.array(reference)
    scale = np.abs(reference).max(axis=0)
    return float((np.abs(outputs - reference).max(axis=0) / np.where(scale > 0, scale, 1.0)).max())


def hydraulics_compile_time() -> dict:
    """CPU and wall seconds of this checkout's kernel import into an empty kernel cache, then from the warm cache
    (fresh interpreters; `hydraulics.compiled.LOAD_CPU_SECONDS`, `LOAD_SECONDS`)."""
    code = ("import json, sys; sys.path[:0] = [sys.argv[1], sys.argv[1] + '/fmu_src']; "
            "from hydraulics import compiled as c; print(json.dumps([c.LOAD_CPU_SECONDS, c.LOAD_SECONDS]))")
    with tempfile.TemporaryDirectory() as cache:
        env = dict(os.environ, FLEXMBS_CACHE_DIR=cache)
        runs = [json.loads(subprocess.run([sys.executable, '-c', code, str(H.ROOT)], env=env, check=True,
                                          capture_output=True, text=True).stdout) for _ in range(2)]
    return dict(cold_cpu_s=runs[0][0], cold_wall_s=runs[0][1], warm_cpu_s=runs[1][0], warm_wall_s=runs[1][1])


def replay_in(root: Path, recording_file: Path) -> dict:
    """Replay in a fresh interpreter with `root`'s hydraulics first on sys.path; {'error': its last line of
    stderr} if it fails (e.g. an older cylinder refusing a parameter this tree's scene sets)."""
    out = recording_file.with_suffix(f'.{root.name}.json')
    run = subprocess.run([sys.executable, __file__, 'hydraulics-cost', '--replay', str(recording_file), '--root',
                          str(root), '--out', str(out)], capture_output=True, text=True)
    if run.returncode:
        return dict(error=(run.stderr.strip().splitlines() or [f'exit code {run.returncode}'])[-1])
    return json.loads(out.read_text())


# ------------------------------------------------------------------------------- tabular backends
def tabular_backends() -> dict:
    """Errors of BICUBIC&HEOS and TTSE&HEOS against HEOS, first-use and per-call cost (fresh table directory)."""
    import CoolProp.CoolProp as CP
    heos = CP.AbstractState('HEOS', FLUID)
    result = {}
    with tempfile.TemporaryDirectory() as tables:
        CP.set_config_string(CP.ALTERNATIVE_TABLES_DIRECTORY, tables)
        for backend in ('BICUBIC&HEOS', 'TTSE&HEOS'):
            w0 = time.perf_counter()
            tab = CP.AbstractState(backend, FLUID)
            tab.update(CP.PT_INPUTS, 1e6, 313.15)              # builds (or loads) the tables
            first_use = time.perf_counter() - w0
            rows = []
            for T in TEMPERATURES:
                for p in PRESSURES:
                    heos.update(CP.PT_INPUTS, p, T)
                    rho, dpdrho = heos.rhomass(), heos.first_partial_deriv(CP.iP, CP.iDmass, CP.iT)
                    tab.update(CP.PT_INPUTS, p, T)
                    rho_tab = tab.rhomass()
                    tab.update(CP.DmassT_INPUTS, rho, T)
                    p_tab, dpdrho_tab = tab.p(), tab.first_partial_deriv(CP.iP, CP.iDmass, CP.iT)
                    rows.append(dict(T=T, p=p, p_error=p_tab / p - 1.0, rho_error=rho_tab / rho - 1.0,
                                     dpdrho_error=dpdrho_tab / dpdrho - 1.0))
            try:
                tab.second_partial_deriv(CP.iP, CP.iDmass, CP.iT, CP.iDmass, CP.iT)
                second = 'available'
            except ValueError as exc:
                second = f'not available ({exc})'
            result[backend] = dict(first_use_s=first_use, rows=rows, second_partials=second,
                                   call_us={name: call_cost(state, pair, x, 313.15) for name, state, pair, x in
                                            (('p(rho,T) tabular', tab, CP.DmassT_INPUTS, 745.0),
                                             ('rho(p,T) tabular', tab, CP.PT_INPUTS, 1e7),
                                             ('p(rho,T) HEOS', heos, CP.DmassT_INPUTS, 745.0),
                                             ('rho(p,T) HEOS', heos, CP.PT_INPUTS, 1e7))})
        CP.set_config_string(CP.ALTERNATIVE_TABLES_DIRECTORY, '')
    return result


def call_cost(state, pair, x, T, n=20000) -> float:
    """Median [us] of 3 x n updates (x varied by 1e-6 relative)."""
    samples = []
    for _ in range(3):
        t0 = time.perf_counter()
        for i in range(n):
            state.update(pair, x * (1.0 + 1e-6 * (i % 100)), T)
        samples.append((time.perf_counter() - t0) / n * 1e6)
    return statistics.median(samples)


def hydraulics_cost_arguments(p):
    p.add_argument('--quick', action='store_true', help='coupled runs of 0.4 s, 1 repeat, no tabular tables')
    p.add_argument('--repeats', type=int, default=3)
    p.add_argument('--refs', nargs='+', default=list(HYD_COST_REFS), metavar='REV',
                   help=f'git revisions of earlier hydraulics, the first is the baseline (default '
                        f'{" ".join(HYD_COST_REFS)})')
    p.add_argument('--scenes-at', metavar='REV', help="record the coupled runs on the scene files (models/) of this "
                   "git revision, e.g. to repeat a comparison made before the scenes changed (default: this tree's)")
    p.add_argument('--replay', type=Path, help=argparse.SUPPRESS)
    p.add_argument('--root', type=Path, help=argparse.SUPPRESS)
    p.add_argument('--out', type=Path, help=argparse.SUPPRESS)


def hydraulics_cost(a):
    """Cost of one hydraulic communication step, this tree against earlier git revisions; tabular CoolProp backends.

    1. The hydraulic cylinder's inputs and call sequence (steps, get/set state of the correction passes) are
       recorded from one coupled run of each scene (the scene's [cosimulation] settings, k = design
       directions) and replayed into the cylinder of each revision (its hydraulics/ git archive'd; the first
       is the baseline) and of this tree, each in a fresh interpreter, in turns, --repeats times: CPU time per
       communication step (median over the steps, then over the repeats), ratios, CoolProp property calls per
       step; every variant's outputs are compared with the baseline's.  A revision whose cylinder refuses
       this tree's hydraulic parameters is reported as failed; --scenes-at REV records on the scene files
       of REV instead.  This tree's kernels are then compiled into an
       empty cache and loaded from it: the CPU time of both.
    2. CoolProp's tabular backends against HEOS for the default fluid over the cylinder's pressures and
       temperatures: relative errors, table build and call cost, second partials.
    Writes benchmarks/results/hydraulics_cost.{txt,json}.
    """
    if a.replay:
        sys.path.insert(0, str(a.root))
        a.out.write_text(json.dumps(replay_hydraulic_calls(pickle.loads(a.replay.read_bytes()))))
        return
    for ref in a.refs + [a.scenes_at] * bool(a.scenes_at):
        H.commit_of(ref)
    repeats = 1 if a.quick else a.repeats
    status = H.git('status', '--porcelain', 'hydraulics')
    this = f"{H.git('rev-parse', '--short', 'HEAD')}{'+changes' if status else ''} (this checkout)"
    report = H.Report('hydraulics_cost')
    report.line(f"hydraulics of {', '.join(a.refs)} and {this}, scene files of {a.scenes_at or 'this tree'}; "
                f"CPU per communication step, median over steps, "
                f"then over {repeats} repeats in turn; ratio = baseline ({a.refs[0]}) / variant")
    main_ref = a.refs[-1]
    rows = []
    with tempfile.TemporaryDirectory() as tmp:
        tmp = Path(tmp)
        variants = {ref: H.checkout(ref, ['hydraulics'], tmp / ref) for ref in a.refs}
        models = H.checkout(a.scenes_at, ['models'], tmp / 'scenes') / 'models' if a.scenes_at else H.MODELS
        variants[this] = H.ROOT
        for scene, k in HYD_COST_SCENES.items():
            rec_file = tmp / f'{scene}.pkl'
            rec = record_hydraulic_calls(scene, k, 0.4 if a.quick else None, models)
            rec_file.write_bytes(pickle.dumps(rec))
            runs = {name: [] for name in variants}
            for _ in range(repeats):
                for name, root in variants.items():
                    runs[name].append(replay_in(root, rec_file))
            failed = {n: next(r['error'] for r in rs if 'error' in r) for n, rs in runs.items()
                      if any('error' in r for r in rs)}
            for n, error in failed.items():
                rows.append([scene, k, f"{rec['step']:g}", '', n, f'failed: {error[:90]}'] + [''] * 6)
                print(f'  {scene}, {n}: failed: {error}', flush=True)
            runs = {n: rs for n, rs in runs.items() if n not in failed}
            base = a.refs[0] if a.refs[0] in runs else this
            last = main_ref if main_ref in runs else this
            cpu = {n: statistics.median(statistics.median(r['cpu']) for r in rs) * 1e3 for n, rs in runs.items()}
            calls = {n: float(np.mean(rs[0]['calls'])) for n, rs in runs.items()}
            base_out = np.array(runs[base][0]['outputs'])
            diff, diff_main = ({n: relative_difference(rs[0]['outputs'], runs[ref][0]['outputs'])
                                for n, rs in runs.items()} for ref in (base, last))
            for n in runs:
                rows.append([scene, k, f"{rec['step']:g}", len(base_out), n, f'{cpu[n]:.2f}', f'{cpu[base] / cpu[n]:.2f}x',
                             f'{cpu[last] / cpu[n]:.2f}x', f'{calls[n]:.1f}', f'{calls[base] / calls[n]:.2f}x',
                             f'{diff[n]:.1e}', f'{diff_main[n]:.1e}'])
                print('  ' + '  '.join(str(c) for c in rows[-1]), flush=True)
            report.data.setdefault('scenes', {})[scene] = dict(
                k=k, step=rec['step'], steps=len(base_out), baseline=base, cpu_ms=cpu, coolprop_calls_per_step=calls,
                max_relative_output_difference=diff, max_relative_output_difference_to_last_ref=diff_main,
                failed=failed, modules={n: rs[0]['module'] for n, rs in runs.items()})
    report.table(['scene', 'k', 'H [s]', 'steps', 'variant', 'CPU [ms]', 'ratio', 'vs ' + main_ref, 'CoolProp calls',
                  'ratio', 'max rel. diff', 'vs ' + main_ref], rows, title='CPU per communication step')
    report.line('', "max rel. diff: largest |variant - baseline| / max |baseline| over the steps of any output "
                    f"(F, F_x, F_v and their k tangents); vs {main_ref}: the same against {main_ref}'s outputs "
                    "(where a revision failed, this checkout takes its place as the baseline or the last ref)", '')
    compiled = hydraulics_compile_time()
    report.data['kernel_compile'] = compiled
    report.line(f"kernels of this checkout (hydraulics/compiled.py): {compiled['cold_cpu_s']:.1f} s CPU "
                f"({compiled['cold_wall_s']:.1f} s wall) to compile into an empty cache, {compiled['warm_cpu_s']:.2f} s "
                f"CPU ({compiled['warm_wall_s']:.2f} s wall) to load them from it (numba's import included)", '')
    if not a.quick:
        tab = tabular_backends()
        report.data['tabular'] = tab
        for backend, r in tab.items():
            report.line(f"{backend} vs HEOS, {FLUID}: tables built in {r['first_use_s']:.1f} s (empty table "
                        f"directory); second partial derivatives {r['second_partials']}",
                        '  ' + ', '.join(f"{n} {us:.2f} us" for n, us in r['call_us'].items()))
            report.table(['T [K]', 'p [Pa]', 'p(rho,T) rel.', 'rho(p,T) rel.', 'dp/drho rel.'],
                         [[f"{row['T']:.2f}", f"{row['p']:.3g}", f"{row['p_error']:.2e}", f"{row['rho_error']:.2e}",
                           f"{row['dpdrho_error']:.2e}"] for row in r['rows']], key=f'tabular {backend}')
    report.write()


def split_arguments(p):
    p.add_argument('--scene', default='tyrolean_weir', help='a shipped scene with a [cosimulation] table')
    p.add_argument('--directions', type=int, nargs='+', default=[0, 8], help='design directions of each run')
    p.add_argument('--end-time', type=float, default=None, help="stop the master at T s (default: the scene's)")
    p.add_argument('--hydraulic-substeps', type=int, nargs='+', default=None,
                   help="implicit hydraulic steps per communication step, one run each (default: the scene's); "
                        "the files then end in _hydraulic_substeps")


def split(a):
    """Where the time of one coupled evaluation goes: mechanism, hydraulics, state copies, the master.

    The scene's coupled cycle at its own settings (`driver.master.cosimulate`, the libraries in process behind
    the slave interface: the FMU boundary's own cost is `overhead`), once per direction count, each run once
    to warm up and once under cProfile in CPU time; the split of `cosimulate` by the slaves' calls.  Writes
    benchmarks/results/evaluation_split_<scene>[_hydraulic_substeps].{txt,json}."""
    from driver.library_slaves import library_pair
    from driver.master import communication_step, cosimulate, valve_command
    from driver.progress import print_progress
    from driver.scenes import load_scene
    scene = load_scene(H.MODELS / f"{a.scene}.toml")
    end = a.end_time or scene.solver['end_time']
    H_step = communication_step(scene)
    c = scene.cosimulation
    report = H.Report(f'evaluation_split_{a.scene}' + ('' if a.hydraulic_substeps is None else '_hydraulic_substeps'))
    report.line(f"{a.scene}: one coupled evaluation to {end:g} s at H = {H_step * 1e3:g} ms, {c['corrections']} "
                f"corrections, in process; CPU time under cProfile (cProfile adds to the Python parts)")
    slaves = 'driver.library_slaves:Library'
    parts = [('mechanism steps (Newton, tangents, responses)', [f'{slaves}Mechanism.step'], []),
             ('hydraulic steps (TR-BDF2, CoolProp, tangents)', [f'{slaves}Hydraulic.step'], []),
             ('state copies for the correction passes', [f'{slaves}Mechanism.get_state', f'{slaves}Mechanism.set_state',
                                                         f'{slaves}Hydraulic.get_state', f'{slaves}Hydraulic.set_state'],
              []),
             ('inputs and outputs of the slaves', [f'{slaves}Mechanism.set', f'{slaves}Mechanism.get',
                                                   f'{slaves}Hydraulic.set', f'{slaves}Hydraulic.get'], [])]
    for substeps, k in [(s, k) for s in (a.hydraulic_substeps or [None]) for k in a.directions]:
        hydraulic = None if substeps is None else {'substeps': substeps}

        def run():
            m, h = library_pair(scene, k=k, hydraulic_parameters=hydraulic)
            cosimulate(m, h, H_step, end, k, valve_command(scene), stabilise=c['stabilise'],
                       corrections=c['corrections'], progress=print_progress, progress_interval=4.0)
        label = f'{k} directions' + ('' if substeps is None else f', {substeps} hydraulic substeps')
        print(f'{label}: the run, then the same under cProfile (each prints its progress)', flush=True)
        wall, cpu, _ = H.timed(run)
        stats = H.profile(run)
        report.line('', f'{label}: {wall:.2f} s wall, {cpu:.2f} s CPU without the profiler; under it:',
                    H.breakdown(stats, 'driver.master:cosimulate', parts))
    report.write()


def substep_gradients_arguments(p):
    p.add_argument('--scene', default='tyrolean_weir_coarse', help='a shipped scene with a [cosimulation] table')
    p.add_argument('--hydraulic-substeps', type=int, nargs='+', default=[4, 1])
    p.add_argument('--columns', type=int, nargs='+', default=[0, 1], help='design variables j to check')
    p.add_argument('--end-time', type=float, default=0.4, help='end of the coupled run [s] (default 0.4)')


def substep_gradients(a):
    """The coupled KS gradients against central differences, per hydraulic substep count.

    The run of tests/test_static_start.py (in process, the scene's static start and coupling, Newton tolerances at
    the round-off floor, to `--end-time`) with S implicit hydraulic steps per communication step: per design
    column j, max |∇KS_j − FD| / max |FD| for plain central differences at δ = 1, 2, 4e-6 d_j and the Richardson
    extrapolations (4 D(δ/2) − D(δ))/3 from (1, 2) and (2, 4)e-6 d_j.  Writes
    benchmarks/results/substep_gradients_<scene>.{txt,json}."""
    from driver.library_slaves import library_pair
    from driver.master import cosimulate, valve_command
    from driver.scenes import load_scene
    scene = load_scene(H.MODELS / f"{a.scene}.toml")
    lower = np.array([v.lower for v in scene.design])
    d0 = np.maximum(scene.start, lower * (1.0 + 1e-5))
    report = H.Report(f'substep_gradients_{a.scene}')
    rows = []
    for substeps in a.hydraulic_substeps:
        def ks(design, k):
            m, h = library_pair(scene, design, k, mechanism_solver={'newton_tol': 1e-14},
                                hydraulic_parameters={'newton_tolerance': 1e-13, 'substeps': substeps})
            cosimulate(m, h, scene.solver['step_size'], a.end_time, k, valve_command(scene), 'gauss-seidel', True,
                       scene.cosimulation['corrections'])
            values = m.m.ks_values()
            return (np.concatenate([values[b][0] for b in sorted(values)]),
                    np.concatenate([values[b][1] for b in sorted(values)], axis=1) if k else None)
        print(f'{substeps} hydraulic substeps: the run with tangents, then central differences', flush=True)
        _, dks = ks(d0, len(d0))
        for j in a.columns:
            central = {}
            for delta in (1e-6, 2e-6, 4e-6):
                plus, minus = (ks(d0 + s * delta * d0[j] * np.eye(len(d0))[j], 0)[0] for s in (1, -1))
                central[delta] = (plus - minus) / (2 * delta * d0[j])
            rich12 = (4 * central[1e-6] - central[2e-6]) / 3
            rich24 = (4 * central[2e-6] - central[4e-6]) / 3
            scale = np.abs(rich12).max()
            error = lambda fd: f'{np.abs(dks[j] - fd).max() / scale:.2e}'
            rows.append([substeps, f'{j} ({scene.design[j].name})', *(error(central[d]) for d in (1e-6, 2e-6, 4e-6)),
                         error(rich12), error(rich24)])
            print(f'  column {j}: done', flush=True)
    report.line(f'{a.scene}: coupled KS gradients to {a.end_time:g} s against central differences, per hydraulic '
                f'substep count (max |∇KS_j − FD| / max |FD|)')
    report.table(['substeps', 'column', 'δ = 1e-6 d', '2e-6 d', '4e-6 d', 'Richardson (1, 2)', 'Richardson (2, 4)'],
                 rows)
    report.write()


COMMANDS = {
    'overhead': (overhead_arguments, overhead),
    'bad-input': (bad_input_arguments, bad_input),
    'hosts': (hosts_arguments, hosts),
    'hydraulics-cost': (hydraulics_cost_arguments, hydraulics_cost),
    'hydraulics-work-precision': (hydraulics_work_precision_arguments, hydraulics_work_precision),
    'cosim-work-precision': (cosim_work_precision_arguments, cosim_work_precision),
    'split': (split_arguments, split),
    'substep-gradients': (substep_gradients_arguments, substep_gradients),
}

if __name__ == '__main__':
    H.cli(__doc__, COMMANDS)
