"""`python -m driver study SCENE`: a design of experiments over design variables and load parameters.

Parameters (`--vary PATH=LOW:HIGH`, repeatable; default: every design variable over its bounds):

    design.<name>          a design variable [its unit]
    force_scale.<force>    factor on a point or torque force [-] (a load-case key)
    hydraulics.<name>      a hydraulic FMU parameter [SI], e.g. hydraulics.temperature [K]

The loads apply on top of the scene, or of one of its `[[load_cases]]` (`--case NAME`);
each sampled load is checked as a load case is (docs/scene_format.md).  Samples: a full
factorial grid of `--levels` values per parameter, or a Latin hypercube of `--samples`
points (scipy.stats.qmc, `--seed`).  Each sample is one coupled co-simulation of the FMU
pair with all design directions, run on dask.distributed (driver/runner.py: a LocalCluster
with one worker process per core, `--scheduler ADDRESS`, or `--workers 0` in this process).

Writes to `--out` (out/study): `study.csv`, one row per sample: its parameters, status
(ok / failed and the error), mass [kg], max KS (of σ_eq/σ_lim over all elements) and the
element where it is, the gradients of mass and max KS with respect to every design
variable (the max KS's gradient is that of its element), and the KS of every element;
`study.npz` with the same arrays (KS gradients of every element included); `study.png`,
max KS and mass over each parameter (design parameters with their gradient as tangents).
A failed sample is reported and written as such; the others' results are kept.
"""
import itertools
import sys
import time
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from driver.scenes import has_cosimulation_input, resolve_scene

KINDS = ('design', 'force_scale', 'hydraulics')


@dataclass(frozen=True)
class Parameter:
    """A varied quantity: `kind` in KINDS, its name, the range [low, high] and unit; an `integer` one
    (a hydraulic iteration or substep count) takes the nearest integer of each sample."""
    kind: str
    name: str
    low: float
    high: float
    unit: str
    integer: bool = False

    @property
    def label(self):
        return f'{self.kind}.{self.name}'


def parse_parameter(text, scene):
    """`PATH=LOW:HIGH` for this scene (SceneError naming what is wrong)."""
    from dataclasses import fields
    from flexmbs.scene_schema import SceneError
    from hydraulics.circuit import CircuitParameters
    path, _, span = text.partition('=')
    kind, _, name = path.partition('.')
    try:
        low, high = (float(x) for x in span.split(':'))
    except ValueError:
        raise SceneError(f"--vary {text!r}: expected PATH=LOW:HIGH with numbers, e.g. hydraulics.temperature="
                         f"273.15:313.15") from None
    if kind not in KINDS:
        raise SceneError(f"--vary {text!r}: the path starts with one of {list(KINDS)}, got {kind!r}")
    if not low < high:
        raise SceneError(f"--vary {text!r}: LOW must be < HIGH")
    if kind == 'design':
        variables = {v.name: v for v in scene.design}
        if name not in variables:
            raise SceneError(f"--vary {text!r}: unknown design variable (defined: {list(variables)})")
        v = variables[name]
        if low < v.lower or high > v.upper:
            raise SceneError(f"--vary {text!r}: outside the bounds of design.{name} [{v.lower:g}, {v.upper:g}]")
        return Parameter(kind, name, low, high, v.unit)
    circuit = {f.name: f for f in fields(CircuitParameters)}
    known = circuit.get(name) if kind == 'hydraulics' else None
    parameter = Parameter(kind, name, low, high, known.metadata.get('unit', '') if known else '',
                          known is not None and known.type in (int, 'int'))
    for value in (low, high):                  # the load-case checks at both ends of the range
        try:
            load_table(scene, None, [parameter], [value])
        except SceneError as exc:
            raise SceneError(f"--vary {text!r}: {exc}") from None
    return parameter


def load_table(scene, base, parameters, values, name='sample'):
    """The checked load case of one sample: `base` (a LoadCase or None) with the sampled loads."""
    from driver.load_cases import load_case
    table = {'name': name, 'force_scale': dict(base.force_scale) if base else {},
             'hydraulics': dict(base.hydraulics) if base else {}}
    if base is not None and base.valve_command is not None:
        table['valve_command'] = base.valve_command
    for p, x in zip(parameters, values):
        if p.kind != 'design':
            table[p.kind][p.name] = int(x) if p.integer else float(x)
    return load_case(scene, table)


def samples(parameters, method, n_samples, levels, seed):
    """(n, len(parameters)) sample values: a full factorial grid or a Latin hypercube."""
    low = np.array([p.low for p in parameters])
    high = np.array([p.high for p in parameters])
    if method == 'grid':
        values = np.array(list(itertools.product(*[np.linspace(a, b, levels) for a, b in zip(low, high)])))
    else:
        from scipy.stats import qmc
        values = qmc.scale(qmc.LatinHypercube(d=len(parameters), seed=seed).random(n_samples), low, high)
    integer = [p.integer for p in parameters]
    values[:, integer] = np.round(values[:, integer])
    return values


def requests(scene, fmus, parameters, values, base, stress_limit, ks_rho, end_time):
    """One runner Request per sample row, with the scene's text and the FMU pair `fmus` (Payloads), and the
    text of the load-case scene written for a sample with loads."""
    from driver.load_cases import case_scene
    from driver.runner import Payload, Request
    names = [v.name for v in scene.design]
    loads = any(p.kind != 'design' for p in parameters)
    shared = Payload.of(case_scene(scene, base).source) if base is not None and not loads else None
    scene_payload = Payload.of(scene.source)
    out = []
    for i, row in enumerate(values):
        design = scene.start.copy()
        for p, x in zip(parameters, row):
            if p.kind == 'design':
                design[names.index(p.name)] = x
        case = (Payload.of(case_scene(scene, load_table(scene, base, parameters, row, f'sample{i:04d}')).source)
                if loads else shared)
        out.append(Request(f'sample {i}', scene_payload, fmus, tuple(design), stress_limit, ks_rho, case=case,
                           end_time=end_time))
    return out


def table(scene, parameters, values, outcomes):
    """CSV header and rows, and the arrays for the NPZ file."""
    names = [v.name for v in scene.design]
    first = next((o.evaluation for o in outcomes if o.evaluation is not None), None)
    labels = [f'{b}.{e}' for b, e in first.labels] if first else []
    header = (['sample', 'status', 'wall_s'] + [f'{p.label} [{p.unit or "-"}]' for p in parameters]
              + ['mass [kg]', 'max_ks [-]', 'max_ks_element']
              + [f'dmass_d{n} [kg/{v.unit}]' for n, v in zip(names, scene.design)]
              + [f'dmax_ks_d{n} [1/{v.unit}]' for n, v in zip(names, scene.design)]
              + [f'ks[{label}] [-]' for label in labels] + ['error'])
    rows = []
    n, k, ne = len(outcomes), len(names), len(labels)
    arrays = dict(values=values, parameters=np.array([p.label for p in parameters]), ok=np.zeros(n, bool),
                  mass=np.full(n, np.nan), mass_grad=np.full((n, k), np.nan), ks=np.full((n, ne), np.nan),
                  ks_grad=np.full((n, ne, k), np.nan), labels=np.array(labels), design_variables=np.array(names))
    for i, (row, o) in enumerate(zip(values, outcomes)):
        cells = [str(i), 'ok' if o.error is None else 'failed', f'{o.wall:.3f}'] + [f'{x:.10g}' for x in row]
        ev = o.evaluation
        if ev is None:
            cells += [''] * (3 + 2 * k + ne) + [o.error.replace('\n', ' ').replace(',', ';')]
        else:
            worst = int(np.argmax(ev.ks))
            cells += ([f'{ev.mass:.12g}', f'{ev.ks[worst]:.12g}', labels[worst]]
                      + [f'{g:.10g}' for g in ev.mass_grad] + [f'{g:.10g}' for g in ev.ks_grad[worst]]
                      + [f'{x:.10g}' for x in ev.ks] + [''])
            arrays['ok'][i], arrays['mass'][i], arrays['mass_grad'][i] = True, ev.mass, ev.mass_grad
            arrays['ks'][i], arrays['ks_grad'][i] = ev.ks, ev.ks_grad
        rows.append(','.join(cells))
    return ','.join(header), rows, arrays


def plot(path, scene, parameters, arrays):
    """Max KS and mass over each parameter; for a design parameter the gradient as a short tangent."""
    import matplotlib
    matplotlib.use('Agg')
    import matplotlib.pyplot as plt
    ok = arrays['ok']
    names = [v.name for v in scene.design]
    max_ks = np.nanmax(np.where(ok[:, None], arrays['ks'], np.nan), axis=1, initial=-np.inf)
    worst = np.argmax(np.nan_to_num(arrays['ks'], nan=-np.inf), axis=1)
    fig, axes = plt.subplots(2, len(parameters), figsize=(3.6 * len(parameters), 6), squeeze=False, sharey='row')
    for j, p in enumerate(parameters):
        x = arrays['values'][:, j]
        for ax, y, grads, what in ((axes[0, j], max_ks, None, 'max KS of σ_eq/σ_lim [-]'),
                                   (axes[1, j], arrays['mass'], arrays['mass_grad'], 'structural mass [kg]')):
            ax.plot(x[ok], y[ok], 'o', ms=4, color='tab:blue')
            if p.kind == 'design':
                c = names.index(p.name)
                slope = (arrays['ks_grad'][np.arange(len(x)), worst, c] if grads is None else grads[:, c])
                half = 0.04 * (p.high - p.low)
                for xi, yi, si in zip(x[ok], y[ok], slope[ok]):
                    ax.plot([xi - half, xi + half], [yi - si * half, yi + si * half], '-', lw=1, color='tab:red')
            ax.set_xlabel(f'{p.label} [{p.unit or "-"}]')
            ax.grid(alpha=0.3)
            if j == 0:
                ax.set_ylabel(what)
        axes[0, j].plot(x[~ok], np.full((~ok).sum(), np.nanmin(max_ks[ok]) if ok.any() else 0.0), 'x',
                        color='black', label='failed')
    for ax in axes[0]:
        ax.axhline(1.0, color='tab:red', lw=0.8)                     # the stress limit
    fig.suptitle(f'{scene.name}: {len(ok)} samples ({(~ok).sum()} failed); red: gradient')
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)


def run_study(scene, parameters, values, base, runner, stress_limit=100e6, ks_rho=100.0, end_time=None,
              report=None):
    """Evaluate every sample row on the runner; the runner's outcomes in row order."""
    from driver.fmus import build_pair
    from driver.runner import Payload, report_outcome
    fmus = tuple(Payload.of(p) for p in build_pair(scene.source, ndir=max(len(scene.design), 1)))
    return runner.map(requests(scene, fmus, parameters, values, base, stress_limit, ks_rho, end_time),
                      report or report_outcome)


# ------------------------------------------------------------------------------------ CLI
def add_arguments(parser):
    from driver.runner import add_cluster_arguments
    parser.add_argument('scene', help='coupled scene: a shipped name or a scene file')
    parser.add_argument('--vary', action='append', default=[], metavar='PATH=LOW:HIGH',
                        help='a parameter and its range: design.<name>, force_scale.<force>, hydraulics.<name> '
                             '(repeat; default: every design variable over its bounds)')
    parser.add_argument('--method', choices=('lhs', 'grid'), default='lhs',
                        help='Latin hypercube (default) or full factorial grid')
    parser.add_argument('--samples', type=int, default=8, help='Latin hypercube samples (default 8)')
    parser.add_argument('--levels', type=int, default=3, help='grid values per parameter (default 3)')
    parser.add_argument('--seed', type=int, default=0, help='Latin hypercube seed (default 0)')
    parser.add_argument('--case', help='the scene load case the loads apply to (default: the scene itself)')
    parser.add_argument('--end-time', type=float, help="stop each co-simulation at this time [s] (default: the "
                                                       "scene's solver.end_time)")
    parser.add_argument('--stress-limit', type=float, default=100e6, help='stress limit [Pa] (default 100e6)')
    parser.add_argument('--ks-rho', type=float, default=100.0, help='KS aggregation parameter (default 100)')
    add_cluster_arguments(parser)
    parser.add_argument('--out', type=Path, default=Path('out/study'), help='output folder (default out/study)')
    parser.add_argument('--no-plot', action='store_true', help='skip the plot')


def run(args):
    from driver.runner import make_runner
    from driver.scenes import load_scene
    from flexmbs.scene_schema import SceneError
    try:
        scene = load_scene(resolve_scene(args.scene))
        cases = {c.name: c for c in scene.load_cases}
        if args.case is not None and args.case not in cases:
            raise SceneError(f"--case {args.case!r}: no such load case in {scene.name} (defined: {list(cases)})")
        texts = args.vary or [f'design.{v.name}={v.lower!r}:{v.upper!r}' for v in scene.design]
        parameters = [parse_parameter(t, scene) for t in texts]
        if args.samples < 1 or args.levels < 2:
            raise SceneError(f"--samples must be >= 1 and --levels >= 2, got {args.samples}, {args.levels}")
        if args.end_time is not None and not args.end_time > 0.0:
            raise SceneError(f"--end-time must be > 0 s, got {args.end_time!r}")
        if not has_cosimulation_input(scene):
            raise SceneError(f"{scene.name}: a study runs the coupled FMUs; the scene has no `input = true` actuator")
    except SceneError as exc:
        print(f'error: {exc}', file=sys.stderr)
        return 2
    values = samples(parameters, args.method, args.samples, args.levels, args.seed)
    print(f"study of {scene.name}: {len(values)} samples ({args.method}) over "
          f"{', '.join(p.label for p in parameters)}{f', load case {args.case}' if args.case else ''}")
    t0 = time.perf_counter()
    runner = make_runner(args.scheduler, args.workers)
    try:
        outcomes = run_study(scene, parameters, values, cases.get(args.case), runner, args.stress_limit,
                             args.ks_rho, args.end_time)
    finally:
        runner.close()
    header, rows, arrays = table(scene, parameters, values, outcomes)
    args.out.mkdir(parents=True, exist_ok=True)
    (args.out / 'study.csv').write_text('\n'.join([header, *rows]) + '\n')
    np.savez(args.out / 'study.npz', **arrays)
    if not args.no_plot:
        plot(args.out / 'study.png', scene, parameters, arrays)
    failed = [o for o in outcomes if o.error is not None]
    print(f"{len(outcomes) - len(failed)} of {len(outcomes)} samples ok in {time.perf_counter() - t0:.1f} s; "
          f"results in {args.out}")
    for o in failed:
        print(f"  {o.name} failed: {o.error}", file=sys.stderr)
    return 1 if failed else 0
