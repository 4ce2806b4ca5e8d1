"""TR-BDF2 integration of the node mass balances, Newton with exact Jacobian, tangents.

Every implicit stage has the form (three nodes, unknowns the liquid densities rho_l)

    R(rho_l) = m(rho_l, x) - m_known - beta h mdot(rho_l, x) = 0,

and the stage's new masses are *defined* as m_known + beta h mdot(rho_l): mass is
conserved to round-off whatever the Newton tolerance.  TR-BDF2 (gamma = 2 - sqrt 2,
L-stable, second order) is

    TR    m_g  = m_n + gamma h/2 (mdot_n + mdot_g)                       at t_n + gamma h
    BDF2  m_n1 = (m_g - (1-gamma)^2 m_n)/(gamma (2-gamma)) + (1-gamma)/(2-gamma) h mdot_n1.

A stage with beta = 0 makes the pressures consistent with given masses and volumes.

Tangents: with tangent vectors carried by every input of a stage (dual numbers with
three extra leading slots for the unknowns), one evaluation at the converged point
gives J = dR/drho_l and B = dR/d(inputs) . tangents; drho_l = -J^-1 B, and the total
tangent of any stage output Y is dY = Y_inputs + Y_rho drho_l.  This is the exact
derivative of the discrete scheme (implicit function theorem on each stage).

Mixed second derivatives (inputs carrying ``e``, see dual.py): a second evaluation
with rho_l carrying its total tangent drho_l gives every stage quantity's ``e``
except the term Y_rho e_rho; R = 0 along the solution gives e_rho = -J^-1 e_R.
"""
from __future__ import annotations

import math

import numpy as np

from .dual import Dual, first_order

GAMMA = 2.0 - math.sqrt(2.0)
N_UNKNOWNS = 3
_SEEDS = np.eye(N_UNKNOWNS)
#: Newton accepts a stagnating update below STAGNATION * tolerance (EOS round-off, e.g. water
#: pressures from density-temperature inputs are resolved to ~1e-4 Pa only).
STAGNATION = 1e4


class StepError(RuntimeError):
    """An implicit stage did not converge; the step must be rejected."""


def padded(v: float, tangent: np.ndarray) -> Dual:
    """Dual with free leading slots for the unknowns' seeds, then the tangent."""
    return Dual(v, np.concatenate((np.zeros(N_UNKNOWNS), tangent)))


class Stage:
    """Converged stage: liquid densities, the circuit balance (values), the node pressures and
    net mass inflows with their total tangents (padded duals), and the new masses."""

    def __init__(self, rho, balance, pressures, mdot, m_new):
        self.rho = rho
        self.balance = balance
        self.p = pressures
        self.mdot = mdot
        self.m_new = m_new


class StageSolver:
    """Newton solver with exact Jacobian for R(rho_l) = m - m_known - beta h mdot = 0."""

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

    def _newton(self, m_known, beta_h: float, x: float, u: float, rho) -> list:
        """Converged liquid densities (damped Newton, pressures kept positive).

        Stops when the largest relative pressure update e = max |dp_i| / max(p_i, p_T) is below
        the tolerance, or when it stagnates at the equation of state's round-off level
        (e < STAGNATION * tolerance and no longer halving).
        """
        rho = list(rho)
        step = None
        e_prev = math.inf
        for _ in range(self.max_iterations):
            try:
                b, r = self._residual([Dual(ri, si) for ri, si in zip(rho, _SEEDS)], m_known, beta_h, x, u,
                                      self.c_float)
            except ValueError:
                if step is None:
                    raise StepError("circuit equations not defined at the initial guess") from None
                step *= 0.5
                rho = [ri - si for ri, si in zip(rho, step)]
                continue
            try:
                step = np.linalg.solve(np.array([ri.d for ri in r]), [-ri.v for ri in r])
            except np.linalg.LinAlgError:
                raise StepError("singular Newton matrix") from None
            p = [pi.v for pi in b.p]
            dp = [b.p[i].d[i] * step[i] for i in range(N_UNKNOWNS)]
            alpha = min([1.0] + [0.9 * pi / -dpi for pi, dpi in zip(p, dp) if pi + dpi < 0.1 * pi])
            step = alpha * step
            rho = [ri + si for ri, si in zip(rho, step)]
            e = max(abs(dpi) / max(pi, self.p_floor) for pi, dpi in zip(p, dp))
            if alpha == 1.0 and (e <= self.tolerance or (e <= STAGNATION * self.tolerance and e > 0.5 * e_prev)):
                return rho
            e_prev = e
        raise StepError(f"Newton did not converge in {self.max_iterations} iterations "
                        f"(pressures {[pi.v for pi in b.p] if step is not None else '?'} Pa)")

    def solve(self, m_known, beta_h: float, x: Dual, u: float, rho_guess) -> Stage:
        """Solve one stage; m_known and x are padded duals (value + tangents, optionally ``e``)."""
        rho = self._newton([mk.v for mk in m_known], beta_h, x.v, u, rho_guess)
        b, r = self._residual([Dual(ri, si) for ri, si in zip(rho, self.tangent_seeds)],
                              [first_order(mk) for mk in m_known], beta_h, first_order(x), u, self.c_dual)
        d = np.array([ri.d for ri in r])
        jac = d[:, :N_UNKNOWNS]
        drho = -np.linalg.solve(jac, d[:, N_UNKNOWNS:])
        p, mdot = (self._total(y, drho) for y in (b.p, b.mdot))
        if x.e is not None:
            p, mdot = self._second_order(rho, drho, jac, b, m_known, beta_h, x, u)
        return Stage(rho, b, p, mdot, [mk + beta_h * md for mk, md in zip(m_known, mdot)])

    @staticmethod
    def _total(ys, drho):
        """Y with its total tangent dY = dY/dinputs + dY/drho_l drho_l (padded), for each Y of ys."""
        return [padded(y.v, y.d[N_UNKNOWNS:] + y.d[:N_UNKNOWNS] @ drho) for y in ys]

    def _second_order(self, rho, drho, jac, b, m_known, beta_h, x, u):
        """Pressures and mass inflows with total tangents and mixed second derivatives (see module doc)."""
        pairs = x.pairs
        seeds = [padded(0.0, row).d for row in drho]
        zero = pairs.zeros(len(seeds[0]))
        b2, r2 = self._residual([Dual(ri, si, zero, pairs) for ri, si in zip(rho, seeds)], m_known, beta_h, x, u,
                                self.c_dual)
        e_rho = -np.linalg.solve(jac, np.array([ri.e for ri in r2]).reshape(N_UNKNOWNS, -1)).reshape(
            (N_UNKNOWNS,) + zero.shape)

        def total(y2, y1):
            return Dual(y2.v, y2.d, y2.e + np.tensordot(y1.d[:N_UNKNOWNS], e_rho, axes=1), pairs)
        return ([total(y2, y1) for y2, y1 in zip(b2.p, b.p)],
                [total(y2, y1) for y2, y1 in zip(b2.mdot, b.mdot)])


class TRBDF2:
    """Sub-stepped TR-BDF2 over one communication step with stroke x(t) = x_k + v_k (t - t_k)."""

    def __init__(self, solver: StageSolver):
        self.solver = solver

    def consistent(self, m, x: Dual, u: float, rho_guess) -> Stage:
        """Pressures consistent with masses m at stroke x (stage with beta = 0)."""
        return self.solver.solve(m, 0.0, x, u, rho_guess)

    def advance(self, start: Stage, x0: Dual, v: Dual, u: float, h_comm: float, substeps: int) -> Stage:
        """Integrate from a consistent stage over h_comm in `substeps` TR-BDF2 steps; last stage."""
        solve = self.solver.solve
        h = h_comm / substeps
        a = 1.0 / (GAMMA * (2.0 - GAMMA))
        b = (1.0 - GAMMA) ** 2 * a
        beta2 = (1.0 - GAMMA) / (2.0 - GAMMA)
        stage = start
        for j in range(substeps):
            m_n, mdot_n = stage.m_new, stage.mdot
            m_tr = [mi + (0.5 * GAMMA * h) * md for mi, md in zip(m_n, mdot_n)]
            tr = solve(m_tr, 0.5 * GAMMA * h, x0 + v * ((j + GAMMA) * h), u, stage.rho)
            m_bdf = [a * mg - b * mi for mg, mi in zip(tr.m_new, m_n)]
            stage = solve(m_bdf, beta2 * h, x0 + v * ((j + 1) * h), u, tr.rho)
        return stage
