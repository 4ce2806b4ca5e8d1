"""Lumped circuit of a double-acting cylinder driven through a proportional valve.

Nodes: pump line P, piston chamber A, rod chamber B; tank T at constant pressure.
Each node i holds the fluid mass m_i = V_i rho_mix(p_i) (mass is the state, so the
discrete mass balance is exact); the unknown that fixes its pressure is the
liquid density rho_l,i, p_i = p_EOS(rho_l,i, T).

Volumetric flows [m^3/s]:

* pump          Q_p = const (mass flow rho_mix(p_T) Q_p: the pump draws from the tank)
* relief P->T   Q_r = G_r softplus(p_P - p_T - p_cr, dp_s),  G_r = Q_p / dp_override
* valve edges   Q_ij = C_v a_ij(u) dp / (dp^2 + dp_reg^2)^(1/4) + G_v dp,  dp = p_i - p_j
  (critically lapped 4/3 spool: u > 0 opens P->A and B->T, u < 0 opens P->B and A->T)
* piston leak   Q_L = G_L (p_A - p_B)

Each mass flow is Q times the mean mixture density of the two nodes it joins.
Rod force (positive extending), with ambient pressure = tank pressure:

    F = (p_A - p_T) A_A - (p_B - p_T) A_B - F_c tanh(v/v_s) - b v + F_stop
    F_stop = k [s(-x) - s(x - L)] - c v [sigma(-x) + sigma(x - L)]

with s the softplus ramp and sigma the logistic step of width ``end_stop_smoothing``.

The equations (`Circuit.balance`, `Circuit.force`) are written once on tape variables
(`tape.py`): recorded once per circuit, they run compiled (`kernels.evaluate`) for the values,
the tangents and the mixed second derivatives alike.
"""
from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass, fields
from types import SimpleNamespace
from typing import NamedTuple

import numpy as np

from .dual import Dual, value
from .fluid import AirMixture, Fluid, FluidError
from .tape import Tape, eos_pressure, logistic, softplus, tanh

def _number(x) -> str:
    """x as written in a range: '%g', or the power-of-ten form '1e9', '1e-3' where that is exact and shorter."""
    text = f"{x:g}"
    mantissa, _, exponent = f"{x:.0e}".partition("e")
    power = f"{mantissa}e{int(exponent)}"
    return power if len(text) > 4 and len(power) < len(text) and float(power) == x else text


class Range(NamedTuple):
    """The range of a parameter in its SI unit, from `low` to `high` (an open end excluded); `origin` says where
    the maximum comes from."""
    low: float
    high: float
    origin: str
    low_open: bool = False
    high_open: bool = False

    def interval(self) -> str:
        """'(0, 2]'"""
        return (f"{'(' if self.low_open else '['}{_number(self.low)}, {_number(self.high)}"
                f"{')' if self.high_open else ']'}")

    def violation(self, v, kind: str = "") -> str:
        """'' if v is in the range, else why not: 'must be > 0, got 0.0 (range (0, 2]; ...)'; `kind`: 'an integer '
        for an Integer parameter."""
        if v < self.low or (self.low_open and v == self.low):
            bound = f"{'>' if self.low_open else '>='} {_number(self.low)}"
        elif v > self.high or (self.high_open and v == self.high):
            bound = f"{'<' if self.high_open else '<='} {_number(self.high)}"
        else:
            return ""
        return f"must be {kind}{bound}, got {v!r} (range {self.interval()}; maximum: {self.origin})"


# The largest circuit the lumped model stands for; the maximum of every parameter follows from these scales:
# a chamber or line is lumped only while it is short against the pressure wavelength, c/f = 13 m for oil
# (c = 1300 m/s) at f = 100 Hz; no cylinder bore beyond the largest press cylinders' (about 1.5 m); no pressure
# beyond ultra-high-pressure hydraulics (waterjet intensifiers: about 0.6 GPa); no speed an order of magnitude
# beyond the speed rating of cylinder seals (about 1 m/s).  Area pi/4 (2 m)^2 = 3.1 m^2.
_LENGTH = "10 m: a longer chamber or line is not lumped (pressure wavelength 1300 m/s / 100 Hz = 13 m)"
_BORE = "2 m: above the bores of the largest press cylinders (about 1.5 m)"
_PRESSURE = "1e9 Pa: above ultra-high-pressure hydraulics (waterjet intensifiers, about 6e8 Pa)"
_SPEED = "10 m/s: ten times the speed rating of cylinder seals (about 1 m/s)"
_VOLUME = "100 m^3: above the swept volume of the largest cylinder, pi/4 (2 m)^2 10 m = 31 m^3"
_FLOW = "100 m^3/s: above the largest cylinder at the largest speed, pi/4 (2 m)^2 10 m/s = 31 m^3/s"
_FORCE = "1e10 N: above the largest pressure force, pi/4 (2 m)^2 1e9 Pa = 3.1e9 N"
_DAMPING = "1e13 N s/m: the largest force, 1e10 N, at 1 mm/s"
PRESSURE = Range(0.0, 1e9, _PRESSURE, low_open=True)
VOLUME = Range(0.0, 100.0, _VOLUME)
#: the rod force the chambers can hold, either way (the FMU's input holding_force)
FORCE = Range(-1e10, 1e10, _FORCE)


def _param(default, unit: str, doc: str, limits: Range | None = None):
    """Dataclass field with its FMI unit name ('' if none), description (with the SI unit) and range."""
    return dataclasses.field(default=default, metadata={"unit": unit, "doc": doc, "range": limits})


class ParameterError(ValueError):
    """A circuit parameter is out of range; ``parameter`` names it, the message starts with it."""

    def __init__(self, parameter: str, message: str):
        super().__init__(f"{parameter}: {message}")
        self.parameter = parameter


@dataclass
class CircuitParameters:
    """Circuit parameters, SI units (absolute pressures unless stated). Defaults: see docs/hydraulics.md."""

    fluid: str = _param("n-Dodecane", "", "CoolProp EOS fluid name")
    temperature: float = _param(313.15, "K", "fluid temperature, isothermal circuit [K]",
                                Range(0.0, 800.0, "800 K: no CoolProp fluid is a liquid above its critical temperature, "
                                                  "the highest of which is 799 K (MethylLinoleate)", low_open=True))
    air_fraction: float = _param(0.005, "", "free-air volume fraction at tank pressure [-]",
                                 Range(0.0, 0.5, "0.5: the air is dispersed in the liquid, the continuous phase",
                                       low_open=True, high_open=True))
    air_polytropic_exponent: float = _param(1.0, "", "polytropic exponent of the air [-]",
                                            Range(1.0, 1.4, "1.4: adiabatic air (1: isothermal)"))
    tank_pressure: float = _param(101325.0, "Pa", "tank and ambient pressure [Pa]", PRESSURE)
    bore: float = _param(0.050, "m", "piston diameter [m]", Range(0.0, 2.0, _BORE, low_open=True))
    rod: float = _param(0.028, "m", "rod diameter [m]", Range(0.0, 2.0, _BORE))
    stroke_length: float = _param(0.5, "m", "stroke between end stops [m]", Range(0.0, 10.0, _LENGTH, low_open=True))
    dead_volume_a: float = _param(5.0e-5, "m3", "piston-side volume at stroke 0 [m^3]", VOLUME)
    dead_volume_b: float = _param(5.0e-5, "m3", "rod-side volume at full stroke [m^3]", VOLUME)
    line_volume_a: float = _param(2.5e-4, "m3", "valve-to-chamber A line volume [m^3]", VOLUME)
    line_volume_b: float = _param(2.5e-4, "m3", "valve-to-chamber B line volume [m^3]", VOLUME)
    pump_line_volume: float = _param(5.0e-4, "m3", "pump-to-valve line volume [m^3]", VOLUME._replace(low_open=True))
    pump_flow: float = _param(2.0e-4, "m3/s", "pump delivery [m^3/s]", Range(0.0, 100.0, _FLOW))
    relief_pressure: float = _param(1.8e7, "Pa", "relief cracking pressure above tank [Pa]", PRESSURE)
    relief_override: float = _param(1.0e6, "Pa", "pressure rise over cracking at full pump flow [Pa]", PRESSURE)
    valve_flow_coefficient: float = _param(3.333e-7, "m3/(s.Pa0.5)",
                                           "orifice coefficient C_v per metering edge at full opening, "
                                           "Q = C_v a(u) sqrt(dp) [m^3/(s Pa^0.5)]",
                                           Range(0.0, 1.0, "1 m^3/(s Pa^0.5): passes 100 m^3/s, the largest flow, "
                                                           "at 1e4 Pa"))
    valve_leakage: float = _param(1.0e-13, "m3/(s.Pa)", "laminar leakage per metering edge [m^3/(s Pa)]",
                                  Range(0.0, 1e-3, "1e-3 m^3/(s Pa): leaks 100 m^3/s, the largest flow, at 1e5 Pa"))
    piston_leakage: float = _param(1.0e-14, "m3/(s.Pa)", "laminar piston leakage A->B [m^3/(s Pa)]",
                                   Range(0.0, 1e-3, "1e-3 m^3/(s Pa): leaks 100 m^3/s, the largest flow, at 1e5 Pa"))
    regularisation_pressure: float = _param(1.0e4, "Pa", "orifice laminar-zone pressure drop [Pa]", PRESSURE)
    relief_smoothing: float = _param(1.0e5, "Pa", "relief valve opening smoothing width [Pa]", PRESSURE)
    coulomb_friction: float = _param(400.0, "N", "Coulomb seal friction [N]", Range(0.0, 1e10, _FORCE))
    friction_velocity: float = _param(1.0e-3, "m/s", "tanh velocity scale of the Coulomb friction [m/s]",
                                      Range(0.0, 10.0, _SPEED, low_open=True))
    viscous_friction: float = _param(3000.0, "N.s/m", "viscous friction coefficient [N s/m]",
                                     Range(0.0, 1e13, _DAMPING))
    end_stop_stiffness: float = _param(1.0e8, "N/m", "end stop contact stiffness [N/m]",
                                       Range(0.0, 1e15, "1e15 N/m: the largest force, 1e10 N, at 10 um"))
    end_stop_damping: float = _param(1.0e5, "N.s/m", "end stop contact damping [N s/m]", Range(0.0, 1e13, _DAMPING))
    end_stop_smoothing: float = _param(1.0e-4, "m", "end stop softplus width [m]",
                                       Range(0.0, 10.0, _LENGTH, low_open=True))
    initial_pressure_p: float = _param(101325.0, "Pa", "initial pump line pressure [Pa]", PRESSURE)
    initial_pressure_a: float = _param(101325.0, "Pa", "initial chamber A pressure [Pa]", PRESSURE)
    initial_pressure_b: float = _param(101325.0, "Pa", "initial chamber B pressure [Pa]", PRESSURE)
    initial_force_balance: bool = _param(False, "", "chamber A starts at the pressure at which the rod force equals "
                                                    "the input holding_force at the initial stroke and velocity "
                                                    "(the mechanism's static start); initial_pressure_a is then "
                                                    "not used [-]")
    substeps: int = _param(4, "", "implicit sub-steps per communication step [-]",
                           Range(1, 1000, "1000: bounded work per communication step"))
    newton_tolerance: float = _param(1.0e-10, "", "Newton pressure tolerance, relative [-]",
                                     Range(0.0, 1e-3, "1e-3: a looser tolerance is not a converged stage",
                                           low_open=True, high_open=True))
    max_newton_iterations: int = _param(30, "", "Newton iterations per stage [-]",
                                        Range(1, 1000, "1000: bounded work per communication step"))

    def validate(self) -> None:
        """Raise ParameterError naming the first parameter out of its range (the fields' `Range`) or of the type
        its field declares, then the ranges between parameters."""
        for f in fields(self):
            v, limits = getattr(self, f.name), f.metadata["range"]
            if f.type == "float" and not (isinstance(v, (int, float)) and not isinstance(v, bool) and math.isfinite(v)):
                raise ParameterError(f.name, f"must be a finite number, got {v!r}")
            if f.type == "int" and (not isinstance(v, int) or isinstance(v, bool)):
                raise ParameterError(f.name, f"must be an integer in {limits.interval()}, got {v!r}")
            why = limits and limits.violation(v, "an integer " if f.type == "int" else "")
            if why:
                raise ParameterError(f.name, why)
        if self.rod >= self.bore:
            raise ParameterError("rod", f"rod diameter {self.rod!r} m must be smaller than bore {self.bore!r} m")
        for side in ("a", "b"):
            if getattr(self, f"dead_volume_{side}") + getattr(self, f"line_volume_{side}") <= 0.0:
                raise ParameterError(f"dead_volume_{side}",
                                     f"dead_volume_{side} + line_volume_{side} must be > 0")
        if not isinstance(self.initial_force_balance, bool):
            raise ParameterError("initial_force_balance", f"must be true or false, got {self.initial_force_balance!r}")

    def replace(self, **changes) -> "CircuitParameters":
        """Copy with some parameters changed."""
        return dataclasses.replace(self, **changes)


#: Parameters the tangents may be taken with respect to (float model parameters).
DIFFERENTIABLE = tuple(
    f.name for f in fields(CircuitParameters)
    if f.type == "float" and f.name not in ("air_polytropic_exponent", "newton_tolerance"))


class Circuit:
    """Circuit equations for one validated parameter set: the constants (floats or duals), and the balance and
    the rod force written once on tape variables and recorded on ``balance_tape`` and ``force_tape``."""

    def __init__(self, params: CircuitParameters):
        params.validate()
        self.params = params
        try:
            self.fluid = Fluid(params.fluid)
        except FluidError as exc:
            raise ParameterError("fluid", str(exc).removeprefix("fluid: ")) from None
        self._check_fluid_states(params)
        n = params.air_polytropic_exponent
        #: the equations recorded on tapes (`kernels.evaluate` runs them)
        self.balance_tape = _recorded(BALANCE_INPUTS, _balance_outputs, n)
        self.force_tape = _recorded(FORCE_INPUTS, lambda v, c: [Circuit.force(*v, c)], n)

    def _check_fluid_states(self, params: CircuitParameters) -> None:
        """Raise ParameterError unless the fluid is a liquid at the temperature and every pressure the
        parameters fix (tank, initial, relief line p_T + p_cr + dp_override): a temperature or a pressure
        outside the range of the equation of state names that parameter, a state that is not liquid the fluid."""
        t_min, t_max, p_max = self.fluid.limits()
        temperature = params.temperature
        if not t_min <= temperature <= t_max:
            raise ParameterError("temperature", f"must be in [{t_min:g}, {t_max:g}] K, the range of the "
                                                f"'{params.fluid}' equation of state, got {temperature!r}")
        relief_line = params.tank_pressure + params.relief_pressure + params.relief_override
        for name, p in (*((n, getattr(params, n)) for n in ("tank_pressure", "initial_pressure_p",
                                                             "initial_pressure_a", "initial_pressure_b")),
                        ("relief_pressure", relief_line)):
            if p > p_max:
                raise ParameterError(name, f"{getattr(params, name)!r} Pa gives p = {p:g} Pa, above {p_max:g} Pa, "
                                           f"the range of the '{params.fluid}' equation of state")
            try:
                self.fluid.check_liquid(p, temperature)
            except FluidError as exc:
                raise ParameterError("fluid", f"{str(exc).removeprefix('fluid: ')} ({name} = "
                                              f"{getattr(params, name)!r} Pa, temperature = {temperature!r} K)") from None

    def constants(self, values: dict) -> SimpleNamespace:
        """Derived constants from parameter values (floats or duals): areas, volumes, air, relief conductance.

        A_A = pi/4 D^2, A_B = pi/4 (D^2 - d^2), V0_A = V_dead,A + V_line,A, V0_B = V_dead,B + V_line,B + A_B L,
        G_r = Q_p / dp_override; the air (`AirMixture`) and the liquid density at the tank (p-T flash).
        """
        c = SimpleNamespace(**values)
        c.area_a = math.pi / 4.0 * c.bore * c.bore
        c.area_b = math.pi / 4.0 * (c.bore * c.bore - c.rod * c.rod)
        c.v0_a = c.dead_volume_a + c.line_volume_a
        c.v0_b = c.dead_volume_b + c.line_volume_b + c.area_b * c.stroke_length
        c.mixture = AirMixture(self.fluid, c.temperature, c.air_fraction, c.tank_pressure,
                               self.params.air_polytropic_exponent)
        c.air_mass_fraction = c.mixture.air_mass_fraction
        c.air_density_tank = c.mixture.rho_a0
        c.liquid_density_tank = c.mixture.rho_l0
        c.relief_conductance = c.pump_flow / c.relief_override
        return c

    @staticmethod
    def packed_constants(c, n: int) -> tuple[np.ndarray, np.ndarray]:
        """The constants of the tapes (CONSTANTS, in order): values and derivatives (len(CONSTANTS), n)
        (duals carry n slots; floats have zero derivatives)."""
        items = [getattr(c, name) for name in CONSTANTS]
        derivatives = np.zeros((len(items), n))
        for row, item in zip(derivatives, items):
            if isinstance(item, Dual):
                row[:] = item.d
        return np.array([value(item) for item in items]), derivatives

    @staticmethod
    def volumes(x, c):
        """Node volumes [V_P, V_A, V_B]: V_A = V0_A + A_A x, V_B = V0_B - A_B x."""
        return [c.pump_line_volume, c.v0_a + c.area_a * x, c.v0_b - c.area_b * x]

    def liquid_densities(self, pressures, c):
        """Liquid densities at given node pressures (p-T flash; floats or duals)."""
        return [self.fluid.liquid_density(p, c.temperature) for p in pressures]

    @staticmethod
    def openings(u: float) -> tuple[float, float]:
        """Spool openings (P->A and B->T, P->B and A->T) of the command u clipped to [-1, 1]."""
        u = min(max(u, -1.0), 1.0)
        return max(u, 0.0), max(-u, 0.0)

    @staticmethod
    def mixture_density(rho_l, p, c):
        """Mixture density 1/v, v = (1 - x_a)/rho_l + x_a/rho_a, rho_a = rho_a0 (p/p_T)^(1/n) (polytropic air)."""
        xa = c.air_mass_fraction
        rho_a = c.air_density_tank * (p / c.tank_pressure) ** (1.0 / c.air_polytropic_exponent)
        return 1.0 / ((1.0 - xa) / rho_l + xa / rho_a)

    @classmethod
    def balance(cls, rho_l, x, m_known, beta_h, openings, c):
        """Stage residuals, pressures, net mass inflows, masses m_i = V_i rho_mix,i and flows of the nodes.

        rho_l: liquid densities of P, A, B; x: stroke [m]; m_known, beta_h: the stage, whose residual is
        R = m - m_known - beta h mdot; openings: `openings(u)`.  Returns (R, p, mdot, m, flows), flows =
        (net valve flow into A, into B, relief flow, piston leakage).
        """
        p = [eos_pressure(r, c.temperature, node) for node, r in enumerate(rho_l)]
        rho = [cls.mixture_density(r, pi, c) for r, pi in zip(rho_l, p)]
        m = [v * r for v, r in zip(cls.volumes(x, c), rho)]
        p_p, p_a, p_b = p
        p_t = c.tank_pressure
        extend, retract = openings
        q_pa = cls._edge(extend, p_p - p_a, c)
        q_bt = cls._edge(extend, p_b - p_t, c)
        q_pb = cls._edge(retract, p_p - p_b, c)
        q_at = cls._edge(retract, p_a - p_t, c)
        q_r = c.relief_conductance * softplus(p_p - p_t - c.relief_pressure, c.relief_smoothing)
        q_l = c.piston_leakage * (p_a - p_b)
        rho_p, rho_a, rho_b = rho
        rho_t = cls.mixture_density(c.liquid_density_tank, p_t, c)       # the pump draws from the tank
        mdot_pa = 0.5 * (rho_p + rho_a) * q_pa
        mdot_pb = 0.5 * (rho_p + rho_b) * q_pb
        mdot_at = 0.5 * (rho_a + rho_t) * q_at
        mdot_bt = 0.5 * (rho_b + rho_t) * q_bt
        mdot_l = 0.5 * (rho_a + rho_b) * q_l
        mdot = [rho_t * c.pump_flow - 0.5 * (rho_p + rho_t) * q_r - mdot_pa - mdot_pb,
                mdot_pa - mdot_at - mdot_l,
                mdot_pb - mdot_bt + mdot_l]
        r = [mi - mk - beta_h * md for mi, mk, md in zip(m, m_known, mdot)]
        return r, p, mdot, m, [q_pa - q_at, q_pb - q_bt, q_r, q_l]

    @staticmethod
    def _edge(opening, dp, c):
        """Valve metering edge: Q = C_v a dp / (dp^2 + dp_reg^2)^(1/4) + G_v dp (a closed edge has a = 0)."""
        return c.valve_leakage * dp + (c.valve_flow_coefficient * opening) * dp * (
            dp * dp + c.regularisation_pressure * c.regularisation_pressure) ** -0.25

    @staticmethod
    def force(p_a, p_b, x, v, c):
        """Rod force F = (p_A - p_T) A_A - (p_B - p_T) A_B - F_fric(v) + F_stop(x, v) [N]."""
        p_t = c.tank_pressure
        eps = c.end_stop_smoothing
        f_fric = c.coulomb_friction * tanh(v / c.friction_velocity) + c.viscous_friction * v
        over = x - c.stroke_length
        f_stop = (c.end_stop_stiffness * (softplus(-x, eps) - softplus(over, eps))
                  - c.end_stop_damping * v * (logistic(-x, eps) + logistic(over, eps)))
        return (p_a - p_t) * c.area_a - (p_b - p_t) * c.area_b - f_fric + f_stop


#: constants of the recorded equations, after their inputs (`Circuit.packed_constants`)
CONSTANTS = ('temperature', 'tank_pressure', 'air_mass_fraction', 'air_density_tank', 'liquid_density_tank', 'pump_flow', 'pump_line_volume', 'v0_a', 'v0_b', 'area_a', 'area_b',
             'valve_flow_coefficient', 'valve_leakage', 'regularisation_pressure', 'relief_pressure',
             'relief_smoothing', 'relief_conductance', 'piston_leakage', 'coulomb_friction', 'friction_velocity',
             'viscous_friction', 'stroke_length', 'end_stop_stiffness', 'end_stop_damping', 'end_stop_smoothing')
#: inputs of the balance tape (then CONSTANTS): liquid densities, stroke, known masses, beta h, openings;
#: the slots of the stroke and of the known masses
BALANCE_INPUTS = 10
STROKE_INPUT, KNOWN_MASS_INPUTS = 3, slice(4, 7)
#: rows of the balance tape's outputs
RESIDUALS, PRESSURES, INFLOWS, MASSES, FLOWS = slice(0, 3), slice(3, 6), slice(6, 9), slice(9, 12), slice(12, 16)
#: inputs of the force tape (then CONSTANTS): p_A, p_B, x, v
FORCE_INPUTS = 4


def _recorded(n_inputs: int, equations, air_polytropic_exponent: float):
    """Record ``equations(inputs, constants)`` (a flat list of outputs) once on a tape; the polytropic exponent
    (not differentiable) is a number of the tape."""
    tape = Tape(n_inputs + len(CONSTANTS))
    c = SimpleNamespace(**dict(zip(CONSTANTS, tape.inputs[n_inputs:])), air_polytropic_exponent=air_polytropic_exponent)
    return tape.compiled(equations(tape.inputs[:n_inputs], c))


def _balance_outputs(v, c):
    r, p, mdot, m, flows = Circuit.balance(v[0:3], v[3], v[4:7], v[7], v[8:10], c)
    return [*r, *p, *mdot, *m, *flows]


def check_parameters(values: dict) -> None:
    """Raise ParameterError naming the first of `values` (start values by parameter name, e.g. a scene's
    `[cosimulation] hydraulics`) that is not a parameter or that the circuit refuses (ranges, a liquid fluid
    state), as the hydraulic cylinder FMU refuses it at instantiation."""
    known = [f.name for f in fields(CircuitParameters)]
    for key in values:
        if key not in known:
            raise ParameterError(key, f"unknown hydraulic parameter (known: {', '.join(known)})")
    Circuit(CircuitParameters(**values))
