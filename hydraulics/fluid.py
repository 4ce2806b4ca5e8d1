"""Hydraulic fluid: a CoolProp equation-of-state liquid with entrained free air.

The liquid is one CoolProp ``AbstractState`` updated with density-temperature
inputs (explicit in the Helmholtz equation of state, no flash), so one
property call costs about a microsecond.  Pressure-temperature flashes are
used only at initialisation.  Entrained air is a fixed mass fraction of the
mixture, a polytropic ideal gas.

All arguments may be floats or :class:`~hydraulics.dual.Dual` numbers; the
derivatives use the equation of state's analytic partial derivatives.
"""
from __future__ import annotations

import CoolProp.CoolProp as CP
import numpy as np

from .dual import Dual, value

#: Specific gas constant of dry air [J/(kg K)].
R_AIR = 287.05

_LIQUID_PHASES = (CP.iphase_liquid, CP.iphase_supercritical_liquid)


class FluidError(ValueError):
    """The fluid name or state is not usable for a hydraulic circuit."""


class Fluid:
    """One CoolProp equation-of-state liquid at a given temperature range.

    ``name`` is a CoolProp fluid name, optionally with a backend prefix
    (``"n-Dodecane"``, ``"HEOS::Water"``).  Incompressible ``INCOMP::`` fluids
    are rejected: their density does not depend on pressure, so they have no
    bulk modulus.
    """

    def __init__(self, name: str):
        backend, _, fluid = name.rpartition("::")
        backend = backend or "HEOS"
        if backend.upper() == "INCOMP":
            raise FluidError(
                f"fluid: '{name}' is a CoolProp incompressible (INCOMP::) fluid; its density does "
                "not depend on pressure, so it has no bulk modulus. Use an equation-of-state fluid "
                "such as 'n-Dodecane' (default) or 'Water'.")
        try:
            self._state = CP.AbstractState(backend, fluid)
        except ValueError as exc:
            raise FluidError(f"fluid: unknown CoolProp fluid '{name}' ({exc})") from None
        self.name = name
        self.property_calls = 0

    def limits(self) -> tuple[float, float, float]:
        """(T_min [K], T_max [K], p_max [Pa]): the range of the equation of state."""
        return self._state.Tmin(), self._state.Tmax(), self._state.pmax()

    def check_liquid(self, p: float, temperature: float) -> None:
        """Raise FluidError unless the fluid is a liquid at (p, T)."""
        try:
            self._state.update(CP.PT_INPUTS, p, temperature)
            phase = self._state.phase()
        except ValueError as exc:
            raise FluidError(f"fluid: '{self.name}' has no state at p={p:g} Pa, T={temperature:g} K ({exc})") from None
        if phase not in _LIQUID_PHASES:
            raise FluidError(f"fluid: '{self.name}' is not a liquid at p={p:g} Pa, T={temperature:g} K")

    def _property(self, inputs: int, x, y, out: int, ix: int, iy: int):
        """out(x, y) for the input pair (x, y): d out = out_x dx + out_y dy (the equation of state's analytic partials)."""
        s = self._state
        s.update(inputs, value(x), value(y))
        self.property_calls += 1
        r = s.keyed_output(out)
        d = 0.0
        if isinstance(x, Dual):
            d = x.d * s.first_partial_deriv(out, ix, iy)
        if isinstance(y, Dual):
            d = d + y.d * s.first_partial_deriv(out, iy, ix)
        return r if isinstance(d, float) else Dual(r, d)

    def eos(self, rho, temperature: float, order: int, temperature_partials: bool = True) -> np.ndarray:
        """The equation of state at liquid densities rho (density-temperature inputs, no flash), one row per
        density: p, (dp/drho)_T, (dp/dT)_rho, d2p/drho2, d2p/drhodT, d2p/dT2 (order 0: p only, 1: and the first
        partials, 2: and the second; the rest zero; the partials in T zero too unless ``temperature_partials``).
        Raises ValueError where CoolProp has no state."""
        s = self._state
        update, first, second = s.update, s.first_partial_deriv, s.second_partial_deriv
        rows = np.zeros((len(rho), 6))
        for row, r in zip(rows, rho):
            update(CP.DmassT_INPUTS, r, temperature)
            row[0] = s.p()
            if order > 0:
                row[1] = first(CP.iP, CP.iDmass, CP.iT)
            if order > 1:
                row[3] = second(CP.iP, CP.iDmass, CP.iT, CP.iDmass, CP.iT)
            if order > 0 and temperature_partials:
                row[2] = first(CP.iP, CP.iT, CP.iDmass)
            if order > 1 and temperature_partials:
                row[4] = second(CP.iP, CP.iDmass, CP.iT, CP.iT, CP.iDmass)
                row[5] = second(CP.iP, CP.iT, CP.iDmass, CP.iT, CP.iDmass)
        self.property_calls += len(rho)
        return rows

    def pressure(self, rho, temperature):
        """Liquid pressure p(rho, T) from the EOS (density-temperature inputs, no flash)."""
        return self._property(CP.DmassT_INPUTS, rho, temperature, CP.iP, CP.iDmass, CP.iT)

    def liquid_density(self, p, temperature):
        """Liquid density rho(p, T) by a p-T flash (initialisation only)."""
        return self._property(CP.PT_INPUTS, p, temperature, CP.iDmass, CP.iP, CP.iT)


class AirMixture:
    """Liquid with an entrained free-air mass fraction x_a (constant: air travels with the liquid).

    The free-air volume fraction is ``alpha0`` at reference pressure ``p0``.  Air is
    a polytropic ideal gas, rho_a = rho_a0 (p/p0)^(1/n), rho_a0 = p0/(R_air T).
    The mixture specific volume is v = (1 - x_a)/rho_l + x_a/rho_a (`Circuit.mixture_density`).
    """

    def __init__(self, fluid: Fluid, temperature, alpha0, p0, n: float):
        self.fluid = fluid
        self.temperature = temperature
        self.p0 = p0
        self.n = n
        self.rho_a0 = p0 / (R_AIR * temperature)
        #: liquid density at p0 (p-T flash)
        self.rho_l0 = fluid.liquid_density(p0, temperature)
        air = alpha0 * self.rho_a0
        #: air mass fraction x_a = alpha0 rho_a0 / (alpha0 rho_a0 + (1 - alpha0) rho_l0)
        self.air_mass_fraction = air / (air + (1.0 - alpha0) * self.rho_l0)
