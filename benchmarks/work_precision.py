"""Work-precision benchmark: run time against accuracy for the flexible pendulum and the slider-crank.

For each scene, ρ∞ ∈ {1.0, 0.8, 0.5} and a range of step sizes h, the scene runs with
`simulation.simulate`; its error is the maximum over the run of the global position
error |r − r_ref| of its material points (pendulum: beam tip and midpoint; slider-crank:
crank pin, rod midpoint and the slider), compared at the time steps shared with a fine
reference (h = 1e-4, ρ∞ = 0.8).  Only these positions are recorded (no stresses).
The per-step cost is the median of the per-step wall times of the run (robust to load
spikes from other processes on the machine); the total wall time is also reported.
The observed convergence order is the least-squares slope of log(error) over log(h).

Then a cProfile of a slider-crank run: the top functions by internal time and the split
of a step's time into body residual/Jacobian, markers, joints, assembly, LU and solve.

    python benchmarks/work_precision.py [--quick]

Writes benchmarks/results/work_precision.{csv,png} and work_precision_profile.txt.
"""

import numpy as np

import _common as C
from flexmbs.bodies import BodySet
from flexmbs.integrator import GeneralizedAlpha, SolverError, _Factor
from flexmbs.joints import ConstraintSet
from flexmbs.markers import MarkerSet
from flexmbs.simulation import simulate
from flexmbs.system import System

SCENES = ('flexible_pendulum', 'slider_crank')
RHOS = (1.0, 0.8, 0.5)
FULL = dict(end_time=1.0, steps=(8e-3, 4e-3, 2e-3, 1e-3, 5e-4, 2.5e-4), h_ref=1e-4, profile_steps=200)
QUICK = dict(end_time=0.25, steps=(4e-3, 2e-3, 1e-3, 5e-4), h_ref=1e-4, profile_steps=50)


def run(name, rho, h, end_time):
    """One run: (Result, median per-step wall time [s], positions (n_t, P, 3))."""
    built = C.scene(name, rho_inf=rho).build()
    marks = []
    res = simulate(built, end_time=end_time, step_size=h, progress=lambda p: marks.append(p.wall_time),
                   progress_interval=0.0)
    return res, float(np.median(np.diff(marks))), res.data[:, C.position_columns(res.columns)]


def observed_order(hs, errs):
    """Least-squares slope of log(err) over log(h)."""
    return float(np.polyfit(np.log(hs), np.log(errs), 1)[0]) if len(hs) >= 2 else float('nan')


def sweep(cfg):
    rows, curves = [], {}
    for name in SCENES:
        ref, _, ref_pos = run(name, 0.8, cfg['h_ref'], cfg['end_time'])
        print(f"{name}: reference h = {cfg['h_ref']:g} s, {ref.stats['steps']} steps, "
              f"{ref.stats['wall_time']:.1f} s", flush=True)
        for rho in RHOS:
            for h in cfg['steps']:
                try:
                    res, per_step, pos = run(name, rho, h, cfg['end_time'])
                except SolverError as exc:
                    rows.append([name, rho, f'{h:.2e}', '-', '-', '-', '-', '-', f'SolverError: {exc}'])
                    continue
                st = res.stats
                err = C.position_error(res.times, pos, ref.times, ref_pos)
                curves.setdefault((name, rho), []).append((h, st['wall_time'], err))
                rows.append([name, rho, f'{h:.2e}', st['steps'],
                             f"{st['coordinates']}+{st['constraints']}={st['coordinates'] + st['constraints']}",
                             f"{st['wall_time']:.2f}", f'{1e3 * per_step:.2f}',
                             f"{st['newton_iterations'] / st['steps']:.2f}", f'{err:.3e}'])
                print('  ' + '  '.join(str(c) for c in rows[-1]), flush=True)
    return rows, curves


def plot(curves, path):
    import matplotlib
    matplotlib.use('Agg')
    import matplotlib.pyplot as plt
    fig, (ax1, ax2) = plt.subplots(1, 2, figsize=(12, 5))
    colors = dict(zip(SCENES, ('tab:blue', 'tab:red')))
    markers = dict(zip(RHOS, ('o', 's', '^')))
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
    fig.tight_layout()
    fig.savefig(path, dpi=120)


def step_profile(n_steps):
    """cProfile of a slider-crank run at h = 1e-3: top functions and the split of GeneralizedAlpha.step."""
    built = C.scene('slider_crank').build()
    stats = C.profile(lambda: simulate(built, end_time=n_steps * 1e-3, step_size=1e-3))
    parts = [
        ('body residuals + Jacobians (bodies.py)', [BodySet.jacobian], []),
        ('body residuals only, modified-Newton iterations', [BodySet.residual], []),
        ('markers: jets (markers.py)', [MarkerSet.jets], []),
        ('joints: constraint equations and marker Hessians (joints.py)', [ConstraintSet.evaluate], []),
        ('assembly of F, J triplets and S (system.py)', [System._evaluate, System.iteration_matrix],
         [BodySet.jacobian, BodySet.residual, MarkerSet.jets, ConstraintSet.evaluate]),
        ('factorisation (LU)', [_Factor.__init__], []),
        ('solve (LU back-substitution)', [_Factor.solve], []),
    ]
    per_step = C.cumtime(stats, GeneralizedAlpha.step) / n_steps
    text = (f"slider-crank, h = 1e-3 s, {n_steps} steps under cProfile ({1e3 * per_step:.2f} ms/step with the "
            f"profiler's overhead)\n\ntop 15 functions by internal time:\n{C.top_functions(stats, 15)}\n\n"
            f"split of GeneralizedAlpha.step (cumulative CPU times):\n"
            f"{C.breakdown_text(C.breakdown(stats, GeneralizedAlpha.step, parts))}")
    return text


def main():
    cfg = C.configuration(__doc__, FULL, QUICK, 'short runs, fewer step sizes')
    print(f"work-precision: end time {cfg['end_time']} s, step sizes {cfg['steps']}, ρ∞ {RHOS}", flush=True)
    rows, curves = sweep(cfg)
    print()
    C.table(['scene', 'rho_inf', 'h [s]', 'steps', 'DOFs n+m=N', 'wall [s]', 'per step [ms]', 'Newton/step',
             'max pos. error [m]'], rows, C.RESULTS / 'work_precision.csv')
    print('\nobserved convergence order (least-squares slope of log error over log h):')
    for (name, rho), pts in curves.items():
        h, _, err = np.array(pts).T
        local = ', '.join(f'{o:.2f}' for o in np.diff(np.log(err)) / np.diff(np.log(h)))
        print(f'  {name:18s} ρ∞ = {rho}: {observed_order(h, err):.2f}   (local: {local})')
    plot(curves, C.RESULTS / 'work_precision.png')
    print(f"\nplot: {C.RESULTS / 'work_precision.png'}\n")
    text = step_profile(cfg['profile_steps'])
    print(text)
    (C.RESULTS / 'work_precision_profile.txt').write_text(text + '\n')


if __name__ == '__main__':
    main()
