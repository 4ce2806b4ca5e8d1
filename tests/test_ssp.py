"""The exported SSP file of the coupled pair (driver/ssp.py) in three SSP hosts, libcosimpy (OSP's
libcosim), ecospy (Ecos) and fmpy.ssp: the file alone sets the valve command, the step and the
connections.  libcosimpy and ecospy run the master's stabilised Jacobi scheme with one difference:
they stabilise the first step too, with the cylinder's initial interface Jacobian, where
driver.master.cosimulate holds the force.  With that first step (`FirstStepStabilised`) the master
gives the hosts' stroke and force histories to round-off, and the two hosts agree to round-off.
ecospy told no parameter set runs the same: the FMU copies in the file start at the system's
values.  fmpy.ssp starts every connector at 0 and steps before it passes any output on, so each
FMU's first step sees zero inputs (`FirstInputsZero`): the lever then fails, and the FMUs say so
with the mechanism's Discard at the step where the master with those first inputs fails too."""
import io
import json
import os
import re
import subprocess
import sys
from pathlib import Path
import textwrap
import zipfile
from xml.etree.ElementTree import fromstring

import numpy as np
import pytest

from driver.fmu_slave import CoSimulationError, close_all, open_pair
from driver.fmus import build_pair
from driver.master import cosimulate
from driver.ssp import PARAMETER_SET, SSD, SSV, write_ssp

ROOT = Path(__file__).resolve().parents[1]          # the checkout

#: the module's tests share an expensive fixture: one worker runs them all (pytest -n 2 --dist loadgroup)
pytestmark = pytest.mark.xdist_group('ssp_hosts')

H, T, VALVE = 4e-3, 0.1, 0.8

HOSTS = {
    'libcosimpy': """
        import libcosimpy.CosimExecution as lc
        from libcosimpy.CosimObserver import CosimObserver
        ex = lc.CosimExecution.from_ssp_file(ssp_path=SSP, step_size=int(H * 1e9))
        obs = CosimObserver.create_last_value()
        ex.add_observer(observer=obs)
        index = {s.name.decode(): s.index for s in ex.slave_infos()}
        refs = {s: {v.name.decode(): v.reference for v in ex.slave_variables(i)} for s, i in index.items()}
        def get(slave, name):
            return obs.last_real_values(index[slave], [refs[slave][name]])[0]
        step = ex.step
        """,
    'ecospy': """
        from ecospy import EcosSimulation
        sim = EcosSimulation(ssp_path=SSP, step_size=H)
        assert sim.init(parameter_set=PARAMETER_SET)
        def get(slave, name):
            return sim.get_real(f'{slave}::{name}')
        step = sim.step
        """,
    'ecospy, no parameter set': """
        from ecospy import EcosSimulation
        sim = EcosSimulation(ssp_path=SSP, step_size=H)
        assert sim.init()
        def get(slave, name):
            return sim.get_real(f'{slave}::{name}')
        step = sim.step
        """,
}
# per step: the gains at t_n as the host shows them before the step (libcosimpy observes nothing
# before its first step: row 0 is 0 there), then stroke, force and valve command after the step
RECORD = """
    rows = []
    for n in range(round(T / H)):
        gains = [get('hydraulics', 'dforce_dstroke'), get('hydraulics', 'dforce_dvelocity')]
        step()
        rows.append(gains + [get('mechanism', 'stroke'), get('hydraulics', 'force'), get('hydraulics', 'valve_command')])
    print('ROWS', json.dumps(rows), flush=True)
    """


@pytest.fixture(scope='module')
def ssp(tmp_path_factory):
    pair = build_pair(ROOT / 'models' / 'lever_cylinder.toml')
    return pair, write_ssp(tmp_path_factory.mktemp('ssp') / 'lever_cylinder.ssp', 'lever_cylinder', pair[1],
                           pair[0], {'hydraulics.valve_command': VALVE}, H, T)


class HostFirstInputs:
    """A slave whose first `calls` input vectors are replaced by `first_inputs(values)`: what a host gives
    an FMU where driver.master.cosimulate gives it something else; all else passes through."""

    def __init__(self, slave, calls=1):
        self.slave, self.calls = slave, calls
        self.monitors, self.n_coupling = slave.monitors, slave.n_coupling

    def exit_init(self):
        return self.slave.exit_init()

    def set(self, values):
        if self.calls:
            values = self.first_inputs(values)
            self.calls -= 1
        self.slave.set(values)

    def step(self, t, h):
        self.slave.step(t, h)

    def get(self):
        return self.slave.get()


class FirstStepStabilised(HostFirstInputs):
    """The mechanism slave, given in its first step the gains an SSP host connects from the start: the
    cylinder's initial dforce_dstroke, dforce_dvelocity (cosimulate holds them at 0 there)."""

    def __init__(self, mechanism, hydraulics):
        super().__init__(mechanism)
        self.hydraulics = hydraulics

    def first_inputs(self, values):
        return np.concatenate([values[:1], self.hydraulics.get()[1:3]])       # k = 0: [F, K, D]


class FirstInputsZero(HostFirstInputs):
    """A slave whose first `calls` input vectors are zero but for the inputs `kept` (fmpy.ssp: its connectors
    start at 0, it sets no input before initialisation, and it passes the outputs on only after every FMU has
    stepped; cosimulate sets the cylinder's inputs before its initialisation and before its first step, the
    mechanism's before its first step)."""

    def __init__(self, slave, kept=(), calls=1):
        super().__init__(slave, calls)
        self.kept = kept

    def first_inputs(self, values):
        return np.array([v if i in self.kept else 0.0 for i, v in enumerate(values)])


def run_host(host, path):
    """The SSP in `host`, in a fresh interpreter (a host is one process): per step the gains it used,
    then stroke [m], force [N] and valve command after the step."""
    code = (f"import json\nSSP, H, T, PARAMETER_SET = {str(path)!r}, {H!r}, {T!r}, {PARAMETER_SET!r}\n"
            + textwrap.dedent(HOSTS[host]) + textwrap.dedent(RECORD))
    out = subprocess.run([sys.executable, '-c', code], capture_output=True, text=True, timeout=600, cwd=ROOT,
                         env=dict(os.environ, PYTHONPATH=f"{ROOT}{os.pathsep}{ROOT / 'fmu_src'}"))
    assert out.returncode == 0, out.stderr[-3000:]
    line = next(l for l in out.stdout.splitlines() if l.startswith('ROWS '))       # the host logs to stdout too
    return np.array(json.loads(line.removeprefix('ROWS ')))


def test_ssp_names_the_scene_and_carries_its_settings(ssp):
    _, path = ssp
    with zipfile.ZipFile(path) as z:
        root = fromstring(z.read('SystemStructure.ssd'))
        assert {'resources/mechanism.fmu', 'resources/hydraulics.fmu'} <= set(z.namelist())
    ns = {'ssd': SSD, 'ssv': SSV}
    assert root.get('name') == 'lever_cylinder' and root.find('ssd:System', ns).get('name') == 'lever_cylinder'
    sets = root.findall('.//ssv:ParameterSet', ns)
    assert {s.get('name') for s in sets} == {PARAMETER_SET}
    valve = root.find(".//ssd:Component[@name='hydraulics']//ssv:Parameter[@name='valve_command']/ssv:Real", ns)
    assert float(valve.get('value')) == VALVE
    assert float(root.find('ssd:DefaultExperiment', ns).get('stopTime')) == T
    # the FMU copies start at the system's values: resources/start_values.json and their modelDescription
    with zipfile.ZipFile(path) as z, zipfile.ZipFile(io.BytesIO(z.read('resources/hydraulics.fmu'))) as fmu:
        assert json.loads(fmu.read('resources/start_values.json')) == {'valve_command': VALVE}
        md = fromstring(fmu.read('modelDescription.xml'))
    start = next(v for v in md.iter('ScalarVariable') if v.get('name') == 'valve_command').find('Real').get('start')
    assert float(start) == VALVE


@pytest.fixture(scope='module')
def runs(ssp):
    return {host: run_host(host, ssp[1]) for host in HOSTS}


def test_ssp_in_ecospy_is_the_masters_jacobi_coupling(ssp, runs):
    pair, rows = ssp[0], runs['ecospy']
    assert np.all(rows[:, 4] == VALVE)                      # the valve command of the file, not the FMU default
    mechanism, hydraulics = open_pair(*pair, 0)
    try:
        mine = cosimulate(FirstStepStabilised(mechanism, hydraulics), hydraulics, H, T, 0, lambda t: VALVE,
                          scheme='jacobi', stabilise=True)
    finally:
        mechanism.close()
        hydraulics.close()
    assert np.ptp(mine.stroke) > 1e-3                         # the lever moves
    np.testing.assert_allclose(rows[1:, :2], mine.gains[1:], rtol=1e-9)    # the gains the host used
    np.testing.assert_allclose(rows[:, 2], mine.stroke[1:], rtol=0, atol=1e-12)
    np.testing.assert_allclose(rows[:, 3], mine.force[1:], rtol=0, atol=1e-9 * np.abs(mine.force).max())


def test_ssp_in_ecospy_without_a_parameter_set_runs_the_systems_start_values(runs):
    plain, ecos = runs['ecospy, no parameter set'], runs['ecospy']
    assert np.all(plain[:, 4] == VALVE)                     # the FMU copy's start value, not the FMU's own 0
    np.testing.assert_array_equal(plain, ecos)


def test_ssp_in_fmpy_fails_with_the_discard_the_master_meets_with_its_first_inputs(ssp):
    """fmpy.ssp (simulate_ssp: zero connectors, outputs passed on after all FMUs stepped) on the file: the
    Discard of the same FMU at the same communication point as the master's Jacobi coupling with fmpy's first
    inputs (`FirstInputsZero`: force and gains 0; stroke and velocity 0 at the cylinder's initialisation and first
    step, the valve as set).  (Which FMU gives up first on that run is incidental: the hydraulics since their
    Newton iterations on the expanded equation of state, at 0.056 s with 58 Pa in chamber A; before, the
    mechanism at 0.069 s, its lever bent by 21 %.)"""
    pair, path = ssp
    mechanism, hydraulics = open_pair(*pair, 0)
    try:
        with pytest.raises(CoSimulationError, match=r"FMU '(mechanism|hydraulics)': fmi2DoStep returned Discard") \
                as failure:
            cosimulate(FirstInputsZero(mechanism), FirstInputsZero(hydraulics, kept=(2,), calls=2), H, T, 0,
                       lambda t: VALVE, scheme='jacobi', stabilise=True)
    finally:
        close_all((mechanism, hydraulics))
    failed_fmu, failed_at = re.search(r"FMU '(\w+)': fmi2DoStep returned Discard at t = ([\d.]+) s",
                                      str(failure.value)).groups()
    code = textwrap.dedent(f"""
        from fmpy.fmi1 import FMICallException
        from fmpy.ssp.simulation import simulate_ssp
        import fmpy.ssp.simulation as s
        steps = []
        do_step = s.do_step
        s.do_step = lambda component, time, size: (steps.append((component.name, time)), do_step(component, time, size))
        try:
            simulate_ssp({str(path)!r}, stop_time={T!r}, step_size={H!r})
        except FMICallException as err:
            print('FAILED', steps[-1][0], repr(steps[-1][1]), err.function, err.status)
        """)
    out = subprocess.run([sys.executable, '-c', code], capture_output=True, text=True, timeout=600, cwd=ROOT)
    line = next(l for l in out.stdout.splitlines() if l.startswith('FAILED '))
    component, time, function, status = line.split()[1:]
    assert (component, function, int(status)) == (failed_fmu, 'fmi2DoStep', 2)
    assert abs(float(time) - float(failed_at)) < 1e-9, (time, failed_at)


def test_ssp_in_libcosimpy_equals_ecospy(runs):
    osp, ecos = runs['libcosimpy'], runs['ecospy']
    assert np.all(osp[:, 4] == VALVE)
    np.testing.assert_allclose(osp[1:, :2], ecos[1:, :2], rtol=1e-9)             # the gains both used
    np.testing.assert_allclose(osp[:, 2], ecos[:, 2], rtol=0, atol=1e-12)
    np.testing.assert_allclose(osp[:, 3], ecos[:, 3], rtol=0, atol=1e-9 * np.abs(ecos[:, 3]).max())
