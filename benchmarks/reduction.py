"""Craig–Bampton reduced bodies: convergence, cost, mode tracking, geometric stiffening, sensitivities, and
the flexible pendulum against Exudyn (nodal and modal).

    python benchmarks/reduction.py convergence [--quick]
    python benchmarks/reduction.py cost [--modes 10 20] [--repeats 3] [--end-time T]
    python benchmarks/reduction.py mode-tracking SCENE HISTORY [--modes 4-25]
    python benchmarks/reduction.py spin-up [--quick]
    python benchmarks/reduction.py weir-sensitivity [--end-time 0.4]
    python benchmarks/reduction.py exudyn [--elements 8] [--steps ...] [--repeats 3] ...
    python benchmarks/reduction.py exudyn-reduced [--steps ...] [--repeats 3]

The exudyn commands need the benchmark-only package exudyn (pip install exudyn==1.13.6, not in the
project's dependencies).  Each subcommand prints its tables and writes them to benchmarks/results/
(`python benchmarks/reduction.py COMMAND --help` names the files).
"""
import copy
import cProfile
import io
import json
import pstats
import sys
import time
import warnings
from pathlib import Path

import numpy as np
import scipy.linalg as sla

import harness as H
from flexmbs.compiled import kernels
from flexmbs.fe.beam import centreline_shape, transformation
from flexmbs.fe.mesh import BeamMesh, Material
from flexmbs.fe.sections import make_section
from flexmbs.integrator import GeneralizedAlpha, alpha_parameters
from flexmbs.invariants import compute_invariants, reduction_matrix
from flexmbs.model import Model
from flexmbs.reduction import boundary_coordinates, craig_bampton, full_basis, reduce_invariants
from flexmbs.scene import load_scene
from flexmbs.scene_schema import SceneError
from flexmbs.sensitivity import simulate_with_sensitivities
from weir_mesh_convergence import MODELS, STRESS_LIMIT, load_data, refine, standalone

#: KS errors relative to the element's KS for elements at ≥ 20 % of the stress limit
RELEVANT = 0.2


# ----------------------------------------------------------------------------------- convergence
CONV_FULL = dict(pendulum_modes=[0, 2, 4, 8, 16, 42], weir_modes=[0, 5, 10, 20], weir_refine=[1, 4],
            pendulum_end=1.0, repeats=3, frequency_modes=[0, 4, 10, 20])
CONV_QUICK = dict(pendulum_modes=[0, 4, 42], weir_modes=[0, 10, 20], weir_refine=[1], pendulum_end=0.2, repeats=1,
             frequency_modes=[0, 10])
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


def cpu_median_run(data, repeats, **kw):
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
                         *[f'{x:.2f}' for x in f], *['-'] * (n - len(f)),        # a body with < n coordinates
                         f'{np.max(f / full[:len(f)] - 1):.2e}'))
    return rows


def convergence_pendulum(cfg):
    data = load_data(MODELS / 'flexible_pendulum.toml')
    data['outputs'] = [dict(type='node_position', name='tip', body='beam', node=1)]
    kw = dict(end_time=cfg['pendulum_end'])
    ref, cpu_ref = cpu_median_run(data, cfg['repeats'], **kw)
    cols = H.position_columns(ref.columns)
    rows, js = [('nodal', '-', f'{cpu_ref / cfg["pendulum_end"]:.2f}', '1.00')], []
    for m in cfg['pendulum_modes']:
        d, used = reduced(data, m)
        res, cpu = cpu_median_run(d, cfg['repeats'], **kw)
        err = H.position_error(res.times, res.data[:, cols], ref.times, ref.data[:, cols])
        rows.append((used['beam'], f'{err:.2e}', f'{cpu / cfg["pendulum_end"]:.2f}', f'{cpu_ref / cpu:.2f}'))
        js.append(dict(modes=used['beam'], tip_error_m=err, cpu_per_s=cpu / cfg['pendulum_end']))
    return data, rows, dict(nodal_cpu_per_s=cpu_ref / cfg['pendulum_end'], reduced=js)


def convergence_weir(cfg, factor):
    data = refine(standalone(load_data(MODELS / 'tyrolean_weir.toml')), factor)
    data['scene']['name'] = f"tyrolean_weir x{factor}"
    ref, cpu_ref = cpu_median_run(data, cfg['repeats'])
    end = load_scene(data).solver['end_time']
    bodies = list(ref.ks)
    ks_ref = {b: ref.ks[b][0] * STRESS_LIMIT for b in bodies}
    N = load_scene(data).build().system.N
    rows = [(data['scene']['name'], 'nodal', N, *[f'{ks_ref[b].max() / 1e6:.2f}' for b in bodies], '-', '-',
             f'{cpu_ref / end:.2f}', '1.00')]
    js = []
    for m in cfg['weir_modes']:
        d, used = reduced(data, m)
        res, cpu = cpu_median_run(d, cfg['repeats'])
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
    """d·∂I_red/∂d of the slider-crank rod (8 modes, or the next count that keeps its clusters of equal
    frequencies whole) by central differences with the tracked basis and with the modes as the
    eigensolver returns them: per invariant the change between the steps δ = 1e-5 d and δ/2, relative to
    max |I_red| (a smooth partial changes by O(δ²); a basis that jumps under the step by O(1)); and the
    mode count used."""
    data, used = reduced(load_data(MODELS / 'slider_crank.toml'), 8)
    modes = used['rod']
    scene = load_scene(data)
    d0 = scene.start
    base = scene.body_invariants('rod')

    def untracked(d):
        mesh = scene.mesh('rod', d)
        nodal = compute_invariants(mesh, scene.bodies['rod'].reference_node)
        keep = reduction_matrix(mesh.n_dof, mesh.node_dofs(scene.bodies['rod'].reference_node))[1]
        Phi = craig_bampton(nodal.K, nodal.Mff, scene.reduction_basis('rod', d).boundary, modes).Phi
        return reduce_invariants(nodal, Phi, full_basis(Phi, keep, mesh.n_dof)[mesh.element_dofs])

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
    return ['basis', *fields], rows, modes


def _dense_max(a):
    return float(np.max(np.abs(a.toarray() if hasattr(a, 'toarray') else a)))


# ------------------------------------------------------------------------------------------ cost
def per_call(scene, repeats):
    from flexmbs.integrator import GeneralizedAlpha
    from scipy.linalg.lapack import dgetrf
    """Size and the median CPU time of one residual, one evaluation with the Jacobian and one LU [us]."""
    built = scene.build()
    system = built.system
    stepper = GeneralizedAlpha(system, built.q0, built.qd0, scene.solver['step_size'],
                               rho_inf=scene.solver['rho_inf']).initialize()
    for _ in range(10):
        stepper.step()
    t, q, qd, z = stepper.t, stepper.q, stepper.qd, np.concatenate([stepper.qdd, stepper.lam])
    system.evaluate(t, q, qd, z)
    lu = lambda: dgetrf(system.iteration_matrix(stepper.beta_p, stepper.gamma_p, True), overwrite_a=True)  # noqa: E731
    bodyset = getattr(system, 'bodyset', None)            # the engine's packed body tables, where it has them
    return dict(N=system.N, nf=[b.nf for b in system.bodies if b.is_flexible],
                floats=bodyset.floats.size if hasattr(bodyset, 'floats') else '-',
                residual=1e6 * H.cpu_per_call(lambda: system.residual(t, q, qd, z), 200, repeats),
                evaluate=1e6 * H.cpu_per_call(lambda: system.evaluate(t, q, qd, z), 50, repeats),
                lu=1e6 * H.cpu_per_call(lu, 50, repeats))


def evaluation(scene, directions, timers, end_time=None):
    """One run of the whole cycle with `directions` design directions (0: plain): CPU and wall time [s] and
    the wall time of its parts."""
    record, sample = timers
    record.total = sample.total = 0.0
    seeds = np.eye(len(scene.design))[:directions]
    c0, w0 = time.process_time(), time.perf_counter()
    res = simulate_with_sensitivities(scene, seeds=seeds, stress_limit=STRESS_LIMIT, end_time=end_time)
    cpu, wall = time.process_time() - c0, time.perf_counter() - w0
    s = res.stats
    return dict(cpu=cpu, wall=wall, steps=s['steps'], newton=s['newton_iterations'] / s['steps'], partials=s['partials_time'],
                tangents=s['tangent_time'], record=record.total, sample=sample.total, ks=res.ks)




def cost_arguments(p):
    p.add_argument('--modes', type=int, nargs='+', default=[10, 20])
    p.add_argument('--repeats', type=int, default=3)
    p.add_argument('--end-time', type=float, help="simulated time [s] (default: the scene's, 3.2 s)")


def cost(a):
    """What a Craig–Bampton weir costs against the nodal one, side by side in one run, and how accurate it is.

    The stand-alone Tyrolean weir (servo drive of weir_mesh_convergence.py, one element per member), nodal
    and with both flexible bodies reduced to m fixed-interface modes.  Per model: 1. size (N, elastic
    coordinates per body, the numbers the compiled body kernels read) and the median CPU time of one
    residual, one evaluation with the Jacobian, one LU of the iteration matrix (LAPACK getrf) and of a
    whole plain step; 2. the evaluation with 8 directions: its CPU time, and where its wall time goes
    (invariant partials, tangents, recorded outputs, KS samples, the rest); 3. the per-element KS
    against the nodal model.  The models run in turns, `repeats` times each; times are medians.
    Writes benchmarks/results/reduction_cost.{txt,json}.
    """
    from flexmbs import responses, simulation
    timers = H.WallTimer(simulation.Recorder, 'record'), H.WallTimer(responses.StressResponses, 'sample')
    data = standalone(load_data(MODELS / 'tyrolean_weir.toml'))
    models = [('nodal', load_scene(data))]
    for m in a.modes:
        d, used = reduced(data, m)
        models.append(('/'.join(str(v) for v in used.values()) + ' modes', load_scene(d)))
    directions = len(models[0][1].design)
    report = H.Report('reduction_cost')
    report.line(f"stand-alone weir, {a.repeats} repeats in turns of: per-call costs, a plain run, a run with "
                f"{directions} directions, for {', '.join(label for label, _ in models)}")
    runs = {label: dict(calls=[], plain=[], directed=[]) for label, _ in models}
    for r in range(a.repeats):
        for label, scene in models:
            runs[label]['calls'].append(per_call(scene, 3))
            runs[label]['plain'].append(evaluation(scene, 0, timers, a.end_time))
            runs[label]['directed'].append(evaluation(scene, directions, timers, a.end_time))
            print(f"  repeat {r + 1}: {label} done", flush=True)

    def median(label, kind, key):
        return H.median(x[key] for x in runs[label][kind])

    ref = models[0][0]
    rows = []
    for label, _ in models:
        c = runs[label]['calls'][0]
        step = median(label, 'plain', 'cpu') / runs[label]['plain'][0]['steps'] * 1e6
        rows.append([label, c['N'], '/'.join(map(str, c['nf'])), c['floats'], f"{median(label, 'calls', 'residual'):.0f}",
                     f"{median(label, 'calls', 'evaluate'):.0f}", f"{median(label, 'calls', 'lu'):.0f}", f'{step:.0f}',
                     f"{runs[label]['plain'][0]['newton']:.2f}",
                     f"{median(ref, 'plain', 'cpu') / median(label, 'plain', 'cpu'):.2f}"])
    report.line(f"Stand-alone Tyrolean weir (servo drive), h = {1e3 * models[0][1].solver['step_size']:g} ms, "
                f"{a.end_time or models[0][1].solver['end_time']:g} s; CPU, medians of {a.repeats} repeats in turns on "
                "one machine; ratio = nodal / model")
    report.table(['model', 'N', 'nf per body', 'body floats', 'residual [us]', 'Jacobian [us]', 'LU [us]', 'step [us]',
                  'Newton/step', 'step ratio'], rows, title='1. Plain run: per call, and per step of the whole run')
    rows = []
    for label, _ in models:
        cpu, plain = median(label, 'directed', 'cpu'), median(label, 'plain', 'cpu')
        wall = median(label, 'directed', 'wall')
        parts = [median(label, 'directed', k) for k in ('partials', 'tangents', 'record', 'sample')]
        rows.append([label, f'{cpu:.2f}', f"{median(ref, 'directed', 'cpu') / cpu:.2f}", f'{plain:.2f}',
                     f'{cpu / plain:.2f}', f'{wall:.2f}', *(f'{x:.2f}' for x in parts), f'{wall - sum(parts):.2f}'])
    report.table(['model', 'CPU [s]', 'ratio', 'plain CPU [s]', '/plain', 'wall [s]', 'partials', 'tangents', 'outputs',
                  'KS samples', 'rest'], rows,
                 title=f"2. Evaluation with {directions} directions: CPU, ratio nodal / model, against the plain run; "
                       "and where the wall time goes [s] (partials: the invariant partials, once per run; tangents: "
                       "the tangent part of the steps; outputs: recorded outputs with tangents; KS samples with "
                       "tangents; rest: Newton, the loop and the build)")
    bodies = list(runs[ref]['directed'][0]['ks'])
    rows = []
    for label, _ in models[1:]:
        row = [label]
        for b in bodies:
            ks, nodal = runs[label]['directed'][0]['ks'][b][0], runs[ref]['directed'][0]['ks'][b][0]
            rel = np.abs(ks - nodal) / nodal
            worst = int(np.argmax(rel))
            row += [f'{100 * rel.max():.3f} %', f'{100 * np.max(rel[nodal >= RELEVANT], initial=0.0):.3f} %',
                    f'e{worst}, {nodal[worst] * STRESS_LIMIT / 1e6:.1f} MPa']
        rows.append(row)
    report.table(['model'] + [f'{b} {what}' for b in bodies for what in ('all', '>= 20 %', '(element, nodal KS)')], rows,
                 title="3. Per-element KS against the nodal model: max |KS - KS_nodal| / KS_nodal over all elements "
                       f"and over those at >= {RELEVANT:.0%} of the {STRESS_LIMIT / 1e6:.0f} MPa limit, the worst element")
    report.write()


def convergence(a):
    """Craig–Bampton reduction of the flexible bodies: verification tables.

    1. frequencies: the lowest eigenfrequencies of each reduced body (clamped at its reference node,
       interfaces free) against the full FE body; 2. pendulum: max tip-position error over the run against
       the nodal body, per mode count; 3. weir (stand-alone cycle of weir_mesh_convergence.py, the shipped
       mesh and every member split in 4): per-element KS error against the nodal body, per mode count;
    4. speed: CPU s per simulated s, reduced against nodal (median of `repeats` runs each); 5. design
       partials: the central-difference partial of the reduced stiffness with the tracked basis and with
       the eigensolver's modes as returned.  A mode count that cuts a cluster of equal frequencies is
       refused by the scene; the tables then use the next count the scene accepts.
    Writes benchmarks/results/reduction_convergence.{txt,json}.
    """
    cfg = CONV_QUICK if a.quick else CONV_FULL
    report = H.Report('reduction_convergence')
    pend_data, rows, report.data['pendulum'] = convergence_pendulum(cfg)
    report.table(['modes', 'max |tip - nodal| [m]', 'CPU s/s', 'speed-up'], rows, key='pendulum table',
                 title=f"Pendulum (8 elements, h = 1 ms, {cfg['pendulum_end']} s): tip error against the nodal body "
                       f"and CPU s per simulated s (median of {cfg['repeats']})")
    freq_rows = frequencies(pend_data, cfg['frequency_modes'])
    for factor in cfg['weir_refine']:
        data, bodies, rows, report.data[f'weir_x{factor}'] = convergence_weir(cfg, factor)
        report.table(['scene', 'modes', 'N', *[f'max KS {b} [MPa]' for b in bodies], 'KS error', 'KS error/limit',
                      'CPU s/s', 'speed-up'], rows, key=f'weir_x{factor} table',
                     title=f"Weir stand-alone cycle, every member in {factor} element(s): per-element KS against the "
                           f"nodal body (error: max over elements with KS >= {RELEVANT:.0%} of the limit, and max over "
                           f"all elements relative to the 100 MPa limit), CPU s per simulated s (median of "
                           f"{cfg['repeats']})")
        freq_rows += frequencies(data, cfg['frequency_modes'])
    report.table(['scene', 'body', 'modes', 'f1', 'f2', 'f3', 'f4', 'f5', 'f6', 'max rel. error'], freq_rows,
                 key='frequencies',
                 title='Lowest eigenfrequencies [Hz] of the reduced bodies (clamped at the reference node) against '
                       'the full FE')
    headers, rows, modes = partial_step_error()
    report.table(headers, rows, key='partial_step_error',
                 title=f'Central-difference partials d*dI_red/d(rod_d) of the slider-crank rod ({modes} modes, its '
                       'clusters kept whole): change between the steps 1e-5 d and 5e-6 d relative to max |I_red|')
    report.write()


# -------------------------------------------------------------------------------------------------- spin-up
SPIN_FULL = dict(modes=[4, 8, 16, 24, 54], end_time=20.0)
SPIN_QUICK = dict(modes=[4, 16], end_time=2.0)


def spin_up_tip(data, end_time):
    """(u_x, u_y of the tip in the beam frame over time, CPU s) of one run."""
    from flexmbs.simulation import simulate
    _, cpu, res = H.timed(lambda: simulate(load_scene(data).build(), end_time=end_time))
    names = [name for name, _ in res.columns]
    return (res.data[:, names.index('tip_deflection.ux')], res.data[:, names.index('tip_deflection.uy')]), cpu


def spin_up(a):
    """Geometric stiffening with the Craig–Bampton basis: the reduced spin-up beam against the nodal one.

    The shipped spin-up beam (models/spin_up_beam.toml: 10 elements, geometric stiffening on, Ω = 4 rad/s,
    T = 15 s, 20 s, h = 5 ms), its beam reduced to the interface nodes (hub and tip) plus N fixed-interface
    modes, against the nodal beam: max over the run of the in-plane tip deflection error relative to
    max |u_y,nodal|, and of the axial tip displacement error (the centrifugal stretch) relative to
    max |u_x,nodal|; CPU seconds of one run.  Writes benchmarks/results/reduction_spin_up.{txt,json}.
    """
    cfg = SPIN_QUICK if a.quick else SPIN_FULL
    report = H.Report('reduction_spin_up')
    data = H.scene_data('spin_up_beam')
    (ux0, uy0), cpu0 = spin_up_tip(data, cfg['end_time'])
    rows = [('nodal', 60, '-', '-', f'{np.abs(uy0).max():.4g}', f'{cpu0:.1f}')]
    for modes in cfg['modes']:
        print(*rows[-1], flush=True)
        rdata, used = reduced(data, modes)
        (ux, uy), cpu = spin_up_tip(rdata, cfg['end_time'])
        rows.append((used['beam'], 6 + used['beam'], f'{np.abs(uy - uy0).max() / np.abs(uy0).max():.2e}',
                     f'{np.abs(ux - ux0).max() / np.abs(ux0).max():.2e}', f'{np.abs(uy).max():.4g}', f'{cpu:.1f}'))
    report.table(['modes', 'elastic coordinates', 'tip u_y error / max', 'tip u_x error / max', 'max |u_y| [m]',
                  'CPU s'], rows, title=f"Spin-up beam, geometric stiffening, {cfg['end_time']:g} s: reduced "
                                        f"(interface hub + tip, N modes) against nodal")
    report.write()


# ------------------------------------------------------------------------------------ weir sensitivities
def weir_sensitivity_arguments(p):
    p.add_argument('--end-time', type=float, default=0.4, help='simulated time [s] (default 0.4)')


def weir_sensitivity(a):
    """DDM against central differences of the whole reduced simulation on the coarse weir.

    The stand-alone coarse weir (servo drive of weir_mesh_convergence.py), both bodies reduced to 10
    fixed-interface modes (or the next count the scene accepts), Newton tolerance 1e-14, run to END_TIME at
    a design 1 % of each range inside the bounds (the start lies on bounds; off the start the mode tracking
    is exercised too).  For every design variable: max |DDM − FD| / max |FD| of the node outputs, the KS of
    every body and the mass, δ = 1e-5 d, with the response groups of tests/test_reduction.py.
    Writes benchmarks/results/reduction_weir_sensitivity.{txt,json}.
    """
    sys.path.insert(0, str(H.ROOT / 'tests'))
    from test_reduction import ddm_against_central_differences
    data = standalone(load_data(MODELS / 'tyrolean_weir_coarse.toml'))
    data['solver']['newton_tol'] = 1e-14
    data, used = reduced(data, 10)
    scene = load_scene(data)
    lower, upper = (np.array([getattr(v, k) for v in scene.design]) for k in ('lower', 'upper'))
    x0 = np.clip(scene.start, lower + 0.01 * (upper - lower), upper - 0.01 * (upper - lower))
    report = H.Report('reduction_weir_sensitivity')
    report.line(f'coarse weir, reduced (modes {used}), {a.end_time} s: central differences need 2 runs per design '
                f'variable ({2 * len(scene.design)} runs) ...')
    errors = ddm_against_central_differences(scene, x0, end_time=a.end_time)
    rows = [(var, g, f'{scale:.4g}', f'{error:.2e}') for (var, g), (scale, error) in errors.items()]
    steps = round(a.end_time / scene.solver['step_size'])
    report.table(['design variable', 'response', 'max |FD|', 'max |DDM - FD| / max |FD|'], rows,
                 title=f"Coarse weir stand-alone, reduced (modes {used}), {a.end_time} s, {steps} steps: "
                       f"DDM against central differences of the whole run, delta = 1e-5 d")
    report.line(f'worst: {max(float(r[3]) for r in rows):.2e}')
    report.write()


# ------------------------------------------------------------------------------------------ mode tracking
def fixed_interface_problem(scene, body, design):
    """(K_ii, M_ii) of a reduced body at a design: the interior block after the reference condition."""
    from flexmbs.invariants import compute_invariants, reduction_matrix
    from flexmbs.reduction import boundary_coordinates
    spec = scene.bodies[body]
    mesh = scene.mesh(body, design)
    nodal = compute_invariants(mesh, spec.reference_node)
    keep = reduction_matrix(mesh.n_dof, mesh.node_dofs(spec.reference_node))[1]
    interior = np.setdiff1d(np.arange(nodal.nf), boundary_coordinates(keep, spec.interface_dofs))
    pick = np.ix_(interior, interior)
    return nodal.K.toarray()[pick], nodal.Mff.toarray()[pick]


def mode_tracking_arguments(p):
    p.add_argument('scene', help='a scene file or a shipped scene name')
    p.add_argument('history', type=Path, help='a history.json of `python -m driver optimize`')
    p.add_argument('--modes', default='4-25', help='range of mode counts, FIRST-LAST (default 4-25)')


def mode_tracking(a):
    """Whether a mode count keeps the Craig–Bampton mode tracking along an optimisation history.

    For every flexible body of SCENE, every count N of fixed-interface modes and every design of HISTORY:
    the smallest cosine of the principal angles between the N lowest fixed-interface modes at that design
    and at the scene's start design (the tracking reference, docs/reduction.md; refused below
    reduction.MIN_OVERLAP), and the smallest relative gap (ω_{N+1} − ω_N)/ω_N (below reduction.MIN_GAP the
    count cuts a cluster and is refused).  Both minima over the history.
    Writes benchmarks/results/reduction_mode_tracking_<scene>_<folder of HISTORY>.{txt,json}.
    """
    import tempfile
    from driver.scenes import resolve_scene
    from driver.optimize import reduced_scene
    from flexmbs.reduction import MIN_GAP, MIN_OVERLAP
    first, last = (int(x) for x in a.modes.split('-'))
    base = load_scene(resolve_scene(a.scene))
    flexible = [n for n, b in base.bodies.items() if b.flexible]
    designs = [np.array(h['design']) for h in json.loads(a.history.read_text())['history']]
    rows = []
    with tempfile.TemporaryDirectory() as tmp:
        # a scene with every flexible body reduced (0 modes): the interface nodes the reduction uses
        scene = reduced_scene(base, dict.fromkeys(flexible, 0), Path(tmp))
        for body in flexible:
            spectra = []
            for d in [scene.start] + designs:
                K, M = fixed_interface_problem(scene, body, d)
                lam, psi = sla.eigh(K, M)
                spectra.append((np.sqrt(np.maximum(lam, 0.0)), psi, M))
            _, psi0, _ = spectra[0]
            for n in range(first, min(last, len(psi0) - 1) + 1):
                cosine = min(np.linalg.svd(psi[:, :n].T @ M @ psi0[:, :n], compute_uv=False).min()
                             for _, psi, M in spectra)
                gap = min((w[n] - w[n - 1]) / w[n - 1] for w, _, _ in spectra)
                usable = cosine >= MIN_OVERLAP and gap >= MIN_GAP
                rows.append((body, n, f'{cosine:.3f}', f'{gap:.2e}', 'yes' if usable else 'no'))
    report = H.Report(f'reduction_mode_tracking_{base.name}_{a.history.resolve().parent.name}')
    report.table(['body', 'modes', 'min principal cosine to start', 'min relative gap', 'usable'], rows,
                 title=f"{base.name}: fixed-interface modes along {a.history} ({len(designs)} designs and the start), "
                       f"minima over the designs")
    report.write()


# ------------------------------------------------------------------------------- Exudyn: the same FE model
def exudyn_modules():
    """(exudyn, exudyn.itemInterface), with Exudyn's 'fast' module where the CPU allows it; SystemExit with the
    install command if the benchmark-only package is missing."""
    sys.exudynFast = True          # Exudyn's documented 'fast' module (no range checks), if the CPU has AVX2
    try:
        import exudyn as exu
        import exudyn.itemInterface as eii
    except ImportError:
        raise SystemExit("the Python package 'exudyn' is not installed; it is a benchmark-only dependency "
                         "(not in the project's dependencies): pip install exudyn==1.13.6") from None
    warnings.filterwarnings('ignore', category=DeprecationWarning, module='exudyn')
    return exu, eii


BEAM_LENGTH, BEAM_WIDTH, BEAM_HEIGHT = 1.0, 0.02, 0.01   # m: the pendulum's steel beam, b x h rectangle
E, G, RHO = 210e9, 81e9, 7850.0
GRAV = (0.0, 0.0, -9.81)
T_END = 1.0

EPS = np.zeros((3, 3, 3))
EPS[0, 1, 2] = EPS[1, 2, 0] = EPS[2, 0, 1] = 1.0
EPS[0, 2, 1] = EPS[2, 1, 0] = EPS[1, 0, 2] = -1.0


def beam_mesh(n_el):
    x = np.linspace(0.0, BEAM_LENGTH, n_el + 1)
    nodes = np.column_stack([x, np.zeros_like(x), np.zeros_like(x)])
    els = np.column_stack([np.arange(n_el), np.arange(1, n_el + 1)])
    sec = make_section('rectangle', b=BEAM_WIDTH, h=BEAM_HEIGHT)
    mat = Material('steel', E, G, RHO)
    return BeamMesh(nodes, els, [sec] * n_el, [mat] * n_el, np.tile([0.0, 1.0, 0.0], (n_el, 1)))


# ================================================================================= flexmbs
class Ours:
    label = 'flexmbs'

    def __init__(self, mesh, rho_inf, tol):
        self.mesh, self.rho_inf, self.tol = mesh, rho_inf, tol
        m = Model(gravity=GRAV)
        self.body = m.add_flexible_body('beam', mesh, reference_node=0)
        m.add_revolute('pin', 'ground', 'beam', (0.0, 0.0, 0.0), (0.0, 1.0, 0.0))
        self.system, self.q0, self.qd0 = m.build()
        self.tip = mesh.n_nodes - 1
        self.tip_idx = self.body.node_elastic_idx(self.tip)
        self.dofs = f'n={self.system.n} + m={self.system.m} (N={self.system.N})'
        self.n_ode2 = self.system.n
        self.newton_per_step = self.jac_per_step = float('nan')
        # count Jacobian evaluations (= factorisations) without touching the engine: wrap the
        # bound method on this System instance only
        self.n_jac = 0
        evaluate = self.system.evaluate

        def counting_evaluate(*args, **kw):
            self.n_jac += 1
            return evaluate(*args, **kw)
        self.system.evaluate = counting_evaluate

    def stepper(self, h):
        return GeneralizedAlpha(self.system, self.q0, self.qd0, h=h, rho_inf=self.rho_inf, tol=self.tol)

    def run(self, h):
        """Wall time of stepper construction + consistent initial values + all steps; tip at T."""
        n = int(round(T_END / h))
        t0 = time.perf_counter()
        st = self.stepper(h).initialize()
        j0 = self.n_jac
        for _ in range(n):
            st.step()
        wall = time.perf_counter() - t0
        self.newton_per_step = st.newton_iterations / n
        self.jac_per_step = (self.n_jac - j0) / n
        q = st.q
        tip = q[self.body.R_idx] + kernels.rotation_homogeneous(q[self.body.p_idx]) @ (self.mesh.nodes[self.tip]
                                                                               + q[self.tip_idx])
        return wall, n, tip


# ================================================================================= Exudyn
def exudyn_ffrf_matrices(inv, Phi):
    """Constant ObjectFFRFreducedOrder matrices from our exact inertia shape integrals.

    Exudyn's matrices are M-weighted sums over nodes (e.g. mPsiTildePsiTilde = Psi~^T M Psi~);
    here each is the corresponding volume integral of the beam field u = u0 + S q with
    S = N B Phi (psi_j = column j of S):
      inertia            = int rho u0~^T u0~            = tr(P0) I - P0 (+ J0, twist rotary inertia)
      mPhitTPsi  (3,nm)  = int rho psi_j                = Sbar Phi
      mPhitTPsiTilde     = int rho psi_j~               = skew(Sbar Phi e_j) per block j
      mXRefTildePsi      = int rho u0~^T psi_j          (- J1 Phi, twist rotary coupling)
      mXRefTildePsiTilde = int rho u0~^T psi_j~         = (int u0.psi_j) I - int psi_j u0^T
      mPsiTildePsi       = int rho psi_i~^T psi_j       = -int psi_i x psi_j
      mPsiTildePsiTilde  = int rho psi_i~^T psi_j~      = (int psi_i.psi_j) I - int psi_j psi_i^T
    using a~^T b~ = (a.b) I - b a^T; all from h_kl = int rho S_k u0_l and S_kl = int rho S_k^T S_l.
    """
    nf = inv.nf
    nm = Phi.shape[1]
    I3 = np.eye(3)
    A = np.array([[Phi.T @ (inv.S[(3 * k + l) * nf:(3 * k + l + 1) * nf] @ Phi) for l in range(3)]
                  for k in range(3)])                          # A[k,l,i,j] = int S_k,i S_l,j
    hm = np.einsum('kln,nj->klj', inv.h, Phi)                 # hm[k,l,j] = int S_k,j u0_l
    Sb = inv.Sbar @ Phi
    trA = A[0, 0] + A[1, 1] + A[2, 2]
    trh = hm[0, 0] + hm[1, 1] + hm[2, 2]
    PtPt = np.einsum('rc,ij->irjc', I3, trA) - np.einsum('crij->irjc', A)
    PtP = -np.einsum('ast,stij->iaj', EPS, A)
    XtPt = np.einsum('rc,j->rjc', I3, trh) - np.einsum('rcj->rjc', hm)
    XtP = -np.einsum('ast,tsj->aj', EPS, hm) - inv.J1 @ Phi
    PhtPt = np.stack([kernels.skew(Sb[:, j]) for j in range(nm)], axis=1)
    return dict(mass=inv.m, inertia=np.trace(inv.P0) * I3 - inv.P0 + inv.J0, centerOfMass=inv.I1 / inv.m,
                mPsiTildePsi=PtP.reshape(3 * nm, nm), mPsiTildePsiTilde=PtPt.reshape(3 * nm, 3 * nm),
                mPhitTPsi=Sb, mPhitTPsiTilde=PhtPt.reshape(3, 3 * nm),
                mXRefTildePsi=XtP, mXRefTildePsiTilde=XtPt.reshape(3, 3 * nm),
                M=np.asarray(Phi.T @ (inv.Mff @ Phi)), K=np.asarray(Phi.T @ (inv.K @ Phi)))


def clamped_modes(inv, k):
    """k lowest eigenmodes of (K_ff, M_ff) (body frame clamped at the pin node), mass-normalised."""
    from scipy.linalg import eigh
    w2, V = eigh(inv.K.toarray(), inv.Mff.toarray())
    return V[:, :k], np.sqrt(np.abs(w2[:k])) / (2 * np.pi)


def gravity_points(mesh, n_gauss=2):
    """Material points and weights that reproduce the exact gravity load of the beam field.

    Gauss points of every element (2 per element integrate the cubic Hermite field exactly):
    body-frame reference positions x_g, weights w_g = rho A L_e W_g and the rows N(x_g) of the
    full FE vector (translation of the centreline point).  A force m g at the w-weighted mean
    of these points does the virtual work sum_g w_g g . dr(x_g) = int rho g . dr dV exactly,
    including the deformation-dependent part of the gravity moment.
    """
    xi, W = np.polynomial.legendre.leggauss(n_gauss)
    xi, W = 0.5 * (xi + 1.0), 0.5 * W
    pos, wts, rows = [], [], []
    for e, (n1, n2) in enumerate(mesh.elements):
        frame, Le = mesh.frames[e], mesh.lengths[e]
        rhoA = mesh.materials[e].rho * mesh.sections[e].A
        N = frame.T @ centreline_shape(xi, Le) @ transformation(frame)      # (G, 3, 12) body frame
        for g in range(n_gauss):
            pos.append(mesh.nodes[n1] + xi[g] * (mesh.nodes[n2] - mesh.nodes[n1]))
            wts.append(rhoA * Le * W[g])
            r = np.zeros((3, mesh.n_dof))
            r[:, mesh.element_dofs[e]] = N[g]
            rows.append(r)
    return np.array(pos), np.array(wts), np.concatenate(rows)


class Exudyn:
    """The pendulum as Exudyn's ObjectFFRFreducedOrder fed with our FFRF matrices (basis Phi)."""

    def __init__(self, mesh, inv, Phi, label, rho_inf):
        exu, eii = exudyn_modules()
        self.label, self.rho_inf = label, rho_inf
        self.tip = mesh.n_nodes - 1
        nm = Phi.shape[1]
        d = exudyn_ffrf_matrices(inv, Phi)
        Bred, _ = reduction_matrix(mesh.n_dof, mesh.node_dofs(0))
        trans = np.arange(mesh.n_dof).reshape(-1, 6)[:, :3].ravel()
        BPhi = Bred @ Phi
        # Exudyn's "mesh nodes" are only rows of the mode basis (used by markers and outputs, the
        # inertia terms come from the matrices above): the FE nodes, then virtual nodes at the
        # Gauss points that carry the exact gravity load (see gravity_points).
        gpos, gw, grows = gravity_points(mesh)
        n_nodes = mesh.n_nodes
        mode_basis = np.vstack([np.asarray(BPhi[trans]), np.asarray(grows @ BPhi)])
        ref_pos = np.concatenate([mesh.nodes.ravel(), gpos.ravel()])
        S_g = np.asarray(grows @ BPhi).reshape(len(gw), 3, -1)
        self.gravity_check = max(abs(gw.sum() - inv.m) / inv.m, np.max(np.abs(gw @ gpos - inv.I1)),
                                 np.max(np.abs(np.einsum('g,gkj->kj', gw, S_g) - d['mPhitTPsi'])))
        if self.gravity_check > 1e-10:
            raise RuntimeError(f'gravity points do not reproduce m, I1, Sbar ({self.gravity_check:.2e})')

        self.SC = exu.SystemContainer()
        mbs = self.mbs = self.SC.AddSystem()
        nR = mbs.AddNode(eii.NodeRigidBodyEP(referenceCoordinates=[0, 0, 0, 1, 0, 0, 0], initialVelocities=[0] * 7))
        nG = mbs.AddNode(eii.NodeGenericODE2(numberOfODE2Coordinates=nm, referenceCoordinates=[0] * nm,
                                             initialCoordinates=[0] * nm, initialCoordinates_t=[0] * nm))
        Mc, Kc = exu.MatrixContainer(), exu.MatrixContainer()
        Mc.SetWithDenseMatrix(d['M'], useDenseMatrix=False)
        Kc.SetWithDenseMatrix(d['K'], useDenseMatrix=False)
        self.obj = mbs.AddObject(eii.ObjectFFRFreducedOrder(
            nodeNumbers=[nR, nG], massMatrixReduced=Mc, stiffnessMatrixReduced=Kc,
            modeBasis=mode_basis, referencePositions=ref_pos,
            mass=d['mass'], inertia=d['inertia'], centerOfMass=d['centerOfMass'],
            mPsiTildePsi=d['mPsiTildePsi'], mPsiTildePsiTilde=d['mPsiTildePsiTilde'],
            mPhitTPsi=d['mPhitTPsi'], mPhitTPsiTilde=d['mPhitTPsiTilde'],
            mXRefTildePsi=d['mXRefTildePsi'], mXRefTildePsiTilde=d['mXRefTildePsiTilde'],
            computeFFRFterms=True, visualization=eii.VObjectFFRFreducedOrder(show=False)))
        # gravity: m g at the mass-weighted mean of the Gauss points (exact, C++ only).  Exudyn's
        # LoadMassProportional on a MarkerBodyMass of this object uses the undeformed centre of mass
        # in the gravity moment (2.7e-5 m tip difference at t = 1 s, see docs/exudyn_comparison.md).
        m_grav = mbs.AddMarker(eii.MarkerSuperElementPosition(
            bodyNumber=self.obj, meshNodeNumbers=list(range(n_nodes, n_nodes + len(gw))),
            weightingFactors=list(gw / gw.sum())))
        mbs.AddLoad(eii.LoadForceVector(markerNumber=m_grav, loadVector=list(gw.sum() * np.array(GRAV))))
        # revolute about global y: the joint's z axis is the markers' y axis (Rx(-90 deg) maps e_z to e_y)
        Rx = np.array([[1.0, 0.0, 0.0], [0.0, 0.0, 1.0], [0.0, -1.0, 0.0]])
        HT = np.eye(4)
        HT[:3, :3] = Rx
        ground = mbs.AddObject(eii.ObjectGround())
        mG = mbs.AddMarker(eii.MarkerBodyRigid(bodyNumber=ground, localHT=HT))
        mB = mbs.AddMarker(eii.MarkerNodeRigid(nodeNumber=nR, localHT=HT))   # frame node = pin node
        mbs.AddObject(eii.ObjectJointRevoluteZ(markerNumbers=[mG, mB]))
        mbs.Assemble()
        self.n_ode2, self.n_ae = mbs.systemData.ODE2Size(), mbs.systemData.AEsize()
        self.dofs = f'ODE2={self.n_ode2} + AE={self.n_ae} (N={self.n_ode2 + self.n_ae})'
        self.newton_per_step = float('nan')

    def settings(self, h):
        exu, _ = exudyn_modules()
        s = exu.SimulationSettings()
        ti = s.timeIntegration
        ti.numberOfSteps, ti.endTime, ti.verboseMode = int(round(T_END / h)), T_END, 0
        ti.adaptiveStep = False                                 # fixed step size h
        ti.generalizedAlpha.spectralRadius = self.rho_inf
        ti.generalizedAlpha.useNewmark = False                  # generalized-alpha, not Newmark
        ti.generalizedAlpha.useIndex2Constraints = False        # Exudyn default: index-3 constraints
        ti.generalizedAlpha.computeInitialAccelerations = True
        s.solution.file.write = False                           # no solution file
        s.solution.sensors.active = False
        s.show.computationTime = False
        s.show.statistics = False
        return s

    def run(self, h):
        """Wall time of SolveDynamic (solver initialisation + all steps, no output); tip at T."""
        exu, _ = exudyn_modules()
        s = self.settings(h)
        t0 = time.perf_counter()
        self.mbs.SolveDynamic(s)
        wall = time.perf_counter() - t0
        n = int(round(T_END / h))
        it = self.mbs.sys['dynamicSolver'].it
        self.newton_per_step = it.newtonStepsCount / n
        self.jac_per_step = it.newtonJacobiCount / n
        tip = np.array(self.mbs.GetObjectOutputSuperElement(self.obj, exu.OutputVariableType.Position,
                                                            meshNodeNumber=self.tip))
        return wall, n, tip


# ================================================================================= benchmark
def exudyn_measure(codes, hs, repeats):
    """Median wall time per (code, h); repeats interleaved over codes and h, so that the load of
    other processes on the machine hits all codes alike."""
    walls, info = {}, {}
    for rep in range(repeats):
        for code in codes:
            for h in hs:
                wall, n, tip = code.run(h)
                walls.setdefault((code.label, h), []).append(wall)
                info[(code.label, h)] = (n, tip, code.newton_per_step, getattr(code, 'jac_per_step', None))
        print(f'  repeat {rep + 1}/{repeats} done', flush=True)
    rows = []
    for code in codes:
        for h in hs:
            w = walls[(code.label, h)]
            n, tip, nit, njac = info[(code.label, h)]
            rows.append(dict(code=code.label, h=h, steps=n, dofs=code.dofs, wall=float(np.median(w)), walls=w,
                             per_step_us=float(np.median(w)) / n * 1e6, tip=tip.tolist(), newton_per_step=nit,
                             jac_per_step=nit if njac is None else njac))
    return rows


def time_at_error(rows, err):
    """log-log interpolation of wall time at a given error (None outside the measured range)."""
    e = np.array([r['err'] for r in rows])
    t = np.array([r['wall'] for r in rows])
    ok = e > 0
    e, t = e[ok], t[ok]
    if len(e) < 2 or not (e.min() <= err <= e.max()):
        return None
    order = np.argsort(e)
    return float(np.exp(np.interp(np.log(err), np.log(e[order]), np.log(t[order]))))


def profile_ours(ours, h, n_steps, top=18):
    st = ours.stepper(h).initialize()
    for _ in range(20):
        st.step()                                               # first steps build the patterns
    pr = cProfile.Profile()
    pr.enable()
    for _ in range(n_steps):
        st.step()
    pr.disable()
    out = io.StringIO()
    ps = pstats.Stats(pr, stream=out)
    total = ps.total_tt
    ps.sort_stats('tottime').print_stats(top)
    ps.sort_stats('cumulative').print_stats(top)
    return out.getvalue(), total / n_steps, st.newton_iterations / (n_steps + 20)




def exudyn_arguments(p):
    p.add_argument('--elements', type=int, default=8)
    p.add_argument('--steps', default='4e-3,2e-3,1e-3,5e-4,2.5e-4', help='step sizes h [s]')
    p.add_argument('--h-ref', type=float, default=6.25e-5, help="step size of each code's reference run")
    p.add_argument('--repeats', type=int, default=3)
    p.add_argument('--modes', type=int, default=10, help='eigenmodes of the reduced Exudyn body (0: skip)')
    p.add_argument('--rho-inf', type=float, default=0.8)
    p.add_argument('--tol', type=float, default=1e-10, help='flexmbs Newton tolerance')
    p.add_argument('--profile-steps', type=int, default=300)


def exudyn(a):
    """Side-by-side work-precision: flexmbs against Exudyn on the same FE model (docs/exudyn_comparison.md).

    Flexible pendulum: steel beam L = 1 m, 20 mm x 10 mm, N Euler-Bernoulli elements (default 8), pinned at
    x = 0 about the global y axis, released horizontal, gravity along -z, no damping, 1 s.  Exudyn runs
    ObjectFFRFreducedOrder fed with OUR FE model's constant FFRF matrices (from the exact inertia shape
    integrals of flexmbs.invariants): with the basis Phi = identity ("exudyn-full") the same elastic
    coordinates as flexmbs, with the k lowest clamped-at-pin eigenmodes ("exudyn-cms") Exudyn's usual modal
    body.  Gravity is applied exactly at Gauss-point virtual nodes.  Tip positions are compared as global
    positions; wall times are medians of repeats taken in turns over codes and h.
    Writes benchmarks/results/exudyn_comparison.{txt,json,png} and exudyn_comparison_profile.txt (with
    another number of elements than 8 the names end in _<N>el).
    """
    exu, _ = exudyn_modules()
    hs = [float(x) for x in a.steps.split(',')]
    stem = 'exudyn_comparison' + ('' if a.elements == 8 else f'_{a.elements}el')
    mesh = beam_mesh(a.elements)
    inv = compute_invariants(mesh, 0)
    ours = Ours(mesh, a.rho_inf, a.tol)
    codes = [ours, Exudyn(mesh, inv, np.eye(inv.nf), 'exudyn-full', a.rho_inf)]
    if a.modes:
        Phi, freqs = clamped_modes(inv, a.modes)
        codes.append(Exudyn(mesh, inv, Phi, f'exudyn-cms{a.modes}', a.rho_inf))
    am, af, gam, bet = alpha_parameters(a.rho_inf)
    report = H.Report(stem)
    report.line(f'Exudyn {exu.GetVersionString()}; flexible pendulum, {a.elements} elements, nf = {inv.nf} elastic '
                f'DOFs, T = {T_END} s, rho_inf = {a.rho_inf} (alpha_m={am:.4f}, alpha_f={af:.4f}, gamma={gam:.4f}, '
                f'beta={bet:.4f})')
    if a.modes:
        report.line(f'exudyn-cms{a.modes}: clamped-at-pin modes {np.round(freqs, 1).tolist()} Hz')
    refs = {}
    for code in codes:
        print(f'{code.label}: {code.dofs}; reference run h = {a.h_ref:g} s', flush=True)
        refs[code.label] = code.run(a.h_ref)[2]
    rows = exudyn_measure(codes, hs, a.repeats)
    for r in rows:
        r['err'] = float(np.linalg.norm(np.array(r['tip']) - refs[r['code']]))
        r['err_vs_flexmbs_ref'] = float(np.linalg.norm(np.array(r['tip']) - refs['flexmbs']))
    report.line('', f'reference tip positions (global, t = {T_END} s, h_ref = {a.h_ref:g} s):')
    for k, v in refs.items():
        report.line(f'  {k:14s} [{v[0]:+.10f}, {v[1]:+.10f}, {v[2]:+.10f}]  '
                    f'|diff to flexmbs| = {np.linalg.norm(v - refs["flexmbs"]):.2e} m')
    report.table(['code', 'h [s]', 'steps', 'DOFs', 'wall [s]', 'per step [us]', 'Newton/step', 'Jac/step',
                  'err own ref', 'err vs flexmbs ref'],
                 [[r['code'], f"{r['h']:.2e}", r['steps'], r['dofs'], f"{r['wall']:.3f}", f"{r['per_step_us']:.0f}",
                   f"{r['newton_per_step']:.2f}", f"{r['jac_per_step']:.2f}", f"{r['err']:.2e}",
                   f"{r['err_vs_flexmbs_ref']:.2e}"] for r in rows], title='work-precision', key='table')
    by = {c.label: [r for r in rows if r['code'] == c.label] for c in codes}
    report.line('', 'speed ratio at equal accuracy (wall time of flexmbs / wall time of Exudyn, log-log interpolation '
                    'of time vs own-reference error):')
    for r in by['flexmbs']:
        parts = []
        for c in codes[1:]:
            te = time_at_error(by[c.label], r['err'])
            parts.append(f'{c.label}: ' + ('outside range' if te is None else f'{r["wall"] / te:.2f}x'))
        report.line(f'  at err = {r["err"]:.2e} m (flexmbs h = {r["h"]:.2e}): ' + ', '.join(parts))
    for c in codes[1:]:
        report.line(f'wall-time (= per-step cost) ratio flexmbs / {c.label} at equal h, and error ratio: '
                    + ', '.join(f'h={r["h"]:.2e}: {r["wall"] / e["wall"]:.2f} (err {r["err"] / e["err"]:.2f})'
                                for r, e in zip(by['flexmbs'], by[c.label])))
    report.line('(the error is not monotone in h: the tip error is a phase error of the elastic vibration and '
                'changes sign near h = 1e-3 in both codes, so equal h is equal accuracy here)')
    prof, step_s, nit = profile_ours(ours, 1e-3, a.profile_steps)
    H.RESULTS.mkdir(parents=True, exist_ok=True)
    (H.RESULTS / f'{stem}_profile.txt').write_text(prof)
    body = prof.split('\n')
    start = next(i for i, s in enumerate(body) if s.strip().startswith('ncalls'))
    report.line('', f'flexmbs cProfile, h = 1e-3, {a.profile_steps} steps: {step_s * 1e6:.0f} us/step under the '
                    f'profiler, {nit:.2f} Newton iterations/step; top functions by own time:',
                *('  ' + s for s in body[start:start + 16] if s.strip()))
    report.data.update(rows=rows, refs={k: v.tolist() for k, v in refs.items()},
                       args={k: v for k, v in vars(a).items() if k not in ('run', 'command')},
                       exudyn=exu.GetVersionString())
    report.write()
    fig, ax = H.figure(figsize=(6.5, 4.8))
    for c, mk in zip(codes, 'os^'):
        rr = by[c.label]
        ax.loglog([r['err'] for r in rr], [r['wall'] for r in rr], mk + '-', label=f'{c.label} ({c.dofs})')
        for r in rr:
            ax.annotate(f'{r["h"]:.1e}', (r['err'], r['wall']), fontsize=6, textcoords='offset points', xytext=(3, 3))
    ax.set_xlabel('global tip position error at t = 1 s vs own h_ref run [m]')
    ax.set_ylabel('wall time for 1 s (median of %d) [s]' % a.repeats)
    ax.set_title(f'Flexible pendulum, {a.elements} beam elements, rho_inf = {a.rho_inf}')
    ax.grid(True, which='both', alpha=0.3)
    ax.legend(fontsize=7)
    H.save_plot(fig, stem, dpi=130)


# ------------------------------------------------------------------------ Exudyn: reduced against modal
class ReducedOurs(Ours):
    """Our pendulum with the beam Craig–Bampton reduced: the pin node is the reference node, the tip
    node the interface, plus `modes` fixed-interface modes.  Jacobian evaluations are not counted."""

    def __init__(self, mesh, rho_inf, tol, modes):
        self.label = f'flexmbs-cb{modes}'
        self.mesh, self.rho_inf, self.tol = mesh, rho_inf, tol
        self.tip = mesh.n_nodes - 1
        inv = compute_invariants(mesh, 0)
        keep = reduction_matrix(mesh.n_dof, mesh.node_dofs(0))[1]
        tip_dofs = np.arange(mesh.n_dof)[mesh.node_dofs(self.tip)]
        Phi = craig_bampton(inv.K, inv.Mff, boundary_coordinates(keep, tip_dofs), modes).Phi
        full = full_basis(Phi, keep, mesh.n_dof)
        m = Model(gravity=GRAV)
        self.body = m.add_flexible_body('beam', mesh, reference_node=0, basis=full,
                                        invariants=reduce_invariants(inv, Phi, full[mesh.element_dofs]))
        m.add_revolute('pin', 'ground', 'beam', (0.0, 0.0, 0.0), (0.0, 1.0, 0.0))
        self.system, self.q0, self.qd0 = m.build()
        self.tip_idx = self.body.node_elastic_idx(self.tip)
        self.dofs = f'n={self.system.n} + m={self.system.m} (N={self.system.N})'
        self.n_jac, self.newton_per_step = 0, float('nan')


def exudyn_reduced_arguments(p):
    p.add_argument('--steps', default='4e-3,2e-3,1e-3,5e-4', help='step sizes h [s]')
    p.add_argument('--h-ref', type=float, default=1.25e-4, help='step size of the nodal reference run')
    p.add_argument('--repeats', type=int, default=3)


def exudyn_reduced(a):
    """Our Craig–Bampton reduced pendulum against Exudyn's modal pendulum, 4 and 10 modes, in one run.

    The flexible pendulum of the `exudyn` command (8 elements, 1 s, ρ∞ = 0.8): Exudyn with the k lowest
    clamped-at-pin eigenmodes ("exudyn-cmsk"), ours Craig–Bampton reduced to the tip interface node plus k
    fixed-interface modes ("flexmbs-cbk"), k = 4 and 10.  Error: the global tip position at t = 1 s against
    our NODAL body's run at h_ref.  Wall times: medians of repeats taken in turns over codes and h.  Time at
    equal error: for every Exudyn row, our reduced body's wall time log-log interpolated at that error.
    Writes benchmarks/results/reduction_exudyn.{txt,json}.
    """
    exu, _ = exudyn_modules()
    hs = [float(x) for x in a.steps.split(',')]
    mesh = beam_mesh(8)
    inv = compute_invariants(mesh, 0)
    reference = Ours(mesh, 0.8, 1e-10).run(a.h_ref)[2]
    codes = [c for k in (4, 10) for c in (ReducedOurs(mesh, 0.8, 1e-10, k),
                                           Exudyn(mesh, inv, clamped_modes(inv, k)[0], f'exudyn-cms{k}', 0.8))]
    rows = exudyn_measure(codes, hs, a.repeats)
    for r in rows:
        r['err'] = float(np.linalg.norm(np.array(r['tip']) - reference))
    by = {c.label: [r for r in rows if r['code'] == c.label] for c in codes}
    report = H.Report('reduction_exudyn')
    report.table(['code', 'DOFs', 'h [s]', 'wall [s]', 'per step [us]', 'tip error [m]'],
                 [[r['code'], r['dofs'], f"{r['h']:.2e}", f"{r['wall']:.3f}", f"{r['per_step_us']:.0f}",
                   f"{r['err']:.2e}"] for r in rows],
                 title=f'Exudyn {exu.__version__}; flexible pendulum, 8 elements, 1 s, rho_inf = 0.8; error: global '
                       f'tip position at 1 s against our nodal body at h = {a.h_ref:g} s; wall: median of {a.repeats}')
    report.line('', "at equal error: our reduced body's wall time / Exudyn's (ours interpolated at Exudyn's error):")
    for k in (4, 10):
        for e in by[f'exudyn-cms{k}']:
            parts = []
            for m in (4, 10):
                t = time_at_error(by[f'flexmbs-cb{m}'], e['err'])
                parts.append(f'flexmbs-cb{m}: ' + ('outside range' if t is None else f'{t / e["wall"]:.2f}x'))
            report.line(f'  exudyn-cms{k} h = {e["h"]:.2e}, err {e["err"]:.2e} m: ' + ', '.join(parts))
    report.data['rows'] = rows
    report.write()


COMMANDS = {
    'convergence': (H.quick_option('fewer mode counts, one repeat, the shipped weir mesh only'), convergence),
    'cost': (cost_arguments, cost),
    'mode-tracking': (mode_tracking_arguments, mode_tracking),
    'spin-up': (H.quick_option('two mode counts, 2 s'), spin_up),
    'weir-sensitivity': (weir_sensitivity_arguments, weir_sensitivity),
    'exudyn': (exudyn_arguments, exudyn),
    'exudyn-reduced': (exudyn_reduced_arguments, exudyn_reduced),
}

if __name__ == '__main__':
    H.cli(__doc__, COMMANDS)
