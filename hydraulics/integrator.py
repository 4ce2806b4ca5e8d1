"""TR-BDF2 integration of the node mass balances, Newton iterations, exact tangents.

Every implicit stage has the form (three nodes, unknowns the liquid densities rho_l)

    R(rho_l) = m(rho_l, x) - m_known - beta h mdot(rho_l, x) = 0,

and the stage's new masses are *defined* as m_known + beta h mdot(rho_l): mass is
conserved to round-off whatever the Newton tolerance.  TR-BDF2 (gamma = 2 - sqrt 2,
L-stable, second order) is

    TR    m_g  = m_n + gamma h/2 (mdot_n + mdot_g)                       at t_n + gamma h
    BDF2  m_n1 = (m_g - (1-gamma)^2 m_n)/(gamma (2-gamma)) + (1-gamma)/(2-gamma) h mdot_n1.

A stage with beta = 0 makes the pressures consistent with given masses and volumes.

Newton: CoolProp evaluates the equation of state at the three nodes to second order, and the compiled
iterations (`kernels.newton_on_expansion`) run on the balance with the pressures from its expansion about
that point, each with the exact matrix J = M - beta h Mdot (M = dm/drho_l, Mdot = dmdot/drho_l) of one
seeded evaluation; CoolProp is then called at the point reached, where the first step is Newton's for the
true equations and its size the test of convergence.  A stage starts on the expansion of the stage before,
from a guess extrapolated linearly in time through the last two stages.  The expansion only steers the
iteration: the solution is tested, and the tangents are taken, on CoolProp's values at that point.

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

Every evaluation of the balance (the seeded ones of the Newton iterations, the tangent pass) is one run of
the compiled tape of `Circuit.balance` (`kernels.evaluate`).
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
#: Newton accepts a point whose update is below this fraction of the tolerance (its remainder is quadratically
#: smaller) or moves the densities by round-off only, or when the update stagnates (see STAGNATION).
ACCEPTED_REMAINDER = 1e-4


class StepError(RuntimeError):
    """An implicit stage did not converge; the step must be rejected."""


def padded(v: float, tangent: np.ndarray) -> Dual:
    """Dual with free leading slots for the unknowns' seeds, then the tangent."""
    return Dual(v, np.concatenate((np.zeros(N_UNKNOWNS), tangent)))


class Expansion:
    """The equation of state where CoolProp last evaluated it in a stage: the liquid densities ``rho`` of the
    nodes and the rows ``eos`` (`Fluid.eos` to second order).  Newton iterates on its second-order expansion
    in the densities (`kernels.expanded_eos`); at a converged stage ``rho`` is the solution."""

    def __init__(self, rho: np.ndarray, eos: np.ndarray):
        self.rho = rho
        self.eos = eos


class Stage:
    """Converged stage: liquid densities, the flows (net valve flow into A, into B, relief, piston
    leakage; floats), the node pressures and net mass inflows with their total tangents and the new
    masses (vectors of padded duals over the nodes), and the equation of state at the solution (an
    `Expansion`)."""

    def __init__(self, rho, flows, pressures, mdot, m_new, expansion):
        self.rho = rho
        self.flows = flows
        self.p = pressures
        self.mdot = mdot
        self.m_new = m_new
        self.expansion = expansion


class StageSolver:
    """Newton solver for R(rho_l) = m - m_known - beta h mdot = 0, exact tangents at the solution.

    ``c_dual``: the circuit constants with their tangents (padded duals), ``ndir`` design directions; the
    slots of a tangent are the unknowns, the design directions and the interface directions x_k, v_k."""

    def __init__(self, circuit, c_dual, ndir: int, tolerance: float, max_iterations: int):
        self.fluid = circuit.fluid
        self.temperature = value(c_dual.temperature)
        #: the partials of the equation of state in T enter only with tangents of the temperature
        self.temperature_partials = isinstance(c_dual.temperature, Dual)
        self.ndir = ndir
        n = N_UNKNOWNS + ndir + 2
        tape = self.tape = circuit.balance_tape
        self.residual_slot = tape.n_slots - tape.n_outputs + RESIDUALS.start
        constants, constants_d = circuit.packed_constants(c_dual, n)
        #: the balance's jets: the unknowns seeded (Newton iterations), the tangent pass (every slot, mixed
        #: columns (rho_l, design) if there are design directions), the initial masses
        self.seeded = tape.jets(N_UNKNOWNS)
        self.tangents = tape.jets(n, N_UNKNOWNS + ndir if ndir else 0)
        self.first_order = tape.jets(n)
        for jets in (self.seeded, self.tangents, self.first_order):
            jets.v[BALANCE_INPUTS:tape.n_inputs] = constants
        for jets in (self.seeded, self.tangents):
            jets.d[:N_UNKNOWNS, :N_UNKNOWNS] = np.eye(N_UNKNOWNS)
        for jets in (self.tangents, self.first_order):
            jets.d[BALANCE_INPUTS:tape.n_inputs] = constants_d
        self.tolerance = tolerance
        self.max_iterations = max_iterations
        self.p_floor = value(c_dual.tank_pressure)

    def masses(self, rho_l, x: Dual) -> Dual:
        """Node masses m_i = V_i(x) rho_mix,i at liquid densities rho_l (floats or padded duals) with their
        tangents (a vector of padded duals, first order)."""
        jets = self.first_order
        for row, r in enumerate(rho_l):
            jets.d[row] = r.d if isinstance(r, Dual) else 0.0
        jets.d[STROKE_INPUT] = x.d
        rho = [value(r) for r in rho_l]
        v, d, _ = self._evaluate(jets, rho, self._eos(rho, 1), x.v, (0.0, 0.0, 0.0), 0.0, 0.0)
        return Dual(v[MASSES].copy(), d[MASSES].copy())

    def _eos(self, rho, order: int) -> np.ndarray:
        """`Fluid.eos` at the densities rho; ValueError if a pressure is not positive."""
        eos = self.fluid.eos(rho, self.temperature, order, self.temperature_partials)
        if min(eos[0, 0], eos[1, 0], eos[2, 0]) <= 0.0:
            raise ValueError(f"non-positive node pressure {eos[:, 0].tolist()} Pa")
        return eos

    @staticmethod
    def _inputs(jets, rho, x: float, m_known, beta_h: float, u: float) -> None:
        """Fill the input values of the balance on ``jets``: the stage's inputs at liquid densities rho."""
        jets.v[:BALANCE_INPUTS] = [*rho, x, *m_known, beta_h, *Circuit.openings(u)]

    def _evaluate(self, jets, rho, eos, x: float, m_known, beta_h: float, u: float):
        """The balance on ``jets`` at the stage inputs and the equation of state ``eos`` at rho: views of the
        outputs (values, d, e)."""
        self._inputs(jets, rho, x, m_known, beta_h, u)
        return jets.evaluate(eos)

    def _expansion(self, rho: np.ndarray, towards: np.ndarray | None = None) -> Expansion:
        """CoolProp's equation of state at rho; where it is not defined (no state, a pressure not positive), at
        the points halfway back towards ``towards`` (None: StepError)."""
        for _ in range(self.max_iterations):
            try:
                return Expansion(rho, self._eos(rho, 2))
            except ValueError:
                if towards is None:
                    break
                rho = 0.5 * (rho + towards)
        raise StepError(f"circuit equations not defined at liquid densities {rho.tolist()} kg/m^3")

    def _newton(self, m_known, beta_h: float, x: float, u: float, rho, expansion=None, fallback=None) -> Expansion:
        """The equation of state at the converged liquid densities.

        Each iteration calls CoolProp once, at the point the last one reached, and then runs damped Newton
        iterations on the balance with the equation of state expanded to second order about that point
        (`kernels.newton_on_expansion`, compiled).  Its first step there is Newton's step for the true
        equations, and its size, the largest relative pressure update e = max |dp_i| / max(p_i, p_T), is the
        test of convergence: the point is the solution when e is below ACCEPTED_REMAINDER of the tolerance
        (Newton's remainder is quadratically smaller) or the step moves the densities by round-off only
        (`kernels.ROUNDOFF_ULPS`), or when e no longer halves since the last point and is below STAGNATION *
        tolerance (water pressures from density-temperature inputs are resolved only to ~1e-4 Pa).  The
        iterations start at
        ``rho`` on ``expansion`` (a nearby stage's), or at ``fallback`` if the equations are not defined there;
        with no expansion, CoolProp's at ``rho``.
        """
        jets = self.seeded
        self._inputs(jets, (0.0, 0.0, 0.0), x, m_known, beta_h, u)       # the kernel sets the densities
        rho = np.array(rho, dtype=float)
        if expansion is None:
            try:
                expansion = Expansion(rho, self._eos(rho, 2))
            except ValueError:
                if fallback is None:
                    raise StepError("circuit equations not defined at the initial guess") from None
                rho, fallback = np.array(fallback, dtype=float), None
                expansion = self._expansion(rho)
        e_prev = math.inf
        centred = rho.tolist() == expansion.rho.tolist()    # then the first step is Newton's for CoolProp's equations
        for _ in range(self.max_iterations):
            reached = rho.copy()
            status, e = K.newton_on_expansion(self.tape.program, expansion.rho, expansion.eos, jets.v, jets.d,
                                              jets.e, self.residual_slot, reached, self.p_floor, self.tolerance,
                                              self.max_iterations, ACCEPTED_REMAINDER * self.tolerance)
            if status == K.UNDEFINED:
                if fallback is None:
                    raise StepError("circuit equations not defined at the initial guess")
                rho, fallback = np.array(fallback, dtype=float), None
                centred = rho.tolist() == expansion.rho.tolist()
                continue
            if status == K.SINGULAR:
                raise StepError("singular Newton matrix")
            if centred:
                stagnating = e > 0.5 * e_prev
                if status == K.ACCEPTED or e <= STAGNATION * self.tolerance and stagnating:
                    return expansion
                e_prev = e
            expansion = self._expansion(reached, rho)
            rho, centred = expansion.rho, True
        raise StepError(f"Newton did not converge in {self.max_iterations} iterations "
                        f"(pressures {expansion.eos[:, 0].tolist()} Pa)")

    def solve(self, m_known: Dual, beta_h: float, x: Dual, u: float, rho_guess, expansion=None,
              fallback=None) -> Stage:
        """Solve one stage; m_known (a vector over the nodes) and x are padded duals (value + tangents,
        optionally ``e``);
        ``expansion``: a nearby stage's, for the first Newton iterations; ``fallback``: the guess
        if the equations are not defined at ``rho_guess``.

        The tangent pass: one evaluation of the balance at the solution with the unknowns seeded, every input
        carrying its tangents (and mixed second derivatives), then `kernels.implicit_tangents`."""
        m_values = m_known.v.tolist()
        expansion = self._newton(m_values, beta_h, x.v, u, rho_guess, expansion, fallback)
        rho = expansion.rho.tolist()
        jets = self.tangents
        mixed_inputs = jets.e.shape[2] > 0
        jets.d[STROKE_INPUT] = x.d
        jets.d[KNOWN_MASS_INPUTS] = m_known.d
        if mixed_inputs:
            for rows, y in ((STROKE_INPUT, x), (KNOWN_MASS_INPUTS, m_known)):
                jets.e[rows, N_UNKNOWNS:, N_UNKNOWNS:] = 0.0 if y.e is None else y.e
        v, d, e = self._evaluate(jets, rho, expansion.eos, x.v, m_values, beta_h, u)
        tangents, mixed = K.implicit_tangents(d[:MASSES.stop], e[:MASSES.stop], self.ndir)
        pairs = x.pairs
        p, mdot = (Dual(v[rows].copy(), tangents[rows.start - PRESSURES.start:rows.stop - PRESSURES.start],
                        mixed[rows.start - PRESSURES.start:rows.stop - PRESSURES.start] if mixed_inputs else None,
                        pairs) for rows in (PRESSURES, INFLOWS))
        return Stage(rho, v[FLOWS].tolist(), p, mdot, m_known + beta_h * mdot, expansion)


class TRBDF2:
    """Sub-stepped TR-BDF2 over one communication step with stroke x(t) = x_k + v_k (t - t_k)."""

    def __init__(self, solver: StageSolver):
        self.solver = solver

    def consistent(self, m, x: Dual, u: float, rho_guess, expansion=None) -> Stage:
        """Pressures consistent with masses m at stroke x (stage with beta = 0); ``expansion``: the last
        stage's, for the first Newton iterations."""
        return self.solver.solve(m, 0.0, x, u, rho_guess, expansion)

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
            m_tr = m_n + (0.5 * GAMMA * h) * mdot_n
            tr = solve(m_tr, 0.5 * GAMMA * h, x0 + v * ((j + GAMMA) * h), u, guess, stage.expansion,
                       stage.rho)
            m_bdf = a * tr.m_new - b * m_n
            rho_n = stage.rho
            stage = solve(m_bdf, beta2 * h, x0 + v * ((j + 1) * h), u,
                          _extrapolated(tr.rho, rho_n, (1.0 - GAMMA) / GAMMA), tr.expansion, tr.rho)
            guess = _extrapolated(stage.rho, tr.rho, GAMMA / (1.0 - GAMMA))
        return stage


def _extrapolated(rho, rho_before, ratio: float) -> list:
    """Newton's initial guess rho + ratio (rho - rho_before): linear in time through the last two stages."""
    return [r + ratio * (r - rb) for r, rb in zip(rho, rho_before)]
