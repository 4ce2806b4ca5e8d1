"""The compiled tape of the circuit equations: one evaluation for values, derivatives and mixed second derivatives.

The float path (no derivative slots) and the jet paths are the same tape: their values must agree bit for
bit.  The jets' derivatives are checked against central differences of the float path, and their mixed
second derivatives against central differences of the derivatives, with the equation of state evaluated
anew by CoolProp at every shifted density.
"""
from types import SimpleNamespace

import numpy as np
import pytest

from hydraulics.circuit import BALANCE_INPUTS, DIFFERENTIABLE, Circuit, CircuitParameters

PARAMS = CircuitParameters()
#: stroke 0.2 m, valve command 0.4, a stage of beta h = 1e-3 s
X, BETA_H, OPENINGS = 0.2, 1e-3, Circuit.openings(0.4)
#: seed slots of the jets: the three densities and the stroke; mixed block of the rows (the unknowns and the
#: last two slots, as for the interface directions) against all four
N = NC = 4
ROW_SLOTS = [0, 1, 2, N - 2, N - 1]


@pytest.fixture(scope="module")
def model():
    """The default circuit, its constants and liquid densities at 150, 120 and 40 bar."""
    circuit = Circuit(PARAMS)
    c = circuit.constants({n: getattr(PARAMS, n) for n in DIFFERENTIABLE})
    rho = [circuit.fluid.liquid_density(p, PARAMS.temperature) for p in (1.5e7, 1.2e7, 4e6)]
    return SimpleNamespace(circuit=circuit, c=c, rho=rho)


def balance(model, rho, x, n=0, nc=0):
    """The balance tape at (rho, x): values, d (seeds: rho, x) and e, the EOS from CoolProp at rho."""
    constants, constants_d = Circuit.packed_constants(model.c, n)
    tape = model.circuit.balance_tape
    jets = tape.jets(n, nc)
    jets.v[:tape.n_inputs] = [*rho, x, 1.0, 2.0, 3.0, BETA_H, *OPENINGS, *constants]
    jets.d[:BALANCE_INPUTS] = np.eye(BALANCE_INPUTS, n)
    jets.d[BALANCE_INPUTS:tape.n_inputs] = constants_d
    return jets.evaluate(model.circuit.fluid.eos(rho, PARAMS.temperature, 2))


def shifted(model, slot, h):
    rho, x = list(model.rho), X
    if slot < 3:
        rho[slot] += h
    else:
        x += h
    return rho, x


def steps(model):
    """Central-difference steps of the slots: 1e-6 relative in the densities, 1e-7 m in the stroke."""
    return [1e-6 * r for r in model.rho] + [1e-7]


def central(model, f, slot, h):
    """Richardson-extrapolated central difference (4 D(h/2) - D(h))/3 of f(rho, x) along a slot."""
    def difference(step):
        return (f(*shifted(model, slot, step)) - f(*shifted(model, slot, -step))) / (2 * step)
    return (4 * difference(h / 2) - difference(h)) / 3


def test_float_and_jet_paths_give_the_same_values(model):
    floats, _, _ = balance(model, model.rho, X)
    first, _, _ = balance(model, model.rho, X, N)
    second, _, _ = balance(model, model.rho, X, N, NC)
    assert np.array_equal(floats, first) and np.array_equal(floats, second)


def test_derivatives_match_central_differences_of_the_values(model):
    _, d, _ = balance(model, model.rho, X, N)
    for slot, h in enumerate(steps(model)):
        fd = central(model, lambda rho, x: balance(model, rho, x)[0], slot, h)
        for row in range(len(fd)):
            assert abs(d[row, slot] - fd[row]) <= 1e-6 * np.abs(d[row]).max(), f"row {row}, slot {slot}"


def test_mixed_second_derivatives_match_central_differences_of_the_derivatives(model):
    _, _, e = balance(model, model.rho, X, N, NC)
    for slot, h in enumerate(steps(model)):
        fd = central(model, lambda rho, x: balance(model, rho, x, N)[1], slot, h)
        for row in range(len(fd)):
            error = np.abs(e[row][:, slot] - fd[row][ROW_SLOTS]).max()
            assert error <= 1e-6 * np.abs(e[row]).max(), f"output {row}, slot {slot}"


def test_force_tape_is_the_closed_form(model):
    """F = (p_A - p_T) A_A - (p_B - p_T) A_B - F_c tanh(v/v_s) - b v + F_stop, written out here in floats."""
    p_a, p_b, x, v = 1.2e7, 4e6, 0.2, 0.05
    constants, _ = Circuit.packed_constants(model.c, 0)
    jets = model.circuit.force_tape.jets(0)
    jets.v[:model.circuit.force_tape.n_inputs] = [p_a, p_b, x, v, *constants]
    f, _, _ = jets.evaluate(np.zeros((3, 6)))
    par, p_t = PARAMS, PARAMS.tank_pressure
    a_a, a_b = np.pi / 4 * par.bore ** 2, np.pi / 4 * (par.bore ** 2 - par.rod ** 2)
    eps, over = par.end_stop_smoothing, x - par.stroke_length
    softplus = lambda z: eps * np.logaddexp(0.0, z / eps)
    logistic = lambda z: 0.5 * (1.0 + np.tanh(z / (2 * eps)))
    stop = (par.end_stop_stiffness * (softplus(-x) - softplus(over))
            - par.end_stop_damping * v * (logistic(-x) + logistic(over)))
    expected = ((p_a - p_t) * a_a - (p_b - p_t) * a_b - par.coulomb_friction * np.tanh(v / par.friction_velocity)
                - par.viscous_friction * v + stop)
    assert f[0] == pytest.approx(expected, rel=1e-13)
