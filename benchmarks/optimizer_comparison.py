"""Optimisers on the coarse weir at its converged settings (issue 24, item 5): which one settles.

    nice -n 10 python benchmarks/optimizer_comparison.py [--scene tyrolean_weir_coarse] [--methods mma ...]
                                                         [--cache DIR]

Every method minimises m(d)/m(d0) subject to KS_e(d)/σ_lim − 1 ≤ 0 for every element, on the design scaled
to [0, 1] (driver/optimisers.py::scaled_responses), from the scene's start design, with the values and gradients
of `CoupledEvaluator(scene, 100e6, 100.0)` (the two FMUs through the master at the scene's own step and
coupling, models/tyrolean_weir_coarse.toml: H = h = 2.5 ms, 2 corrections, static start).  Each stops by the
driver's rule (driver/optimisers.py::settled: feasible within 0.5 %, max |Δx| < 0.02, mass change < 0.1 %) or
after 20 iterates (the start included):

* mma, mma_move01, mma_asyinit02: `driver.optimisers.optimise(method='mma')` (mmapy `mmasub`, a0 = 1, a = 0,
  c = 1000, d = 1) with the former default move limit 0.2, with move 0.1, with the initial asymptotes at 0.2
  instead of 0.5 of the (scaled) range;
* gcmma: mmapy `gcmmasub` (Svanberg 2007: `asymp`, then inner iterations `raaupdate` until the approximation
  is conservative at the trial point, `concheck`); every trial point is one more evaluation, counted;
* slsqp: `driver.optimisers.optimise(method='slsqp')`, the driver's default: scipy.optimize.minimize
  (method='SLSQP') on the same scaled problem, gradients from the evaluator, the driver's rule checked in its
  callback.

Evaluations are cached by the exact design vector (and, with --cache, on disk: a restarted run repeats
none), so a design two methods share (the start) runs once; `evaluations` counts the distinct designs a
method asked for, as if it ran alone.  A replay from the disk cache (--cached-only) needs the same designs
bit for bit: the MMA and GCMMA runs replay, SLSQP's iterates differ in the last bits between processes (its
replay is cut; a second live run gave the same row).  KKT residual of the final design: mmapy `kktcheck` with
the multipliers of the MMA subproblem solved at that design with its gradients (the same for every method),
and the NNLS residual of driver/optimisers.py::kkt_residual (relative to |∇f|).

`--scene` names the shipped scene (default the coarse weir; the full weir's files carry its name:
optimizer_comparison_tyrolean_weir.*).  Writes benchmarks/results/optimizer_comparison.{txt,json} after every method (rows of earlier runs of other
methods kept; two runs with different --methods may share the machine) and the convergence plot
docs/img/optimizer_comparison.png; --report-only writes both again from the json.  Timings are on a shared,
loaded 2-core machine.
"""
import argparse
import hashlib
import json
import os
import sys
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path[:0] = [str(ROOT / 'fmu_src'), str(ROOT)]

from driver.evaluators import CoupledEvaluator, Evaluation  # noqa: E402
from driver.optimisers import kkt_residual, optimise, scaled_responses, settled  # noqa: E402
from driver.progress import print_progress  # noqa: E402
from flexmbs.scene import load_scene  # noqa: E402

DEFAULT_SCENE = 'tyrolean_weir_coarse'
RESULTS = ROOT / 'benchmarks' / 'results'
STRESS_LIMIT, KS_RHO = 100e6, 100.0
#: iterates per method, the start included
MAX_ITER = 20
#: the driver's stopping tolerances (optimise's defaults)
XTOL, FTOL, CTOL = 2e-2, 1e-3, 5e-3
#: acceptance rules of the default (issue 24): iterates, infeasibility after the fifth iterate, final infeasibility
MAX_ITERATES, LATE_VIOLATION, FINAL_VIOLATION = 12, 0.01, 0.005
#: MMA's subproblem constants (driver/optimisers.py)
A0, C, D = 1.0, 1000.0, 1.0


class NotCached(RuntimeError):
    """--cached-only: the method asked for a design the cache does not hold."""


class CachedEvaluator:
    """The coupled evaluator behind a cache keyed by the exact design vector (in memory and, with `folder`,
    one .npz per design); `tally(method)` counts the distinct designs a method asks for.  With `cached_only`
    a design that is not cached raises NotCached (the method is reported cut there)."""

    def __init__(self, scene, folder=None, cached_only=False):
        self.cached_only = cached_only
        self.evaluator = CoupledEvaluator(scene, STRESS_LIMIT, KS_RHO, keep_instances=True, progress=print_progress)
        self.salt = hashlib.sha1(Path(scene.source).read_bytes()).hexdigest()
        self.folder, self.memory, self.asked = folder, {}, None
        if folder is not None:
            folder.mkdir(parents=True, exist_ok=True)

    def tally(self):
        """Start counting a new method's designs: {key: wall time of its run [s] (also if cached)}."""
        self.asked = {}
        return self.asked

    def __call__(self, design):
        design = np.ascontiguousarray(design, dtype=float)
        key = hashlib.sha1(self.salt.encode() + design.tobytes()).hexdigest()
        ev = self.memory.get(key) or self._load(key)
        if ev is None and self.cached_only:
            raise NotCached(f'design {design} is not in the cache')
        if ev is None:
            print(f'    evaluating {np.array2string(design, precision=5)} ...', flush=True)
            ev = self.evaluator(design)
            print(f"    ... {ev.timing['total']:.1f} s: mass {ev.mass:.4f} kg, max KS/limit {ev.ks.max():.4f}",
                  flush=True)
            self._store(key, ev)
        self.memory[key] = ev
        self.asked.setdefault(key, ev.timing['total'])
        return ev

    def _load(self, key):
        path = self.folder / f'{key}.npz' if self.folder else None
        if path is None or not path.exists():
            return None
        z = np.load(path, allow_pickle=False)
        return Evaluation(float(z['mass']), z['mass_grad'], z['ks'], z['ks_grad'], json.loads(str(z['labels'])),
                          dict(total=float(z['wall'])))

    def _store(self, key, ev):
        if self.folder is None:
            return
        tmp = self.folder / f'{key}.{os.getpid()}.tmp.npz'
        np.savez(tmp, mass=ev.mass, mass_grad=ev.mass_grad, ks=ev.ks, ks_grad=ev.ks_grad,
                 labels=json.dumps(ev.labels), wall=ev.timing['total'])
        tmp.replace(self.folder / f'{key}.npz')


class ScaledProblem:
    """The optimiser's problem in x ∈ [0, 1]: d = d_min + x span, responses by `scaled_responses` (m0 the start's
    mass); `iterate(x)` appends x to `history` as an iterate of the method."""

    def __init__(self, scene, evaluate, history):
        self.scene, self.evaluate = scene, evaluate
        self.lower = np.array([v.lower for v in scene.design])
        self.span = np.array([v.upper for v in scene.design]) - self.lower
        self.x0 = (scene.check_design() - self.lower) / self.span
        self.mass0 = evaluate(scene.check_design()).mass
        self.history = history

    def design(self, x):
        return self.lower + np.asarray(x) * self.span

    def responses(self, x):
        """(f0, ∂f0/∂x, g, ∂g/∂x, evaluation) at x."""
        ev = self.evaluate(self.design(x))
        return (*scaled_responses(ev, self.span, self.mass0), ev)

    def iterate(self, x):
        ev = self.evaluate(self.design(x))
        self.history.append(iterate_entry(len(self.history) + 1, self.design(x), ev))
        return ev


def iterate_entry(number, design, ev):
    return dict(iteration=number, design=list(map(float, design)), mass=ev.mass, max_constraint=float(ev.ks.max()))


def run_driver(scene, evaluate, iterates, **settings):
    """driver.optimisers.optimise with these settings (method and MMA's), its iterates appended to `iterates`:
    (final design, reason)."""
    result = optimise(scene, evaluate, max_iter=MAX_ITER, xtol=XTOL, ftol=FTOL, ctol=CTOL, report=print, **settings)
    iterates.extend({key: h[key] for key in ('iteration', 'design', 'mass', 'max_constraint')} for h in result.history)
    return result.design, result.reason


def run_gcmma(scene, evaluate, iterates):
    """GCMMA outer iterations (mmapy asymp, gcmmasub, concheck, raaupdate) as in mmapy's GCMMA example, stopped
    by the driver's rule; every trial point is an evaluation (with gradients: an accepted trial point is the next
    iterate, whose evaluation the cache returns)."""
    from mmapy import asymp, concheck, gcmmasub, raaupdate
    problem = ScaledProblem(scene, evaluate, iterates)
    n, x = len(problem.x0), problem.x0.copy()
    xmin, xmax = np.zeros((n, 1)), np.ones((n, 1))
    epsimin, raa0eps = 1e-7, 1e-6
    f0, df0, g, dg, _ = problem.responses(x)
    m = len(g)
    a, c, d = np.zeros((m, 1)), C * np.ones((m, 1)), D * np.ones((m, 1))
    raa0, raa, raaeps = 0.01, 0.01 * np.ones((m, 1)), raa0eps * np.ones((m, 1))
    xold1, xold2, low, upp = x.copy(), x.copy(), xmin.copy(), xmax.copy()
    problem.iterate(x)
    reason, trials = 'iteration limit', 0
    for outer in range(1, MAX_ITER):
        low, upp, raa0, raa = asymp(outer, n, x[:, None], xold1[:, None], xold2[:, None], xmin, xmax, low, upp,
                                    raa0, raa, raa0eps, raaeps, df0[:, None], dg)
        conservative, inner = False, 0
        while not conservative:
            xmma, *_, f0app, fapp = gcmmasub(m, n, outer, epsimin, x[:, None], xmin, xmax, low, upp, raa0, raa, f0,
                                             df0[:, None], g[:, None], dg, A0, a, c, d)
            xtrial = np.clip(xmma.ravel(), 0.0, 1.0)
            f0new, _, gnew, _, _ = problem.responses(xtrial)
            trials += 1
            conservative = bool(concheck(m, epsimin, f0app, np.array([[f0new]]), fapp, gnew[:, None]))
            inner += 1
            if not conservative and inner <= 15:
                raa0, raa = raaupdate(xmma, x[:, None], xmin, xmax, low, upp, np.array([[f0new]]), gnew[:, None],
                                      f0app, fapp, raa0, raa, raa0eps, raaeps, epsimin)
            else:
                break
        print(f'  gcmma outer {outer}: {inner} trial point(s), conservative {conservative}', flush=True)
        f_prev, xold2, xold1, x = f0, xold1, x, xtrial
        f0, df0, g, dg, ev = problem.responses(x)
        problem.iterate(x)
        stationarity = kkt_residual(scene, problem.design(x), ev, CTOL) * np.linalg.norm(df0)
        if settled(g, np.abs(x - xold1).max(), f0, f_prev, stationarity, XTOL, FTOL, CTOL):
            reason = 'design and objective changes below tolerance, constraints satisfied, first-order optimal'
            break
    return problem.design(x), f'{reason}; {trials} trial points in {outer} outer iterations'


METHODS = {
    'mma': ('mmasub, move 0.2 (the former default)', lambda s, e, i: run_driver(s, e, i, method='mma', move=0.2)),
    'mma_move01': ('mmasub, move 0.1', lambda s, e, i: run_driver(s, e, i, method='mma', move=0.1)),
    'mma_asyinit02': ('mmasub, move 0.2, asyinit 0.2',
                      lambda s, e, i: run_driver(s, e, i, method='mma', move=0.2, asyinit=0.2)),
    'gcmma': ('gcmmasub', run_gcmma),
    'slsqp': ('scipy SLSQP', lambda s, e, i: run_driver(s, e, i, method='slsqp')),
}


def mma_kkt_norm(scene, design, ev, mass0):
    """mmapy kktcheck's residual norm at `design`, with the multipliers of the MMA subproblem solved there."""
    from mmapy import kktcheck, mmasub
    lower = np.array([v.lower for v in scene.design])
    span = np.array([v.upper for v in scene.design]) - lower
    x = ((np.asarray(design) - lower) / span)[:, None]
    f0, df0, g, dg = scaled_responses(ev, span, mass0)
    n, m = len(x), len(g)
    xmin, xmax = np.zeros((n, 1)), np.ones((n, 1))
    a, c, d = np.zeros((m, 1)), C * np.ones((m, 1)), D * np.ones((m, 1))
    _, y, z, lam, xsi, eta, mu, zet, s, _, _ = mmasub(m, n, 1, x, xmin, xmax, x, x, f0, df0[:, None], g[:, None], dg,
                                                      xmin, xmax, A0, a, c, d, move=0.2)
    return kktcheck(m, n, x, y, z, lam, xsi, eta, mu, zet, s, xmin, xmax, df0[:, None], g[:, None], dg,
                    A0, a, c, d)[1]


def summary(scene, name, label, history, design, reason, asked, evaluate):
    ev = evaluate(design)
    late = [h['max_constraint'] - 1.0 for h in history[5:]]
    row = dict(method=name, label=label, iterations=len(history), evaluations=len(asked),
               evaluation_time=sum(asked.values()), reason=reason,
               late_violation=max(late) if late else None, final_mass=ev.mass, final_max_ks=float(ev.ks.max()),
               kktcheck=float(mma_kkt_norm(scene, design, ev, history[0]['mass'])),
               kkt_nnls=float(kkt_residual(scene, design, ev, ctol=CTOL)), design=list(map(float, design)),
               history=history)
    row['meets'] = None if reason.startswith('cut') else bool(
        row['iterations'] <= MAX_ITERATES and reason.startswith('design and objective')
        and (row['late_violation'] is None or row['late_violation'] <= LATE_VIOLATION)
        and row['final_max_ks'] - 1.0 <= FINAL_VIOLATION)
    return row


def output_name(stem):
    """The file stem of the results: optimizer_comparison for the default scene, else with the scene's name."""
    return 'optimizer_comparison' + ('' if stem == DEFAULT_SCENE else f'_{stem}')


def table(rows, stem):
    lines = [f'{stem}: coupled FMUs at the scene\'s settings (H = h = 2.5 ms, 2 corrections, static start), '
             f'stress limit {STRESS_LIMIT / 1e6:g} MPa, KS rho {KS_RHO:g}, at most {MAX_ITER} iterates', '',
             '| method | iterates | evaluations | max KS/limit − 1 after iterate 5 | final mass [kg] | '
             'final max KS/limit | kktcheck norm | NNLS KKT residual | meets the rules | stop |',
             '|---|---|---|---|---|---|---|---|---|---|']
    for r in rows:
        late = '–' if r['late_violation'] is None else f"{100 * r['late_violation']:+.3f} %"
        lines.append(f"| {r['label']} | {r['iterations']} | {r['evaluations']} | {late} | {r['final_mass']:.4f} | "
                     f"{r['final_max_ks']:.4f} | {r['kktcheck']:.2e} | {r['kkt_nnls']:.2e} | "
                     f"{ {True: 'yes', False: 'no', None: 'not finished'}[r['meets']]} | {r['reason']} |")
    lines += ['', f'rules for the default: at most {MAX_ITERATES} iterates (converged), no iterate after the fifth '
              f'more than {100 * LATE_VIOLATION:g} % infeasible, the final design feasible within '
              f'{100 * FINAL_VIOLATION:g} %.',
              'evaluations: distinct designs the method asked for (each one coupled run with 8 directions); '
              'the time of these runs (a shared, loaded 2-core machine): ' +
              ', '.join(f"{r['method']} {r['evaluation_time']:.0f} s" for r in rows) + '.']
    return '\n'.join(lines)


def plot(rows, path, stem):
    import matplotlib
    matplotlib.use('Agg')
    import matplotlib.pyplot as plt
    from matplotlib.ticker import MaxNLocator
    fig, (ax_ks, ax_m) = plt.subplots(1, 2, figsize=(11, 4))
    for r in rows:
        it = [h['iteration'] for h in r['history']]
        ax_ks.plot(it, [h['max_constraint'] for h in r['history']], 'o-', ms=3, label=r['label'])
        ax_m.plot(it, [h['mass'] for h in r['history']], 'o-', ms=3, label=r['label'])
    ax_ks.axhline(1.0, color='k', lw=0.8)
    ax_ks.axhline(1.0 + LATE_VIOLATION, color='tab:red', lw=0.8, ls='--', label='+1 %')
    ax_ks.axvline(5.5, color='0.6', lw=0.8, ls=':')
    ax_ks.set_ylim(0.9, None)
    ax_ks.set_ylabel('max KS / limit')
    ax_m.set_ylabel('structural mass [kg]')
    for ax in (ax_ks, ax_m):
        ax.xaxis.set_major_locator(MaxNLocator(integer=True))
        ax.set_xlabel('iterate')
        ax.grid(alpha=0.3)
    ax_ks.legend(fontsize=8)
    fig.suptitle(f'{stem}: optimisers at the converged coupled settings (benchmarks/optimizer_comparison.py)')
    fig.tight_layout()
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path, dpi=120)
    plt.close(fig)


def write(rows, stem):
    """The table and the rows of every method run so far (this run's and earlier runs' in the json)."""
    name = output_name(stem)
    path = RESULTS / f'{name}.json'
    done = {r['method']: r for r in json.loads(path.read_text())['methods']} if path.exists() else {}
    done.update({r['method']: r for r in rows})
    ordered = [done[m] for m in METHODS if m in done]
    RESULTS.mkdir(parents=True, exist_ok=True)
    tmp = path.with_suffix(f'.{os.getpid()}.tmp')
    tmp.write_text(json.dumps(dict(scene=f'models/{stem}.toml', methods=ordered), indent=1))
    tmp.replace(path)
    text = table(ordered, stem)
    (RESULTS / f'{name}.txt').write_text(text + '\n')
    plot(ordered, ROOT / 'docs' / 'img' / f'{name}.png', stem)
    return text


def main():
    ap = argparse.ArgumentParser(description=__doc__.split('\n')[0])
    ap.add_argument('--scene', default=DEFAULT_SCENE, help='a shipped scene (models/<scene>.toml)')
    ap.add_argument('--methods', nargs='+', choices=list(METHODS), default=list(METHODS))
    ap.add_argument('--cache', type=Path, default=None,
                    help='folder of cached evaluations (one .npz per design and scene file; delete it after a change '
                         'of the code)')
    ap.add_argument('--cached-only', action='store_true',
                    help='run no new evaluation: a method that needs one is reported cut at its last cached iterate')
    ap.add_argument('--report-only', action='store_true',
                    help='run nothing: write the table and the plot again from the json of benchmarks/results')
    args = ap.parse_args()
    if args.report_only:
        print(write([], args.scene))
        return
    scene = load_scene(ROOT / 'models' / f'{args.scene}.toml')
    evaluate = CachedEvaluator(scene, args.cache, args.cached_only)
    print(f'{args.scene}: {len(scene.design)} design variables; methods {", ".join(args.methods)}; '
          f'every coupled evaluation prints its wall time', flush=True)
    rows = []
    for name in args.methods:
        label, run = METHODS[name]
        print(f'== {name}: {label}', flush=True)
        t0 = time.perf_counter()
        asked, history = evaluate.tally(), []
        try:
            design, reason = run(scene, evaluate, history)
        except NotCached:
            design, reason = np.array(history[-1]['design']), f'cut after {len(history)} iterates (--cached-only)'
        rows.append(summary(scene, name, label, history, design, reason, asked, evaluate))
        print(f'== {name}: {len(history)} iterates, {len(asked)} evaluations, {time.perf_counter() - t0:.0f} s',
              flush=True)
        text = write(rows, args.scene)
    print(text)


if __name__ == '__main__':
    main()
