"""The exported SSP file of the coupled pair (driver/ssp.py) in three SSP hosts, libcosimpy (OSP's
libcosim), ecospy (Ecos) and fmpy.ssp: the file alone sets the valve command, the step, the
connections and what each design direction means.

libcosimpy and ecospy run the master's stabilised Jacobi scheme with one difference: they stabilise
the first step too, with the cylinder's initial interface Jacobian, where driver.master.cosimulate
holds the force.  With that first step (`FirstStepStabilised`) the master gives the hosts' stroke and
force histories to round-off, and the two hosts agree to round-off.  The file connects every tangent
too, the gains' included, so the hosts compute design gradients: on lever_cylinder (0.1 s, valve 0.8)
and on the coarse weir (valve 1 from the start, the first 0.2 s of its 2.4 s cycle: 10 communication
steps of 20 ms, 8 mechanism substeps each, to keep the suite short; at H = h = 2.5 ms the uncorrected
Jacobi run of the weir goes unstable within 0.2 s, and the central differences with it) the stroke, force, mass and KS tangents of each host equal
the master's Jacobi run to 1e-9, and central differences of the host's own runs (the design moved in
the file's parameter set) to 1e-6: every design variable of the lever, and on the weir the direction
that moves all 8 variables at once (p_j = ±d0_j, as tests/test_optimize.py), which a wrong column
would show.  ecospy told no parameter set runs the same: the FMU copies in the file start at the
system's values.  fmpy.ssp starts every connector at 0 and steps before it passes any output on, so
each FMU's first step sees zero inputs (`FirstInputsZero`): the lever then fails, and the FMUs say
so with the Discard at the step where the master with those first inputs fails too."""
import io
import json
import os
import re
import subprocess
import sys
from pathlib import Path
import textwrap
import warnings
import zipfile
from dataclasses import dataclass
from xml.etree.ElementTree import fromstring, tostring

import numpy as np
import pytest
from fmpy import read_model_description

from driver.fmu_slave import CoSimulationError, close_all, open_pair
from driver.fmus import build_pair
from driver.master import CouplingDivergedError, CouplingWarning, cosimulate
from driver.ssp import PARAMETER_SET, SSD, SSV, connections, direction_parameters, write_ssp

ROOT = Path(__file__).resolve().parents[1]          # the checkout

#: the module's tests share expensive fixtures: one worker runs them all (pytest -n 2 --dist loadgroup)
pytestmark = pytest.mark.xdist_group('ssp_hosts')

#: Newton tolerances at the round-off floor, so that central differences resolve 1e-6 (tests/test_master.py)
TIGHT = {'mechanism.solver.newton_tol': 1e-14, 'hydraulics.newton_tolerance': 1e-13}


@dataclass
class Case:
    """A coupled scene exported to SSP: step H [s], end time T [s], constant valve command, start values, and
    `directions(d0)` = {label: (p, δ)}: the FD directions p at the design d0 and their steps (design d0 ± δ p)."""
    scene: str
    H: float
    T: float
    valve: float
    start: dict
    directions: object

    @property
    def scene_file(self):
        return ROOT / 'models' / f'{self.scene}.toml'


def each_variable(d0):
    """p = d0_j e_j for each design variable of the lever, δ = 1e-5 but 3e-6 for outer_h (j = 2).  Measured with
    the master's Jacobi run (0.08 s): at δ = 1e-5 the truncation error of outer_h is 3.9e-6 (at 3e-6: 3.3e-7), at
    δ = 3e-6 the round-off of inner_b's small stroke sensitivity up to 1.3e-6 (at 1e-5: 8.8e-8)."""
    return {f'd{j}': (d0 * np.eye(len(d0))[j], 3e-6 if j == 2 else 1e-5) for j in range(len(d0))}


def mixed(d0):
    """p_j = (−1)^j d0_j: every variable at once; δ = 2e-6 (tests/test_optimize.py: the KS with ρ = 100 is
    strongly curved)."""
    return {'mixed': (d0 * (-1.0) ** np.arange(len(d0)), 2e-6)}


LEVER = Case('lever_cylinder', 4e-3, 0.08, 0.8, {}, each_variable)
WEIR = Case('tyrolean_weir_coarse', 20e-3, 0.2, 1.0, {'hydraulics.initial_pressure_a': 7.1e5}, mixed)

HOSTS = {
    'libcosimpy': """
        import libcosimpy.CosimExecution as lc
        from libcosimpy.CosimObserver import CosimObserver
        def open_system(path, H, parameter_set):
            assert parameter_set == PARAMETER_SET               # libcosimpy applies the components' sets
            ex = lc.CosimExecution.from_ssp_file(ssp_path=path, step_size=int(H * 1e9))
            obs = CosimObserver.create_last_value()
            ex.add_observer(observer=obs)
            index = {s.name.decode(): s.index for s in ex.slave_infos()}
            refs = {s: {v.name.decode(): v.reference for v in ex.slave_variables(i)} for s, i in index.items()}
            def get(slave, names):
                return list(obs.last_real_values(index[slave], [refs[slave][n] for n in names]))
            return get, ex.step, lambda: None
        """,
    'ecospy': """
        from ecospy import EcosSimulation
        def open_system(path, H, parameter_set):
            sim = EcosSimulation(ssp_path=path, step_size=H)
            assert sim.init(parameter_set=parameter_set) if parameter_set else sim.init()
            def get(slave, names):
                return [sim.get_real(f'{slave}::{n}') for n in names]
            return get, sim.step, lambda: (sim.terminate(), sim.free())
        """,
}
# per job (file, H, T, parameter set, variables) and step: the gains at t_n as the host shows them before the
# step (libcosimpy observes nothing before its first step: row 0 is 0 there), then the histories after the step;
# at the end, the responses
RECORD = """
    results = []
    for path, H, T, parameter_set, mechanism_history, hydraulic_history, responses in JOBS:
        get, step, close = open_system(path, H, parameter_set)
        rows = []
        for n in range(round(T / H)):
            gains = get('hydraulics', ['dforce_dstroke', 'dforce_dvelocity'])
            step()
            rows.append(gains + get('mechanism', mechanism_history) + get('hydraulics', hydraulic_history))
        results.append(dict(rows=rows, final=get('mechanism', responses)))
        close()
    print('RESULTS', json.dumps(results), flush=True)
    """


@dataclass
class Responses:
    """The mechanism's final mass [kg] and KS of every element with their tangents (k,), (k, n_elements)."""
    mass: float
    mass_tangent: np.ndarray
    ks: np.ndarray
    ks_tangent: np.ndarray


@dataclass
class HostRun(Responses):
    """One run of an SSP file: its Responses, and per step the gains used (N, 2), stroke (N,), force (N,),
    valve command (N,), the stroke and force tangents (N, k)."""
    gains: np.ndarray = None
    stroke: np.ndarray = None
    force: np.ndarray = None
    valve: np.ndarray = None
    stroke_tangent: np.ndarray = None
    force_tangent: np.ndarray = None


class Layout:
    """The variables a test reads, from the mechanism FMU's modelDescription: its design variables (k
    directions, d0 = their start values), the KS outputs of its elements."""

    def __init__(self, mechanism_fmu):
        variables = read_model_description(mechanism_fmu).modelVariables
        design = [v for v in variables if v.name.startswith('design.')]
        self.k, self.names = len(design), [v.name.removeprefix('design.') for v in design]
        self.d0 = np.array([max(float(v.start), float(v.min) * (1.0 + 1e-5)) for v in design])    # FD inside bounds
        self.ks = [v.name for v in variables if re.fullmatch(r'ks_\w+\[\d+\]', v.name)]
        tangents = lambda name: [f'{name}_tangent[{i}]' for i in range(self.k)]
        self.mechanism_history = ['stroke'] + tangents('stroke')
        self.hydraulic_history = ['force'] + tangents('force') + ['valve_command']
        self.responses = (['mass'] + tangents('mass') + self.ks
                          + [name.replace('[', '_tangent[').replace(']', f',{i}]') for i in range(self.k) for name in self.ks])

    def responses_of(self, final):
        """Responses from the values of `responses`, in that order."""
        k, ne = self.k, len(self.ks)
        return final[0], final[1:1 + k], final[1 + k:1 + k + ne], final[1 + k + ne:].reshape(k, ne)

    def host_run(self, result):
        rows, k = np.array(result['rows']), self.k
        return HostRun(*self.responses_of(np.array(result['final'])), gains=rows[:, :2], stroke=rows[:, 2],
                       force=rows[:, 3 + k], valve=rows[:, -1], stroke_tangent=rows[:, 3:3 + k],
                       force_tangent=rows[:, 4 + k:4 + 2 * k])


def design_start(layout, design):
    return {f'mechanism.design.{n}': float(x) for n, x in zip(layout.names, design)}


def run_host(host, jobs):
    """SSP files one after another in `host`, in a fresh interpreter (a host is one process; its start-up, some
    10 s, is paid once): `jobs` = [(Exported, label, parameter set or None)]; their HostRuns in that order."""
    rows = [(str(e.paths[label]), e.case.H, e.case.T, parameter_set, e.layout.mechanism_history,
             e.layout.hydraulic_history, e.layout.responses) for e, label, parameter_set in jobs]
    code = (f"import json\nJOBS, PARAMETER_SET = {rows!r}, {PARAMETER_SET!r}\n"
            + textwrap.dedent(HOSTS[host]) + textwrap.dedent(RECORD))
    out = subprocess.run([sys.executable, '-c', code], capture_output=True, text=True, timeout=900, cwd=ROOT,
                         env=dict(os.environ, PYTHONPATH=f"{ROOT}{os.pathsep}{ROOT / 'fmu_src'}"))
    assert out.returncode == 0, out.stderr[-3000:]
    line = next(l for l in out.stdout.splitlines() if l.startswith('RESULTS '))      # the host logs to stdout too
    return [e.layout.host_run(r) for (e, _, _), r in zip(jobs, json.loads(line.removeprefix('RESULTS ')))]


class Exported:
    """A case's FMU pair, its layout, and SSP files at d0 and at d0 ± δ p for each FD direction p."""

    def __init__(self, case, folder):
        self.case, self.pair = case, build_pair(case.scene_file)
        self.layout = Layout(self.pair[1])
        self.directions = case.directions(self.layout.d0)          # {label: (p, δ)}
        designs = {'nominal': self.layout.d0} | {
            f'{label} {sign:+d}': self.layout.d0 + sign * delta * p
            for label, (p, delta) in self.directions.items() for sign in (1, -1)}
        self.paths = {label: self.write(folder / f"{case.scene}_{label.replace(' ', '_')}.ssp", design)
                      for label, design in designs.items()}

    def start(self, design):
        return dict(TIGHT, **{'hydraulics.valve_command': self.case.valve}, **self.case.start,
                    **design_start(self.layout, design))

    def write(self, path, design):
        return write_ssp(path, self.case.scene, self.pair[1], self.pair[0], self.start(design), self.case.H, self.case.T)

    def master_jacobi(self):
        """driver.master.cosimulate's stabilised Jacobi run with the hosts' first step, and its responses."""
        prefixed = lambda component: {k.removeprefix(component): v for k, v in
                                      (direction_parameters(8, self.layout.k) | self.start(self.layout.d0)).items()
                                      if k.startswith(component)}
        mechanism, hydraulics = open_pair(*self.pair, self.layout.k, prefixed('mechanism.'), prefixed('hydraulics.'))
        try:
            result = cosimulate(FirstStepStabilised(mechanism, hydraulics, self.layout.k), hydraulics, self.case.H,
                                self.case.T, self.layout.k, lambda t: self.case.valve, scheme='jacobi', stabilise=True)
            final = mechanism.read(self.layout.responses)
        finally:
            close_all((mechanism, hydraulics))
        return result, Responses(*self.layout.responses_of(final))


@pytest.fixture(scope='module')
def lever(tmp_path_factory):
    return Exported(LEVER, tmp_path_factory.mktemp('ssp'))


@pytest.fixture(scope='module')
def weir(tmp_path_factory):
    return Exported(WEIR, tmp_path_factory.mktemp('ssp_weir'))


class HostFirstInputs:
    """A slave whose first `calls` input vectors are replaced by `first_inputs(values)`: what a host gives
    an FMU where driver.master.cosimulate gives it something else; all else passes through."""

    def __init__(self, slave, calls=1):
        self.slave, self.calls = slave, calls

    def __getattr__(self, name):
        return getattr(self.slave, name)

    def set(self, values):
        if self.calls:
            values = self.first_inputs(values)
            self.calls -= 1
        self.slave.set(values)


class FirstStepStabilised(HostFirstInputs):
    """The mechanism slave (k directions), given in its first step the gains an SSP host connects from the
    start: the cylinder's initial dforce_dstroke, dforce_dvelocity and their tangents (cosimulate holds
    them at 0 there)."""

    def __init__(self, mechanism, hydraulics, k=0):
        super().__init__(mechanism)
        self.hydraulics, self.k = hydraulics, k

    def first_inputs(self, values):
        k = self.k                                          # [F, ∇F, K, D, ∇K, ∇D, ρ, ∇ρ] at k = 0
        return np.concatenate([values[:1 + k], self.hydraulics.get()[1 + k:3 + 3 * k], values[3 + 3 * k:]])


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


def test_ssp_names_the_scene_and_carries_its_settings_and_directions(lever):
    path = lever.paths['nominal']
    with zipfile.ZipFile(path) as z:
        root = fromstring(z.read('SystemStructure.ssd'))
        assert {'resources/mechanism.fmu', 'resources/hydraulics.fmu'} <= set(z.namelist())
    ns = {'ssd': SSD, 'ssv': SSV}
    assert root.get('name') == 'lever_cylinder' and root.find('ssd:System', ns).get('name') == 'lever_cylinder'
    sets = root.findall('.//ssv:ParameterSet', ns)
    assert {s.get('name') for s in sets} == {PARAMETER_SET}
    parameter = lambda component, name: root.find(
        f".//ssd:Component[@name='{component}']//ssv:Parameter[@name='{name}']/*", ns)
    assert float(parameter('hydraulics', 'valve_command').get('value')) == LEVER.valve
    assert parameter('mechanism', 'sensitivities').tag.endswith('Boolean')
    assert parameter('mechanism', 'sensitivities').get('value') == 'true'
    assert parameter('hydraulics', 'parameter_seed[7]').get('value') == ''
    assert [float(parameter('mechanism', f'seed[1,{j}]').get('value')) for j in range(3)] == [0.0, 1.0, 0.0]
    assert float(root.find('ssd:DefaultExperiment', ns).get('stopTime')) == LEVER.T
    # every tangent of the coupling is connected, the gains' included, each input once; not the valve command (a
    # parameter set value) nor the drift actuator_force_rate of the master's correction passes (0 without them)
    links = {(c.get('startElement'), c.get('startConnector'), c.get('endElement'), c.get('endConnector'))
             for c in root.iter(f'{{{SSD}}}Connection')}
    assert links == set(connections(8))
    assert ('hydraulics', 'dforce_dvelocity_tangent[7]', 'mechanism', 'actuator_force_dvelocity_tangent[7]') in links
    assert ('mechanism', 'velocity_tangent[7]', 'hydraulics', 'velocity_tangent[7]') in links
    ends = [(b, cb) for _, _, b, cb in links]
    inputs = {(component, v.name) for component, fmu in (('mechanism', lever.pair[1]), ('hydraulics', lever.pair[0]))
              for v in read_model_description(fmu).modelVariables if v.causality == 'input'}
    unfed = {('hydraulics', 'valve_command')} | {('mechanism', n) for _, n in inputs if n.startswith('actuator_force_rate')}
    assert len(ends) == len(set(ends)) and set(ends) == inputs - unfed        # the rate: the master's corrections
    # the FMU copies start at the system's values: resources/start_values.json and their modelDescription
    with zipfile.ZipFile(path) as z, zipfile.ZipFile(io.BytesIO(z.read('resources/hydraulics.fmu'))) as fmu:
        assert json.loads(fmu.read('resources/start_values.json'))['valve_command'] == LEVER.valve
        md = fromstring(fmu.read('modelDescription.xml'))
    start = next(v for v in md.iter('ScalarVariable') if v.get('name') == 'valve_command').find('Real').get('start')
    assert float(start) == LEVER.valve


def fewer_directions(fmu, ndir, path):
    """A copy of the FMU archive whose modelDescription declares the tangents of directions < ndir only: those of the
    others renamed `<name>_beyond[i]` (removing them would break the model structure's variable indices); read,
    never run."""
    with zipfile.ZipFile(fmu) as source, zipfile.ZipFile(path, 'w') as copy:
        for item in source.infolist():
            data = source.read(item)
            if item.filename == 'modelDescription.xml':
                md = fromstring(data)
                for v in md.iter('ScalarVariable'):
                    index = re.fullmatch(r'(\w+_tangent)\[(\d+)\]', v.get('name'))
                    if index and int(index[2]) >= ndir:
                        v.set('name', f'{index[1]}_beyond[{index[2]}]')
                data = tostring(md)
            copy.writestr(item, data)
    return path


def test_ssp_refuses_fmus_built_for_different_numbers_of_directions(lever, tmp_path):
    hydraulic = fewer_directions(lever.pair[0], 2, tmp_path / 'HydraulicCylinder.fmu')
    with pytest.raises(ValueError, match=r'different numbers of directions: .*FlexibleMechanism.fmu has 8, .*HydraulicCylinder.fmu has 2'):
        write_ssp(tmp_path / 'x.ssp', 'lever_cylinder', lever.pair[1], hydraulic)


#: what each host runs: every file of both cases with the parameter set, and ecospy the lever's nominal file without
NO_SET = 'ecospy, no parameter set'


@pytest.fixture(scope='module')
def runs(lever, weir):
    """{host: {(scene, label): HostRun}}, host 'ecospy, no parameter set' the lever's nominal file only."""
    results = {}
    for host in HOSTS:
        jobs = [(e, label, PARAMETER_SET) for e in (lever, weir) for label in e.paths]
        jobs += [(lever, 'nominal', None)] if host == 'ecospy' else []
        for (e, label, parameter_set), run in zip(jobs, run_host(host, jobs)):
            results.setdefault(host if parameter_set else NO_SET, {})[e.case.scene, label] = run
    return results


def case_runs(runs, host, exported):
    return {label: run for (scene, label), run in runs[host].items() if scene == exported.case.scene}


def relative_error(a, b):
    return np.abs(a - b).max() / np.abs(b).max()


def assert_host_is_the_masters_jacobi_run(exported, host, run):
    with warnings.catch_warnings():               # the uncorrected scheme an SSP host runs: its coupling error is
        warnings.simplefilter('ignore', CouplingWarning)                  # printed below (docs/fmu_and_master.md)
        mine, responses = exported.master_jacobi()
    k = exported.layout.k
    assert np.all(run.valve == exported.case.valve)          # the valve command of the file, not the FMU default
    assert np.ptp(mine.stroke) > 1e-3                         # the mechanism moves
    np.testing.assert_allclose(run.gains[1:], mine.gains[1:], rtol=1e-9)     # the gains the host used
    np.testing.assert_allclose(run.stroke, mine.stroke[1:], rtol=0, atol=1e-12)
    np.testing.assert_allclose(run.force, mine.force[1:], rtol=0, atol=1e-9 * np.abs(mine.force).max())
    errors = {'stroke_tangent': relative_error(run.stroke_tangent, mine.stroke_tangent[1:, :k]),
              'force_tangent': relative_error(run.force_tangent, mine.force_tangent[1:, :k]),
              'mass_tangent': relative_error(run.mass_tangent, responses.mass_tangent),
              'ks_tangent': relative_error(run.ks_tangent, responses.ks_tangent)}
    print(f'{exported.case.scene} in {host} vs the master\'s Jacobi run (its coupling error indicator '
          f'{mine.coupling_error:.1%}), relative tangent errors', errors)
    assert max(errors.values()) <= 1e-9, errors


def assert_host_gradients_are_central_differences_of_its_runs(exported, host, runs):
    """∇r · p of the nominal run against (r(d0 + δ p) − r(d0 − δ p)) / 2δ of the host's runs, relative to
    max |FD|, for the stroke history, the mass and the KS of every element."""
    nominal, worst = runs['nominal'], {}
    for label, (p, delta) in exported.directions.items():
        plus, minus = runs[f'{label} +1'], runs[f'{label} -1']
        for key, dd, fd in (
                ('stroke', nominal.stroke_tangent @ p, (plus.stroke - minus.stroke) / (2 * delta)),
                ('mass', np.array([nominal.mass_tangent @ p]), np.array([(plus.mass - minus.mass) / (2 * delta)])),
                ('ks', p @ nominal.ks_tangent, (plus.ks - minus.ks) / (2 * delta))):
            assert np.abs(fd).max() > 0.0, (label, key)
            worst[f'{label} {key}'] = relative_error(dd, fd)
    print(f'{exported.case.scene} in {host} vs central differences of its runs, relative errors', worst)
    assert max(worst.values()) <= 1e-6, worst


@pytest.mark.parametrize('case', ['lever', 'weir'])
@pytest.mark.parametrize('host', list(HOSTS))
def test_gradients_in_the_host_are_the_masters_jacobi_gradients(request, runs, host, case):
    exported = request.getfixturevalue(case)
    assert_host_is_the_masters_jacobi_run(exported, host, case_runs(runs, host, exported)['nominal'])


@pytest.mark.parametrize('case', ['lever', 'weir'])
@pytest.mark.parametrize('host', list(HOSTS))
def test_gradients_in_the_host_are_central_differences_of_its_runs(request, runs, host, case):
    exported = request.getfixturevalue(case)
    assert_host_gradients_are_central_differences_of_its_runs(exported, host, case_runs(runs, host, exported))


def test_ssp_in_ecospy_without_a_parameter_set_runs_the_systems_start_values(runs):
    plain, ecos = runs[NO_SET]['lever_cylinder', 'nominal'], runs['ecospy']['lever_cylinder', 'nominal']
    assert np.all(plain.valve == LEVER.valve)                 # the FMU copy's start value, not the FMU's own 0
    for field in ('gains', 'stroke', 'force', 'stroke_tangent', 'force_tangent', 'mass_tangent', 'ks_tangent'):
        np.testing.assert_array_equal(getattr(plain, field), getattr(ecos, field), err_msg=field)


def test_ssp_in_libcosimpy_equals_ecospy(runs):
    for scene in (LEVER.scene, WEIR.scene):
        osp, ecos = runs['libcosimpy'][scene, 'nominal'], runs['ecospy'][scene, 'nominal']
        np.testing.assert_allclose(osp.gains[1:], ecos.gains[1:], rtol=1e-9)           # the gains both used
        np.testing.assert_allclose(osp.stroke, ecos.stroke, rtol=0, atol=1e-12)
        np.testing.assert_allclose(osp.force, ecos.force, rtol=0, atol=1e-9 * np.abs(ecos.force).max())
        assert relative_error(osp.ks_tangent, ecos.ks_tangent) <= 1e-9


def test_ssp_in_fmpy_fails_with_the_discard_the_master_meets_with_its_first_inputs(lever):
    """fmpy.ssp (simulate_ssp: zero connectors, outputs passed on after all FMUs stepped) on the file: the
    Discard of the same FMU at the same communication point as the master's Jacobi coupling with fmpy's first
    inputs (`FirstInputsZero`: force and gains 0; stroke and velocity 0 at the cylinder's initialisation and first
    step, the valve as set), values only; the master reports it as CouplingDivergedError once its coupling error
    indicator has passed its tolerance.  (Which FMU gives up first on that run is incidental: the hydraulics
    since their Newton iterations on the expanded equation of state, at 0.056 s with 58 Pa in chamber A; before,
    the mechanism at 0.069 s, its lever bent by 21 %.)"""
    path, start = lever.paths['nominal'], lever.start(lever.layout.d0)
    prefixed = lambda component: {k.removeprefix(component): v for k, v in start.items() if k.startswith(component)}
    mechanism, hydraulics = open_pair(*lever.pair, 0, prefixed('mechanism.'), prefixed('hydraulics.'))
    try:
        with pytest.raises((CoSimulationError, CouplingDivergedError),     # the latter: the slave's message first
                           match=r"FMU '(mechanism|hydraulics)': fmi2DoStep returned Discard") as failure:
            cosimulate(FirstInputsZero(mechanism), FirstInputsZero(hydraulics, kept=(2,), calls=2), LEVER.H, LEVER.T,
                       0, lambda t: LEVER.valve, scheme='jacobi', stabilise=True)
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
            simulate_ssp({str(path)!r}, stop_time={LEVER.T!r}, step_size={LEVER.H!r})
        except FMICallException as err:
            print('FAILED', steps[-1][0], repr(steps[-1][1]), err.function, err.status)
        """)
    out = subprocess.run([sys.executable, '-c', code], capture_output=True, text=True, timeout=600, cwd=ROOT)
    line = next(l for l in out.stdout.splitlines() if l.startswith('FAILED '))
    component, time, function, status = line.split()[1:]
    assert (component, function, int(status)) == (failed_fmu, 'fmi2DoStep', 2)
    assert abs(float(time) - float(failed_at)) < 1e-9, (time, failed_at)
