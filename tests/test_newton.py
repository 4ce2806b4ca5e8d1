"""The Newton corrector of the generalized-α stepper (integrator.py).

* the first Newton iterate is the predictor z⁰ = (1 − ρ∞) z_n + ρ∞ z_{n−1} (z⁰ = z_0 on the first step);
* a kept matrix that makes the correction grow is refreshed at the current iterate: the step
  does not start again from the predictor;
* with design tangents no Jacobian is evaluated besides the Newton iterations, and every step
  ends on a fresh iteration at a point within tol of the result (the matrix of the tangent solve);
* a restored state continues the run bit-identically, the tangents too;
* the compiled iterations with a kept matrix (`kernels.modified_newton`, its own LU substitution) take
  the steps of the Python iterations (System.residual and LAPACK getrs) to round-off.
"""
import tomllib
from pathlib import Path

import numpy as np

from flexmbs.integrator import DesignTangents
from flexmbs.scene import load_scene
from flexmbs.sensitivity import DesignPartials
from flexmbs.simulation import new_stepper

MODELS = Path(__file__).resolve().parents[1] / 'models'


class RecordingSystem:
    """A System that records the z of every residual-only and every Jacobian evaluation.  It offers no
    records for the compiled iterations (`System.residual_records`), so every iteration goes through
    `residual` or `evaluate` (the same rule, `kernels.newton_verdict`; the compiled iterations are
    compared with these in `test_compiled_iterations_take_the_steps_of_the_python_ones`)."""

    def __init__(self, system):
        self._system, self.calls = system, []

    def __getattr__(self, name):
        return getattr(self._system, name)

    def residual_records(self, t):
        return None

    def residual(self, t, q, qd, z):
        self.calls.append(('residual', z.copy()))
        return self._system.residual(t, q, qd, z)

    def evaluate(self, t, q, qd, z):
        self.calls.append(('jacobian', z.copy()))
        return self._system.evaluate(t, q, qd, z)


def scaled_distance(a, b, n):
    """The stepper's scaled norm of a − b: max over the q̈ and λ parts of max|Δ| / (1 + max|b|)."""
    d = np.abs(a - b)
    return max(d[:n].max() / (1.0 + np.abs(b[:n]).max()),
               d[n:].max(initial=0.0) / (1.0 + np.abs(b[n:]).max(initial=0.0)))


def recorded_stepper(name, with_tangents=True, newton_tol=None):
    """A shipped scene's stepper on a RecordingSystem, with design tangents in all directions."""
    with (MODELS / f'{name}.toml').open('rb') as fh:
        data = tomllib.load(fh)
    if newton_tol is not None:
        data['solver']['newton_tol'] = newton_tol
    scene = load_scene(data)
    built = scene.build()
    rec = RecordingSystem(built.system)
    built.system = rec
    tangents = None
    if with_tangents:
        partials = DesignPartials(scene, built.design_values)
        tangents = DesignTangents(partials.seeded(built, np.eye(len(built.design))), built.inputs)
    return new_stepper(built, built.solver['step_size'], tangents).initialize(), rec


def test_tangent_steps_start_from_the_predictor_and_need_no_jacobian_beyond_the_newton_iterations():
    st, rec = recorded_stepper('flexible_pendulum')
    n = st.sys.n
    z_previous = None
    for _ in range(40):
        z_n = np.concatenate([st.qdd, st.lam])
        rec.calls.clear()
        iterations = st.newton_iterations
        st.step()
        predictor = z_n if z_previous is None else (1.0 - st.rho_inf) * z_n + st.rho_inf * z_previous
        np.testing.assert_array_equal(rec.calls[0][1], predictor)
        z_previous = z_n
        assert len(rec.calls) == st.newton_iterations - iterations     # no extra evaluation
        kind, z_matrix = rec.calls[-1]
        assert kind == 'jacobian'                                      # the last iteration is fresh
        assert scaled_distance(z_matrix, np.concatenate([st.qdd, st.lam]), n) <= st.tol


def test_restored_state_continues_bit_identically_with_tangents():
    st, _ = recorded_stepper('flexible_pendulum')
    for _ in range(15):
        st.step()
    saved = st.get_state()
    for _ in range(15):
        st.step()
    first = st.q.copy(), st.lam.copy(), st.tangents.dq.copy(), st.newton_iterations
    st.set_state(saved)
    for _ in range(15):
        st.step()
    for a, b in zip(first, (st.q, st.lam, st.tangents.dq, st.newton_iterations)):
        np.testing.assert_array_equal(a, b)


def test_a_growing_correction_refreshes_the_matrix_without_restarting_from_the_predictor():
    """At newton_tol = 1e-14 the slider-crank's corrections grow at the round-off floor (1e-14 to
    3e-14) under a kept matrix; the step goes on from its iterate with a fresh matrix."""
    st, rec = recorded_stepper('slider_crank', with_tangents=False, newton_tol=1e-14)
    grown = 0
    for _ in range(20):
        rec.calls.clear()
        st.step()
        first = rec.calls[0][1]
        assert not any(np.array_equal(z, first) for _, z in rec.calls[1:])
        grown += any(kind == 'jacobian' for kind, _ in rec.calls[1:])
    assert grown > 0                       # the case occurred: fresh matrices within steps


def test_dense_and_sparse_factorisations_give_the_same_steps_and_tangents():
    """The dense path calls LAPACK getrf/getrs itself and solves all directions in one call; SuperLU
    (dense_limit = 0) is the independent reference."""
    runs = []
    for dense_limit in (250, 0):
        st, _ = recorded_stepper('slider_crank')
        st.dense = st.sys.N <= dense_limit
        st.initialize()
        for _ in range(20):
            st.step()
        runs.append((st.q.copy(), st.lam.copy(), st.tangents.dq.copy(), st.tangents.dlam.copy()))
    assert runs[0][0].shape == runs[1][0].shape
    for dense, sparse in zip(*runs):
        assert np.max(np.abs(dense - sparse)) <= 1e-9 * np.max(np.abs(sparse))


def test_compiled_iterations_take_the_steps_of_the_python_ones():
    """The weir with tangents (dense, N = 245) and the slider-crank without: the same Newton iterations in
    every step and the same states, tangents included, to round-off amplified by the Newton tolerance."""
    for name, with_tangents in (('tyrolean_weir', True), ('slider_crank', False)):
        runs = []
        for compiled in (True, False):
            st, rec = recorded_stepper(name, with_tangents)
            if compiled:
                rec.residual_records = rec._system.residual_records
            counts = []
            for _ in range(25):
                before = st.newton_iterations
                st.step()
                counts.append(st.newton_iterations - before)
            runs.append((counts, st.q.copy(), st.lam.copy(),
                         st.tangents.dq.copy() if with_tangents else np.zeros(1), len(rec.calls)))
        (c_counts, *c_arrays, c_calls), (p_counts, *p_arrays, p_calls) = runs
        assert c_counts == p_counts and sum(c_counts) > 2 * 25
        assert c_calls < p_calls                        # the compiled run did iterate without `residual`
        for a, b in zip(c_arrays, p_arrays):
            assert np.max(np.abs(a - b)) <= 1e-9 * np.max(np.abs(b)), name
