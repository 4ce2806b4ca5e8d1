"""TR-BDF2 integration of the node mass balances, Newton iterations, exact tangents.

Every implicit stage has the form (three nodes, unknowns the liquid densities rho_l, arrays
over the nodes)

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
while the updates contract fast, and is re-evaluated at the iterate (the float balance with
the three unknowns seeded) after an update that does not.  The matrix only steers the
iteration: the tangents are taken at the converged point.

Tangents: with tangent vectors carried by every input of a stage (dual numbers with
three extra leading slots for the unknowns), one evaluation at the converged point
gives J = dR/drho_l and B = dR/d(inputs) . tangents; drho_l = -J^-1 B, and the total
tangent of any stage output Y is dY = Y_inputs + Y_rho drho_l.  This is the exact
derivative of the discrete scheme (implicit function theorem on each stage).

Mixed second derivatives (inputs carrying ``e``, see dual.py): the same evaluation
carries ``e`` on rows (rho_l, R) and columns (rho_l, C), so it also gives the partial
second derivatives in the unknowns; the chain rule through drho_l gives every stage
quantity's total ``e`` except the term Y_rho e_rho, and R = 0 along the solution gives
e_rho = -J^-1 e_R.
"""
from __future__ import annotations

import math

import numpy as np

from .dual import Dual, MixedPairs

GAMMA = 2.0 - math.sqrt(2.0)
N_UNKNOWNS = 3
#: Newton accepts a stagnating update below STAGNATION * tolerance (EOS round-off, e.g. water
#: pressures from density-temperature inputs are resolved to ~1e-4 Pa only).
STAGNATION = 1e4
#: Newton keeps a matrix from another point while each update is at most this fraction of the last.
CHORD_CONTRACTION = 0.1
#: ... and stops when the update is below the tolerance and the next one, estimated as e^2/e_prev, below
#: this fraction of it (Newton's method leaves a quadratically small remainder; the chord, a linear one).
CHORD_REMAINDER = 1e-5


class StepError(RuntimeError):
    """An implicit stage did not converge; the step must be rejected."""


def padded(v, tangent: np.ndarray) -> Dual:
    """Dual with free leading slots for the unknowns' seeds, then the tangent (per value of an array v)."""
    return Dual(v, np.concatenate((np.zeros(np.shape(v) + (N_UNKNOWNS,)), tangent), axis=-1))


class Linearisation:
    """Partial derivatives of the balance w.r.t. the liquid densities at one point: M = dm/drho_l,
    Mdot = dmdot/drho_l, and dp_i/drho_l,i; the stage residual's Jacobian is J = M - beta h Mdot."""

    def __init__(self, mass: np.ndarray, inflow: np.ndarray, pressure: np.ndarray):
        self.mass = mass
        self.inflow = inflow
        self.pressure = pressure

    @classmethod
    def of(cls, balance) -> "Linearisation":
        """From a balance evaluated with the unknowns seeded in the leading slots."""
        k = N_UNKNOWNS
        return cls(balance.m.d[:, :k], balance.mdot.d[:, :k], np.diag(balance.p.d[:, :k]).copy())

    def matrix(self, beta_h: float) -> np.ndarray:
        """J = M - beta h Mdot."""
        return self.mass - beta_h * self.inflow


class Stage:
    """Converged stage: liquid densities, the circuit balance (values), the node pressures and
    net mass inflows with their total tangents (padded array duals), the new masses and the
    linearisation at the solution."""

    def __init__(self, rho, balance, pressures, mdot, m_new, linearisation):
        self.rho = rho
        self.balance = balance
        self.p = pressures
        self.mdot = mdot
        self.m_new = m_new
        self.linearisation = linearisation


class StageSolver:
    """Newton solver for R(rho_l) = m - m_known - beta h mdot = 0, exact tangents at the solution."""

    def __init__(self, circuit, c_float, c_dual, n_tangents: int, tolerance: float, max_iterations: int):
        self.circuit = circuit
        self.c_float = c_float
        self.c_dual = c_dual
        self.tangent_seeds = np.eye(N_UNKNOWNS, N_UNKNOWNS + n_tangents)
        self.newton_seeds = np.eye(N_UNKNOWNS)
        self.tolerance = tolerance
        self.max_iterations = max_iterations
        self.p_floor = c_float.tank_pressure

    def _residual(self, rho, m_known, beta_h, x, u, c):
        """Balance and R = m - m_known - beta h mdot at liquid densities rho (an array, float or dual)."""
        b = self.circuit.balance(rho, x, u, c)
        return b, b.m - m_known - beta_h * b.mdot

    def _linearise(self, rho, m_known, beta_h, x, u):
        """Pressures, residual values and the linearisation at rho, from one evaluation of the float
        balance with the three unknowns seeded (duals of three slots)."""
        b, r = self._residual(Dual(rho, self.newton_seeds), m_known, beta_h, x, u, self.c_float)
        return b.p.v, r.v, Linearisation.of(b)

    def _values(self, rho, m_known, beta_h, x, u):
        """Pressures and residual values at rho (floats: no derivatives)."""
        b, r = self._residual(rho, m_known, beta_h, x, u, self.c_float)
        return b.p, r

    def _newton(self, m_known, beta_h: float, x: float, u: float, rho, linearisation=None,
                fallback=None) -> np.ndarray:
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
        inverse = step = None
        e_prev = math.inf
        for _ in range(self.max_iterations):
            try:
                if newton:
                    p, r, lin = self._linearise(rho, m_known, beta_h, x, u)
                else:
                    p, r = self._values(rho, m_known, beta_h, x, u)
            except ValueError:
                if step is None and fallback is not None:
                    rho, fallback = np.array(fallback, dtype=float), None
                    continue
                if step is None:
                    raise StepError("circuit equations not defined at the initial guess") from None
                step = 0.5 * step
                rho = rho - step
                continue
            if newton or inverse is None:
                try:
                    inverse = np.linalg.inv(lin.matrix(beta_h))
                except np.linalg.LinAlgError:
                    raise StepError("singular Newton matrix") from None
            step = -(inverse @ r)
            dp = lin.pressure * step
            falling = p + dp < 0.1 * p
            alpha = min(1.0, (0.9 * p[falling] / -dp[falling]).min()) if falling.any() else 1.0
            if alpha < 1.0:
                step = alpha * step
            rho = rho + step
            e = (np.abs(dp) / np.maximum(p, self.p_floor)).max()
            stagnating = e > 0.5 * e_prev
            if alpha == 1.0 and (
                    (e <= self.tolerance and (newton or stagnating
                                              or e * e <= CHORD_REMAINDER * self.tolerance * e_prev < math.inf))
                    or (newton and e <= STAGNATION * self.tolerance and stagnating)):
                return rho
            newton = e > CHORD_CONTRACTION * e_prev
            e_prev = e
        raise StepError(f"Newton did not converge in {self.max_iterations} iterations "
                        f"(pressures {p if step is not None else '?'} Pa)")

    def solve(self, m_known: Dual, beta_h: float, x: Dual, u: float, rho_guess, linearisation=None,
              fallback=None) -> Stage:
        """Solve one stage; m_known (array) and x are padded duals (value + tangents, optionally ``e``);
        ``linearisation``: a nearby stage's, for the first Newton iterations; ``fallback``: the guess
        if the equations are not defined at ``rho_guess``."""
        rho = self._newton(m_known.v, beta_h, x.v, u, rho_guess, linearisation, fallback)
        if x.e is None:
            b, r = self._residual(Dual(rho, self.tangent_seeds), m_known, beta_h, x, u, self.c_dual)
            drho = self._implicit_tangents(r)
            p, mdot = (padded(y.v, self._total_tangent(y, drho)) for y in (b.p, b.mdot))
        else:
            b, p, mdot = self._second_order(rho, m_known, beta_h, x, u)
        return Stage(rho, b, p, mdot, m_known + beta_h * mdot, Linearisation.of(b))

    @staticmethod
    def _implicit_tangents(r):
        """drho_l = -J^-1 dR/dinputs . tangents from a residual seeded in the unknowns (J = dR/drho_l)."""
        return -np.linalg.solve(r.d[:, :N_UNKNOWNS], r.d[:, N_UNKNOWNS:])

    @staticmethod
    def _total_tangent(y, drho):
        """dY = dY/dinputs + dY/drho_l drho_l (without the unknowns' slots)."""
        return y.d[:, N_UNKNOWNS:] + y.d[:, :N_UNKNOWNS] @ drho

    def _second_order(self, rho, m_known, beta_h, x, u):
        """Balance, pressures and mass inflows with total tangents and mixed second derivatives.

        One evaluation with the unknowns seeded and mixed second derivatives on an extended layout
        (rows: every slot, of which (rho_l, R) are used; columns: (rho_l, C)) gives every partial; with
        rho_R, rho_C the unknowns' total tangents, the total mixed derivative of Y (module doc) is

            Y_RC + Y_Rrho rho_C + rho_R^T Y_rhoC + rho_R^T Y_rhorho rho_C + Y_rho e_rho,

        and e_rho = -J^-1 (the same sum for R without its last term), since R = 0 along the solution.
        """
        pairs = x.pairs
        k = N_UNKNOWNS
        interface, design = pairs.rows, pairs.cols
        # every slot as a row: slices index by views, and a row of a product depends only on that row of
        # its factors, so the unused rows (the design directions') do not touch the used ones
        extended = MixedPairs(slice(None), slice(0, design.stop))

        def lifted(y):
            """y with its mixed block moved into the extended layout (the unknowns' rows and columns zero)."""
            e = extended.zeros(y.d.shape[-1], np.shape(y.v))
            if y.e is not None:
                e[..., interface, design] = y.e
            return Dual(y.v, y.d, e, extended)

        seeded = Dual(rho, self.tangent_seeds, extended.zeros(self.tangent_seeds.shape[1], rho.shape), extended)
        b, r = self._residual(seeded, lifted(m_known), beta_h, lifted(x), u, self.c_dual)
        # all at once for the residuals R and the outputs Y = (p, mdot): rows of d and stacked blocks e
        d = np.concatenate((r.d, b.p.d, b.mdot.d))
        e = np.concatenate((r.e, b.p.e, b.mdot.e))
        jac = d[:k, :k]
        drho = -np.linalg.solve(jac, d[:k, k:])
        rho_r, rho_c = drho[:, interface.start - k:interface.stop - k], drho[:, design.start - k:design.stop - k]
        chained = (e[:, interface, k:] + e[:, interface, :k] @ rho_c
                   + rho_r.T @ (e[:, :k, k:] + e[:, :k, :k] @ rho_c))       # total mixed derivative but Y_rho e_rho
        e_rho = -np.linalg.solve(jac, chained[:k].reshape(k, -1)).reshape(chained[:k].shape)
        outputs = d[k:]
        tangents = outputs[:, k:] + outputs[:, :k] @ drho
        second = chained[k:] + np.tensordot(outputs[:, :k], e_rho, axes=1)
        p, mdot = (Dual(y.v, padded(y.v, t).d, s, pairs)
                   for y, t, s in zip((b.p, b.mdot), np.split(tangents, 2), np.split(second, 2)))
        return b, p, mdot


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
            m_tr = m_n + (0.5 * GAMMA * h) * mdot_n
            tr = solve(m_tr, 0.5 * GAMMA * h, x0 + v * ((j + GAMMA) * h), u, guess, stage.linearisation,
                       stage.rho)
            m_bdf = a * tr.m_new - b * m_n
            rho_n = stage.rho
            stage = solve(m_bdf, beta2 * h, x0 + v * ((j + 1) * h), u,
                          _extrapolated(tr.rho, rho_n, (1.0 - GAMMA) / GAMMA), tr.linearisation, tr.rho)
            guess = _extrapolated(stage.rho, tr.rho, GAMMA / (1.0 - GAMMA))
        return stage


def _extrapolated(rho, rho_before, ratio: float) -> np.ndarray:
    """Newton's initial guess rho + ratio (rho - rho_before): linear in time through the last two stages."""
    return rho + ratio * (rho - rho_before)
