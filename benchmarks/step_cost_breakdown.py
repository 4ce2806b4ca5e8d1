"""Where a time step of the stand-alone weir goes: Newton counts and the cost of each call.

One process, the stand-alone Tyrolean weir (servo drive of weir_mesh_convergence.py) over
``--end-time`` seconds at its scene step, run twice each without and with the 8 design
directions (`simulate`, `simulate_with_sensitivities`); the second run of each is reported.
Per step: CPU time, Newton iterations, residual-only evaluations (`System.residual`),
evaluations with the Jacobian (`System.evaluate`) and iteration matrices
(`System.iteration_matrix`, each one LU); for the sensitivity run also the time of the
invariant partials (once per run) and of the tangent part of the steps (both wall time).  Then the median CPU
time of one call of each at a state of the run.

    python benchmarks/step_cost_breakdown.py [--end-time 0.8] [--scene tyrolean_weir]

Writes benchmarks/results/step_cost_breakdown.txt.
"""
import argparse
import sys
import time
import tomllib
from pathlib import Path

import numpy as np
import scipy.linalg as sla

ROOT = Path(__file__).resolve().parent.parent
sys.path[:0] = [str(ROOT), str(ROOT / 'fmu_src'), str(ROOT / 'benchmarks')]

from flexmbs.scene import load_scene                      # noqa: E402
from flexmbs.sensitivity import simulate_with_sensitivities  # noqa: E402
from flexmbs.simulation import new_stepper, simulate      # noqa: E402
from flexmbs.system import System                         # noqa: E402
from weir_mesh_convergence import standalone              # noqa: E402

COUNTED = ('residual', 'evaluate', 'iteration_matrix')


def counting():
    """Wrap the counted System methods; returns the dict of call counts."""
    calls = dict.fromkeys(COUNTED, 0)
    for name in COUNTED:
        method = getattr(System, name)

        def counted(self, *args, _method=method, _name=name):
            calls[_name] += 1
            return _method(self, *args)
        setattr(System, name, counted)
    return calls


def median_ms(f, n=30):
    samples = []
    for _ in range(n):
        t0 = time.process_time()
        f()
        samples.append(time.process_time() - t0)
    return 1e3 * float(np.median(samples))


def main():
    ap = argparse.ArgumentParser(description=__doc__.split('\n')[0])
    ap.add_argument('--scene', default='tyrolean_weir')
    ap.add_argument('--end-time', type=float, default=0.8)
    a = ap.parse_args()
    with (ROOT / 'models' / f'{a.scene}.toml').open('rb') as fh:
        scene = load_scene(standalone(tomllib.load(fh)))
    calls = counting()
    rows = {}
    for label in ('plain', '8 directions') * 2:
        for k in calls:
            calls[k] = 0
        t0 = time.process_time()
        if label == 'plain':
            r = simulate(scene.build(), end_time=a.end_time)
        else:
            r = simulate_with_sensitivities(scene, end_time=a.end_time)
        cpu = time.process_time() - t0
        rows[label] = dict(cpu=cpu, stats=r.stats, calls=dict(calls))
    lines = [f'stand-alone {a.scene}, {a.end_time} s; CPU per step (second run of each), counts per step', '',
             f'{"run":14s} {"steps":>6s} {"CPU [s]":>8s} {"ms/step":>8s} {"Newton":>7s} {"residual":>9s} '
             f'{"Jacobian":>9s} {"LU":>5s} {"partials [s wall]":>17s} {"tangents [ms/step wall]":>24s}']
    for label, row in rows.items():
        s, c, n = row['stats'], row['calls'], row['stats']['steps']
        lines.append(f'{label:14s} {n:6d} {row["cpu"]:8.2f} {1e3 * row["cpu"] / n:8.1f} '
                     f'{s["newton_iterations"] / n:7.2f} {c["residual"] / n:9.2f} {c["evaluate"] / n:9.2f} '
                     f'{c["iteration_matrix"] / n:5.2f} {s.get("partials_time", 0.0):17.2f} '
                     f'{1e3 * s.get("tangent_time", 0.0) / n:24.1f}')
    sens, plain = rows['8 directions'], rows['plain']
    stepping = (sens['cpu'] - sens['stats']['partials_time']) / plain['cpu']
    lines += ['', f'8 directions / plain, CPU of the whole run: {sens["cpu"] / plain["cpu"]:.2f}x; '
                  f'without the invariant partials (once per run): {stepping:.2f}x']
    built = scene.build()
    st = new_stepper(built, built.solver['step_size']).initialize()
    for _ in range(10):
        st.step()
    sysm, z = built.system, np.concatenate([st.qdd, st.lam])
    sysm.evaluate(st.t, st.q, st.qd, z)
    matrix = sysm.iteration_matrix(st.beta_p, st.gamma_p, st.dense)
    lines += ['', f'one call at t = {st.t:.2f} s (N = {sysm.N}), median CPU [ms]:',
              f'  residual only                 {median_ms(lambda: sysm.residual(st.t, st.q, st.qd, z)):7.2f}',
              f'  residual + Jacobian           {median_ms(lambda: sysm.evaluate(st.t, st.q, st.qd, z)):7.2f}',
              f'  iteration matrix              '
              f'{median_ms(lambda: sysm.iteration_matrix(st.beta_p, st.gamma_p, st.dense)):7.2f}',
              f'  LU of it (dense)              '
              f'{median_ms(lambda: sla.lu_factor(matrix, check_finite=False)):7.2f}']
    text = '\n'.join(lines)
    print(text)
    out = ROOT / 'benchmarks' / 'results'
    out.mkdir(parents=True, exist_ok=True)
    (out / 'step_cost_breakdown.txt').write_text(text + '\n')


if __name__ == '__main__':
    main()
