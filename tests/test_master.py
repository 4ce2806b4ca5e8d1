"""Master algorithm: FMU run = in-process run; coupled sensitivities against central finite differences
of the whole co-simulation through the FMUs (every design variable of lever_cylinder, Gauss–Seidel
and Jacobi, plain and stabilised, Gauss–Seidel with two correction passes per step: every run computes
its own interface-Jacobian gains, as a user's run does, and the gains' tangents travel with them); the
coupling error against the reference coupling at the same step is first order in H (theory, on a smooth
problem); an FMU's Discard stops the master."""
from pathlib import Path

import numpy as np
import pytest

from driver.fmu_slave import open_pair
from driver.fmus import build_pair
from driver.fmu_slave import CoSimulationError
from driver.library_slaves import LibraryHydraulic, LibraryMechanism
from driver.master import cosimulate
from driver.monolithic import monolithic
from flexmbs.cosim import MechanismStepper
from flexmbs.scene import load_scene
from hydraulics.circuit import CircuitParameters
from hydraulics.cylinder import HydraulicCylinder

ROOT = Path(__file__).resolve().parents[1]          # the checkout

H, T, K = 4e-3, 0.04, 3
TIGHT = dict(mechanism={'solver.newton_tol': 1e-14}, hydraulics={'newton_tolerance': 1e-13})


@pytest.fixture(scope='module')
def pair():
    return build_pair(ROOT / 'models' / 'lever_cylinder.toml')


@pytest.fixture(scope='module')
def scene():
    return load_scene(ROOT / 'models' / 'lever_cylinder.toml')


def fmu_run(pair, k, design=None, scheme='gauss-seidel', stabilise=True, step=H, corrections=0):
    start = dict(TIGHT['mechanism'], **{f'design.{n}': v for n, v in (design or {}).items()})
    mechanism, hydraulics = open_pair(*pair, k, start, TIGHT['hydraulics'])
    try:
        res = cosimulate(mechanism, hydraulics, step, T, k, scheme=scheme, stabilise=stabilise,
                         corrections=corrections)
        names = [f'ks_lever[{e}]' for e in range(6)]
        tangents = [[f'ks_lever_tangent[{e},{i}]' for e in range(6)] for i in range(k)]
        res.ks = mechanism.read(names)
        res.ks_tangent = np.array([mechanism.read(t) for t in tangents]).reshape(k, 6)
    finally:
        mechanism.close()
        hydraulics.close()
    return res


def responses(r):
    return {'stroke': r.stroke, 'velocity': r.velocity, 'force': r.force, 'ks': r.ks}


@pytest.mark.parametrize('corrections', [0, 2])
def test_fmu_master_equals_in_process_coupling(pair, scene, corrections):
    """The same algorithm on the FMUs and on the libraries; with corrections, the FMUs' get/set FMU state
    restore the step's start exactly."""
    fmu = fmu_run(pair, K, corrections=corrections)
    m = MechanismStepper(scene, solver={'newton_tol': 1e-14})
    c = HydraulicCylinder(CircuitParameters(newton_tolerance=1e-13), K)
    lib = cosimulate(LibraryMechanism(m), LibraryHydraulic(c), H, T, K, stabilise=True, corrections=corrections)
    assert np.all(lib.passes[1:] == 1 + corrections)
    for a, b in ((fmu.stroke, lib.stroke), (fmu.force, lib.force),
                 (fmu.stroke_tangent, lib.stroke_tangent), (fmu.force_tangent, lib.force_tangent)):
        np.testing.assert_allclose(a, b, rtol=0, atol=1e-10 * np.abs(b).max())


@pytest.mark.parametrize('scheme, stabilise, step, corrections',
                         [('gauss-seidel', True, H, 0), ('gauss-seidel', False, H, 0), ('gauss-seidel', True, H, 2),
                          ('jacobi', True, H, 0), ('jacobi', False, H / 2, 0)])
def test_coupled_sensitivities_match_central_differences(pair, scene, scheme, stabilise, step, corrections):
    """Each response history against (r(d + δ e_j) − r(d − δ e_j)) / 2δ, δ = 1e-5 d_j, of runs that
    compute their own gains; error relative to max |FD|.  FD noise floor measured in process: the
    differences at δ = 1e-5, 3e-6, 1e-6 d_j agree with the tangents to 2e-9 … 2.5e-7, except plain
    Jacobi at H = 4 ms, the edge of its stability (force jumps of 50 kN per step), where the
    round-off of the runs is amplified to 1e-5 at δ = 3e-6 d_j: plain Jacobi is checked at 2 ms."""
    nominal = fmu_run(pair, K, scheme=scheme, stabilise=stabilise, step=step, corrections=corrections)
    worst = {}
    tangents = {'stroke': nominal.stroke_tangent, 'velocity': nominal.velocity_tangent,
                'force': nominal.force_tangent, 'ks': nominal.ks_tangent.T}
    for j, var in enumerate(scene.design):
        delta = 1e-5 * var.start
        plus = responses(fmu_run(pair, 0, {var.name: var.start + delta}, scheme, stabilise, step, corrections))
        minus = responses(fmu_run(pair, 0, {var.name: var.start - delta}, scheme, stabilise, step, corrections))
        for key in plus:
            fd = (plus[key] - minus[key]) / (2 * delta)
            assert np.abs(fd).max() > 0.0, (var.name, key)
            worst[(var.name, key)] = np.abs(tangents[key][..., j] - fd).max() / np.abs(fd).max()
    print(scheme, 'stabilised' if stabilise else 'plain', f'{corrections} corrections', 'worst relative sensitivity error',
          max(worst.values()), max(worst, key=worst.get))
    assert max(worst.values()) <= 1e-6, worst


def smooth_opening(t, duration=0.05):
    """Valve command u(t) = (1 − cos(π t / duration)) / 2 up to `duration` [s], then 1 [-]: C1 at both ends."""
    return 0.5 * (1.0 - np.cos(np.pi * min(t / duration, 1.0)))


def test_corrected_coupling_converges_to_the_coupled_model_at_first_order(scene):
    """The default coupling (stabilised Gauss–Seidel, 2 corrections) converges to the coupled models, not to
    its own step: its stroke against a fine reference (`monolithic`, every step corrected to 1e-3 N, at
    H = h = 0.25 ms), with the mechanism step h = 0.25 ms fixed (the coupling error alone) and the hydraulic
    substeps H/4.  Theory: a corrected step meets the hydraulic force at its end, and the force history in
    between is the law plus the drift ramp, O(H²) per step off, O(H) over T/H steps.  Measured on a smooth
    problem (the valve opens along a C1 ramp; no Coulomb friction, whose tanh with a 1 mm/s velocity scale
    switches inside one step) at H = 4, 2, 1 ms: local orders log2(e(2H)/e(H)) of 1.14 and 1.23, and the
    error within 15 % of the reference coupling's at the same H (6.0e-5, 2.7e-5, 1.2e-5 m against 5.4e-5,
    2.6e-5, 1.1e-5 m)."""
    T_end, fine_step = 0.096, 2.5e-4
    parameters = CircuitParameters(coulomb_friction=0.0)
    new = lambda: (LibraryMechanism(MechanismStepper(scene, seeds=np.zeros((0, 3)), solver={'step_size': fine_step})),
                   LibraryHydraulic(HydraulicCylinder(parameters, 0)))
    fine = monolithic(*new(), fine_step, T_end, smooth_opening, tolerance=1e-3)
    steps, errors, reference_errors = [4e-3, 2e-3, 1e-3], [], []
    for step in steps:
        rows = np.round(np.arange(round(T_end / step) + 1) * step / fine_step).astype(int)
        run = cosimulate(*new(), step, T_end, 0, smooth_opening, corrections=2)
        reference = monolithic(*new(), step, T_end, smooth_opening, tolerance=1e-3)
        errors.append(np.abs(run.stroke - fine.stroke[rows]).max())
        reference_errors.append(np.abs(reference.stroke - fine.stroke[rows]).max())
    orders = np.log2(np.array(errors[:-1]) / errors[1:])
    print('stroke errors [m]', errors, 'reference coupling', reference_errors, 'local orders', orders)
    assert np.all((orders > 0.8) & (orders < 1.6)), orders
    assert np.all(np.array(errors) <= 1.15 * np.array(reference_errors))


def test_discard_stops_the_master_naming_the_fmu_time_and_log(pair):
    mechanism, hydraulics = open_pair(*pair, 0, None, {'max_newton_iterations': 1})
    with pytest.raises(CoSimulationError) as err:
        cosimulate(mechanism, hydraulics, H, T, 0, stabilise=True)
    message = str(err.value)
    assert "FMU 'hydraulics': fmi2DoStep returned Discard at t = " in message and 'rejected' in message
    mechanism.close()
    hydraulics.close()


def test_the_master_and_its_fmu_slaves_import_nothing_from_the_engine_or_the_circuit():
    """driver/master.py and driver/fmu_slave.py (the master on FMUs) import no module of flexmbs or hydraulics,
    at the top or inside a function (read with ast): the step count and the progress reports are fmu_common's."""
    import ast
    for name in ('master.py', 'fmu_slave.py'):
        tree = ast.parse((ROOT / 'driver' / name).read_text())
        imported = [a.name for node in ast.walk(tree) if isinstance(node, ast.Import) for a in node.names]
        imported += [node.module for node in ast.walk(tree) if isinstance(node, ast.ImportFrom) and node.module]
        assert not [m for m in imported if m.split('.')[0] in ('flexmbs', 'hydraulics')], (name, imported)
        assert 'fmu_common.progress' in imported, (name, imported)
