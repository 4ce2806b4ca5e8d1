"""Mesh convergence of the Tyrolean weir scene: refine every member once (element count x 2).

    PYTHONPATH=fmu_src python benchmarks/weir_mesh_convergence.py [scene.toml ...]
    PYTHONPATH=fmu_src python benchmarks/weir_mesh_convergence.py --coupled [--factors 1 2 4] [--reuse]
        [--optimum docs/optimize_history/optimum.json] [--step H]
    PYTHONPATH=fmu_src python benchmarks/weir_mesh_convergence.py --start-transient

`--coupled` (issue 24): the coupled cleaning cycle of models/tyrolean_weir.toml, see `coupled_main`.
`--start-transient`: the x4 stand-alone start transient of docs/reduction.md, see `start_transient_main`.

For each scene (default: models/tyrolean_weir.toml and models/tyrolean_weir_coarse.toml)
one cleaning cycle is run stand-alone (the position-servo drive below replaces the
hydraulic FMU) on the scene's mesh and on the mesh with every member's element count
doubled.  Compared per component group and per flexible body:

* the peak over the run of the element stress (output `element_stress`: max von Mises
  over the 8 recovery points at both element ends), max over the group's elements;
* the KS aggregate over the whole motion (integral form, rho = 100, on sigma/100 MPa;
  `simulate_with_sensitivities`), max over the group's elements.

Pass (checked for the first scene, the default one; the coarse test variant, which is
also coarse in time, is shown for information): every change < 2 % of the value, for every group whose stress reaches 20 % of the
100 MPa limit (groups far below the limit cannot become active constraints; their change
is reported relative to the limit instead).

The stand-alone drive (`standalone`) is also used by tests/test_weir_model.py: the
cylinder actuator gets a stiffness k, damping c and the force k x_ref(t), so that with
the retracted length l_r = free_length its force is the stroke servo

    F = -k (l - l_r) - c l' + F_0 + k x_ref(t) = F_0 + k (x_ref(t) - x) - c x',   x = l - l_r,

with the preload F_0 = 1.2 kN that holds the comb at rest at t = 0 (so that the run does not
start with the comb dropping onto the cylinder), x_ref rising from the rest stroke 10 mm to 115 mm during the extension window of the
scene's cycle, held, and lowered again (cosine ramps).  k = 5e6 N/m is of the order of
the oil-column stiffness of the Ø50 mm cylinder (beta A^2 / V); c = 4e4 N s/m damps the
comb-on-cylinder mode (~25 Hz) to about 0.6 of critical.
"""
import copy
import os
import sys
import time
import tomllib
from pathlib import Path

# One BLAS thread: the iteration matrices are small (N < 500) and multi-threaded
# OpenBLAS LU on a loaded 2-core machine is ~500x slower than single-threaded.
os.environ.setdefault('OPENBLAS_NUM_THREADS', '1')

import numpy as np  # noqa: E402

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT / 'fmu_src'))

from flexmbs.scene import load_scene  # noqa: E402
from flexmbs.sensitivity import simulate_with_sensitivities  # noqa: E402

MODELS = ROOT / 'models'
STRESS_LIMIT = 100e6          # Pa
TOLERANCE = 0.02              # relative change allowed on refinement
RELEVANT = 0.2                # groups below 20 % of the limit: change judged against the limit

#: stand-alone servo: stiffness [N/m], damping [N s/m], preload [N], rest and top stroke [m]
SERVO_K, SERVO_C = 5e6, 4e4
SERVO_PRELOAD = 1.2e3         # holds the comb at rest (initial design: 575 N m / 0.491 m + rod weight)
STROKE_REST, STROKE_TOP = 0.010, 0.115
#: cleaning cycle windows [s] per scene name: start/end of the extension, start/end of
#: the retraction (the same windows as the valve command for the hydraulic FMU)
CYCLES = {'tyrolean_weir': (0.1, 1.2, 2.0, 2.8),
          'tyrolean_weir_coarse': (0.1, 1.2, 1.5, 2.3)}


def load_data(path):
    """The scene file as a dict (load_scene accepts it, after modification)."""
    with open(path, 'rb') as fh:
        data = tomllib.load(fh)
    data.setdefault('scene', {}).setdefault('name', Path(path).stem)
    return data


def standalone(data, k=SERVO_K, c=SERVO_C, preload=SERVO_PRELOAD, cycle=None):
    """A copy of the scene dict with the position-servo drive on the actuator `cylinder`."""
    data = copy.deepcopy(data)
    cycle = cycle or CYCLES[data['scene']['name']]
    t0, t1, t2, t3 = cycle
    for f in data['forces']:
        if f['name'] == 'cylinder':
            f.update(stiffness=k, damping=c,
                     force={'type': 'piecewise', 'times': [0.0, t0, t1, t2, t3],
                            'values': [k * STROKE_REST] + [preload + k * x for x in
                                                           (STROKE_REST, STROKE_TOP, STROKE_TOP, STROKE_REST)]})
            return data
    raise KeyError("scene has no actuator named 'cylinder'")


def refine(data, factor=2, sections=None):
    """A copy of the scene dict with every member's element count multiplied by `factor` (only the members of
    the named `sections`, if given)."""
    data = copy.deepcopy(data)
    for body in data['bodies'].values():
        for m in body.get('members', []):
            m['elements'] = member_factor(m, factor, sections) * m.get('elements', 1)
    return data


def member_factor(member, factor, sections):
    """How many elements each element of a member (a scene-dict table) becomes under `refine`."""
    return factor if sections is None or member['section'] in sections else 1


def element_groups(scene, body):
    """Component group (section name) of every element of a flexible body, in mesh order."""
    return np.array([m.section for m in scene.bodies[body].members for _ in range(m.elements)])


def element_members(scene, body):
    """Member index of every element of a flexible body, in mesh order."""
    return np.array([j for j, m in enumerate(scene.bodies[body].members) for _ in range(m.elements)])


def run(data):
    """One stand-alone cycle: per flexible body the element groups, peak stress and KS [Pa]."""
    scene = load_scene(data)
    cpu, wall = time.process_time(), time.perf_counter()
    r = simulate_with_sensitivities(scene, seeds=np.zeros((0, len(scene.design))), stress_limit=STRESS_LIMIT)
    cpu, wall = time.process_time() - cpu, time.perf_counter() - wall
    names = [c[0] if isinstance(c, tuple) else c for c in r.columns]
    out = {}
    for body, spec in scene.bodies.items():
        if not spec.flexible:
            continue
        cols = [i for i, n in enumerate(names) if n.startswith(f'{body}_stress.e')]
        out[body] = dict(groups=element_groups(scene, body), members=element_members(scene, body),
                         peak=r.data[:, cols].max(axis=0),
                         ks=r.ks[body][0] * STRESS_LIMIT)
    built = scene.build()
    stats = dict(cpu=cpu, wall=wall, steps=r.stats['steps'], N=built.system.N,
                 elements={b: len(m.elements) for b, m in built.meshes.items()})
    return out, stats


def compare(base, fine):
    """Rows (body, group, peak, peak_fine, change, ks, ks_fine, change, judged, ok)."""
    rows = []
    for body in base:
        b, f = base[body], fine[body]
        labels = list(dict.fromkeys(b['groups'])) + ['(body)']
        for g in labels:
            mb = np.ones(len(b['groups']), bool) if g == '(body)' else b['groups'] == g
            mf = np.ones(len(f['groups']), bool) if g == '(body)' else f['groups'] == g
            p0, p1 = b['peak'][mb].max(), f['peak'][mf].max()
            k0, k1 = b['ks'][mb].max(), f['ks'][mf].max()
            relevant = max(p0, k0) >= RELEVANT * STRESS_LIMIT
            ref_p, ref_k = (p0, k0) if relevant else (STRESS_LIMIT, STRESS_LIMIT)
            dp, dk = (p1 - p0) / ref_p, (k1 - k0) / ref_k
            rows.append((body, g, p0, p1, dp, k0, k1, dk, 'value' if relevant else 'limit',
                         abs(dp) < TOLERANCE and abs(dk) < TOLERANCE))
    return rows


def worst_member(base, fine):
    """Largest relative change of a single member's peak stress or KS among the members that
    reach 20 % of the limit: (change, body, member index, quantity)."""
    worst = (0.0, None, None, None)
    for body in base:
        b, f = base[body], fine[body]
        for j in np.unique(b['members']):
            for q in ('peak', 'ks'):
                v0, v1 = b[q][b['members'] == j].max(), f[q][f['members'] == j].max()
                if v0 >= RELEVANT * STRESS_LIMIT and abs(v1 - v0) / v0 > abs(worst[0]):
                    worst = ((v1 - v0) / v0, body, int(j), q)
    return worst


def table(rows):
    head = (f"{'body':<14}{'group':<11}{'peak [MPa]':>11}{'refined':>9}{'change':>8}"
            f"{'KS [MPa]':>10}{'refined':>9}{'change':>8}  rel. to")
    lines = [head, '-' * len(head)]
    for body, g, p0, p1, dp, k0, k1, dk, judged, ok in rows:
        lines.append(f"{body:<14}{g:<11}{p0 / 1e6:>11.2f}{p1 / 1e6:>9.2f}{100 * dp:>+7.2f}%"
                     f"{k0 / 1e6:>10.2f}{k1 / 1e6:>9.2f}{100 * dk:>+7.2f}%  {judged}{'' if ok else '  FAIL'}")
    return '\n'.join(lines)


def main(paths):
    all_ok = True
    for n, path in enumerate(paths):
        data = standalone(load_data(path))
        base, s0 = run(data)
        fine, s1 = run(refine(data))
        rows = compare(base, fine)
        ok = all(r[-1] for r in rows)
        if n == 0:
            all_ok &= ok
        print(f"\n{Path(path).name}: elements {s0['elements']} -> {s1['elements']}, "
              f"unknowns N = {s0['N']} -> {s1['N']}, {s0['steps']} steps; "
              f"CPU {s0['cpu']:.2f} s -> {s1['cpu']:.2f} s (wall {s0['wall']:.2f} s -> {s1['wall']:.2f} s)")
        print(table(rows))
        w = worst_member(base, fine)
        print(f"largest change of a group or body maximum: {100 * max(max(abs(r[4]), abs(r[7])) for r in rows):.2f} %"
              f" (limit {100 * TOLERANCE:.0f} %) -> {'PASS' if ok else 'FAIL'}"
              f"{'' if n == 0 else ' (information only: the coarse test variant)'}")
        print(f"largest change of a single member (members >= {100 * RELEVANT:.0f} MPa): {100 * w[0]:+.2f} % "
              f"({w[1]} members[{w[2]}], {w[3]})")
    return 0 if all_ok else 1


# ----------------------------------------------------------------------------- coupled mode (issue 24)
#: refinement factors of the coupled table: each element of the shipped mesh becomes `factor` elements
COUPLED_FACTORS = (1, 2, 4)
#: the extra coupled run: only the tines refined x2 (the elements the x1 mesh misses by > 1 %)
TINES_ONLY = (2, ('cr_tine',))
RESULTS = ROOT / 'benchmarks' / 'results'


def coupled_run(data, log=print, design=None):
    """One coupled cleaning cycle of the scene dict at `design` (default: the scene's start values) as
    `python -m driver optimize` evaluates it, values only: the library slaves
    (`driver.library_slaves.library_pair`) under `driver.master.cosimulate` with the scene's communication
    step, stabilisation, corrections and valve command.  Per flexible body the KS and the peak σ_eq over the
    run of every element [Pa]; the stroke history [m]; wall time [s]."""
    from driver.library_slaves import library_pair
    from driver.master import communication_step, cosimulate, valve_command
    scene = load_scene(data)
    mechanism, hydraulics = library_pair(scene, design)
    peak = {body: np.zeros(len(s)) for body, s in mechanism.m.element_stress().items()}

    def record_peak(n):
        for body, s in mechanism.m.element_stress().items():
            np.maximum(peak[body], s, out=peak[body])

    def report(p):
        log(f"  t = {p.t:.3f} / {p.end_time:g} s, {p.steps}/{p.n_steps} steps, {p.wall_time:.0f} s, "
            f"about {p.eta:.0f} s left")
    wall = time.perf_counter()
    r = cosimulate(mechanism, hydraulics, communication_step(scene), scene.solver['end_time'], 0,
                   valve_command(scene), stabilise=scene.cosimulation['stabilise'],
                   corrections=scene.cosimulation['corrections'], after_step=record_peak, progress=report,
                   progress_interval=30.0)
    wall = time.perf_counter() - wall
    ks = {body: (v * STRESS_LIMIT).tolist() for body, (v, _) in mechanism.m.ks_values().items()}
    return dict(N=mechanism.m.built.system.N, elements={b: len(v) for b, v in ks.items()}, ks=ks,
                peak={b: v.tolist() for b, v in peak.items()}, times=r.times.tolist(), stroke=r.stroke.tolist(),
                step=communication_step(scene), corrections=scene.cosimulation['corrections'],
                indicator=r.coupling_error, wall=wall)


def element_splits(data, body, factor, sections=None):
    """Per element of a body of the unrefined scene dict, how many elements `refine` makes of it."""
    return np.concatenate([np.full(m.get('elements', 1), member_factor(m, factor, sections))
                           for m in data['bodies'][body]['members']])


def on_original_elements(values, splits):
    """Per element of the unrefined mesh, the max over the elements it became (`splits`: their counts):
    `refine` splits every member's elements in order along the member and members stay in order."""
    return np.maximum.reduceat(np.asarray(values), np.concatenate([[0], np.cumsum(splits)[:-1]]))


def richardson(coarse, medium, fine):
    """Per element, for a refinement ratio 2: the observed order p = log2((K_m − K_c)/(K_f − K_m)) and the
    extrapolated K_∞ = K_f + (K_f − K_m)/(2^p − 1) where the differences have one sign and shrink (p > 0);
    elsewhere p = NaN and K_∞ = K_f (no asymptotic range)."""
    d1, d2 = medium - coarse, fine - medium
    ok = (d1 * d2 > 0) & (np.abs(d2) < np.abs(d1))
    p = np.full(len(fine), np.nan)
    p[ok] = np.log2(d1[ok] / d2[ok])
    limit = fine.copy()
    limit[ok] = fine[ok] + d2[ok] / (2.0 ** p[ok] - 1.0)
    return p, limit


def run_key(factor, sections=None):
    """The JSON key of a coupled run: '2', or '2:cr_tine' for a refinement of some sections only."""
    return str(factor) if sections is None else f"{factor}:{','.join(sections)}"


def coupled_table(runs, base_data, extra=()):
    """The mesh table of the coupled cycle: per uniform refinement (`runs`: {factor: run}) and per `extra`
    ((factor, sections, run), partial refinements) KS against the finest uniform mesh (and Richardson), on
    the original elements; per element the elements ≥ 20 % of the limit."""
    scene = load_scene(base_data)
    factors = sorted(runs)
    finest = factors[-1]
    bodies = list(runs[finest]['ks'])
    rows = [(f, None, runs[f]) for f in factors] + list(extra)
    on_base = lambda f, sec, r, q: {b: on_original_elements(r[q][b], element_splits(base_data, b, f, sec))
                                    for b in bodies}
    ks = {f: on_base(f, None, runs[f], 'ks') for f in factors}
    peak = {f: on_base(f, None, runs[f], 'peak') for f in factors}
    ref = ks[finest]
    loaded = {b: ref[b] >= RELEVANT * STRESS_LIMIT for b in bodies}
    triple = len(factors) >= 3 and factors[-3:] == [factors[-1] // 4, factors[-1] // 2, factors[-1]]
    extrap = {b: richardson(*(ks[f][b] for f in factors[-3:])) for b in bodies} if triple else None
    r0 = runs[finest]
    lines = [f"Coupled cleaning cycle of {scene.name} (driver.master.cosimulate, library slaves, values only): "
             f"H = h = {r0['step'] * 1e3:g} ms, {r0['corrections']} corrections, the scene's static start; "
             f"every member's element count x {', '.join(map(str, factors))}.  KS (integral, rho = 100) per element "
             f"of the shipped mesh (max over the elements it became); reference: the x{finest} mesh"
             + (", and the Richardson limit of x1, x2, x4 where the sequence allows it" if triple else "")
             + f"; {sum(int(v.sum()) for v in loaded.values())} elements with KS >= {RELEVANT:.0%} of the "
             f"{STRESS_LIMIT / 1e6:g} MPa limit.", '',
             f'| mesh | N | elements | max KS [MPa] (body e) | worst element >= 20 % vs x{finest} | worst vs Richardson '
             f'| worst peak-stress change vs x{finest} | stroke vs x{finest} [mm] | coupling indicator | wall [s] |',
             '|---|---|---|---|---|---|---|---|---|---|']

    def worst(values, against):
        rel = {b: np.where(loaded[b], np.abs(values[b] / against[b] - 1), 0.0) for b in bodies}
        b = max(bodies, key=lambda b: rel[b].max())
        return rel[b].max(), b, int(rel[b].argmax())
    t_ref, x_ref = np.array(r0['times']), np.array(r0['stroke'])
    for f, sections, r in rows:
        k, pk = on_base(f, sections, r, 'ks'), on_base(f, sections, r, 'peak')
        top = max(bodies, key=lambda b: k[b].max())
        w = worst(k, ref)
        wr = worst(k, {b: extrap[b][1] for b in bodies}) if triple else None
        wp = worst(pk, peak[finest])
        stroke = np.abs(np.array(r['stroke']) - np.interp(r['times'], t_ref, x_ref)).max() * 1e3
        label = f"x{f}" + ('' if sections is None else f" ({', '.join(sections)} only)")
        lines.append(f"| {label} | {r['N']} | {sum(r['elements'].values())} | {k[top].max() / 1e6:.2f} ({top} "
                     f"e{int(k[top].argmax())}) | {w[0]:.2%} ({w[1]} e{w[2]}) | "
                     + (f"{wr[0]:.2%} ({wr[1]} e{wr[2]})" if triple else '–')
                     + f" | {wp[0]:.2%} ({wp[1]} e{wp[2]}) | {stroke:.3f} | {r['indicator']:.3%} | {r['wall']:.0f} |")
    head = ' | '.join(f'KS x{f} [MPa]' for f in factors)
    extra_ks = [(f"x{f} {'+'.join(sec)} only", on_base(f, sec, r, 'ks')) for f, sec, r in extra]
    extra_head = ''.join(f' KS {label} [MPa] | vs x{finest} |' for label, _ in extra_ks)
    lines += ['', f'Elements with KS >= {RELEVANT:.0%} of the limit (shipped-mesh numbering; member, group):', '',
              f"| body | e | member | group | {head} | x1 vs x{finest} |"
              + (' order p | K_inf [MPa] | x1 vs K_inf |' if triple else '') + extra_head,
              '|---|---|---|---|' + '---|' * len(factors) + '---|' + ('---|---|---|' if triple else '')
              + '---|---|' * len(extra_ks)]
    for b in bodies:
        members, groups = element_members(scene, b), element_groups(scene, b)
        for e in np.flatnonzero(loaded[b]):
            row = (f"| {b} | {e} | {members[e]} | {groups[e]} | "
                   + ' | '.join(f'{ks[f][b][e] / 1e6:.2f}' for f in factors)
                   + f" | {ks[factors[0]][b][e] / ref[b][e] - 1:+.2%} |")
            if triple:
                p, lim = extrap[b][0][e], extrap[b][1][e]
                row += (f" {p:.2f} | {lim / 1e6:.2f} | {ks[factors[0]][b][e] / lim - 1:+.2%} |" if np.isfinite(p)
                        else ' – | – | – |')
            row += ''.join(f' {k[b][e] / 1e6:.2f} | {k[b][e] / ref[b][e] - 1:+.2%} |' for _, k in extra_ks)
            lines.append(row)
    return '\n'.join(lines)


def design_text(scene, design):
    """`name = value m, ...` of a design vector in the scene's variable order."""
    return ', '.join(f'{v.name} = {x:.6g} m' for v, x in zip(scene.design, design))


def optimum_design(scene, path):
    """The design vector (the scene's variable order) of an optimum.json of `python -m driver optimize`."""
    import json
    design = json.loads(Path(path).read_text())['design']
    return np.array([design[v.name]['optimal'] for v in scene.design])


def coupled_main(factors, reuse, optimum=None, step=None):
    """Run (or, with `reuse`, read back from the JSON) the coupled cycle at each refinement (and, at the start
    design, the tines-only refinement TINES_ONLY), write benchmarks/results/weir_mesh_convergence_coupled
    {,_optimum}.{json,txt} after every run and print the table.  `optimum`: an optimum.json whose design is
    run instead of the start design (issue 24, item 6: the optimum on the refined mesh); `step` [s]: H = h
    instead of the scene's step (files ..._H<step in ms>ms)."""
    import json
    name = ('weir_mesh_convergence_coupled' + ('' if optimum is None else '_optimum')
            + ('' if step is None else f'_H{step * 1e3:g}ms'))
    path = RESULTS / f'{name}.json'
    runs = json.loads(path.read_text()) if reuse and path.exists() else {}
    base = load_data(MODELS / 'tyrolean_weir.toml')
    if step is not None:
        base['solver']['step_size'] = step
        base['cosimulation'].pop('step', None)
    design = None if optimum is None else optimum_design(load_scene(base), optimum)
    extra = [TINES_ONLY] if optimum is None else []
    for f, sections in [(f, None) for f in factors] + extra:
        key = run_key(f, sections)
        if key in runs:
            print(f"x{key}: reused from {path.name} ({runs[key]['wall']:.0f} s)", flush=True)
            continue
        print(f"x{key}: coupled cycle ...", flush=True)
        r = runs[key] = coupled_run(refine(base, f, sections), lambda m: print(m, flush=True), design)
        print(f"x{key}: N = {r['N']}, max KS {max(max(v) for v in r['ks'].values()) / 1e6:.2f} MPa, "
              f"wall {r['wall']:.0f} s", flush=True)
        path.write_text(json.dumps(runs))
    text = coupled_table({f: runs[run_key(f)] for f in factors}, base, [(*e, runs[run_key(*e)]) for e in extra])
    if optimum is not None:
        text = f"At the design of {optimum}: {design_text(load_scene(base), design)}\n\n" + text
    print(text)
    (RESULTS / f'{name}.txt').write_text(text + '\n')
    return 0


# ----------------------------------------------------------------------------- the x4 start transient
#: (factor, step h [s], [solver] start, LU) of the start-transient table; LU 'sparse' is what the stepper
#: picks above its dense limit (N > 250: the x2 and x4 meshes), 'dense' forces LAPACK for the same model
START_TRANSIENT_CASES = ([(f, 0.02, s, 'auto') for f in (1, 2, 4) for s in ('given', 'static')]
                         + [(4, 0.02, s, 'dense') for s in ('given', 'static')]
                         + [(f, 0.0025, 'given', 'auto') for f in (1, 4)] + [(4, 0.0025, 'given', 'dense'),
                                                                              (4, 0.0025, 'static', 'auto')])
#: the time windows [s] of the support elements' peak stress: before the valve opens (0.1 s), the next 0.4 s,
#: and the rest of the cycle
TRANSIENT_WINDOWS = (0.1, 0.5)


def support_elements(scene):
    """The two trash-rack elements at the corner supports of the upstream cross member (members 4 = node 0 ->
    4 and 6 = node 5 -> 1): the first element of member 4, next to the reference node 0, and the last of
    member 6, next to the support node 1."""
    members = element_members(scene, 'trash_rack')
    return int(np.flatnonzero(members == 4)[0]), int(np.flatnonzero(members == 6)[-1])


def start_transient_run(factor, h, start_mode, lu):
    """The stand-alone cycle of the x`factor` mesh at step h with `[solver] start = start_mode`, stepped by
    GeneralizedAlpha directly so that the LU can be forced dense (`lu` = 'dense') or left to the stepper's
    dense limit ('auto').  KS of every element [Pa] and the peak σ_eq [Pa] of the two support elements in each
    of the windows split at TRANSIENT_WINDOWS."""
    from flexmbs.integrator import GeneralizedAlpha
    from flexmbs.responses import StressResponses, element_peak_stress
    from flexmbs.simulation import start, step_count
    data = refine(standalone(load_data(MODELS / 'tyrolean_weir.toml')), factor)
    data['solver'].update(start=start_mode, step_size=h)
    scene = load_scene(data)
    built = scene.build()
    s = built.solver
    stepper = GeneralizedAlpha(built.system, built.q0, built.qd0, h, rho_inf=s['rho_inf'],
                               tol=s['newton_tol'], max_iter=s['max_iterations'],
                               **({'dense_limit': built.system.N} if lu == 'dense' else {}))
    responses = StressResponses(built.system.bodies, STRESS_LIMIT)
    trash = next(b for _, b in responses.flexible if b.name == 'trash_rack')
    elements = support_elements(scene)
    wall = time.perf_counter()
    start(stepper, built)
    stepper.initialize()
    n = step_count(s['end_time'], h)
    peaks = np.zeros((len(TRANSIENT_WINDOWS) + 1, 2))
    for _ in range(n):
        stepper.step()
        responses.sample(stepper.q, weight=1.0 / n)
        sigma = element_peak_stress(trash, stepper.q)[list(elements)]
        window = np.searchsorted(TRANSIENT_WINDOWS, stepper.t - 1e-12)
        np.maximum(peaks[window], sigma, out=peaks[window])
    ks = {b: v * STRESS_LIMIT for b, (v, _) in responses.ks_values().items()}
    return dict(factor=factor, h=h, start=start_mode, lu='dense' if stepper.dense else 'sparse', N=built.system.N,
                elements=elements, ks=ks, peaks=peaks, wall=time.perf_counter() - wall)


def start_transient_main():
    """The start-transient table (benchmarks/results/weir_mesh_start_transient.txt), row by row."""
    head = ('| mesh | h [ms] | start | LU | N | support elements | KS [MPa] | peak sigma_eq [MPa], t <= 0.1 s | '
            '0.1-0.5 s | > 0.5 s | max KS trash / cleaning [MPa] | max abs. KS change vs auto LU [MPa] | wall [s] |')
    lines = ["Stand-alone cycle of tyrolean_weir (servo drive), every member's element count x factor, "
             "the support elements of the upstream cross member (next to node 0, the reference node, and "
             "next to node 1).  One run each, loaded machine.", '', head, '|' + '---|' * 13]
    path = RESULTS / 'weir_mesh_start_transient.txt'
    runs = {}
    for case in START_TRANSIENT_CASES:
        r = runs[case] = start_transient_run(*case)
        auto = runs.get(case[:3] + ('auto',))
        change = (max(np.abs(r['ks'][b] - auto['ks'][b]).max() for b in r['ks']) / 1e6
                  if case[3] == 'dense' and auto else None)
        lines.append(f"| x{r['factor']} | {r['h'] * 1e3:g} | {r['start']} | {r['lu']} | {r['N']} | "
                     f"e{r['elements'][0]}, e{r['elements'][1]} | "
                     + ', '.join(f"{r['ks']['trash_rack'][e] / 1e6:.2f}" for e in r['elements'])
                     + ''.join(f" | {', '.join(f'{v / 1e6:.1f}' for v in window)}" for window in r['peaks'])
                     + " | "
                     f"{r['ks']['trash_rack'].max() / 1e6:.2f} / {r['ks']['cleaning_rack'].max() / 1e6:.2f} | "
                     + ('–' if change is None else f'{change:.1e}') + f" | {r['wall']:.0f} |")
        print(lines[-1], flush=True)
        path.write_text('\n'.join(lines) + '\n')
    return 0


if __name__ == '__main__':
    import argparse
    ap = argparse.ArgumentParser(description=__doc__.split('\n')[0])
    ap.add_argument('scenes', nargs='*', default=[MODELS / 'tyrolean_weir.toml', MODELS / 'tyrolean_weir_coarse.toml'],
                    help='stand-alone mode: the scene files (default: the full and the coarse weir)')
    ap.add_argument('--coupled', action='store_true', help='the coupled mesh table of tyrolean_weir (issue 24)')
    ap.add_argument('--factors', type=int, nargs='+', default=COUPLED_FACTORS, help='--coupled: refinements')
    ap.add_argument('--reuse', action='store_true', help='--coupled: keep the runs already in the JSON')
    ap.add_argument('--optimum', help='--coupled: the optimum.json whose design to run (default: the start design)')
    ap.add_argument('--step', type=float, help="--coupled: H = h [s] instead of the scene's")
    ap.add_argument('--start-transient', action='store_true',
                    help='the x4 start transient of docs/reduction.md: start given/static, dense/sparse LU')
    args = ap.parse_args()
    if args.coupled:
        sys.exit(coupled_main(args.factors, args.reuse, args.optimum, args.step))
    if args.start_transient:
        sys.exit(start_transient_main())
    sys.exit(main(args.scenes))
