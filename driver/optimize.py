"""`python -m driver optimize`: lightweight design by MMA on the semi-analytical design gradients.

Problem (design d, bounds d_min ≤ d ≤ d_max):

    minimise    m(d) / m(d0)                                  structural mass, normalised
    subject to  KS_e(d) − 1 ≤ 0  for every element e          KS of σ_eq/σ_lim over the motion

Each iteration is one simulation with direct-differentiation sensitivities (all
design directions), through an *evaluator*: `coupled` runs the two FMUs through the
fmpy master (the default when the scene has a hydraulic input), `inprocess` runs the
library directly.  MMA (Svanberg 1987) from `mmapy.mmasub` (GPL-3.0) works on the
design scaled to [0, 1]; a0 = 1, a_i = 0, c_i = 1000, d_i = 1 (standard settings).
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
import dataclasses
import json
import sys
import time
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from driver.cli import print_progress, resolve_scene


@dataclass
class Evaluation:
    """Responses of one design with their gradients (rows: constraints, columns: design)."""
    mass: float
    mass_grad: np.ndarray
    ks: np.ndarray                  # normalised KS of every element (σ/σ_lim)
    ks_grad: np.ndarray             # (n_elements, n_design)
    labels: list                    # [(body, element)]
    timing: dict = field(default_factory=dict)


class InProcessEvaluator:
    """The mechanism library alone (scenes without a co-simulation input)."""

    def __init__(self, scene, stress_limit, ks_rho):
        self.scene, self.stress_limit, self.ks_rho = scene, stress_limit, ks_rho

    def __call__(self, design):
        from flexmbs.sensitivity import simulate_with_sensitivities
        t0 = time.perf_counter()
        r = simulate_with_sensitivities(self.scene, design, ks_rho=self.ks_rho, stress_limit=self.stress_limit)
        labels = [(b, e) for b, (v, _) in r.ks.items() for e in range(len(v))]
        ks = np.concatenate([v for v, _ in r.ks.values()])
        ks_grad = np.concatenate([g.T for _, g in r.ks.values()])
        wall = time.perf_counter() - t0
        timing = dict(total=wall, partials=r.stats['partials_time'], tangents=r.stats.get('tangent_time', 0.0))
        timing['simulation'] = r.stats['wall_time'] - timing['tangents']
        timing['overhead'] = wall - timing['simulation'] - timing['tangents'] - timing['partials']
        return Evaluation(r.mass, r.mass_tangent, ks, ks_grad, labels, timing)


class CoupledEvaluator:
    """One coupled co-simulation of the two FMUs through the fmpy master per design.

    The mechanism FMU gets the design and the KS settings as parameters and computes
    all design directions; the master carries them through the hydraulic FMU (force
    tangents) and back; mass, KS values and their gradients are read from the
    mechanism FMU's outputs at the end.  Settings come from the scene's
    `[cosimulation]` table (valve command, hydraulic parameters, communication step),
    or from a load case's scene (driver/load_cases.py), which the mechanism FMU built for
    `scene` runs through its `scene` parameter.  `end_time` [s] stops the master earlier
    than the scene's `solver.end_time`; `step` [s] replaces both the communication step and the
    mechanism step (the FMU parameter `solver.step_size`) of the scene; `progress(Progress)` is called every
    4 s of an evaluation and at its end (`cosimulate`'s protocol).  `fmus`: the (hydraulic, mechanism) FMU pair built
    for the scene file (default: built here).  With `keep_instances` the FMU instances stay
    instantiated between calls and are reset (fmi2Reset) before the next evaluation.
    """

    def __init__(self, scene, stress_limit, ks_rho, mechanism_start=None, hydraulic_start=None, end_time=None,
                 fmus=None, keep_instances=False, step=None, progress=None):
        from driver.fmus import build_pair
        from flexmbs.scene_schema import SceneError
        self.scene, self.stress_limit, self.ks_rho = scene, stress_limit, ks_rho
        self.mechanism_start = dict(mechanism_start or {})
        self.hydraulic_start = dict(hydraulic_start or {})
        self.k = len(scene.design)
        if scene.source is None:
            raise SceneError(f"scene {scene.name!r}: the coupled evaluator builds the mechanism FMU for a scene "
                             f"file; load the scene from its file")
        if end_time is not None and not end_time > 0.0:
            raise ValueError(f"end_time must be > 0 s, got {end_time!r}")
        self.hydraulic_fmu, self.mechanism_fmu = fmus or build_pair(scene.source, ndir=max(self.k, 1))
        self.end_time = end_time or scene.solver['end_time']
        if step is not None and not step > 0.0:
            raise ValueError(f"step must be > 0 s, got {step!r}")
        self.step, self.progress = step, progress
        if step is not None:
            self.mechanism_start['solver.step_size'] = float(step)
        self.bodies = {n: len(scene.mesh(n).elements) for n, b in scene.bodies.items() if b.flexible}
        self.kept = {} if keep_instances else None          # directions -> (mechanism, hydraulics)

    def __call__(self, design, directions=True, load_case=None):
        """Mass, KS and (with `directions`) their gradients at `design` (in the scene of `load_case`, if
        given): the derivatives of exactly this evaluation (the stabilisation gains carry their
        tangents through the master)."""
        from driver.fmu_slave import CoSimulationError, close_all
        from driver.master import CouplingDivergedError, communication_step, cosimulate, valve_command
        t0 = time.perf_counter()
        case = load_case or self.scene
        start = {f'design.{v.name}': float(x) for v, x in zip(self.scene.design, design)}
        start |= {'ks_rho': self.ks_rho, 'stress_limit': self.stress_limit, **self.mechanism_start}
        if load_case is not None:
            start['scene'] = str(load_case.source)
        hydraulic_start = dict(case.cosimulation['hydraulics'], **self.hydraulic_start)
        k = self.k if directions else 0
        mechanism, hydraulics = self._instances(k, start, hydraulic_start)
        try:
            cosimulate(mechanism, hydraulics, self.step or communication_step(case), self.end_time, k, valve_command(case),
                       stabilise=case.cosimulation['stabilise'], corrections=case.cosimulation['corrections'],
                       progress=self.progress, progress_interval=4.0)
        except (CoSimulationError, CouplingDivergedError):
            close_all((mechanism, hydraulics))          # a failed pair is freed, never kept
            raise
        mass = mechanism.read(['mass'] + [f'mass_tangent[{i}]' for i in range(k)])
        labels, ks, ks_grad = [], [], []
        for body, ne in self.bodies.items():
            ks.append(mechanism.read([f'ks_{body}[{e}]' for e in range(ne)]))
            ks_grad.append(mechanism.read([f'ks_{body}_tangent[{e},{i}]' for e in range(ne)
                                           for i in range(k)]).reshape(ne, k))
            labels += [(body, e) for e in range(ne)]
        if self.kept is None:
            for slave in (mechanism, hydraulics):
                slave.close()
        else:
            self.kept[k] = mechanism, hydraulics
        wall = time.perf_counter() - t0
        return Evaluation(mass[0], mass[1:], np.concatenate(ks), np.concatenate(ks_grad), labels,
                          dict(total=wall))

    def _instances(self, k, mechanism_start, hydraulic_start):
        """The FMU pair for k directions with these start values: kept instances reset, or new ones."""
        from driver.fmu_slave import open_pair
        kept = self.kept.pop(k, None) if self.kept is not None else None
        if kept is None:
            return open_pair(self.hydraulic_fmu, self.mechanism_fmu, k, mechanism_start, hydraulic_start)
        mechanism, hydraulics = kept
        mechanism.reset(dict({'sensitivities': k > 0}, **mechanism_start))
        hydraulics.reset(hydraulic_start)
        return mechanism, hydraulics

    def close(self):
        """Terminate and free the kept instances."""
        for pair in (self.kept or {}).values():
            for slave in pair:
                slave.close()
        self.kept = {} if self.kept is not None else None


class LoadCaseError(RuntimeError):
    """A load case of a multi-case evaluation failed (the message names it and the others' results)."""


class LoadCaseEvaluator:
    """Every `[[load_cases]]` of the scene at one design, the cases in parallel on a runner
    (driver/runner.py), each one coupled co-simulation of the scene's FMU pair (CoupledEvaluator).

    One Evaluation: the constraints are the KS of every element in every case, labelled
    ('<body> [<case>]', element), with the gradients each case's FMUs computed; the mass is the
    scene's (the same in every case).  `end_time` [s] stops every case earlier than the scene's.
    """

    def __init__(self, scene, stress_limit, ks_rho, runner, end_time=None):
        from driver.fmus import build_pair
        from driver.load_cases import case_scene
        from driver.runner import Payload, Request
        self.scene, self.runner = scene, runner
        fmus = tuple(Payload.of(p) for p in build_pair(scene.source, ndir=max(len(scene.design), 1)))
        self.scenes = {c.name: case_scene(scene, c) for c in scene.load_cases}
        self.requests = [Request(name, Payload.of(scene.source), fmus, (), stress_limit, ks_rho, Payload.of(s.source),
                                 end_time) for name, s in self.scenes.items()]

    def __call__(self, design):
        t0 = time.perf_counter()
        outcomes = self.runner.map([dataclasses.replace(r, design=tuple(float(x) for x in design))
                                    for r in self.requests])
        failed = [o for o in outcomes if o.error is not None]
        if failed:
            done = ', '.join(f'{o.name} (max KS {o.evaluation.ks.max():.4f})' for o in outcomes if o.error is None)
            raise LoadCaseError('; '.join(f'load case {o.name!r} failed: {o.error}' for o in failed)
                                + f'; completed: {done or "none"}')
        evaluations = [o.evaluation for o in outcomes]
        return Evaluation(evaluations[0].mass, evaluations[0].mass_grad, np.concatenate([e.ks for e in evaluations]),
                          np.concatenate([e.ks_grad for e in evaluations]),
                          [(f'{b} [{o.name}]', e) for o in outcomes for b, e in o.evaluation.labels],
                          dict(total=time.perf_counter() - t0, cases={o.name: o.wall for o in outcomes}))

    def most_loaded_case(self, evaluation):
        """The scene of the load case with the largest KS in `evaluation`."""
        label = evaluation.labels[int(np.argmax(evaluation.ks))][0]
        return self.scenes[label[label.rindex('[') + 1:-1]]

    def close(self):
        self.runner.close()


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


# ------------------------------------------------------------------------------------ reduced bodies
def parse_reduction(text):
    """`--reduction BODY=MODES[,BODY=MODES...]` as {body: modes} (modes an integer ≥ 0; an argparse type)."""
    import argparse
    reductions = {}
    for item in text.split(','):
        body, sep, modes = (part.strip() for part in item.partition('='))
        if not sep or not body or not modes.isdigit():
            raise argparse.ArgumentTypeError(f"{item.strip()!r} is not BODY=MODES (MODES an integer >= 0), "
                                             f"e.g. trash_rack=11,cleaning_rack=10")
        if body in reductions:
            raise argparse.ArgumentTypeError(f"body {body!r} is given twice")
        reductions[body] = int(modes)
    return reductions


def reduced_scene(scene, reductions, folder):
    """The scene with `reduction = { method = "craig_bampton", modes = N }` set on the bodies of
    `reductions` ({body: N}), written as `<folder>/<scene file stem>_reduced.toml` and loaded from
    there (the mechanism FMU is built for that file).  A body that is not a flexible body of the
    scene, or a mode count the body does not have or that cuts a cluster of equal frequencies, is
    refused (SceneError naming the body and the counts it accepts)."""
    import tomli_w
    from driver.load_cases import scene_data
    from driver.scene_loading import load_scene
    from flexmbs.scene_schema import SceneError
    flexible = [n for n, b in scene.bodies.items() if b.flexible]
    for body in reductions:
        if body not in flexible:
            raise SceneError(f"--reduction: {body!r} is not a flexible body of {scene.name!r} "
                             f"(flexible: {', '.join(flexible)})")
    data = scene_data(scene)
    for body, modes in reductions.items():
        data['bodies'][body]['reduction'] = dict(method='craig_bampton', modes=modes)
    data.setdefault('scene', {})['name'] = (f"{scene.name} reduced "
                                            + ' '.join(f'{b}={m}' for b, m in reductions.items()))
    folder.mkdir(parents=True, exist_ok=True)
    path = folder / f'{Path(scene.source).stem}_reduced.toml'
    path.write_text(tomli_w.dumps(data))
    return load_scene(path)


# ------------------------------------------------------------------------------------ plots
def plot_results(out, scene, result, stress_limit):
    """KS per element at the optimum (Fig. 2 of the study), convergence history."""
    import matplotlib
    matplotlib.use('Agg')
    import matplotlib.pyplot as plt
    ev = result.evaluation
    bodies = list(dict.fromkeys(b for b, _ in ev.labels))        # '<body>' or '<body> [<case>]'
    cols = min(len(bodies), 2)
    rows = -(-len(bodies) // cols)
    fig, axes = plt.subplots(rows, cols, figsize=(5 * cols, 3.6 * rows), squeeze=False, sharey=True)
    for ax, b in zip(axes.flat, bodies):
        sel = [i for i, (bb, _) in enumerate(ev.labels) if bb == b]
        ax.bar(np.arange(len(sel)), ev.ks[sel] * stress_limit / 1e6, color='tab:blue')
        ax.axhline(stress_limit / 1e6, color='tab:red', lw=1.5, label=f'limit {stress_limit / 1e6:.0f} MPa')
        ax.set_title(b)
        ax.set_xlabel('element')
        ax.grid(alpha=0.3, axis='y')
    for ax in axes.flat[len(bodies):]:
        ax.set_visible(False)
    axes[0, 0].set_ylabel('KS estimate of max. σ_eq [MPa]')
    axes[0, 0].legend()
    fig.suptitle('Maximum stress over the motion at the optimum (KS)')
    fig.tight_layout()
    fig.savefig(out / 'ks_per_element.png', dpi=120)
    plt.close(fig)

    h = result.history
    fig, ax1 = plt.subplots(figsize=(6, 3.6))
    it = [e['iteration'] for e in h]
    ax1.plot(it, [e['mass'] for e in h], 'o-', color='tab:blue')
    ax1.set_xlabel('iteration')
    ax1.set_ylabel('structural mass [kg]', color='tab:blue')
    ax2 = ax1.twinx()
    ax2.plot(it, [e['max_constraint'] * stress_limit / 1e6 for e in h], 's--', color='tab:red')
    ax2.axhline(stress_limit / 1e6, color='tab:red', lw=0.8)
    ax2.set_ylabel('max KS stress [MPa]', color='tab:red')
    ax1.grid(alpha=0.3)
    fig.tight_layout()
    fig.savefig(out / 'convergence.png', dpi=120)
    plt.close(fig)


def plot_mechanism(out, scene, motion, stress_limit):
    """The mechanism at the most loaded instant of `motion` (driver.paraview.record_motion: the design re-run,
    values only), beams coloured by their equivalent stress."""
    import matplotlib
    matplotlib.use('Agg')
    import matplotlib.pyplot as plt

    t, bodies = motion.most_loaded()
    fig = plt.figure(figsize=(7.5, 5.5))
    ax = fig.add_subplot(projection='3d')
    cmap = plt.get_cmap('viridis')
    worst = max(stress.max() for _, _, stress in bodies.values())
    for xyz, elements, stress in bodies.values():
        for (i, j), sv in zip(elements, stress):
            ax.plot(*xyz[[i, j]].T, color=cmap(min(sv / stress_limit, 1.0)), lw=3)
    sm = plt.cm.ScalarMappable(cmap=cmap, norm=plt.Normalize(0, stress_limit / 1e6))
    fig.colorbar(sm, ax=ax, shrink=0.7, label='σ_eq [MPa]')
    ax.set_title(f'{scene.name} at t = {t:.2f} s (most loaded instant, max {worst / 1e6:.1f} MPa)')
    ax.set_xlabel('x [m]')
    ax.set_ylabel('y [m]')
    ax.set_zlabel('z [m]')
    fig.tight_layout()
    fig.savefig(out / 'mechanism_stress.png', dpi=120)
    plt.close(fig)


# ------------------------------------------------------------------------------------ CLI
DEFAULT_SCENE = 'tyrolean_weir'


def add_arguments(parser):
    from driver.runner import add_cluster_arguments
    parser.add_argument('scene', nargs='?', default=DEFAULT_SCENE, help=f'scene (default: {DEFAULT_SCENE})')
    parser.add_argument('--evaluator', choices=('auto', 'coupled', 'inprocess'), default='auto',
                        help='coupled FMUs through the master, or the library in-process (auto: coupled if the '
                             'scene has a co-simulation input)')
    parser.add_argument('--stress-limit', type=float, default=100e6, help='stress limit [Pa] (default 100e6)')
    parser.add_argument('--ks-rho', type=float, default=100.0, help='KS aggregation parameter (default 100)')
    parser.add_argument('--max-iter', type=int, default=30, help='iteration limit (default 30)')
    parser.add_argument('--move', type=float, default=0.2, help='MMA move limit on the scaled design (default 0.2)')
    parser.add_argument('--xtol', type=float, default=2e-2, help='stop when max |Δx| (design scaled to [0, 1]) is below '
                                                                 'this (default 0.02) ...')
    parser.add_argument('--ftol', type=float, default=1e-3, help='... and the relative mass change below this '
                                                                 '(default 1e-3) ...')
    parser.add_argument('--ctol', type=float, default=5e-3, help='... with every KS within this of the limit '
                                                                 '(default 0.005)')
    parser.add_argument('--step', type=float, default=None,
                        help="communication and mechanism step H = h [s] of the coupled run (default: the scene's, "
                             "chosen converged: docs/fmu_and_master.md); a coarser step optimises that coarser "
                             "discretisation, and says so")
    parser.add_argument('--out', type=Path, default=Path('out/optimize'), help='output folder (default out/optimize)')
    parser.add_argument('--no-plot', action='store_true', help='skip the plots and the motion (VTK series, GIF)')
    parser.add_argument('--reduction', type=parse_reduction, metavar='BODY=MODES[,...]',
                        help='run these flexible bodies Craig-Bampton reduced to MODES fixed-interface modes, '
                             'e.g. trash_rack=11,cleaning_rack=10 (docs/reduction.md); the scene is written with '
                             'these `reduction` keys to OUT/<scene>_reduced.toml and that file runs')
    add_cluster_arguments(parser)      # where the load cases of a scene with [[load_cases]] run


def has_cosimulation_input(scene):
    """The scene has an actuator driven by a co-simulation master (`input = true`)."""
    return any(f.kind == 'actuator' and getattr(f, 'is_input', False) for f in scene.forces)


def make_evaluator(kind, scene, args):
    """The evaluator of `--evaluator` (a scene with load cases: all of them, coupled, on a runner)."""
    from flexmbs.scene_schema import SceneError
    if kind == 'auto':
        kind = 'coupled' if has_cosimulation_input(scene) else 'inprocess'
    if scene.load_cases:
        if kind != 'coupled':
            raise SceneError(f"load_cases: the load cases of {scene.name!r} run coupled (an `input = true` actuator "
                             f"and --evaluator coupled or auto), got --evaluator {args.evaluator}")
        from driver.runner import make_runner
        return LoadCaseEvaluator(scene, args.stress_limit, args.ks_rho, make_runner(args.scheduler, args.workers))
    if kind == 'coupled':
        return CoupledEvaluator(scene, args.stress_limit, args.ks_rho, step=args.step, progress=print_progress)
    return InProcessEvaluator(scene, args.stress_limit, args.ks_rho)


def step_refusal(scene, args):
    """Check --step: > 0, only for a single coupled scene (SceneError otherwise); print a note if it is coarser
    than the scene's own step, whose answer is the converged one."""
    from driver.master import communication_step
    from flexmbs.scene_schema import SceneError
    if not args.step > 0.0:
        raise SceneError(f"--step must be > 0 s, got {args.step:g}")
    if scene.load_cases or not has_cosimulation_input(scene):
        raise SceneError("--step sets the coupled run's steps; it applies to a coupled scene without load cases")
    own = communication_step(scene)
    if args.step > own * (1 + 1e-9):
        print(f"note: --step {args.step:g} s is coarser than the scene's {own:g} s, the step chosen as converged to "
              f"the models (docs/fmu_and_master.md): this optimum is the optimum of the coarser discretisation")


def run(args):
    from driver.fmu_slave import CoSimulationError
    from driver.master import CouplingDivergedError
    from flexmbs.integrator import SolverError
    from driver.scene_loading import load_scene
    from flexmbs.scene_schema import SceneError

    try:
        scene = load_scene(resolve_scene(args.scene))
        if args.reduction is not None:
            scene = reduced_scene(scene, args.reduction, args.out)
            print(f"reduced bodies ({', '.join(f'{b}: {m} modes' for b, m in args.reduction.items())}): "
                  f"scene file {scene.source}")
        if args.step is not None:
            step_refusal(scene, args)
        evaluator = make_evaluator(args.evaluator, scene, args)
    except SceneError as exc:
        print(f'error: {exc}', file=sys.stderr)
        return 2
    cases = f", load cases {', '.join(c.name for c in scene.load_cases)}" if scene.load_cases else ''
    print(f"optimising {scene.name}: {len(scene.design)} design variables "
          f"({', '.join(v.name for v in scene.design)}), stress limit {args.stress_limit / 1e6:g} MPa, "
          f"evaluator {type(evaluator).__name__}{cases}")
    try:
        result = optimise(scene, evaluator, max_iter=args.max_iter, xtol=args.xtol, ftol=args.ftol, ctol=args.ctol,
                          move=args.move, out=args.out)
    except (SolverError, CoSimulationError, CouplingDivergedError, LoadCaseError) as exc:
        print(f'error: the evaluation of a design failed: {exc}\nthe history so far is in {args.out}',
              file=sys.stderr)
        return 1
    except KeyboardInterrupt:
        print(f'interrupted; the history so far is in {args.out}', file=sys.stderr)
        return 130
    finally:
        if isinstance(evaluator, LoadCaseEvaluator):
            evaluator.close()
    d0 = scene.check_design()
    summary = dict(scene=scene.name, converged=result.converged, reason=result.reason,
                   iterations=len(result.history), initial_mass=result.history[0]['mass'],
                   optimal_mass=result.evaluation.mass,
                   mass_reduction=1.0 - result.evaluation.mass / result.history[0]['mass'],
                   max_ks_over_limit=float(result.evaluation.ks.max()),
                   active_elements=[list(l) for l, k in zip(result.evaluation.labels, result.evaluation.ks)
                                    if k > 0.995],
                   design={v.name: dict(initial=float(x0), optimal=float(x), unit=v.unit)
                           for v, x0, x in zip(scene.design, d0, result.design)})
    (args.out / 'optimum.json').write_text(json.dumps(summary, indent=1))
    if not args.no_plot:
        plot_results(args.out, scene, result, args.stress_limit)
        shown = evaluator.most_loaded_case(result.evaluation) if isinstance(evaluator, LoadCaseEvaluator) else scene
        from driver.paraview import record_motion, write_motion
        print(f"re-running the optimum of {shown.name} (values only) for the motion: VTK series and animation")
        motion = record_motion(shown, result.design, step_size=args.step,
                               coupling=None if args.step is None else {'step': args.step})
        plot_mechanism(args.out, shown, motion, args.stress_limit)
        write_motion(args.out, motion, args.stress_limit)
    lighter = summary['mass_reduction']
    print(f"mass {summary['initial_mass']:.3f} kg -> {summary['optimal_mass']:.3f} kg "
          f"({100 * abs(lighter):.1f} % {'lighter' if lighter >= 0 else 'heavier'}), "
          f"max KS {summary['max_ks_over_limit']:.4f} of the limit, "
          f"{len(summary['active_elements'])} active elements; results in {args.out}")
    return 0
