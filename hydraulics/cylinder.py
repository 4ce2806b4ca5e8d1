"""In-process co-simulation model of the cylinder circuit, with directional derivatives.

A master (or the FMU adapter) calls ``set_inputs`` then ``do_step(t, dt)``, which
returns :class:`CylinderOutputs`.  Within a step the stroke is x(t) = x_k + v_k (t - t_k)
and the velocity v_k, so volume changes and velocity stay consistent.

Directions: ``ndir`` design directions i, each with stroke/velocity input tangents
per step and an optional constant parameter seed (``parameter_seeds[i]``: mapping
parameter name -> d parameter / d design).  Two further step-local directions give
the interface Jacobian dF(t_k+1)/dx_k and dF(t_k+1)/dv_k; with design directions, the
mixed second derivatives between the two groups (dual.py) give its design tangents
∇(dF/dx_k), ∇(dF/dv_k), so that a master whose coupling gains are this Jacobian can
differentiate exactly what it runs.
"""
from __future__ import annotations

import copy
from dataclasses import dataclass
from typing import Mapping, Optional, Sequence

import numpy as np

from .circuit import DIFFERENTIABLE, FORCE_INPUTS, Circuit, CircuitParameters, ParameterError
from .fluid import FluidError
from .dual import Dual, MixedPairs, value
from .integrator import N_UNKNOWNS, Expansion, StageSolver, StepError, TRBDF2, padded

#: the force tape reads no equation of state
_NO_EOS = np.zeros((3, 6))


@dataclass
class CylinderOutputs:
    """Outputs at the end of a step; *_tangent arrays hold one entry per design direction."""

    force: float                     #: rod force, positive extending [N]
    force_tangent: np.ndarray        #: dF/d(design) [N/design unit]
    pressure_p: float                #: pump line pressure [Pa]
    pressure_a: float                #: piston chamber pressure [Pa]
    pressure_b: float                #: rod chamber pressure [Pa]
    pressure_p_tangent: np.ndarray   #: dp_P/d(design) [Pa/design unit]
    pressure_a_tangent: np.ndarray   #: dp_A/d(design) [Pa/design unit]
    pressure_b_tangent: np.ndarray   #: dp_B/d(design) [Pa/design unit]
    flow_a: float                    #: net valve flow into chamber A [m^3/s]
    flow_b: float                    #: net valve flow into chamber B [m^3/s]
    flow_relief: float               #: relief valve flow to tank [m^3/s]
    flow_leakage: float              #: piston leakage A -> B [m^3/s]
    dforce_dstroke: float            #: dF(t_k+1)/dx_k [N/m]
    dforce_dvelocity: float          #: dF(t_k+1)/dv_k [N s/m]
    dforce_dstroke_tangent: np.ndarray    #: ∇(dF/dx_k) [N/m/design unit]
    dforce_dvelocity_tangent: np.ndarray  #: ∇(dF/dv_k) [N s/m/design unit]


@dataclass
class CylinderState:
    """Integrator state: node masses and their tangents, last liquid densities, time."""

    time: float
    mass: np.ndarray          #: node masses P, A, B [kg]
    mass_tangent: np.ndarray  #: (3, ndir) mass tangents [kg/design unit]
    rho_liquid: list          #: Newton guess: liquid densities P, A, B [kg/m^3]
    expansion: Optional[Expansion] = None  #: the equation of state at the last stage's solution


class HydraulicCylinder:
    """Cylinder circuit model: parameters, state, inputs with tangents, TR-BDF2 steps."""

    def __init__(self, params: Optional[CircuitParameters] = None, ndir: int = 0,
                 parameter_seeds: Optional[Sequence[Mapping[str, float]]] = None):
        self.params = params or CircuitParameters()
        self.circuit = Circuit(self.params)
        self.ndir = ndir
        n_tan = ndir + 2
        self._ix, self._iv = N_UNKNOWNS + ndir, N_UNKNOWNS + ndir + 1
        #: mixed second derivatives: interface slots (x_k, v_k) against the design directions
        self._pairs = MixedPairs(slice(self._ix, self._iv + 1), slice(N_UNKNOWNS, N_UNKNOWNS + ndir)) if ndir else None
        seeds = np.zeros((len(DIFFERENTIABLE), n_tan))
        for i, seed in enumerate(parameter_seeds or ()):
            for name, value in seed.items():
                if name not in DIFFERENTIABLE:
                    raise ParameterError(name, f"is not a differentiable circuit parameter ({', '.join(DIFFERENTIABLE)})")
                seeds[DIFFERENTIABLE.index(name), i] = value
        values = {n: getattr(self.params, n) for n in DIFFERENTIABLE}
        duals = {n: (padded(v, s) if s.any() else v) for (n, v), s in zip(values.items(), seeds)}
        self._c_float = self.circuit.constants(values)
        self._c = self.circuit.constants(duals)
        self.mixture = self._c_float.mixture  #: fluid-air mixture at the parameter values
        self._solver = StageSolver(self.circuit, self._c, ndir, self.params.newton_tolerance,
                                   self.params.max_newton_iterations)
        self._integrator = TRBDF2(self._solver)
        constants, constants_d = self.circuit.packed_constants(self._c, N_UNKNOWNS + n_tan)
        #: the force tape's jets: inputs p_A, p_B, x, v, then the constants
        self._force_jets = self.circuit.force_tape.jets(N_UNKNOWNS + n_tan, N_UNKNOWNS + ndir if ndir else 0)
        self._force_jets.v[FORCE_INPUTS:FORCE_INPUTS + len(constants)] = constants
        self._force_jets.d[FORCE_INPUTS:FORCE_INPUTS + len(constants)] = constants_d
        self.set_inputs(0.0, 0.0, 0.0)
        self.set_holding_force(0.0)
        self.state: Optional[CylinderState] = None

    def set_inputs(self, stroke: float, velocity: float, command: float,
                   stroke_tangent: Optional[Sequence[float]] = None,
                   velocity_tangent: Optional[Sequence[float]] = None) -> None:
        """Inputs held over the next step: stroke [m], velocity [m/s], valve command [-1..1], tangents."""
        self._x = self._input(stroke, stroke_tangent, self._ix)
        self._v = self._input(velocity, velocity_tangent, self._iv)
        self._u = float(command)

    def set_holding_force(self, force: float, tangent: Optional[Sequence[float]] = None) -> None:
        """Rod force [N] (and its design tangents) that chamber A's initial pressure balances when
        `initial_force_balance` is set (the mechanism's static start); read by `initialize`."""
        d = np.zeros(N_UNKNOWNS + self.ndir + 2)
        if tangent is not None:
            d[N_UNKNOWNS:N_UNKNOWNS + self.ndir] = tangent
        self._holding_force = Dual(float(force), d)

    def initial_pressures(self) -> list:
        """Initial node pressures P, A, B [Pa] (floats or padded duals): the parameters', or with
        `initial_force_balance` chamber A's from F(p_A, p_B, x0, v0) = F_hold, which is linear in p_A:
        p_A = p_T + (F_hold − F(p_T, p_B, x0, v0)) / A_A."""
        c = self._c
        if not self.params.initial_force_balance:
            return [c.initial_pressure_p, c.initial_pressure_a, c.initial_pressure_b]
        tank = Dual(value(c.tank_pressure), np.zeros(N_UNKNOWNS + self.ndir + 2))
        rest, d_rest, _ = self._force(tank, self._first_order(c.initial_pressure_b), self._first_order(self._x),
                                      self._first_order(self._v))
        p_a = tank + (self._holding_force - Dual(rest, d_rest)) / c.area_a
        pressure, p_max = float(p_a.v), self.circuit.fluid.limits()[2]
        if not (np.isfinite(pressure) and 0.0 < pressure <= p_max):
            raise StepError(f"holding_force: {self._holding_force.v!r} N needs chamber A at {pressure:g} Pa "
                            f"(initial_force_balance), not a pressure in (0, {p_max:g}] Pa, the range of the "
                            f"'{self.params.fluid}' equation of state")
        try:
            self.circuit.fluid.check_liquid(pressure, value(c.temperature))
        except FluidError as exc:
            raise StepError(f"holding_force: {self._holding_force.v!r} N needs chamber A at {pressure:g} Pa "
                            f"(initial_force_balance): {exc}") from None
        return [c.initial_pressure_p, p_a, c.initial_pressure_b]

    def _first_order(self, y) -> Dual:
        """A float or a dual as a padded first-order dual."""
        if isinstance(y, Dual):
            return Dual(y.v, y.d.copy())
        return Dual(float(y), np.zeros(N_UNKNOWNS + self.ndir + 2))

    def _input(self, value: float, tangent, interface_slot: int) -> Dual:
        d = np.zeros(N_UNKNOWNS + self.ndir + 2)
        if tangent is not None:
            d[N_UNKNOWNS:N_UNKNOWNS + self.ndir] = tangent
        d[interface_slot] = 1.0
        if self._pairs is None:
            return Dual(float(value), d)
        return Dual(float(value), d, self._pairs.zeros(len(d)), self._pairs)

    def initialize(self, time: float = 0.0) -> CylinderOutputs:
        """Fill the chambers at the initial pressures for the current stroke input; outputs now."""
        self._check_volumes(self._x.v)
        c = self._c
        rho_l = self.circuit.liquid_densities(self.initial_pressures(), c)
        m = self._solver.masses(rho_l, self._x)
        rho = [value(r) for r in rho_l]
        self.state = CylinderState(time, m.v, self._design_tangents(m), rho)
        stage = self._integrator.consistent(self._masses(), self._x, self._u, rho)
        self.state.expansion = stage.expansion
        return self._outputs(stage, self._x)

    def _check_volumes(self, *strokes: float) -> None:
        """Raise StepError if a stroke leaves a chamber with no volume (V_i <= 0)."""
        for x in strokes:
            v = self.circuit.volumes(x, self._c_float)
            if min(v) <= 0.0 or not np.isfinite(x):
                raise StepError(f"stroke {x!r} m empties a chamber (volumes P, A, B = {v} m^3)")

    def _design_tangents(self, y: Dual) -> np.ndarray:
        """Design-direction part of the tangents of a vector of padded duals, (3, ndir)."""
        return y.d[:, N_UNKNOWNS:N_UNKNOWNS + self.ndir].copy()

    def _masses(self) -> Dual:
        """State masses as a vector of padded duals; the interface slots start at zero each step."""
        s = self.state
        d = np.zeros((len(s.mass), N_UNKNOWNS + self.ndir + 2))
        d[:, N_UNKNOWNS:N_UNKNOWNS + self.ndir] = s.mass_tangent
        return Dual(s.mass.copy(), d)

    def do_step(self, time: float, dt: float) -> CylinderOutputs:
        """Advance the state from time to time + dt; state unchanged if StepError is raised."""
        if self.state is None:
            raise StepError("initialize() must be called before do_step()")
        if not dt > 0.0:
            raise StepError(f"communication step must be > 0, got {dt!r}")
        self._check_volumes(self._x.v, self._x.v + self._v.v * dt)
        integ = self._integrator
        start = integ.consistent(self._masses(), self._x, self._u, self.state.rho_liquid, self.state.expansion)
        end = integ.advance(start, self._x, self._v, self._u, dt, self.params.substeps)
        out = self._outputs(end, self._x + self._v * dt)
        self.state = CylinderState(time + dt, end.m_new.v.copy(), self._design_tangents(end.m_new), list(end.rho),
                                   end.expansion)
        return out

    def _force(self, p_a: Dual, p_b: Dual, x: Dual, v: Dual):
        """Rod force (`Circuit.force`, its compiled tape): value, tangent (padded) and the mixed block between the
        interface and the design directions (None without design directions)."""
        jets = self._force_jets
        for row, y in enumerate((p_a, p_b, x, v)):
            jets.v[row], jets.d[row] = y.v, y.d
            if self.ndir:
                jets.e[row, N_UNKNOWNS:, N_UNKNOWNS:] = 0.0 if y.e is None else y.e
        f, df, ef = jets.evaluate(_NO_EOS)
        return f[0], df[0].copy(), ef[0, N_UNKNOWNS:, N_UNKNOWNS:].copy() if self.ndir else None

    def _outputs(self, stage, x: Dual) -> CylinderOutputs:
        p = stage.p
        f, df, ef = self._force(p[1], p[2], x, self._v)
        flow_a, flow_b, flow_relief, flow_leakage = stage.flows
        nd = slice(N_UNKNOWNS, N_UNKNOWNS + self.ndir)
        values = [f, *p.v, *stage.flows, df[self._ix], df[self._iv]]
        if not (np.isfinite(values).all() and np.isfinite(df).all() and np.isfinite(p.d).all()
                and (ef is None or np.isfinite(ef).all())):
            raise StepError(f"non-finite outputs at t={self.state.time:g} s")
        p_p, p_a, p_b = p.v.tolist()
        return CylinderOutputs(
            force=f, force_tangent=df[nd].copy(),
            pressure_p=p_p, pressure_a=p_a, pressure_b=p_b,
            pressure_p_tangent=p.d[0, nd].copy(), pressure_a_tangent=p.d[1, nd].copy(),
            pressure_b_tangent=p.d[2, nd].copy(),
            flow_a=flow_a, flow_b=flow_b, flow_relief=flow_relief, flow_leakage=flow_leakage,
            dforce_dstroke=df[self._ix], dforce_dvelocity=df[self._iv],
            dforce_dstroke_tangent=ef[0].copy() if ef is not None else np.zeros(self.ndir),
            dforce_dvelocity_tangent=ef[1].copy() if ef is not None else np.zeros(self.ndir))

    def get_state(self) -> CylinderState:
        """Deep copy of the state (for rollback or iteration by a master)."""
        return copy.deepcopy(self.state)

    def set_state(self, state: CylinderState) -> None:
        """Restore a state obtained from get_state()."""
        self.state = copy.deepcopy(state)


def simulate(model: HydraulicCylinder, dt: float, stroke, velocity, command,
             stroke_tangent=None, velocity_tangent=None) -> dict:
    """Run ``model`` over prescribed inputs sampled at t_k = k dt, k = 0..N (held over step k).

    Returns the outputs at t_0 (after initialize) .. t_N as arrays keyed by
    CylinderOutputs field name (tangents: shape (N+1, ndir)), plus ``time``.
    """
    n = len(stroke)
    zeros = np.zeros((n, model.ndir))
    st = zeros if stroke_tangent is None else np.asarray(stroke_tangent, dtype=float)
    vt = zeros if velocity_tangent is None else np.asarray(velocity_tangent, dtype=float)
    model.set_inputs(stroke[0], velocity[0], command[0], st[0], vt[0])
    rows = [model.initialize()]
    for k in range(n - 1):
        model.set_inputs(stroke[k], velocity[k], command[k], st[k], vt[k])
        rows.append(model.do_step(k * dt, dt))
    out = {f: np.array([getattr(r, f) for r in rows]) for f in CylinderOutputs.__dataclass_fields__}
    out["time"] = dt * np.arange(n)
    return out
