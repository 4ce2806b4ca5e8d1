"""`python -m driver optimize`: lightweight design on the semi-analytical design gradients (SLSQP, or MMA).

The problem, the methods, the choice of the default and the stopping rule: driver/optimisers.py (`optimise`).  Each iteration
is one simulation with direct-differentiation sensitivities (all design directions), through an
*evaluator* (driver/evaluators.py): `coupled` runs the two FMUs through the fmpy master (the default
when the scene has a hydraulic input), `inprocess` runs the library directly; a scene with
`[[load_cases]]` runs all its cases, coupled, on a runner (driver/load_case_evaluator.py).
`--reduction` runs the scene with Craig–Bampton reduced bodies (`reduced_scene`).  Writes to `--out`
the history after every iteration (history.json, history.csv), optimum.json, the plots and the
optimum's motion (driver/optimize_report.py).
"""
import argparse
import sys
from pathlib import Path

from driver.evaluators import CoupledEvaluator, InProcessEvaluator
from driver.load_case_evaluator import LoadCaseError, LoadCaseEvaluator
from driver.optimisers import METHODS, optimise
from driver.optimize_report import plot_results, summary_line, write_optimum, write_optimum_motion
from driver.progress import print_progress
from driver.runner import add_cluster_arguments, make_runner
from driver.scenes import has_cosimulation_input, resolve_scene

DEFAULT_SCENE = 'tyrolean_weir'


def add_arguments(parser):
    parser.add_argument('scene', nargs='?', default=DEFAULT_SCENE, help=f'scene (default: {DEFAULT_SCENE})')
    parser.add_argument('--evaluator', choices=('auto', 'coupled', 'inprocess'), default='auto',
                        help='coupled FMUs through the master, or the library in-process (auto: coupled if the '
                             'scene has a co-simulation input)')
    parser.add_argument('--stress-limit', type=float, default=100e6, help='stress limit [Pa] (default 100e6)')
    parser.add_argument('--ks-rho', type=float, default=100.0, help='KS aggregation parameter (default 100)')
    parser.add_argument('--max-iter', type=int, default=30, help='iteration limit (default 30)')
    parser.add_argument('--optimizer', choices=METHODS, default=METHODS[0],
                        help=f'{METHODS[0]} (scipy SLSQP, the default: it settles on the weir where MMA wanders, '
                             f'driver/optimisers.py) or mma (mmapy mmasub)')
    parser.add_argument('--move', type=float, default=None, help='MMA move limit on the scaled design (default 0.2; '
                                                                 'with --optimizer mma only)')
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


def parse_reduction(text):
    """`--reduction BODY=MODES[,BODY=MODES...]` as {body: modes} (modes an integer ≥ 0; an argparse type)."""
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
    from driver.scenes import load_scene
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


def make_evaluator(kind, scene, args):
    """The evaluator of `--evaluator` (a scene with load cases: all of them, coupled, on a runner)."""
    from flexmbs.scene_schema import SceneError
    if kind == 'auto':
        kind = 'coupled' if has_cosimulation_input(scene) else 'inprocess'
    if scene.load_cases:
        if kind != 'coupled':
            raise SceneError(f"load_cases: the load cases of {scene.name!r} run coupled (an `input = true` actuator "
                             f"and --evaluator coupled or auto), got --evaluator {args.evaluator}")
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
    from driver.scenes import load_scene
    from flexmbs.scene_schema import SceneError

    try:
        scene = load_scene(resolve_scene(args.scene))
        if args.reduction is not None:
            scene = reduced_scene(scene, args.reduction, args.out)
            print(f"reduced bodies ({', '.join(f'{b}: {m} modes' for b, m in args.reduction.items())}): "
                  f"scene file {scene.source}")
        if args.step is not None:
            step_refusal(scene, args)
        if args.move is not None and args.optimizer != 'mma':
            raise SceneError(f"--move is MMA's move limit; it has no meaning for --optimizer {args.optimizer} "
                             f"(add --optimizer mma)")
        if args.move is not None and not 0.0 < args.move <= 1.0:
            raise SceneError(f"--move must be in (0, 1] (a fraction of the scaled design range), got {args.move:g}")
        evaluator = make_evaluator(args.evaluator, scene, args)
    except SceneError as exc:
        print(f'error: {exc}', file=sys.stderr)
        return 2
    cases = f", load cases {', '.join(c.name for c in scene.load_cases)}" if scene.load_cases else ''
    print(f"optimising {scene.name}: {len(scene.design)} design variables "
          f"({', '.join(v.name for v in scene.design)}), stress limit {args.stress_limit / 1e6:g} MPa, "
          f"evaluator {type(evaluator).__name__}{cases}, optimizer {args.optimizer}")
    try:
        result = optimise(scene, evaluator, method=args.optimizer, max_iter=args.max_iter, xtol=args.xtol,
                          ftol=args.ftol, ctol=args.ctol, move=0.2 if args.move is None else args.move, out=args.out)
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
    summary = write_optimum(args.out, scene, result)
    if not args.no_plot:
        plot_results(args.out, scene, result, args.stress_limit)
        shown = evaluator.most_loaded_case(result.evaluation) if isinstance(evaluator, LoadCaseEvaluator) else scene
        write_optimum_motion(args.out, shown, result.design, args.step, args.stress_limit)
    print(summary_line(summary, args.out))
    return 0
