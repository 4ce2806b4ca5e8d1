"""`python -m driver optimize`: lightweight design by MMA on the semi-analytical design gradients.

Problem (design d, bounds d_min ≤ d ≤ d_max):

    minimise    m(d) / m(d0)                                  structural mass, normalised
    subject to  KS_e(d) − 1 ≤ 0  for every element e          KS of σ_eq/σ_lim over the motion

Each iteration is one simulation with direct-differentiation sensitivities (all
design directions), through an *evaluator*: `coupled` runs the two FMUs through the
fmpy master (the default when the scene has a hydraulic input), `inprocess` runs the
library directly.  MMA (Svanberg 1987) from `mmapy.mmasub` (GPL-3.0) works on the
design scaled to [0, 1]; a0 = 1, a_i = 0, c_i = 1000, d_i = 1 (standard settings).

Stopping: (1) max |Δx| (scaled) < `--xtol` (0.02) and the relative change of the
mass < `--ftol` (1e-3) while every constraint is satisfied within `--ctol` (0.5 % of
the limit), or (2) the iteration limit (30).  The history is written after every iteration,
so an interrupted run keeps what it has done.
"""
import json
import sys
import time
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from driver.cli import resolve_scene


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
    `[cosimulation]` table (valve command, hydraulic parameters, communication step).
    """

    def __init__(self, scene, stress_limit, ks_rho, mechanism_start=None, hydraulic_start=None):
        from driver.fmus import build_pair
        from driver.master import communication_step, valve_command
        from flexmbs.scene import SceneError
        self.scene, self.stress_limit, self.ks_rho = scene, stress_limit, ks_rho
        self.mechanism_start = dict(mechanism_start or {})
        self.k = len(scene.design)
        if scene.source is None:
            raise SceneError(f"scene {scene.name!r}: the coupled evaluator builds the mechanism FMU for a scene "
                             f"file; load the scene from its file")
        self.hydraulic_fmu, self.mechanism_fmu = build_pair(scene.source, ndir=max(self.k, 1))
        c = scene.cosimulation
        self.step = communication_step(scene)
        self.end_time = scene.solver['end_time']
        self.command = valve_command(scene)
        self.stabilise, self.corrections = c['stabilise'], c['corrections']
        self.hydraulic_start = dict(c['hydraulics'], **(hydraulic_start or {}))
        self.bodies = {n: len(scene.mesh(n).elements) for n, b in scene.bodies.items() if b.flexible}

    def __call__(self, design, directions=True):
        """Mass, KS and (with `directions`) their gradients at `design`: the derivatives of exactly
        this evaluation (the stabilisation gains carry their tangents through the master)."""
        from driver.cosim import open_pair
        from driver.master import cosimulate
        t0 = time.perf_counter()
        start = {f'design.{v.name}': float(x) for v, x in zip(self.scene.design, design)}
        start |= {'ks_rho': self.ks_rho, 'stress_limit': self.stress_limit, **self.mechanism_start}
        k = self.k if directions else 0
        mechanism, hydraulics = open_pair(self.hydraulic_fmu, self.mechanism_fmu, k, start, self.hydraulic_start)
        # on a CoSimulationError the instances are left alone: freeing a failed pythonfmu instance
        # crashes the process
        cosimulate(mechanism, hydraulics, self.step, self.end_time, k, self.command, stabilise=self.stabilise,
                   corrections=self.corrections)
        mass = mechanism.read(['mass'] + [f'mass_tangent[{i}]' for i in range(k)])
        labels, ks, ks_grad = [], [], []
        for body, ne in self.bodies.items():
            ks.append(mechanism.read([f'ks_{body}[{e}]' for e in range(ne)]))
            ks_grad.append(mechanism.read([f'ks_{body}_tangent[{e},{i}]' for e in range(ne)
                                           for i in range(k)]).reshape(ne, k))
            labels += [(body, e) for e in range(ne)]
        for slave in (mechanism, hydraulics):
            slave.close()
        wall = time.perf_counter() - t0
        return Evaluation(mass[0], mass[1:], np.concatenate(ks), np.concatenate(ks_grad), labels,
                          dict(total=wall))


@dataclass
class OptimisationResult:
    design: np.ndarray
    history: list
    converged: bool
    reason: str
    evaluation: Evaluation


def optimise(scene, evaluator, max_iter=30, xtol=2e-2, ftol=1e-3, ctol=5e-3, move=0.2, out=None, report=print):
    """MMA loop; returns the last design (feasible within `ctol` when converged)."""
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
        f0, df0 = ev.mass / mass0, ev.mass_grad * span / mass0
        g, dg = ev.ks - 1.0, ev.ks_grad * span[None, :]
        change = np.max(np.abs(x - xold1)) if it > 1 else np.nan
        entry = dict(iteration=it, design=(lower + x * span).tolist(), mass=ev.mass, max_constraint=float(ev.ks.max()),
                     change=None if np.isnan(change) else float(change), time=time.perf_counter() - t0,
                     timing=ev.timing)
        history.append(entry)
        report(f"{it:3d} {ev.mass:11.4f} {ev.ks.max():10.4f} {change:8.4f} {entry['time']:8.2f}")
        if out is not None:
            write_history(out, scene, history)
        feasible = g.max() <= ctol
        if it > 1 and feasible and change < xtol and abs(f0 - f_prev) <= ftol * abs(f_prev):
            converged, reason = True, 'design and objective changes below tolerance, constraints satisfied'
            break
        if it == max_iter:
            break
        f_prev = f0
        xnew, *_, low, upp = mmasub(
            len(g), n, it, x[:, None], np.zeros((n, 1)), np.ones((n, 1)), xold1[:, None], xold2[:, None],
            f0, df0[:, None], g[:, None], dg, low[:, None] if low.ndim == 1 else low,
            upp[:, None] if upp.ndim == 1 else upp, 1.0, np.zeros((len(g), 1)), 1000.0 * np.ones((len(g), 1)),
            np.ones((len(g), 1)), move=move)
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


# ------------------------------------------------------------------------------------ plots
def plot_results(out, scene, result, stress_limit):
    """KS per element at the optimum (Fig. 2 of the study), convergence history."""
    import matplotlib
    matplotlib.use('Agg')
    import matplotlib.pyplot as plt
    ev = result.evaluation
    bodies = list(dict.fromkeys(b for b, _ in ev.labels))
    fig, axes = plt.subplots(1, len(bodies), figsize=(5 * len(bodies), 3.6), squeeze=False, sharey=True)
    for ax, b in zip(axes[0], bodies):
        sel = [i for i, (bb, _) in enumerate(ev.labels) if bb == b]
        ax.bar(np.arange(len(sel)), ev.ks[sel] * stress_limit / 1e6, color='tab:blue')
        ax.axhline(stress_limit / 1e6, color='tab:red', lw=1.5, label=f'limit {stress_limit / 1e6:.0f} MPa')
        ax.set_title(b)
        ax.set_xlabel('element')
        ax.grid(alpha=0.3, axis='y')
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


def most_loaded_state(scene, design):
    """Re-run the design (values only) and return (t, q, built system) at the peak stress.

    Scenes with a hydraulic input run the same coupling in process (the mechanism and
    cylinder libraries behind the master's algorithm, the evaluator's step and scheme);
    others run stand-alone.
    """
    from flexmbs.cosim import MechanismStepper
    from flexmbs.fe.beam import equivalent_stress
    from driver.master import LibraryMechanism, communication_step, cosimulate, library_pair, valve_command

    if has_cosimulation_input(scene):
        mech, hyd = library_pair(scene, design)
    else:
        mech, hyd = LibraryMechanism(MechanismStepper(scene, design, seeds=np.zeros((0, len(scene.design))))), None
    stepper = mech.m
    flex = [b for b in stepper.built.system.bodies if b.is_flexible]
    peak = [-1.0, None]

    def watch(*_):
        q = stepper.stepper.q
        s = max(equivalent_stress(*b.stresses(b.inv, q)).max() for b in flex)
        if s > peak[0]:
            peak[:] = [s, (stepper.stepper.t, q.copy())]

    if hyd is None:
        while stepper.stepper.t < scene.solver['end_time'] - 1e-12:
            mech.step(stepper.stepper.t, stepper.h)
            watch()
    else:
        cosimulate(mech, hyd, communication_step(scene), scene.solver['end_time'], 0, valve_command(scene),
                   stabilise=scene.cosimulation['stabilise'], corrections=scene.cosimulation['corrections'],
                   progress=watch)
    t, q = peak[1]
    return t, q, stepper.built.system


def plot_mechanism(out, scene, design, stress_limit):
    """The mechanism at its most loaded instant, beams coloured by their equivalent stress."""
    import matplotlib
    matplotlib.use('Agg')
    import matplotlib.pyplot as plt
    from flexmbs.fe.beam import equivalent_stress
    from flexmbs.kinematics import rotation_homogeneous

    t, q, system = most_loaded_state(scene, design)
    fig = plt.figure(figsize=(7.5, 5.5))
    ax = fig.add_subplot(projection='3d')
    cmap = plt.get_cmap('viridis')
    worst = 0.0
    for b in (b for b in system.bodies if b.is_flexible):
        A = rotation_homogeneous(q[b.p_idx])
        u = np.zeros(b.mesh.n_dof)
        u[b.elastic_map >= 0] = q[b.elastic_map[b.elastic_map >= 0]]
        xyz = q[b.R_idx] + (b.mesh.nodes + u.reshape(-1, 6)[:, :3]) @ A.T
        seq = equivalent_stress(*b.stresses(b.inv, q)).reshape(len(b.mesh.elements), -1).max(axis=1)
        worst = max(worst, seq.max())
        for (i, j), sv in zip(b.mesh.elements, seq):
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
    parser.add_argument('--out', type=Path, default=Path('out/optimize'), help='output folder (default out/optimize)')
    parser.add_argument('--no-plot', action='store_true', help='skip the plots')


def has_cosimulation_input(scene):
    """The scene has an actuator driven by a co-simulation master (`input = true`)."""
    return any(f.kind == 'actuator' and getattr(f, 'is_input', False) for f in scene.forces)


def make_evaluator(kind, scene, args):
    if kind == 'auto':
        kind = 'coupled' if has_cosimulation_input(scene) else 'inprocess'
    if kind == 'coupled':
        return CoupledEvaluator(scene, args.stress_limit, args.ks_rho)
    return InProcessEvaluator(scene, args.stress_limit, args.ks_rho)


def run(args):
    from driver.master import CoSimulationError
    from flexmbs.integrator import SolverError
    from flexmbs.scene import SceneError, load_scene

    try:
        scene = load_scene(resolve_scene(args.scene))
        evaluator = make_evaluator(args.evaluator, scene, args)
    except SceneError as exc:
        print(f'error: {exc}', file=sys.stderr)
        return 2
    print(f"optimising {scene.name}: {len(scene.design)} design variables "
          f"({', '.join(v.name for v in scene.design)}), stress limit {args.stress_limit / 1e6:g} MPa, "
          f"evaluator {type(evaluator).__name__}")
    try:
        result = optimise(scene, evaluator, max_iter=args.max_iter, xtol=args.xtol, ftol=args.ftol, ctol=args.ctol,
                          move=args.move, out=args.out)
    except (SolverError, CoSimulationError) as exc:
        print(f'error: the evaluation of a design failed: {exc}\nthe history so far is in {args.out}',
              file=sys.stderr)
        return 1
    except KeyboardInterrupt:
        print(f'interrupted; the history so far is in {args.out}', file=sys.stderr)
        return 130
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
        plot_mechanism(args.out, scene, result.design, args.stress_limit)
    lighter = summary['mass_reduction']
    print(f"mass {summary['initial_mass']:.3f} kg -> {summary['optimal_mass']:.3f} kg "
          f"({100 * abs(lighter):.1f} % {'lighter' if lighter >= 0 else 'heavier'}), "
          f"max KS {summary['max_ks_over_limit']:.4f} of the limit, "
          f"{len(summary['active_elements'])} active elements; results in {args.out}")
    return 0
