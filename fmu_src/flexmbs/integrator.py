"""Generalized-α stepper for the index-1 DAE, with direct-differentiation tangents.

Generalized-α (Chung & Hulbert 1993; Arnold & Brüls 2007 for the DAE form) with
spectral radius ρ∞:  α_m = (2ρ∞ − 1)/(ρ∞ + 1), α_f = ρ∞/(ρ∞ + 1), γ = ½ − α_m + α_f,
β = ¼(γ + ½)².  Per step the unknowns z = [q̈_{n+1}, λ_{n+1}] solve F(z) = 0 with

    (1 − α_m) a_{n+1} + α_m a_n = (1 − α_f) q̈_{n+1} + α_f q̈_n
    q_{n+1}  = q_n + h q̇_n + h²(½ − β) a_n + h² β a_{n+1}
    q̇_{n+1}  = q̇_n + h(1 − γ) a_n + h γ a_{n+1}

so ∂q/∂q̈ = β' = h²β(1 − α_f)/(1 − α_m), ∂q̇/∂q̈ = γ' = hγ(1 − α_f)/(1 − α_m), and the
Newton iteration matrix is S = J_z + γ' J_q̇ + β' J_q.  Predictor

    z⁰ = (1 − ρ∞) z_n + ρ∞ z_{n−1},   z = [q̈, λ]   (z⁰ = z_n on the first step),

exact for constant z and for a sequence (−ρ∞)^n: for ωh → ∞ all eigenvalues of the scheme's
amplification matrix tend to −ρ∞, so a mode the step does not resolve alternates in sign and
shrinks by about ρ∞ per step.  Corrector: Newton–Raphson; the factorised S is reused across
iterations and steps (modified Newton) and refreshed at the current iterate when the
contraction is slower than 0.2 per iteration or the correction grows (`jacobian_reuse=False`
gives full Newton).

Design sensitivities (eq. 2–3 of the method, continued through the discrete scheme):
differentiating F(z_{n+1}(d); q_{n+1}(d), q̇_{n+1}(d), d) = 0 gives, per direction j,

    S ∇z = −(∇_d F + J_q ∇q_pred + J_q̇ ∇q̇_pred)

where ∇q_pred, ∇q̇_pred are the parts of ∇q_{n+1}, ∇q̇_{n+1} that do not depend on
∇q̈_{n+1}, and ∇_d F is the pseudo-load (body residuals evaluated with the invariant
tangents, plus −∇F ∂ℓ/∂q of actuators whose u, k, c carry tangents).  This needs S at the
converged point: with tangents, the Newton iteration that is expected to be the last one
(predicted correction ‖Δz_k‖²/‖Δz_{k−1}‖ ≤ tol) is made with a fresh S, and the step only
converges on a fresh iteration whose correction is below tol, so that S is the matrix at
the result up to tol; all directions reuse its LU (and so does the next step's Newton).
The tangents are then advanced by the same update formulas as the values.
"""
import time
import warnings

import numpy as np
import scipy.linalg as sla
import scipy.sparse.linalg as spla

from .bodies import BodySet, common_state
from .compiled import kernels
from .forces import ActuatorTangents
from .numerics import limit_blas_threads
from .statics import static_equilibrium

GETRF, GETRS = sla.get_lapack_funcs(('getrf', 'getrs'), dtype=np.float64)


class SolverError(RuntimeError):
    """A failed step: names the time, the step number and the cause."""

    def __init__(self, t, step, cause):
        super().__init__(f"solver failed at t = {t:.6g} s (step {step}): {cause}")
        self.t, self.step, self.cause = t, step, cause


def alpha_parameters(rho_inf):
    """(α_m, α_f, γ, β) of generalized-α for spectral radius ρ∞ ∈ [0, 1]."""
    if not 0.0 <= rho_inf <= 1.0:
        raise ValueError(f"rho_inf must be in [0, 1], got {rho_inf}")
    am = (2.0 * rho_inf - 1.0) / (rho_inf + 1.0)
    af = rho_inf / (rho_inf + 1.0)
    gamma = 0.5 - am + af
    return am, af, gamma, 0.25 * (gamma + 0.5) ** 2


class _Factor:
    """LU of the iteration matrix, dense below `dense_limit` unknowns (LAPACK getrf/getrs), SuperLU above."""

    def __init__(self, S):
        self.dense = isinstance(S, np.ndarray)
        if self.dense:
            # the LAPACK routines themselves: scipy.linalg.lu_factor/lu_solve wrap them with array
            # checks that cost about as much as a solve at N ≈ 100 (docs/benchmarks.md, issue 13)
            lu, piv, info = GETRF(S, overwrite_a=True)     # S is the stepper's own fresh matrix
            if info < 0:
                raise ValueError(f"getrf: illegal argument {-info}")
            self.lu = (lu, piv)                            # info > 0 (a zero pivot): the pivot check decides
        else:
            self.lu = spla.splu(S, permc_spec='COLAMD')

    def solve(self, b):
        """Solve for one right-hand side (N,) or several (N, k) at once (BLAS runs single-threaded,
        `numerics.limit_blas_threads`)."""
        if not self.dense:
            return self.lu.solve(b)
        x, info = GETRS(*self.lu, b)
        if info < 0:
            raise ValueError(f"getrs: illegal argument {-info}")
        return x

    def correct(self, F, z, n):
        """z += dz, the Newton correction dz = −S⁻¹F, in place; returns the scaled correction
        (`kernels.scaled_correction`), or NaN (z untouched) if F or dz is not finite (`kernels.newton_update`)."""
        dz = self.solve(F)
        np.negative(dz, out=dz)
        return kernels.newton_update(F, dz, z, n)


class GeneralizedAlpha:
    """Stepper object: `initialize()`, then `step()` advances by h; state in plain attributes.

    `tangents` (optional) is a `DesignTangents`: per-direction invariant tangents of the
    bodies; with it, ∇q, ∇q̇, ∇q̈, ∇a, ∇λ are advanced with the values.
    """

    #: a kept matrix is refreshed after an iteration that contracts the correction by less than this
    SLOWEST_CONTRACTION = 0.2

    def __init__(self, system, q0, qd0, h, t0=0.0, rho_inf=0.8, tol=1e-10, max_iter=25,
                 dense_limit=250, tangents=None, jacobian_reuse=True):
        if not h > 0.0:
            raise ValueError(f"step size h must be positive, got {h}")
        limit_blas_threads()
        self.sys = system
        self.h, self.rho_inf, self.tol, self.max_iter = float(h), float(rho_inf), float(tol), int(max_iter)
        self.am, self.af, self.gamma, self.beta = alpha_parameters(rho_inf)
        c = (1.0 - self.af) / (1.0 - self.am)
        self.beta_p, self.gamma_p = h * h * self.beta * c, h * self.gamma * c
        self.dense = system.N <= dense_limit
        self.t, self.n_steps = float(t0), 0
        self.q, self.qd = np.array(q0, dtype=float), np.array(qd0, dtype=float)
        n = system.n
        self.qdd, self.a, self.lam = np.zeros(n), np.zeros(n), np.zeros(system.m)
        self.z_previous = None            # z_{n−1} of the predictor, None before the first step
        self.tangents = tangents
        if tangents is not None:
            tangents.reset(n, system.m)       # ∇q0 = ∇q̇0 = 0 unless a static start sets them
        self.newton_iterations = 0
        self.tangent_time = 0.0           # wall time [s] of the sensitivity part of the steps
        self.jacobian_reuse = bool(jacobian_reuse)
        self._factor = None
        self._warned = set()

    # ----------------------------------------------------------------------------- helpers
    def _factorize(self, S, t):
        """LU of S; a singular S is a SolverError labelled with the time t of the step being solved."""
        try:
            f = _Factor(S)
        except (RuntimeError, ValueError, sla.LinAlgError) as exc:
            raise self._failure(t, f"singular iteration matrix ({exc})") from None
        piv = np.abs(np.diag(f.lu[0]) if f.dense else f.lu.U.diagonal())
        if not np.all(np.isfinite(piv)) or piv.min() <= 1e-15 * piv.max():
            k = int(np.argmin(piv))
            raise self._failure(t, f"singular iteration matrix (pivot {piv[k]:.2e} of max {piv.max():.2e}): "
                                   f"redundant or conflicting constraints, a body without mass, or a negative "
                                   f"stiffness cancelling the mass (S = J_z + γ' J_q̇ + β' J_q)")
        return f

    def _failure(self, t, cause):
        """SolverError labelled with the time t and the number of the step being solved at t."""
        return SolverError(t, self.n_steps + (t > self.t), cause)

    def _check_finite(self, F, what, t):
        if not np.all(np.isfinite(F)):
            bad = int(np.flatnonzero(~np.isfinite(F))[0])
            raise self._failure(t, f"NaN/Inf in the {what} (equation {bad})")

    def _pseudo_load(self, q, qd, qdd):
        """∇_d F for every direction (k × N): per direction one residual call of the bodies it affects with
        their invariant tangents (`DesignTangents.body_sets`)."""
        tg = self.tangents
        P = np.zeros((tg.k, self.sys.N))
        state = common_state(q, qd, qdd)
        for j, bodies in enumerate(tg.body_sets(self.sys.bodies)):
            if bodies is not None:
                bodies.residual(*state, P[j])
        for act, at in tg.actuator_tangents.items():
            if at.nonzero():
                np.add.at(P, (slice(None), act.idx), act.parameter_pseudo_load(act.motion(q, qd, qdd), at))
        return P

    # ----------------------------------------------------------------------------- initial values
    def initialize(self):
        """Consistent q̈0, λ0 from F(z; q0, q̇0, t0) = 0 (linear in z); a0 = q̈0.  Tangents: S0 ∇z0 =
        −(∇_d F + J_q ∇q0 + J_q̇ ∇q̇0) with S0 = J_z at the solution (∇q0, ∇q̇0: zero, or the static start's)."""
        n = self.sys.n
        z = np.zeros(self.sys.N)
        for _ in range(3):
            F = self.sys.evaluate(self.t, self.q, self.qd, z)
            self._check_finite(F, "initial residual", self.t)
            f = self._factorize(self.sys.iteration_matrix(0.0, 0.0, self.dense), self.t)
            dz = -f.solve(F)
            z += dz
            if np.max(np.abs(dz)) <= self.tol * (1.0 + np.max(np.abs(z))):
                break
        self.qdd, self.lam = z[:n].copy(), z[n:].copy()
        self.a = self.qdd.copy()
        self.z_previous = None
        if self.tangents is not None:
            tg = self.tangents
            rhs = -self._pseudo_load(self.q, self.qd, self.qdd)
            if tg.dq.any() or tg.dqd.any():
                self.sys.evaluate(self.t, self.q, self.qd, z)          # J_q, J_q̇ at the solution z0
                rhs -= self.sys.state_jacobian_times(tg.dq, tg.dqd)
            dz = f.solve(rhs.T).T
            tg.dqdd, tg.dlam = dz[:, :n].copy(), dz[:, n:].copy()
            tg.da = tg.dqdd.copy()
        return self

    def start_static(self, held=None):
        """Replace q0, q̇0 by the static equilibrium at t0 (statics.py; `held`: an actuator kept at its length,
        its force the unknown) and, with tangents, ∇q0 by its design tangents (∇q̇0 = 0).  Call before
        `initialize`; returns the `StaticSolution`."""
        zero = np.zeros(self.sys.n)
        load = None if self.tangents is None else (lambda q: self._pseudo_load(q, zero, zero))
        solution = static_equilibrium(self.sys, self.q, self.t, held, load, tol=self.tol)
        self.q, self.qd = solution.q.copy(), zero
        if self.tangents is not None:
            self.tangents.dq, self.tangents.dqd = solution.dq.copy(), np.zeros_like(solution.dq)
        return solution

    # ----------------------------------------------------------------------------- one step
    def step(self):
        """Advance by h: predictor, Newton corrector (modified, then full Newton from the predictor
        if that fails), then the tangents (if any)."""
        h, am, af, gam, bet = self.h, self.am, self.af, self.gamma, self.beta
        n = self.sys.n
        t1 = self.t + h
        a_base = (af * self.qdd - am * self.a) / (1.0 - am)           # a_{n+1} = c q̈ + a_base
        q_pred = self.q + h * self.qd + h * h * (0.5 - bet) * self.a + h * h * bet * a_base
        qd_pred = self.qd + h * (1.0 - gam) * self.a + h * gam * a_base
        z_n = np.concatenate([self.qdd, self.lam])
        z0 = z_n if self.z_previous is None else (1.0 - self.rho_inf) * z_n + self.rho_inf * self.z_previous
        if self.jacobian_reuse:
            try:
                z, err_hist, exact = self._newton(t1, q_pred, qd_pred, z0, reuse=True)
            except SolverError:                   # e.g. a singular matrix at a diverged iterate
                z = None
        if not self.jacobian_reuse or z is None:
            z, err_hist, exact = self._newton(t1, q_pred, qd_pred, z0, reuse=False)
        if z is None:
            raise self._failure(t1, f"Newton–Raphson diverged or stalled, with modified and with full Newton "
                                    f"(scaled corrections {', '.join(f'{e:.1e}' for e in err_hist[-4:])}); "
                                    f"reduce the step size h = {h:g} s or check the model")
        qdd = z[:n]
        a_new = (1.0 - af) / (1.0 - am) * qdd + a_base
        q, qd = self._state(q_pred, qd_pred, z)
        if self.tangents is not None:
            t_tan = time.perf_counter()
            if not exact:         # stalled at the round-off floor, or out of iterations: S at the result
                self._refresh_jacobian(t1, q, qd, z)
            self._step_tangents(self._factor, q, qd, qdd)
            self.tangent_time += time.perf_counter() - t_tan
        self.q, self.qd, self.z_previous = q, qd, z_n
        self.qdd, self.a, self.lam = qdd.copy(), a_new, z[n:].copy()
        self.t, self.n_steps = t1, self.n_steps + 1
        self._check_deformation()
        return self

    def _state(self, q_pred, qd_pred, z):
        """q = q_pred + β′q̈, q̇ = q̇_pred + γ′q̈ at the iterate z = [q̈, λ] (`kernels.newton_state`, the update of
        the compiled iterations too)."""
        q, qd = np.empty_like(q_pred), np.empty_like(qd_pred)
        kernels.newton_state(q_pred, qd_pred, self.beta_p, self.gamma_p, z, q, qd)
        return q, qd

    def _newton(self, t1, q_pred, qd_pred, z0, reuse):
        """Newton–Raphson for z_{n+1} from the predictor z0; (z, corrections, exact), z None if it
        failed; exact: the factorised matrix is S at z up to tol (the last iteration was fresh and
        its correction below tol).

        reuse: modified Newton — start from the factorised matrix of an earlier step, refresh it
        at the current iterate when it contracts slower than 0.2 per iteration or makes the
        correction grow.  Otherwise full Newton.  With tangents the step ends on an exact iteration
        (see the module doc).  The rule after each iteration is `kernels.newton_verdict`; the iterations
        with a kept dense matrix run in one call (`kernels.modified_newton`) unless a body has geometric
        stiffening, whose forces only `System.residual` adds."""
        n, k = self.sys.n, kernels
        exact_wanted = self.tangents is not None
        z = z0.copy()
        errors = np.zeros(self.max_iter)
        records = self.sys.residual_records(t1) if self.dense else None
        it, refresh = 0, self._factor is None or not reuse
        while it < self.max_iter:
            start, fresh = it, refresh
            if fresh or records is None:
                q, qd = self._state(q_pred, qd_pred, z)
                F = self._refresh_jacobian(t1, q, qd, z) if fresh else self.sys.residual(t1, q, qd, z)
                errors[it] = self._factor.correct(F, z, n)
                it += 1
                verdict = k.NEWTON_NONFINITE if np.isnan(errors[it - 1]) else \
                    k.newton_verdict(errors, it, fresh, exact_wanted, reuse, self.tol, self.max_iter,
                                     self.SLOWEST_CONTRACTION)
            else:
                verdict, it = k.modified_newton(q_pred, qd_pred, self.beta_p, self.gamma_p, z, *self._factor.lu,
                                                errors, it, self.max_iter, self.tol, exact_wanted,
                                                self.SLOWEST_CONTRACTION, *records)
            self.newton_iterations += it - start
            if verdict == k.NEWTON_NONFINITE:          # z untouched: the residual or its correction at z
                q, qd = self._state(q_pred, qd_pred, z)
                F = self.sys.residual(t1, q, qd, z)
                self._check_finite(F, "residual", t1)
                self._check_finite(-self._factor.solve(F), "Newton correction", t1)
            if verdict == k.NEWTON_CONVERGED:
                return z, errors[:it].tolist(), fresh and errors[it - 1] <= self.tol
            if verdict == k.NEWTON_FAILED:
                break
            refresh = verdict == k.NEWTON_REFRESH
        return None, errors[:it].tolist(), False

    def _check_deformation(self):
        """Linear FFRF holds for small elastic deformation: warn once beyond 20 % of a body's
        extent and stop beyond 100 % (an unstable model, e.g. a spinning beam without
        geometric stiffening, would otherwise return meaningless growth)."""
        for b in self.sys.bodies:
            if not b.nf:
                continue
            u = np.max(np.abs(self.q[b.translation_idx]))
            if u > b.extent:
                raise SolverError(self.t, self.n_steps,
                                  f"elastic deformation of body '{b.name}' reached {u:.3g} m, more than its size "
                                  f"{b.extent:.3g} m: the linear FFRF model is unstable here (enable "
                                  f"geometric_stiffening for spinning or axially loaded beams, or check the loads)")
            if u > 0.2 * b.extent and b.name not in self._warned:
                self._warned.add(b.name)
                warnings.warn(f"t = {self.t:.4g} s: elastic deformation of body '{b.name}' is {u:.3g} m, "
                              f"{100 * u / b.extent:.0f} % of its size; linear FFRF assumes small deformation",
                              RuntimeWarning, stacklevel=3)

    def _refresh_jacobian(self, t, q, qd, z):
        """Evaluate F and the Jacobian at (t, q, q̇, z), factorise S."""
        F = self.sys.evaluate(t, q, qd, z)
        self._check_finite(F, "residual", t)
        self._factor = self._factorize(self.sys.iteration_matrix(self.beta_p, self.gamma_p, self.dense), t)
        return F

    def _step_tangents(self, f, q, qd, qdd):
        tg, h, am, af, gam, bet = self.tangents, self.h, self.am, self.af, self.gamma, self.beta
        n = self.sys.n
        da_base = (af * tg.dqdd - am * tg.da) / (1.0 - am)
        dq_pred = tg.dq + h * tg.dqd + h * h * (0.5 - bet) * tg.da + h * h * bet * da_base
        dqd_pred = tg.dqd + h * (1.0 - gam) * tg.da + h * gam * da_base
        rhs = -self._pseudo_load(q, qd, qdd) - self.sys.state_jacobian_times(dq_pred, dqd_pred)
        dz = f.solve(rhs.T).T
        dqdd = dz[:, :n]
        tg.da = (1.0 - af) / (1.0 - am) * dqdd + da_base
        tg.dq = dq_pred + self.beta_p * dqdd
        tg.dqd = dqd_pred + self.gamma_p * dqdd
        tg.dqdd, tg.dlam = dqdd.copy(), dz[:, n:].copy()

    # ----------------------------------------------------------------------------- state
    #: what determines the continuation of a run: numbers, arrays (copied) and the factorised matrix
    STATE_VALUES = ('t', 'n_steps', 'newton_iterations', '_factor')
    STATE_ARRAYS = ('q', 'qd', 'qdd', 'a', 'lam', 'z_previous')

    def get_state(self):
        """A copy of everything that determines the continuation of the run.  The factorised iteration
        matrix is shared, never copied (it does not change once built): a restored run reuses the very
        matrix the saved run would.  (Rebuilding it at its point after a restore gave another matrix once
        the next step's inputs were applied: a restored weir run with 8 directions then differed by
        5e-10 m after 3 steps.)"""
        return ({k: getattr(self, k) for k in self.STATE_VALUES}
                | {k: _copy(getattr(self, k)) for k in self.STATE_ARRAYS}
                | {'tangents': None if self.tangents is None else self.tangents.state()})

    def set_state(self, state):
        for k in self.STATE_VALUES:
            setattr(self, k, state[k])
        for k in self.STATE_ARRAYS:
            setattr(self, k, _copy(state[k]))
        if state['tangents'] is not None:
            self.tangents.set_state(state['tangents'])


def _copy(array):
    return None if array is None else array.copy()


class DesignTangents:
    """Seeds and tangent state of the direct differentiation.

    `dinv[j][b]`: tangent of body b's invariants in direction j (None if b is not
    affected); `actuator_tangents[actuator]`: per-direction tangents of its input force,
    stiffness and damping (`forces.ActuatorTangents`), set by the co-simulation slave every step.
    """

    def __init__(self, dinv, actuators=()):
        self.dinv = dinv
        self.k = len(dinv)
        self.actuator_tangents = {a: ActuatorTangents.zeros(self.k) for a in actuators}
        self._body_sets = None

    def body_sets(self, bodies):
        """Per direction j the `BodySet` of the bodies j affects, with their invariant tangents dinv[j][b]
        (None if it affects none): the residual, linear in the invariants, is then the pseudo-load of the
        bodies in one kernel call.  Built on first use; the tangents are fixed for the run."""
        if self._body_sets is None:
            self._body_sets = []
            for row in self.dinv:
                affected = [(b, d) for b, d in zip(bodies, row) if d is not None]
                self._body_sets.append(BodySet(*zip(*affected)) if affected else None)
        return self._body_sets

    def reset(self, n, m):
        z = np.zeros((self.k, n))
        self.dq, self.dqd, self.dqdd, self.da = z.copy(), z.copy(), z.copy(), z.copy()
        self.dlam = np.zeros((self.k, m))

    def state(self):
        return {k: getattr(self, k).copy() for k in ('dq', 'dqd', 'dqdd', 'da', 'dlam')}

    def set_state(self, s):
        for k, v in s.items():
            setattr(self, k, v.copy())
