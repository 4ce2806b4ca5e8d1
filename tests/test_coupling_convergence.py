"""The default coupled weir run is converged to the coupled models, not to its own step (issue 24), on
the coarse weir with the scene's settings (what `python -m driver optimize` runs: H = h = 2.5 ms,
stabilised Gauss–Seidel with 2 corrections, the static start), values only:

* half the step (H = h = 1.25 ms) moves no element whose KS is at least 20 % of the limit by more than
  1 %, and the stroke by at most 0.5 mm (benchmarks/coupling_convergence.py measured 0.7 % / 0.29 mm
  against the reference coupling at 0.625 ms);
* mechanism substeps h = H/4 (a legal FMU parameter) do the same within 1 %;
* the coupling error indicator stays below its tolerance there, and a scheme that is off (no
  corrections) is reported by a CouplingWarning with the time and the size.

And the `corrections` key is checked at load."""
import warnings
from pathlib import Path

import numpy as np
import pytest

from driver.library_slaves import library_pair
from driver.master import COUPLING_WARNING, CouplingWarning, communication_step, cosimulate, valve_command
from flexmbs.scene import load_scene
from flexmbs.scene_schema import SceneError
from fmu_common.progress import step_count

WEIR = Path(__file__).resolve().parent.parent / 'models' / 'tyrolean_weir_coarse.toml'


def coupled_run(scene, step=None, mechanism_step=None, corrections=None):
    """Per-element KS (all bodies), the stroke history and the result of the scene's coupled cycle, at the
    scene's settings unless given."""
    H = step or communication_step(scene)
    mechanism, hydraulics = library_pair(scene, mechanism_solver={'step_size': mechanism_step or H})
    c = scene.cosimulation
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter('always', CouplingWarning)
        r = cosimulate(mechanism, hydraulics, H, scene.solver['end_time'], 0, valve_command(scene),
                       stabilise=c['stabilise'], corrections=c['corrections'] if corrections is None else corrections)
    return np.concatenate([v for v, _ in mechanism.m.ks_values().values()]), r.stroke, r, caught


@pytest.fixture(scope='module')
def weir():
    return load_scene(WEIR)


@pytest.fixture(scope='module')
def default_run(weir):
    return coupled_run(weir)


def test_the_default_step_is_converged_against_half_the_step(weir, default_run):
    ks, stroke, run, caught = default_run
    H = communication_step(weir)
    assert H == weir.solver['step_size'] == 2.5e-3 and weir.solver['start'] == 'static'
    ks_half, stroke_half, _, _ = coupled_run(weir, H / 2)
    loaded = ks_half >= 0.2
    error = np.abs(ks / ks_half - 1.0)[loaded]
    print(f'KS error {error.max():.2e}, stroke error {np.abs(stroke - stroke_half[::2]).max():.2e} m')
    assert ks_half.max() > 1.0                          # the initial design violates the limit: the KS matter
    assert error.max() <= 1e-2
    assert np.abs(stroke - stroke_half[::2]).max() <= 5e-4
    assert run.coupling_error < COUPLING_WARNING and not caught


def test_mechanism_substeps_give_the_same_answer(weir, default_run):
    ks, stroke, _, _ = default_run
    H = communication_step(weir)
    ks_sub, stroke_sub, run, _ = coupled_run(weir, H, H / 4)
    assert step_count(H, H / 4) == 4
    error = np.abs(ks_sub / ks - 1.0)[ks >= 0.2]
    print(f'KS error {error.max():.2e}, stroke {np.abs(stroke_sub - stroke).max():.2e} m, '
          f'indicator {run.coupling_error:.2%}')
    assert error.max() <= 1e-2
    assert np.abs(stroke_sub - stroke).max() <= 5e-4
    assert run.coupling_error < COUPLING_WARNING


def test_an_uncorrected_coupling_is_reported(weir):
    """Without corrections the law misses the valve-driven pressure change: 5 % off on the coarse weir at this
    step, which the indicator reports after the run."""
    _, _, run, caught = coupled_run(weir, corrections=0)
    assert run.coupling_error > COUPLING_WARNING
    assert len(caught) == 1 and 'coupling error' in str(caught[0].message)
    assert 'worst at t = ' in str(caught[0].message)


@pytest.mark.parametrize('table, message', [
    ('corrections = -1', 'must be an integer >= 0'),
    ('corrections = 21', 'must be at most 20'),
    ('corrections = 1.5', 'must be an integer >= 0'),
    ('stabilise = false\ncorrections = 2', 'needs stabilise = true'),
])
def test_corrections_key_is_checked_at_load(tmp_path, table, message):
    text = WEIR.read_text().replace('[cosimulation]\n', f'[cosimulation]\n{table}\n', 1)
    path = tmp_path / 'weir.toml'
    path.write_text(text)
    with pytest.raises(SceneError, match='cosimulation.corrections') as err:
        load_scene(path)
    assert message in str(err.value)
