"""Craig–Bampton reduction of flexible bodies (fmu_src/flexmbs/reduction.py).

References independent of the reduction code: the Euler–Bernoulli clamped–clamped beam
frequencies (the fixed-interface modes of the pendulum, interfaces at both ends), the
eigenfrequencies of the full FE body (the reduced body is a Rayleigh–Ritz model of it:
its frequencies lie above and converge), the nodal simulation (a basis spanning every
elastic coordinate reproduces it), and central differences of the whole reduced
simulation for the design sensitivities, with the machinery of test_sensitivity.py.
"""
import re

import numpy as np
import pytest
import scipy.linalg as sla

from flexmbs.reduction import ReductionError, craig_bampton
from flexmbs.scene import load_scene
from flexmbs.scene_schema import SceneError
from flexmbs.sensitivity import simulate_with_sensitivities
from test_sensitivity import H, T_END, response_groups, scene_data, tangent_groups

#: kept fixed-interface modes per body: the slider-crank's tubes have equal frequency pairs
#: (the rod a fourfold cluster, two equal clamped halves), the counts keep whole clusters
MODES = {'flexible_pendulum': {'beam': 4}, 'flexible_pendulum+load': {'beam': 4},
         'slider_crank': {'crank': 5, 'rod': 9}}


def loaded_pendulum(d):
    """The pendulum with a point force at node 5 (x = 0.5 m) and a node output at node 3 (x = 0.25 m): the
    translations of both nodes become coordinates of the reduction (static load modes), not their rotations."""
    ramp = {'type': 'piecewise', 'times': [0.0, 0.05], 'values': [0.0, 40.0]}
    d['forces'] = [dict(name='push', type='point', body='beam', point=[0.5, 0.0, 0.0],
                        force=[{'type': 'constant', 'value': 0.0}, {'type': 'constant', 'value': 0.0}, ramp])]
    d['outputs'].append(dict(type='node_position', name='quarter', body='beam', node=3))
    return d


def reduced_data(name, modes=None):
    d = scene_data(name.removesuffix('+load'))
    if name.endswith('+load'):
        loaded_pendulum(d)
    for body, m in (modes or MODES[name]).items():
        d['bodies'][body]['reduction'] = {'method': 'craig_bampton', 'modes': m}
    return d


def rejected(edit, match):
    d = reduced_data('flexible_pendulum')
    edit(d)
    with pytest.raises(SceneError, match=match):
        load_scene(d)


def test_scene_rejects_bad_reductions():
    beam = lambda d: d['bodies']['beam']['reduction']
    rejected(lambda d: beam(d).update(method='guyan'), r"bodies\.beam\.reduction\.method: must be one of")
    rejected(lambda d: beam(d).update(modes=-1), r"bodies\.beam\.reduction\.modes: must be an integer >= 0")
    rejected(lambda d: beam(d).update(modes=43), r"bodies\.beam\.reduction\.modes: modes = 43: the body has 42 "
                                                 r"fixed-interface modes")
    rejected(lambda d: beam(d).update(nodes=3), r"bodies\.beam\.reduction\.nodes: unknown key")
    rejected(lambda d: d['bodies']['tipmass'].update(reduction={'method': 'craig_bampton', 'modes': 2}),
             r"bodies\.tipmass\.reduction: a reduction applies to flexible bodies only")


def test_a_cut_inside_a_degenerate_cluster_is_refused_with_the_valid_counts():
    with pytest.raises(SceneError, match=r"bodies\.rod\.reduction\.modes: modes = 6 cuts between two \(nearly\) "
                                         r"equal fixed-interface frequencies .* choose modes = 5 or 7"):
        load_scene(reduced_data('slider_crank', {'rod': 6}))


def test_interface_dofs_are_those_the_markers_read_and_the_others_are_refused():
    """Pendulum: the pin (revolute) sits on the reference node, the tip mass's fixed joint keeps the tip's
    6 DOFs; the loaded pendulum adds the point force's node 5 and the output node 3, translations only."""
    scene = load_scene(reduced_data('flexible_pendulum'))
    spec = scene.bodies['beam']
    assert spec.interface_nodes == (0, 1) and spec.interface_dofs == tuple(range(6, 12))
    body = scene.build().system.bodies[0]
    assert body.nf == 6 + 4                                          # tip node's 6 DOFs + 4 modes
    np.testing.assert_array_equal(body.node_elastic_idx(1), body.f_idx[:3])
    np.testing.assert_array_equal(body.node_elastic_idx(1, rotations=True), body.f_idx[3:6])
    assert body.node_elastic_idx(0) is None
    with pytest.raises(ValueError, match="node 5 of reduced body 'beam': its translations are not coordinates"):
        body.node_elastic_idx(5)
    loaded = load_scene(reduced_data('flexible_pendulum+load'))
    spec = loaded.bodies['beam']
    assert spec.interface_nodes == (0, 1, 3, 5) and spec.interface_dofs == (*range(6, 12), 18, 19, 20, 30, 31, 32)
    body = loaded.build().system.bodies[0]
    assert body.nf == 6 + 3 + 3 + 4
    np.testing.assert_array_equal(body.node_elastic_idx(5), body.f_idx[9:12])
    with pytest.raises(ValueError, match="node 5 of reduced body 'beam': its rotations are not coordinates"):
        body.node_elastic_idx(5, rotations=True)


def test_the_static_response_to_loads_at_the_interface_coordinates_is_exact():
    """Loaded pendulum, 0 and 4 modes: for a force at the boundary coordinates (tip, node 3, node 5) the
    Galerkin solution Φ(ΦᵀKΦ)⁻¹Φᵀf equals the full FE solution K⁻¹f (the static load modes); for a force
    at an interior node (node 7) it does not."""
    nodal = load_scene(scene_data('flexible_pendulum')).body_invariants('beam')
    K = nodal.K.toarray()
    for modes in (0, 4):
        scene = load_scene(reduced_data('flexible_pendulum+load', {'beam': modes}))
        Phi = scene.reduction_basis('beam').Phi
        Kr = Phi.T @ K @ Phi
        rng = np.random.default_rng(modes)
        for node, exact in ((1, True), (3, True), (5, True), (7, False)):
            f = np.zeros(K.shape[0])
            f[6 * (node - 1) + np.arange(3)] = rng.standard_normal(3)      # DOF 6n+k is coordinate 6(n−1)+k
            full = np.linalg.solve(K, f)
            error = np.max(np.abs(Phi @ np.linalg.solve(Kr, Phi.T @ f) - full)) / np.max(np.abs(full))
            assert (error < 1e-9) == exact, (modes, node, error)


def test_fixed_interface_frequencies_match_the_clamped_clamped_beam():
    """Pendulum: interfaces at both ends, so the fixed-interface modes are the clamped–clamped
    beam's, f_n = (β_n L)²/(2π L²) √(EI/ρA) with β_1 L = 4.73004, bending about y (EI_y) first."""
    basis = load_scene(reduced_data('flexible_pendulum')).reduction_basis('beam')
    E, rho, b, h, L = 210e9, 7850.0, 0.02, 0.01, 1.0
    f_y = 4.73004074 ** 2 / (2 * np.pi * L ** 2) * np.sqrt(E * b * h ** 3 / 12 / (rho * b * h))
    f_z = 4.73004074 ** 2 / (2 * np.pi * L ** 2) * np.sqrt(E * h * b ** 3 / 12 / (rho * b * h))
    assert basis.frequencies[0] == pytest.approx(f_y, rel=2e-3)     # 8 elements: FE error ~1e-4 .. 1e-3
    assert basis.frequencies[1] == pytest.approx(f_z, rel=2e-3)


def test_reduced_frequencies_bound_and_converge_to_the_full_fe_body():
    scene = load_scene(reduced_data('flexible_pendulum'))
    nodal = load_scene(scene_data('flexible_pendulum')).body_invariants('beam')
    full = np.sqrt(sla.eigvalsh(nodal.K.toarray(), nodal.Mff.toarray())[:4])
    errors = []
    for modes in (2, 4, 8, 16):
        d = reduced_data('flexible_pendulum', {'beam': modes})
        inv = load_scene(d).body_invariants('beam')
        reduced = np.sqrt(sla.eigvalsh(inv.K.toarray(), inv.Mff.toarray())[:4])
        assert np.all(reduced >= full * (1 - 1e-12))                # Rayleigh–Ritz upper bounds
        errors.append(np.max(reduced / full - 1))
    assert all(a > b for a, b in zip(errors, errors[1:])), errors
    assert errors[-1] < 1e-4, errors                                # measured 2.0e-5 with 16 modes
    assert scene.body_invariants('beam').nf == 10


def test_a_basis_of_every_interior_mode_reproduces_the_nodal_simulation():
    nodal = simulate_with_sensitivities(load_scene(scene_data('flexible_pendulum')), seeds=np.zeros((0, 2)),
                                        end_time=0.05, step_size=H)
    full = simulate_with_sensitivities(load_scene(reduced_data('flexible_pendulum', {'beam': 42})),
                                       seeds=np.zeros((0, 2)), end_time=0.05, step_size=H)
    assert [c for c in full.columns] == [c for c in nodal.columns]
    np.testing.assert_allclose(full.data, nodal.data, rtol=1e-8, atol=1e-12)
    np.testing.assert_allclose(full.ks['beam'][0], nodal.ks['beam'][0], rtol=1e-8)


def test_tracked_basis_is_continuous_in_the_design_through_a_degenerate_cluster():
    """The rod's fourfold cluster: the eigensolver's modes jump under a 1e-5 design step, the
    tracked basis moves by O(step)."""
    scene = load_scene(reduced_data('slider_crank'))
    d = scene.start.copy()
    step = 1e-5 * d[0]
    base = scene.reduction_basis('rod', d).Phi
    up = d.copy()
    up[0] += step
    moved = scene.reduction_basis('rod', up).Phi
    assert np.max(np.abs(moved - base)) / step < 1e3 * np.max(np.abs(base))


def ddm_against_central_differences(scene, x0, **run):
    """{(design variable, response group): (max |FD|, max |DDM − FD| / max |FD|)} of one run of `scene` at
    design x0 (`simulate_with_sensitivities(..., **run)`): DDM against central differences of the whole run,
    δ = 1e-5 d_j, every design variable, the response groups of test_sensitivity.py."""
    res = simulate_with_sensitivities(scene, x0, **run)
    _, node_cols = response_groups(res, scene)
    none = np.zeros((0, len(x0)))
    errors = {}
    for j, var in enumerate(scene.design):
        delta = 1e-5 * x0[j]
        at = [response_groups(simulate_with_sensitivities(scene, x0 + s * delta * np.eye(len(x0))[j], none, **run),
                              scene)[0] for s in (1, -1)]
        dd = tangent_groups(res, node_cols, j)
        for g in at[0]:
            fd = (at[0][g] - at[1][g]) / (2.0 * delta)
            scale = np.max(np.abs(fd))
            errors[(var.name, g)] = scale, np.max(np.abs(dd[g] - fd)) / scale if scale > 0.0 else np.inf
    return errors


@pytest.mark.parametrize('name', ['flexible_pendulum', 'flexible_pendulum+load', 'slider_crank'])
def test_direct_differentiation_of_the_reduced_body_matches_central_differences(name):
    """As test_sensitivity.py: δ = 1e-5 d, every design variable, nodes, KS per body and mass; the loaded
    pendulum through its static load modes (a force and an output at interior nodes of the nodal mesh)."""
    scene = load_scene(reduced_data(name))
    errors = ddm_against_central_differences(scene, scene.start, end_time=T_END, step_size=H)
    assert all(scale > 0.0 for scale, _ in errors.values()), [k for k, (s, _) in errors.items() if s == 0.0]
    assert max(e for _, e in errors.values()) < 1e-6, errors


def test_tracking_to_an_orthogonal_reference_is_refused():
    """A reference subspace M-orthogonal to the kept one (the next modes): the polar factor is
    undefined and the basis is refused, not returned with arbitrary signs."""
    scene = load_scene(reduced_data('flexible_pendulum'))
    inv = load_scene(scene_data('flexible_pendulum')).body_invariants('beam')
    boundary = scene.reduction_basis('beam').boundary
    next_modes = craig_bampton(inv.K, inv.Mff, boundary, 8).modes[:, 4:]
    with pytest.raises(ReductionError, match="mode tracking is lost"):
        craig_bampton(inv.K, inv.Mff, boundary, 4, reference=next_modes)
    same = craig_bampton(inv.K, inv.Mff, boundary, 4, reference=scene.reduction_basis('beam').modes)
    np.testing.assert_allclose(same.Phi, scene.reduction_basis('beam').Phi, atol=1e-12)


# ------------------------------------------------------------------------------------ geometric stiffening
def spin_up_data(modes=None):
    """The spin-up beam (geometric stiffening on) spun up faster (Ω = 4 rad/s in T = 4 s) so that 1 s
    carries a tip deflection of 0.66 m and a centrifugal stiffening of about 1 % (Ω(1 s) = 0.36 rad/s);
    with `modes` its beam Craig–Bampton reduced (interface: the tip)."""
    d = scene_data('spin_up_beam')
    d['joints'][0]['angle'] = {'type': 'spin_up', 'omega': 4.0, 'T': 4.0}
    if modes is not None:
        d['bodies']['beam']['reduction'] = {'method': 'craig_bampton', 'modes': modes}
    return d


SPIN_END, SPIN_H = 1.0, 5e-3


def test_reduced_geometric_stiffening_with_every_mode_is_the_nodal_one():
    """Φ_eᵀK_G,eΦ_e and ā_e = Φ_eᵀa_e with a basis spanning all 57 interior modes (the tip output keeps its
    3 translations): the nodal run."""
    nodal, full = (simulate_with_sensitivities(load_scene(spin_up_data(m)), seeds=np.zeros((0, 1)),
                                               end_time=SPIN_END, step_size=SPIN_H) for m in (None, 57))
    np.testing.assert_allclose(full.data, nodal.data, rtol=1e-7, atol=1e-10 * np.abs(nodal.data).max())


def test_direct_differentiation_of_the_reduced_stiffened_beam_matches_central_differences():
    """DDM of the reduced spin-up beam with geometric stiffening (10 modes) against central differences
    of the whole run (δ = 1e-5 d): the pseudo-load carries both parts of the bilinear force
    N_e(ā_e) K̄_G,e η, the basis moving K̄_G,e with the design (without dK̄_G the KS is 2e-3 off)."""
    scene = load_scene(spin_up_data(10))
    res = simulate_with_sensitivities(scene, end_time=SPIN_END, step_size=SPIN_H)
    _, node_cols = response_groups(res, scene)
    x0, delta = scene.start, 1e-5 * scene.start[0]
    at = [response_groups(simulate_with_sensitivities(scene, x0 + s * delta, np.zeros((0, 1)), end_time=SPIN_END,
                                                      step_size=SPIN_H), scene)[0] for s in (1, -1)]
    dd = tangent_groups(res, node_cols, 0)
    worst = {}
    for g in at[0]:
        fd = (at[0][g] - at[1][g]) / (2.0 * delta)
        assert np.max(np.abs(fd)) > 0.0, g
        worst[g] = np.max(np.abs(dd[g] - fd)) / np.max(np.abs(fd))
    assert max(worst.values()) < 1e-6, worst


# ------------------------------------------------------------------------------------ optimiser option
#: counts the coarse weir accepts at its start and at test_optimize's moved design (no cluster cut at either)
WEIR_MODES = {'trash_rack': 11, 'cleaning_rack': 12}


@pytest.mark.parametrize('value, message', [
    ('rod=3', r"--reduction: 'rod' is not a flexible body of 'tyrolean_weir_coarse' \(flexible: trash_rack, "
              r"cleaning_rack\)"),
    ('trash_rack=49', r"bodies\.trash_rack\.reduction\.modes: modes = 49: the body has 48 fixed-interface modes .*"
                      r"choose 0 to 48"),
])
def test_the_optimiser_refuses_a_reduction_the_scene_does_not_have(value, message, tmp_path, capsys):
    from driver.cli import main
    assert main(['optimize', 'tyrolean_weir_coarse', '--reduction', value, '--out', str(tmp_path)]) == 2
    assert re.search(message, capsys.readouterr().err)


@pytest.mark.parametrize('value', ['trash_rack', 'trash_rack=-1', 'trash_rack=2.5', 'trash_rack=4,trash_rack=5'])
def test_the_optimiser_refuses_a_malformed_reduction(value, capsys):
    from driver.cli import main
    with pytest.raises(SystemExit) as stop:
        main(['optimize', 'tyrolean_weir_coarse', '--reduction', value])
    assert stop.value.code == 2
    assert 'argument --reduction' in capsys.readouterr().err


def test_the_reduced_coupled_evaluation_has_the_derivatives_of_what_it_evaluates(tmp_path):
    """`optimize --reduction`'s scene through the optimiser's coupled path (both FMUs and the master),
    0.2 s: the scene file written carries the reductions, and the DDM gradients of the mass and of
    the KS of every element equal central differences of the coupled evaluation (δ = 2e-6 d_j, as
    tests/test_optimize.py) for a trash-rack and a cleaning-rack variable, at a design moved off
    the start (the mode tracking is exercised)."""
    from driver.evaluators import CoupledEvaluator
    from driver.optimize import reduced_scene
    from test_optimize import COARSE, TIGHT_HYDRAULICS, TIGHT_MECHANISM, moved_design
    scene = reduced_scene(load_scene(COARSE), WEIR_MODES, tmp_path)
    assert scene.source == tmp_path / 'tyrolean_weir_coarse_reduced.toml'
    assert {n: b.reduction.modes for n, b in scene.bodies.items() if b.reduction} == WEIR_MODES
    ev = CoupledEvaluator(scene, 100e6, 100.0, TIGHT_MECHANISM, TIGHT_HYDRAULICS, end_time=0.2)
    d0 = moved_design(scene)
    nominal = ev(d0)
    names = [v.name for v in scene.design]
    worst = {}
    for name in ('tr_cross_h', 'cr_tine_h'):
        delta, p = 2e-6, d0 * np.eye(len(d0))[names.index(name)]
        plus, minus = ev(d0 + delta * p, directions=False), ev(d0 - delta * p, directions=False)
        for key, dd, fd in (('mass', nominal.mass_grad @ p, (plus.mass - minus.mass) / (2 * delta)),
                            ('ks', nominal.ks_grad @ p, (plus.ks - minus.ks) / (2 * delta))):
            assert np.abs(fd).max() > 0.0, (name, key)
            worst[(name, key)] = np.abs(dd - fd).max() / np.abs(fd).max()
    assert max(worst.values()) <= 1e-6, worst


def test_direct_differentiation_of_the_reduced_stand_alone_weir_matches_central_differences():
    """The shipped weir stand-alone (servo drive of tests/test_weir_model.py), both racks reduced to 10 modes
    with interfaces at the joints, the actuator ends and the debris loads only, 0.7 s (the debris loads ramp
    from 0.5 s): DDM of the tine-tip outputs, the KS of both bodies and the mass against central differences
    of the whole run (δ = 1e-5 d) for every design variable, at test_optimize's design moved off the start
    (the start has walls at their lower bound; the mode tracking is exercised).  At h = 20 ms (the scene's
    converged coupled step is 2.5 ms: the derivatives are those of whatever step runs, and 20 ms keeps the 17
    runs at 35 steps each), from the scene's static start."""
    from test_optimize import moved_design
    from test_weir_model import DEFAULT, W
    data = W.standalone(W.load_data(DEFAULT))
    for body in ('trash_rack', 'cleaning_rack'):
        data['bodies'][body]['reduction'] = {'method': 'craig_bampton', 'modes': 10}
    scene = load_scene(data)
    errors = ddm_against_central_differences(scene, moved_design(scene), end_time=0.7, step_size=0.02)
    errors = {k: e for k, (scale, e) in errors.items() if scale > 0.0}
    assert len(errors) >= 3 * len(scene.design), sorted(errors)      # nodes, mass and at least one KS each
    assert max(errors.values()) < 1e-6, errors
