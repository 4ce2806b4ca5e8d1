"""Tyrolean weir scenes (models/tyrolean_weir*.toml): loading, size, mass by hand, and a
stand-alone cleaning cycle of the coarse variant (motion, load path, stress level).

The stand-alone drive (a stroke servo on the cylinder actuator, replacing the hydraulic
FMU) comes from benchmarks/weir_mesh_convergence.py, so that the benchmark and the tests
run the very same cycle.  See docs/weir_model.md.
"""
import ctypes
import importlib.util
import math
from pathlib import Path

import numpy as np
import pytest

from flexmbs.scene import load_scene
from flexmbs.sensitivity import simulate_with_sensitivities
from flexmbs.simulation import simulate

#: the module's tests share an expensive fixture: one worker runs them all (pytest -n 2 --dist loadgroup)
pytestmark = pytest.mark.xdist_group('weir_cycle')

ROOT = Path(__file__).resolve().parent.parent
MODELS = ROOT / 'models'
DEFAULT, COARSE = MODELS / 'tyrolean_weir.toml', MODELS / 'tyrolean_weir_coarse.toml'
LIMIT = 100e6           # Pa
RETRACTED = 0.790       # m, cylinder eye-to-eye length at stroke 0 (free_length)


def _load_benchmark():
    spec = importlib.util.spec_from_file_location('weir_mesh_convergence',
                                                  ROOT / 'benchmarks' / 'weir_mesh_convergence.py')
    mod = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(mod)
    return mod


W = _load_benchmark()


def _single_blas_thread():
    """One OpenBLAS thread: numpy may already be imported by other test modules, so the
    environment variable is too late; multi-threaded LU of these small (N ~ 200) matrices
    on a loaded 2-core machine costs ~0.3 s instead of ~0.5 ms."""
    try:
        maps = Path('/proc/self/maps').read_text()
    except OSError:
        return
    libs = {line.split()[-1] for line in maps.splitlines() if 'openblas' in line.lower() and '.so' in line}
    for path in libs:
        try:
            lib = ctypes.CDLL(path)
        except OSError:
            continue
        for sym in ('scipy_openblas_set_num_threads64_', 'openblas_set_num_threads64_',
                    'openblas_set_num_threads', 'scipy_openblas_set_num_threads'):
            fn = getattr(lib, sym, None)
            if fn is not None:
                fn(1)


_single_blas_thread()


# ----------------------------------------------------------------------------- hand calculations
def _area(kind, b, h, t=None):
    """Cross-section area by hand [m^2]: solid rectangle b h, RHS b h - (b - 2t)(h - 2t)."""
    return b * h if kind == 'rectangle' else b * h - (b - 2 * t) * (h - 2 * t)


def _hand_mass(data, design):
    """Sum of rho A L over the members of both flexible bodies, from the raw TOML data."""
    dims = {name: dict(sec) for name, sec in data['sections'].items()}
    for dv, x in zip(data['design'], design):
        dims[dv['section']][dv['dimension']] = x
    total = 0.0
    for body in data['bodies'].values():
        if body['type'] != 'flexible':
            continue
        nodes = np.array(body['nodes'])
        for m in body['members']:
            s = dims[m['section']]
            A = _area(s['kind'], s['b'], s['h'], s.get('t'))
            L = np.linalg.norm(nodes[m['to']] - nodes[m['from']])
            total += data['materials'][m['material']]['rho'] * A * L
    return total


@pytest.mark.parametrize('path', [DEFAULT, COARSE])
def test_mass_matches_hand_calculation(path):
    data = W.load_data(path)
    scene = load_scene(data)
    lower = [d.lower for d in scene.design]
    for design in (scene.start, lower):
        assert scene.structural_mass(design) == pytest.approx(_hand_mass(data, design), rel=1e-12)
    # the initial design by hand: e.g. side members RHS 100x100x4: A = 1.536e-3 m^2, 2 x 2.0 m
    assert scene.structural_mass() == pytest.approx(274.73, abs=0.01)


@pytest.mark.parametrize('path, elements, unknowns', [(DEFAULT, (14, 18), 245), (COARSE, (14, 13), 215)])
def test_scene_size_design_and_input(path, elements, unknowns):
    scene = load_scene(path)
    built = scene.build()
    assert (len(built.meshes['trash_rack'].elements), len(built.meshes['cleaning_rack'].elements)) == elements
    assert built.system.N == unknowns <= 250          # dense LU path of the integrator
    assert [d.name for d in scene.design] == ['tr_side_h', 'tr_side_t', 'tr_cross_h', 'tr_cross_t',
                                              'cr_frame_h', 'cr_frame_t', 'cr_tine_b', 'cr_tine_h']
    for d in scene.design:
        assert d.lower <= d.start <= d.upper
    assert [a.name for a in built.inputs] == ['cylinder']
    act = built.inputs[0]
    assert act.l0 == pytest.approx(RETRACTED)          # free_length = retracted length (stroke 0)
    # the initial configuration is the rest position, 10 mm above the retracted end stop
    cyl = next(f for f in scene.forces if f.name == 'cylinder')
    length0 = np.linalg.norm(cyl.kwargs['point2'] - cyl.kwargs['point1'])
    assert length0 - RETRACTED == pytest.approx(0.010, abs=1e-4)


def test_default_scene_runs_a_short_while():
    built = load_scene(W.standalone(W.load_data(DEFAULT))).build()
    r = simulate(built, end_time=0.2)
    assert r.stats['steps'] == round(0.2 / built.solver['step_size']) == 80
    assert np.all(np.isfinite(r.data))


# ----------------------------------------------------------------------------- coarse cleaning cycle
@pytest.fixture(scope='module')
def cycle():
    """One stand-alone cleaning cycle of the coarse variant, with the KS aggregates."""
    scene = load_scene(W.standalone(W.load_data(COARSE)))
    res = simulate_with_sensitivities(scene, seeds=np.zeros((0, len(scene.design))))
    names = [c[0] if isinstance(c, tuple) else c for c in res.columns]
    return res, names


def _col(res, names, name):
    return res.data[:, names.index(name)]


def _stress(res, names, body):
    return res.data[:, [i for i, n in enumerate(names) if n.startswith(f'{body}_stress.e')]]


def test_cycle_runs_to_the_end(cycle):
    res, names = cycle
    assert res.times[-1] == pytest.approx(2.4)
    assert np.all(np.isfinite(res.data))


def _comb_angle(res, names):
    """Rotation of the comb about its hinge (0, -0.35) from the middle tine tip [rad], 0 at rest."""
    x, z = _col(res, names, 'tip_middle.x'), _col(res, names, 'tip_middle.z')
    return np.arctan2(z + 0.35, x) - math.atan2(0.23, 1.9)


def test_cleaning_rack_rotates_through_its_working_angle(cycle):
    res, names = cycle
    z = _col(res, names, 'tip_middle.z')
    angle = np.degrees(_comb_angle(res, names))
    assert angle.max() == pytest.approx(12.0, abs=0.6)
    # tips below the screen top at rest: 0.12 m in the undeformed geometry, lower in the static start by the
    # sag of the comb and of its supports under the comb's weight (6.8 mm at the start design)
    assert -0.13 < z[0] < -0.12
    assert z.max() > 0.25                               # ... lifted ~0.27 m above it
    assert abs(z[-1] - z[0]) < 0.01                     # ... and back at rest after the retraction
    stroke = _col(res, names, 'cylinder.length') - RETRACTED
    assert 0.0 < stroke.min() and stroke.max() == pytest.approx(0.115, abs=0.003)
    assert np.all(_col(res, names, 'cylinder.force') < 20e3)   # well within 180 bar x A_A = 35 kN


def test_load_path_stresses_both_flexible_bodies(cycle):
    res, names = cycle
    tr, cr = _stress(res, names, 'trash_rack'), _stress(res, names, 'cleaning_rack')
    assert tr.max() > 50e6 and cr.max() > 50e6
    # the debris and the lifting raise the stress of both bodies together: at the most loaded
    # instant of the cleaning rack the trash rack carries the cylinder and hinge reactions
    i = np.argmax(cr.max(axis=1))
    assert tr[i].max() > 0.7 * tr.max()
    hinge = np.abs(res.data[:, [names.index(f'hinge_left.lambda{k}') for k in range(3)]])
    assert hinge.max() > 1e3                            # kN-level bearing force at the hinge


def test_stresses_of_the_expected_order_at_the_initial_design(cycle):
    res, names = cycle
    for body in ('trash_rack', 'cleaning_rack'):
        peak = _stress(res, names, body).max(axis=0)
        ks = res.ks[body][0] * LIMIT
        # candidates for active constraints near and above the limit (the level of the tine
        # roots against a hand calculation: test_tine_root_stress_...) ...
        assert np.sum(ks > 0.9 * LIMIT) >= 2
        # ... and elements well below it (the coarse comb has one element per tine, so its
        # least loaded elements are the outer back-beam spans at ~75 MPa)
        assert np.sum(ks < 0.8 * LIMIT) >= 2
        # KS (integral form, rho = 100) is a smooth estimate close to the peak: at most
        # ln(8 recovery points)/rho of the limit above it, and a few % below it
        assert np.all(ks <= peak + math.log(8) / 100.0 * LIMIT)
        assert np.all(ks[peak > 20e6] >= 0.9 * peak[peak > 20e6])


def test_tine_root_stress_while_carrying_the_debris_matches_the_cantilever_by_hand(cycle):
    """Each tine (flat bar b x h = 15 x 50 mm, root (0.5, y, -0.35) to tip (1.9, y, -0.12), L = 1.419 m) is
    a cantilever from the back beam: its root moment is that of the loads outboard, statically determinate,
    M = F_perp L + q_perp L^2/2 with the debris F = 500 N at the tip (full from 0.8 to 1.2 s) and the own
    weight q = rho b h g, both true-vertical, perp = the part normal to the tine at the comb angle; sigma =
    M / (b h^2 / 6).  The lift is slow (0.2 rad/s: inertia loads < 1 %); the FE value differs by the
    one-element recovery of the own-weight moment (5/12 instead of 1/2 of q L^2: -1.3 %) and the elastic
    vibration (+-2 %)."""
    res, names = cycle
    b, h, rho = 0.015, 0.05, 7850.0
    L = math.hypot(1.4, 0.23)
    gravity = np.array([3.3552176060248105, 0.0, -9.218384609909762])
    down = gravity / np.linalg.norm(gravity)
    carrying = (res.times >= 0.8) & (res.times <= 1.2)
    axis_angle = math.atan2(0.23, 1.4) + _comb_angle(res, names)[carrying]
    along = np.column_stack([np.cos(axis_angle), np.zeros_like(axis_angle), np.sin(axis_angle)]) @ down
    perp = np.sqrt(1.0 - along ** 2)
    moment = 500.0 * perp * L + rho * b * h * np.linalg.norm(gravity) * perp * L ** 2 / 2
    hand = moment / (b * h ** 2 / 6)                                              # ~122.7 MPa
    tines = _stress(res, names, 'cleaning_rack')[carrying][:, 8:13]              # elements 8-12: the tines
    assert np.all(np.abs(tines.mean(axis=0) / hand.mean() - 1.0) < 0.03)
    assert np.all(np.abs(tines / hand[:, None] - 1.0) < 0.05)
