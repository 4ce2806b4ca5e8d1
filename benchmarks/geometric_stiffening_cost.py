"""Cost and effect of the geometric-stiffening option.

    python benchmarks/geometric_stiffening_cost.py [--repeats 3]

For the flexible pendulum and the 3D slider-crank: wall time of a 1 s run with the option
off and on (median of the repeats, interleaved, ratio in the same run) and the largest
change of the recorded outputs.  For the Tyrolean weir, driven stand-alone by the
position servo of benchmarks/weir_mesh_convergence.py (the coupled run with the option
on fails at t = 0.02 s, see the closing note of issue 5): the change of every element's
KS value, i.e. whether the optimisation may keep the option off.
"""
import argparse
import sys
import time
import tomllib
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path[:0] = [str(ROOT), str(ROOT / 'fmu_src'), str(ROOT / 'benchmarks')]

from flexmbs.scene import load_scene  # noqa: E402
from flexmbs.simulation import simulate  # noqa: E402


def scene(name, stiffening):
    with open(ROOT / 'models' / f'{name}.toml', 'rb') as fh:
        d = tomllib.load(fh)
    for b in d['bodies'].values():
        if b['type'] == 'flexible':
            b['geometric_stiffening'] = stiffening
    return load_scene(d)


def weir_ks(stiffening):
    """KS per element of the weir cycle under the stand-alone servo drive, and the wall time."""
    from flexmbs.sensitivity import simulate_with_sensitivities
    from weir_mesh_convergence import standalone
    with open(ROOT / 'models' / 'tyrolean_weir.toml', 'rb') as fh:
        d = standalone(tomllib.load(fh))
    for b in d['bodies'].values():
        if b['type'] == 'flexible':
            b['geometric_stiffening'] = stiffening
    t0 = time.perf_counter()
    r = simulate_with_sensitivities(load_scene(d), seeds=np.zeros((0, len(d['design']))))
    return np.concatenate([v[0] for v in r.ks.values()]), time.perf_counter() - t0


def main():
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument('--repeats', type=int, default=3)
    args = ap.parse_args()
    print(f"{'scene':18} {'off [s]':>8} {'on [s]':>8} {'on/off':>7} {'max output change':>18}")
    for name in ('flexible_pendulum', 'slider_crank'):
        times, data = {False: [], True: []}, {}
        for _ in range(args.repeats):
            for flag in (False, True):
                built = scene(name, flag).build()
                t0 = time.perf_counter()
                data[flag] = simulate(built, end_time=1.0).data
                times[flag].append(time.perf_counter() - t0)
        off, on = np.median(times[False]), np.median(times[True])
        change = np.max(np.abs(data[True] - data[False]) / (np.max(np.abs(data[False]), axis=0) + 1e-300))
        print(f"{name:18} {off:8.2f} {on:8.2f} {on / off:7.2f} {change:17.2e}  (relative to each column's max)")
    ks_off, t_off = weir_ks(False)
    ks_on, t_on = weir_ks(True)
    rel = np.abs(ks_on - ks_off) / np.abs(ks_off)
    print(f"tyrolean_weir      {t_off:8.2f} {t_on:8.2f} {t_on / t_off:7.2f}   KS change: max {100 * rel.max():.3f} %, "
          f"of the max KS {100 * abs(ks_on.max() - ks_off.max()) / ks_off.max():.3f} %")


if __name__ == '__main__':
    main()
