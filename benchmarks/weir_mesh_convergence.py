"""Mesh convergence of the Tyrolean weir scene: refine every member once (element count x 2).

    PYTHONPATH=fmu_src python benchmarks/weir_mesh_convergence.py [scene.toml ...]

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


def refine(data, factor=2):
    """A copy of the scene dict with every member's element count multiplied by `factor`."""
    data = copy.deepcopy(data)
    for body in data['bodies'].values():
        for m in body.get('members', []):
            m['elements'] = factor * m.get('elements', 1)
    return data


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


if __name__ == '__main__':
    args = sys.argv[1:] or [MODELS / 'tyrolean_weir.toml', MODELS / 'tyrolean_weir_coarse.toml']
    sys.exit(main(args))
