"""Craig–Bampton reduction of the flexible bodies: verification tables.

    python3 benchmarks/reduction_convergence.py [--quick]

writes benchmarks/results/reduction_convergence.{txt,json}.  Tables:

1. frequencies: the lowest eigenfrequencies of each reduced body (clamped at its reference
   node, interfaces free: eig(ΦᵀKΦ, ΦᵀMΦ)) against the full FE body (eig(K, M));
2. pendulum: max tip-position error over the run against the nodal body, per mode count;
3. weir (stand-alone cycle of benchmarks/weir_mesh_convergence.py, the shipped mesh and the
   mesh with every member split in 4): per-element KS error against the nodal body, per mode
   count (the same count on both bodies);
4. speed: CPU seconds per simulated second, reduced against nodal on the same engine, the
   median of `repeats` runs each, the ratio from the medians of this one run;
5. design partials: the central-difference partial of the reduced stiffness with the tracked
   basis and with the eigensolver's modes as returned (a cluster of equal frequencies).

A mode count that cuts a cluster of equal frequencies is refused by the scene; the tables
then use the next count the scene accepts (shown as the count used per body).
"""
import copy
import json
import time

import numpy as np
import scipy.linalg as sla

from _common import RESULTS, configuration, position_columns, position_error, table
from flexmbs.invariants import compute_invariants
from flexmbs.reduction import craig_bampton, reduce_invariants
from flexmbs.scene import load_scene
from flexmbs.scene_schema import SceneError
from flexmbs.sensitivity import simulate_with_sensitivities
from weir_mesh_convergence import MODELS, STRESS_LIMIT, load_data, refine, standalone

FULL = dict(pendulum_modes=[0, 2, 4, 8, 16, 42], weir_modes=[0, 5, 10, 20], weir_refine=[1, 4],
            pendulum_end=1.0, repeats=3, frequency_modes=[0, 4, 10, 20])
QUICK = dict(pendulum_modes=[0, 4, 42], weir_modes=[0, 10, 20], weir_refine=[1], pendulum_end=0.2, repeats=1,
             frequency_modes=[0, 10])
RELEVANT = 0.2          # KS errors relative to the element's KS for elements at ≥ 20 % of the limit


def reduced(data, modes):
    """A copy of the scene dict with every flexible body reduced to `modes` fixed-interface modes
    (or the next count the scene accepts for a body); (data, counts used per body)."""
    data = copy.deepcopy(data)
    used = {}
    for name, b in data['bodies'].items():
        if b['type'] != 'flexible':
            continue
        for m in range(modes, modes + 8):
            b['reduction'] = {'method': 'craig_bampton', 'modes': m}
            try:
                load_scene(data)
                break
            except SceneError as exc:
                if 'cuts between' not in str(exc) or f'bodies.{name}.' not in str(exc):
                    raise
        used[name] = m
    return data, used


def timed_run(data, repeats, **kw):
    """The run's result and the median CPU time [s] of `repeats` runs."""
    scene = load_scene(data)
    cpu = []
    for _ in range(repeats):
        c0 = time.process_time()
        res = simulate_with_sensitivities(scene, seeds=np.zeros((0, len(scene.design))), stress_limit=STRESS_LIMIT,
                                          **kw)
        cpu.append(time.process_time() - c0)
    return res, float(np.median(cpu))


def frequencies(data, modes_list, n=6):
    """Rows (scene, body, modes used, f_1..f_n reduced, max rel. error) per flexible body."""
    rows = []
    nodal_scene = load_scene(data)
    for body, spec in nodal_scene.bodies.items():
        if not spec.flexible:
            continue
        inv = nodal_scene.body_invariants(body)
        full = np.sqrt(sla.eigvalsh(inv.K.toarray(), inv.Mff.toarray())[:n]) / (2 * np.pi)
        rows.append((data['scene']['name'], body, 'full FE', *[f'{f:.2f}' for f in full], '-'))
        for m in modes_list:
            d, used = reduced(data, m)
            r = load_scene(d).body_invariants(body)
            f = np.sqrt(sla.eigvalsh(r.K.toarray(), r.Mff.toarray())[:n]) / (2 * np.pi)
            rows.append((data['scene']['name'], body, f'{used[body]} (+{r.nf - used[body]} interface)',
                         *[f'{x:.2f}' for x in f], f'{np.max(f / full - 1):.2e}'))
    return rows


def pendulum(cfg):
    data = load_data(MODELS / 'flexible_pendulum.toml')
    data['outputs'] = [dict(type='node_position', name='tip', body='beam', node=1)]
    kw = dict(end_time=cfg['pendulum_end'])
    ref, cpu_ref = timed_run(data, cfg['repeats'], **kw)
    cols = position_columns(ref.columns)
    rows, js = [('nodal', '-', f'{cpu_ref / cfg["pendulum_end"]:.2f}', '1.00')], []
    for m in cfg['pendulum_modes']:
        d, used = reduced(data, m)
        res, cpu = timed_run(d, cfg['repeats'], **kw)
        err = position_error(res.times, res.data[:, cols], ref.times, ref.data[:, cols])
        rows.append((used['beam'], f'{err:.2e}', f'{cpu / cfg["pendulum_end"]:.2f}', f'{cpu_ref / cpu:.2f}'))
        js.append(dict(modes=used['beam'], tip_error_m=err, cpu_per_s=cpu / cfg['pendulum_end']))
    return data, rows, dict(nodal_cpu_per_s=cpu_ref / cfg['pendulum_end'], reduced=js)


def weir(cfg, factor):
    data = refine(standalone(load_data(MODELS / 'tyrolean_weir.toml')), factor)
    data['scene']['name'] = f"tyrolean_weir x{factor}"
    ref, cpu_ref = timed_run(data, cfg['repeats'])
    end = load_scene(data).solver['end_time']
    bodies = list(ref.ks)
    ks_ref = {b: ref.ks[b][0] * STRESS_LIMIT for b in bodies}
    N = load_scene(data).build().system.N
    rows = [(data['scene']['name'], 'nodal', N, *[f'{ks_ref[b].max() / 1e6:.2f}' for b in bodies], '-', '-',
             f'{cpu_ref / end:.2f}', '1.00')]
    js = []
    for m in cfg['weir_modes']:
        d, used = reduced(data, m)
        res, cpu = timed_run(d, cfg['repeats'])
        ks = {b: res.ks[b][0] * STRESS_LIMIT for b in bodies}
        rel = max(np.max(np.abs(ks[b] - ks_ref[b])[ks_ref[b] >= RELEVANT * STRESS_LIMIT]
                         / ks_ref[b][ks_ref[b] >= RELEVANT * STRESS_LIMIT]) for b in bodies)
        lim = max(np.max(np.abs(ks[b] - ks_ref[b])) / STRESS_LIMIT for b in bodies)
        n_red = load_scene(d).build().system.N
        rows.append((data['scene']['name'], '/'.join(str(used[b]) for b in bodies), n_red,
                     *[f'{ks[b].max() / 1e6:.2f}' for b in bodies], f'{100 * rel:.3f} %', f'{100 * lim:.3f} %',
                     f'{cpu / end:.2f}', f'{cpu_ref / cpu:.2f}'))
        js.append(dict(modes=used, N=n_red, ks_max_rel_error=rel, ks_error_rel_limit=lim, cpu_per_s=cpu / end,
                       speedup=cpu_ref / cpu))
    return data, bodies, rows, dict(nodal_N=N, nodal_cpu_per_s=cpu_ref / end, reduced=js)


def partial_step_error(fields=('Mff', 'Sbar', 'S_sigma', 'K')):
    """d·∂I_red/∂d of the slider-crank rod (8 modes: its fourfold frequency cluster kept whole) by
    central differences with the tracked basis and with the modes as the eigensolver returns
    them: per invariant the change between the steps δ = 1e-5 d and δ/2, relative to max |I_red|
    (a smooth partial changes by O(δ²); a basis that jumps under the step by O(1))."""
    data = load_data(MODELS / 'slider_crank.toml')
    data['bodies']['rod']['reduction'] = {'method': 'craig_bampton', 'modes': 8}
    scene = load_scene(data)
    d0 = scene.start
    base = scene.body_invariants('rod')

    def untracked(d):
        nodal = compute_invariants(scene.mesh('rod', d), scene.bodies['rod'].reference_node)
        boundary = scene.reduction_basis('rod', d).boundary
        return reduce_invariants(nodal, craig_bampton(nodal.K, nodal.Mff, boundary, 8).Phi)

    rows = []
    for label, invariants in (('tracked (Procrustes)', lambda d: scene.body_invariants('rod', d)),
                              ('eigensolver modes as returned', untracked)):
        partials = []
        for rel in (1e-5, 5e-6):
            up, dn = d0.copy(), d0.copy()
            up[0] += rel * d0[0]
            dn[0] -= rel * d0[0]
            partials.append(invariants(up).combine(invariants(dn), 0.5 / rel, -0.5 / rel))
        change = [_dense_max(getattr(partials[0], f) - getattr(partials[1], f)) / _dense_max(getattr(base, f))
                  for f in fields]
        rows.append((label, *[f'{c:.2e}' for c in change]))
    return ['basis', *fields], rows


def _dense_max(a):
    return float(np.max(np.abs(a.toarray() if hasattr(a, 'toarray') else a)))


def main():
    cfg = configuration(__doc__, FULL, QUICK, 'fewer mode counts, one repeat, the shipped weir mesh only')
    out, text = {}, []

    def section(title, headers, rows):
        print(f'\n{title}')
        text.append(f'{title}\n' + table(headers, rows))

    pend_data, rows, out['pendulum'] = pendulum(cfg)
    section(f"Pendulum (8 elements, h = 1 ms, {cfg['pendulum_end']} s): tip error against the nodal body "
            f"and CPU s per simulated s (median of {cfg['repeats']})",
            ['modes', 'max |tip - nodal| [m]', 'CPU s/s', 'speed-up'], rows)
    freq_rows = frequencies(pend_data, cfg['frequency_modes'])
    for factor in cfg['weir_refine']:
        data, bodies, rows, out[f'weir_x{factor}'] = weir(cfg, factor)
        section(f"Weir stand-alone cycle, every member in {factor} element(s): per-element KS against the nodal body "
                f"(error: max over elements with KS >= {RELEVANT:.0%} of the limit, and max over all elements "
                f"relative to the 100 MPa limit), CPU s per simulated s (median of {cfg['repeats']})",
                ['scene', 'modes', 'N', *[f'max KS {b} [MPa]' for b in bodies], 'KS error', 'KS error/limit',
                 'CPU s/s', 'speed-up'], rows)
        freq_rows += frequencies(data, cfg['frequency_modes'])
    section('Lowest eigenfrequencies [Hz] of the reduced bodies (clamped at the reference node) against the full FE',
            ['scene', 'body', 'modes', 'f1', 'f2', 'f3', 'f4', 'f5', 'f6', 'max rel. error'], freq_rows)
    out['frequencies'] = freq_rows
    headers, rows = partial_step_error()
    section('Central-difference partials d*dI_red/d(rod_d) of the slider-crank rod (8 modes, a fourfold cluster '
            'kept whole): change between the steps 1e-5 d and 5e-6 d relative to max |I_red|', headers, rows)
    out['partial_step_error'] = rows
    RESULTS.mkdir(parents=True, exist_ok=True)
    (RESULTS / 'reduction_convergence.txt').write_text('\n\n'.join(text) + '\n')
    (RESULTS / 'reduction_convergence.json').write_text(json.dumps(out, indent=1, default=str))


if __name__ == '__main__':
    main()
