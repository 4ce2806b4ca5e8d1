"""Bad-input sweep over every parameter and input of an FMU, as an FMI host would try it.

    python benchmarks/fmu_bad_input_sweep.py [--fmu FILE ...] [--before DIR] [--fresh] [--quick] [--only REGEX]

Each case sets one variable to one bad value (Real: NaN, ±inf, 0, -1, ±1e300; Integer: 0,
-1, ±2^31-1; String: '', an unknown name; Boolean: false, true) in a new instance: a
parameter before fmi2ExitInitializationMode, an input after it; then two doSteps of the
default experiment's step, all outputs read, terminate, free.  Cases run in child
processes (fmpy's FMU2Slave), by default several per process; a crash or a hang (no
answer within ``--timeout`` s) ends that child and is the outcome of its case; the next
case starts in a new process.  ``--fresh`` runs every case in its own process, forked from
the child after it has imported the libraries the FMUs use (``PRELOAD``): the FMU's wrapper,
its modules and its instance are new in each case's process.

Outcome classes:

* ``accepted``     every call OK and every output finite (a legal value);
* ``refused``      Error or Discard with an Error/Discard log line naming the variable
                   and the value;
* ``unnamed``      Error or Discard, but no log line names the variable and the value;
* ``NaN with OK``  every call OK, but an output is NaN or infinite;
* ``Fatal``, ``crash``, ``hang``.

Prints one table of counts per class and FMU; with ``--before DIR`` (FMUs built by the
main branch, ``python3 /work/main/build.py --dest DIR``) the same table for those first.
The quick subset (``--quick``: one bad value per type and variable kind) is what
tests/test_fmu_boundary.py runs.
"""
from __future__ import annotations

import argparse
import json
import math
import os
import re
import select
import subprocess
import sys
import textwrap
import time
from collections import Counter
from pathlib import Path

from fmpy import read_model_description

ROOT = Path(__file__).resolve().parents[1]
BAD = {"Real": [math.nan, math.inf, -math.inf, 0.0, -1.0, 1e300, -1e300],
       "Integer": [0, -1, 2147483647, -2147483647],
       "String": ["", "no_such_thing"],
       "Boolean": [False, True]}
QUICK = {"Real": [math.nan, 1e300], "Integer": [2147483647], "String": ["no_such_thing"], "Boolean": [False]}
CLASSES = ("accepted", "refused", "unnamed", "NaN with OK", "Fatal", "crash", "hang")

#: imported by the child before it forks a process per case (``--fresh``), so that each case starts warm: the
#: libraries the two FMUs import (the FMU's own modules, its wrapper and its instance are loaded in the case's process)
PRELOAD = ("numpy", "scipy.linalg", "scipy.sparse.linalg", "scipy.special", "CoolProp.CoolProp")

#: run by each child: cases as JSON lines on stdin, one JSON result line per case on stdout; with argv[2] = TIMEOUT
#: each case runs in a process forked for it, and the child reports its crash (a signal) or hang (killed after
#: TIMEOUT s) as the outcome of the case
CHILD = textwrap.dedent(r"""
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


def cases(fmu, values=BAD, only=None):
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


def _env():
    return dict(os.environ, PYTHONPATH="")      # the FMU imports its own bundled packages


def run(fmu, todo, fresh=False, timeout=120.0, progress=False):
    """Results of the cases ``todo`` on ``fmu`` (list of dicts; see CHILD), children as in the module doc."""
    results = []
    todo = list(todo)
    fork = [repr(timeout)] if fresh else []
    answer_within = timeout + 60.0 if fresh else timeout      # a forked case is timed by the child itself
    while todo:
        child = subprocess.Popen([sys.executable, "-c", CHILD, str(fmu), *fork], stdin=subprocess.PIPE,
                                 stdout=subprocess.PIPE, stderr=subprocess.DEVNULL, text=True, env=_env())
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


def table(title, counts):
    """Counts per class and FMU."""
    names = list(counts)
    rows = [f"{title}", f"{'class':<14}" + "".join(f"{n:>20}" for n in names)]
    for c in CLASSES:
        rows.append(f"{c:<14}" + "".join(f"{counts[n][c]:>20}" for n in names))
    rows.append(f"{'cases':<14}" + "".join(f"{sum(counts[n].values()):>20}" for n in names))
    return "\n".join(rows)


def sweep(fmus, values, fresh, timeout, progress=False, only=None):
    counts, worst = {}, {}
    for fmu in fmus:
        t0 = time.perf_counter()
        results = run(fmu, cases(fmu, values, only), fresh, timeout, progress)
        classes = [classify(r) for r in results]
        counts[Path(fmu).stem] = Counter(classes)
        worst[Path(fmu).stem] = [(r["name"], r["value"], c) for r, c in zip(results, classes)
                                 if c not in ("accepted", "refused")][:12]
        print(f"{fmu}: {len(results)} cases in {time.perf_counter() - t0:.0f} s", file=sys.stderr)
    return counts, worst


def main(argv=None):
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--fmu", nargs="*", type=Path,
                        default=[ROOT / "build" / "HydraulicCylinder.fmu", ROOT / "build" / "FlexibleMechanism.fmu"])
    parser.add_argument("--before", type=Path, help="folder with the main branch's build of the same FMUs")
    parser.add_argument("--fresh", action="store_true", help="one process per case")
    parser.add_argument("--quick", action="store_true", help="the quick subset of bad values")
    parser.add_argument("--progress", action="store_true", help="one line per case on stderr")
    parser.add_argument("--only", help="only the variables whose name matches this regular expression")
    parser.add_argument("--timeout", type=float, default=120.0, help="seconds without answer that count as a hang")
    args = parser.parse_args(argv)
    values = QUICK if args.quick else BAD
    for title, fmus in ((f"before ({args.before})", [args.before / f.name for f in args.fmu]) if args.before else
                        (None, None), ("after (this build)", args.fmu)):
        if fmus is None:
            continue
        counts, worst = sweep(fmus, values, args.fresh, args.timeout, args.progress, args.only)
        print(table(title, counts))
        for name, examples in worst.items():
            for example in examples:
                print(f"  {name}: {example[0]} = {example[1]!r} -> {example[2]}")
        print()
    return 0


if __name__ == "__main__":
    sys.exit(main())
