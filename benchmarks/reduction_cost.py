"""What a Craig–Bampton weir costs against the nodal one, side by side in one run, and how accurate it is.

    python benchmarks/reduction_cost.py [--modes 10 20] [--repeats 3]

The stand-alone Tyrolean weir (servo drive of weir_mesh_convergence.py, one element per member),
nodal and with both flexible bodies reduced to m fixed-interface modes (`reduction_convergence.reduced`;
the interface coordinates are the DOFs the markers of the joints, actuator ends and forces read, and the
translations of the output nodes: `Scene._interface_dofs`).  Per model:

1. size: N, the elastic coordinates per body, the numbers the compiled body kernels read per evaluation
   (`BodySet.floats`: the invariants, sparse on the nodal body, dense in η on a reduced one);
2. plain step: the median CPU time of one residual (`System.residual`), one evaluation with the Jacobian
   (`System.evaluate`), one LU of the iteration matrix (LAPACK getrf, as the stepper factors it), and of a
   whole plain step over the 3.2 s cycle (`simulate_with_sensitivities` without directions);
3. the evaluation with 8 directions (every design variable, the whole 3.2 s cycle): its CPU time, and where
   its wall time goes: the invariant partials (once per run), the tangent part of the steps, the recorded
   outputs with their tangents and the KS samples with theirs (`Recorder.record`, `StressResponses.sample`,
   timed by wrapping them), the rest (Newton, the loop, the build);
4. accuracy: the per-element KS of each flexible body against the nodal model, max over all elements of
   |KS − KS_nodal| / KS_nodal, and over the elements at ≥ 20 % of the limit.

The models are run interleaved, `repeats` times each; times are medians.  Writes
benchmarks/results/reduction_cost.txt.
"""
import argparse
import statistics
import time

import numpy as np

from _common import RESULTS
from reduction_convergence import reduced
from weir_mesh_convergence import MODELS, STRESS_LIMIT, load_data, standalone
from flexmbs import responses, simulation
from flexmbs.integrator import GETRF, GeneralizedAlpha
from flexmbs.scene import load_scene
from flexmbs.sensitivity import simulate_with_sensitivities

RELEVANT = 0.2          # elements at ≥ 20 % of the stress limit


def cpu_us(f, calls, repeats):
    """Median over `repeats` of the CPU time [us] per call of f, over `calls` calls each."""
    f()
    times = []
    for _ in range(repeats):
        t0 = time.process_time()
        for _ in range(calls):
            f()
        times.append((time.process_time() - t0) / calls * 1e6)
    return statistics.median(times)


class WallTimer:
    """Wraps a method of a class and adds up the wall time spent in it (`total` [s])."""

    def __init__(self, cls, name):
        self.total, inner = 0.0, getattr(cls, name)

        def timed(*args, **kwargs):
            t0 = time.perf_counter()
            try:
                return inner(*args, **kwargs)
            finally:
                self.total += time.perf_counter() - t0
        setattr(cls, name, timed)


RECORD = WallTimer(simulation.Recorder, 'record')
SAMPLE = WallTimer(responses.StressResponses, 'sample')


def per_call(scene, repeats):
    """Size and the median CPU time of one residual, one evaluation with the Jacobian and one LU [us]."""
    built = scene.build()
    system = built.system
    stepper = GeneralizedAlpha(system, built.q0, built.qd0, scene.solver['step_size'],
                               rho_inf=scene.solver['rho_inf']).initialize()
    for _ in range(10):
        stepper.step()
    t, q, qd, z = stepper.t, stepper.q, stepper.qd, np.concatenate([stepper.qdd, stepper.lam])
    system.evaluate(t, q, qd, z)
    lu = lambda: GETRF(system.iteration_matrix(stepper.beta_p, stepper.gamma_p, True), overwrite_a=True)  # noqa: E731
    return dict(N=system.N, nf=[b.nf for b in system.bodies if b.is_flexible], floats=system.bodyset.floats.size,
                residual=cpu_us(lambda: system.residual(t, q, qd, z), 200, repeats),
                evaluate=cpu_us(lambda: system.evaluate(t, q, qd, z), 50, repeats), lu=cpu_us(lu, 50, repeats))


def evaluation(scene, directions):
    """One run of the whole cycle with `directions` design directions (0: plain): CPU and wall time [s] and
    the wall time of its parts."""
    RECORD.total = SAMPLE.total = 0.0
    seeds = np.eye(len(scene.design))[:directions]
    c0, w0 = time.process_time(), time.perf_counter()
    res = simulate_with_sensitivities(scene, seeds=seeds, stress_limit=STRESS_LIMIT)
    cpu, wall = time.process_time() - c0, time.perf_counter() - w0
    s = res.stats
    return dict(cpu=cpu, wall=wall, steps=s['steps'], newton=s['newton_iterations'] / s['steps'], partials=s['partials_time'],
                tangents=s['tangent_time'], record=RECORD.total, sample=SAMPLE.total, ks=res.ks)


def main():
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument('--modes', type=int, nargs='+', default=[10, 20])
    ap.add_argument('--repeats', type=int, default=3)
    args = ap.parse_args()
    data = standalone(load_data(MODELS / 'tyrolean_weir.toml'))
    models = [('nodal', load_scene(data))]
    for m in args.modes:
        d, used = reduced(data, m)
        models.append(('/'.join(str(v) for v in used.values()) + ' modes', load_scene(d)))
    directions = len(models[0][1].design)
    print(f"stand-alone weir, {args.repeats} interleaved repeats of: per-call costs, a plain run, a run with "
          f"{directions} directions, for {', '.join(label for label, _ in models)}", flush=True)
    runs = {label: dict(calls=[], plain=[], directed=[]) for label, _ in models}
    for r in range(args.repeats):
        for label, scene in models:
            runs[label]['calls'].append(per_call(scene, 3))
            runs[label]['plain'].append(evaluation(scene, 0))
            runs[label]['directed'].append(evaluation(scene, directions))
            print(f"  repeat {r + 1}: {label} done", flush=True)

    def median(label, kind, key):
        return statistics.median(x[key] for x in runs[label][kind])

    ref = models[0][0]
    head = (f"{'model':>12} {'N':>4} {'nf per body':>12} {'body floats':>11} {'residual [us]':>14} "
            f"{'Jacobian [us]':>14} {'LU [us]':>9} {'step [us]':>10} {'Newton/step':>11} {'step ratio':>10}")
    lines = [f"Stand-alone Tyrolean weir (servo drive), h = 20 ms, 3.2 s; CPU, medians of {args.repeats} interleaved "
             f"repeats on one machine (loaded: other sessions share the 2 cores); ratio = nodal / model", '',
             "1. Plain run: per call, and per step of the whole run", head, '-' * len(head)]
    for label, _ in models:
        c = runs[label]['calls'][0]
        step = median(label, 'plain', 'cpu') / runs[label]['plain'][0]['steps'] * 1e6
        lines.append(f"{label:>12} {c['N']:>4} {'/'.join(map(str, c['nf'])):>12} {c['floats']:>11} "
                     f"{median(label, 'calls', 'residual'):>14.0f} {median(label, 'calls', 'evaluate'):>14.0f} "
                     f"{median(label, 'calls', 'lu'):>9.0f} {step:>10.0f} {runs[label]['plain'][0]['newton']:>11.2f} "
                     f"{median(ref, 'plain', 'cpu') / median(label, 'plain', 'cpu'):>10.2f}")
    head = (f"{'model':>12} {'CPU [s]':>8} {'ratio':>6} {'plain CPU [s]':>13} {'/plain':>7} {'wall [s]':>9} "
            f"{'partials':>9} {'tangents':>9} {'outputs':>8} {'KS samples':>10} {'rest':>6}")
    lines += ['', f"2. Evaluation with {directions} directions (the whole cycle): CPU, ratio nodal / model, against "
                  "the plain run; and where the wall time goes [s] (partials: the invariant partials, once per run; "
                  "tangents: the tangent part of the steps; outputs: recorded outputs with tangents; KS samples with "
                  "tangents; rest: Newton, the loop and the build)", head, '-' * len(head)]
    for label, _ in models:
        cpu, plain = median(label, 'directed', 'cpu'), median(label, 'plain', 'cpu')
        wall = median(label, 'directed', 'wall')
        parts = [median(label, 'directed', k) for k in ('partials', 'tangents', 'record', 'sample')]
        lines.append(f"{label:>12} {cpu:>8.2f} {median(ref, 'directed', 'cpu') / cpu:>6.2f} {plain:>13.2f} "
                     f"{cpu / plain:>7.2f} {wall:>9.2f} {parts[0]:>9.2f} {parts[1]:>9.2f} {parts[2]:>8.2f} "
                     f"{parts[3]:>10.2f} {wall - sum(parts):>6.2f}")
    bodies = list(runs[ref]['directed'][0]['ks'])
    head = f"{'model':>12} " + ' '.join(f"{b + ' all':>18} {b + ' >= 20 %':>18} {'(element, nodal KS)':>20}"
                                        for b in bodies)
    lines += ['', "3. Per-element KS against the nodal model: max |KS - KS_nodal| / KS_nodal over all elements and over "
                  f"those at >= {RELEVANT:.0%} of the {STRESS_LIMIT / 1e6:.0f} MPa limit, the worst element", head,
              '-' * len(head)]
    for label, _ in models[1:]:
        row = [f"{label:>12}"]
        for b in bodies:
            ks, nodal = runs[label]['directed'][0]['ks'][b][0], runs[ref]['directed'][0]['ks'][b][0]
            rel = np.abs(ks - nodal) / nodal
            worst = int(np.argmax(rel))
            row.append(f"{100 * rel.max():>16.3f} % {100 * rel[nodal >= RELEVANT].max():>16.3f} % "
                       f"{f'e{worst}, {nodal[worst] * STRESS_LIMIT / 1e6:.1f} MPa':>20}")
        lines.append(' '.join(row))
    text = '\n'.join(lines)
    print(text)
    (RESULTS / 'reduction_cost.txt').write_text(text + '\n')


if __name__ == '__main__':
    main()
