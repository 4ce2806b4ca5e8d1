"""The compiled evaluation of the circuit equations on jets: values, tangents and mixed second derivatives.

`circuit.py` writes the equations once, and `tape.py` records them once per circuit as tapes of
jet operations (opcodes below): the node balance and the rod force.  `evaluate` runs a tape in one
call: the Newton iterations (the three unknowns seeded), the initial masses (parameter tangents) and
the tangent pass of a stage all run the same balance tape.  `newton_on_expansion` runs a stage's Newton
iterations, the tape with the equation of state expanded about a point where CoolProp evaluated it, and
`implicit_tangents` then gives a stage's total tangents by the implicit function theorem.

A jet is a value v, directional derivatives d (one entry per seed slot, n of them) and mixed
second derivatives e[r, c] = ∂²/∂s_r∂s_c for the rows r of MIXED_ROWS (the unknowns and the two
interface slots) and the first nc slots c (nc = 0: first order only).  The operations apply the
chain rule exactly:

    (a b).d = a d_b + b d_a                (a b).e = a e_b + b e_a + d_a,R ⊗ d_b,C + d_b,R ⊗ d_a,C
    f(a).d  = f'(a) d_a                    f(a).e  = f'(a) e_a + f''(a) d_a,R ⊗ d_a,C

(d_R, d_C: the entries of d in the rows' and the columns' slots).  The pressures p(ρ_l, T) come
from the equation of state, whose value and partials CoolProp computes first and the tape's EOS
operations read.

This file imports nothing from the package: numba validates a cached kernel by the contents
of its own source file only, and `compiled.py` imports it from a per-user copy named by its
content digest (never import it directly).
"""
import math

import numba
import numpy as np

#: opcodes of a tape row (opcode, out, a, b, s) with slots out, a, b and a float parameter s:
#: out = a + b, a - b, a b, s a, a + s, 1/a, a**s, tanh a, ln(1 + e^a), σ(a) = 1/(1 + e^-a),
#: and p_EOS(ρ = a, T = b) at node s
ADD, SUB, MUL, SCALE, SHIFT, RECIPROCAL, POWER, TANH, SOFTPLUS, LOGISTIC, EOS = range(11)
#: the equation of state at one node as passed in (CoolProp, density-temperature inputs):
#: p, (∂p/∂ρ)_T, (∂p/∂T)_ρ, ∂²p/∂ρ², ∂²p/∂ρ∂T, ∂²p/∂T²
EOS_COLUMNS = 6
N_UNKNOWNS = 3
#: rows of a mixed block: the unknowns, then the two interface slots (the last two slots); the rows of the
#: design slots are never needed (a row of a product depends only on that row of its factors)
MIXED_ROWS = N_UNKNOWNS + 2


def kernel(fn):
    """`fn` compiled in nopython mode, cached on disk (IEEE semantics on division by zero)."""
    return numba.njit(cache=True, error_model='numpy')(fn)


@kernel
def _slot(r, n, rows):
    """The seed slot of row r of a mixed block: the unknowns first, then the interface slots (the last ones)."""
    return r if r < N_UNKNOWNS else n - rows + r


@kernel
def _linear(d, e, out, a, alpha, b, beta):
    """Derivatives of out = alpha a + beta b."""
    for r in range(d.shape[1]):
        d[out, r] = alpha * d[a, r] + beta * d[b, r]
    for r in range(e.shape[1]):
        for c in range(e.shape[2]):
            e[out, r, c] = alpha * e[a, r, c] + beta * e[b, r, c]


@kernel
def _apply(d, e, out, a, df, d2f):
    """Derivatives of out = f(a) from f', f'' at a's value: d = f' d_a, e = f' e_a + f'' d_a,R ⊗ d_a,C."""
    n = d.shape[1]
    for r in range(n):
        d[out, r] = df * d[a, r]
    for r in range(e.shape[1]):
        s = _slot(r, n, e.shape[1])
        for c in range(e.shape[2]):
            e[out, r, c] = df * e[a, r, c] + d2f * d[a, s] * d[a, c]


@kernel
def _product(v, d, e, out, a, b):
    """Derivatives of out = a b: d = a d_b + b d_a, e = a e_b + b e_a + d_a,R ⊗ d_b,C + d_b,R ⊗ d_a,C."""
    va, vb = v[a], v[b]
    n = d.shape[1]
    for r in range(n):
        d[out, r] = va * d[b, r] + vb * d[a, r]
    for r in range(e.shape[1]):
        s = _slot(r, n, e.shape[1])
        for c in range(e.shape[2]):
            e[out, r, c] = va * e[b, r, c] + vb * e[a, r, c] + d[a, s] * d[b, c] + d[b, s] * d[a, c]


@kernel
def _eos(d, e, out, rho, t, eos):
    """Derivatives of out = p(ρ, T) from the EOS row eos: d = p_ρ d_ρ + p_T d_T,
    e = p_ρ e_ρ + p_T e_T + p_ρρ d_ρ,R⊗d_ρ,C + p_ρT (d_ρ,R⊗d_T,C + d_T,R⊗d_ρ,C) + p_TT d_T,R⊗d_T,C."""
    p_r, p_t, p_rr, p_rt, p_tt = eos[1], eos[2], eos[3], eos[4], eos[5]
    n = d.shape[1]
    for r in range(n):
        d[out, r] = p_r * d[rho, r] + p_t * d[t, r]
    for r in range(e.shape[1]):
        s = _slot(r, n, e.shape[1])
        for c in range(e.shape[2]):
            e[out, r, c] = (p_r * e[rho, r, c] + p_t * e[t, r, c] + p_rr * d[rho, s] * d[rho, c]
                            + p_rt * (d[rho, s] * d[t, c] + d[t, s] * d[rho, c]) + p_tt * d[t, s] * d[t, c])


@kernel
def _sigma(w):
    """σ(w) = 1/(1 + e^-w) (0 below w = -700)."""
    return 1.0 / (1.0 + math.exp(-w)) if w > -700.0 else 0.0


@kernel
def evaluate(program, eos, v, d, e):
    """Run a tape: the rows of ``program`` (opcode, out, a, b, parameter s) in order, on the jets of its slots,
    v (n_slots,), d (n_slots, n) and e (n_slots, MIXED_ROWS, nc) (or (n_slots, 0, 0): first order), whose input
    slots are filled; eos: (3, EOS_COLUMNS) at the nodes.  Each row's value, then (if there are derivative
    slots) its derivatives from f', f'' at that value."""
    jets = d.shape[1] > 0
    for i in range(program.shape[0]):
        op, out, a, b = int(program[i, 0]), int(program[i, 1]), int(program[i, 2]), int(program[i, 3])
        s = program[i, 4]
        x = v[a]
        df = d2f = 0.0
        if op == ADD:
            f = x + v[b]
        elif op == SUB:
            f = x - v[b]
        elif op == MUL:
            f = x * v[b]
        elif op == SCALE:
            f = s * x
        elif op == SHIFT:
            f = x + s
        elif op == RECIPROCAL:                        # f' = -1/a², f'' = 2/a³
            f = 1.0 / x
            df, d2f = -f * f, 2.0 * f * f * f
        elif op == POWER:                             # f' = s a**(s-1), f'' = s (s-1) a**(s-2)
            f = x ** s
            df = s * f / x
            d2f = (s - 1.0) * df / x
        elif op == TANH:                              # f' = 1 - tanh², f'' = -2 tanh (1 - tanh²)
            f = math.tanh(x)
            df = 1.0 - f * f
            d2f = -2.0 * f * df
        elif op == SOFTPLUS:                          # ln(1 + e^w) without overflow: f' = σ, f'' = σ (1 - σ)
            f = max(x, 0.0) + math.log1p(math.exp(-abs(x)))
            df = _sigma(x)
            d2f = df * (1.0 - df)
        elif op == LOGISTIC:                          # σ' = σ (1 - σ), σ'' = σ' (1 - 2σ)
            f = _sigma(x)
            df = f * (1.0 - f)
            d2f = df * (1.0 - 2.0 * f)
        else:                                         # EOS: p(ρ = a, T = b) at node s
            f = eos[int(s), 0]
        v[out] = f
        if not jets:
            continue
        if op == ADD:
            _linear(d, e, out, a, 1.0, b, 1.0)
        elif op == SUB:
            _linear(d, e, out, a, 1.0, b, -1.0)
        elif op == MUL:
            _product(v, d, e, out, a, b)
        elif op == SCALE:
            _linear(d, e, out, a, s, a, 0.0)
        elif op == SHIFT:
            _linear(d, e, out, a, 1.0, a, 0.0)
        elif op == EOS:
            _eos(d, e, out, a, b, eos[int(s)])
        else:
            _apply(d, e, out, a, df, d2f)


@kernel
def solve(a, b):
    """x = a⁻¹ b for a small square a (Gaussian elimination with partial pivoting; b: (n, m))."""
    n = a.shape[0]
    a, x = a.copy(), b.copy()
    for k in range(n):
        pivot = k + np.argmax(np.abs(a[k:, k]))
        for j in range(n):
            a[k, j], a[pivot, j] = a[pivot, j], a[k, j]
        for j in range(x.shape[1]):
            x[k, j], x[pivot, j] = x[pivot, j], x[k, j]
        for i in range(k + 1, n):
            f = a[i, k] / a[k, k]
            for j in range(k, n):
                a[i, j] -= f * a[k, j]
            for j in range(x.shape[1]):
                x[i, j] -= f * x[k, j]
    for k in range(n - 1, -1, -1):
        for j in range(x.shape[1]):
            s = x[k, j]
            for i in range(k + 1, n):
                s -= a[k, i] * x[i, j]
            x[k, j] = s / a[k, k]
    return x


#: what `newton_on_expansion` found: the iterations ran; the start is the solution (no step taken); the
#: equations are not defined at the start (no step taken); the Newton matrix is singular
CONVERGED, ACCEPTED, UNDEFINED, SINGULAR = range(4)
#: a step of at most this many units in the last place of every density is round-off
ROUNDOFF_ULPS = 4.0


@kernel
def expanded_eos(centre, eos_centre, rho, eos):
    """The equation of state at densities rho from its expansion about ``centre`` (rows eos_centre, CoolProp's):
    p = p_c + p_ρ δ + ½ p_ρρ δ², ∂p/∂ρ = p_ρ + p_ρρ δ (δ = ρ - ρ_c), the other columns the centre's."""
    for i in range(rho.size):
        delta = rho[i] - centre[i]
        for c in range(EOS_COLUMNS):
            eos[i, c] = eos_centre[i, c]
        eos[i, 0] += delta * (eos_centre[i, 1] + 0.5 * delta * eos_centre[i, 3])
        eos[i, 1] += delta * eos_centre[i, 3]


@kernel
def newton_on_expansion(program, centre, eos_centre, v, d, e, residual_slot, rho, p_floor, tolerance,
                        max_iterations, accepted):
    """Damped Newton iterations on a stage residual R(ρ_l) (rows residual_slot.. of the tape ``program``, on the
    jets v, d, e with the unknowns seeded and the other inputs filled) with the pressures from the expansion of
    the equation of state about ``centre`` (`expanded_eos`), in place on rho.

    Each iteration: R and J = ∂R/∂ρ_l in one evaluation, the step s = -J⁻¹ R, scaled by alpha <= 1 so that no
    pressure falls by more than 90 % (p_i + p_ρ,i s_i >= 0.1 p_i); a step to where the pressures are not positive
    or R is not finite is halved.  Stops after a full step whose e = max |p_ρ,i s_i| / max(p_i, p_floor), the
    relative pressure update, is below 1e-3 of ``tolerance``, or below it and no longer halving (round-off), or
    after max_iterations.  Returns (status, e of the first step (inf if it was damped): at rho = centre, the
    exact Newton update); status ACCEPTED (rho unchanged) if that step is full and its e below ``accepted`` or
    it moves no density by more than ROUNDOFF_ULPS units in the last place, else CONVERGED (the iterations
    ran), UNDEFINED (not at the start rho) or SINGULAR."""
    n = rho.size
    eos = np.empty((n, EOS_COLUMNS))
    step = np.zeros(n)
    jac = np.empty((n, n))
    r = np.empty((n, 1))
    e_first = e_prev = math.inf
    for iteration in range(max_iterations):
        expanded_eos(centre, eos_centre, rho, eos)
        defined = True
        for i in range(n):
            defined = defined and eos[i, 0] > 0.0
        if defined:
            v[:n] = rho
            evaluate(program, eos, v, d, e)
            for i in range(n):
                r[i, 0] = v[residual_slot + i]
                defined = defined and math.isfinite(r[i, 0])
                for j in range(n):
                    jac[i, j] = d[residual_slot + i, j]
        if not defined:
            if iteration == 0:
                return UNDEFINED, e_first
            for i in range(n):
                step[i] *= 0.5
                rho[i] -= step[i]
            continue
        x = solve(jac, r)
        alpha, update = 1.0, 0.0
        for i in range(n):
            step[i] = -x[i, 0]
            dp = eos[i, 1] * step[i]
            if not math.isfinite(dp):
                return SINGULAR, e_first
            if eos[i, 0] + dp < 0.1 * eos[i, 0]:
                alpha = min(alpha, 0.9 * eos[i, 0] / -dp)
            update = max(update, abs(dp) / max(eos[i, 0], p_floor))
        if iteration == 0 and alpha == 1.0:
            e_first = update
            roundoff = True
            for i in range(n):
                roundoff = roundoff and abs(step[i]) <= ROUNDOFF_ULPS * np.spacing(abs(rho[i]))
            if update <= accepted or roundoff:
                return ACCEPTED, e_first
        for i in range(n):
            step[i] *= alpha
            rho[i] += step[i]
        if alpha == 1.0 and (update <= 1e-3 * tolerance or tolerance >= update > 0.5 * e_prev):
            break
        e_prev = update
    return CONVERGED, e_first


@kernel
def implicit_tangents(d, e, ndir):
    """Total tangents and mixed second derivatives of stage outputs Y from the partials of one evaluation.

    d (3 + m, n), e (3 + m, MIXED_ROWS, nc): the residuals R (first three rows) and the outputs, with the
    unknowns seeded in the first N_UNKNOWNS slots; nc = N_UNKNOWNS + ndir (0 if ndir = 0), the interface
    slots the last two.  J = dR/drho_l, drho_l = -J⁻¹ dR/dinputs (implicit function theorem), dY = dY/dinputs +
    dY/drho_l drho_l; with rho_R, rho_C the unknowns' total tangents along the interface and the design
    directions, the total mixed derivative of Y is

        Y_RC + Y_Rrho rho_C + rho_Rᵀ Y_rhoC + rho_Rᵀ Y_rhorho rho_C + Y_rho e_rho,

    and e_rho = -J⁻¹ (the same sum for R without its last term), since R = 0 along the solution.  Returns
    (tangents (m, n), zero in the unknowns' slots; mixed (m, 2, ndir))."""
    k = N_UNKNOWNS
    rows, n = d.shape
    m = rows - k
    jac = np.empty((k, k))
    rhs = np.empty((k, n - k))
    for i in range(k):
        for j in range(n):
            if j < k:
                jac[i, j] = d[i, j]
            else:
                rhs[i, j - k] = d[i, j]
    drho = solve(jac, rhs)                    # -drho_l
    tangents = np.zeros((m, n))
    for y in range(m):
        for c in range(k, n):
            s = d[k + y, c]
            for j in range(k):
                s -= d[k + y, j] * drho[j, c - k]
            tangents[y, c] = s
    mixed = np.zeros((m, 2, ndir))
    if ndir == 0:
        return tangents, mixed
    chained = np.zeros((rows, 2 * ndir))      # the total mixed derivative but Y_rho e_rho; column a ndir + b
    for y in range(rows):
        for a in range(2):
            r, col = k + a, n - 2 + a - k     # the interface row of e, and its column in drho
            for b in range(ndir):
                s = e[y, r, k + b]
                for j in range(k):
                    inner = e[y, j, k + b]
                    for i in range(k):
                        inner -= e[y, j, i] * drho[i, b]
                    s -= e[y, r, j] * drho[j, b] + drho[j, col] * inner
                chained[y, a * ndir + b] = s
    e_rho = solve(jac, chained[:k].copy())     # -e_rho
    for y in range(m):
        for a in range(2):
            for b in range(ndir):
                s = chained[k + y, a * ndir + b]
                for j in range(k):
                    s -= d[k + y, j] * e_rho[j, a * ndir + b]
                mixed[y, a, b] = s
    return tangents, mixed
