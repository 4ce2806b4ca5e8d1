"""The compiled evaluation of the circuit equations on jets: values, tangents and mixed second derivatives.

`circuit.py` writes the equations once, and `tape.py` records them once per circuit as a tape of
jet operations (opcodes below).  `evaluate` runs a tape in one call: the float Newton iterations
(no derivative slots), the Newton matrix (the three unknowns seeded), the initial masses
(parameter tangents), the tangent pass of a stage and the rod force all run the same tape.
`implicit_tangents` then gives a stage's total tangents by the implicit function theorem.

A jet is a value v, directional derivatives d (one entry per seed slot, n of them) and mixed
second derivatives e[r, c] = ∂²/∂s_r∂s_c for every slot r and the first nc slots c (nc = 0:
first order only).  The operations apply the chain rule exactly:

    (a b).d = a d_b + b d_a                (a b).e = a e_b + b e_a + d_a ⊗ d_b,C + d_b ⊗ d_a,C
    f(a).d  = f'(a) d_a                    f(a).e  = f'(a) e_a + f''(a) d_a ⊗ d_a,C

(d_C: the first nc entries of d).  The pressures p(ρ_l, T) come from the equation of state, whose
value and partials CoolProp computes first and the tape's EOS operations read (`EOS`).

This file imports nothing from the package: numba validates a cached kernel by the contents
of its own source file only, and `compiled.py` imports it from a per-user copy named by its
content digest (never import it directly).
"""
import math

import numba
import numpy as np

#: opcodes of a tape row (opcode, out, a, b) with a float parameter s:
#: out = a + b, a - b, a b, s a, a + s, 1/a, a**s, tanh a, ln(1 + e^a), σ(a) = 1/(1 + e^-a),
#: and p_EOS(ρ = a, T = b) at node s
ADD, SUB, MUL, SCALE, SHIFT, RECIPROCAL, POWER, TANH, SOFTPLUS, LOGISTIC, EOS = range(11)
#: the equation of state at one node as passed in (CoolProp, density-temperature inputs):
#: p, (∂p/∂ρ)_T, (∂p/∂T)_ρ, ∂²p/∂ρ², ∂²p/∂ρ∂T, ∂²p/∂T²
EOS_COLUMNS = 6
N_UNKNOWNS = 3


def kernel(fn):
    """`fn` compiled in nopython mode, cached on disk (IEEE semantics on division by zero)."""
    return numba.njit(cache=True, error_model='numpy')(fn)


@kernel
def _linear(v, d, e, out, a, alpha, b, beta):
    """Jet out = alpha a + beta b."""
    v[out] = alpha * v[a] + beta * v[b]
    for r in range(d.shape[1]):
        d[out, r] = alpha * d[a, r] + beta * d[b, r]
        for c in range(e.shape[2]):
            e[out, r, c] = alpha * e[a, r, c] + beta * e[b, r, c]


@kernel
def _apply(v, d, e, out, a, f, df, d2f):
    """Jet out = f(a) from f, f', f'' at a's value: d = f' d_a, e = f' e_a + f'' d_a ⊗ d_a,C."""
    v[out] = f
    for r in range(d.shape[1]):
        d[out, r] = df * d[a, r]
        for c in range(e.shape[2]):
            e[out, r, c] = df * e[a, r, c] + d2f * d[a, r] * d[a, c]


@kernel
def _product(v, d, e, out, a, b):
    """Jet out = a b: d = a d_b + b d_a, e = a e_b + b e_a + d_a ⊗ d_b,C + d_b ⊗ d_a,C."""
    va, vb = v[a], v[b]
    v[out] = va * vb
    for r in range(d.shape[1]):
        d[out, r] = va * d[b, r] + vb * d[a, r]
        for c in range(e.shape[2]):
            e[out, r, c] = va * e[b, r, c] + vb * e[a, r, c] + d[a, r] * d[b, c] + d[b, r] * d[a, c]


@kernel
def _eos(v, d, e, out, rho, t, eos):
    """Jet out = p(ρ, T) from the EOS row eos: d = p_ρ d_ρ + p_T d_T,
    e = p_ρ e_ρ + p_T e_T + p_ρρ d_ρ⊗d_ρ,C + p_ρT (d_ρ⊗d_T,C + d_T⊗d_ρ,C) + p_TT d_T⊗d_T,C."""
    p_r, p_t, p_rr, p_rt, p_tt = eos[1], eos[2], eos[3], eos[4], eos[5]
    v[out] = eos[0]
    for r in range(d.shape[1]):
        d[out, r] = p_r * d[rho, r] + p_t * d[t, r]
        for c in range(e.shape[2]):
            e[out, r, c] = (p_r * e[rho, r, c] + p_t * e[t, r, c] + p_rr * d[rho, r] * d[rho, c]
                            + p_rt * (d[rho, r] * d[t, c] + d[t, r] * d[rho, c]) + p_tt * d[t, r] * d[t, c])


@kernel
def _sigma(w):
    """σ(w) = 1/(1 + e^-w) (0 below w = -700)."""
    return 1.0 / (1.0 + math.exp(-w)) if w > -700.0 else 0.0


@kernel
def _run(ops, params, eos, v, d, e):
    """Execute the tape rows in order on the jets (v, d, e), whose input slots are filled."""
    for i in range(ops.shape[0]):
        op, out, a, b = ops[i, 0], ops[i, 1], ops[i, 2], ops[i, 3]
        s = params[i]
        if op == ADD:
            _linear(v, d, e, out, a, 1.0, b, 1.0)
        elif op == SUB:
            _linear(v, d, e, out, a, 1.0, b, -1.0)
        elif op == MUL:
            _product(v, d, e, out, a, b)
        elif op == SCALE:
            _linear(v, d, e, out, a, s, a, 0.0)
        elif op == SHIFT:
            _linear(v, d, e, out, a, 1.0, a, 0.0)
            v[out] += s
        elif op == RECIPROCAL:                        # f' = -1/a², f'' = 2/a³
            r = 1.0 / v[a]
            _apply(v, d, e, out, a, r, -r * r, 2.0 * r * r * r)
        elif op == POWER:                             # f' = s a**(s-1), f'' = s (s-1) a**(s-2)
            f = v[a] ** s
            df = s * f / v[a]
            _apply(v, d, e, out, a, f, df, (s - 1.0) * df / v[a])
        elif op == TANH:                              # f' = 1 - tanh², f'' = -2 tanh (1 - tanh²)
            f = math.tanh(v[a])
            _apply(v, d, e, out, a, f, 1.0 - f * f, -2.0 * f * (1.0 - f * f))
        elif op == SOFTPLUS:                          # ln(1 + e^w) without overflow: f' = σ, f'' = σ (1 - σ)
            w = v[a]
            sg = _sigma(w)
            _apply(v, d, e, out, a, max(w, 0.0) + math.log1p(math.exp(-abs(w))), sg, sg * (1.0 - sg))
        elif op == LOGISTIC:                          # σ' = σ (1 - σ), σ'' = σ' (1 - 2σ)
            sg = _sigma(v[a])
            ds = sg * (1.0 - sg)
            _apply(v, d, e, out, a, sg, ds, ds * (1.0 - 2.0 * sg))
        else:                                         # EOS
            _eos(v, d, e, out, a, b, eos[int(s)])


@kernel
def evaluate(ops, params, n_slots, eos, inputs, inputs_d, inputs_e, outputs, nc):
    """Run a tape: ``inputs`` (values), ``inputs_d`` (derivatives (n_in, n)) and ``inputs_e`` (mixed blocks
    (n_in, 2, ndir) between the interface slots, the last two, and the design slots N_UNKNOWNS ...
    N_UNKNOWNS + ndir) fill the first n_in jets; eos: (3, EOS_COLUMNS) at the nodes; nc: the mixed columns
    (0: first order).  Returns the values (n_out,), d (n_out, n) and e (n_out, n, nc) of the ``outputs``."""
    n_in, n = inputs_d.shape
    ndir = inputs_e.shape[2]
    v, d, e = np.empty(n_slots), np.empty((n_slots, n)), np.empty((n_slots, n, nc))
    for k in range(n_in):
        v[k] = inputs[k]
        for r in range(n):
            d[k, r] = inputs_d[k, r]
            for c in range(nc):
                e[k, r, c] = 0.0
        if nc > 0:
            for a in range(2):
                for b in range(ndir):
                    e[k, n - 2 + a, N_UNKNOWNS + b] = inputs_e[k, a, b]
    _run(ops, params, eos, v, d, e)
    m = outputs.size
    out_v, out_d, out_e = np.empty(m), np.empty((m, n)), np.empty((m, n, nc))
    for y in range(m):
        k = outputs[y]
        out_v[y] = v[k]
        for r in range(n):
            out_d[y, r] = d[k, r]
            for c in range(nc):
                out_e[y, r, c] = e[k, r, c]
    return out_v, out_d, out_e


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


@kernel
def implicit_tangents(d, e, ndir):
    """Total tangents and mixed second derivatives of stage outputs Y from the partials of one evaluation.

    d (3 + m, n), e (3 + m, n, nc): the residuals R (first three rows) and the outputs, with the unknowns
    seeded in the first N_UNKNOWNS slots; nc = N_UNKNOWNS + ndir (0 if ndir = 0), the interface slots the
    last two.  J = dR/drho_l, drho_l = -J⁻¹ dR/dinputs (implicit function theorem), dY = dY/dinputs +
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
            r = n - 2 + a                     # the interface slot, and its column r - k in drho
            for b in range(ndir):
                s = e[y, r, k + b]
                for j in range(k):
                    inner = e[y, j, k + b]
                    for i in range(k):
                        inner -= e[y, j, i] * drho[i, b]
                    s -= e[y, r, j] * drho[j, b] + drho[j, r - k] * inner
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
