"""The optimiser loop: lightweight design by MMA on the semi-analytical design gradients.

Problem (design d, bounds d_min ≤ d ≤ d_max):

    minimise    m(d) / m(d0)                                  structural mass, normalised
    subject to  KS_e(d) − 1 ≤ 0  for every element e          KS of σ_eq/σ_lim over the motion

Each iteration is one simulation with direct-differentiation sensitivities (all
design directions), through an *evaluator* (driver/evaluators.py).  MMA (Svanberg 1987)
from `mmapy.mmasub` (GPL-3.0) works on the design scaled to [0, 1]; a0 = 1, a_i = 0,
c_i = 1000, d_i = 1 (standard settings).
The move limit 0.2 (`--move`) and mmapy's asymptote factors (asyinit 0.5, asyincr 1.2,
asydecr 0.7) are chosen from a measured comparison on the coarse weir at its converged
coupled settings (benchmarks/optimizer_comparison.py, table in
benchmarks/results/optimizer_comparison.txt): 9 iterates, no iterate after the fifth
more than 0.001 % infeasible, the final design at KS/limit 1.0000; move 0.1 also converges
in 9 (+0.86 % after the fifth), gcmmasub in 10 iterates but 16 evaluations, SLSQP in 7 but
+1.0 % after the fifth, initial asymptotes at 0.2 takes 20; all end at the same design.

Stopping: (1) max |Δx| (scaled) < `--xtol` (0.02) and the relative change of the
mass < `--ftol` (1e-3) while every constraint is satisfied within `--ctol` (0.5 % of
the limit), or (2) the iteration limit (30).  The history is written after every iteration,
so an interrupted run keeps what it has done.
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


def settled(g, change, f0, f_prev, xtol, ftol, ctol):
    """Stopping rule (1) of the module doc: max g ≤ ctol, max |Δx| < xtol and |f0 − f0_prev| ≤ ftol |f0_prev|."""
    return g.max() <= ctol and change < xtol and abs(f0 - f_prev) <= ftol * abs(f_prev)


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
    normals = [dg.T, -np.eye(len(x))[:, x <= at_bound], np.eye(len(x))[:, x >= 1.0 - at_bound]]
    _, residual = nnls(np.hstack(normals), -df)
    return residual / np.linalg.norm(df)


def optimise(scene, evaluator, max_iter=30, xtol=2e-2, ftol=1e-3, ctol=5e-3, move=0.2, asyinit=0.5, asyincr=1.2,
             asydecr=0.7, out=None, report=print):
    """MMA loop; returns the last design (feasible within `ctol` when converged).  `move`, `asyinit`, `asyincr`,
    `asydecr`: mmasub's move limit and asymptote factors (initial distance, widening, narrowing)."""
    from mmapy import mmasub

    lower = np.array([v.lower for v in scene.design])
    upper = np.array([v.upper for v in scene.design])
    span = upper - lower
    x = (scene.check_design() - lower) / span
    n = len(x)
    xold1, xold2 = x.copy(), x.copy()
    low, upp = np.zeros(n), np.ones(n)
    history, mass0, f_prev = [], None, None
    report(f"{'it':>3} {'mass [kg]':>11} {'max KS/lim':>10} {'change':>8} {'time [s]':>8}")
    converged, reason = False, 'iteration limit'
    t_start = time.perf_counter()
    for it in range(1, max_iter + 1):
        t0 = time.perf_counter()
        ev = evaluator(lower + x * span)
        mass0 = ev.mass if mass0 is None else mass0
        f0, df0, g, dg = scaled_responses(ev, span, mass0)
        change = np.max(np.abs(x - xold1)) if it > 1 else np.nan
        entry = dict(iteration=it, design=(lower + x * span).tolist(), mass=ev.mass, max_constraint=float(ev.ks.max()),
                     change=None if np.isnan(change) else float(change), time=time.perf_counter() - t0,
                     timing=ev.timing)
        history.append(entry)
        report(f"{it:3d} {ev.mass:11.4f} {ev.ks.max():10.4f} {change:8.4f} {entry['time']:8.2f}")
        if out is not None:
            write_history(out, scene, history)
        if it > 1 and settled(g, change, f0, f_prev, xtol, ftol, ctol):
            converged, reason = True, 'design and objective changes below tolerance, constraints satisfied'
            break
        if it == max_iter:
            break
        f_prev = f0
        xnew, *_, low, upp = mmasub(
            len(g), n, it, x[:, None], np.zeros((n, 1)), np.ones((n, 1)), xold1[:, None], xold2[:, None],
            f0, df0[:, None], g[:, None], dg, low[:, None] if low.ndim == 1 else low,
            upp[:, None] if upp.ndim == 1 else upp, 1.0, np.zeros((len(g), 1)), 1000.0 * np.ones((len(g), 1)),
            np.ones((len(g), 1)), move=move, asyinit=asyinit, asyincr=asyincr, asydecr=asydecr)
        xold2, xold1, x = xold1, x, np.clip(xnew.ravel(), 0.0, 1.0)
    report(f"{'converged' if converged else 'stopped'} after {len(history)} iterations ({reason}); "
           f"wall time {time.perf_counter() - t_start:.1f} s")
    return OptimisationResult(lower + x * span, history, converged, reason, ev)


def write_history(out, scene, history):
    out.mkdir(parents=True, exist_ok=True)
    names = [v.name for v in scene.design]
    with open(out / 'history.json', 'w') as fh:
        json.dump(dict(design_variables=names, history=history), fh, indent=1)
    rows = ['iteration,mass_kg,max_ks_over_limit,change,time_s,' + ','.join(f'{n}_m' for n in names)]
    for h in history:
        rows.append(f"{h['iteration']},{h['mass']:.8g},{h['max_constraint']:.8g},"
                    f"{'' if h['change'] is None else format(h['change'], '.6g')},{h['time']:.4g},"
                    + ','.join(f'{d:.8g}' for d in h['design']))
    (out / 'history.csv').write_text('\n'.join(rows) + '\n')
