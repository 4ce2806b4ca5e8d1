"""TR-BDF2 integration of the node mass balances, Newton iterations, exact tangents.

Every implicit stage has the form (three nodes, unknowns the liquid densities rho_l)

    R(rho_l) = m(rho_l, x) - m_known - beta h mdot(rho_l, x) = 0,

and the stage's new masses are *defined* as m_known + beta h mdot(rho_l): mass is
conserved to round-off whatever the Newton tolerance.  TR-BDF2 (gamma = 2 - sqrt 2,
L-stable, second order) is

    TR    m_g  = m_n + gamma h/2 (mdot_n + mdot_g)                       at t_n + gamma h
    BDF2  m_n1 = (m_g - (1-gamma)^2 m_n)/(gamma (2-gamma)) + (1-gamma)/(2-gamma) h mdot_n1.

A stage with beta = 0 makes the pressures consistent with given masses and volumes.

Newton: the iterations evaluate R in floats, from a guess extrapolated linearly in time
through the last two stages; the matrix J = M - beta h Mdot (M = dm/drho_l,
Mdot = dmdot/drho_l) starts as the previous stage's, from its converged point, is kept
while the updates contract fast, and is re-evaluated at the iterate (the balance with the
unknowns seeded) after an update that does not.  The matrix only steers the iteration: the
tangents are taken at the converged point.

Tangents: with tangent vectors carried by every input of a stage (dual numbers with
three extra leading slots for the unknowns), one evaluation at the converged point
gives J = dR/drho_l and B = dR/d(inputs) . tangents; drho_l = -J^-1 B, and the total
tangent of any stage output Y is dY = Y_inputs + Y_rho drho_l.  This is the exact
derivative of the discrete scheme (implicit function theorem on each stage).

Mixed second derivatives (inputs carrying ``e``, see dual.py): the same evaluation
carries ``e`` on rows (rho_l, R) and columns (rho_l, C), so it also gives the partial
second derivatives in the unknowns; the chain rule through drho_l gives every stage
quantity's total ``e`` except the term Y_rho e_rho, and R = 0 along the solution gives
e_rho = -J^-1 e_R (`kernels.implicit_tangents`).

Every evaluation of the balance (floats in the iterations, the seeded one for the Newton
matrix, the tangent pass) is one call of the compiled tape of `Circuit.balance`
(`kernels.evaluate`), after CoolProp's values and partials at the three nodes.
"""
from __future__ import annotations

import math

import numpy as np

from .circuit import (BALANCE_INPUTS, FLOWS, INFLOWS, KNOWN_MASS_INPUTS, MASSES, PRESSURES, RESIDUALS, STROKE_INPUT,
                      Circuit)
from .compiled import kernels as K
from .dual import Dual, value

GAMMA = 2.0 - math.sqrt(2.0)
N_UNKNOWNS = K.N_UNKNOWNS
#: Newton accepts a stagnating update below STAGNATION * tolerance (EOS round-off, e.g. water
#: pressures from density-temperature inputs are resolved to ~1e-4 Pa only).
STAGNATION = 1e4
#: Newton keeps a matrix from another point while each update is at most this fraction of the last.
CHORD_CONTRACTION = 0.1
#: ... and stops when the update is below the tolerance and the next one, estimated as e^2/e_prev, below
#: this fraction of it (Newton's method leaves a quadratically small remainder; the chord, a linear one).
CHORD_REMAINDER = 1e-5
IDENTITY = np.eye(N_UNKNOWNS)


class StepError(RuntimeError):
    """An implicit stage did not converge; the step must be rejected."""


def padded(v: float, tangent: np.ndarray) -> Dual:
    """Dual with free leading slots for the unknowns' seeds, then the tangent."""
    return Dual(v, np.concatenate((np.zeros(N_UNKNOWNS), tangent)))


class Linearisation:
    """Partial derivatives of the balance w.r.t. the liquid densities at one point: M = dm/drho_l,
    Mdot = dmdot/drho_l, and dp_i/drho_l,i; the stage residual's Jacobian is J = M - beta h Mdot."""

    def __init__(self, mass: np.ndarray, inflow: np.ndarray, pressure: np.ndarray):
        self.mass = mass
        self.inflow = inflow
        self.pressure = pressure

    def matrix(self, beta_h: float) -> np.ndarray:
        """J = M - beta h Mdot."""
        return self.mass - beta_h * self.inflow


class Stage:
    """Converged stage: liquid densities, the flows (net valve flow into A, into B, relief, piston
    leakage; floats), the node pressures and net mass inflows with their total tangents (padded
    duals), the new masses and the linearisation at the solution."""

    def __init__(self, rho, flows, pressures, mdot, m_new, linearisation):
        self.rho = rho
        self.flows = flows
        self.p = pressures
        self.mdot = mdot
        self.m_new = m_new
        self.linearisation = linearisation


class StageSolver:
    """Newton solver for R(rho_l) = m - m_known - beta h mdot = 0, exact tangents at the solution.

    ``c_dual``: the circuit constants with their tangents (padded duals), ``ndir`` design directions; the
    slots of a tangent are the unknowns, the design directions and the interface directions x_k, v_k."""

    def __init__(self, circuit, c_dual, ndir: int, tolerance: float, max_iterations: int):
        self.fluid = circuit.fluid
        self.temperature = value(c_dual.temperature)
        self.ndir = ndir
        n = N_UNKNOWNS + ndir + 2
        tape = circuit.balance_tape
        constants, constants_d = circuit.packed_constants(c_dual, n)
        #: the balance's jets: floats (Newton iterations), the unknowns seeded (Newton matrix), the tangent
        #: pass (every slot, mixed columns (rho_l, design) if there are design directions), the initial masses
        self.floats = tape.jets(0)
        self.seeded = tape.jets(N_UNKNOWNS)
        self.tangents = tape.jets(n, N_UNKNOWNS + ndir if ndir else 0)
        self.first_order = tape.jets(n)
        for jets in (self.floats, self.seeded, self.tangents, self.first_order):
            jets.v[BALANCE_INPUTS:tape.n_inputs] = constants
        for jets in (self.seeded, self.tangents):
            jets.d[:N_UNKNOWNS, :N_UNKNOWNS] = np.eye(N_UNKNOWNS)
        for jets in (self.tangents, self.first_order):
            jets.d[BALANCE_INPUTS:tape.n_inputs] = constants_d
        self.tolerance = tolerance
        self.max_iterations = max_iterations
        self.p_floor = value(c_dual.tank_pressure)

    def masses(self, rho_l, x: Dual) -> list:
        """Node masses m_i = V_i(x) rho_mix,i at liquid densities rho_l (floats or padded duals) with their
        tangents (padded duals, first order)."""
        jets = self.first_order
        for row, r in enumerate(rho_l):
            jets.d[row] = r.d if isinstance(r, Dual) else 0.0
        jets.d[STROKE_INPUT] = x.d
        rho = [value(r) for r in rho_l]
        _, (v, d, _) = self._evaluate(jets, rho, 1, x.v, (0.0, 0.0, 0.0), 0.0, 0.0)
        return [Dual(mi, di.copy()) for mi, di in zip(v[MASSES], d[MASSES])]

    def _evaluate(self, jets, rho, order: int, x: float, m_known, beta_h: float, u: float):
        """The balance on ``jets`` at the stage inputs (the equation of state to ``order``, see Fluid.eos): the
        equation of state and views of the outputs (values, d, e).  ValueError if a pressure is not positive."""
        eos = self.fluid.eos(rho, self.temperature, order)
        if min(eos[0, 0], eos[1, 0], eos[2, 0]) <= 0.0:
            raise ValueError(f"non-positive node pressure {eos[:, 0].tolist()} Pa")
        jets.v[:BALANCE_INPUTS] = [*rho, x, *m_known, beta_h, *Circuit.openings(u)]
        return eos, jets.evaluate(eos)

    def _linearise(self, rho, m_known, beta_h, x, u):
        """Pressures, residual values and the linearisation at rho: one evaluation of the balance with the
        unknowns seeded.  This matrix only steers the Newton iteration: the converged point, and so its
        tangents, do not depend on it."""
        eos, (v, d, _) = self._evaluate(self.seeded, rho, 1, x, m_known, beta_h, u)
        return eos[:, 0].copy(), v[RESIDUALS].copy(), Linearisation(d[MASSES].copy(), d[INFLOWS].copy(), eos[:, 1].copy())

    def _values(self, rho, m_known, beta_h, x, u):
        """Pressures and residual values at rho (floats: no derivatives)."""
        eos, (v, _, _) = self._evaluate(self.floats, rho, 0, x, m_known, beta_h, u)
        return eos[:, 0].copy(), v[RESIDUALS].copy()

    def _newton(self, m_known, beta_h: float, x: float, u: float, rho, linearisation=None, fallback=None) -> list:
        """Converged liquid densities (damped Newton, pressures kept positive).

        The Newton matrix J = M - beta h Mdot is kept from one iterate to the next (a chord iteration)
        while the pressure update contracts by at least CHORD_CONTRACTION per iteration.  It starts as
        ``linearisation`` (a nearby stage's converged point) and is re-evaluated at the current iterate
        when none is given and after every update that contracts less.  The iteration starts at ``rho``,
        or at ``fallback`` if the equations are not defined there.  Stops when the largest relative
        pressure update
        e = max |dp_i| / max(p_i, p_T) is below the tolerance and either J was evaluated at that iterate
        (a Newton step: quadratic remainder), or the estimated next update e^2/e_prev is below
        CHORD_REMAINDER of it, or e stagnates (no longer halving after updates that contracted at least
        CHORD_CONTRACTION: the round-off level of the equation of state); or, after a Newton step, when e
        stagnates below STAGNATION * tolerance (water pressures from density-temperature inputs are
        resolved only to ~1e-4 Pa).
        """
        rho = np.array(rho, dtype=float)
        lin = linearisation
        newton = lin is None
        inverse = None
        step = np.zeros(N_UNKNOWNS)
        stepped = False
        e_prev = math.inf
        for _ in range(self.max_iterations):
            try:
                if newton:
                    p, r, lin = self._linearise(rho, m_known, beta_h, x, u)
                else:
                    p, r = self._values(rho, m_known, beta_h, x, u)
            except ValueError:
                if not stepped and fallback is not None:
                    rho, fallback = np.array(fallback, dtype=float), None
                    continue
                if not stepped:
                    raise StepError("circuit equations not defined at the initial guess") from None
                step *= 0.5
                rho -= step
                continue
            if newton or inverse is None:
                inverse = K.solve(lin.matrix(beta_h), IDENTITY)
                if not np.isfinite(inverse).all():
                    raise StepError("singular Newton matrix")
            alpha, e = K.newton_update(inverse, r, p, lin.pressure, self.p_floor, rho, step)
            stepped = True
            stagnating = e > 0.5 * e_prev
            if alpha == 1.0 and (
                    (e <= self.tolerance and (newton or stagnating
                                              or e * e <= CHORD_REMAINDER * self.tolerance * e_prev < math.inf))
                    or (newton and e <= STAGNATION * self.tolerance and stagnating)):
                return rho.tolist()
            newton = e > CHORD_CONTRACTION * e_prev
            e_prev = e
        raise StepError(f"Newton did not converge in {self.max_iterations} iterations "
                        f"(pressures {p.tolist() if stepped else '?'} Pa)")

    def solve(self, m_known, beta_h: float, x: Dual, u: float, rho_guess, linearisation=None,
              fallback=None) -> Stage:
        """Solve one stage; m_known and x are padded duals (value + tangents, optionally ``e``);
        ``linearisation``: a nearby stage's, for the first Newton iterations; ``fallback``: the guess
        if the equations are not defined at ``rho_guess``.

        The tangent pass: one evaluation of the balance at the solution with the unknowns seeded, every input
        carrying its tangents (and mixed second derivatives), then `kernels.implicit_tangents`."""
        m_values = [mk.v for mk in m_known]
        rho = self._newton(m_values, beta_h, x.v, u, rho_guess, linearisation, fallback)
        jets = self.tangents
        mixed_inputs = jets.e.shape[2] > 0
        jets.d[STROKE_INPUT] = x.d
        jets.d[KNOWN_MASS_INPUTS] = [mk.d for mk in m_known]
        if mixed_inputs:
            for row, y in zip((STROKE_INPUT, *range(KNOWN_MASS_INPUTS.start, KNOWN_MASS_INPUTS.stop)), (x, *m_known)):
                jets.e[row, N_UNKNOWNS:, N_UNKNOWNS:] = 0.0 if y.e is None else y.e
        eos, (v, d, e) = self._evaluate(jets, rho, 2 if mixed_inputs else 1, x.v, m_values, beta_h, u)
        tangents, mixed = K.implicit_tangents(d[:MASSES.stop], e[:MASSES.stop], self.ndir)
        pairs = x.pairs
        totals = [Dual(y, dy, ey if mixed_inputs else None, pairs) for y, dy, ey in
                  zip(v[PRESSURES.start:INFLOWS.stop].tolist(), tangents, mixed)]
        p, mdot = totals[:3], totals[3:6]
        linearisation = Linearisation(d[MASSES, :N_UNKNOWNS].copy(), d[INFLOWS, :N_UNKNOWNS].copy(), eos[:, 1].copy())
        return Stage(rho, v[FLOWS].tolist(), p, mdot, [mk + beta_h * md for mk, md in zip(m_known, mdot)],
                     linearisation)


class TRBDF2:
    """Sub-stepped TR-BDF2 over one communication step with stroke x(t) = x_k + v_k (t - t_k)."""

    def __init__(self, solver: StageSolver):
        self.solver = solver

    def consistent(self, m, x: Dual, u: float, rho_guess, linearisation=None) -> Stage:
        """Pressures consistent with masses m at stroke x (stage with beta = 0); ``linearisation``: the
        last stage's, for the first Newton iterations."""
        return self.solver.solve(m, 0.0, x, u, rho_guess, linearisation)

    def advance(self, start: Stage, x0: Dual, v: Dual, u: float, h_comm: float, substeps: int) -> Stage:
        """Integrate from a consistent stage over h_comm in `substeps` TR-BDF2 steps; last stage."""
        solve = self.solver.solve
        h = h_comm / substeps
        a = 1.0 / (GAMMA * (2.0 - GAMMA))
        b = (1.0 - GAMMA) ** 2 * a
        beta2 = (1.0 - GAMMA) / (2.0 - GAMMA)
        stage = start
        guess = start.rho
        for j in range(substeps):
            m_n, mdot_n = stage.m_new, stage.mdot
            m_tr = [mi + (0.5 * GAMMA * h) * md for mi, md in zip(m_n, mdot_n)]
            tr = solve(m_tr, 0.5 * GAMMA * h, x0 + v * ((j + GAMMA) * h), u, guess, stage.linearisation,
                       stage.rho)
            m_bdf = [a * mg - b * mi for mg, mi in zip(tr.m_new, m_n)]
            rho_n = stage.rho
            stage = solve(m_bdf, beta2 * h, x0 + v * ((j + 1) * h), u,
                          _extrapolated(tr.rho, rho_n, (1.0 - GAMMA) / GAMMA), tr.linearisation, tr.rho)
            guess = _extrapolated(stage.rho, tr.rho, GAMMA / (1.0 - GAMMA))
        return stage


def _extrapolated(rho, rho_before, ratio: float) -> list:
    """Newton's initial guess rho + ratio (rho - rho_before): linear in time through the last two stages."""
    return [r + ratio * (r - rb) for r, rb in zip(rho, rho_before)]
