"""The sparse (SuperLU) path of the generalized-α stepper, taken above `dense_limit` unknowns (250
by default; no shipped scene is that large): forced with dense_limit = 0 on the slider crank, its
values and direct-differentiation tangents equal the dense LU path's to the Newton tolerance."""
import numpy as np

from flexmbs.integrator import DesignTangents, GeneralizedAlpha
from flexmbs.scene import load_scene
from flexmbs.sensitivity import DesignPartials

from test_simulate_cli import ROOT

STEPS = 60


def run(dense_limit):
    scene = load_scene(ROOT / 'models' / 'slider_crank.toml')
    built = scene.build()
    seeds = np.eye(len(built.design))
    tangents = DesignTangents(DesignPartials(scene, built.design_values).seeded(built, seeds), built.inputs)
    s = built.solver
    stepper = GeneralizedAlpha(built.system, built.q0, built.qd0, s['step_size'], rho_inf=s['rho_inf'], tol=1e-13,
                               dense_limit=dense_limit, tangents=tangents)
    stepper.initialize()
    q, dq = [], []
    for _ in range(STEPS):
        stepper.step()
        q.append(stepper.q.copy())
        dq.append(stepper.tangents.dq.copy())
    return stepper, np.array(q), np.array(dq)


def test_sparse_path_equals_the_dense_path_values_and_tangents():
    dense, q_dense, dq_dense = run(250)
    sparse, q_sparse, dq_sparse = run(0)
    assert dense.dense and not sparse.dense
    assert np.ptp(q_dense, axis=0).max() > 1e-3 and np.abs(dq_dense).max() > 0.0   # it moves
    np.testing.assert_allclose(q_sparse, q_dense, rtol=0, atol=1e-10 * np.abs(q_dense).max())
    np.testing.assert_allclose(dq_sparse, dq_dense, rtol=0, atol=1e-8 * np.abs(dq_dense).max())
