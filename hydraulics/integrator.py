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
while the updates contract fast, and is re-evaluated at the iterate (forward differences
of the float balance) after an update that does not.  The matrix only steers the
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
#: Relative density step of the forward differences that give the Newton matrix at an iterate.
DIFFERENCE_STEP = 1e-9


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

    @classmethod
    def of(cls, balance) -> "Linearisation":
        """From a balance evaluated with the unknowns seeded in the leading slots."""
        rows = lambda ys: np.array([y.d[:N_UNKNOWNS] for y in ys])
        return cls(rows(balance.m), rows(balance.mdot), np.diag(rows(balance.p)).copy())

    def matrix(self, beta_h: float) -> np.ndarray:
        """J = M - beta h Mdot."""
        return self.mass - beta_h * self.inflow


class Stage:
    """Converged stage: liquid densities, the circuit balance (values), the node pressures and
    net mass inflows with their total tangents (padded duals), the new masses and the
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
        self.tolerance = tolerance
        self.max_iterations = max_iterations
        self.p_floor = c_float.tank_pressure

    def _residual(self, rho, m_known, beta_h, x, u, c):
        """Balance and R = m - m_known - beta h mdot at liquid densities rho (duals)."""
        b = self.circuit.balance(rho, x, u, c)
        return b, [mi - mk - beta_h * md for mi, mk, md in zip(b.m, m_known, b.mdot)]

    def _linearise(self, rho, m_known, beta_h, x, u):
        """Pressures, residual values and the linearisation at rho by forward differences of the float
        balance, column j from rho_j + delta_j with delta_j = DIFFERENCE_STEP rho_j.  This matrix only
        steers the Newton iteration: the converged point, and so its tangents, do not depend on it."""
        base = self.circuit.balance(rho, x, u, self.c_float)
        columns = []
        for j in range(N_UNKNOWNS):
            shifted = list(rho)
            shifted[j] = rho[j] * (1.0 + DIFFERENCE_STEP)
            b = self.circuit.balance(shifted, x, u, self.c_float)
            delta = shifted[j] - rho[j]
            columns.append([[(yj - y0) / delta for yj, y0 in zip(getattr(b, name), getattr(base, name))]
                            for name in ("m", "mdot", "p")])
        mass, inflow, pressure = (np.array([col[k] for col in columns]).T for k in range(3))
        r = [mi - mk - beta_h * md for mi, mk, md in zip(base.m, m_known, base.mdot)]
        return base.p, r, Linearisation(mass, inflow, np.diag(pressure).copy())

    def _values(self, rho, m_known, beta_h, x, u):
        """Pressures and residual values at rho (floats: no derivatives)."""
        b, r = self._residual(rho, m_known, beta_h, x, u, self.c_float)
        return b.p, r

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
        rho = list(rho)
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
                    rho, fallback = list(fallback), None
                    continue
                if step is None:
                    raise StepError("circuit equations not defined at the initial guess") from None
                step = [0.5 * si for si in step]
                rho = [ri - si for ri, si in zip(rho, step)]
                continue
            if newton or inverse is None:
                try:
                    inverse = np.linalg.inv(lin.matrix(beta_h))
                except np.linalg.LinAlgError:
                    raise StepError("singular Newton matrix") from None
            step = (-(inverse @ r)).tolist()
            dp = [dpdrho * si for dpdrho, si in zip(lin.pressure, step)]
            alpha = min([1.0] + [0.9 * pi / -dpi for pi, dpi in zip(p, dp) if pi + dpi < 0.1 * pi])
            if alpha < 1.0:
                step = [alpha * si for si in step]
            rho = [ri + si for ri, si in zip(rho, step)]
            e = max(abs(dpi) / max(pi, self.p_floor) for pi, dpi in zip(p, dp))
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

    def solve(self, m_known, beta_h: float, x: Dual, u: float, rho_guess, linearisation=None,
              fallback=None) -> Stage:
        """Solve one stage; m_known and x are padded duals (value + tangents, optionally ``e``);
        ``linearisation``: a nearby stage's, for the first Newton iterations; ``fallback``: the guess
        if the equations are not defined at ``rho_guess``."""
        rho = self._newton([mk.v for mk in m_known], beta_h, x.v, u, rho_guess, linearisation, fallback)
        if x.e is None:
            b, r = self._residual([Dual(ri, si) for ri, si in zip(rho, self.tangent_seeds)], m_known, beta_h, x, u,
                                  self.c_dual)
            jac, drho = self._implicit_tangents(r)
            p, mdot = ([padded(y.v, self._total_tangent(y, drho)) for y in ys] for ys in (b.p, b.mdot))
        else:
            b, p, mdot = self._second_order(rho, m_known, beta_h, x, u)
        return Stage(rho, b, p, mdot, [mk + beta_h * md for mk, md in zip(m_known, mdot)], Linearisation.of(b))

    @staticmethod
    def _implicit_tangents(r):
        """J = dR/drho_l and drho_l = -J^-1 dR/dinputs . tangents from a residual seeded in the unknowns."""
        d = np.array([ri.d for ri in r])
        jac = d[:, :N_UNKNOWNS]
        return jac, -np.linalg.solve(jac, d[:, N_UNKNOWNS:])

    @staticmethod
    def _total_tangent(y, drho):
        """dY = dY/dinputs + dY/drho_l drho_l (without the unknowns' slots)."""
        return y.d[N_UNKNOWNS:] + y.d[:N_UNKNOWNS] @ drho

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
        zero = extended.zeros(len(x.d))

        def lifted(y):
            """y with its mixed block moved into the extended layout (the unknowns' rows and columns zero)."""
            e = zero.copy()
            if y.e is not None:
                e[interface, design] = y.e
            return Dual(y.v, y.d, e, extended)

        b, r = self._residual([Dual(ri, si, zero, extended) for ri, si in zip(rho, self.tangent_seeds)],
                              [lifted(mk) for mk in m_known], beta_h, lifted(x), u, self.c_dual)
        # all at once for the residuals R and the outputs Y = (p, mdot): rows of d and stacked blocks e
        ys = r + b.p + b.mdot
        d = np.array([y.d for y in ys])
        e = np.array([zero if y.e is None else y.e for y in ys])
        jac = d[:k, :k]
        drho = -np.linalg.solve(jac, d[:k, k:])
        rho_r, rho_c = drho[:, interface.start - k:interface.stop - k], drho[:, design.start - k:design.stop - k]
        chained = (e[:, interface, k:] + e[:, interface, :k] @ rho_c
                   + rho_r.T @ (e[:, :k, k:] + e[:, :k, :k] @ rho_c))       # total mixed derivative but Y_rho e_rho
        e_rho = -np.linalg.solve(jac, chained[:k].reshape(k, -1)).reshape(chained[:k].shape)
        outputs = d[k:]
        tangents = outputs[:, k:] + outputs[:, :k] @ drho
        second = chained[k:] + np.tensordot(outputs[:, :k], e_rho, axes=1)
        total = [Dual(y.v, padded(0.0, dy).d, ey, pairs) for y, dy, ey in zip(ys[k:], tangents, second)]
        return b, total[:k], total[k:]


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
