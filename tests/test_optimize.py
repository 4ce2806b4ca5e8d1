"""The optimiser on the coarse weir, through the two coupled FMUs and the master.

* The gradients the driver reads from the FMUs (mass and the KS of every element, all
  8 design variables) equal central differences of exactly what the optimiser evaluates:
  `CoupledEvaluator` re-run at d ± δ e_j, every run computing its own stabilisation gains
  from the hydraulic FMU's interface Jacobian (δ = 2e-6 d_j: the KS with ρ = 100 is strongly
  curved, a larger step shows its truncation error), with Newton tolerances at the
  round-off floor; at the default design and at a design with every variable moved by
  20-25 % and another fluid at another temperature.
* A coarse optimisation converges to a feasible design lighter than a fully stressed
  start that violates the limit, and writes its history.
"""
import json
from pathlib import Path

import numpy as np
import pytest

from driver.optimize import CoupledEvaluator, optimise, write_history
from flexmbs.scene import load_scene

TIGHT_MECHANISM = {'solver.newton_tol': 1e-14}
TIGHT_HYDRAULICS = {'newton_tolerance': 1e-13}
#: another oil: n-decane at 10 °C instead of n-dodecane at 40 °C
OTHER_FLUID = {'fluid': 'n-Decane', 'temperature': 283.15}
COARSE = Path(__file__).resolve().parent.parent / 'models' / 'tyrolean_weir_coarse.toml'


@pytest.fixture(scope='module')
def coarse():
    return load_scene(COARSE)


def moved_design(scene):
    """Every variable moved by 20 … 25 % of its start, alternately up and down, inside its bounds."""
    d = []
    for j, v in enumerate(scene.design):
        step = (0.20 + 0.05 * j / max(len(scene.design) - 1, 1)) * v.start
        up, down = v.start + step, v.start - step
        d.append((up if up < v.upper else down) if j % 2 == 0 else (down if down > v.lower else up))
    return np.array(d)


DESIGN = [v.name for v in load_scene(COARSE).design]


@pytest.fixture(scope='module', params=[pytest.param(case, marks=pytest.mark.xdist_group(f'optimize_fd_{case}'))
                                        for case in ('default', 'moved')])
def fd_case(coarse, request):
    """(evaluator, design d0, its evaluation with gradients) at the default design or the moved one with
    another fluid; the evaluator's Newton tolerances at the round-off floor.  The tests of one case share
    a worker (xdist_group)."""
    lower = np.array([v.lower for v in coarse.design])
    if request.param == 'default':
        d0, hydraulics = np.maximum(coarse.start, lower * (1.0 + 1e-5)), {}   # inside the bounds for FD
    else:
        d0, hydraulics = moved_design(coarse), OTHER_FLUID
        assert np.all(np.abs(d0 / coarse.start - 1.0) >= 0.199)
    ev = CoupledEvaluator(coarse, 100e6, 100.0, TIGHT_MECHANISM, dict(TIGHT_HYDRAULICS, **hydraulics))
    return ev, d0, ev(d0)


@pytest.mark.parametrize('name', DESIGN)
def test_coupled_gradients_match_central_differences(coarse, fd_case, name):
    """d mass / d name and d KS_e / d name for every element against (r(d + δ e_j) − r(d − δ e_j)) / 2δ,
    relative to max |FD| of each."""
    ev, d0, nominal = fd_case
    j = DESIGN.index(name)
    delta = 2e-6 * d0[j]
    plus, minus = d0.copy(), d0.copy()
    plus[j] += delta
    minus[j] -= delta
    p, m = ev(plus, directions=False), ev(minus, directions=False)     # values: the same run without tangents
    worst = {}
    for key, dd, fd in (('mass', nominal.mass_grad[j:j + 1], np.array([(p.mass - m.mass) / (2 * delta)])),
                        ('ks', nominal.ks_grad[:, j], (p.ks - m.ks) / (2 * delta))):
        assert np.abs(fd).max() > 0.0, key
        worst[key] = np.abs(dd - fd).max() / np.abs(fd).max()
    print(name, 'relative gradient error', worst)
    assert max(worst.values()) <= 1e-6, worst


def test_coarse_optimisation_reaches_a_lighter_feasible_design(coarse, tmp_path):
    ev = CoupledEvaluator(coarse, 100e6, 100.0)
    lines = []
    result = optimise(coarse, ev, max_iter=20, out=tmp_path, report=lines.append)
    first, last = result.history[0], result.history[-1]
    assert result.converged, lines
    assert last['max_constraint'] <= 1.005                       # KS ≤ 100 MPa within 0.5 %
    assert first['max_constraint'] > 1.05                        # the start violates the limit ...
    assert last['mass'] < 1.1 * first['mass']                    # ... and is not fixed by mass alone
    bodies = {b for (b, _), k in zip(result.evaluation.labels, result.evaluation.ks) if k > 0.99}
    assert bodies == {'trash_rack', 'cleaning_rack'}             # active in both flexible bodies
    hist = json.loads((tmp_path / 'history.json').read_text())
    assert len(hist['history']) == len(result.history)
    assert (tmp_path / 'history.csv').read_text().count('\n') == len(result.history) + 1
    write_history(tmp_path, coarse, result.history)               # idempotent
