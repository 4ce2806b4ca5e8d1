#!/usr/bin/env python3
"""Co-simulation work-precision: plain vs Jacobian-stabilised Gauss–Seidel (lever_cylinder).

    python benchmarks/cosim_work_precision.py [--end-time 0.2]

(The weir's coupled cycle against a fine reference, which replaced this script's former `--weir` mode
that compared each scheme with the reference at its own step: benchmarks/coupling_convergence.py.)

For communication steps H = 0.5 .. 32 ms: error of the stroke at the common points
(every 32 ms) against the reference coupling at 0.5 ms (driver.master.monolithic),
and wall time, in process.  A run that fails (solver divergence) or whose force history
oscillates from step to step (max |ΔF| > 10 × the stabilised run's at the same H) counts
as unstable; the threshold is the smallest unstable H.  FMU-boundary overhead: the
same stabilised run through both FMUs (fmpy master) over the in-process coupling,
with sensitivities off (k = 0) and with the 3 design directions, measured in this run;
and the cost of `sensitivities = false` against the plain engine loop (simulate).
Writes benchmarks/results/cosim_work_precision.{json,txt,png}.
"""
import argparse
import json
import sys
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path[:0] = [str(ROOT), str(ROOT / 'fmu_src')]

from driver.fmu_slave import open_pair  # noqa: E402
from driver.fmus import build_pair  # noqa: E402
from driver.library_slaves import LibraryHydraulic, LibraryMechanism  # noqa: E402
from driver.master import cosimulate  # noqa: E402
from driver.monolithic import monolithic  # noqa: E402
from flexmbs.cosim import MechanismStepper  # noqa: E402
from flexmbs.scene import load_scene  # noqa: E402
from flexmbs.simulation import simulate  # noqa: E402
from hydraulics.circuit import CircuitParameters  # noqa: E402
from hydraulics.cylinder import HydraulicCylinder  # noqa: E402

STEPS = [0.5e-3, 1e-3, 2e-3, 4e-3, 8e-3, 16e-3, 32e-3]
#: weir schemes: correction passes per step (plain: no stabilisation)
SCHEMES = {'plain': 0, 'stabilised': 0, 'corrected-1': 1, 'corrected-2': 2}
COMMON = 32e-3


def pair(scene, k):
    seeds = np.eye(k, len(scene.design))
    return MechanismStepper(scene, seeds=seeds), HydraulicCylinder(CircuitParameters(), k)


def in_process(scene, step, end_time, stabilise, k=0):
    m, c = pair(scene, k)
    t0 = time.perf_counter()
    try:
        r = cosimulate(LibraryMechanism(m), LibraryHydraulic(c), step, end_time, k, stabilise=stabilise)
    except Exception as exc:                       # a diverging coupling ends in a solver failure
        return None, time.perf_counter() - t0, str(exc).splitlines()[0][:120]
    return r, time.perf_counter() - t0, ''


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument('--end-time', type=float, default=0.192)
    args = ap.parse_args(argv)
    T = args.end_time
    scene = load_scene(ROOT / 'models' / 'lever_cylinder.toml')
    t0 = time.perf_counter()
    m0, c0 = pair(scene, 0)
    x_ref = monolithic(LibraryMechanism(m0), LibraryHydraulic(c0), 0.5e-3, T).stroke
    ref_time = time.perf_counter() - t0
    rows = []
    for step in STEPS:
        runs = {s: in_process(scene, step, T, s) for s in (True, False)}
        row = dict(step=step)
        for stab, (r, wall, failure) in runs.items():
            key = 'stabilised' if stab else 'plain'
            if r is None:
                row[key] = dict(wall=wall, error=None, stable=False, failure=failure)
                continue
            every = round(COMMON / step)
            err = float(np.abs(r.stroke[::every] - x_ref[::round(COMMON / 0.5e-3)]).max())
            row[key] = dict(wall=wall, error=err, dF=float(np.abs(np.diff(r.force)).max()), stable=True)
        if row['plain']['stable'] and row['stabilised']['stable']:
            row['plain']['stable'] = row['plain']['dF'] <= 10 * row['stabilised']['dF']
        rows.append(row)
        print(f"H = {step * 1e3:5.1f} ms  " + '  '.join(
            f"{k}: {'err %.2e' % row[k]['error'] if row[k]['error'] is not None else 'FAILED   '} "
            f"({row[k]['wall']:.1f} s{'' if row[k]['stable'] else ', unstable'})" for k in ('plain', 'stabilised')),
            flush=True)
    threshold = {k: min([r['step'] for r in rows if not r[k]['stable']], default=None) for k in ('plain', 'stabilised')}

    # FMU-boundary overhead and the cost of sensitivities, same run, same machine
    hyd_fmu, mech_fmu = build_pair(ROOT / 'models' / 'lever_cylinder.toml')
    H, T_o = 4e-3, 0.1
    overhead = {}
    for k in (0, 3):
        _, lib_wall, _ = in_process(scene, H, T_o, True, k)
        mech, hyd = open_pair(hyd_fmu, mech_fmu, k)
        t0 = time.perf_counter()
        cosimulate(mech, hyd, H, T_o, k, stabilise=True)
        fmu_wall = time.perf_counter() - t0
        mech.close()
        hyd.close()
        overhead[k] = dict(in_process=lib_wall, fmu=fmu_wall, ratio=fmu_wall / lib_wall)
        print(f"k = {k}: in-process {lib_wall:.2f} s, FMUs {fmu_wall:.2f} s, ratio {fmu_wall / lib_wall:.3f}")
    built = scene.build()
    built.inputs[0].input_force = 2500.0
    t0 = time.perf_counter()
    simulate(built, end_time=T_o)
    plain_engine = time.perf_counter() - t0
    m = MechanismStepper(scene, seeds=np.zeros((0, 3)))
    m.set_inputs(2500.0)
    t0 = time.perf_counter()
    for n in range(round(T_o / H)):
        m.do_step(n * H, H)
    stepper_k0 = time.perf_counter() - t0
    print(f"mechanism alone over {T_o} s: engine simulate() {plain_engine:.2f} s, "
          f"MechanismStepper k = 0 {stepper_k0:.2f} s (ratio {stepper_k0 / plain_engine:.3f})")
    out = dict(end_time=T, reference=dict(step=0.5e-3, wall=ref_time), rows=rows, instability_threshold=threshold,
               fmu_overhead=overhead, sensitivities_off=dict(engine=plain_engine, stepper_k0=stepper_k0,
                                                            ratio=stepper_k0 / plain_engine))
    res = ROOT / 'benchmarks' / 'results'
    res.mkdir(parents=True, exist_ok=True)
    (res / 'cosim_work_precision.json').write_text(json.dumps(out, indent=1))
    lines = [f"instability threshold (smallest unstable H): plain {threshold['plain']}, "
             f"stabilised {threshold['stabilised']} (largest H tried {STEPS[-1]})"]
    lines += [f"FMU overhead k={k}: ratio {v['ratio']:.3f}" for k, v in overhead.items()]
    lines += [f"sensitivities off: stepper/engine ratio {stepper_k0 / plain_engine:.3f}"]
    (res / 'cosim_work_precision.txt').write_text('\n'.join(lines) + '\n')
    print('\n'.join(lines))
    import matplotlib
    matplotlib.use('Agg')
    import matplotlib.pyplot as plt
    fig, ax = plt.subplots(figsize=(6, 4.5))
    for key, mark in (('plain', 'o-'), ('stabilised', 's-')):
        pts = [(r[key]['wall'], r[key]['error'], r['step']) for r in rows if r[key]['stable']]
        if pts:
            ax.loglog([p[0] for p in pts], [p[1] for p in pts], mark, label=key)
            for w, e, h in pts:
                ax.annotate(f'{h * 1e3:g} ms', (w, e), fontsize=7)
    ax.set_xlabel('wall time [s]')
    ax.set_ylabel('max stroke error vs monolithic [m]')
    ax.grid(alpha=0.3, which='both')
    ax.legend()
    fig.tight_layout()
    fig.savefig(res / 'cosim_work_precision.png', dpi=110)
    return 0


if __name__ == '__main__':
    sys.exit(main())
