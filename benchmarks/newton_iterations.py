"""Why a step takes the Newton iterations it takes: where the corrections are and how they fall.

Per scene (the stand-alone Tyrolean weir with the servo drive of weir_mesh_convergence.py, and
any other models/ scene as it is), a plain run at the scene's step size and tolerance, with every
Newton iterate z_k = [q̈, λ] logged from the calls of `System.residual` / `System.evaluate` (the
latter: a fresh Jacobian; the run takes the Python iterations, which take the steps of the compiled
ones, tests/test_newton.py).  Corrections Δz_k = z_{k+1} − z_k (the last one to the step's result)
are scaled like the stepper's convergence test (`kernels.scaled_correction`).  Reported:

1. iterations and Jacobians per step, also per phase of the weir's cleaning cycle;
2. the predictor error z_{n+1} − z⁰ per group of unknowns (each body's frame and elastic q̈,
   each joint's λ, the Euler-parameter normalisations' λ), scaled by the same norms, for
   the stepper's predictor and, evaluated on the logged solutions, for other linear ones;
3. the median scaled correction at iteration k, and the iterations per step spent above
   1e-2 … 1e-10;
4. the groups where the first and the second correction are largest;
5. the contraction ρ(I − S_old⁻¹ S) of a kept iteration matrix S_old built k steps earlier,
   against S at the current solution, also with only one of J_z, J_q, J_q̇ or λ taken from
   then (which change of the matrix limits modified Newton);
6. a tolerance sweep: iterations per step and the error of q, elastic q and joint λ against
   a solve with newton_tol = 1e-14.

    python benchmarks/newton_iterations.py [--scene tyrolean_weir slider_crank] [--end-time 3.2 0.2]

Writes benchmarks/results/newton_iterations.txt.
"""
import argparse
import sys
import tomllib
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parent.parent
sys.path[:0] = [str(ROOT / 'fmu_src'), str(ROOT / 'benchmarks')]

from _common import engine_state  # noqa: E402  (needs the path above)
from flexmbs.compiled import kernels  # noqa: E402
from flexmbs.scene import load_scene  # noqa: E402
from flexmbs.simulation import new_stepper, step_count  # noqa: E402
from weir_mesh_convergence import CYCLES, standalone  # noqa: E402

TOLERANCES = (1e-8, 1e-9, 1e-10, 1e-11, 1e-12)
LEVELS = (1e-2, 1e-4, 1e-6, 1e-8, 1e-10)


def scene_of(name):
    with (ROOT / 'models' / f'{name}.toml').open('rb') as fh:
        data = tomllib.load(fh)
    return load_scene(standalone(data) if data['scene']['name'] in CYCLES else data)


def groups_of(system):
    """(label, indices into z) of every body's frame and elastic q̈, every joint's λ, the normalisations."""
    groups = []
    for b in system.bodies:
        groups.append((f'q̈ {b.name} frame', b.idx[:7]))
        if b.nf:
            groups.append((f'q̈ {b.name} elastic', b.f_idx))
    i = system.n
    for j in system.joints:
        groups.append((f'λ {j.name} ({j.kind})', np.arange(i, i + len(j.equations))))
        i += len(j.equations)
    groups.append(('λ normalisations', np.arange(i, system.N)))
    return groups


def group_errors(e, z, n, groups):
    """Per group: max|e| over the group / (1 + max|z|) over q̈ or λ (the stepper's scaling)."""
    scale = 1.0 + np.max(np.abs(z[:n])), 1.0 + np.max(np.abs(z[n:]), initial=0.0)
    return {g: np.max(np.abs(e[idx])) / scale[int(idx[0] >= n)] for g, idx in groups}


def logged_run(built, end_time, tol=None):
    """A plain run; per step the iterates (z, fresh) and the result z; the stepper at the end."""
    if tol is not None:
        built.solver['newton_tol'] = tol
    system = built.system
    st = new_stepper(built, built.solver['step_size']).initialize()
    calls = []
    residual, evaluate = system.residual, system.evaluate
    system.residual_tables = lambda t: None                 # every iteration through `residual` / `evaluate`
    system.residual = lambda t, q, qd, z: calls.append((z.copy(), False)) or residual(t, q, qd, z)
    system.evaluate = lambda t, q, qd, z: calls.append((z.copy(), True)) or evaluate(t, q, qd, z)
    steps = []
    try:
        for _ in range(step_count(built.solver['end_time'] if end_time is None else end_time, st.h)):
            calls.clear()
            st.step()
            steps.append(dict(t=st.t, iterates=list(calls), z=np.concatenate([st.qdd, st.lam]), q=st.q.copy(),
                              qd=st.qd.copy()))
    finally:
        del system.residual, system.evaluate, system.residual_tables
    return st, steps


def linear_predictor(roots):
    """Weights c of z⁰ = Σ_i c_i z_{n−k+1+i} exact for the sequences r^n, r in roots."""
    return -np.poly(roots)[1:][::-1]


def counts_section(name, st, steps):
    lines = [f'1. {name}: {len(steps)} steps of {st.h:g} s, newton_tol {st.tol:g}: '
             f'{np.mean([len(s["iterates"]) for s in steps]):.2f} iterations, '
             f'{np.mean([sum(f for _, f in s["iterates"]) for s in steps]):.2f} Jacobians per step']
    if name in CYCLES:
        edges = (0.0, *CYCLES[name], np.inf)
        labels = ('rest', 'extend', 'hold', 'retract', 'settle')
        for lo, hi, label in zip(edges[:-1], edges[1:], labels):
            sel = [s for s in steps if lo < s['t'] <= hi]
            if sel:
                lines.append(f'   {label:8s} t in ({lo:g}, {hi:g}] s: {len(sel):3d} steps, '
                             f'{np.mean([len(s["iterates"]) for s in sel]):.2f} iterations, '
                             f'{np.mean([sum(f for _, f in s["iterates"]) for s in sel]):.2f} Jacobians per step')
    return lines


def predictor_section(st, steps, groups):
    n, rho = st.sys.n, st.rho_inf
    Z = [s['z'] for s in steps]
    predictors = {'z⁰ = z_n': [1.0], 'z⁰ = (1−ρ∞) z_n + ρ∞ z_{n−1} (the stepper)': [1.0, -rho],
                  'z⁰ = 2 z_n − z_{n−1}': [1.0, 1.0], 'exact for 1, n, (−ρ∞)^n': [1.0, 1.0, -rho],
                  'exact for 1, (−ρ∞)^n, n(−ρ∞)^n': [1.0, -rho, -rho]}
    lines = ['', '2. predictor error z_{n+1} − z⁰, scaled, median over steps 5.. (the stepper\'s own z⁰ '
                 'from its first iterate; the others on the logged solutions)', '']
    rows = {}
    for label, roots in predictors.items():
        c = linear_predictor(roots)
        own = label.endswith('(the stepper)')
        z0 = [steps[m]['iterates'][0][0] if own else sum(ci * Z[m - len(c) + i] for i, ci in enumerate(c))
              for m in range(4, len(Z))]
        rows[label] = [group_errors(Z[m] - p, Z[m], n, groups) for m, p in zip(range(4, len(Z)), z0)]
        total = [kernels.scaled_correction(Z[m] - p, Z[m], n) for m, p in zip(range(4, len(Z)), z0)]
        lines.append(f'   {label:46s} all {np.median(total):9.2e}')
    stepper = rows['z⁰ = (1−ρ∞) z_n + ρ∞ z_{n−1} (the stepper)']
    lines += ['', f'   per group, the stepper\'s predictor: {"median":>9s} {"90 %":>9s}']
    for g, _ in groups:
        v = [e[g] for e in stepper]
        lines.append(f'   {g:40s} {np.median(v):9.2e} {np.quantile(v, 0.9):9.2e}')
    return lines


def corrections(step, n):
    """Scaled corrections of one step and the corrections themselves."""
    zs = [z for z, _ in step['iterates']] + [step['z']]
    dz = [b - a for a, b in zip(zs[:-1], zs[1:])]
    return [kernels.scaled_correction(d, z, n) for d, z in zip(dz, zs[1:])], dz


def fall_section(st, steps, groups):
    n = st.sys.n
    hist = [corrections(s, n) for s in steps]
    kmax = max(len(e) for e, _ in hist)
    lines = ['', '3. median scaled correction at iteration k (over the steps that reach k)', '']
    for k in range(kmax):
        v = [e[k] for e, _ in hist if len(e) > k]
        lines.append(f'   k = {k + 1:2d}: {np.median(v):9.2e}  ({len(v)} steps)')
    lines += ['', '   iterations per step with a scaled correction above ' +
              ', '.join(f'{lv:g}: {np.mean([sum(x > lv for x in e) for e, _ in hist]):.2f}' for lv in LEVELS)]
    lines += ['', '4. per group, median over steps 5.. of the scaled first and second correction', '',
              f'   {"group":40s} {"first":>9s} {"second":>9s}']
    first = [group_errors(d[0], s['z'], n, groups) for s, (_, d) in zip(steps[4:], hist[4:])]
    second = [group_errors(d[1], s['z'], n, groups) for s, (_, d) in zip(steps[4:], hist[4:]) if len(d) > 1]
    for g, _ in groups:
        lines.append(f'   {g:40s} {np.median([e[g] for e in first]):9.2e} {np.median([e[g] for e in second]):9.2e}')
    return lines


def blocks(system, t, q, qd, z):
    """J_z, J_q, J_q̇ (dense) at a point."""
    system.evaluate(t, q, qd, z)
    Jz = system.iteration_matrix(0.0, 0.0, True).copy()
    return Jz, system.iteration_matrix(1.0, 0.0, True) - Jz, system.iteration_matrix(0.0, 1.0, True) - Jz


def contraction(S_old, S, groups):
    """Spectral radius of I − S_old⁻¹ S and the group where its eigenvector is largest."""
    w, V = np.linalg.eig(np.eye(len(S)) - np.linalg.solve(S_old, S))
    i = int(np.argmax(np.abs(w)))
    v = np.abs(V[:, i])
    return abs(w[i]), max(groups, key=lambda g: np.max(v[g[1]]))[0]


def matrix_age_section(built, st, steps, groups, ages=(1, 3, 10)):
    system, n = built.system, built.system.n
    bp, gp = st.beta_p, st.gamma_p
    lines = ['', '5. contraction ρ(I − S_old⁻¹ S) of a matrix kept from k steps before, at the solution of '
                 'the step shown', '']
    point = lambda s: (s['t'], s['q'], s['qd'], s['z'])
    for m in (len(steps) // 4, len(steps) // 2):
        if m < max(ages):
            continue
        now = steps[m]
        ref = blocks(system, *point(now))
        S = ref[0] + bp * ref[1] + gp * ref[2]
        lines.append(f'   at t = {now["t"]:.2f} s:')
        for k in ages:
            old = steps[m - k]
            then = blocks(system, *point(old))
            r_all, where = contraction(then[0] + bp * then[1] + gp * then[2], S, groups)
            parts = []
            for i, label in enumerate(('J_z', 'J_q', 'J_q̇')):
                mix = list(ref)
                mix[i] = then[i]
                parts.append(f'{label} {contraction(mix[0] + bp * mix[1] + gp * mix[2], S, groups)[0]:.1e}')
            z_mix = now['z'].copy()
            z_mix[n:] = old['z'][n:]
            lam = blocks(system, now['t'], now['q'], now['qd'], z_mix)
            parts.append(f'λ {contraction(lam[0] + bp * lam[1] + gp * lam[2], S, groups)[0]:.1e}')
            lines.append(f'     k = {k:2d}: {r_all:.1e} (eigenvector largest in {where}); only from then: '
                         + ', '.join(parts))
    return lines


def tolerance_section(scene, end_time):
    ref_st, ref = logged_run(scene.build(), end_time, tol=1e-14)
    n = ref_st.sys.n
    fidx = np.concatenate([b.f_idx for b in ref_st.sys.bodies] + [np.zeros(0, int)]).astype(int)
    joint_rows = slice(n, ref_st.sys.N - len(ref_st.sys.bodies))
    Q_ref = np.array([s['q'] for s in ref])
    L_ref = np.array([s['z'][joint_rows] for s in ref])
    rel = lambda a, b: np.max(np.abs(a - b)) / np.max(np.abs(b)) if b.size else 0.0
    lines = ['', f'6. newton_tol against a solve with newton_tol = 1e-14 '
                 f'({np.mean([len(s["iterates"]) for s in ref]):.2f} iterations per step); '
                 'max over the run, relative to the largest value', '',
             f'   {"newton_tol":>10s} {"iterations":>10s} {"Jacobians":>9s} {"q":>9s} {"elastic q":>9s} {"joint λ":>9s}']
    for tol in TOLERANCES:
        _, run = logged_run(scene.build(), end_time, tol=tol)
        Q = np.array([s['q'] for s in run])
        L = np.array([s['z'][joint_rows] for s in run])
        lines.append(f'   {tol:10.0e} {np.mean([len(s["iterates"]) for s in run]):10.2f} '
                     f'{np.mean([sum(f for _, f in s["iterates"]) for s in run]):9.2f} {rel(Q, Q_ref):9.2e} '
                     f'{rel(Q[:, fidx], Q_ref[:, fidx]):9.2e} {rel(L, L_ref):9.2e}')
    return lines


def measure(name, end_time):
    scene = scene_of(name)
    built = scene.build()
    st, steps = logged_run(built, end_time)
    groups = groups_of(built.system)
    lines = [f'{name}, {end_time if end_time is not None else built.solver["end_time"]} s, N = {built.system.N}', '']
    lines += counts_section(name, st, steps)
    lines += predictor_section(st, steps, groups)
    lines += fall_section(st, steps, groups)
    lines += matrix_age_section(built, st, steps, groups)
    lines += tolerance_section(scene, end_time)
    return lines + ['', '']


def main():
    ap = argparse.ArgumentParser(description=__doc__.split('\n')[0])
    ap.add_argument('--scene', nargs='+', default=['tyrolean_weir', 'slider_crank', 'flexible_pendulum'])
    ap.add_argument('--end-time', nargs='+', type=float, default=[3.2, 0.2, 0.2], help='one per scene [s]')
    a = ap.parse_args()
    if len(a.end_time) != len(a.scene):
        ap.error(f'--end-time needs one value per scene ({len(a.scene)}), got {len(a.end_time)}')
    lines = [engine_state(), '']
    for name, T in zip(a.scene, a.end_time):
        lines += measure(name, T)
        print('\n'.join(lines[-60:]), flush=True)
    out = ROOT / 'benchmarks' / 'results'
    out.mkdir(parents=True, exist_ok=True)
    (out / 'newton_iterations.txt').write_text('\n'.join(lines) + '\n')


if __name__ == '__main__':
    main()
