"""Numerical stability map of the 3D slider-crank: step size × ρ∞ × Baumgarte parameters.

Each point of the grid runs the slider-crank over its spin-up to 2 rev/s (0.5 s) with the generalized-α stepper and the direct-differentiation
tangents of one design direction (a fixed random combination of the 3 design
variables), recording the global positions of the crank pin, the rod midpoint and the
slider, their tangents and the position-level constraint drift max |Φ| (joint
equations and Euler-parameter normalisations).  Per point:

  * status: 'ok', or the SolverError (time, step, cause) the solver raised, or
    'SILENT' if the run returned non-finite or unbounded values without an error
    (positions beyond 10× the reference's, tangents beyond 100× the reference's);
  * errors of the positions and of their tangents against a fine reference
    (h_ref, ρ∞ = 0.8, α_B = β_B = 10 1/s), relative to the reference's maximum;
  * the maximum constraint drift.

Recommended defaults: the largest h at which the point and all smaller h are ok with
a relative position error < 1e-3, and the ρ∞ and α_B = β_B reaching it (the tangent
errors are reported but not used: on this scene they are of order 1 at every h of
the grid, see docs/benchmarks.md).

    python benchmarks/stability_map.py [--quick]

Writes benchmarks/results/stability_map.{csv,png}.
"""
import math
import time

import numpy as np

import _common as C
from flexmbs.compiled import kernels
from flexmbs.integrator import DesignTangents, GeneralizedAlpha, SolverError
from flexmbs.sensitivity import DesignPartials

FULL = dict(steps=(1e-3, 2e-3, 5e-3, 1e-2, 2e-2), rhos=(0.0, 0.3, 0.6, 0.8, 0.9, 1.0),
            baumgarte=(0.0, 1.0, 10.0, 100.0, 1000.0), end_time=0.5, h_ref=2.5e-4)
QUICK = dict(steps=(2e-3, 1e-2, 2e-2), rhos=(0.0, 0.8, 1.0), baumgarte=(0.0, 10.0, 1000.0), end_time=0.3,
             h_ref=5e-4)
TOL = 1e-3
BOUND_POS, BOUND_TAN = 10.0, 100.0


def run(partials, seeds, rho, baumgarte, h, end_time):
    """One run: times, positions (n_t, P, 3), tangents (n_t, k, P, 3), max drift; raises SolverError."""
    scene = C.scene('slider_crank', rho_inf=rho, baumgarte_alpha=baumgarte, baumgarte_beta=baumgarte)
    built = scene.build()
    sysm, s = built.system, built.solver
    st = GeneralizedAlpha(sysm, built.q0, built.qd0, h, rho_inf=rho, tol=s['newton_tol'], max_iter=s['max_iterations'],
                          tangents=DesignTangents(partials.seeded(built, seeds), built.inputs))
    cols = C.position_columns([c for o in built.outputs for c in o.columns])
    times, pos, tans, drift = [], [], [], 0.0

    def record():
        times.append(st.t)
        pos.append(np.concatenate([o.values(st, built) for o in built.outputs])[cols])
        tans.append(np.concatenate([o.tangents(st, built) for o in built.outputs], axis=1)[:, cols])
        jets = sysm.jets(st.q, st.qd, st.qdd)
        phi = kernels.joint_phi(jets.y, jets.yd, jets.ydd, sysm.constraints.at(st.t))[0]
        p = st.q[sysm.constraints.p_idx]
        return max(np.max(np.abs(phi)), np.max(np.abs(np.sum(p * p, axis=1) - 1.0)))

    with np.errstate(all='ignore'):
        st.initialize()
        drift = record()
        for _ in range(max(1, math.ceil(end_time / h - 1e-9))):
            st.step()
            drift = max(drift, record())
    return np.array(times), np.array(pos), np.array(tans), float(drift)


def evaluate(point, ref):
    """Status and relative errors of a completed run against the reference."""
    times, pos, tans, drift = point
    rt, rpos, rtans, _ = ref
    scale_pos, scale_tan = np.max(np.abs(rpos)), np.max(np.abs(rtans))
    finite = np.all(np.isfinite(pos)) and np.all(np.isfinite(tans)) and math.isfinite(drift)
    bounded_pos = finite and np.max(np.abs(pos)) <= BOUND_POS * scale_pos
    bounded_tan = finite and np.max(np.abs(tans)) <= BOUND_TAN * scale_tan
    err = C.position_error(times, pos, rt, rpos) / scale_pos if finite else math.inf
    err_tan = C.position_error(times, tans, rt, rtans) / scale_tan if finite else math.inf
    status = 'ok' if bounded_pos and bounded_tan else 'SILENT'
    return dict(status=status, bounded=bool(bounded_pos), tangents_bounded=bool(bounded_tan), error=err,
                tangent_error=err_tan, drift=drift)


def sweep(cfg):
    base = C.scene('slider_crank')
    partials = DesignPartials(base, base.start)
    seeds = np.random.default_rng(1).standard_normal((1, len(base.design)))
    t0 = time.perf_counter()
    ref = run(partials, seeds, 0.8, 10.0, cfg['h_ref'], cfg['end_time'])
    print(f"reference: h = {cfg['h_ref']:g} s, ρ∞ = 0.8, α_B = β_B = 10: {time.perf_counter() - t0:.1f} s, "
          f"drift {ref[3]:.1e}", flush=True)
    points = []
    for b in cfg['baumgarte']:
        for rho in cfg['rhos']:
            for h in cfg['steps']:
                t0 = time.perf_counter()
                try:
                    res = evaluate(run(partials, seeds, rho, b, h, cfg['end_time']), ref)
                except SolverError as exc:
                    res = dict(status='error', message=str(exc), bounded=None, tangents_bounded=None,
                               error=math.nan, tangent_error=math.nan, drift=math.nan)
                res.update(baumgarte=b, rho=rho, h=h, wall=time.perf_counter() - t0)
                points.append(res)
                print(f"  α_B=β_B={b:g} ρ∞={rho} h={h:g}: {res['status']}  err {res['error']:.1e}  "
                      f"tangent err {res['tangent_error']:.1e}  drift {res['drift']:.1e}  "
                      f"({res['wall']:.1f} s) {res.get('message', '')}", flush=True)
    return points


def accurate(p):
    return p['status'] == 'ok' and p['error'] < TOL


def largest_robust_h(points, b, rho, steps):
    """Largest h such that this and every smaller h of (b, ρ∞) is accurate (None if none)."""
    best = None
    for h in sorted(steps):
        if not accurate(next(p for p in points if (p['baumgarte'], p['rho'], p['h']) == (b, rho, h))):
            break
        best = h
    return best


def plot(points, cfg, path):
    import matplotlib
    matplotlib.use('Agg')
    import matplotlib.pyplot as plt
    fields = (('error', 'position error (rel.)'), ('tangent_error', 'tangent error (rel.)'),
              ('drift', 'max |Φ| drift'))
    nb = len(cfg['baumgarte'])
    fig, axes = plt.subplots(len(fields), nb, figsize=(3.2 * nb, 8.5), squeeze=False)
    for col, b in enumerate(cfg['baumgarte']):
        for row, (key, title) in enumerate(fields):
            ax = axes[row][col]
            grid = np.full((len(cfg['rhos']), len(cfg['steps'])), np.nan)
            for p in points:
                if p['baumgarte'] == b and p['status'] == 'ok':
                    grid[cfg['rhos'].index(p['rho']), cfg['steps'].index(p['h'])] = np.log10(max(p[key], 1e-16))
            im = ax.imshow(grid, origin='lower', aspect='auto', cmap='viridis', vmin=-10, vmax=0)
            for p in points:
                if p['baumgarte'] == b and p['status'] != 'ok':
                    ax.text(cfg['steps'].index(p['h']), cfg['rhos'].index(p['rho']),
                            'E' if p['status'] == 'error' else '!', ha='center', va='center', color='red')
            ax.set_xticks(range(len(cfg['steps'])), [f'{h:g}' for h in cfg['steps']], fontsize=7, rotation=45)
            ax.set_yticks(range(len(cfg['rhos'])), [str(r) for r in cfg['rhos']], fontsize=7)
            ax.set_title(f'{title}\nα_B = β_B = {b:g}', fontsize=8)
            if col == 0:
                ax.set_ylabel('ρ∞')
            if row == len(fields) - 1:
                ax.set_xlabel('h [s]')
            fig.colorbar(im, ax=ax, label='log10')
    fig.suptitle('slider-crank stability map (E: SolverError, !: silent garbage)', fontsize=10)
    fig.tight_layout()
    fig.savefig(path, dpi=110)


def report(points, cfg):
    keys = ['baumgarte', 'rho', 'h', 'status', 'bounded', 'tangents_bounded', 'error', 'tangent_error', 'drift',
            'wall']
    rows = [[f'{p[k]:.2e}' if isinstance(p[k], float) and k not in ('rho', 'baumgarte') else p[k] for k in keys]
            + [p.get('message', '')] for p in points]
    C.table(keys + ['message'], rows, C.RESULTS / 'stability_map.csv')
    silent = [p for p in points if p['status'] == 'SILENT']
    print(f"\nsolver errors: {sum(p['status'] == 'error' for p in points)} of {len(points)} points; "
          f"silent garbage (bug): {len(silent)}")
    for p in silent:
        print(f"  SILENT: α_B = β_B = {p['baumgarte']:g}, ρ∞ = {p['rho']}, h = {p['h']:g}: bounded {p['bounded']}, "
              f"tangents bounded {p['tangents_bounded']}, error {p['error']:.2e}")
    print(f"\nlargest h with this and all smaller h ok and a relative position error < {TOL:g}:")
    robust = {(b, rho): largest_robust_h(points, b, rho, cfg['steps']) for b in cfg['baumgarte']
              for rho in cfg['rhos']}
    C.table(['α_B = β_B [1/s]'] + [f'ρ∞ = {r}' for r in cfg['rhos']],
            [[f'{b:g}'] + [robust[(b, r)] or '-' for r in cfg['rhos']] for b in cfg['baumgarte']])
    h_best = max((h for h in robust.values() if h), default=None)
    if h_best is None:
        print('\nno setting is accurate at any step size of the grid')
        return
    at_best = [p for p in points if p['h'] == h_best and robust[(p['baumgarte'], p['rho'])] == h_best]
    best = min(at_best, key=lambda p: p['error'])
    print(f"\nrecommended defaults: h = {h_best:g} s, ρ∞ = {best['rho']}, α_B = β_B = {best['baumgarte']:g} 1/s "
          f"(position error {best['error']:.1e}, tangent error {best['tangent_error']:.1e}, drift {best['drift']:.1e});"
          f" settings reaching the same h: {sorted((p['rho'], p['baumgarte']) for p in at_best)}")


def main():
    cfg = C.configuration(__doc__, FULL, QUICK, 'coarse grid, short runs')
    print(f"slider-crank, {cfg['end_time']} s; h {cfg['steps']}, ρ∞ {cfg['rhos']}, α_B = β_B {cfg['baumgarte']}",
          flush=True)
    t0 = time.perf_counter()
    points = sweep(cfg)
    print(f"\nsweep: {time.perf_counter() - t0:.0f} s\n")
    report(points, cfg)
    plot(points, cfg, C.RESULTS / 'stability_map.png')
    print(f"plot: {C.RESULTS / 'stability_map.png'}")


if __name__ == '__main__':
    main()
