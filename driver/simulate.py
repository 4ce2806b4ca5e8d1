"""`python -m driver simulate SCENE`: run a scene stand-alone and write its outputs (CSV, NPZ) and a plot
(with `--vtk` also its flexible bodies' motion: driver/paraview.py)."""
import sys
import time
from pathlib import Path

from driver.progress import print_progress
from driver.scenes import resolve_scene


def add_arguments(parser):
    parser.add_argument('scene', help='scene file (.toml) or name of a shipped scene, e.g. flexible_pendulum')
    parser.add_argument('--end-time', type=float, help='end time [s] (default: the scene\'s solver.end_time)')
    parser.add_argument('--step-size', type=float, help='step size [s] (default: the scene\'s solver.step_size)')
    parser.add_argument('--every', type=int, help='record every k-th step (default: solver.output_every)')
    parser.add_argument('--out', type=Path, default=Path('out'), help='output directory (default: out/)')
    parser.add_argument('--no-plot', action='store_true', help='skip the PNG plot (and with --vtk the GIF)')
    parser.add_argument('--vtk', action='store_true', help='also write the flexible bodies\' motion, OUT/<scene>_motion.pvd '
                        '(VTK series for ParaView, element stress and displacement) and .gif: re-runs the scene')
    parser.add_argument('--open-inputs', action='store_true',
                        help='run actuators marked `input = true` with zero input force (by default such a scene '
                             'is refused: its force comes from a co-simulation master)')


def open_inputs_message(built):
    """Why a scene with co-simulation input actuators is not simulated stand-alone."""
    names = ', '.join(repr(a.name) for a in built.inputs)
    return (f"{built.scene.name}: actuator {names} is a co-simulation input (`input = true`); stand-alone it "
            f"carries no force and the mechanism falls under its own weight. Run it coupled "
            f"(python -m driver cosim / optimize), or pass --open-inputs to simulate it with zero input force.")


def plot(result, path):
    """One subplot per output and unit, all columns against time."""
    import matplotlib
    matplotlib.use('Agg')
    import matplotlib.pyplot as plt
    panels = []
    for name, cols in result.groups.items():
        for unit in dict.fromkeys(u for _, u in result.columns[cols]):
            panels.append((name, unit, [i for i in range(cols.start, cols.stop) if result.columns[i][1] == unit]))
    fig, axes = plt.subplots(len(panels), 1, figsize=(8, 2.2 * len(panels) + 0.6), sharex=True, squeeze=False)
    for ax, (name, unit, idx) in zip(axes[:, 0], panels):
        for i in idx:
            ax.plot(result.times, result.data[:, i], lw=1.0, label=result.columns[i][0].removeprefix(f'{name}.'))
        ax.set_ylabel(f'{name} [{unit}]')
        ax.grid(alpha=0.3)
        ax.legend(fontsize=7, ncol=min(len(idx), 6), loc='best')
    axes[-1, 0].set_xlabel('time [s]')
    fig.suptitle(result.name)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)


def run(args):
    from flexmbs.integrator import SolverError
    from driver.scenes import load_scene
    from flexmbs.scene_schema import SceneError
    from flexmbs.simulation import simulate

    path = resolve_scene(args.scene)
    try:
        built = load_scene(path).build()
    except SceneError as exc:
        print(f"error in {path}: {exc}", file=sys.stderr)
        return 2
    if built.inputs and not args.open_inputs:
        print(f"error: {open_inputs_message(built)}", file=sys.stderr)
        return 2
    name = built.scene.name
    print(f"{name}: {built.system.n} coordinates, {built.system.m} constraints, "
          f"{len(built.outputs)} outputs ({sum(len(o.columns) for o in built.outputs)} columns)")
    t0 = time.perf_counter()
    try:
        result = simulate(built, args.end_time, args.step_size, progress=print_progress, every=args.every)
    except SolverError as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 1
    args.out.mkdir(parents=True, exist_ok=True)
    stem = args.out / name
    result.to_csv(stem.with_suffix('.csv'))
    result.to_npz(stem.with_suffix('.npz'))
    written = [stem.with_suffix('.csv'), stem.with_suffix('.npz')]
    if not args.no_plot:
        plot(result, stem.with_suffix('.png'))
        written.append(stem.with_suffix('.png'))
    if args.vtk:
        from driver.paraview import record_motion, write_motion
        print(f"re-running {name} for the motion of its flexible bodies (VTK series{'' if args.no_plot else ', GIF'})")
        every = built.solver['output_every'] if args.every is None else args.every
        motion = record_motion(built.scene, None, args.end_time, args.step_size, every, coupled=False)
        written += write_motion(args.out, motion, animation=not args.no_plot)
    s = result.stats
    print(f"{s['steps']} steps of h = {s['step_size']:g} s to t = {result.times[-1]:g} s in {s['wall_time']:.2f} s "
          f"({s['steps_per_second']:.0f} steps/s, {s['newton_iterations'] / s['steps']:.2f} Newton iterations/step); "
          f"total {time.perf_counter() - t0:.2f} s")
    for group, cols in result.groups.items():
        block = result.data[:, cols]
        units = sorted({u for _, u in result.columns[cols]})
        print(f"  {group:24s} final {_fmt(block[-1])}  max|.| {abs(block).max():.4g} [{', '.join(units)}]")
    print('wrote ' + ', '.join(str(p) for p in written))
    return 0


def _fmt(values, most=4):
    text = ', '.join(f'{v:.4g}' for v in values[:most])
    return f'[{text}{", ..." if len(values) > most else ""}]'
