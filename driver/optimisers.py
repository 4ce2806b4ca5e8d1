"""The optimiser loops: lightweight design on the semi-analytical design gradients.

Problem (design d, bounds d_min ≤ d ≤ d_max), on the design scaled to x = (d − d_min)/(d_max − d_min) ∈ [0, 1]:

    minimise    m(d) / m(d0)                                  structural mass, normalised
    subject to  KS_e(d) − 1 ≤ 0  for every element e          KS of σ_eq/σ_lim over the motion

Each evaluation is one simulation with direct-differentiation sensitivities (all design directions), through
an *evaluator* (driver/evaluators.py).  Two methods (`method`):

* ``slsqp`` (the default): scipy's SLSQP (sequential least squares QP, Kraft 1988: a BFGS model of the
  Lagrangian's Hessian and a line search on an L1 merit function); its line-search trial points are
  evaluations too, an iterate is a point its callback accepts.
* ``mma``: MMA (Svanberg 1987) from `mmapy.mmasub` (GPL-3.0), a0 = 1, a_i = 0, c_i = 1000, d_i = 1 (standard
  settings), move limit `move` (0.2) and mmapy's asymptote factors (asyinit 0.5, asyincr 1.2, asydecr 0.7);
  every evaluation is an iterate.

The default is chosen from a measured comparison at the converged coupled settings
(benchmarks/optimizer_comparison.py; rules: at most 12 iterates, none after the fifth more than 1 %
infeasible, the final design feasible within 0.5 %).  On the full weir, the main job's scene
(benchmarks/results/optimizer_comparison_tyrolean_weir.txt), SLSQP meets them: 6 iterates and 8 evaluations,
+0.06 % after the fifth; MMA does not: 19 iterates and up to +11.5 % after the fifth (docs/optimize_history
of 2950355), with move 0.1 still +7.2 % at iterate 7, and gcmmasub spent 16 evaluations on its first 2
outer iterations.  On the coarse weir (benchmarks/results/optimizer_comparison.txt) MMA meets them in 9
iterates and SLSQP takes 7 with +1.003 % after the fifth; both end at the same design there.

Stopping: (1) max |Δx| between iterates < `xtol` (0.02) and the relative change of the mass < `ftol` (1e-3)
while every constraint is satisfied within `ctol` (0.5 % of the limit) and the first-order decrease of the mass
still open to a step of xtol, |∇f0 + Σ λ_i ∇g_i ∓ μ| · xtol (the KKT residual), is below ftol too: small steps
alone do not make an optimum (SLSQP stepped 0.019 at a KKT residual of 0.45 |∇f0| on the coarse weir at 20 ms), or (2) the iteration limit (30
iterates, the start included), or (3) for SLSQP, scipy's own end.  The history of the iterates is written
after every one, so an interrupted run keeps what it has done.
"""
import json
import time
from dataclasses import dataclass

import numpy as np

from driver.evaluators import Evaluation


@dataclass
class OptimisationResult:
    design: np.ndarray
    history: list
    converged: bool
    reason: str
    evaluation: Evaluation


def scaled_responses(evaluation, span, mass0):
    """The optimiser's responses in the scaled design x = (d − d_min)/span: f0 = m/m0, ∂f0/∂x = ∇m·span/m0,
    g = KS − 1, ∂g/∂x = ∇KS·span."""
    return (evaluation.mass / mass0, evaluation.mass_grad * span / mass0, evaluation.ks - 1.0,
            evaluation.ks_grad * span[None, :])


def settled(g, change, f0, f_prev, stationarity, xtol, ftol, ctol):
    """Stopping rule (1) of the module doc: max g ≤ ctol, max |Δx| < xtol, |f0 − f0_prev| ≤ ftol |f0_prev| and
    `stationarity` · xtol ≤ ftol |f0|, with `stationarity` = |∇f0 + Σ λ_i ∇g_i ∓ μ| in the scaled design (the KKT
    residual, `kkt_residual` · |∇f0|): the first-order decrease of f0 still open to a step of xtol is below ftol."""
    return (g.max() <= ctol and change < xtol and abs(f0 - f_prev) <= ftol * abs(f_prev)
            and stationarity * xtol <= ftol * abs(f0))


def kkt_residual(scene, design, evaluation, ctol=5e-3, at_bound=1e-3):
    """First-order optimality of `design` in the optimiser's scaled design x ∈ [0, 1], with the gradients of
    `evaluation` (at that design): ∇f + Σ_A λ_i ∇g_i − Σ_L μ_j e_j + Σ_U μ_j e_j = 0 with λ, μ ≥ 0, A the
    constraints within `ctol` of the limit (KS ≥ 1 − ctol), L, U the variables within `at_bound` of their
    lower, upper bound.  The multipliers by non-negative least squares (scipy.optimize.nnls), independent of
    MMA's own; returns the residual relative to |∇f|."""
    from scipy.optimize import nnls
    lower, upper = (np.array([getattr(v, side) for v in scene.design]) for side in ('lower', 'upper'))
    span = upper - lower
    x = (np.asarray(design) - lower) / span
    df, dg = evaluation.mass_grad * span, evaluation.ks_grad[evaluation.ks >= 1.0 - ctol] * span
    normals = np.hstack([dg.T, -np.eye(len(x))[:, x <= at_bound], np.eye(len(x))[:, x >= 1.0 - at_bound]])
    if normals.shape[1] == 0:           # nothing active: no multipliers (and scipy 1.17's nnls aborts on 0 columns)
        return 1.0
    _, residual = nnls(normals, -df)
    return residual / np.linalg.norm(df)


METHODS = ('slsqp', 'mma')


class Iterates:
    """The accepted iterates of a run: the report line and the history files after each, the stopping rule.
    `accept(x, ev)` appends the iterate at the scaled design x and says whether the run has settled."""

    def __init__(self, scene, lower, span, xtol, ftol, ctol, out, report):
        self.scene, self.lower, self.span = scene, lower, span
        self.xtol, self.ftol, self.ctol, self.out, self.report = xtol, ftol, ctol, out, report
        self.history, self.mass0, self.last, self.evaluations = [], None, None, 0
        self.t_last = time.perf_counter()
        report(f"{'it':>3} {'mass [kg]':>11} {'max KS/lim':>10} {'change':>8} {'KKT':>8} {'time [s]':>8}")

    def responses(self, ev):
        """(f0, ∂f0/∂x, g, ∂g/∂x) of an evaluation, scaled by the start's mass."""
        self.mass0 = ev.mass if self.mass0 is None else self.mass0
        return scaled_responses(ev, self.span, self.mass0)

    def accept(self, x, ev):
        f0, df0, g, _ = self.responses(ev)
        change = np.max(np.abs(x - self.last[0])) if self.last is not None else np.nan
        design = self.lower + x * self.span
        kkt = float(kkt_residual(self.scene, design, ev, self.ctol))
        now = time.perf_counter()
        entry = dict(iteration=len(self.history) + 1, design=design.tolist(), mass=ev.mass,
                     max_constraint=float(ev.ks.max()), change=None if np.isnan(change) else float(change), kkt=kkt,
                     time=now - self.t_last, evaluations=self.evaluations, timing=ev.timing)
        self.t_last = now
        self.history.append(entry)
        self.report(f"{entry['iteration']:3d} {ev.mass:11.4f} {ev.ks.max():10.4f} {change:8.4f} {kkt:8.1e} "
                    f"{entry['time']:8.2f}")
        if self.out is not None:
            write_history(self.out, self.scene, self.history)
        done = self.last is not None and settled(g, change, f0, self.last[1], kkt * np.linalg.norm(df0), self.xtol,
                                                 self.ftol, self.ctol)
        self.last = (x.copy(), f0, ev)
        return done


def optimise(scene, evaluator, method='slsqp', max_iter=30, xtol=2e-2, ftol=1e-3, ctol=5e-3, move=0.2,
             asyinit=0.5, asyincr=1.2, asydecr=0.7, out=None, report=print):
    """Minimise the mass subject to KS_e ≤ 1 by `method` (METHODS, module doc) from the scene's design; returns the
    last iterate (feasible within `ctol` when converged).  `move`, `asyinit`, `asyincr`, `asydecr`: mmasub's move
    limit and asymptote factors (initial distance, widening, narrowing), MMA only."""
    if method not in METHODS:
        raise ValueError(f"method must be one of {', '.join(METHODS)}, got {method!r}")
    lower = np.array([v.lower for v in scene.design])
    span = np.array([v.upper for v in scene.design]) - lower
    x0 = (scene.check_design() - lower) / span
    log = Iterates(scene, lower, span, xtol, ftol, ctol, out, report)
    cache = {}

    def evaluate(x):
        """The evaluation at the scaled design x, once per distinct x."""
        key = np.ascontiguousarray(x, dtype=float).tobytes()
        if key not in cache:
            cache[key] = evaluator(lower + np.asarray(x) * span)
            log.evaluations += 1
        return cache[key]

    t_start = time.perf_counter()
    if method == 'mma':
        converged, reason = _mma(x0, evaluate, log, max_iter, dict(move=move, asyinit=asyinit, asyincr=asyincr,
                                                                   asydecr=asydecr))
    else:
        converged, reason = _slsqp(x0, evaluate, log, max_iter)
    x, _, ev = log.last
    report(f"{'converged' if converged else 'stopped'} after {len(log.history)} iterations and {log.evaluations} "
           f"evaluations ({reason}); wall time {time.perf_counter() - t_start:.1f} s")
    return OptimisationResult(lower + x * span, log.history, converged, reason, ev)


SETTLED = 'design and objective changes below tolerance, constraints satisfied, first-order optimal'


def _mma(x, evaluate, log, max_iter, settings):
    """mmasub iterations from x; every evaluation is an iterate: (converged, reason)."""
    from mmapy import mmasub
    n = len(x)
    xold1, xold2 = x.copy(), x.copy()
    low, upp = np.zeros((n, 1)), np.ones((n, 1))
    for it in range(1, max_iter + 1):
        ev = evaluate(x)
        if log.accept(x, ev):
            return True, SETTLED
        if it == max_iter:
            break
        f0, df0, g, dg = log.responses(ev)
        m = len(g)
        xnew, *_, low, upp = mmasub(m, n, it, x[:, None], np.zeros((n, 1)), np.ones((n, 1)), xold1[:, None],
                                    xold2[:, None], f0, df0[:, None], g[:, None], dg, low, upp, 1.0,
                                    np.zeros((m, 1)), 1000.0 * np.ones((m, 1)), np.ones((m, 1)), **settings)
        xold2, xold1, x = xold1, x, np.clip(xnew.ravel(), 0.0, 1.0)
    return False, 'iteration limit'


def _slsqp(x0, evaluate, log, max_iter):
    """scipy SLSQP from x0 (bounds [0, 1], 1 − KS_e ≥ 0); the start and every point its callback reports are
    iterates, the driver's rule stops it: (converged, reason)."""
    from scipy.optimize import minimize
    log.accept(x0, evaluate(x0))
    outcome = dict(converged=False)

    def callback(intermediate_result):
        x = np.asarray(intermediate_result.x, dtype=float).copy()
        if log.accept(x, evaluate(x)):
            outcome['converged'] = True
            raise StopIteration
        if len(log.history) >= max_iter:
            raise StopIteration

    res = minimize(lambda x: log.responses(evaluate(x))[:2], x0, jac=True, method='SLSQP',
                   bounds=[(0.0, 1.0)] * len(x0),
                   constraints=[dict(type='ineq', fun=lambda x: -log.responses(evaluate(x))[2],
                                     jac=lambda x: -log.responses(evaluate(x))[3])],
                   callback=callback, options=dict(maxiter=max_iter, ftol=1e-12))
    if outcome['converged']:
        return True, SETTLED
    if len(log.history) >= max_iter:
        return False, 'iteration limit'
    if not np.array_equal(res.x, log.last[0]):            # SLSQP ended on a point its callback did not see
        if log.accept(np.asarray(res.x, dtype=float), evaluate(res.x)):
            return True, SETTLED
    return False, f'scipy: {res.message}'


def write_history(out, scene, history):
    out.mkdir(parents=True, exist_ok=True)
    names = [v.name for v in scene.design]
    with open(out / 'history.json', 'w') as fh:
        json.dump(dict(design_variables=names, history=history), fh, indent=1)
    rows = ['iteration,evaluations,mass_kg,max_ks_over_limit,change,kkt_residual,time_s,'
            + ','.join(f'{n}_m' for n in names)]
    for h in history:
        rows.append(f"{h['iteration']},{h['evaluations']},{h['mass']:.8g},{h['max_constraint']:.8g},"
                    f"{'' if h['change'] is None else format(h['change'], '.6g')},{h['kkt']:.3g},{h['time']:.4g},"
                    + ','.join(f'{d:.8g}' for d in h['design']))
    (out / 'history.csv').write_text('\n'.join(rows) + '\n')
