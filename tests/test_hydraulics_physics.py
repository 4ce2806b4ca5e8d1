"""Hydraulic circuit against independent references: closed forms, CoolProp PropsSI, conservation."""
import math

import numpy as np
import pytest
from CoolProp.CoolProp import PropsSI
from scipy.optimize import brentq

from hydraulics.circuit import CircuitParameters
from hydraulics.cylinder import HydraulicCylinder, simulate


def mixture_density(p, par):
    """rho_mix(p) written out independently: PropsSI liquid + isothermal/polytropic ideal-gas air."""
    T, pt = par.temperature, par.tank_pressure
    rho_a0 = pt / (287.05 * T)
    rho_l0 = PropsSI("D", "P", pt, "T", T, par.fluid)
    xa = par.air_fraction * rho_a0 / (par.air_fraction * rho_a0 + (1 - par.air_fraction) * rho_l0)
    rho_a = rho_a0 * (p / pt) ** (1 / par.air_polytropic_exponent)
    return 1.0 / ((1 - xa) / PropsSI("D", "P", p, "T", T, par.fluid) + xa / rho_a)


def bulk_modulus(p, par):
    """K = rho dp/drho of the mixture, by a central difference of mixture_density."""
    h = 1e-4 * p
    return mixture_density(p, par) * 2 * h / (mixture_density(p + h, par) - mixture_density(p - h, par))


def areas(par):
    return math.pi / 4 * par.bore ** 2, math.pi / 4 * (par.bore ** 2 - par.rod ** 2)


def hold(n, x, u):
    """Blocked cylinder inputs: stroke x, velocity 0, command u, n samples."""
    return np.full(n, x), np.zeros(n), np.full(n, u)


def test_blocked_cylinder_pressure_rate_matches_K_Q_over_V():
    """Pump into P and blocked chamber A (valve wide open): dp/dt = K(p) Q(p) / (V_P + V_A)."""
    par = CircuitParameters(valve_leakage=0.0, piston_leakage=0.0, valve_flow_coefficient=1e-5)
    dt, x = 1e-3, 0.2
    out = simulate(HydraulicCylinder(par), dt, *hold(121, x, 1.0))
    p = out["pressure_a"]
    a_a, _ = areas(par)
    volume = par.pump_line_volume + par.dead_volume_a + par.line_volume_a + a_a * x
    mdot = mixture_density(par.tank_pressure, par) * par.pump_flow
    checked = 0
    for k in range(1, len(p) - 1):
        if 1e6 < p[k] < 1.7e7:
            rate = (p[k + 1] - p[k - 1]) / (2 * dt)
            expected = bulk_modulus(p[k], par) * mdot / mixture_density(p[k], par) / volume
            assert rate == pytest.approx(expected, rel=2e-3), f"p = {p[k]:.4g} Pa"
            checked += 1
    assert checked > 20


def test_static_equilibrium_relief_pressure_and_force():
    """Valve open to a blocked cylinder: p_A = p_P set by the relief valve, p_B = p_T, F = (p_A - p_T) A_A."""
    par = CircuitParameters(valve_leakage=0.0, piston_leakage=0.0)
    out = simulate(HydraulicCylinder(par), 5e-3, *hold(101, 0.2, 1.0))
    pt, dp_reg = par.tank_pressure, par.relief_smoothing
    rho_t = mixture_density(pt, par)

    def relief_balance(pp):
        # rho_T Q_p = (rho(p_P) + rho_T)/2 * (Q_p/dp_ov) * softplus(p_P - p_T - p_cr)
        z = (pp - pt - par.relief_pressure) / dp_reg
        softplus = dp_reg * (max(z, 0) + math.log1p(math.exp(-abs(z))))
        return rho_t * par.relief_override - 0.5 * (mixture_density(pp, par) + rho_t) * softplus

    pp = brentq(relief_balance, pt + par.relief_pressure, pt + par.relief_pressure + 3 * par.relief_override,
                xtol=1e-6)
    a_a, _ = areas(par)
    assert out["pressure_p"][-1] == pytest.approx(pp, rel=1e-9)
    assert out["pressure_a"][-1] == pytest.approx(pp, rel=1e-9)
    assert out["pressure_b"][-1] == pytest.approx(pt, rel=1e-9)
    assert out["force"][-1] == pytest.approx((pp - pt) * a_a, rel=1e-8)
    assert out["flow_relief"][-1] == pytest.approx(par.pump_flow * 2 * rho_t / (mixture_density(pp, par) + rho_t),
                                                   rel=1e-8)


def test_mass_conservation_closed_circuit_long_run():
    """No pump, valve closed, leak A->B, stroke oscillating for 400 steps: m_A + m_B stays constant."""
    par = CircuitParameters(pump_flow=0.0, valve_leakage=0.0, piston_leakage=1e-12,
                            initial_pressure_a=5e6, initial_pressure_b=2e6, substeps=2)
    dt, n = 5e-3, 401
    t = dt * np.arange(n)
    v = 0.3 * np.cos(2 * np.pi * t)
    x = 0.25 + np.concatenate(([0.0], np.cumsum(v[:-1]) * dt))
    model = HydraulicCylinder(par)
    model.set_inputs(x[0], v[0], 0.0)
    model.initialize()
    m0 = model.get_state().mass.copy()
    out = simulate(model, dt, x, v, np.zeros(n))
    m = model.get_state().mass
    assert m[0] == pytest.approx(m0[0], rel=1e-13)
    assert m[1] + m[2] == pytest.approx(m0[1] + m0[2], rel=1e-13)
    assert abs(m[1] - m0[1]) > 1e-3 * m0[1]  # the leak moved mass between the chambers
    # independent: masses rebuilt from the output pressures and volumes with PropsSI
    a_a, a_b = areas(par)
    x_end = x[-1]  # = x_{N-1} + v_{N-1} dt, the stroke the last outputs refer to
    v_a = par.dead_volume_a + par.line_volume_a + a_a * x_end
    v_b = par.dead_volume_b + par.line_volume_b + a_b * (par.stroke_length - x_end)
    total = v_a * mixture_density(out["pressure_a"][-1], par) + v_b * mixture_density(out["pressure_b"][-1], par)
    assert total == pytest.approx(m0[1] + m0[2], rel=1e-9)


def test_small_dead_volumes_with_relief_switching():
    """0.01 L dead volumes, no lines, 0.01 L pump line, stroke from 0: relief opens, closes, reopens."""
    par = CircuitParameters(dead_volume_a=1e-5, dead_volume_b=1e-5, line_volume_a=0.0, line_volume_b=0.0,
                            pump_line_volume=1e-5)
    dt, n = 2e-3, 201
    t = dt * np.arange(n)
    u = np.where(t < 0.3, 1.0, -1.0)
    v = np.select([t < 0.1, t < 0.3], [0.0, 0.105], -0.02)  # extending faster than the pump can feed
    x = np.concatenate(([0.0], np.cumsum(v[:-1]) * dt))
    coarse = simulate(HydraulicCylinder(par), dt, x, v, u)
    fine = simulate(HydraulicCylinder(par.replace(substeps=12)), dt, x, v, u)
    for key in ("force", "pressure_p", "pressure_a", "pressure_b", "force_tangent"):
        assert np.isfinite(coarse[key]).all()
    assert (coarse["pressure_a"] > 0).all() and (coarse["pressure_b"] > 0).all()
    relief = coarse["flow_relief"] / par.pump_flow
    assert relief[(t > 0.05) & (t < 0.1)].min() > 0.9  # dead-headed pump: relief open
    assert relief[(t > 0.2) & (t < 0.3)].max() < 1e-3  # cylinder takes all the flow: closed
    assert relief[t > 0.38].min() > 0.5                # retracting slowly: open again
    # 4 vs 12 sub-steps: transients right after the input jumps differ most (~4 %), the run agrees
    diff = (coarse["force"] - fine["force"]) / np.abs(fine["force"]).max()
    assert np.abs(diff).max() < 0.05 and np.sqrt(np.mean(diff ** 2)) < 0.01


def test_interface_stiffness_at_rest_is_the_hydraulic_spring():
    """Instantaneous dF/dx at fixed masses = -(K_A A_A^2 / V_A + K_B A_B^2 / V_B); dF/dv = -(F_c/v_s + b)."""
    par = CircuitParameters(initial_pressure_a=1e7, initial_pressure_b=5e6)
    model = HydraulicCylinder(par)
    x = 0.25
    model.set_inputs(x, 0.0, 0.0)
    out = model.initialize()
    a_a, a_b = areas(par)
    v_a = par.dead_volume_a + par.line_volume_a + a_a * x
    v_b = par.dead_volume_b + par.line_volume_b + a_b * (par.stroke_length - x)
    k_a, k_b = bulk_modulus(1e7, par), bulk_modulus(5e6, par)
    assert out.dforce_dstroke == pytest.approx(-(k_a * a_a ** 2 / v_a + k_b * a_b ** 2 / v_b), rel=1e-6)
    assert out.dforce_dvelocity == pytest.approx(-(par.coulomb_friction / par.friction_velocity
                                                   + par.viscous_friction), rel=1e-12)
    assert out.force == pytest.approx((1e7 - par.tank_pressure) * a_a - (5e6 - par.tank_pressure) * a_b, rel=1e-9)
