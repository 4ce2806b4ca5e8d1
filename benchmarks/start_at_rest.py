"""The weir's coupled cycle from the given start against the static start (issue 30): force and stroke
before the valve opens, the KS per element and the max KS at several steps.

    python benchmarks/start_at_rest.py [--scene tyrolean_weir] [--steps 0.02 0.005 0.0025]

"given": the scene as it was, q0 undeformed, gravity and the cylinder preload applied at once, chamber A
at the hand-set 7.1 bar ([solver] start = "given", hydraulics initial_pressure_a = 7.1e5); "static": the
shipped scene, the static equilibrium with the cylinder held and chamber A at the pressure that holds it
(initial_force_balance).  Each run is the coupled cycle in process (library slaves, the scene's coupling,
H = h).  Writes benchmarks/results/start_at_rest_<scene>.txt and docs/img/<scene>_start_at_rest.png.
"""
import argparse
import sys
import tomllib
import warnings
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path[:0] = [str(ROOT / 'fmu_src'), str(ROOT)]

from driver.library_slaves import library_pair  # noqa: E402
from driver.master import cosimulate, valve_command  # noqa: E402
from flexmbs.scene import load_scene  # noqa: E402

#: the valve opens at 0.1 s
VALVE_OPENS = 0.1


def variant(name, start):
    """The scene dict with the given start (the scene as it was before the static start) or as shipped."""
    with (ROOT / 'models' / f'{name}.toml').open('rb') as fh:
        data = tomllib.load(fh)
    if start == 'given':
        data['solver']['start'] = 'given'
        data['cosimulation']['hydraulics'] = {'initial_pressure_a': 7.1e5}
    return load_scene(data)


def cycle(scene, step):
    mechanism, hydraulics = library_pair(scene, k=0, mechanism_solver={'step_size': step})
    with warnings.catch_warnings():
        warnings.simplefilter('ignore')
        r = cosimulate(mechanism, hydraulics, step, scene.solver['end_time'], 0, valve_command(scene),
                       'gauss-seidel', True, scene.cosimulation['corrections'])
    return r, np.concatenate([v for v, _ in mechanism.m.ks_values().values()])


def main():
    ap = argparse.ArgumentParser(description=__doc__.split('\n')[0])
    ap.add_argument('--scene', default='tyrolean_weir')
    ap.add_argument('--steps', type=float, nargs='+', default=[0.02, 0.005, 0.0025])
    args = ap.parse_args()
    runs = {(start, h): cycle(variant(args.scene, start), h) for start in ('given', 'static') for h in args.steps}
    lines = [f"{args.scene}: coupled cycle, H = h, the scene's coupling", '',
             '| start | H = h [ms] | holding force [N] | F before the valve opens: mean ± std [N] | '
             'min .. max [N] | stroke range [m] | max KS/limit |', '|---|---|---|---|---|---|---|']
    for (start, h), (r, ks) in runs.items():
        pre = r.times < VALVE_OPENS
        lines.append(f"| {start} | {h * 1e3:g} | {r.holding_force:.1f} | {r.force[pre].mean():.1f} ± "
                     f"{r.force[pre].std():.1f} | {r.force[pre].min():.1f} .. {r.force[pre].max():.1f} | "
                     f"{np.ptp(r.stroke[pre]):.2e} | {ks.max():.4f} |")
    finest = min(args.steps)
    change = runs[('static', finest)][1] / runs[('given', finest)][1] - 1.0
    lines += ['', f"KS per element, static against given start at {finest * 1e3:g} ms: "
                  f"{change.min():+.2%} .. {change.max():+.2%} (elements at >= 20 % of the limit: "
                  f"{change[runs[('given', finest)][1] >= 0.2].min():+.2%} .. "
                  f"{change[runs[('given', finest)][1] >= 0.2].max():+.2%})"]
    text = '\n'.join(lines)
    print(text)
    (ROOT / 'benchmarks' / 'results' / f'start_at_rest_{args.scene}.txt').write_text(text + '\n')

    import matplotlib
    matplotlib.use('Agg')
    import matplotlib.pyplot as plt
    fig, axes = plt.subplots(2, 2, figsize=(12, 6), sharex='col')
    for start, colour in (('given', 'tab:red'), ('static', 'tab:blue')):
        r = runs[(start, finest)][0]
        for column, window in enumerate(((0.0, 0.3), (0.0, r.times[-1]))):
            s = (r.times >= window[0]) & (r.times <= window[1])
            axes[0, column].plot(r.times[s], r.force[s] / 1e3, color=colour, lw=0.9, label=f'{start} start')
            axes[1, column].plot(r.times[s], (r.stroke[s] - r.stroke[0]) * 1e3, color=colour, lw=0.9)
    for ax in axes.ravel():
        ax.axvline(VALVE_OPENS, color='grey', lw=0.6, ls=':')
        ax.grid(alpha=0.3)
    axes[0, 0].set_ylabel('cylinder force [kN]')
    axes[1, 0].set_ylabel('stroke − stroke(0) [mm]')
    axes[1, 0].set_xlabel('time [s] (the valve opens at 0.1 s)')
    axes[1, 1].set_xlabel('time [s]')
    axes[0, 0].legend(fontsize=8)
    fig.suptitle(f'{args.scene}: coupled cycle from the given and from the static start, H = h = {finest * 1e3:g} ms')
    fig.tight_layout()
    fig.savefig(ROOT / 'docs' / 'img' / f'{args.scene}_start_at_rest.png', dpi=110)


if __name__ == '__main__':
    main()
