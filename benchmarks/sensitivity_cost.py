"""Cost of the direct-differentiation design sensitivities on the 3D slider-crank.

Run time of `simulate_with_sensitivities` for 0, 1, 2, 4 and 8 directions (seed rows:
random combinations of the 3 design variables, fixed seed), as a ratio to the plain
simulation (`simulation.simulate` of the same built scene with the same outputs),
each the median of the repeats (wall and CPU time; the plot shows CPU), interleaved in the same run so that all see the same
machine load.  Finite differences cost n+1 (forward) and 2n (central) plain
simulations for n directions.  Target: 8 directions cost at most 0.5 extra
simulations (ratio <= 1.5).  If the target is missed, a cProfile of the 0- and the
8-direction run shows where the extra time goes.

    python benchmarks/sensitivity_cost.py [--quick]

Writes benchmarks/results/sensitivity_cost.{csv,png} and sensitivity_cost_profile.txt.
"""
import statistics

import numpy as np

import _common as C
from flexmbs import outputs
from flexmbs.integrator import GeneralizedAlpha, _Factor
from flexmbs.compiled import kernels
from flexmbs.responses import KSAggregate, StressOperator
from flexmbs.sensitivity import DesignPartials, simulate_with_sensitivities
from flexmbs.simulation import simulate
from flexmbs.system import System

DIRECTIONS = (0, 1, 2, 4, 8)
TARGET = 1.5
FULL = dict(end_time=0.5, step_size=1e-3, repeats=3)
QUICK = dict(end_time=0.1, step_size=1e-3, repeats=3)


def seed_matrix(k, n, rng):
    return rng.standard_normal((k, n))


def measure(scene, cfg):
    """Median wall and CPU times [s] of the plain run and of each number of directions (repeats
    interleaved) and the median time of the design partials."""
    rng = np.random.default_rng(0)
    seeds = {k: seed_matrix(k, len(scene.design), rng) for k in DIRECTIONS}
    run = dict(end_time=cfg['end_time'], step_size=cfg['step_size'])
    jobs = {'plain': lambda: simulate(scene.build(), **run)}
    jobs.update({k: (lambda s=seeds[k]: simulate_with_sensitivities(scene, seeds=s, **run)) for k in DIRECTIONS})
    walls, cpus, partials = ({key: [] for key in jobs} for _ in range(3))
    for r in range(cfg['repeats']):
        for key, job in jobs.items():
            wall, cpu, res = C.timed(job)
            walls[key].append(wall)
            cpus[key].append(cpu)
            partials[key].append(res.stats.get('partials_time', 0.0))
        print(f"  repeat {r + 1} (wall/CPU): " + ', '.join(f'{key}: {walls[key][-1]:.2f}/{cpus[key][-1]:.2f} s'
                                                       for key in jobs), flush=True)
    med = lambda d: {key: statistics.median(v) for key, v in d.items()}
    return med(walls), med(cpus), med(partials)


def plot(ratios, path):
    import matplotlib
    matplotlib.use('Agg')
    import matplotlib.pyplot as plt
    ks = [k for k in DIRECTIONS if k]
    x = np.arange(len(ks))
    fig, ax = plt.subplots(figsize=(8, 4.5))
    w = 0.27
    ax.bar(x - w, [ratios[k] for k in ks], w, label='direct differentiation (measured, CPU time)')
    ax.bar(x, [k + 1 for k in ks], w, label='forward differences (n+1 runs)')
    ax.bar(x + w, [2 * k for k in ks], w, label='central differences (2n runs)')
    ax.axhline(TARGET, color='k', ls='--', lw=1, label=f'target {TARGET}')
    ax.set_xticks(x, [str(k) for k in ks])
    ax.set(xlabel='directions', ylabel='run time / plain simulation', title='slider-crank sensitivity cost')
    ax.legend(fontsize=8)
    fig.tight_layout()
    fig.savefig(path, dpi=120)


def where_the_time_goes(scene, cfg, k_max):
    """cProfile of the 0- and the k_max-direction runs: cumulative times of the tangent parts."""
    run = dict(end_time=cfg['end_time'], step_size=cfg['step_size'])
    seeds = seed_matrix(k_max, len(scene.design), np.random.default_rng(0))
    prof = {k: C.profile(lambda s=s: simulate_with_sensitivities(scene, seeds=s, **run))
            for k, s in ((0, np.zeros((0, len(scene.design)))), (k_max, seeds))}
    tangent_methods = [c.tangents for c in outputs.KINDS.values()]
    items = [
        ('whole run', [simulate_with_sensitivities]),
        ('design partials (before the run)', [DesignPartials.__init__]),
        ('GeneralizedAlpha.step', [GeneralizedAlpha.step]),
        ('  evaluate F + Jacobian (System.evaluate)', [System.evaluate]),
        ('  residual only (System.residual)', [System.residual]),
        ('  iterations with a kept matrix (kernels.modified_newton)', [kernels.modified_newton.py_func]),
        ('  LU factorisations', [_Factor.__init__]),
        ('  _step_tangents', [GeneralizedAlpha._step_tangents]),
        ('    _pseudo_load (integrator.py)', [GeneralizedAlpha._pseudo_load]),
        ('    J_q, J_qd times tangents (System.state_jacobian_times)', [System.state_jacobian_times]),
        ('    LU solves (all, incl. Newton)', [_Factor.solve]),
        ('stress tangents (responses.py, KS and outputs)', [StressOperator.__call__]),
        ('KS aggregation (KSAggregate.add)', [KSAggregate.add]),
        ('output tangents (outputs.py, incl. stress outputs)', tangent_methods),
    ]
    base = C.cumtime(prof[0], simulate_with_sensitivities)
    lines = [f"cumulative CPU times [s] under cProfile, 0 vs {k_max} directions (extra in % of the 0-direction run)",
             f"{'':54s} {'k=0':>8s} {f'k={k_max}':>8s} {'extra':>8s} {'%':>6s}"]
    for label, fns in items:
        t0, t1 = (sum(C.cumtime(prof[k], f) for f in fns) for k in (0, k_max))
        lines.append(f"{label:54s} {t0:8.3f} {t1:8.3f} {t1 - t0:8.3f} {100 * (t1 - t0) / base:6.1f}")
    return '\n'.join(lines) + f"\n\ntop 15 functions by internal time, {k_max} directions:\n" + \
        C.top_functions(prof[k_max], 15)


def main():
    cfg = C.configuration(__doc__, FULL, QUICK, 'short runs')
    scene = C.scene('slider_crank', positions_only=False)
    print(f"slider-crank: {cfg['end_time']} s at h = {cfg['step_size']} s, {len(scene.design)} design variables, "
          f"median of {cfg['repeats']} interleaved repeats", flush=True)
    walls, cpus, partials = measure(scene, cfg)
    ratios = {k: walls[k] / walls['plain'] for k in DIRECTIONS}
    cpu_ratios = {k: cpus[k] / cpus['plain'] for k in DIRECTIONS}
    rows = [['plain simulate', '-', f"{walls['plain']:.2f}", f"{cpus['plain']:.2f}", '1.00', '1.00', '-', '-', '-']]
    for k in DIRECTIONS:
        fd = ('-', '-', '-') if k == 0 else (f'{k + 1} / {2 * k}', f'{(k + 1) / cpu_ratios[k]:.1f}x',
                                             f'{2 * k / cpu_ratios[k]:.1f}x')
        rows.append([f'{k} directions', f'{partials[k]:.2f}', f'{walls[k]:.2f}', f'{cpus[k]:.2f}',
                     f'{ratios[k]:.2f}', f'{cpu_ratios[k]:.2f}', *fd])
    print()
    C.table(['run', 'partials [s]', 'wall [s]', 'CPU [s]', 'ratio (wall)', 'ratio (CPU)', 'FD fwd/central [runs]',
             'speed-up vs fwd', 'speed-up vs central'], rows, C.RESULTS / 'sensitivity_cost.csv')
    print(f"\n0 directions / plain simulate: {ratios[0]:.2f} (wall), {cpu_ratios[0]:.2f} (CPU)")
    print(f"extra cost per direction (8 directions): {(ratios[8] - 1) / 8:.3f} simulations (wall), "
          f"{(cpu_ratios[8] - 1) / 8:.3f} (CPU)")
    missed = max(ratios[8], cpu_ratios[8]) > TARGET
    print(f"target ratio(8) <= {TARGET}: {'MISSED' if missed else 'met'} (wall {ratios[8]:.2f}, CPU {cpu_ratios[8]:.2f})")
    plot(cpu_ratios, C.RESULTS / 'sensitivity_cost.png')
    print(f"plot: {C.RESULTS / 'sensitivity_cost.png'}")
    if missed:
        text = where_the_time_goes(scene, cfg, 8)
        print('\n' + text)
        (C.RESULTS / 'sensitivity_cost_profile.txt').write_text(text + '\n')


if __name__ == '__main__':
    main()
