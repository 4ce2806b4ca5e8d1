"""A host that exits with FMU instances open, or after a refused start, exits cleanly (issue 26, item 6).

A fresh interpreter (its own TMPDIR) opens the hydraulic FMU through `driver.fmu_slave.FmuSlave`
three times: one instance initialised and never freed by the script, one whose initialisation
fails (an unknown CoolProp fluid, refused at fmi2ExitInitializationMode, the instance never
freed), one whose start value is refused at fmi2SetReal (the constructor raises).  Before the
host freed its open instances at exit, the first two kept CoolProp's AbstractState alive into
the interpreter's teardown and nanobind printed "leaked 1 instances ... 175 functions" on
stderr.  Checked: the refusals are reported, stderr is empty, and no unpacked FMU is left in
the TMPDIR.
"""
import os
import subprocess
import sys
from pathlib import Path

from driver.fmus import build_pair

ROOT = Path(__file__).resolve().parent.parent

HOST = '''
import sys
from driver.fmu_slave import CoSimulationError, FmuSlave, hydraulic_ports
inputs, outputs = hydraulic_ports(0)
start = {'initial_force_balance': False}
kept = FmuSlave(sys.argv[1], 'kept', inputs, outputs, start)
kept.exit_init()
failed = FmuSlave(sys.argv[1], 'failed', inputs, outputs, dict(start, fluid='NoSuchFluid'))
try:
    failed.exit_init()
except CoSimulationError as err:
    print('refused:', str(err).splitlines()[0])
try:
    FmuSlave(sys.argv[1], 'refused', inputs, outputs, dict(start, temperature=float('nan')))
except CoSimulationError as err:
    print('refused:', str(err).splitlines()[0])
'''


def test_no_leak_noise_and_no_unpacked_fmu_at_host_exit(tmp_path):
    hydraulic, _ = build_pair(ROOT / 'models' / 'lever_cylinder.toml')
    env = dict(os.environ, TMPDIR=str(tmp_path), PYTHONPATH=f'{ROOT}:{ROOT / "fmu_src"}')
    run = subprocess.run([sys.executable, '-c', HOST, str(hydraulic)], capture_output=True, text=True, env=env,
                         cwd=tmp_path, timeout=300)
    assert run.returncode == 0, run.stderr[-3000:]
    assert run.stdout.splitlines() == [
        "refused: FMU 'failed': fmi2ExitInitializationMode returned Error at t = 0 s; FMU log:",
        "refused: FMU 'refused': fmi2SetReal returned Error at t = 0 s; FMU log:"]
    assert run.stderr == ''
    assert sorted(p.name for p in tmp_path.iterdir()) == []
