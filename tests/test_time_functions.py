"""Time functions f(t) -> (f, ḟ, f̈) of flexmbs.functions other than the sine: the derivatives
against central differences of f and ḟ (away from the knots, where f̈ may jump), and closed-form
values: continuity at the knots, the ends of the ramps and the spin-up law."""
import math

import numpy as np
import pytest

from flexmbs.functions import make_function

FUNCTIONS = {
    'polynomial': {'type': 'polynomial', 'c0': 0.3, 'c1': -1.2, 'c2': 0.7, 'c3': 2.5},
    'smooth_step': {'type': 'smooth_step', 't0': 0.2, 't1': 0.9, 'start_value': -0.4, 'end_value': 1.3},
    'spin_up': {'type': 'spin_up', 'omega': 4.0, 'T': 1.5},
    'piecewise': {'type': 'piecewise', 'times': [0.0, 0.3, 0.7, 1.6], 'values': [0.0, 1.0, -0.5, 0.25]},
}
KNOTS = {'polynomial': [], 'smooth_step': [0.2, 0.9], 'spin_up': [1.5], 'piecewise': [0.0, 0.3, 0.7, 1.6]}


@pytest.mark.parametrize('kind', sorted(FUNCTIONS))
def test_derivatives_match_central_differences(kind):
    f = make_function(FUNCTIONS[kind], kind)
    delta = 1e-5
    times = [t for t in np.linspace(-0.1, 2.0, 43) if all(abs(t - k) > 10 * delta for k in KNOTS[kind])]
    for t in times:
        value, rate, accel = f(t)
        fd_rate = (f(t + delta)[0] - f(t - delta)[0]) / (2 * delta)
        fd_accel = (f(t + delta)[1] - f(t - delta)[1]) / (2 * delta)
        # central-difference truncation |f'''| δ²/6 and round-off ε|f|/δ: below 1e-8 here
        assert rate == pytest.approx(fd_rate, abs=1e-7 * (1 + abs(rate))), (kind, t)
        assert accel == pytest.approx(fd_accel, abs=1e-6 * (1 + abs(accel))), (kind, t)


def test_polynomial_closed_form():
    f = make_function(FUNCTIONS['polynomial'], 'p')
    t = 0.8
    assert f(t) == pytest.approx((0.3 - 1.2 * t + 0.7 * t ** 2 + 2.5 * t ** 3, -1.2 + 1.4 * t + 7.5 * t ** 2,
                                  1.4 + 15.0 * t), rel=1e-15)


def test_smooth_step_is_c1_with_the_cosine_slope():
    f = make_function(FUNCTIONS['smooth_step'], 's')
    assert f(0.0) == (-0.4, 0.0, 0.0) and f(2.0) == (1.3, 0.0, 0.0)
    mid = f(0.55)                                      # half way: mean value, peak slope Δ π / (2 T)
    assert mid[0] == pytest.approx(0.45, rel=1e-14) and mid[1] == pytest.approx(1.7 * math.pi / 1.4, rel=1e-14)
    assert mid[2] == pytest.approx(0.0, abs=1e-12)
    for knot in (0.2, 0.9):                            # value and slope continuous at the ends
        before, after = f(knot - 1e-9), f(knot + 1e-9)
        assert before[0] == pytest.approx(after[0], abs=1e-8) and abs(before[1] - after[1]) < 1e-7


def test_spin_up_reaches_omega_with_zero_acceleration():
    W, T = 4.0, 1.5
    f = make_function(FUNCTIONS['spin_up'], 'w')
    angle, rate, accel = f(T - 1e-12)
    assert angle == pytest.approx(W * T / 2, rel=1e-10) and rate == pytest.approx(W, rel=1e-10)
    assert accel == pytest.approx(0.0, abs=1e-9)
    assert f(T / 2)[2] == pytest.approx(2 * W / T, rel=1e-14)           # peak acceleration 2Ω/T at T/2
    assert f(3.0) == (W * (3.0 - T / 2), W, 0.0)


def test_piecewise_passes_through_its_knots_flat():
    spec = FUNCTIONS['piecewise']
    f = make_function(spec, 'u')
    for t, v in zip(spec['times'], spec['values']):
        value, rate, _ = f(t)
        assert value == pytest.approx(v, abs=1e-15) and rate == pytest.approx(0.0, abs=1e-15)
    assert f(-1.0) == (0.0, 0.0, 0.0) and f(5.0) == (0.25, 0.0, 0.0)
