"""Where a time step goes: Newton counts and the cost of each call, plain and with 8 directions.

One process per engine; per scene (the stand-alone Tyrolean weir with the servo drive of
weir_mesh_convergence.py, and any other models/ scene as it is) over ``--end-time`` seconds at
its scene step, run twice each without and with 8 design directions (`simulate`,
`simulate_with_sensitivities`; a scene with fewer design variables cycles its seeds through
them); the second run of each is reported.  Per step: CPU time, Newton iterations,
the iterations with a kept matrix (residual only: Newton iterations less Jacobian evaluations; they
run compiled, `kernels.modified_newton`, so they are not `System.residual` calls), evaluations with
the Jacobian (`System.evaluate`) and iteration matrices (`System.iteration_matrix`, each one LU); for the sensitivity run also the
CPU time of the invariant partials (once per run, measured by a separate `DesignPartials`) and
the wall time of the tangent part of the steps.  Then the median CPU time of one call of each at
a state of the run, and of the LU of the iteration matrix and one solve with it, both dense
(LAPACK) and sparse (SuperLU, COLAMD), whichever the stepper uses at this N.

``--baseline DIR`` also runs the measurement on the engine in DIR (an fmu_src directory, e.g. of
a `git worktree` of an older commit) in a subprocess, alternating with this engine ``--repeat``
times, so that both engines are measured in one run under the same machine load; every CPU time
reported is the least over the repetitions (the counts do not change).

    python benchmarks/step_cost_breakdown.py [--scene tyrolean_weir slider_crank] [--end-time 0.8 0.2]
        [--baseline DIR] [--repeat 2]

Writes benchmarks/results/step_cost_breakdown.txt.
"""
import argparse
import json
import subprocess
import sys
import time
import tomllib
from pathlib import Path

import numpy as np
import scipy.linalg as sla
import scipy.sparse.linalg as spla

ROOT = Path(__file__).resolve().parent.parent
COUNTED = ('evaluate', 'iteration_matrix')
DIRECTIONS = 8


def counting(System):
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


def measure(scene_name, end_time):
    """Rows (plain, 8 directions) and the per-call costs of one scene, with the engine on sys.path."""
    from flexmbs.scene import load_scene
    from flexmbs.sensitivity import DesignPartials, simulate_with_sensitivities
    from flexmbs.simulation import new_stepper, simulate
    from flexmbs.system import System
    from weir_mesh_convergence import CYCLES, standalone
    with (ROOT / 'models' / f'{scene_name}.toml').open('rb') as fh:
        data = tomllib.load(fh)
    scene = load_scene(standalone(data) if data['scene']['name'] in CYCLES else data)
    nd = len(scene.build().design)
    seeds = np.eye(nd)[np.arange(DIRECTIONS) % nd]
    calls = counting(System)
    rows = {}
    for label in ('plain', f'{DIRECTIONS} directions') * 2:
        for k in calls:
            calls[k] = 0
        t0 = time.process_time()
        if label == 'plain':
            r = simulate(scene.build(), end_time=end_time)
        else:
            r = simulate_with_sensitivities(scene, end_time=end_time, seeds=seeds)
        cpu = time.process_time() - t0
        rows[label] = dict(cpu=cpu, stats={k: float(v) for k, v in r.stats.items()}, calls=dict(calls))
    built = scene.build()
    t0 = time.process_time()
    DesignPartials(scene, built.design_values)
    rows[f'{DIRECTIONS} directions']['partials_cpu'] = time.process_time() - t0
    st = new_stepper(built, built.solver['step_size']).initialize()
    for _ in range(10):
        st.step()
    sysm, z = built.system, np.concatenate([st.qdd, st.lam])
    sysm.evaluate(st.t, st.q, st.qd, z)
    matrix = sysm.iteration_matrix(st.beta_p, st.gamma_p, True)
    sparse_matrix = sysm.iteration_matrix(st.beta_p, st.gamma_p, False)
    dense_lu = sla.lu_factor(matrix, check_finite=False)
    sparse_lu = spla.splu(sparse_matrix, permc_spec='COLAMD')
    rhs = np.ones(sysm.N)
    costs = dict(t=st.t, N=sysm.N, dense=st.dense,
                 residual=median_ms(lambda: sysm.residual(st.t, st.q, st.qd, z)),
                 evaluate=median_ms(lambda: sysm.evaluate(st.t, st.q, st.qd, z)),
                 matrix=median_ms(lambda: sysm.iteration_matrix(st.beta_p, st.gamma_p, st.dense)),
                 lu=median_ms(lambda: sla.lu_factor(matrix, check_finite=False)),
                 lu_sparse=median_ms(lambda: spla.splu(sparse_matrix, permc_spec='COLAMD')),
                 solve=median_ms(lambda: sla.lu_solve(dense_lu, rhs, check_finite=False)),
                 solve_sparse=median_ms(lambda: sparse_lu.solve(rhs)))
    return dict(rows=rows, costs=costs)


def least(measurements):
    """One measurement of a scene from repetitions: each CPU time the least over them."""
    first = measurements[0]
    rows = {run: dict(row, cpu=min(m['rows'][run]['cpu'] for m in measurements)) for run, row in first['rows'].items()}
    run = f'{DIRECTIONS} directions'
    rows[run]['partials_cpu'] = min(m['rows'][run]['partials_cpu'] for m in measurements)
    costs = {k: min(m['costs'][k] for m in measurements) if k in ('residual', 'evaluate', 'matrix', 'lu', 'lu_sparse', 'solve', 'solve_sparse') else v
             for k, v in first['costs'].items()}
    return dict(rows=rows, costs=costs)


def table(label, scene_name, end_time, m):
    rows, c = m['rows'], m['costs']
    lines = [f'{label}: {scene_name}, {end_time} s; CPU per step (second run of each), counts per step', '',
             f'{"run":14s} {"steps":>6s} {"CPU [s]":>8s} {"ms/step":>8s} {"Newton":>7s} {"kept":>9s} '
             f'{"Jacobian":>9s} {"LU":>5s} {"partials [s CPU]":>16s} {"tangents [ms/step wall]":>24s}']
    for run, row in rows.items():
        s, k, n = row['stats'], row['calls'], row['stats']['steps']
        lines.append(f'{run:14s} {int(n):6d} {row["cpu"]:8.2f} {1e3 * row["cpu"] / n:8.1f} '
                     f'{s["newton_iterations"] / n:7.2f} {(s["newton_iterations"] - k["evaluate"]) / n:9.2f} {k["evaluate"] / n:9.2f} '
                     f'{k["iteration_matrix"] / n:5.2f} {row.get("partials_cpu", 0.0):16.2f} '
                     f'{1e3 * s.get("tangent_time", 0.0) / n:24.1f}')
    sens, plain = rows[f'{DIRECTIONS} directions'], rows['plain']
    stepping = (sens['cpu'] - sens['partials_cpu']) / plain['cpu']
    lines += ['', f'{DIRECTIONS} directions / plain, CPU of the whole run: {sens["cpu"] / plain["cpu"]:.2f}x; '
                  f'without the invariant partials (once per run): {stepping:.2f}x',
              '', f'one call at t = {c["t"]:.2f} s (N = {c["N"]}), median CPU [ms]:',
              f'  residual only                 {c["residual"]:7.2f}',
              f'  residual + Jacobian           {c["evaluate"]:7.2f}',
              f'  iteration matrix              {c["matrix"]:7.2f}',
              f'  LU of it, dense (LAPACK)      {c["lu"]:7.2f}',
              f'  LU of it, sparse (SuperLU)    {c["lu_sparse"]:7.2f}',
              f'  one solve, dense              {c["solve"]:7.2f}',
              f'  one solve, sparse             {c["solve_sparse"]:7.2f}',
              f'  (the stepper factors {"dense" if c["dense"] else "sparse"} at this N)', '']
    return lines


def main():
    ap = argparse.ArgumentParser(description=__doc__.split('\n')[0])
    ap.add_argument('--scene', nargs='+', default=['tyrolean_weir', 'slider_crank'])
    ap.add_argument('--end-time', nargs='+', type=float, default=[0.8, 0.2], help='one per scene [s]')
    ap.add_argument('--baseline', help='fmu_src directory of an engine to measure first, in a subprocess')
    ap.add_argument('--repeat', type=int, default=2, help='alternating runs of the two engines (with --baseline)')
    ap.add_argument('--engine', help=argparse.SUPPRESS)        # the subprocess: this engine, JSON to stdout
    a = ap.parse_args()
    if len(a.end_time) != len(a.scene):
        ap.error(f'--end-time needs one value per scene ({len(a.scene)}), got {len(a.end_time)}')
    engine = Path(a.engine or ROOT / 'fmu_src').resolve()
    sys.path[:0] = [str(engine), str(ROOT / 'benchmarks')]
    sys.path.append(str(ROOT))                           # hydraulics (scene checks of the co-simulation table)
    if a.engine:
        json.dump([measure(s, T) for s, T in zip(a.scene, a.end_time)], sys.stdout)
        return
    lines, runs = [], {}
    for _ in range(a.repeat if a.baseline else 1):
        if a.baseline:
            baseline = Path(a.baseline).resolve()
            out = subprocess.run([sys.executable, __file__, '--engine', str(baseline), '--scene', *a.scene,
                                  '--end-time', *map(str, a.end_time)], check=True, capture_output=True, text=True)
            runs.setdefault(f'baseline engine {baseline}', []).append(json.loads(out.stdout))
        runs.setdefault(f'this engine {engine}', []).append([measure(s, T) for s, T in zip(a.scene, a.end_time)])
    for label, repetitions in runs.items():
        for i, (s, T) in enumerate(zip(a.scene, a.end_time)):
            lines += table(label, s, T, least([r[i] for r in repetitions]))
    text = '\n'.join(lines)
    print(text)
    out = ROOT / 'benchmarks' / 'results'
    out.mkdir(parents=True, exist_ok=True)
    (out / 'step_cost_breakdown.txt').write_text(text + '\n')


if __name__ == '__main__':
    main()
