"""`python -m driver cosim`: the coupled mechanism + hydraulic cylinder through their FMUs.

Builds the FMU pair for the scene (driver/fmus.py), runs the master (driver/master.py)
with progress output, and writes out/<scene>_cosim.csv (interface histories with
their tangents, pressures), out/<scene>_cosim.png, out/<scene>.ssp (when the valve
command is constant: an SSP start value is a number) and, with --cross-check DIR, the FMI
cross-check folders of both FMUs.  The communication step and the valve command are the
scene's `[cosimulation]` step and valve_command (driver.master.communication_step,
valve_command) unless --step or --valve give them.
"""
import argparse
import sys
import time
from pathlib import Path

import numpy as np

from driver.fmus import build_pair
from driver.fmu_slave import CoSimulationError, close_all, open_pair
from driver.master import CouplingDivergedError, communication_step, constant_command, cosimulate, valve_command
from driver.progress import print_progress
from driver.scenes import resolve_scene

#: the small coupled scene (1000 mechanism steps per second of motion); the weir's coupled cycle is
#: what `python -m driver optimize` runs
DEFAULT_SCENE = 'lever_cylinder'
HYDRAULIC_MONITORS = ('pressure_a', 'pressure_b', 'flow_relief')


def add_arguments(parser):
    parser.add_argument('--scene', default=DEFAULT_SCENE, help=f'coupled scene: a shipped name or a scene file (default {DEFAULT_SCENE})')
    parser.add_argument('--step', type=positive_step, default=None,
                        help="communication step H [s] (default: the scene's [cosimulation] step, else its "
                             "solver step)")
    parser.add_argument('--end-time', type=positive_step, default=None,
                        help="end time [s] (default: the scene's solver end_time)")
    parser.add_argument('--valve', type=constant_valve_command, default=None,
                        help="constant valve command u, -1..1 (default: the scene's [cosimulation] valve_command "
                             "u(t), else 0)")
    parser.add_argument('--scheme', choices=('gauss-seidel', 'jacobi'), default='gauss-seidel')
    parser.add_argument('--plain', action='store_true', help='no Jacobian stabilisation (zero-order hold)')
    parser.add_argument('--corrections', type=int, default=None,
                        help="correction passes per step, 0..20 (default: the scene's [cosimulation] corrections "
                             "for stabilised Gauss-Seidel, else 0)")
    parser.add_argument('--directions', type=int, default=None,
                        help='directional derivatives to propagate (default: number of design variables)')
    parser.add_argument('--out', type=Path, default=Path('out'), help='output directory (default out/)')
    parser.add_argument('--cross-check', type=Path,
                        help='also export the FMI cross-check layout below this folder (the FMUs at their default '
                             'parameters: not for a scene whose [cosimulation] hydraulics table sets any)')
    parser.add_argument('--no-plot', action='store_true', help='skip the PNG plot (and with --vtk the GIF)')
    parser.add_argument('--vtk', action='store_true', help="also write the flexible bodies' motion, "
                        "OUT/<scene>_cosim_motion.pvd (VTK series for ParaView) and .gif: re-runs the coupling in process")


def positive_step(text):
    """The --step argument: a number > 0 [s]."""
    h = float(text)
    if not h > 0.0:
        raise argparse.ArgumentTypeError(f"must be > 0, got {h:g}")
    return h


def constant_valve_command(text):
    """The --valve argument: a number in [-1, 1]."""
    u = float(text)
    if not -1.0 <= u <= 1.0:
        raise argparse.ArgumentTypeError(f"must be in [-1, 1], got {u:g}")
    return u


def corrections_refusal(args):
    """Why --corrections cannot apply, '' if it can (checked before the scene is loaded)."""
    from flexmbs.scene_schema import MAX_COUPLING_CORRECTIONS
    if args.corrections is None:
        return ''
    if not 0 <= args.corrections <= MAX_COUPLING_CORRECTIONS:
        return f"--corrections must be in 0..{MAX_COUPLING_CORRECTIONS}, got {args.corrections}"
    if args.corrections and not (args.scheme == 'gauss-seidel' and not args.plain):
        return "--corrections repeats stabilised Gauss–Seidel steps; not with --plain or --scheme jacobi"
    return ''


def coupling_corrections(args, scene):
    """Correction passes per step: --corrections, else the scene's for stabilised Gauss–Seidel, else 0."""
    if args.corrections is not None:
        return args.corrections
    return scene.cosimulation['corrections'] if args.scheme == 'gauss-seidel' and not args.plain else 0


def recorded_inputs(result, command):
    """Inputs each FMU received at the communication points in the last pass of each step
    (Gauss–Seidel): for the cross-check.  `command` = the valve command u(t) [-]."""
    H = result.times[1] - result.times[0]
    secant = np.append(np.diff(result.stroke) / H, np.diff(result.stroke)[-1] / H)
    gains = np.vstack([result.gains, result.gains[-1:]])
    force = np.append(result.force_input, result.force_input[-1])
    rate = np.append(result.force_rate, result.force_rate[-1])
    return {'HydraulicCylinder': (result.times, {'stroke': result.stroke, 'velocity': secant,
                                                 'valve_command': np.array([command(t) for t in result.times])}),
            'FlexibleMechanism': (result.times, {'actuator_force': force, 'actuator_force_dstroke': gains[:, 0],
                                                 'actuator_force_dvelocity': gains[:, 1],
                                                 'actuator_force_rate': rate})}


def plot(result, k, path, title):
    import matplotlib
    matplotlib.use('Agg')
    import matplotlib.pyplot as plt
    rows = [('stroke [m]', result.stroke, result.stroke_tangent), ('velocity [m/s]', result.velocity,
                                                                    result.velocity_tangent),
            ('force [N]', result.force, result.force_tangent)]
    fig, axes = plt.subplots(len(rows), 2, figsize=(11, 7), sharex=True)
    for (label, values, tangents), (ax, dax) in zip(rows, axes):
        ax.plot(result.times, values, lw=1.0)
        ax.set_ylabel(label)
        for i in range(k):
            dax.plot(result.times, tangents[:, i], lw=0.8, label=f'direction {i}')
        dax.set_ylabel(f'd {label.split()[0]} / d design')
        for a in (ax, dax):
            a.grid(alpha=0.3)
    if k:
        axes[0, 1].legend(fontsize=7)
    for a in axes[-1]:
        a.set_xlabel('time [s]')
    fig.suptitle(title)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)


def run(args):
    from driver.scenes import load_scene
    from flexmbs.scene_schema import SceneError
    from driver.ssp import export_cross_check, write_ssp

    refusal = corrections_refusal(args)
    if refusal:
        print(f'error: {refusal}', file=sys.stderr)
        return 2
    try:
        scene = load_scene(resolve_scene(args.scene))
    except SceneError as exc:
        print(f'error: {exc}', file=sys.stderr)
        return 2
    hydraulic_start = scene.cosimulation['hydraulics']
    if args.cross_check and hydraulic_start:
        print(f"error: --cross-check: the cross-check runs each FMU with its default parameters and the recorded "
              f"inputs only, but {scene.name!r} sets hydraulic parameters in [cosimulation] hydraulics "
              f"({', '.join(sorted(hydraulic_start))}); its reference would not be this run", file=sys.stderr)
        return 2
    k = len(scene.design) if args.directions is None else args.directions
    end_time = scene.solver['end_time'] if args.end_time is None else args.end_time
    step = communication_step(scene) if args.step is None else args.step
    corrections = coupling_corrections(args, scene)
    command = valve_command(scene) if args.valve is None else constant_command(args.valve)
    hydraulic_fmu, mechanism_fmu = build_pair(scene.source, ndir=max(k, 8))
    if args.valve is not None:
        valve = f'u = {args.valve:g}'
    elif scene.cosimulation['valve_command'] is not None:
        valve = 'u(t) of [cosimulation]'
    else:
        valve = 'u = 0 (no valve_command)'
    print(f"{scene.name}: {len(scene.design)} design variables, {k} directions, H = {step:g} s, "
          f"{args.scheme}{'' if args.plain else ' stabilised'}, {corrections} corrections per step, {valve}")
    t0 = time.perf_counter()
    slaves = []
    try:
        slaves += open_pair(hydraulic_fmu, mechanism_fmu, k, hydraulic_start=hydraulic_start,
                            monitors=HYDRAULIC_MONITORS)
        mechanism, hydraulics = slaves
        result = cosimulate(mechanism, hydraulics, step, end_time, k, command,
                            args.scheme, not args.plain, corrections, progress=print_progress)
        responses = {n: mechanism.read([n])[0] for n in ('mass',)}
    except (CoSimulationError, CouplingDivergedError) as exc:
        print(f"error: the co-simulation failed: {exc}", file=sys.stderr)
        return 1
    finally:
        close_all(slaves)
    wall = time.perf_counter() - t0
    args.out.mkdir(parents=True, exist_ok=True)
    stem = args.out / f'{scene.name}_cosim'
    cols = {'time [s]': result.times, 'stroke [m]': result.stroke, 'velocity [m/s]': result.velocity,
            'force [N]': result.force}
    for i in range(k):
        cols |= {f'stroke_tangent[{i}] [m]': result.stroke_tangent[:, i],
                 f'velocity_tangent[{i}] [m/s]': result.velocity_tangent[:, i],
                 f'force_tangent[{i}] [N]': result.force_tangent[:, i]}
    cols |= {'dforce_dstroke gain [N/m]': np.append(result.gains[:, 0], np.nan),
             'dforce_dvelocity gain [N s/m]': np.append(result.gains[:, 1], np.nan)}
    cols |= {f'{name} [{"Pa" if "pressure" in name else "m3/s"}]': v for name, v in result.monitors.items()}
    np.savetxt(stem.with_suffix('.csv'), np.column_stack(list(cols.values())), delimiter=',',
               header=','.join(cols), comments='', fmt='%.10g')
    written = [stem.with_suffix('.csv')]
    if not args.no_plot:
        plot(result, k, stem.with_suffix('.png'), f'{scene.name}: co-simulation, H = {step:g} s')
        written.append(stem.with_suffix('.png'))
    if args.vtk:
        from driver.paraview import record_motion, write_motion
        print(f"re-running the coupling in process (values only) for the motion (VTK series{'' if args.no_plot else ', GIF'})")
        motion = record_motion(scene, None, end_time, coupled=True, coupling=dict(
            step=step, command=command, scheme=args.scheme, stabilise=not args.plain, corrections=corrections))
        written += write_motion(args.out, motion, animation=not args.no_plot, stem=f'{stem.name}_motion')
    commands = {command(t) for t in result.times}
    if len(commands) == 1:
        written.append(write_ssp(args.out / f'{scene.name}.ssp', scene.name, mechanism_fmu, hydraulic_fmu,
                                 {'hydraulics.valve_command': commands.pop(),
                                  **{f'hydraulics.{name}': v for name, v in hydraulic_start.items()}},
                                 step, end_time))
    else:
        print("no SSP file: the valve command varies in time, and an SSP start value is a constant")
    if args.cross_check:
        written += export_cross_check(args.cross_check, scene.name, {'HydraulicCylinder': hydraulic_fmu,
                                                         'FlexibleMechanism': mechanism_fmu},
                                      recorded_inputs(result, command),
                                      {'HydraulicCylinder': ['force', 'pressure_a', 'pressure_b'],
                                       'FlexibleMechanism': ['stroke', 'velocity', 'mass']},
                                      step, end_time)
    print(f"{len(result.times) - 1} communication steps in {wall:.2f} s; final stroke {result.stroke[-1]:.5g} m, "
          f"force {result.force[-1]:.5g} N, structural mass {responses['mass']:.5g} kg")
    print('wrote ' + ', '.join(str(p) for p in written))
    return 0
