"""The exported SSP file of the coupled pair (driver/ssp.py) in two independent SSP hosts,
libcosimpy (OSP's libcosim) and ecospy (Ecos): the file alone sets the valve command, the step
and the connections.  Both hosts run the master's stabilised Jacobi scheme with one
difference: they stabilise the first step too, with the cylinder's initial interface Jacobian,
where driver.master.cosimulate holds the force.  With that first step (`FirstStepStabilised`)
the master gives the hosts' stroke and force histories to round-off, and the two hosts agree
to round-off."""
import json
import os
import subprocess
import sys
import textwrap
import zipfile
from xml.etree.ElementTree import fromstring

import numpy as np
import pytest

from driver.fmu_slave import open_pair
from driver.fmus import ROOT, build_pair
from driver.master import cosimulate
from driver.ssp import PARAMETER_SET, SSD, SSV, write_ssp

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


class FirstStepStabilised:
    """The mechanism slave, given in its first step the gains an SSP host connects from the start: the
    cylinder's initial dforce_dstroke, dforce_dvelocity (cosimulate holds them at 0 there)."""

    def __init__(self, mechanism, hydraulics):
        self.slave, self.hydraulics, self.first = mechanism, hydraulics, True
        self.monitors, self.n_coupling = mechanism.monitors, mechanism.n_coupling

    def exit_init(self):
        return self.slave.exit_init()

    def set(self, values):
        if self.first:
            values = np.concatenate([values[:1], self.hydraulics.get()[1:3]])       # k = 0: [F, K, D]
            self.first = False
        self.slave.set(values)

    def step(self, t, h):
        self.slave.step(t, h)

    def get(self):
        return self.slave.get()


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


def test_ssp_in_libcosimpy_equals_ecospy(runs):
    osp, ecos = runs['libcosimpy'], runs['ecospy']
    assert np.all(osp[:, 4] == VALVE)
    np.testing.assert_allclose(osp[1:, :2], ecos[1:, :2], rtol=1e-9)             # the gains both used
    np.testing.assert_allclose(osp[:, 2], ecos[:, 2], rtol=0, atol=1e-12)
    np.testing.assert_allclose(osp[:, 3], ecos[:, 3], rtol=0, atol=1e-9 * np.abs(ecos[:, 3]).max())
