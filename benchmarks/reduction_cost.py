"""Why a Craig–Bampton weir is not much cheaper than the nodal one: the cost of each part of a step.

    python benchmarks/reduction_cost.py [--modes 0 10 20] [--repeats 5]

The stand-alone Tyrolean weir (servo drive of weir_mesh_convergence.py, one element per member),
nodal and with both flexible bodies reduced to m fixed-interface modes (`reduction_convergence.reduced`:
the interface nodes are those of the joints, forces, actuator and outputs, 6 coordinates each).  Per
model: N, the elastic coordinates per body, the numbers the compiled body kernels read per evaluation
(`BodySet.floats`: the invariants, sparse on the nodal body, dense in η on a reduced one), and the median
CPU time of one residual (`System.residual`), one evaluation with the Jacobian (`System.evaluate`), one
LU of the iteration matrix (LAPACK getrf, as the stepper factors it), and of a whole plain step over the 3.2 s cycle; ratios to the nodal model.
Writes benchmarks/results/reduction_cost.txt.
"""
import argparse
import statistics
import time

import numpy as np

from _common import RESULTS
from reduction_convergence import reduced
from weir_mesh_convergence import MODELS, load_data, standalone
from flexmbs.integrator import GETRF, GeneralizedAlpha
from flexmbs.scene import load_scene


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


def measure(data, repeats):
    scene = load_scene(data)
    built = scene.build()
    system = built.system
    h, end = scene.solver['step_size'], scene.solver['end_time']
    stepper = GeneralizedAlpha(system, built.q0, built.qd0, h, rho_inf=scene.solver['rho_inf']).initialize()
    for _ in range(10):
        stepper.step()
    t, q, qd, z = stepper.t, stepper.q, stepper.qd, np.concatenate([stepper.qdd, stepper.lam])
    system.evaluate(t, q, qd, z)
    lu = lambda: GETRF(system.iteration_matrix(stepper.beta_p, stepper.gamma_p, True), overwrite_a=True)  # noqa: E731
    steps = int(round(end / h))

    def run():
        st = GeneralizedAlpha(system, built.q0, built.qd0, h, rho_inf=scene.solver['rho_inf']).initialize()
        for _ in range(steps):
            st.step()
        run.iterations = st.newton_iterations / steps
    step = cpu_us(run, 1, repeats) / steps
    return dict(N=system.N, nf=[b.nf for b in system.bodies if b.is_flexible], floats=system.bodyset.floats.size,
                residual=cpu_us(lambda: system.residual(t, q, qd, z), 200, repeats),
                evaluate=cpu_us(lambda: system.evaluate(t, q, qd, z), 50, repeats),
                lu=cpu_us(lu, 50, repeats), step=step, newton=run.iterations)


def main():
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument('--modes', type=int, nargs='+', default=[0, 10, 20])
    ap.add_argument('--repeats', type=int, default=5)
    args = ap.parse_args()
    data = standalone(load_data(MODELS / 'tyrolean_weir.toml'))
    rows = [('nodal', measure(data, args.repeats))]
    for m in args.modes:
        d, used = reduced(data, m)
        rows.append(('/'.join(str(v) for v in used.values()) + ' modes', measure(d, args.repeats)))
    ref = rows[0][1]
    head = (f"{'model':>12} {'N':>4} {'nf per body':>12} {'body floats':>11} {'residual [us]':>14} "
            f"{'Jacobian [us]':>14} {'LU [us]':>9} {'step [us]':>10} {'Newton/step':>11} {'step ratio':>10}")
    lines = ["Stand-alone Tyrolean weir (servo drive), plain run, h = 20 ms, 3.2 s; CPU per call, median of "
             f"{args.repeats}; step ratio = nodal / model", head, '-' * len(head)]
    for label, r in rows:
        lines.append(f"{label:>12} {r['N']:>4} {'/'.join(map(str, r['nf'])):>12} {r['floats']:>11} "
                     f"{r['residual']:>14.0f} {r['evaluate']:>14.0f} {r['lu']:>9.0f} {r['step']:>10.0f} "
                     f"{r['newton']:>11.2f} {ref['step'] / r['step']:>10.2f}")
    text = '\n'.join(lines)
    print(text)
    (RESULTS / 'reduction_cost.txt').write_text(text + '\n')


if __name__ == '__main__':
    main()
