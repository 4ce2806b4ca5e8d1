"""The force and assembly kernels against independent references.

* `kernels.actuator_kinematics`: ℓ and ℓ̇ against |y2 − y1| and e·(ẏ2 − ẏ1) of the marker jets
  in numpy; ℓ_q, ℓ̇_q against complex-step derivatives of those values with respect to q
  (and ℓ_q against ∂ℓ̇/∂q̇); `kernels.actuator_length_hessian` against the complex-step
  derivative of ℓ_q.  `Actuator.motion` (the jets of its two markers only) gives the same four results.
* `kernels.lu_solve_into` (the compiled Newton iterations' substitution on LAPACK getrf's LU) against
  numpy's solve, for a matrix that needs row interchanges;
* `kernels.scatter_add` against np.add.at; the iteration matrix of `System` (dense and sparse,
  `kernels.weighted_scatter`) against J_z + γ' J_q̇ + β' J_q from the dense Jacobians.
* The residual (`kernels.joints_and_forces` on the records packed at build) follows an actuator's k, c and
  input force changed after the build, as a co-simulation slave changes them before every step: the
  change of F is −ΔF ∂ℓ/∂q with ΔF = −Δk (ℓ − ℓ0) − Δc ℓ̇ + Δu from the numpy length and rate above.
* The typed records: a field of another dtype, layout or dimension is refused when it is packed, naming
  the field; after a run of a shipped scene with design tangents no kernel has two compiled variants whose
  argument types differ only in an array's layout or a literal value.
"""
from pathlib import Path

import numba
import numpy as np
import pytest
from numba.core import types

from flexmbs.compiled import kernels
from flexmbs.forces import Actuator
from flexmbs.scene import load_scene
from flexmbs.sensitivity import simulate_with_sensitivities
from test_jacobian import state  # noqa: F401  (the fixture: the mixed model at a random state)

MODELS = Path(__file__).resolve().parents[1] / 'models'

H = 1e-30


@pytest.fixture(scope='module')
def actuator(state):
    return next(f for f in state[0].forces if isinstance(f, Actuator))


def _length_and_rate(system, actuator, q, qd):
    """ℓ = |y2 − y1| and ℓ̇ = e·(ẏ2 − ẏ1) from the marker jets, in numpy."""
    jets = system.jets(q, qd, np.zeros(system.n, dtype=q.dtype))
    d = jets.y[actuator.i2] - jets.y[actuator.i1]
    length = np.sqrt(d @ d)
    return length, (d / length) @ (jets.yd[actuator.i2] - jets.yd[actuator.i1])


def _complex_step(f, x, idx):
    """∂f/∂x over the columns idx by complex step (idx may repeat: unused marker columns)."""
    out = np.zeros(len(idx))
    for k, i in enumerate(idx):
        xc = x.astype(complex)
        xc[i] += 1j * H
        out[k] = np.imag(f(xc)) / H
    return out


def test_actuator_kinematics_match_the_marker_jets(state, actuator):
    system, q, qd, _ = state
    length, rate, l_q, ld_q = actuator.kinematics(system.jets(q, qd, np.zeros(system.n)))
    ref_length, ref_rate = _length_and_rate(system, actuator, q, qd)
    assert length == pytest.approx(ref_length, rel=1e-14)
    assert rate == pytest.approx(ref_rate, rel=1e-13)
    cols = actuator.idx
    unique = np.array([k for k, c in enumerate(cols) if c not in cols[:k]])   # a column once, at its first place
    ref_l_q = _complex_step(lambda x: _length_and_rate(system, actuator, x, qd)[0], q, cols[unique])
    ref_ld_q = _complex_step(lambda x: _length_and_rate(system, actuator, x, qd)[1], q, cols[unique])
    ref_ld_qd = _complex_step(lambda x: _length_and_rate(system, actuator, q, x)[1], qd, cols[unique])
    summed = lambda v: np.array([v[cols == c].sum() for c in cols[unique]])    # local → global columns
    np.testing.assert_allclose(summed(l_q), ref_l_q, rtol=1e-12, atol=1e-14)
    np.testing.assert_allclose(summed(ld_q), ref_ld_q, rtol=1e-12, atol=1e-13)
    np.testing.assert_allclose(summed(l_q), ref_ld_qd, rtol=1e-12, atol=1e-14)


def test_actuator_motion_from_its_own_markers_is_its_kinematics(state, actuator):
    system, q, qd, _ = state
    qdd = np.random.default_rng(3).standard_normal(system.n)
    full = actuator.kinematics(system.jets(q, qd, qdd))
    for a, b in zip(actuator.motion(q, qd, qdd), full):
        np.testing.assert_array_equal(a, b)


def test_actuator_length_hessian_is_the_derivative_of_its_gradient(state, actuator):
    system, q, qd, _ = state
    ms, cols = system.markerset, actuator.idx
    jets = system.jets(q, qd, np.zeros(system.n))
    l_qq = kernels.actuator_length_hessian(jets.y, jets.J, jets.p, jets.ub, ms.L, ms.valid, actuator.i1, actuator.i2)
    np.testing.assert_allclose(l_qq, l_qq.T, atol=1e-13)
    unique = [k for k, c in enumerate(cols) if c not in cols[:k]]
    for a in unique:
        def gradient(x, a=a):
            _, _, l_q, _ = actuator.kinematics(system.jets(x, qd.astype(complex), np.zeros(system.n, complex)))
            return l_q[cols == cols[a]].sum()
        ref = _complex_step(gradient, q, cols[unique])
        got = np.array([l_qq[cols == cols[a]][:, cols == cols[b]].sum() for b in unique])
        np.testing.assert_allclose(got, ref, rtol=1e-10, atol=1e-12)


def test_scatter_add_equals_add_at():
    rng = np.random.default_rng(0)
    rows = rng.integers(0, 7, 40)
    values = rng.standard_normal(40)
    out, ref = np.ones(7), np.ones(7)
    kernels.scatter_add(out, rows, values)
    np.add.at(ref, rows, values)
    np.testing.assert_allclose(out, ref, rtol=1e-15)


def test_iteration_matrix_sums_the_jacobians(state):
    """S = J_z + γ' J_q̇ + β' J_q on the q̈ columns, and J_q ∇q + J_q̇ ∇q̇, from the dense Jacobians
    (`System.jacobian_dense`: a plain scatter of each Jacobian's COO data)."""
    system, q, qd, z = state                    # the fixture evaluated the Jacobians at (q, q̇, z)
    N, n = system.N, system.n
    beta_p, gamma_p = 123.0, 4.5
    Jq, Jqd = system.jacobian_dense('q'), system.jacobian_dense('qd')
    ref = system.jacobian_dense('z')
    ref[:, :n] += beta_p * Jq + gamma_p * Jqd
    dense = system.iteration_matrix(beta_p, gamma_p, dense=True)
    sparse = system.iteration_matrix(beta_p, gamma_p, dense=False).toarray()
    np.testing.assert_allclose(dense, ref, rtol=1e-14, atol=1e-12)
    np.testing.assert_allclose(sparse, ref, rtol=1e-14, atol=1e-12)
    dq, dqd = np.random.default_rng(1).standard_normal((2, 3, n))
    np.testing.assert_allclose(system.state_jacobian_times(dq, dqd), dq @ Jq.T + dqd @ Jqd.T, rtol=1e-12, atol=1e-10)


def test_residual_follows_actuator_parameters_changed_after_the_build(state, actuator):
    system, q, qd, z = state
    t = 0.137
    before = system.residual(t, q, qd, z)
    saved = actuator.k, actuator.c, actuator.input_force
    dk, dc, du = 17.0, -2.5, 40.0
    try:
        actuator.k, actuator.c, actuator.input_force = saved[0] + dk, saved[1] + dc, saved[2] + du
        after = system.residual(t, q, qd, z)
    finally:
        actuator.k, actuator.c, actuator.input_force = saved
    length, rate = _length_and_rate(system, actuator, q, qd)
    cols = np.unique(actuator.idx)               # ∂ℓ/∂q is zero on every other column
    l_q = _complex_step(lambda x: _length_and_rate(system, actuator, x, qd.astype(complex))[0], q, cols)
    expected = np.zeros(system.N)
    expected[cols] = -(-dk * (length - actuator.l0) - dc * rate + du) * l_q
    scale = np.max(np.abs(before))
    np.testing.assert_allclose(after - before, expected, rtol=0, atol=1e-12 * scale)
    np.testing.assert_array_equal(system.residual(t, q, qd, z), before)


def test_lu_substitution_solves_with_the_getrf_factors():
    from flexmbs.integrator import GETRF
    rng = np.random.default_rng(5)
    S = rng.standard_normal((40, 40))
    S[0, 0] = 0.0                                     # a zero pivot: getrf must interchange rows
    b = rng.standard_normal(40)
    lu, piv, info = GETRF(np.asfortranarray(S), overwrite_a=False)
    assert info == 0 and np.any(piv != np.arange(40))
    x = np.empty(40)
    kernels.lu_solve_into(lu, piv, b, x)
    np.testing.assert_allclose(x, np.linalg.solve(S, b), rtol=1e-10, atol=1e-12)


def test_a_record_field_of_another_type_is_refused_when_packed():
    good = dict(floats=np.zeros(3), indices=np.zeros(2, np.int64), table=np.zeros((1, kernels.BODY_COLUMNS), np.int64))
    assert kernels.pack(kernels.Bodies, **good).indices is good['indices']
    with pytest.raises(TypeError, match=r"Bodies\.indices: expected a C-contiguous writable 1-d int64 array, got a "
                                        r"1-d int32 array"):
        kernels.pack(kernels.Bodies, **(good | {'indices': np.zeros(2, np.int32)}))
    with pytest.raises(TypeError, match=r"Bodies\.table: .* got a 2-d int64 array \(C-contiguous: False"):
        kernels.pack(kernels.Bodies, **(good | {"table": np.zeros((kernels.BODY_COLUMNS, 2), np.int64).T}))
    with pytest.raises(TypeError, match=r"Bodies\.floats: expected .* 1-d float64 array, got list"):
        kernels.pack(kernels.Bodies, **(good | {'floats': [0.0, 1.0]}))
    with pytest.raises(TypeError, match=r"Bodies: field 'table' missing"):
        kernels.pack(kernels.Bodies, floats=good['floats'], indices=good['indices'])


def _type_up_to_layout_and_literal(t):
    t = types.unliteral(t)
    if isinstance(t, types.Array):
        return t.dtype, t.ndim
    if isinstance(t, types.BaseTuple):
        return tuple(_type_up_to_layout_and_literal(x) for x in t)
    return t


def test_every_kernel_compiles_once_per_argument_dtypes():
    """A run with design tangents (all kernels of a step, the stress tangents, the compiled Newton iterations)
    compiles no kernel twice for argument types that differ only in layout or in a literal (each such variant
    costs a compile of the kernel and of everything it calls)."""
    simulate_with_sensitivities(load_scene(MODELS / 'slider_crank.toml'), end_time=0.01)
    for name, fn in vars(kernels).items():
        if isinstance(fn, numba.core.dispatcher.Dispatcher):
            reduced = {tuple(_type_up_to_layout_and_literal(a) for a in sig) for sig in fn.signatures}
            assert len(reduced) == len(fn.signatures), (name, fn.signatures)
