"""Master algorithm coupling the mechanism and the hydraulic cylinder, values and tangents.

Communication points t_n = n H (fixed H).  Exchanged per step, each with its k
directional derivatives ∇ (the tangents are treated exactly as the values, so the
master's tangents are the derivatives of the discrete co-simulation):

    mechanism  in: F, ∇F, K, D, ∇K, ∇D      out: x (stroke), v, ∇x, ∇v
    hydraulics in: x, v, u(t), ∇x, ∇v       out: F, ∇F, F_x = ∂F/∂x_in, F_v = ∂F/∂v_in, ∇F_x, ∇F_v

Gauss–Seidel (default; mechanism first, the hydraulics interpolate it):

    mechanism  [t_n, t_n+1] with F_n (held; see K, D below)   → x_n+1, v_n+1
    hydraulics [t_n, t_n+1] with x_n and v̄ = (x_n+1 − x_n)/H   → F_n+1
               (its stroke x_n + v̄ (t − t_n) meets x_n+1 at the step end)

Initialisation (in FMI initialisation mode, before the first step): the mechanism's static start
gives its holding force F_hold with tangents (the actuator held at its initial length, flexmbs/statics.py);
the hydraulics get it as input `holding_force` and, with `initial_force_balance`, start chamber A at the
pressure whose rod force is F_hold, so F_0 = F_hold (to round-off) and the mechanism starts at rest.  The
mechanism solved for the force, so one Gauss–Seidel pass is the consistent start: no iteration.

Jacobi: both step from t_n with the values at t_n (hydraulics get x_n, v_n): the
connections of the SSP file, as any fixed-step host runs them.

Stabilised coupling (`stabilise=True`): the mechanism gets the hydraulic interface
Jacobian of the previous step (F_x, F_v) and integrates the force law
F(t) = F_n + K (x(t) − x_n) + D (v(t) − v_n), K = F_x, D = F_v − H F_x, implicitly
(flexmbs/cosim.py).  The gains depend on the design through the hydraulic state, so
they travel with their tangents ∇F_x, ∇F_v (mixed second derivatives of the hydraulic
step, hydraulics/dual.py): the master's tangents are the derivatives of the very
scheme it runs, gains included.  `result.gains` records the gains used.

Corrected Gauss–Seidel (`corrections=c`, the scenes' default c = 2): each step is run
1 + c times from its saved start (get/set FMU state).  The law above predicts the hydraulic force
from the motion only; what it misses is the drift of the source (the valve-driven pressure change).
After a pass the master measures the end-force mismatch m = F_law(t_n+1) − F_n+1 and corrects:

* mechanism step h = H (one substep): the force input is reset so that the law reproduces F_n+1 at
  the mechanism's end state, with the gains of the hydraulic step just run in their end-consistent
  form K = F_v/H, D = 0 (the hydraulics see the stroke only through the secant, so
  ΔF_n+1 = F_v Δx_n+1/H): a Newton step on m.  The generalized-α step sees the force at t_n+1 only,
  so this spring is exact for it.
* mechanism substeps h < H: a spring K = F_v/H would be resolved by the substeps (a 40–50 Hz
  oscillator on the weir, whose coupled run then diverged).  The gains stay the physical
  K = F_x, D = F_v − H F_x, and the drift is added to the law as a ramp in time,
  F_law += ρ (t − t_n), ρ ← ρ − m/H (the input `actuator_force_rate`), so that each substep sees
  the force of its own time.  A pass removes between half the mismatch (a mechanism that the law's
  damper dominates) and all of it (an inertia-dominated one); the coupling error indicator below
  says when that is not enough.

The count is fixed, so the scheme is a smooth function of the design and the tangents, corrected
alike, stay exact.  The first step holds F_0 (zero gains, no corrections): the mechanism's
consistent initial accelerations use F(t_0) = F_0.  `driver.monolithic.monolithic()` is the
reference: corrections until the mismatch is below a tolerance (secant steps after the first pass).

Coupling error indicator (`result.coupling_error`): the power residual at the cylinder summed over the
run, the work of the end-force mismatch m_n over the actuator's work, Σ |m_n Δx_n| / Σ |F_n+1 Δx_n|.  A
single step's mismatch at a friction switch does little; a mismatch that persists while the cylinder
moves is a wrong answer.  `cosimulate(..., warn_mismatch=tol)` warns (`CouplingWarning`) after the run
when the indicator exceeds tol (default `COUPLING_WARNING` = 2 %), with the time and the size of the
worst step; a slave that fails after the indicator has passed tol (a diverged coupling: a chamber
emptied, a Newton failure) raises `CouplingDivergedError` with the slave's message and the indicator.  It measures the coupling, not the time discretisation: on the weir it is below 0.3 % for
2 corrections at H = h = 1.25–20 ms, about 1 % with mechanism substeps h = H/4 at the default 2.5 ms
(KS within 0.7 %), 2.5–6 % for substeps at H = 10–20 ms and for 0–1 corrections at coarse steps, whose
KS are 1.7–20 % off (benchmarks/results/coupling_convergence_<scene>.txt).

The algorithm runs on two slaves with the same vector interface: FMUs (`driver.fmu_slave.FmuSlave`)
or the libraries in process (`driver.library_slaves`).
"""
import warnings
from dataclasses import dataclass, field

import numpy as np


#: default tolerance of the coupling error indicator `CoupledResult.coupling_error` (module doc)
COUPLING_WARNING = 0.02


class CouplingDivergedError(RuntimeError):
    """A slave failed after the coupling error indicator had exceeded its tolerance: the message is the slave's,
    then the indicator and what to change."""


class CouplingWarning(RuntimeWarning):
    """The coupled run's interface force mismatch exceeds the tolerance: the answer is not converged."""


def communication_step(scene):
    """The scene's `[cosimulation] step` H [s] (default: its solver step)."""
    return scene.cosimulation['step'] or scene.solver['step_size']


def valve_command(scene):
    """The scene's `[cosimulation] valve_command` u(t) [-] (0 without one)."""
    u = scene.cosimulation['valve_command']
    return (lambda t: 0.0) if u is None else (lambda t: u(t)[0])


# ------------------------------------------------------------------------------------ algorithm
@dataclass
class CoupledResult:
    """Interface histories at t_n: x [m], v [m/s], F [N] (N+1,), tangents (N+1, k); gains used (N, 2);
    per step (N,): passes run (1 + corrections), the end-force mismatch F_law(t_n+1) − F_n+1 [N] and the
    mechanism's force input F_in [N] of the last pass (step 0 holds F_0: mismatch 0, F_in = F_0); the
    mechanism's holding force, which the hydraulics balance at t0 with `initial_force_balance`."""
    times: np.ndarray
    stroke: np.ndarray
    velocity: np.ndarray
    force: np.ndarray
    stroke_tangent: np.ndarray
    velocity_tangent: np.ndarray
    force_tangent: np.ndarray
    gains: np.ndarray
    monitors: dict = field(default_factory=dict)
    passes: np.ndarray = None
    mismatch: np.ndarray = None
    force_input: np.ndarray = None
    holding_force: float = 0.0     #: the mechanism's static-start holding force [N] (0: start = "given")
    force_rate: np.ndarray = None  #: drift ρ [N/s] of the law in the last pass, per step (N,)

    @property
    def coupling_error(self):
        """The coupling error indicator (`_partial_indicator` over the whole run)."""
        return _partial_indicator(self.mismatch, self.stroke, self.force)


def constant_command(u=1.0):
    """Valve command u(t) = u [-]."""
    return lambda t: u


def cosimulate(mechanism, hydraulic, step, end_time, k, command=constant_command(), scheme='gauss-seidel',
               stabilise=False, corrections=0, tolerance=None, after_step=None, progress=None, progress_interval=1.0,
               warn_mismatch=COUPLING_WARNING):
    """Run the coupled system to `end_time` with communication step `step` (see module doc).

    `corrections` > 0 (Gauss–Seidel only, implies `stabilise`): each step from the second on is repeated
    that many times from its saved start (get/set FMU state), the force input corrected so that the
    mechanism's force law meets the hydraulic force at the step end (module doc).  With `tolerance` [N] a
    step stops once |F_law(t_n+1) − F_n+1| ≤ tolerance, and passes after the first correction are secant
    steps (the reference coupling, values).  `warn_mismatch` (fraction, None: off): the coupling error
    indicator's tolerance (module doc).
    `after_step(n)` is called after communication step n (1-based), `progress(Progress)` as by the mechanism's own runs (fmu_common.progress.ProgressReporter)."""
    if scheme not in ('gauss-seidel', 'jacobi'):
        raise ValueError(f"scheme must be 'gauss-seidel' or 'jacobi', got {scheme!r}")
    if corrections and scheme != 'gauss-seidel':
        raise ValueError("corrections repeat Gauss–Seidel steps; the Jacobi scheme has none")
    from fmu_common.progress import ProgressReporter, step_count
    stabilise = stabilise or corrections > 0
    n_steps = step_count(end_time, step)
    substeps = mechanism.substeps(step)
    report = ProgressReporter(progress, n_steps, end_time, progress_interval)
    X = np.zeros((n_steps + 1, 2 + 2 * k))           # x, v, ∇x, ∇v
    Fh = np.zeros((n_steps + 1, 3 + 3 * k))           # F, ∇F, F_x, F_v, ∇F_x, ∇F_v
    gains = np.zeros((n_steps, 2 + 2 * k))            # K, D inputs of the mechanism with tangents
    passes, mismatch, force_input = np.ones(n_steps, dtype=int), np.zeros(n_steps), np.zeros(n_steps)
    monitors = [f'mechanism.{m}' for m in mechanism.monitors] + [f'hydraulics.{m}' for m in hydraulic.monitors]
    mon = np.zeros((n_steps + 1, len(monitors)))
    x0 = mechanism.exit_init()
    X[0] = x0[:2 + 2 * k]
    hydraulic.set(_kinematics(X[0], X[0], 0.0, command(0.0), k, interpolate=False))
    holding = mechanism.holding_force()
    hydraulic.set_holding_force(holding)
    h0 = hydraulic.exit_init()
    Fh[0] = h0[:3 + 3 * k]
    mon[0] = np.concatenate([x0[mechanism.n_coupling:], h0[hydraulic.n_coupling:]])
    rate = np.zeros((n_steps, 1 + k))                 # drift ρ [N/s] of the last pass, with tangents
    n = 0
    try:
        for n in range(n_steps):
            t = n * step
            if stabilise and n > 0:
                gains[n] = Fh[n, 1 + k:]
            force = Fh[n, :1 + k]
            passes_max = 1 + corrections if n > 0 else 1   # step 0 holds F_0: q̈_0 is consistent with F(t_0) = F_0
            saved = (mechanism.get_state(), hydraulic.get_state()) if passes_max > 1 else None
            for j in range(passes_max):
                if j:
                    mechanism.set_state(saved[0])
                    hydraulic.set_state(saved[1])
                mechanism.set(np.concatenate([force, gains[n], rate[n]]))
                if scheme == 'jacobi':
                    hydraulic.set(_kinematics(X[n], X[n], step, command(t), k, interpolate=False))
                    hydraulic.step(t, step)
                    mechanism.step(t, step)
                    xo = mechanism.get()
                else:
                    mechanism.step(t, step)
                    xo = mechanism.get()
                    hydraulic.set(_kinematics(X[n], xo, step, command(t), k, interpolate=True))
                    hydraulic.step(t, step)
                ho = hydraulic.get()
                end_mismatch = force + _law_increment(gains[n], X[n], xo, step, k) + step * rate[n] - ho[:1 + k]
                if j == passes_max - 1 or (tolerance is not None and abs(end_mismatch[0]) <= tolerance):
                    break
                if tolerance is not None and j >= 1:
                    # reference coupling: secant on the force at the step end (the input, or the drift's end value
                    # ρH), robust where the Newton step overshoots a stiff friction characteristic (values only)
                    point = (force[0] + step * rate[n, 0], end_mismatch[0])
                    slope = 1.0 if j == 1 or point[0] == last[0] else (point[1] - last[1]) / (point[0] - last[0])
                    last = point
                    if substeps == 1:
                        force = np.concatenate([[force[0] - end_mismatch[0] / slope], force[1:]])
                    else:
                        rate[n, 0] -= end_mismatch[0] / slope / step
                    continue
                if substeps == 1:
                    gains[n] = _end_consistent_gains(ho[1 + k:3 + 3 * k], step, k)
                    force = ho[:1 + k] - _law_increment(gains[n], X[n], xo, step, k)
                else:
                    rate[n] -= end_mismatch / step
            passes[n], mismatch[n], force_input[n] = j + 1, 0.0 if n == 0 else end_mismatch[0], force[0]
            if saved is not None:
                mechanism.free_state(saved[0])
                hydraulic.free_state(saved[1])
            X[n + 1], Fh[n + 1] = xo[:2 + 2 * k], ho[:3 + 3 * k]
            mon[n + 1] = np.concatenate([xo[mechanism.n_coupling:], ho[hydraulic.n_coupling:]])
            if after_step is not None:
                after_step(n + 1)
            report(n + 1, (n + 1) * step)
    except Exception as exc:
        indicator, tol = _partial_indicator(mismatch[:n], X[:n + 1, 0], Fh[:n + 1, 0]), warn_mismatch or COUPLING_WARNING
        if indicator > tol:
            raise CouplingDivergedError(
                f"{exc}\nthe coupling error indicator had reached {indicator:.2%} by t = {n * step:.4g} s (tolerance "
                f"{tol:.2%}): the coupled run diverged; reduce the communication step H = {step:g} s, add "
                f"corrections, or step the mechanism with h = H ({substeps} substeps now)") from exc
        raise
    result = CoupledResult(step * np.arange(n_steps + 1), X[:, 0], X[:, 1], Fh[:, 0], X[:, 2:2 + k],
                           X[:, 2 + k:], Fh[:, 1:1 + k], gains[:, :2], dict(zip(monitors, mon.T)), passes, mismatch,
                           force_input, holding[0], rate[:, 0])
    if warn_mismatch is not None and result.coupling_error > warn_mismatch:
        worst = int(np.argmax(np.abs(mismatch * np.diff(result.stroke))))
        warnings.warn(f"coupling error: the interface work mismatch is {result.coupling_error:.2%} of the actuator "
                      f"work (tolerance {warn_mismatch:.2%}); worst at t = {(worst + 1) * step:.4g} s, where the "
                      f"mechanism's force law misses the hydraulic force by {mismatch[worst]:.4g} N ({passes[worst]} "
                      f"passes of H = {step:g} s, {substeps} mechanism substeps); the coupled answer is not "
                      f"converged: reduce H, add corrections, or step the mechanism with h = H",
                      CouplingWarning, stacklevel=2)
    return result


def _law_increment(gains, start, end, step, k):
    """Change of the mechanism's force law over a step, with tangents (k,):
    ΔF = K Δx + D Δv, K = F_x, D = F_v − H F_x (flexmbs/cosim.py)."""
    Fx, Fv, dFx, dFv = gains[0], gains[1], gains[2:2 + k], gains[2 + k:2 + 2 * k]
    K, D, dK, dD = Fx, Fv - step * Fx, dFx, dFv - step * dFx
    dx, dv = end[0] - start[0], end[1] - start[1]
    ddx, ddv = end[2:2 + k] - start[2:2 + k], end[2 + k:2 + 2 * k] - start[2 + k:2 + 2 * k]
    return np.concatenate([[K * dx + D * dv], dK * dx + K * ddx + dD * dv + D * ddv])


def _partial_indicator(mismatch, stroke, force):
    """The work of the end-force mismatch over the actuator's work, Σ |m_n (x_n+1 − x_n)| / Σ |F_n+1 (x_n+1 − x_n)|,
    over the steps of `mismatch` (0 for a run without motion)."""
    dx = np.abs(np.diff(stroke))
    work = np.sum(np.abs(force[1:]) * dx)
    return float(np.sum(np.abs(mismatch) * dx) / work) if work > 0.0 else 0.0


def _end_consistent_gains(jacobian, step, k):
    """Gains of a correction pass at h = H from the hydraulic step just run, [F_v/H, F_v, ∇F_v/H, ∇F_v]: the law
    K = F_v/H, D = 0 is the hydraulics' own linearisation at the step end, which sees the stroke only through
    the secant (x_n+1 − x_n)/H (ΔF = F_v Δx_n+1 / H); so the correction is a Newton step (module doc)."""
    Fv, dFv = jacobian[1], jacobian[2 + k:2 + 2 * k]
    return np.concatenate([[Fv / step, Fv], dFv / step, dFv])


def _kinematics(start, end, step, u, k, interpolate):
    """Hydraulic inputs [x, v, u, ∇x, ∇v]: x_n and v_n, or x_n and the secant (x_n+1 − x_n)/H."""
    x, dx = start[0], start[2:2 + k]
    if interpolate:
        v, dv = (end[0] - x) / step, (end[2:2 + k] - dx) / step
    else:
        v, dv = start[1], start[2 + k:2 + 2 * k]
    return np.concatenate([[x, v, u], dx, dv])
