"""The FMU boundary of both FMUs as built by build.py (corrected pythonfmu wrapper, fmu_boundary.CheckedSlave):
a quick bad-input sweep in child processes, the strict FMI 2.0 items, transactional steps and FMU state that
reproduce the continuation bit for bit, free after a failed initialisation, and the instantiate/free leak.

Every host runs in a child process (`in_child`): a crash of the host is a failed test, not a lost session.
"""
import json
import os
import subprocess
import sys
import textwrap
from pathlib import Path

import pytest
from fmpy import read_model_description

from benchmarks.fmu_bad_input_sweep import QUICK, cases, classify, run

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


def in_child(code, timeout=600):
    """Run PRELUDE + code in a fresh interpreter without the repository on the path; its last stdout line is JSON."""
    env = {k: v for k, v in os.environ.items() if k != "PYTHONPATH"}
    out = subprocess.run([sys.executable, "-c", PRELUDE + textwrap.dedent(code)], capture_output=True, text=True,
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
