"""Dynamics of the FFRF engine against independent references.

* a very stiff flexible pendulum is a rigid pendulum: closed-form large-amplitude
  period T = 4 √(I/(m g d)) K(sin²(θ0/2)) (complete elliptic integral of the first kind);
* a conservative flexible pendulum keeps its energy with ρ∞ = 1 and loses it, never
  gains it, with ρ∞ < 1;
* generalized-α converges with order 2 in the step size (fine-step reference);
* constraint drift stays bounded with Baumgarte stabilisation;
* a free-floating flexible body conserves linear and angular momentum.
"""
import numpy as np
import pytest
from scipy.special import ellipk

from flexmbs.fe.mesh import BeamMesh, Material
from flexmbs.fe.sections import make_section
from flexmbs.integrator import GeneralizedAlpha
from flexmbs.functions import SpinUp
from flexmbs.model import Model, euler_parameters

L, B, H, RHO = 1.0, 0.02, 0.01, 7850.0


def beam_mesh(n_el=4, E=2.1e11, length=L):
    x = np.linspace(0.0, length, n_el + 1)
    nodes = np.column_stack([x, np.zeros_like(x), np.zeros_like(x)])
    els = np.column_stack([np.arange(n_el), np.arange(1, n_el + 1)])
    sec = make_section('rectangle', b=B, h=H)
    mat = Material('steel', E, E / 2.6, RHO)
    return BeamMesh(nodes, els, [sec] * n_el, [mat] * n_el, np.tile([0.0, 1.0, 0.0], (n_el, 1)))


def pendulum(theta0, E=2.1e11, n_el=4, baumgarte=(10.0, 10.0), rayleigh=(0.0, 0.0)):
    """Beam pinned at x = 0 about the global y axis, rotated by theta0 below the horizontal."""
    m = Model(gravity=(0.0, 0.0, -9.81), baumgarte=baumgarte)
    body = m.add_flexible_body('beam', beam_mesh(n_el, E), orientation=euler_parameters((0, 1, 0), theta0),
                               rayleigh=rayleigh)
    m.add_revolute('pin', 'ground', 'beam', (0, 0, 0), (0, 1, 0))
    system, q0, qd0 = m.build()
    return system, body, q0, qd0


def run(system, q0, qd0, h, T, rho_inf=0.8, record=None):
    st = GeneralizedAlpha(system, q0, qd0, h=h, rho_inf=rho_inf, tol=1e-11).initialize()
    out = [record(st)] if record else []
    for _ in range(int(round(T / h))):
        st.step()
        if record:
            out.append(record(st))
    return st, np.array(out)


def angle_of(body):
    """Pendulum angle below the horizontal from the Euler parameters (rotation about y)."""
    return lambda st: 2.0 * np.arctan2(st.q[body.p_idx][2], st.q[body.p_idx][0])


def test_stiff_pendulum_matches_closed_form_rigid_period():
    theta0 = 0.6                        # released from 0.6 rad above the lowest position
    system, body, q0, qd0 = pendulum(np.pi / 2 - theta0, E=2.1e14)
    h = 2e-3
    _, ang = run(system, q0, qd0, h, 2.2, record=angle_of(body))
    swing = ang - np.pi / 2             # angle from the hanging position
    t = h * np.arange(len(swing))
    crossings = [t[i] - swing[i] * h / (swing[i + 1] - swing[i]) for i in range(len(swing) - 1)
                 if swing[i] < 0.0 <= swing[i + 1] or swing[i] > 0.0 >= swing[i + 1]]
    period = 2.0 * np.mean(np.diff(crossings))
    # rigid uniform rod about its end: I = m L²/3, d = L/2
    T_exact = 4.0 * np.sqrt((L ** 2 / 3.0) / (9.81 * L / 2.0)) * ellipk(np.sin(theta0 / 2.0) ** 2)
    assert abs(period - T_exact) / T_exact < 2e-3
    assert np.max(np.abs(swing)) == pytest.approx(theta0, rel=2e-3)


def _total_energy(body):
    return lambda st: sum(body.energy(st.q, st.qd))


def test_energy_conserved_with_rho_one_and_decays_otherwise():
    system, body, q0, qd0 = pendulum(0.0, E=2.1e10)     # soft: elastic energy takes part
    e_cons = run(system, q0, qd0, 1e-3, 2.0, rho_inf=1.0, record=_total_energy(body))[1]
    scale = body.inv.m * 9.81 * L / 2.0                   # potential energy released
    assert np.max(np.abs(e_cons - e_cons[0])) / scale < 2e-3
    e_diss = run(system, q0, qd0, 1e-3, 2.0, rho_inf=0.6, record=_total_energy(body))[1]
    assert e_diss[-1] < e_diss[0]
    assert np.max(e_diss - e_diss[0]) / scale < 1e-4    # never gains energy beyond round-off


def test_second_order_convergence_in_step_size():
    # stiffness-proportional damping removes the unresolved high modes, so that the
    # response is smooth and the asymptotic order shows
    system, body, q0, qd0 = pendulum(0.0, E=2.1e11, rayleigh=(0.0, 2e-3))
    T = 0.4
    ref = run(system, q0, qd0, 1.25e-4, T)[0]
    errors = []
    hs = [4e-3, 2e-3, 1e-3]
    for h in hs:
        st = run(system, q0, qd0, h, T)[0]
        errors.append(np.linalg.norm(st.q - ref.q))
    order = np.polyfit(np.log(hs), np.log(errors), 1)[0]
    assert 1.8 < order < 2.3, (errors, order)


def joint_residual(st):
    """max |Φ| over the joint equations at the stepper's state, from the marker positions of the jets:
    Φ = Σ_t c_t (y_a·y_b) + c0 (the definition of `joints.py`, in numpy)."""
    y, index = st.sys.jets(st.q, st.qd, st.qdd).y, st.sys.markerset.index
    return max(abs(e.offset(st.t)[0] + sum(cf(st.t)[0] * (y[index[id(a)]] @ y[index[id(b)]]) for cf, a, b in e.terms))
               for e in st.sys.constraints.equations)


def test_constraint_drift_bounded_with_baumgarte():
    system, body, q0, qd0 = pendulum(0.0, E=2.1e11, baumgarte=(10.0, 10.0))
    drift = lambda st: max(joint_residual(st), abs(st.q[body.p_idx] @ st.q[body.p_idx] - 1.0))
    d = run(system, q0, qd0, 2e-3, 3.0, record=drift)[1]
    assert np.max(d) < 2e-5                       # metres (and |p|² − 1)
    assert np.max(d[len(d) // 2:]) <= 2.0 * np.max(d[:len(d) // 2]) + 1e-12    # does not grow


def test_free_floating_flexible_body_conserves_momentum():
    m = Model(gravity=(0.0, 0.0, 0.0))
    body = m.add_flexible_body('beam', beam_mesh(4, E=2.1e9), reference_node=2, position=(0.1, -0.2, 0.3),
                               orientation=euler_parameters((1, 2, 3), 0.7), velocity=(0.3, -0.1, 0.2),
                               angular_velocity=(1.5, 2.0, 0.5))
    system, q0, qd0 = m.build()
    mom = lambda st: np.concatenate(body.momentum(st.q, st.qd))
    st, hist = run(system, q0, qd0, 1e-3, 1.0, rho_inf=1.0, record=mom)
    P0, H0 = hist[0, :3], hist[0, 3:]
    # generalized-α conserves momenta up to its discretisation error (not exactly)
    assert np.max(np.abs(hist[:, :3] - P0)) / np.linalg.norm(P0) < 1e-5
    assert np.max(np.abs(hist[:, 3:] - H0)) / np.linalg.norm(H0) < 1e-5
    assert np.max(np.abs(st.q[body.f_idx])) > 1e-7     # the beam deformed: not a rigid-body test


def test_restored_state_reproduces_the_run_exactly():
    system, body, q0, qd0 = pendulum(0.0, E=2.1e10)
    st = GeneralizedAlpha(system, q0, qd0, h=1e-3).initialize()
    for _ in range(20):
        st.step()
    saved = st.get_state()
    for _ in range(30):
        st.step()
    first = st.q.copy()
    st.set_state(saved)
    for _ in range(30):
        st.step()
    np.testing.assert_array_equal(st.q, first)


def test_solver_failures_name_time_step_and_cause():
    from flexmbs.integrator import SolverError
    # two coincident revolutes: redundant constraints make the iteration matrix singular
    m = Model()
    m.add_rigid_body('rod', 1.0, np.diag([1e-3, 1e-2, 1e-2]), com=(0.5, 0, 0))
    m.add_revolute('pin', 'ground', 'rod', (0, 0, 0), (0, 1, 0))
    m.add_revolute('pin2', 'ground', 'rod', (0, 0, 0), (0, 1, 0))
    system, q0, qd0 = m.build()
    with pytest.raises(SolverError, match=r"t = 0 s \(step 0\): singular iteration matrix"):
        GeneralizedAlpha(system, q0, qd0, h=1e-3).initialize()
    # a spinning beam without geometric stiffening grows without bound: stopped, not returned
    m = Model(gravity=(0.0, 0.0, 0.0))
    m.add_rigid_body('hub', 1.0, np.eye(3) * 0.1)
    m.add_revolute('drive', 'ground', 'hub', (0, 0, 0), (0, 0, 1), angle=SpinUp(omega=60.0, T=0.5))
    m.add_flexible_body('beam', beam_mesh(4, E=2.1e9))
    m.add_fixed('clamp', 'hub', 'beam', (0, 0, 0))
    system, q0, qd0 = m.build()
    st = GeneralizedAlpha(system, q0, qd0, h=2e-3).initialize()
    with pytest.raises(SolverError, match=r"elastic deformation of body 'beam'.*geometric_stiffening"):
        with pytest.warns(RuntimeWarning, match="linear FFRF assumes small deformation"):
            for _ in range(2000):
                st.step()


@pytest.mark.filterwarnings('ignore::scipy.linalg.LinAlgWarning')
def test_a_failing_step_is_labelled_with_its_own_time_and_number():
    """S = M + β'K of a slider on a spring of stiffness −m/β' is singular in the first step only
    (the initial-value matrix M is not): the error names t = h and step 1, not the start."""
    from flexmbs.integrator import SolverError, alpha_parameters
    h, rho_inf, mass = 1e-2, 0.8, 2.0
    am, af, _, beta = alpha_parameters(rho_inf)
    beta_p = h * h * beta * (1.0 - af) / (1.0 - am)
    m = Model(gravity=(0.0, 0.0, 0.0))
    m.add_rigid_body('slider', mass, np.eye(3) * 1e-2, position=(1, 0, 0))
    m.add_prismatic('guide', 'ground', (1, 0, 0), 'slider', (1, 0, 0), (1, 0, 0))
    m.add_actuator('spring', 'ground', (0, 0, 0), 'slider', (1, 0, 0), stiffness=-mass / beta_p, free_length=1.0)
    system, q0, qd0 = m.build()
    st = GeneralizedAlpha(system, q0, qd0, h=h, rho_inf=rho_inf).initialize()
    with pytest.raises(SolverError, match=r"t = 0.01 s \(step 1\): singular iteration matrix.*negative stiffness"):
        st.step()
