#!/usr/bin/env python3
"""Co-simulation work-precision: plain vs Jacobian-stabilised Gauss–Seidel (lever_cylinder, weir).

    python benchmarks/cosim_work_precision.py [--end-time 0.2]
    python benchmarks/cosim_work_precision.py --weir tyrolean_weir [--steps 20e-3 10e-3 5e-3]

--weir SCENE: the whole cleaning cycle of a weir scene, values only, in process, with the
scene's valve command and hydraulic start values: per-element KS (σ_eq/σ_lim, ρ = 100) and
the stroke history (at the common points of the coarsest H) of plain and stabilised
Gauss–Seidel at each H against the implicit monolithic coupling at --reference-step
(whose own error is estimated from the monolithic run at twice that step), and wall time.
Writes benchmarks/results/cosim_work_precision_<scene>.{json,txt}.

For communication steps H = 0.5 .. 32 ms: error of the stroke at the common points
(every 32 ms) against the implicit monolithic coupling at 0.5 ms (driver.master.monolithic),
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

from driver.cosim import open_pair  # noqa: E402
from driver.fmus import build_pair  # noqa: E402
from driver.master import (LibraryHydraulic, LibraryMechanism, cosimulate, library_pair, monolithic,  # noqa: E402
                           valve_command)
from flexmbs.cosim import MechanismStepper  # noqa: E402
from flexmbs.scene import load_scene  # noqa: E402
from flexmbs.simulation import simulate  # noqa: E402
from hydraulics.circuit import CircuitParameters  # noqa: E402
from hydraulics.cylinder import HydraulicCylinder  # noqa: E402

STEPS = [0.5e-3, 1e-3, 2e-3, 4e-3, 8e-3, 16e-3, 32e-3]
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


def weir(args):
    """KS and stroke errors of the coupled weir against the monolithic coupling (see module doc)."""
    scene = load_scene(ROOT / 'models' / f'{args.weir}.toml')
    T, command = scene.solver['end_time'], valve_command(scene)

    def run(step, scheme):
        mech, hyd = library_pair(scene)
        t0 = time.perf_counter()
        try:
            if scheme == 'monolithic':
                t, x, _, _ = monolithic(mech.m, hyd.c, step, T, command)
            else:
                r = cosimulate(mech, hyd, step, T, 0, command, stabilise=scheme == 'stabilised')
                t, x = r.times, r.stroke
        except Exception as exc:                   # a diverging coupling ends in a solver or step failure
            return dict(step=step, scheme=scheme, wall=time.perf_counter() - t0, failure=str(exc).splitlines()[0])
        ks = np.concatenate([v for v, _ in mech.m.ks_values().values()])
        return dict(step=step, scheme=scheme, wall=time.perf_counter() - t0, ks=ks, times=t, stroke=x)

    common = max(args.steps)
    ref = run(args.reference_step, 'monolithic')
    ref2 = run(2 * args.reference_step, 'monolithic')

    def errors(r):
        if 'failure' in r:
            return dict(step=r['step'], scheme=r['scheme'], wall=r['wall'], failure=r['failure'])
        every, every_ref = round(common / r['step']), round(common / args.reference_step)
        return dict(step=r['step'], scheme=r['scheme'], wall=r['wall'],
                    ks_error=float(np.max(np.abs(r['ks'] / ref['ks'] - 1.0))),
                    ks_error_loaded=float(np.max(np.abs(r['ks'] - ref['ks'])[ref['ks'] > 0.2] /
                                                 ref['ks'][ref['ks'] > 0.2])),
                    stroke_error=float(np.abs(r['stroke'][::every] - ref['stroke'][::every_ref]).max()),
                    max_ks=float(r['ks'].max()))
    rows = [errors(ref2)]                          # the monolithic row at twice the reference step
    print(f"reference: monolithic at {args.reference_step * 1e3:g} ms ({ref['wall']:.1f} s); its own error "
          f"(monolithic at {2 * args.reference_step * 1e3:g} ms): KS {rows[0]['ks_error']:.2e}, "
          f"stroke {rows[0]['stroke_error']:.2e} m", flush=True)
    for step in args.steps:
        for scheme in ('plain', 'stabilised', 'monolithic'):
            if scheme == 'monolithic' and step <= 2 * args.reference_step:
                continue                           # the reference itself, or its self-check row above
            rows.append(errors(run(step, scheme)))
            e = rows[-1]
            print(f"H = {step * 1e3:5.2f} ms {scheme:>10}: " + (
                f"FAILED ({e['failure'][:90]})" if 'failure' in e else
                f"KS error {e['ks_error']:.2e} (elements above 20 % of the limit {e['ks_error_loaded']:.2e}), "
                f"stroke error {e['stroke_error']:.2e} m, max KS {e['max_ks']:.4f}") + f", {e['wall']:.1f} s",
                flush=True)
    res = ROOT / 'benchmarks' / 'results'
    res.mkdir(parents=True, exist_ok=True)
    out = dict(scene=args.weir, end_time=T, reference=dict(step=args.reference_step, wall=ref['wall'],
                                                           max_ks=float(ref['ks'].max())), rows=rows)
    (res / f'cosim_work_precision_{args.weir}.json').write_text(json.dumps(out, indent=1))
    lines = [f"{args.weir}: coupled errors against the monolithic coupling at {args.reference_step:g} s "
             f"(max KS {ref['ks'].max():.4f})",
             f"{'H [ms]':>7} {'scheme':>10} {'KS err (all)':>12} {'KS err (>20%)':>13} {'stroke err [m]':>14} "
             f"{'wall [s]':>8}"]
    for e in rows:
        lines.append(f"{e['step'] * 1e3:7.2f} {e['scheme']:>10} " + (
            f"{'failed':>12}" if 'failure' in e else
            f"{e['ks_error']:12.2e} {e['ks_error_loaded']:13.2e} {e['stroke_error']:14.2e}") + f" {e['wall']:8.1f}")
    (res / f'cosim_work_precision_{args.weir}.txt').write_text('\n'.join(lines) + '\n')
    print('\n'.join(lines))
    return 0


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument('--end-time', type=float, default=0.192)
    ap.add_argument('--weir', help='a weir scene name: its whole cycle (see module doc)')
    ap.add_argument('--steps', type=float, nargs='+', default=[20e-3, 10e-3, 5e-3, 2.5e-3])
    ap.add_argument('--reference-step', type=float, default=1.25e-3)
    args = ap.parse_args(argv)
    if args.weir:
        return weir(args)
    T = args.end_time
    scene = load_scene(ROOT / 'models' / 'lever_cylinder.toml')
    t0 = time.perf_counter()
    t_ref, x_ref, _, _ = monolithic(*pair(scene, 0), 0.5e-3, T)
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
