"""The optimiser on the coarse weir, through the two coupled FMUs and the master.

* The gradients the driver reads from the FMUs (mass and the KS of every element, all
  8 design variables) equal central differences of exactly what the optimiser evaluates:
  `CoupledEvaluator` re-run at d ± δ p, every run computing its own stabilisation gains
  from the hydraulic FMU's interface Jacobian (δ = 2e-6: the KS with ρ = 100 is strongly
  curved, a larger step shows its truncation error), with Newton tolerances at the
  round-off floor.  At the default design each of the 8 columns of the gradient on its own
  (p = d0_j e_j); at a design with every variable moved by 20-25 % and another fluid at
  another temperature, the derivative along one direction that moves all 8 variables at
  once (p_j = ±d0_j, alternating signs), which a wrong column would show unless it is
  below 1e-6 of that directional derivative.
* A coarse optimisation, by each method (SLSQP, the default, and MMA), converges to a feasible design lighter than a fully stressed
  start that violates the limit, which meets the first-order (KKT) conditions with the
  gradients of its last evaluation, and writes its history.

Both run at H = h = 20 ms (`CoupledEvaluator(step=)`, the driver's `--step`), 8 times the scene's
converged 2.5 ms: the gradients are the derivatives of whatever discretisation runs and the
optimiser's machinery is the same, at an eighth of the cost; tests/test_coupling_convergence.py checks
that the scene's own step is converged.
"""
import dataclasses
import json
from pathlib import Path

import numpy as np
import pytest

from driver.evaluators import CoupledEvaluator, Evaluation
from driver.optimisers import METHODS, kkt_residual, optimise, write_history
from flexmbs.scene import load_scene

TIGHT_MECHANISM = {'solver.newton_tol': 1e-14}
TIGHT_HYDRAULICS = {'newton_tolerance': 1e-13}
#: another oil: n-decane at 10 °C instead of n-dodecane at 40 °C
OTHER_FLUID = {'fluid': 'n-Decane', 'temperature': 283.15}
COARSE = Path(__file__).resolve().parent.parent / 'models' / 'tyrolean_weir_coarse.toml'
#: the communication and mechanism step of these tests [s] (module doc)
STEP = 0.02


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
#: the label of the direction that moves every variable: p_j = ±d0_j, alternating signs
MIXED = 'mixed'
#: (case, direction) of every check: each column of the gradient at the default design, the mixed direction at
#: the moved one
CHECKS = [('default', name) for name in DESIGN] + [('moved', MIXED)]


def direction(d0, label):
    """p = d0_j e_j for a design variable's name, p_j = (−1)^j d0_j for MIXED."""
    if label == MIXED:
        return d0 * (-1.0) ** np.arange(len(d0))
    return d0 * np.eye(len(d0))[DESIGN.index(label)]


@pytest.fixture(scope='module')
def fd_case(coarse, request):
    """(case, evaluator, design d0, its evaluation with gradients) at the default design or the moved one with
    another fluid; the evaluator's Newton tolerances at the round-off floor.  The tests of one case share
    a worker (xdist_group)."""
    lower = np.array([v.lower for v in coarse.design])
    if request.param == 'default':
        d0, hydraulics = np.maximum(coarse.start, lower * (1.0 + 1e-5)), {}   # inside the bounds for FD
    else:
        d0, hydraulics = moved_design(coarse), OTHER_FLUID
        assert np.all(np.abs(d0 / coarse.start - 1.0) >= 0.199)
    ev = CoupledEvaluator(coarse, 100e6, 100.0, TIGHT_MECHANISM, dict(TIGHT_HYDRAULICS, **hydraulics), step=STEP)
    return request.param, ev, d0, ev(d0)


@pytest.mark.parametrize('fd_case, label', [pytest.param(case, label, marks=pytest.mark.xdist_group(
    f'optimize_fd_{case}'), id=f'{case}-{label}') for case, label in CHECKS], indirect=['fd_case'])
def test_coupled_gradients_match_central_differences(fd_case, label):
    """The derivative of the mass and of KS_e of every element along p (`direction`), ∇r · p, against
    (r(d0 + δ p) − r(d0 − δ p)) / 2δ with δ = 2e-6, relative to max |FD| of each."""
    case, ev, d0, nominal = fd_case
    delta, p = 2e-6, direction(d0, label)
    plus, minus = ev(d0 + delta * p, directions=False), ev(d0 - delta * p, directions=False)   # values only
    worst = {}
    for key, dd, fd in (('mass', np.array([nominal.mass_grad @ p]), np.array([(plus.mass - minus.mass) / (2 * delta)])),
                        ('ks', nominal.ks_grad @ p, (plus.ks - minus.ks) / (2 * delta))):
        assert np.abs(fd).max() > 0.0, key
        worst[key] = np.abs(dd - fd).max() / np.abs(fd).max()
    print(label, 'relative gradient error', worst)
    assert max(worst.values()) <= 1e-6, worst


@pytest.mark.parametrize('method', [pytest.param(m, marks=pytest.mark.xdist_group(f'optimize_{m}')) for m in METHODS])
def test_coarse_optimisation_reaches_a_lighter_feasible_design(coarse, tmp_path, method):
    ev = CoupledEvaluator(coarse, 100e6, 100.0, step=STEP)
    lines = []
    result = optimise(coarse, ev, method=method, max_iter=20, out=tmp_path, report=lines.append)
    first, last = result.history[0], result.history[-1]
    assert result.converged, lines
    assert last['max_constraint'] <= 1.005                       # KS ≤ 100 MPa within 0.5 %
    assert first['max_constraint'] > 1.05                        # the start violates the limit ...
    assert last['mass'] < first['mass']                          # ... and the optimum is lighter
    # a first-order optimum: MMA's last step is one to its KKT point; SLSQP stops when a step of xtol = 0.02
    # could lower the mass by at most ftol = 0.1 % to first order (|∇f0| ≈ 0.8 in the scaled design)
    assert kkt_residual(coarse, result.design, result.evaluation) <= {'mma': 1e-6, 'slsqp': 1e-3 / (0.8 * 0.02)}[method]
    bodies = {b for (b, _), k in zip(result.evaluation.labels, result.evaluation.ks) if k > 0.99}
    assert bodies == {'trash_rack', 'cleaning_rack'}             # active in both flexible bodies
    hist = json.loads((tmp_path / 'history.json').read_text())
    assert len(hist['history']) == len(result.history)
    assert (tmp_path / 'history.csv').read_text().count('\n') == len(result.history) + 1
    write_history(tmp_path, coarse, result.history)               # idempotent


def test_kkt_residual_of_a_design_with_nothing_active_is_the_whole_gradient(coarse):
    """No constraint near the limit and no variable at a bound: no multiplier can cancel ∇f, the residual is 1
    (and the optimiser's stopping rule, which asks for it at every iterate, does not call scipy's nnls with a
    matrix of no columns, which aborts the process in scipy 1.17)."""
    n = len(coarse.design)
    ev = Evaluation(250.0, np.linspace(1.0, 2.0, n), np.full(3, 0.5), -np.ones((3, n)), [('b', e) for e in range(3)])
    inside = np.array([0.5 * (v.lower + v.upper) for v in coarse.design])
    assert kkt_residual(coarse, inside, ev) == 1.0
    assert kkt_residual(coarse, inside, dataclasses.replace(ev, ks=np.array([0.5, 1.0, 0.5]))) < 1.0
