"""Is the coupled weir converged to the models?  Schemes, communication steps H and mechanism steps h
against the reference coupling at a fine step (issue 24), values only, in process (library slaves).

    python benchmarks/coupling_convergence.py [--scene tyrolean_weir_coarse] [--runs SPEC ...]
                                              [--optimum docs/optimize_history/optimum.json]

Each run is `cosimulate` as `python -m driver optimize` runs it (the scene's static start, stabilised
Gauss–Seidel) with H, h and the corrections c of its SPEC "H,h,c" [s, s, -] (and "H,h,c,s": s implicit hydraulic substeps
per communication step instead of the scene's); SPEC "H,h,ref" is the
reference coupling (`driver.monolithic`: every step corrected until the end-force mismatch is below
1e-2 N).  The reference of the table is the finest reference run.  Per run: max KS / limit and its
element, the worst element among those with KS ≥ 20 % of the limit (|KS/KS_ref − 1|), the stroke error
[mm] (max over the reference's time points, interpolated), the coupling error indicator (driver/master.py)
and the wall time (one run, on whatever else the machine did).  A Richardson estimate of the reference's
own error, KS_ref(h) − KS_ref(h/2) for first order, is printed too.  Writes
benchmarks/results/coupling_convergence_<scene>.{txt,json} and a plot of the most loaded element's
stress against time at several steps, docs/img/<scene>_stress_vs_step.png.  `--optimum`: run the design of
an optimum.json of `python -m driver optimize` instead of the start design (files <scene>_optimum); `--tag T`
appends _T to the file names.
"""
import argparse
import json
import sys
import time
import warnings
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path[:0] = [str(ROOT / 'fmu_src'), str(ROOT)]

from driver.library_slaves import library_pair  # noqa: E402
from driver.master import CouplingDivergedError, cosimulate, valve_command  # noqa: E402
from driver.monolithic import monolithic  # noqa: E402
from driver.progress import print_progress  # noqa: E402
from flexmbs.scene import load_scene  # noqa: E402
from weir_mesh_convergence import design_text, optimum_design  # noqa: E402  (benchmarks/, the script's folder)

#: the measured table: H = h from 20 to 1.25 ms with 1 and 2 corrections, mechanism substeps h = H/4, the
#: reference coupling down to 0.625 ms
DEFAULT_RUNS = ([f'{H},{H},{c}' for H in (0.02, 0.01, 0.005, 0.0025, 0.00125) for c in (0, 1, 2)]
                + [f'{H},{H / 4},{c}' for H in (0.02, 0.005, 0.0025) for c in (1, 2)]
                + [f'{H},{H},ref' for H in (0.02, 0.005, 0.0025, 0.00125, 0.000625)])


def run(scene, H, h, corrections, design=None, hydraulic_substeps=None):
    """One coupled cycle at `design` (default: the start design), with `hydraulic_substeps` implicit hydraulic steps
    per communication step (default: the scene's): KS per element, the stroke history, the element stresses per
    step, the result."""
    mechanism, hydraulics = library_pair(scene, design, mechanism_solver={'step_size': h}, hydraulic_parameters=(
        None if hydraulic_substeps is None else {'substeps': hydraulic_substeps}))
    stresses = []
    record = lambda n: stresses.append(np.concatenate(list(mechanism.m.element_stress().values())))
    t0 = time.perf_counter()
    with warnings.catch_warnings():
        warnings.simplefilter('ignore')
        try:
            if corrections == 'ref':
                r = monolithic(mechanism, hydraulics, H, scene.solver['end_time'], valve_command(scene),
                               progress=print_progress, progress_interval=4.0)
            else:
                r = cosimulate(mechanism, hydraulics, H, scene.solver['end_time'], 0, valve_command(scene),
                               'gauss-seidel', True, int(corrections), after_step=record, progress=print_progress,
                               progress_interval=4.0)
        except CouplingDivergedError as exc:
            return dict(H=H, h=h, corrections=corrections, substeps=hydraulic_substeps, wall=time.perf_counter() - t0,
                        failed=str(exc))
    wall = time.perf_counter() - t0
    ks = np.concatenate([v for v, _ in mechanism.m.ks_values().values()])
    return dict(H=H, h=h, corrections=corrections, substeps=hydraulic_substeps, wall=wall, ks=ks.tolist(), times=r.times.tolist(),
                stroke=r.stroke.tolist(), indicator=r.coupling_error, stress=np.array(stresses).tolist())


def table(rows, scene):
    refs = sorted((r for r in rows if r['corrections'] == 'ref'), key=lambda r: r['H'])
    ref = refs[0]
    ks_ref, t_ref, x_ref = np.array(ref['ks']), np.array(ref['times']), np.array(ref['stroke'])
    loaded = ks_ref >= 0.2
    lines = [f"{scene}: reference coupling at H = h = {ref['H'] * 1e3:g} ms, max KS/limit {ks_ref.max():.5f} "
             f"(element {ks_ref.argmax()}); {loaded.sum()} of {len(ks_ref)} elements at >= 20 % of the limit"]
    if len(refs) > 1:
        richardson = np.abs(np.array(refs[1]['ks']) - ks_ref)[loaded] / ks_ref[loaded]
        lines.append(f"Richardson (first order): the reference itself is about {richardson.max():.2%} off the "
                     f"limit H -> 0 (worst element, KS_ref({refs[1]['H'] * 1e3:g} ms) - KS_ref({ref['H'] * 1e3:g} ms))")
    lines += ['', '| H [ms] | h [ms] | scheme | max KS/limit | worst element ≥ 20 % | stroke [mm] | indicator | wall [s] |',
              '|---|---|---|---|---|---|---|---|']
    for r in rows:
        scheme = 'reference' if r['corrections'] == 'ref' else f"{r['corrections']} corrections"
        if r.get('substeps') is not None:
            scheme += f", {r['substeps']} hydraulic substeps"
        if 'failed' in r:
            reason = r['failed'].splitlines()
            lines.append(f"| {r['H'] * 1e3:g} | {r['h'] * 1e3:g} | {scheme} | failed: {reason[0][:90]} | – | – | "
                         f"{reason[-1][:60]} | {r['wall']:.1f} |")
            continue
        ks = np.array(r['ks'])
        stroke = np.abs(np.array(r['stroke']) - np.interp(r['times'], t_ref, x_ref)).max() * 1e3
        lines.append(f"| {r['H'] * 1e3:g} | {r['h'] * 1e3:g} | {scheme} | {ks.max():.4f} | "
                     f"{np.abs(ks / ks_ref - 1)[loaded].max():.2%} | {stroke:.3f} | {r['indicator']:.3%} | "
                     f"{r['wall']:.1f} |")
    return '\n'.join(lines)


def plot(rows, scene, path):
    import matplotlib
    matplotlib.use('Agg')
    import matplotlib.pyplot as plt
    shown = [r for r in rows if r['corrections'] == '2' and r['h'] == r['H'] and 'failed' not in r]
    if not shown:
        return
    finest = min(shown, key=lambda r: r['H'])
    element = int(np.argmax(finest['ks']))
    fig, ax = plt.subplots(figsize=(10, 4))
    for r in sorted(shown, key=lambda r: -r['H']):
        stress = np.array(r['stress'])
        ax.plot(r['times'][1:], stress[:, element] / 1e6, lw=0.9, label=f"H = h = {r['H'] * 1e3:g} ms")
    ax.set_xlabel('time [s]')
    ax.set_ylabel(f'peak σ_eq of element {element} [MPa]')
    ax.set_title(f'{scene}: the most loaded element against the step (2 corrections, static start)')
    ax.grid(alpha=0.3)
    ax.legend(fontsize=8)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)


def main():
    ap = argparse.ArgumentParser(description=__doc__.split('\n')[0])
    ap.add_argument('--scene', default='tyrolean_weir_coarse')
    ap.add_argument('--runs', nargs='+', default=DEFAULT_RUNS, help='H,h,corrections[,hydraulic substeps] or H,h,ref [s, s, -, -]')
    ap.add_argument('--tag', help='a suffix of the result files, e.g. hydraulic_substeps (default: none)')
    ap.add_argument('--optimum', help='an optimum.json whose design to run (default: the start design)')
    args = ap.parse_args()
    scene = load_scene(ROOT / 'models' / f'{args.scene}.toml')
    design = None if args.optimum is None else optimum_design(scene, args.optimum)
    name = args.scene + ('' if design is None else '_optimum') + (f'_{args.tag}' if args.tag else '')
    results = ROOT / 'benchmarks' / 'results'
    rows = []
    for spec in args.runs:
        H, h, c, *s = spec.split(',')
        rows.append(run(scene, float(H), float(h), c, design, int(s[0]) if s else None))
        r = rows[-1]
        print(f"H = {r['H'] * 1e3:g} ms, h = {r['h'] * 1e3:g} ms, {c}: " + (
            f"failed: {r['failed']}" if 'failed' in r else
            f"max KS {max(r['ks']):.5f}, indicator {r['indicator']:.3%}, {r['wall']:.1f} s"), flush=True)
        (results / f'coupling_convergence_{name}.json').write_text(
            json.dumps([{k: v for k, v in x.items() if k != 'stress'} for x in rows]))
    text = table(rows, args.scene)
    if design is not None:
        text = f"At the design of {args.optimum}: {design_text(scene, design)}\n" + text
    print(text)
    (results / f'coupling_convergence_{name}.txt').write_text(text + '\n')
    plot(rows, args.scene, ROOT / 'docs' / 'img' / f'{name}_stress_vs_step.png')


if __name__ == '__main__':
    main()
