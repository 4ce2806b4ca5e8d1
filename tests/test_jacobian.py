"""The analytic Newton Jacobian equals the exact derivative of the residual.

References: complex-step differentiation of the whole residual (exact to round-off,
since the residual is real-analytic) and central finite differences.  The model
mixes every residual term: a curved flexible beam under gravity with Rayleigh
damping on a driven revolute, a rigid body on a spherical joint at its tip, a
prismatic joint, a point force, a torque and a spring–damper–actuator.
"""
import numpy as np
import pytest

from flexmbs.fe.mesh import BeamMesh, Material
from flexmbs.fe.sections import make_section
from flexmbs.functions import Sine
from flexmbs.compiled import kernels
from flexmbs.model import Model, euler_parameters


def mixed_model():
    ne, L = 4, 1.0
    x = np.linspace(0.0, L, ne + 1)
    nodes = np.column_stack([x, 0.05 * x ** 2, 0.02 * x])
    els = np.column_stack([np.arange(ne), np.arange(1, ne + 1)])
    sec = make_section('rectangle', b=0.02, h=0.01)
    mat = Material('steel', 2.1e9, 0.8e9, 7850.0)
    mesh = BeamMesh(nodes, els, [sec] * ne, [mat] * ne, np.tile([0.0, 0.0, 1.0], (ne, 1)))
    m = Model(gravity=(0.3, 0.2, -9.81), baumgarte=(7.0, 9.0))
    m.add_flexible_body('beam', mesh, reference_node=0, orientation=euler_parameters((1, 1, 0), 0.3),
                        rayleigh=(0.1, 1e-3), geometric_stiffening=True)
    m.add_revolute('pin', 'ground', 'beam', (0, 0, 0), (0, 1, 0), angle=Sine(amplitude=0.2, frequency=1.0))
    A0, R0 = kernels.rotation_homogeneous(m.placed['beam'].p0), m.placed['beam'].R0
    tip, mid = R0 + A0 @ nodes[-1], R0 + A0 @ nodes[2]
    m.add_rigid_body('mass', 1.0, np.diag([0.01, 0.02, 0.03]), com=(0.01, 0.02, 0.0), position=tip,
                     orientation=euler_parameters((0, 0, 1), 0.4))
    m.add_spherical('tip', 'beam', 'mass', tip)
    m.add_rigid_body('slider', 0.5, np.diag([1e-3, 1e-3, 1e-3]), position=(0.0, 1.0, 0.0))
    m.add_prismatic('guide', 'ground', (0.0, 1.0, 0.0), 'slider', (0.0, 1.0, 0.0), (1, 0, 0))
    m.add_actuator('cyl', 'slider', (0.0, 1.0, 0.0), 'beam', mid, stiffness=50.0, damping=3.0,
                   force=Sine(amplitude=5.0, frequency=2.0))
    m.add_point_force('push', 'beam', mid, [Sine(amplitude=1.0, frequency=1.0), Sine(amplitude=0.5, frequency=3.0),
                                            Sine(amplitude=0.2, frequency=2.0)])
    m.add_torque('twist', 'mass', [Sine(amplitude=0.1, frequency=1.0)] * 3)
    return m.build()


@pytest.fixture(scope='module')
def state():
    system, q0, qd0 = mixed_model()
    rng = np.random.default_rng(1)
    q = q0 + 0.01 * rng.standard_normal(system.n)
    qd = 0.3 * rng.standard_normal(system.n)
    z = rng.standard_normal(system.N)
    system.evaluate(0.137, q, qd, z)
    return system, q, qd, z


def _perturbed_residual(system, args, kind, i, step):
    a = [np.array(x, dtype=complex if isinstance(step, complex) else float) for x in args]
    a[('q', 'qd', 'z').index(kind)][i] += step
    return system.residual(0.137, *a)


@pytest.mark.parametrize('kind', ['q', 'qd', 'z'])
def test_jacobian_matches_complex_step(state, kind):
    system, q, qd, z = state
    J = system.jacobian_dense(kind)
    h = 1e-30
    Jc = np.column_stack([_perturbed_residual(system, (q, qd, z), kind, i, 1j * h).imag / h
                          for i in range(J.shape[1])])
    scale = np.max(np.abs(Jc), axis=1, keepdims=True) + 1e-12 * np.max(np.abs(Jc))
    assert np.max(np.abs(J - Jc) / scale) < 1e-9


@pytest.mark.parametrize('kind', ['q', 'qd', 'z'])
def test_jacobian_matches_central_differences(state, kind):
    system, q, qd, z = state
    J = system.jacobian_dense(kind)
    h = 1e-5
    Jf = np.column_stack([(_perturbed_residual(system, (q, qd, z), kind, i, h)
                           - _perturbed_residual(system, (q, qd, z), kind, i, -h)) / (2 * h)
                          for i in range(J.shape[1])])
    assert np.max(np.abs(J - Jf)) / np.max(np.abs(Jf)) < 1e-6
