"""Static equilibrium at the start time, with its design sensitivities (`[solver] start = "static"`).

With q̇ = 0 and q̈ = 0 the DAE residual of system.py becomes the constrained static residual

    R(q, λ; u) = [ Σ_bodies r_b(q) + Σ_forces (−Q(q)) + Φ_qᵀ λ ;  β_B² Φ(q) ],

the same kernels as the dynamics, so the static start is consistent with the first time step.
A **held** actuator (the input actuator of a coupled run, whose force comes from the partner) keeps
its initial length ℓ(q) = ℓ(q0): its force u is then an unknown, the holding force, which the
partner is started with (the hydraulic chambers' pressures, docs/weir_model.md).  The actuator's
generalized force is u ∂ℓ/∂q, so the equations and Newton's matrix are

    [ R(q, λ; u)  ]        [ J_q     J_λ   −ℓ_qᵀ ]
    [ ℓ(q) − ℓ(q0) ] = 0,   [ ℓ_q     0      0   ]   (y = [q, λ, u]).

A mechanism can be indifferent along some coordinates (a cylinder that may spin about its own axis
between spherical eyes), where A is singular.  Newton therefore iterates with the stabilised matrix
A_s = A + ω_s² [M 0; 0 0] (a pseudo-inertia, as Exudyn's static solver's `stabilizerODE2term`): the
residual is unchanged, so the iteration converges to the exact equilibrium, and an indifferent motion
that carries no load does not move.  Modes above ω_s converge at a rate (ω_s/ω)² per iteration.  A
mechanism that is free under its loads does not converge: `StaticError` names the bodies that move.
The design tangents solve A ∇y = −∇_d R (∇_d R the pseudo-load of the invariant tangents,
integrator.py) by iterative refinement with A_s,

    ∇y_{j+1} = ∇y_j + A_s⁻¹ (−∇_d R − A ∇y_j),

so they are the exact derivatives of the static solution that the Newton iteration converges to.
"""
from dataclasses import dataclass

import numpy as np
import scipy.linalg as sla

#: pseudo-inertia frequency ω_s [rad/s] of the stabilised Newton matrix (module doc): 0.1 Hz
STABILISER = 2.0 * np.pi * 0.1
#: the residual, relative to the first one's, below which the equilibrium is converged whatever the correction
#: (an indifferent motion under a round-off load keeps moving by a round-off amount)
RESIDUAL_TOL = 1e-12
#: largest refinement iterations of the tangents, and their relative residual target
REFINEMENTS, REFINEMENT_TOL = 50, 1e-13


class StaticError(RuntimeError):
    """No static equilibrium: names the cause (free motion, divergence) and the bodies involved."""


@dataclass
class StaticSolution:
    """Equilibrium q, λ, the held actuator's force u [N] (None without one) and the report of the solve; with
    directions, ∇q (k × n), ∇λ (k × m), ∇u (k,)."""
    q: np.ndarray
    lam: np.ndarray
    holding_force: float
    iterations: int
    residual: float                  #: max |R| at the solution (the residual's units: N, N m, β_B² × constraint)
    max_elastic_deformation: float   #: largest nodal translation of a flexible body [m]
    body: str                        #: the body that has it ('' without flexible bodies)
    dq: np.ndarray = None
    dlam: np.ndarray = None
    dforce: np.ndarray = None

    def summary(self):
        """One line for the user: iterations, residual, the largest elastic deformation, the holding force."""
        held = f", holding force {self.holding_force:.6g} N" if self.holding_force is not None else ""
        where = f" ({self.body})" if self.body else ""
        return (f"static start: {self.iterations} Newton iterations, residual {self.residual:.2e}, largest "
                f"elastic deformation {self.max_elastic_deformation:.3e} m{where}{held}")


def static_equilibrium(system, q0, t0, held=None, pseudo_load=None, tol=1e-10, max_iter=50):
    """Static equilibrium from q0 at t0 (module doc); `held`: an actuator kept at its length at q0 (its force
    the unknown u), None for none; `pseudo_load(q) -> (k × N)` the design pseudo-load ∇_d R at q (q̇ = q̈ = 0)
    for the tangents, None for none.  Raises StaticError."""
    n, N = system.n, system.N
    if system.m and not system.beta_B > 0.0:
        raise StaticError("static start: needs solver.baumgarte_beta > 0 (the static constraint rows are β_B² Φ), "
                          f"got {system.beta_B!r}")
    q = np.array(q0, dtype=float)
    zero = np.zeros(n)
    z = np.zeros(N)                                        # [q̈ = 0, λ]
    u = 0.0
    if held is not None:
        saved = (held.input_force, held.k, held.c)
        held.k = held.c = 0.0                              # u is the whole actuator force
        target = held.motion(q, zero, zero)[0]
    try:
        dy = None
        for iteration in range(max_iter + 1):
            A, M, r = _linearised(system, held, t0, q, z, u, target if held is not None else None)
            if not np.all(np.isfinite(r)):
                raise StaticError(f"static start: non-finite residual after {iteration} Newton iterations")
            first = np.max(np.abs(r)) if dy is None else first
            if dy is not None and (_scaled(dy, q, z[n:], u, n, N) <= tol
                                   or np.max(np.abs(r)) <= RESIDUAL_TOL * max(1.0, first)):
                break
            if iteration == max_iter:
                raise StaticError(f"static start: no equilibrium found: Newton did not converge in {max_iter} "
                                  f"iterations (last correction {np.max(np.abs(dy)):.2e}, {_moving(dy, system)} "
                                  f"moving most): a mechanism that its loads drive needs a joint or an actuator to "
                                  f"hold it, or [solver] start = \"given\"")
            dy = _stabilised_factor(A, M)(-r)
            q += dy[:n]
            z[n:] += dy[n:N]
            u += dy[N] if held is not None else 0.0
            if not np.all(np.isfinite(q)) or _largest_deformation(system, q)[0] > _largest_extent(system):
                raise StaticError(f"static start: no equilibrium: the iteration runs away ({_moving(dy, system)} "
                                  f"move most); a mechanism that its loads drive needs a joint or an actuator "
                                  f"to hold it, or [solver] start = \"given\"")
        deformation, body = _largest_deformation(system, q)
        solution = StaticSolution(q, z[n:].copy(), u if held is not None else None, iteration,
                                  float(np.max(np.abs(r))), deformation, body)
        if pseudo_load is not None:
            P = pseudo_load(q)                                          # (k × N)
            rhs = -np.hstack([P, np.zeros((len(P), len(A) - N))]).T
            dy = _refined(A, _stabilised_factor(A, M), rhs)
            solution.dq, solution.dlam = dy[:n].T.copy(), dy[n:N].T.copy()
            solution.dforce = dy[N].copy() if held is not None else np.zeros(len(P))
        return solution
    finally:
        if held is not None:
            held.input_force, held.k, held.c = saved


def _linearised(system, held, t0, q, z, u, target):
    """Static matrix A = [[J_q, J_λ, −ℓ_qᵀ], [ℓ_q, 0, 0]] (dense), the mass matrix M = ∂R/∂q̈ (n × n) and the
    residual [R; ℓ − ℓ(q0)] at (q, λ, u); without a held actuator the last row and column are left out."""
    n, N = system.n, system.N
    zero = np.zeros(n)
    if held is not None:
        held.input_force = u
    R = system.evaluate(t0, q, zero, z)
    size = N + (held is not None)
    A = np.zeros((size, size))
    A[:N, :n] = system.jacobian_dense('q')
    Jz = system.jacobian_dense('z')
    A[:N, n:N] = Jz[:, n:]
    if held is None:
        return A, Jz[:n, :n], R
    length, _, l_q, _ = held.motion(q, zero, zero)
    A[held.idx, N] = -l_q
    A[N, held.idx] = l_q
    return A, Jz[:n, :n], np.append(R, length - target)


def _stabilised_factor(A, M):
    """Solver b -> A_s⁻¹ b of A_s = A + ω_s² [M 0; 0 0] (module doc)."""
    n = len(M)
    S = A.copy()
    S[:n, :n] += STABILISER ** 2 * M
    try:
        lu = sla.lu_factor(S, check_finite=True)
    except (ValueError, sla.LinAlgError) as exc:
        raise StaticError(f"static start: singular matrix ({exc})") from None
    pivots = np.abs(np.diag(lu[0]))
    if not np.all(np.isfinite(pivots)) or pivots.min() == 0.0:
        # (no pivot-ratio test: the multipliers' pivots are the Schur complement β_B² Φ_q K⁻¹ Φ_qᵀ, some
        # 1e-17 of the stiffness pivots on a steel frame, and still well determined)
        raise StaticError("static start: singular matrix: redundant or conflicting constraints, or a body "
                          "neither held nor with mass")
    return lambda b: sla.lu_solve(lu, b)


def _refined(A, solve, b):
    """x with A x = b by iterative refinement with the stabilised solver (module doc)."""
    x = solve(b)
    target = REFINEMENT_TOL * max(1.0, float(np.max(np.abs(b))))
    for _ in range(REFINEMENTS):
        r = b - A @ x
        if np.max(np.abs(r)) <= target:
            return x
        x += solve(r)
    raise StaticError(f"static start: the design tangents did not converge in {REFINEMENTS} refinements "
                      f"(residual {np.max(np.abs(r)):.2e}): a load acts along an indifferent motion")


def _scaled(dy, q, lam, u, n, N):
    """Newton convergence measure per block: max(|Δq|/(1 + |q|), |Δλ|/(1 + |λ|), |Δu|/(1 + |u|)) (max norms)."""
    blocks = [(dy[:n], q), (dy[n:N], lam), (dy[N:], np.array([u]))]
    return max(float(np.max(np.abs(d), initial=0.0) / (1.0 + np.max(np.abs(x), initial=0.0))) for d, x in blocks)


def _moving(dy, system):
    """The bodies whose coordinates a correction moves most, as text."""
    w = np.abs(dy[:system.n])
    top = np.max(w, initial=0.0)
    names = [b.name for b in system.bodies if np.max(w[b.idx], initial=0.0) > 0.1 * top]
    return ', '.join(names) or 'no body'


def _largest_extent(system):
    """Largest size of a flexible body [m] (inf without one): beyond it the iteration has run away."""
    return max((b.extent for b in system.bodies if b.nf), default=np.inf)


def _largest_deformation(system, q):
    """Largest nodal translation of a flexible body [m] and the body's name."""
    best, name = 0.0, ''
    for b in system.bodies:
        if b.nf:
            u = float(np.max(np.abs(q[b.translation_idx]), initial=0.0))
            if u > best:
                best, name = u, b.name
    return best, name
