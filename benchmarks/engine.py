"""The mechanism engine: speed against other commits, work-precision, sensitivity cost, stability,
Newton iterations, the cost of geometric stiffening.

    python benchmarks/engine.py speed [--reference REV ...] [--repeat N] [--scenes-at REV] [--quick] [--skip-compile]
    python benchmarks/engine.py work-precision [--quick]
    python benchmarks/engine.py sensitivity [--quick]
    python benchmarks/engine.py stability [--quick]
    python benchmarks/engine.py newton [--scene NAME ...] [--end-time T ...]
    python benchmarks/engine.py stiffening [--repeats N]

Each subcommand prints its tables and writes them to benchmarks/results/ (the file names are given
in `python benchmarks/engine.py COMMAND --help`).  The step cost breakdown is
benchmarks/step_cost_breakdown.py.
"""
import argparse
import json
import math
import os
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

import harness as H

WEIR_CYCLES = ('tyrolean_weir', 'tyrolean_weir_coarse')


def weir_standalone(data):
    """The weir scene's dict driven by the stand-alone stroke servo of weir_mesh_convergence.py."""
    from weir_mesh_convergence import standalone       # puts fmu_src on sys.path: import after flexmbs
    return standalone(data)


# -------------------------------------------------------------------------------------------------- speed
SPEED_SCENES = {'tyrolean_weir': 3.2, 'flexible_pendulum': 0.5, 'slider_crank': 0.5}


def speed_arguments(p):
    p.add_argument('--reference', action='append', default=[], metavar='REV',
                   help='git commit, tag or branch of a reference engine, run beside this one (repeatable; '
                        'default: none). 0a15627 is the last pure-numpy engine')
    p.add_argument('--repeat', type=int, default=1, help='runs of each (engine, scene), engines in turns; the '
                                                         'median is reported')
    p.add_argument('--quick', action='store_true', help='a tenth of the simulated time')
    p.add_argument('--skip-compile', action='store_true', help='do not measure the compile into an empty cache')
    p.add_argument('--scenes-at', metavar='REV', help="run the scene files (models/, and the weir's servo drive of "
                   "benchmarks/weir_mesh_convergence.py) of this git revision on every engine, e.g. to repeat a "
                   "comparison made before the scenes changed (default: this tree's)")
    p.add_argument('--worker', nargs=4, help=argparse.SUPPRESS)


def speed_worker(engine, name, end_time, scenes):
    """Run one scene (models/NAME.toml under the folder `scenes`) on the engine at `engine` (an fmu_src
    folder); print a JSON line."""
    import tomllib
    sys.path[:0] = [str(engine), str(scenes / 'benchmarks')]
    from flexmbs.scene import load_scene
    from flexmbs.simulation import simulate
    import flexmbs
    with (scenes / 'models' / f'{name}.toml').open('rb') as fh:
        data = tomllib.load(fh)
    data.setdefault('scene', {}).setdefault('name', name)
    if name in WEIR_CYCLES:
        data = weir_standalone(data)
    assert Path(flexmbs.__file__).resolve().parent == (engine / 'flexmbs').resolve(), flexmbs.__file__
    compiled = sys.modules.get('flexmbs.compiled')       # None for the numpy engine
    t0 = time.process_time()
    simulate(load_scene(data).build(), end_time=max(0.02, end_time / 50))
    warm_up = time.process_time() - t0
    built = load_scene(data).build()
    t0 = time.process_time()
    r = simulate(built, end_time=end_time)
    cpu = time.process_time() - t0
    print(json.dumps(dict(cpu=cpu, warm_up=warm_up, kernel_load=compiled and compiled.LOAD_CPU_SECONDS,
                          kernel_load_wall=compiled and compiled.LOAD_SECONDS, steps=r.stats['steps'],
                          newton=r.stats['newton_iterations'], end_time=end_time)))


def speed_child(engine, name, end_time, scenes, env=None):
    out = subprocess.run([sys.executable, __file__, 'speed', '--worker', str(engine), name, str(end_time), str(scenes)],
                         capture_output=True, text=True, env=env)
    if out.returncode:                # e.g. an older engine refusing a key this tree's scene has
        return dict(error=(out.stderr.strip().splitlines() or [f'exit code {out.returncode}'])[-1])
    return json.loads(out.stdout.strip().splitlines()[-1])


def speed(a):
    """CPU seconds per simulated second of this engine and of reference engines (git revisions), in one run.

    Scenes: the stand-alone Tyrolean weir cycle (servo drive of weir_mesh_convergence.py, 3.2 s), the
    flexible pendulum and the slider-crank (0.5 s each).  Every (engine, scene) runs in its own process;
    each reference engine is `git archive`d from its revision (`--reference`, repeatable; without it only
    this engine is measured) and runs this tree's scene files: a reference that refuses a scene (a key it
    does not know yet) is reported as failed for that scene; --scenes-at REV runs the scene files of REV
    instead.  Reported per run: CPU time of the time loop (process time, after one short
    warm-up run), CPU s per simulated s, ms per step, Newton iterations per step, the warm-up's time.
    The compile time is measured with an empty kernel cache for every compiled engine (a first process
    compiles, a second fresh one only loads).  With --repeat N every (engine, scene) runs N times, the
    engines in turns, and the median CPU time is reported (with the least and the greatest).
    Writes benchmarks/results/engine_speed.{txt,json}.
    """
    if a.worker:
        return speed_worker(Path(a.worker[0]), a.worker[1], float(a.worker[2]), Path(a.worker[3]))
    scale = 0.1 if a.quick else 1.0
    for ref in a.reference + [a.scenes_at] * bool(a.scenes_at):
        H.commit_of(ref)                                   # a clear error before anything runs
    report = H.Report('engine_speed')
    report.line(f'this engine: {H.git("rev-parse", "--short", "HEAD")} (+ working tree); references: '
                f'{", ".join(a.reference) or "none"}; scene files of {a.scenes_at or "this tree"}')
    with tempfile.TemporaryDirectory() as tmp:
        scenes = (H.checkout(a.scenes_at, ['models', 'benchmarks/weir_mesh_convergence.py'], Path(tmp) / 'scenes')
                  if a.scenes_at else H.ROOT)
        engines = {ref: H.checkout(ref, ['fmu_src'], Path(tmp) / f'ref{i}') / 'fmu_src'
                   for i, ref in enumerate(a.reference)}
        engines['this engine'] = H.ROOT / 'fmu_src'
        for i, (label, eng) in enumerate(engines.items()):
            if a.skip_compile or not (eng / 'flexmbs' / 'compiled.py').exists():
                continue                                   # the numpy engine compiles nothing
            report.line(f'{label}: compiling the kernels into an empty cache (minutes) ...')
            cold = dict(os.environ, FLEXMBS_CACHE_DIR=str(Path(tmp) / f'kernel-cache-{i}'))
            for what in ('compiling the kernels into an empty cache', 'a second fresh process, same cache'):
                first = speed_child(eng, 'flexible_pendulum', 0.02, scenes, env=cold)
                if 'error' in first:
                    raise SystemExit(f'{label}: the compile run failed: {first["error"]}')
                report.line(f'{label}, {what}: import {first["kernel_load"]:.1f} s CPU '
                            f'({first["kernel_load_wall"]:.1f} s wall), then the first run {first["warm_up"]:.2f} s CPU')
        rows, ratios, data = [], [], []
        for name, T in SPEED_SCENES.items():
            runs = {label: [] for label in engines}
            for _ in range(a.repeat):
                for label, eng in engines.items():
                    runs[label].append(speed_child(eng, name, T * scale, scenes))
                    print(f'  {name}, {label}: ' + (f'{runs[label][-1]["cpu"]:.2f} s CPU' if 'cpu' in runs[label][-1]
                                                    else runs[label][-1]['error']), flush=True)
            res = {}
            for label, rs in runs.items():
                if any('error' in r for r in rs):
                    rows.append([name, label, 'failed: ' + next(r['error'] for r in rs if 'error' in r)[:100]]
                                + [''] * 7)
                    continue
                cpus = sorted(r['cpu'] for r in rs)
                r = res[label] = dict(rs[0], cpu=H.median(cpus))
                rows.append([name, label, f'{r["end_time"]:.2f}', r['steps'], f'{r["cpu"]:.2f}',
                             f'{r["cpu"] / r["end_time"]:.2f}', f'{1e3 * r["cpu"] / r["steps"]:.2f}',
                             f'{r["newton"] / r["steps"]:.2f}', f'{r["warm_up"]:.2f}', f'{cpus[0]:.2f}-{cpus[-1]:.2f}'])
                data.append(dict(scene=name, engine=label, cpus=cpus, **r))
            ratios += [f'{ref} / this engine, {name}: {res[ref]["cpu"] / res["this engine"]["cpu"]:.2f}x'
                       for ref in a.reference if ref in res and 'this engine' in res]
    report.table(['scene', 'engine', 'sim [s]', 'steps', 'CPU [s]', 'CPU s/sim s', 'ms/step', 'Newton/step',
                  'warm-up [s]', 'CPU range [s]'], rows, title=f'CPU time of the time loop, median of {a.repeat}')
    if ratios:
        report.line('', f'CPU time of a reference / this engine (medians of {a.repeat} runs each):',
                    *('  ' + r for r in sorted(ratios)))
    report.data['runs'] = data
    report.write()


# ----------------------------------------------------------------------------------------- work-precision
WP_SCENES = ('flexible_pendulum', 'slider_crank')
WP_RHOS = (1.0, 0.8, 0.5)
WP_FULL = dict(end_time=1.0, steps=(8e-3, 4e-3, 2e-3, 1e-3, 5e-4, 2.5e-4), h_ref=1e-4, profile_steps=200)
WP_QUICK = dict(end_time=0.25, steps=(4e-3, 2e-3, 1e-3, 5e-4), h_ref=1e-4, profile_steps=50)
#: the split of a step in the profile (names as harness.cumtime takes them)
STEP = 'flexmbs.integrator:GeneralizedAlpha.step'
STEP_PARTS = [
    ('compiled Newton iterations with a kept matrix (kernels.modified_newton)',
     ['flexmbs.compiled:kernels.modified_newton'], []),
    ('body residuals + Jacobians (bodies.py)', ['flexmbs.bodies:BodySet.jacobian'], []),
    ('body residuals only, modified-Newton iterations', ['flexmbs.bodies:BodySet.residual'], []),
    ('markers: jets (markers.py)', ['flexmbs.markers:MarkerSet.jets'], []),
    ('joints: constraint equations and marker Hessians (joints.py)', ['flexmbs.joints:ConstraintSet.evaluate'], []),
    ('assembly of F, J triplets and S (system.py)', ['flexmbs.system:System.evaluate', 'flexmbs.system:System.residual',
                                                     'flexmbs.system:System.iteration_matrix'],
     ['flexmbs.bodies:BodySet.jacobian', 'flexmbs.bodies:BodySet.residual', 'flexmbs.markers:MarkerSet.jets',
      'flexmbs.joints:ConstraintSet.evaluate']),
    ('factorisation (LU)', ['flexmbs.integrator:_Factor.__init__'], []),
    ('solve (LU back-substitution)', ['flexmbs.integrator:_Factor.solve'], []),
]


def wp_run(name, rho, h, end_time):
    """One run: (Result, median per-step wall time [s], positions (n_t, P, 3))."""
    from flexmbs.simulation import simulate
    built = H.scene(name, rho_inf=rho).build()
    marks = []
    res = simulate(built, end_time=end_time, step_size=h, progress=lambda p: marks.append(p.wall_time),
                   progress_interval=0.0)
    return res, float(np.median(np.diff(marks))), res.data[:, H.position_columns(res.columns)]


def work_precision(a):
    """Run time against global position error for the flexible pendulum and the slider-crank.

    For each scene, ρ∞ ∈ {1.0, 0.8, 0.5} and a range of step sizes h, the scene runs with
    `simulation.simulate`; its error is the maximum over the run of the global position error
    |r − r_ref| of its material points (pendulum: beam tip and midpoint; slider-crank: crank pin, rod
    midpoint and the slider), at the time steps shared with a fine reference (h = 1e-4, ρ∞ = 0.8).
    Per-step cost: the median of the run's per-step wall times.  Observed order: the least-squares slope
    of log(error) over log(h).  Then a cProfile (CPU clock) of a slider-crank run at h = 1e-3: the top
    functions and the split of a step.  Writes benchmarks/results/work_precision.{txt,json,png}.
    """
    from flexmbs.integrator import SolverError
    from flexmbs.simulation import simulate
    cfg = WP_QUICK if a.quick else WP_FULL
    report = H.Report('work_precision')
    report.line(f"work-precision: end time {cfg['end_time']} s, step sizes {cfg['steps']}, ρ∞ {WP_RHOS}")
    rows, curves = [], {}
    for name in WP_SCENES:
        ref, _, ref_pos = wp_run(name, 0.8, cfg['h_ref'], cfg['end_time'])
        report.line(f"{name}: reference h = {cfg['h_ref']:g} s, {ref.stats['steps']} steps, "
                    f"{ref.stats['wall_time']:.1f} s")
        for rho in WP_RHOS:
            for h in cfg['steps']:
                try:
                    res, per_step, pos = wp_run(name, rho, h, cfg['end_time'])
                except SolverError as exc:
                    rows.append([name, rho, f'{h:.2e}', '-', '-', '-', '-', '-', f'SolverError: {exc}'])
                    continue
                st = res.stats
                err = H.position_error(res.times, pos, ref.times, ref_pos)
                curves.setdefault((name, rho), []).append((h, st['wall_time'], err))
                rows.append([name, rho, f'{h:.2e}', st['steps'],
                             f"{st['coordinates']}+{st['constraints']}={st['coordinates'] + st['constraints']}",
                             f"{st['wall_time']:.2f}", f'{1e3 * per_step:.2f}',
                             f"{st['newton_iterations'] / st['steps']:.2f}", f'{err:.3e}'])
                print('  ' + '  '.join(str(c) for c in rows[-1]), flush=True)
    report.table(['scene', 'rho_inf', 'h [s]', 'steps', 'DOFs n+m=N', 'wall [s]', 'per step [ms]', 'Newton/step',
                  'max pos. error [m]'], rows, title='work-precision')
    report.line('', 'observed convergence order (least-squares slope of log error over log h):')
    for (name, rho), pts in curves.items():
        h, _, err = np.array(pts).T
        fit = float(np.polyfit(np.log(h), np.log(err), 1)[0]) if len(h) >= 2 else float('nan')
        local = ', '.join(f'{o:.2f}' for o in np.diff(np.log(err)) / np.diff(np.log(h)))
        report.line(f'  {name:18s} ρ∞ = {rho}: {fit:.2f}   (local: {local})')
    fig, (ax1, ax2) = H.figure(1, 2, figsize=(12, 5))
    colors, markers = dict(zip(WP_SCENES, ('tab:blue', 'tab:red'))), dict(zip(WP_RHOS, ('o', 's', '^')))
    for (name, rho), pts in curves.items():
        h, wall, err = np.array(pts).T
        style = dict(color=colors[name], marker=markers[rho], label=f'{name}, ρ∞ = {rho}')
        ax1.loglog(err, wall, **style)
        ax2.loglog(h, err, **style)
    hs = np.array(sorted({h for pts in curves.values() for h, _, _ in pts}))
    if len(hs):
        e0 = max(e for pts in curves.values() for _, _, e in pts)
        ax2.loglog(hs, e0 * (hs / hs[-1]) ** 2, 'k--', label='slope 2')
    ax1.set(xlabel='max global position error [m]', ylabel='wall time [s]', title='work-precision')
    ax2.set(xlabel='step size h [s]', ylabel='max global position error [m]', title='convergence')
    for ax in (ax1, ax2):
        ax.grid(True, which='both', alpha=0.3)
        ax.legend(fontsize=7)
    H.save_plot(fig, 'work_precision')
    n = cfg['profile_steps']
    built = H.scene('slider_crank').build()
    stats = H.profile(lambda: simulate(built, end_time=n * 1e-3, step_size=1e-3))
    per_step = (H.cumtime(stats, STEP) or float('nan')) / n
    report.line('', f"slider-crank, h = 1e-3 s, {n} steps under cProfile ({1e3 * per_step:.2f} ms/step with the "
                    f"profiler's overhead)", '', 'top 15 functions by internal time:', H.top_functions(stats, 15), '',
                'split of GeneralizedAlpha.step (cumulative CPU times):', H.breakdown(stats, STEP, STEP_PARTS))
    report.write()


# -------------------------------------------------------------------------------------- sensitivity cost
SENS_DIRECTIONS = (0, 1, 2, 4, 8)
SENS_TARGET = 1.5
SENS_FULL = dict(end_time=0.5, step_size=1e-3, repeats=3)
SENS_QUICK = dict(end_time=0.1, step_size=1e-3, repeats=3)
#: where the extra time of the tangents goes (names as harness.cumtime takes them)
TANGENT_PARTS = [
    ('whole run', ['flexmbs.sensitivity:simulate_with_sensitivities']),
    ('design partials (before the run)', ['flexmbs.sensitivity:DesignPartials.__init__']),
    ('GeneralizedAlpha.step', [STEP]),
    ('  evaluate F + Jacobian (System.evaluate)', ['flexmbs.system:System.evaluate']),
    ('  residual only (System.residual)', ['flexmbs.system:System.residual']),
    ('  iterations with a kept matrix (kernels.modified_newton)', ['flexmbs.compiled:kernels.modified_newton']),
    ('  LU factorisations', ['flexmbs.integrator:_Factor.__init__']),
    ('  _step_tangents', ['flexmbs.integrator:GeneralizedAlpha._step_tangents']),
    ('    _pseudo_load (integrator.py)', ['flexmbs.integrator:GeneralizedAlpha._pseudo_load']),
    ('    J_q, J_qd times tangents (System.state_jacobian_times)', ['flexmbs.system:System.state_jacobian_times']),
    ('    LU solves (all, incl. Newton)', ['flexmbs.integrator:_Factor.solve']),
    ('stress tangents (responses.py, KS and outputs)', ['flexmbs.responses:StressOperator.__call__']),
    ('KS aggregation (KSAggregate.add)', ['flexmbs.responses:KSAggregate.add']),
]


def sensitivity(a):
    """Cost of the direct-differentiation design sensitivities on the 3D slider-crank.

    Run time of `simulate_with_sensitivities` for 0, 1, 2, 4 and 8 directions (seed rows: random
    combinations of the 3 design variables, fixed seed) as a ratio to the plain `simulation.simulate` of
    the same scene and outputs, each the median of the repeats (wall and CPU time) taken in turns.  Finite
    differences cost n+1 (forward) and 2n (central) plain simulations.  Target: 8 directions cost at most
    0.5 extra simulations (ratio <= 1.5); if it is missed, a cProfile of the 0- and the 8-direction run
    shows where the extra time goes.  Writes benchmarks/results/sensitivity_cost.{txt,json,png}.
    """
    from flexmbs.sensitivity import simulate_with_sensitivities
    from flexmbs.simulation import simulate
    cfg = SENS_QUICK if a.quick else SENS_FULL
    scene = H.scene('slider_crank', positions_only=False)
    report = H.Report('sensitivity_cost')
    report.line(f"slider-crank: {cfg['end_time']} s at h = {cfg['step_size']} s, {len(scene.design)} design "
                f"variables, median of {cfg['repeats']} repeats in turns")
    rng = np.random.default_rng(0)
    seeds = {k: rng.standard_normal((k, len(scene.design))) for k in SENS_DIRECTIONS}
    run = dict(end_time=cfg['end_time'], step_size=cfg['step_size'])
    jobs = {'plain': lambda: simulate(scene.build(), **run)}
    jobs.update({k: (lambda s=seeds[k]: simulate_with_sensitivities(scene, seeds=s, **run)) for k in SENS_DIRECTIONS})
    runs = H.in_turns(jobs, cfg['repeats'])
    wall = {k: H.median(w for w, _, _ in rs) for k, rs in runs.items()}
    cpu = {k: H.median(c for _, c, _ in rs) for k, rs in runs.items()}
    partials = {k: H.median(r.stats.get('partials_time', 0.0) for _, _, r in rs) for k, rs in runs.items()}
    ratio = {k: wall[k] / wall['plain'] for k in SENS_DIRECTIONS}
    cpu_ratio = {k: cpu[k] / cpu['plain'] for k in SENS_DIRECTIONS}
    rows = [['plain simulate', '-', f"{wall['plain']:.2f}", f"{cpu['plain']:.2f}", '1.00', '1.00', '-', '-', '-']]
    for k in SENS_DIRECTIONS:
        fd = ('-', '-', '-') if k == 0 else (f'{k + 1} / {2 * k}', f'{(k + 1) / cpu_ratio[k]:.1f}x',
                                             f'{2 * k / cpu_ratio[k]:.1f}x')
        rows.append([f'{k} directions', f'{partials[k]:.2f}', f'{wall[k]:.2f}', f'{cpu[k]:.2f}',
                     f'{ratio[k]:.2f}', f'{cpu_ratio[k]:.2f}', *fd])
    report.table(['run', 'partials [s]', 'wall [s]', 'CPU [s]', 'ratio (wall)', 'ratio (CPU)', 'FD fwd/central [runs]',
                  'speed-up vs fwd', 'speed-up vs central'], rows, title='sensitivity cost')
    missed = max(ratio[8], cpu_ratio[8]) > SENS_TARGET
    report.line('', f"0 directions / plain simulate: {ratio[0]:.2f} (wall), {cpu_ratio[0]:.2f} (CPU)",
                f"extra cost per direction (8 directions): {(ratio[8] - 1) / 8:.3f} simulations (wall), "
                f"{(cpu_ratio[8] - 1) / 8:.3f} (CPU)",
                f"target ratio(8) <= {SENS_TARGET}: {'MISSED' if missed else 'met'} (wall {ratio[8]:.2f}, "
                f"CPU {cpu_ratio[8]:.2f})")
    fig, ax = H.figure(figsize=(8, 4.5))
    ks = [k for k in SENS_DIRECTIONS if k]
    x, w = np.arange(len(ks)), 0.27
    ax.bar(x - w, [cpu_ratio[k] for k in ks], w, label='direct differentiation (measured, CPU time)')
    ax.bar(x, [k + 1 for k in ks], w, label='forward differences (n+1 runs)')
    ax.bar(x + w, [2 * k for k in ks], w, label='central differences (2n runs)')
    ax.axhline(SENS_TARGET, color='k', ls='--', lw=1, label=f'target {SENS_TARGET}')
    ax.set_xticks(x, [str(k) for k in ks])
    ax.set(xlabel='directions', ylabel='run time / plain simulation', title='slider-crank sensitivity cost')
    ax.legend(fontsize=8)
    H.save_plot(fig, 'sensitivity_cost')
    if missed:
        prof = {k: H.profile(lambda s=s: simulate_with_sensitivities(scene, seeds=s, **run))
                for k, s in ((0, seeds[0]), (8, seeds[8]))}
        base = H.cumtime(prof[0], TANGENT_PARTS[0][1][0]) or float('nan')
        lines = ['', 'cumulative CPU times [s] under cProfile, 0 vs 8 directions (extra in % of the 0-direction run)',
                 f"{'':60s} {'k=0':>8s} {'k=8':>8s} {'extra':>8s} {'%':>6s}"]
        for label, names in TANGENT_PARTS:
            t = [[H.cumtime(prof[k], f) for f in names] for k in (0, 8)]
            if None in t[0] + t[1]:
                lines.append(f"{label:60s} {'n/a':>8s}")
                continue
            t0, t1 = sum(t[0]), sum(t[1])
            lines.append(f"{label:60s} {t0:8.3f} {t1:8.3f} {t1 - t0:8.3f} {100 * (t1 - t0) / base:6.1f}")
        report.line(*lines, '', 'top 15 functions by internal time, 8 directions:', H.top_functions(prof[8], 15))
    report.write()


# ------------------------------------------------------------------------------------------ stability map
STAB_FULL = dict(steps=(1e-3, 2e-3, 5e-3, 1e-2, 2e-2), rhos=(0.0, 0.3, 0.6, 0.8, 0.9, 1.0),
                 baumgarte=(0.0, 1.0, 10.0, 100.0, 1000.0), end_time=0.5, h_ref=2.5e-4)
STAB_QUICK = dict(steps=(2e-3, 1e-2, 2e-2), rhos=(0.0, 0.8, 1.0), baumgarte=(0.0, 10.0, 1000.0), end_time=0.3,
                  h_ref=5e-4)
STAB_TOL = 1e-3
BOUND_POS, BOUND_TAN = 10.0, 100.0


def stability_run(partials, seeds, rho, baumgarte, h, end_time):
    """One run: times, positions (n_t, P, 3), tangents (n_t, k, P, 3), max drift; raises SolverError."""
    from flexmbs.compiled import kernels
    from flexmbs.integrator import DesignTangents, GeneralizedAlpha
    scene = H.scene('slider_crank', rho_inf=rho, baumgarte_alpha=baumgarte, baumgarte_beta=baumgarte)
    built = scene.build()
    sysm, s = built.system, built.solver
    st = GeneralizedAlpha(sysm, built.q0, built.qd0, h, rho_inf=rho, tol=s['newton_tol'], max_iter=s['max_iterations'],
                          tangents=DesignTangents(partials.seeded(built, seeds), built.inputs))
    cols = H.position_columns([c for o in built.outputs for c in o.columns])
    times, pos, tans = [], [], []

    def record():
        times.append(st.t)
        pos.append(np.concatenate([o.values(st, built) for o in built.outputs])[cols])
        tans.append(np.concatenate([o.tangents(st, built) for o in built.outputs], axis=1)[:, cols])
        jets = sysm.jets(st.q, st.qd, st.qdd)
        phi = kernels.joint_phi(jets.y, jets.yd, jets.ydd, sysm.constraints.at(st.t))[0]
        p = st.q[sysm.constraints.p_idx]
        return max(np.max(np.abs(phi)), np.max(np.abs(np.sum(p * p, axis=1) - 1.0)))

    with np.errstate(all='ignore'):
        st.initialize()
        drift = record()
        for _ in range(max(1, math.ceil(end_time / h - 1e-9))):
            st.step()
            drift = max(drift, record())
    return np.array(times), np.array(pos), np.array(tans), float(drift)


def stability_point(point, ref):
    """Status and relative errors of a completed run against the reference."""
    times, pos, tans, drift = point
    rt, rpos, rtans, _ = ref
    scale_pos, scale_tan = np.max(np.abs(rpos)), np.max(np.abs(rtans))
    finite = np.all(np.isfinite(pos)) and np.all(np.isfinite(tans)) and math.isfinite(drift)
    bounded_pos = finite and np.max(np.abs(pos)) <= BOUND_POS * scale_pos
    bounded_tan = finite and np.max(np.abs(tans)) <= BOUND_TAN * scale_tan
    err = H.position_error(times, pos, rt, rpos) / scale_pos if finite else math.inf
    err_tan = H.position_error(times, tans, rt, rtans) / scale_tan if finite else math.inf
    return dict(status='ok' if bounded_pos and bounded_tan else 'SILENT', bounded=bool(bounded_pos),
                tangents_bounded=bool(bounded_tan), error=err, tangent_error=err_tan, drift=drift)


def largest_robust_h(points, b, rho, steps):
    """Largest h such that this and every smaller h of (b, ρ∞) is ok with an error below STAB_TOL."""
    best = None
    for h in sorted(steps):
        p = next(p for p in points if (p['baumgarte'], p['rho'], p['h']) == (b, rho, h))
        if not (p['status'] == 'ok' and p['error'] < STAB_TOL):
            break
        best = h
    return best


def stability(a):
    """Stability map of the 3D slider-crank: step size × ρ∞ × Baumgarte parameters.

    Each point runs the slider-crank's spin-up to 2 rev/s (0.5 s) with the generalized-α stepper and the
    tangents of one design direction (a fixed random combination of the 3 design variables), recording
    the global positions of the crank pin, the rod midpoint and the slider, their tangents and the
    position-level constraint drift max |Φ| (joint equations and Euler-parameter normalisations).  Per
    point: 'ok', the SolverError raised, or 'SILENT' (non-finite or unbounded values without an error:
    positions beyond 10×, tangents beyond 100× the reference's); errors against a fine reference
    (h_ref, ρ∞ = 0.8, α_B = β_B = 10 1/s) relative to its maximum; the drift.  Recommended defaults: the
    largest h at which the point and all smaller h are ok with a relative position error < 1e-3.
    Writes benchmarks/results/stability_map.{txt,json,png}.
    """
    from flexmbs.integrator import SolverError
    from flexmbs.sensitivity import DesignPartials
    cfg = STAB_QUICK if a.quick else STAB_FULL
    report = H.Report('stability_map')
    report.line(f"slider-crank, {cfg['end_time']} s; h {cfg['steps']}, ρ∞ {cfg['rhos']}, α_B = β_B {cfg['baumgarte']}")
    base = H.scene('slider_crank')
    partials = DesignPartials(base, base.start)
    seeds = np.random.default_rng(1).standard_normal((1, len(base.design)))
    t0 = time.perf_counter()
    ref = stability_run(partials, seeds, 0.8, 10.0, cfg['h_ref'], cfg['end_time'])
    report.line(f"reference: h = {cfg['h_ref']:g} s, ρ∞ = 0.8, α_B = β_B = 10: {time.perf_counter() - t0:.1f} s, "
                f"drift {ref[3]:.1e}")
    points = []
    for b in cfg['baumgarte']:
        for rho in cfg['rhos']:
            for h in cfg['steps']:
                t0 = time.perf_counter()
                try:
                    res = stability_point(stability_run(partials, seeds, rho, b, h, cfg['end_time']), ref)
                except SolverError as exc:
                    res = dict(status='error', message=str(exc), bounded=None, tangents_bounded=None,
                               error=math.nan, tangent_error=math.nan, drift=math.nan)
                res.update(baumgarte=b, rho=rho, h=h, wall=time.perf_counter() - t0)
                points.append(res)
                print(f"  α_B=β_B={b:g} ρ∞={rho} h={h:g}: {res['status']}  err {res['error']:.1e}  "
                      f"tangent err {res['tangent_error']:.1e}  drift {res['drift']:.1e}  "
                      f"({res['wall']:.1f} s) {res.get('message', '')}", flush=True)
    keys = ['baumgarte', 'rho', 'h', 'status', 'bounded', 'tangents_bounded', 'error', 'tangent_error', 'drift', 'wall']
    report.table(keys + ['message'], [[f'{p[k]:.2e}' if isinstance(p[k], float) and k not in ('rho', 'baumgarte')
                                       else p[k] for k in keys] + [p.get('message', '')] for p in points],
                 title='every point')
    silent = [p for p in points if p['status'] == 'SILENT']
    report.line('', f"solver errors: {sum(p['status'] == 'error' for p in points)} of {len(points)} points; "
                    f"silent garbage (bug): {len(silent)}")
    for p in silent:
        report.line(f"  SILENT: α_B = β_B = {p['baumgarte']:g}, ρ∞ = {p['rho']}, h = {p['h']:g}: bounded "
                    f"{p['bounded']}, tangents bounded {p['tangents_bounded']}, error {p['error']:.2e}")
    robust = {(b, rho): largest_robust_h(points, b, rho, cfg['steps']) for b in cfg['baumgarte'] for rho in cfg['rhos']}
    report.table(['α_B = β_B [1/s]'] + [f'ρ∞ = {r}' for r in cfg['rhos']],
                 [[f'{b:g}'] + [robust[(b, r)] or '-' for r in cfg['rhos']] for b in cfg['baumgarte']],
                 title=f'largest h with this and all smaller h ok and a relative position error < {STAB_TOL:g}')
    h_best = max((h for h in robust.values() if h), default=None)
    if h_best is None:
        report.line('', 'no setting is accurate at any step size of the grid')
    else:
        at_best = [p for p in points if p['h'] == h_best and robust[(p['baumgarte'], p['rho'])] == h_best]
        best = min(at_best, key=lambda p: p['error'])
        report.line('', f"recommended defaults: h = {h_best:g} s, ρ∞ = {best['rho']}, α_B = β_B = {best['baumgarte']:g} "
                        f"1/s (position error {best['error']:.1e}, tangent error {best['tangent_error']:.1e}, drift "
                        f"{best['drift']:.1e}); settings reaching the same h: "
                        f"{sorted((p['rho'], p['baumgarte']) for p in at_best)}")
    fields = (('error', 'position error (rel.)'), ('tangent_error', 'tangent error (rel.)'), ('drift', 'max |Φ| drift'))
    nb = len(cfg['baumgarte'])
    fig, axes = H.figure(len(fields), nb, figsize=(3.2 * nb, 8.5), squeeze=False)
    for col, b in enumerate(cfg['baumgarte']):
        for row, (key, title) in enumerate(fields):
            ax = axes[row][col]
            grid = np.full((len(cfg['rhos']), len(cfg['steps'])), np.nan)
            for p in points:
                if p['baumgarte'] == b and p['status'] == 'ok':
                    grid[cfg['rhos'].index(p['rho']), cfg['steps'].index(p['h'])] = np.log10(max(p[key], 1e-16))
            im = ax.imshow(grid, origin='lower', aspect='auto', cmap='viridis', vmin=-10, vmax=0)
            for p in points:
                if p['baumgarte'] == b and p['status'] != 'ok':
                    ax.text(cfg['steps'].index(p['h']), cfg['rhos'].index(p['rho']),
                            'E' if p['status'] == 'error' else '!', ha='center', va='center', color='red')
            ax.set_xticks(range(len(cfg['steps'])), [f'{h:g}' for h in cfg['steps']], fontsize=7, rotation=45)
            ax.set_yticks(range(len(cfg['rhos'])), [str(r) for r in cfg['rhos']], fontsize=7)
            ax.set_title(f'{title}\nα_B = β_B = {b:g}', fontsize=8)
            if col == 0:
                ax.set_ylabel('ρ∞')
            if row == len(fields) - 1:
                ax.set_xlabel('h [s]')
            fig.colorbar(im, ax=ax, label='log10')
    fig.suptitle('slider-crank stability map (E: SolverError, !: silent garbage)', fontsize=10)
    H.save_plot(fig, 'stability_map', dpi=110)
    report.data['points'] = points
    report.write()


# ------------------------------------------------------------------------------------- Newton iterations
NEWTON_TOLERANCES = (1e-8, 1e-9, 1e-10, 1e-11, 1e-12)
NEWTON_LEVELS = (1e-2, 1e-4, 1e-6, 1e-8, 1e-10)


def cycles():
    """{weir scene: the times [s] of its cleaning cycle's phases} (weir_mesh_convergence.py)."""
    from weir_mesh_convergence import CYCLES
    return CYCLES


def newton_scene(name):
    from flexmbs.scene import load_scene
    data = H.scene_data(name)
    return load_scene(weir_standalone(data) if data['scene']['name'] in WEIR_CYCLES else data)


def groups_of(system):
    """(label, indices into z) of every body's frame and elastic q̈, every joint's λ, the normalisations."""
    groups = []
    for b in system.bodies:
        groups.append((f'q̈ {b.name} frame', b.idx[:7]))
        if b.nf:
            groups.append((f'q̈ {b.name} elastic', b.f_idx))
    i = system.n
    for j in system.joints:
        groups.append((f'λ {j.name} ({j.kind})', np.arange(i, i + len(j.equations))))
        i += len(j.equations)
    groups.append(('λ normalisations', np.arange(i, system.N)))
    return groups


def group_errors(e, z, n, groups):
    """Per group: max|e| over the group / (1 + max|z|) over q̈ or λ (the stepper's scaling)."""
    scale = 1.0 + np.max(np.abs(z[:n])), 1.0 + np.max(np.abs(z[n:]), initial=0.0)
    return {g: np.max(np.abs(e[idx])) / scale[int(idx[0] >= n)] for g, idx in groups}


def logged_run(built, end_time, tol=None):
    """A plain run; per step the iterates (z, fresh) and the result z; the stepper at the end."""
    from flexmbs.simulation import new_stepper, step_count
    if tol is not None:
        built.solver['newton_tol'] = tol
    system = built.system
    st = new_stepper(built, built.solver['step_size'])
    st.dense = False                # the Python iterations (SuperLU), whose every iterate calls `residual` /
    st.initialize()                 # `evaluate`: the same steps as the compiled ones (tests/test_newton.py)
    calls = []
    residual, evaluate = system.residual, system.evaluate
    system.residual = lambda t, q, qd, z: calls.append((z.copy(), False)) or residual(t, q, qd, z)
    system.evaluate = lambda t, q, qd, z: calls.append((z.copy(), True)) or evaluate(t, q, qd, z)
    steps = []
    try:
        for _ in range(step_count(built.solver['end_time'] if end_time is None else end_time, st.h)):
            calls.clear()
            st.step()
            steps.append(dict(t=st.t, iterates=list(calls), z=np.concatenate([st.qdd, st.lam]), q=st.q.copy(),
                              qd=st.qd.copy()))
    finally:
        del system.residual, system.evaluate
    return st, steps


def linear_predictor(roots):
    """Weights c of z⁰ = Σ_i c_i z_{n−k+1+i} exact for the sequences r^n, r in roots."""
    return -np.poly(roots)[1:][::-1]


def counts_section(name, st, steps):
    lines = [f'1. {name}: {len(steps)} steps of {st.h:g} s, newton_tol {st.tol:g}: '
             f'{np.mean([len(s["iterates"]) for s in steps]):.2f} iterations, '
             f'{np.mean([sum(f for _, f in s["iterates"]) for s in steps]):.2f} Jacobians per step']
    if name in cycles():
        edges = (0.0, *cycles()[name], np.inf)
        labels = ('rest', 'extend', 'hold', 'retract', 'settle')
        for lo, hi, label in zip(edges[:-1], edges[1:], labels):
            sel = [s for s in steps if lo < s['t'] <= hi]
            if sel:
                lines.append(f'   {label:8s} t in ({lo:g}, {hi:g}] s: {len(sel):3d} steps, '
                             f'{np.mean([len(s["iterates"]) for s in sel]):.2f} iterations, '
                             f'{np.mean([sum(f for _, f in s["iterates"]) for s in sel]):.2f} Jacobians per step')
    return lines


def predictor_section(st, steps, groups):
    from flexmbs.compiled import kernels
    n, rho = st.sys.n, st.rho_inf
    Z = [s['z'] for s in steps]
    predictors = {'z⁰ = z_n': [1.0], 'z⁰ = (1−ρ∞) z_n + ρ∞ z_{n−1} (the stepper)': [1.0, -rho],
                  'z⁰ = 2 z_n − z_{n−1}': [1.0, 1.0], 'exact for 1, n, (−ρ∞)^n': [1.0, 1.0, -rho],
                  'exact for 1, (−ρ∞)^n, n(−ρ∞)^n': [1.0, -rho, -rho]}
    lines = ['', '2. predictor error z_{n+1} − z⁰, scaled, median over steps 5.. (the stepper\'s own z⁰ '
                 'from its first iterate; the others on the logged solutions)', '']
    rows = {}
    for label, roots in predictors.items():
        c = linear_predictor(roots)
        own = label.endswith('(the stepper)')
        z0 = [steps[m]['iterates'][0][0] if own else sum(ci * Z[m - len(c) + i] for i, ci in enumerate(c))
              for m in range(4, len(Z))]
        rows[label] = [group_errors(Z[m] - p, Z[m], n, groups) for m, p in zip(range(4, len(Z)), z0)]
        total = [kernels.scaled_correction(Z[m] - p, Z[m], n) for m, p in zip(range(4, len(Z)), z0)]
        lines.append(f'   {label:46s} all {np.median(total):9.2e}')
    stepper = rows['z⁰ = (1−ρ∞) z_n + ρ∞ z_{n−1} (the stepper)']
    lines += ['', f'   per group, the stepper\'s predictor: {"median":>9s} {"90 %":>9s}']
    for g, _ in groups:
        v = [e[g] for e in stepper]
        lines.append(f'   {g:40s} {np.median(v):9.2e} {np.quantile(v, 0.9):9.2e}')
    return lines


def corrections(step, n):
    """Scaled corrections of one step and the corrections themselves."""
    from flexmbs.compiled import kernels
    zs = [z for z, _ in step['iterates']] + [step['z']]
    dz = [b - a for a, b in zip(zs[:-1], zs[1:])]
    return [kernels.scaled_correction(d, z, n) for d, z in zip(dz, zs[1:])], dz


def fall_section(st, steps, groups):
    n = st.sys.n
    hist = [corrections(s, n) for s in steps]
    kmax = max(len(e) for e, _ in hist)
    lines = ['', '3. median scaled correction at iteration k (over the steps that reach k)', '']
    for k in range(kmax):
        v = [e[k] for e, _ in hist if len(e) > k]
        lines.append(f'   k = {k + 1:2d}: {np.median(v):9.2e}  ({len(v)} steps)')
    lines += ['', '   iterations per step with a scaled correction above ' +
              ', '.join(f'{lv:g}: {np.mean([sum(x > lv for x in e) for e, _ in hist]):.2f}' for lv in NEWTON_LEVELS)]
    lines += ['', '4. per group, median over steps 5.. of the scaled first and second correction', '',
              f'   {"group":40s} {"first":>9s} {"second":>9s}']
    first = [group_errors(d[0], s['z'], n, groups) for s, (_, d) in zip(steps[4:], hist[4:])]
    second = [group_errors(d[1], s['z'], n, groups) for s, (_, d) in zip(steps[4:], hist[4:]) if len(d) > 1]
    for g, _ in groups:
        lines.append(f'   {g:40s} {np.median([e[g] for e in first]):9.2e} {np.median([e[g] for e in second]):9.2e}')
    return lines


def blocks(system, t, q, qd, z):
    """J_z, J_q, J_q̇ (dense) at a point."""
    system.evaluate(t, q, qd, z)
    Jz = system.iteration_matrix(0.0, 0.0, True).copy()
    return Jz, system.iteration_matrix(1.0, 0.0, True) - Jz, system.iteration_matrix(0.0, 1.0, True) - Jz


def contraction(S_old, S, groups):
    """Spectral radius of I − S_old⁻¹ S and the group where its eigenvector is largest."""
    w, V = np.linalg.eig(np.eye(len(S)) - np.linalg.solve(S_old, S))
    i = int(np.argmax(np.abs(w)))
    v = np.abs(V[:, i])
    return abs(w[i]), max(groups, key=lambda g: np.max(v[g[1]]))[0]


def matrix_age_section(built, st, steps, groups, ages=(1, 3, 10)):
    system, n = built.system, built.system.n
    bp, gp = st.beta_p, st.gamma_p
    lines = ['', '5. contraction ρ(I − S_old⁻¹ S) of a matrix kept from k steps before, at the solution of '
                 'the step shown', '']
    point = lambda s: (s['t'], s['q'], s['qd'], s['z'])
    for m in (len(steps) // 4, len(steps) // 2):
        if m < max(ages):
            continue
        now = steps[m]
        ref = blocks(system, *point(now))
        S = ref[0] + bp * ref[1] + gp * ref[2]
        lines.append(f'   at t = {now["t"]:.2f} s:')
        for k in ages:
            old = steps[m - k]
            then = blocks(system, *point(old))
            r_all, where = contraction(then[0] + bp * then[1] + gp * then[2], S, groups)
            parts = []
            for i, label in enumerate(('J_z', 'J_q', 'J_q̇')):
                mix = list(ref)
                mix[i] = then[i]
                parts.append(f'{label} {contraction(mix[0] + bp * mix[1] + gp * mix[2], S, groups)[0]:.1e}')
            z_mix = now['z'].copy()
            z_mix[n:] = old['z'][n:]
            lam = blocks(system, now['t'], now['q'], now['qd'], z_mix)
            parts.append(f'λ {contraction(lam[0] + bp * lam[1] + gp * lam[2], S, groups)[0]:.1e}')
            lines.append(f'     k = {k:2d}: {r_all:.1e} (eigenvector largest in {where}); only from then: '
                         + ', '.join(parts))
    return lines


def tolerance_section(scene, end_time):
    ref_st, ref = logged_run(scene.build(), end_time, tol=1e-14)
    n = ref_st.sys.n
    fidx = np.concatenate([b.f_idx for b in ref_st.sys.bodies] + [np.zeros(0, int)]).astype(int)
    joint_rows = slice(n, ref_st.sys.N - len(ref_st.sys.bodies))
    Q_ref = np.array([s['q'] for s in ref])
    L_ref = np.array([s['z'][joint_rows] for s in ref])
    rel = lambda a, b: np.max(np.abs(a - b)) / np.max(np.abs(b)) if b.size else 0.0
    lines = ['', f'6. newton_tol against a solve with newton_tol = 1e-14 '
                 f'({np.mean([len(s["iterates"]) for s in ref]):.2f} iterations per step); '
                 'max over the run, relative to the largest value', '',
             f'   {"newton_tol":>10s} {"iterations":>10s} {"Jacobians":>9s} {"q":>9s} {"elastic q":>9s} {"joint λ":>9s}']
    for tol in NEWTON_TOLERANCES:
        _, run = logged_run(scene.build(), end_time, tol=tol)
        Q = np.array([s['q'] for s in run])
        L = np.array([s['z'][joint_rows] for s in run])
        lines.append(f'   {tol:10.0e} {np.mean([len(s["iterates"]) for s in run]):10.2f} '
                     f'{np.mean([sum(f for _, f in s["iterates"]) for s in run]):9.2f} {rel(Q, Q_ref):9.2e} '
                     f'{rel(Q[:, fidx], Q_ref[:, fidx]):9.2e} {rel(L, L_ref):9.2e}')
    return lines


def newton_measure(name, end_time):
    scene = newton_scene(name)
    built = scene.build()
    st, steps = logged_run(built, end_time)
    groups = groups_of(built.system)
    lines = [f'{name}, {end_time if end_time is not None else built.solver["end_time"]} s, N = {built.system.N}', '']
    lines += counts_section(name, st, steps)
    lines += predictor_section(st, steps, groups)
    lines += fall_section(st, steps, groups)
    lines += matrix_age_section(built, st, steps, groups)
    lines += tolerance_section(scene, end_time)
    return lines + ['', '']


def newton_arguments(p):
    p.add_argument('--scene', nargs='+', default=['tyrolean_weir', 'slider_crank', 'flexible_pendulum'])
    p.add_argument('--end-time', nargs='+', type=float, default=[3.2, 0.2, 0.2], help='one per scene [s]')


def newton(a):
    """Why a step takes the Newton iterations it takes: where the corrections are and how they fall.

    Per scene (the stand-alone Tyrolean weir with the servo drive of weir_mesh_convergence.py, and any
    other models/ scene as it is), a plain run at the scene's step size and tolerance, every Newton
    iterate z_k = [q̈, λ] logged from the calls of `System.residual` / `System.evaluate` (the latter: a
    fresh Jacobian; the stepper takes its Python iterations on the sparse LU, whose steps are the compiled
    ones' to round-off).
    Corrections are scaled like the stepper's convergence test.  Reported: 1. iterations and Jacobians
    per step (per phase of the weir's cycle); 2. the predictor error per group of unknowns, for the
    stepper's predictor and other linear ones; 3. the median scaled correction at iteration k and the
    iterations spent above 1e-2 … 1e-10; 4. the groups where the first and second corrections are
    largest; 5. the contraction ρ(I − S_old⁻¹ S) of a matrix kept k steps; 6. a tolerance sweep against
    newton_tol = 1e-14.  Writes benchmarks/results/newton_iterations.{txt,json}.
    """
    if len(a.end_time) != len(a.scene):
        raise SystemExit(f'--end-time needs one value per scene ({len(a.scene)}), got {len(a.end_time)}')
    report = H.Report('newton_iterations')
    for name, T in zip(a.scene, a.end_time):
        report.line(*newton_measure(name, T))
    report.write()


# ------------------------------------------------------------------------------------ geometric stiffening
def stiffening_arguments(p):
    p.add_argument('--repeats', type=int, default=3)
    p.add_argument('--end-time', type=float, default=1.0, help='simulated time of the pendulum and slider-crank [s]')


def with_stiffening(data, on):
    for b in data['bodies'].values():
        if b['type'] == 'flexible':
            b['geometric_stiffening'] = on
    return data


def stiffening(a):
    """Cost and effect of the geometric-stiffening option.

    For the flexible pendulum and the 3D slider-crank: wall time of a run (1 s) with the option off and on
    (median of the repeats, taken in turns, ratio in the same run) and the largest change of the recorded
    outputs.  For the Tyrolean weir driven stand-alone by the position servo of weir_mesh_convergence.py:
    the change of every element's KS value.  Writes benchmarks/results/geometric_stiffening_cost.{txt,json}.
    """
    from flexmbs.scene import load_scene
    from flexmbs.sensitivity import simulate_with_sensitivities
    from flexmbs.simulation import simulate
    report = H.Report('geometric_stiffening_cost')
    rows = []
    for name in ('flexible_pendulum', 'slider_crank'):
        scenes = {on: load_scene(with_stiffening(H.scene_data(name), on)) for on in (False, True)}
        runs = H.in_turns({on: (lambda s=s: simulate(s.build(), end_time=a.end_time).data) for on, s in scenes.items()},
                          a.repeats)
        off, on = (H.median(w for w, _, _ in runs[flag]) for flag in (False, True))
        data = {flag: runs[flag][-1][2] for flag in (False, True)}
        change = np.max(np.abs(data[True] - data[False]) / (np.max(np.abs(data[False]), axis=0) + 1e-300))
        rows.append([name, f'{off:.2f}', f'{on:.2f}', f'{on / off:.2f}', f'{change:.2e} (relative to each column\'s max)'])
    ks, wall = {}, {}
    for on in (False, True):
        scene = load_scene(with_stiffening(weir_standalone(H.scene_data('tyrolean_weir')), on))
        wall[on], _, r = H.timed(lambda: simulate_with_sensitivities(scene, seeds=np.zeros((0, len(scene.design)))))
        ks[on] = np.concatenate([v[0] for v in r.ks.values()])
    rel = np.abs(ks[True] - ks[False]) / np.abs(ks[False])
    rows.append(['tyrolean_weir', f'{wall[False]:.2f}', f'{wall[True]:.2f}', f'{wall[True] / wall[False]:.2f}',
                 f'KS change: max {100 * rel.max():.3f} %, of the max KS '
                 f'{100 * abs(ks[True].max() - ks[False].max()) / ks[False].max():.3f} %'])
    report.table(['scene', 'off [s]', 'on [s]', 'on/off', 'change'], rows, title='geometric stiffening: wall time, '
                 f'median of {a.repeats} (the weir: one run), and the change of the outputs')
    report.write()


COMMANDS = {
    'speed': (speed_arguments, speed),
    'work-precision': (H.quick_option('short runs, fewer step sizes'), work_precision),
    'sensitivity': (H.quick_option('short runs'), sensitivity),
    'stability': (H.quick_option('coarse grid, short runs'), stability),
    'newton': (newton_arguments, newton),
    'stiffening': (stiffening_arguments, stiffening),
}

if __name__ == '__main__':
    H.cli(__doc__, COMMANDS)
