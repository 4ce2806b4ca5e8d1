"""Load cases, design studies and their execution on dask.distributed (issue 15).

On the coarse weir's three load cases (models/tyrolean_weir_coarse_cases.toml: winter oil
and friction, summer, heavy debris), every co-simulation stopped at END_TIME = 0.04 s (two
communication steps: what these tests check, the parallel execution, the reset FMU
instances and the per-case reporting, does not depend on the length of the cycle; the
debris, from 0.5 s on, is not reached, the winter hydraulics are):

* `[[load_cases]]` are checked when the scene is loaded, errors naming the key;
* a 3-case optimisation (two MMA iterations) on a LocalCluster of two worker processes
  equals the same optimisation run serially in this process bit for bit, and each case's
  constraints equal a fresh CoupledEvaluator of that case (fresh instances vs the workers'
  reset ones);
* `python -m driver study` on a LocalCluster equals the serial study bit for bit, and its
  samples with an unconvergeable hydraulic Newton iteration are reported as failed while
  the others complete.
"""
import numpy as np
import pytest

from driver.cli import main
from driver.evaluators import CoupledEvaluator
from driver.load_case_evaluator import LoadCaseEvaluator
from driver.load_cases import case_scene
from driver.optimisers import optimise
from driver.runner import DaskRunner, SerialRunner
from driver.study import parse_parameter, run_study, samples
from driver.scenes import load_scene
from flexmbs.scene_schema import SceneError

SCENE = 'models/tyrolean_weir_coarse_cases.toml'
END_TIME = 0.04


@pytest.fixture(scope='module')
def scene():
    return load_scene(SCENE)


@pytest.fixture(scope='module')
def cluster():
    runner = DaskRunner(workers=2)
    yield runner
    runner.close()


def same(a, b):
    """Two Evaluations equal bit for bit."""
    return (a.mass == b.mass and a.labels == b.labels and np.array_equal(a.mass_grad, b.mass_grad)
            and np.array_equal(a.ks, b.ks) and np.array_equal(a.ks_grad, b.ks_grad))


@pytest.mark.parametrize('case, message', [
    ({'name': 'w', 'hydraulics': {'temprature': 273.15}}, 'load_cases[0].hydraulics.temprature: unknown hydraulic'),
    ({'name': 'w', 'hydraulics': {'temperature': -3.0}}, 'load_cases[0].hydraulics.temperature: must be > 0'),
    ({'name': 'w', 'force_scale': {'cylinder': 2.0}}, 'load_cases[0].force_scale.cylinder: unknown force'),
    ({'name': 'w', 'force_scale': {'debris_1': -1.0}}, 'load_cases[0].force_scale.debris_1: must be >= 0'),
    ({'name': 'w', 'valve_command': 1.5}, 'load_cases[0].valve_command: the valve command must stay in [-1, 1]'),
    ({'name': 'w', 'oil': 'cold'}, 'load_cases[0].oil: unknown key'),
    ({'hydraulics': {}}, 'load_cases[0].name: missing'),
])
def test_load_cases_are_checked_at_load(scene, case, message):
    import tomllib
    with open(SCENE, 'rb') as fh:
        data = tomllib.load(fh)
    with pytest.raises(SceneError) as err:
        load_scene(dict(data, load_cases=[case]))
    assert str(err.value).startswith(message), err.value


def test_case_scene_scales_the_named_forces_only(scene):
    heavy = case_scene(scene, next(c for c in scene.load_cases if c.name == 'heavy_debris'))
    for base, case in zip(scene.forces, heavy.forces):
        if base.kind == 'point':                      # debris: 500 N -> 1000 N per tip, at t = 1 s
            assert [f(1.0)[0] for f in case.kwargs['functions']] == [2.0 * f(1.0)[0] for f in base.kwargs['functions']]
    assert heavy.load_cases == [] and heavy.cosimulation['hydraulics'] == scene.cosimulation['hydraulics']


def test_three_case_optimisation_on_a_local_cluster_equals_serial(scene, cluster):
    serial = optimise(scene, LoadCaseEvaluator(scene, 100e6, 100.0, SerialRunner(), END_TIME), max_iter=2,
                      report=lambda line: None)
    parallel = optimise(scene, LoadCaseEvaluator(scene, 100e6, 100.0, cluster, END_TIME), max_iter=2,
                        report=lambda line: None)
    assert len(parallel.history) == 2 and parallel.history[1]['design'] != parallel.history[0]['design']
    for a, b in zip(serial.history, parallel.history):
        assert (a['design'], a['mass'], a['max_constraint']) == (b['design'], b['mass'], b['max_constraint'])
    assert same(serial.evaluation, parallel.evaluation)
    ne = len(parallel.evaluation.ks) // 3                 # 27 elements per case
    assert [b for b, _ in parallel.evaluation.labels[::ne]] == ['trash_rack [winter]', 'trash_rack [summer]',
                                                                'trash_rack [heavy_debris]']
    winter = parallel.evaluation.ks[:ne]
    assert not np.array_equal(winter, parallel.evaluation.ks[ne:2 * ne])        # the cases differ
    fresh = CoupledEvaluator(scene, 100e6, 100.0, end_time=END_TIME)(
        parallel.history[-1]['design'], load_case=case_scene(scene, scene.load_cases[0]))
    assert np.array_equal(fresh.ks, winter) and np.array_equal(fresh.ks_grad, parallel.evaluation.ks_grad[:ne])


def test_study_on_a_local_cluster_equals_serial_and_reports_failed_samples(scene, tmp_path):
    vary = ['design.cr_tine_h=0.04:0.06', 'hydraulics.max_newton_iterations=1:25']
    code = main(['study', SCENE, '--method', 'grid', '--levels', '2', '--end-time', str(END_TIME),
                 '--workers', '2', '--out', str(tmp_path), '--no-plot', *sum([['--vary', v] for v in vary], [])])
    assert code == 1                                       # some samples failed
    rows = (tmp_path / 'study.csv').read_text().splitlines()
    status = [r.split(',')[1] for r in rows[1:]]
    assert status == ['failed', 'ok', 'failed', 'ok']      # max_newton_iterations = 1: Newton cannot converge
    assert all('Newton did not converge in 1 iterations' in r for r in rows[1:] if ',failed,' in r)
    parameters = [parse_parameter(v, scene) for v in vary]
    serial = run_study(scene, parameters, samples(parameters, 'grid', 0, 2, 0), None, SerialRunner(),
                       end_time=END_TIME, report=lambda *a: None)
    stored = np.load(tmp_path / 'study.npz')
    for i, o in enumerate(serial):
        assert (o.error is None) == bool(stored['ok'][i])
        if o.error is None:
            assert o.evaluation.mass == stored['mass'][i]
            assert np.array_equal(o.evaluation.ks, stored['ks'][i])
            assert np.array_equal(o.evaluation.ks_grad, stored['ks_grad'][i])
