"""Design sensitivities by direct differentiation vs central finite differences of the
whole simulation, for every design variable of the flexible pendulum and the 3D
slider-crank; KS aggregates against their closed forms; convergence of the
sensitivities with the step size.

The finite-difference reference re-runs the complete scene (build, invariants,
time integration) at d ± δ, δ = 1e-5·d, with the Newton tolerance at the round-off
floor, so that its own noise (≈ tol·|q|/δ) stays below the 1e-6 being checked.
The pendulum gets a 0.3 kg tip mass (a rigid body on a fixed joint): without it a
uniform beam's motion and stress do not depend on the section width b at all.
"""
import tomllib
from pathlib import Path

import numpy as np
import pytest

from flexmbs.responses import KSAggregate
from flexmbs.scene import load_scene
from flexmbs.sensitivity import DesignPartials, simulate_with_sensitivities

MODELS = Path(__file__).resolve().parents[1] / 'models'
T_END, H = 0.1, 1e-3


def scene_data(name):
    stiffened = name.endswith('+stiffening')
    name = name.removesuffix('+stiffening')
    with open(MODELS / f'{name}.toml', 'rb') as fh:
        d = tomllib.load(fh)
    d['solver']['newton_tol'] = 1e-14
    for b in d['bodies'].values():
        if stiffened and b['type'] == 'flexible':
            b['geometric_stiffening'] = True
    if name == 'flexible_pendulum':
        d['bodies']['tipmass'] = dict(type='rigid', mass=0.3, inertia=[1e-4, 1e-4, 1e-4], position=[1.0, 0.0, 0.0])
        d['joints'].append(dict(name='tipfix', type='fixed', body1='beam', body2='tipmass', point=[1.0, 0.0, 0.0]))
    return d


def response_groups(res, scene):
    """Smooth responses by group: flexible-node outputs, KS of each body, structural mass."""
    cols = [c for c, _ in res.columns]
    node_cols = [i for i, c in enumerate(cols) if c.split('.')[0] in
                 {o['name'] for o in scene.outputs if o['type'] in ('node_position', 'node_displacement')}]
    groups = {'nodes': res.data[-1, node_cols]}
    groups.update({f'KS {b}': v[0] for b, v in res.ks.items()})
    groups['mass'] = np.array([res.mass])
    return groups, node_cols


def tangent_groups(res, node_cols, j):
    g = {'nodes': res.tangents[-1, j, node_cols]}
    g.update({f'KS {b}': v[1][j] for b, v in res.ks.items()})
    g['mass'] = res.mass_tangent[j:j + 1]
    return g


@pytest.fixture(scope='module', params=['flexible_pendulum', 'slider_crank', 'slider_crank+stiffening'])
def case(request):
    scene = load_scene(scene_data(request.param))
    res = simulate_with_sensitivities(scene, end_time=T_END, step_size=H)
    return request.param, scene, res


def test_direct_differentiation_matches_central_differences(case):
    name, scene, res = case
    x0 = scene.start
    _, node_cols = response_groups(res, scene)
    none = np.zeros((0, len(x0)))
    worst = {}
    for j, var in enumerate(scene.design):
        delta = 1e-5 * x0[j]
        plus, minus = x0.copy(), x0.copy()
        plus[j] += delta
        minus[j] -= delta
        gp = response_groups(simulate_with_sensitivities(scene, plus, none, end_time=T_END, step_size=H), scene)[0]
        gm = response_groups(simulate_with_sensitivities(scene, minus, none, end_time=T_END, step_size=H), scene)[0]
        dd = tangent_groups(res, node_cols, j)
        for g in gp:
            fd = (gp[g] - gm[g]) / (2.0 * delta)
            assert np.max(np.abs(fd)) > 0.0, f'{name}: {g} does not depend on {var.name}'
            worst[(var.name, g)] = np.max(np.abs(dd[g] - fd)) / np.max(np.abs(fd))
    assert max(worst.values()) < 1e-6, worst


def test_zero_directions_reproduce_the_plain_values(case):
    name, scene, res = case
    plain = simulate_with_sensitivities(scene, seeds=np.zeros((0, len(scene.start))), end_time=T_END, step_size=H)
    assert plain.tangents.shape[1] == 0
    # equal up to the Newton tolerance (the tangents refresh the Jacobian, which changes the iterates)
    np.testing.assert_allclose(plain.data, res.data, rtol=1e-9, atol=1e-12)


def test_seed_matrix_gives_the_directional_derivative():
    scene = load_scene(scene_data('slider_crank'))
    seeds = np.array([[1.0, -2.0, 0.5]])
    full = simulate_with_sensitivities(scene, end_time=0.02, step_size=H)
    one = simulate_with_sensitivities(scene, seeds=seeds, end_time=0.02, step_size=H)
    np.testing.assert_allclose(one.tangents[:, 0], np.einsum('j,tjc->tc', seeds[0], full.tangents), rtol=1e-9,
                               atol=1e-14)
    for b in full.ks:
        np.testing.assert_allclose(one.ks[b][1][0], seeds[0] @ full.ks[b][1], rtol=1e-9)


def test_sensitivity_run_records_at_the_scenes_output_every():
    """[solver] output_every = 3 over 10 steps: records at t0, steps 3, 6, 9 and the last (10); every=4 overrides
    it (t0, 4, 8, 10).  The KS samples every step whatever the recording (the same KS either way)."""
    d = scene_data('slider_crank')
    d['solver']['output_every'] = 3
    scene = load_scene(d)
    by_scene = simulate_with_sensitivities(scene, end_time=10 * H, step_size=H)
    np.testing.assert_allclose(by_scene.times, H * np.array([0, 3, 6, 9, 10]), rtol=0, atol=1e-15)
    assert by_scene.data.shape[0] == by_scene.tangents.shape[0] == 5
    by_argument = simulate_with_sensitivities(scene, end_time=10 * H, step_size=H, every=4)
    np.testing.assert_allclose(by_argument.times, H * np.array([0, 4, 8, 10]), rtol=0, atol=1e-15)
    for body, (ks, dks) in by_scene.ks.items():
        np.testing.assert_array_equal(ks, by_argument.ks[body][0])
        np.testing.assert_array_equal(dks, by_argument.ks[body][1])


def test_sensitivities_converge_with_the_step_size_at_the_schemes_order():
    """The tangents are the derivatives of the discrete scheme, so on a smooth problem they converge with
    its order, 2 (generalized-α).  The flexible pendulum made smooth as in test_dynamics' order test:
    stiffness-proportional damping b_K = 2 ms removes the unresolved high modes that the sudden gravity
    excites (undamped, the observed order over these steps is 1.0-1.5).  Tip-position tangents at 0.2 s
    against h = 62.5 µs."""
    d = scene_data('flexible_pendulum')
    d['bodies']['beam']['rayleigh'] = [0.0, 2e-3]
    scene = load_scene(d)
    hs = [2e-3, 1e-3, 5e-4]
    tip = [simulate_with_sensitivities(scene, end_time=0.2, step_size=h).tangents[-1, :, :3] for h in hs]
    ref = simulate_with_sensitivities(scene, end_time=0.2, step_size=6.25e-5).tangents[-1, :, :3]
    errors = [np.max(np.abs(t - ref)) for t in tip]
    order = np.polyfit(np.log(hs), np.log(errors), 1)[0]
    assert 1.8 < order < 2.3, (errors, order)


def test_invariant_partials_step_error_is_small():
    """Central-difference partials of the invariants: halving the step changes d·∂I/∂d by
    less than 1e-8 of |I| (the round-off floor ε|I|/δ ≈ 1e-11 |I|/d shows where ∂I/∂d = 0)."""
    scene = load_scene(scene_data('slider_crank'))
    d = scene.start
    inv = scene.body_invariants('rod', d)
    a = DesignPartials(scene, d, rel_step=1e-5).bodies['rod']
    b = DesignPartials(scene, d, rel_step=5e-6).bodies['rod']
    assert a[2] is None and b[2] is None              # crank_h does not touch the rod
    for j, (pa, pb) in enumerate(zip(a[:2], b[:2])):
        assert abs(pa.m - pb.m) * d[j] <= 1e-8 * inv.m
        for field in ('K', 'Mff', 'S_sigma', 'S_tau'):
            diff = abs(getattr(pa, field) - getattr(pb, field)).max() * d[j]
            assert diff <= 1e-8 * abs(getattr(inv, field)).max(), (j, field)


def test_invariant_partials_skip_exactly_the_variables_that_leave_a_body_unchanged():
    """DesignPartials differentiates body b only in scene.body_variables(b): every other variable leaves
    b's invariants bit for bit unchanged, and every one of them changes them."""
    scene = load_scene(scene_data('slider_crank'))
    d = scene.start
    for body in ('crank', 'rod'):
        base = scene.body_invariants(body, d)
        for j in range(len(d)):
            moved = scene.body_invariants(body, d * np.where(np.arange(len(d)) == j, 1.1, 1.0))
            unchanged = all((getattr(moved, f) != getattr(base, f)).nnz == 0 for f in ('K', 'Mff', 'S_sigma'))
            assert unchanged == (j not in scene.body_variables(body)), (body, j)
        assert [p is None for p in DesignPartials(scene, d).bodies[body]] == \
            [j not in scene.body_variables(body) for j in range(len(d))]


def test_ks_integral_and_discrete_forms_match_closed_forms():
    rng = np.random.default_rng(3)
    g = rng.uniform(0.2, 1.1, size=(50, 6))            # 50 samples, 6 points in 2 groups
    dg = rng.standard_normal((2, 50, 6))
    groups = np.array([0, 0, 0, 1, 1, 1])
    rho, w = 40.0, 0.02
    for form in ('integral', 'discrete'):
        ks = KSAggregate(groups, rho, form, k=2)
        for n in range(50):
            ks.add(g[n], dg[:, n], weight=w)
        val, dval = ks.value()
        for grp in (0, 1):
            sel = groups == grp
            e = np.exp(rho * g[:, sel])
            wt = w / (50 * w) if form == 'integral' else 1.0
            ref = np.log(wt * e.sum()) / rho
            dref = (e[None] * dg[:, :, sel]).sum(axis=(1, 2)) / e.sum()
            assert val[grp] == pytest.approx(ref, rel=1e-13)
            np.testing.assert_allclose(dval[:, grp], dref, rtol=1e-12)
    big = KSAggregate(np.zeros(1, int), 1e4)             # no overflow with ρ g ≫ 700
    big.add(np.array([5.0]))
    assert big.value()[0][0] == pytest.approx(5.0)
