"""The static start (`[solver] start = "static"`, flexmbs/statics.py) and the coupled initialisation.

* A cantilever under its own weight: the static start gives the Euler–Bernoulli tip deflection
  w = q L⁴ / (8 E I) and rotation q L³ / (6 E I) (cubic beam elements are nodally exact for a uniform load).
* A body that nothing holds has no equilibrium: refused, naming the body.
* The weir (coarse) starts at rest: with the actuator force held at the holding force the mechanism
  stays where the static start put it.
* The design tangents of the static start equal central differences of the static solve (holding force
  and flexible coordinates; the cylinder's spin about its own axis is indifferent and left out), and the
  coupled cycle's gradients, static start included, equal central differences of the whole in-process
  co-simulation.
* The coupled initialisation: the hydraulics start with chamber A at the pressure that holds the comb,
  so the cylinder force before the valve opens stays within 1 % of the holding force.
"""
import tomllib
from pathlib import Path

import numpy as np
import pytest

from driver.library_slaves import library_pair
from driver.master import cosimulate, valve_command
from flexmbs.cosim import MechanismStepper
from flexmbs.scene import load_scene
from flexmbs.statics import StaticError, static_equilibrium

MODELS = Path(__file__).resolve().parent.parent / 'models'
COARSE = MODELS / 'tyrolean_weir_coarse.toml'


def cantilever(joint='fixed'):
    """The flexible pendulum's steel bar (20 × 10 mm, 1 m, 8 elements) clamped at x = 0, static start."""
    with (MODELS / 'flexible_pendulum.toml').open('rb') as fh:
        data = tomllib.load(fh)
    data['solver'].update(start='static', end_time=0.01)
    data['joints'] = [] if joint is None else [dict(name='clamp', type=joint, body1='ground', body2='beam',
                                                     point=[0.0, 0.0, 0.0])]
    data['outputs'] = [o for o in data['outputs'] if o['type'] != 'joint_reaction']
    return load_scene(data)


def test_cantilever_static_start_gives_the_euler_bernoulli_deflection():
    scene = cantilever()
    built = scene.build()
    solution = static_equilibrium(built.system, built.q0, 0.0)
    E, rho, b, h, L, g = 210e9, 7850.0, 0.02, 0.01, 1.0, 9.81
    q, EI = rho * b * h * g, E * b * h ** 3 / 12.0
    beam = built.system.bodies[0]
    w = solution.q[beam.node_elastic_idx(1)[2]]                  # node 1: the tip (the mesh keeps its index)
    rotation = solution.q[beam.node_elastic_idx(1, rotations=True)[1]]
    assert w == pytest.approx(-q * L ** 4 / (8 * EI), rel=1e-9)
    assert abs(rotation) == pytest.approx(q * L ** 3 / (6 * EI), rel=1e-9)
    assert solution.max_elastic_deformation == pytest.approx(q * L ** 4 / (8 * EI), rel=1e-9)
    assert 'static start' in solution.summary() and 'beam' in solution.summary()


def test_a_body_that_nothing_holds_is_refused_naming_it():
    scene = cantilever(joint=None)
    built = scene.build()
    with pytest.raises(StaticError, match=r"no equilibrium.*beam"):
        static_equilibrium(built.system, built.q0, 0.0)


@pytest.fixture(scope='module')
def coarse():
    return load_scene(COARSE)


def test_the_weir_starts_at_rest_under_its_holding_force(coarse):
    assert coarse.solver['start'] == 'static'
    stepper = MechanismStepper(coarse, seeds=np.zeros((0, len(coarse.design))))
    force, _ = stepper.holding_force()
    assert 1000.0 < force < 1500.0                       # the comb's weight on the cylinder, about 1.2 kN
    stepper.set_inputs(force)
    x0 = stepper.stroke[0]
    velocities = []
    for n in range(5):                                   # 0.1 s: before the valve opens
        stepper.do_step(n * 0.02, 0.02)
        velocities.append(stepper.stroke[1])
    assert abs(stepper.stroke[0] - x0) < 1e-9
    assert np.max(np.abs(velocities)) < 1e-8


def test_static_start_tangents_equal_central_differences(coarse):
    lower = np.array([v.lower for v in coarse.design])
    d0 = np.maximum(coarse.start, lower * 1.05)
    stepper = MechanismStepper(coarse, d0)
    solution, tangents = stepper.static, stepper.stepper.tangents
    flexible = np.concatenate([b.idx for b in stepper.built.system.bodies if b.nf])
    for j in range(len(d0)):
        delta = 1e-6 * d0[j]
        runs = []
        for sign in (1.0, -1.0):
            d = d0.copy()
            d[j] += sign * delta
            built = coarse.build(d)
            runs.append(static_equilibrium(built.system, built.q0, 0.0, held=built.inputs[0]))
        fd_force = (runs[0].holding_force - runs[1].holding_force) / (2 * delta)
        fd_q = (runs[0].q - runs[1].q)[flexible] / (2 * delta)
        assert solution.dforce[j] == pytest.approx(fd_force, rel=2e-5, abs=1e-6 * abs(fd_force).max())
        assert np.max(np.abs(tangents.dq[j, flexible] - fd_q)) <= 1e-5 * np.max(np.abs(fd_q))


def in_process_run(scene, design, k, end_time):
    """KS of every element (and ∇KS with k directions) of the in-process coupled run (library slaves, the
    master's default scheme), the scene's static start and coupled initialisation included."""
    m, h = library_pair(scene, design, k, mechanism_solver={'newton_tol': 1e-14},
                        hydraulic_parameters={'newton_tolerance': 1e-13})
    cosimulate(m, h, scene.solver['step_size'], end_time, k, valve_command(scene), 'gauss-seidel', True,
               scene.cosimulation['corrections'])
    ks = m.m.ks_values()
    return (np.concatenate([ks[b][0] for b in sorted(ks)]),
            np.concatenate([ks[b][1] for b in sorted(ks)], axis=1) if k else None)


def test_coupled_cycle_gradients_with_static_start_equal_central_differences(coarse):
    """Through the extension's start (0.4 s: the valve opens, the debris loads begin), every column, against the
    Richardson extrapolation (4 D(δ/2) − D(δ)) / 3 of central differences D at δ = 2e-6 d_j and 1e-6 d_j: the KS
    with ρ = 100 is strongly curved, and plain central differences carry a truncation error δ² (measured on the
    first column: 4.3e-6, 1.0e-6, 2.9e-7 of max |FD| at δ = 4e-6, 2e-6, 1e-6 d_j, a factor 4 per halving)."""
    lower = np.array([v.lower for v in coarse.design])
    d0 = np.maximum(coarse.start, lower * (1.0 + 1e-5))
    _, dks = in_process_run(coarse, d0, len(d0), 0.4)

    def central(j, delta):
        plus, minus = (in_process_run(coarse, d0 + s * delta * np.eye(len(d0))[j], 0, 0.4)[0] for s in (1, -1))
        return (plus - minus) / (2 * delta)
    for j in range(len(d0)):
        fd = (4.0 * central(j, 1e-6 * d0[j]) - central(j, 2e-6 * d0[j])) / 3.0
        assert np.abs(dks[j] - fd).max() <= 1e-6 * np.abs(fd).max(), j


def test_coupled_initialisation_holds_the_comb_until_the_valve_opens(coarse):
    m, h = library_pair(coarse, None, 0)
    r = cosimulate(m, h, coarse.solver['step_size'], 0.1, 0, valve_command(coarse), 'gauss-seidel', True,
                   coarse.cosimulation['corrections'])
    assert r.force[0] == pytest.approx(r.holding_force, rel=1e-9)
    assert np.max(np.abs(r.force / r.holding_force - 1.0)) < 0.01


def test_without_force_balance_the_hydraulics_start_at_the_given_pressure(coarse):
    """initial_force_balance = false: chamber A starts at initial_pressure_a, whatever the holding force:
    F_0 = (p_A − p_T) π D²/4 with chamber B at tank pressure, no friction at rest, the end stop 10 mm away."""
    m, h = library_pair(coarse, None, 0, hydraulic_parameters={'initial_force_balance': False,
                                                              'initial_pressure_a': 3.0e5})
    r = cosimulate(m, h, coarse.solver['step_size'], 0.02, 0, valve_command(coarse))
    assert r.force[0] == pytest.approx((3.0e5 - 101325.0) * np.pi / 4 * 0.05 ** 2, rel=1e-6)
    assert abs(r.force[0] - r.holding_force) > 500.0


@pytest.mark.parametrize('force, message', [(-1e9, r'not a pressure in \(0, '), (1e12, 'range of the'),
                                            (1e300, 'range of the')])
def test_a_holding_force_no_chamber_pressure_can_carry_is_refused_naming_it(force, message):
    """initial_force_balance with a holding force that needs a non-positive chamber pressure or one beyond the
    equation of state: refused at initialisation, naming `holding_force` (the FMU answers Error with it)."""
    from hydraulics.circuit import CircuitParameters
    from hydraulics.cylinder import HydraulicCylinder
    from hydraulics.integrator import StepError
    cylinder = HydraulicCylinder(CircuitParameters(initial_force_balance=True), 2)
    cylinder.set_inputs(0.01, 0.0, 0.0)
    cylinder.set_holding_force(force, [0.0, 0.0])
    with pytest.raises(StepError, match=rf'^holding_force: .*{message}'):
        cylinder.initialize()
