"""Stress responses and their Kreisselmeier–Steinhauser (KS) aggregate, with design tangents.

Stress at the recovery points of a body (Invariants.S_sigma, S_tau):
    σ = S_σ q_f ,  τ = S_τ q_f ,  σ_eq = √(σ² + 3τ²)                (von Mises)
    ∇σ = ∇S_σ q_f + S_σ ∇q_f  (∇S from the invariant tangents),  ∇σ_eq = (σ∇σ + 3τ∇τ)/σ_eq

KS of element e over the whole motion, on the normalised stress g = σ_eq/σ_lim:

    'integral' (default, used by the optimiser):
        KS_e = (1/ρ) ln( (1/T) ∫₀ᵀ Σ_p exp(ρ g_p(t)) dt )
    'discrete':
        KS_e = (1/ρ) ln( Σ_n Σ_p exp(ρ g_p(t_n)) )

The discrete form bounds the maximum from above but grows by ln(N)/ρ with the
number N of time samples, so it drifts when the step is refined; the integral form
(rectangle rule with weights h/T) converges as h → 0.  It tracks the peak within
about (1/ρ) ln(T/τ_peak) below, plus ln(P)/ρ above from the sum over the P points.
Both are evaluated in the shifted, overflow-free form: a running maximum m with
s = Σ w exp(ρ(g − m)), rescaled when m grows; KS = m + ln(s)/ρ and
∇KS = Σ w exp(ρ(g − m)) ∇g / s.
"""
import numpy as np
import scipy.sparse as sp

from .compiled import kernels


class StressOperator:
    """σ_eq at the recovery points of a flexible body with its design tangents (`kernels.stress_with_tangents`):
    S_σ, S_τ and their invariant tangents ∇S_σ, ∇S_τ per direction (`dinvs[j]`, None: unchanged in j)
    gathered once on the union of their nonzero patterns."""

    def __init__(self, body, inv, dinvs):
        self.f_idx, self.k = body.f_idx, len(dinvs)
        dense = [_dense(inv.S_sigma), _dense(inv.S_tau)]
        tangents = {j: (_dense(d.S_sigma), _dense(d.S_tau)) for j, d in enumerate(dinvs) if d is not None}
        pattern = sp.csr_matrix(np.any([m != 0.0 for m in dense + [m for pair in tangents.values() for m in pair]],
                                       axis=0))
        self.indptr, self.indices = pattern.indptr.astype(np.int64), pattern.indices.astype(np.int64)
        rows = np.repeat(np.arange(len(self.indptr) - 1), np.diff(self.indptr))
        self.s_sigma, self.s_tau = (np.ascontiguousarray(m[rows, self.indices]) for m in dense)
        self.ds_sigma, self.ds_tau = np.zeros((self.k, len(rows))), np.zeros((self.k, len(rows)))
        for j, (d_sigma, d_tau) in tangents.items():
            self.ds_sigma[j], self.ds_tau[j] = d_sigma[rows, self.indices], d_tau[rows, self.indices]

    def __call__(self, q, dq):
        """σ_eq (P,) and its tangents (k, P) at state q with the state tangents dq (k × n)."""
        seq, dseq = np.empty(len(self.indptr) - 1), np.empty((self.k, len(self.indptr) - 1))
        dqf = np.ascontiguousarray(dq[:, self.f_idx]) if self.k else np.zeros((0, len(self.f_idx)))
        kernels.stress_with_tangents(self.indptr, self.indices, self.s_sigma, self.s_tau, self.ds_sigma,
                                     self.ds_tau, np.ascontiguousarray(q[self.f_idx], dtype=float), dqf, seq, dseq)
        return seq, dseq


def _dense(matrix):
    return matrix.toarray() if sp.issparse(matrix) else np.asarray(matrix)


def equivalent_stress_with_tangents(body, inv, dinvs, q, dq):
    """σ_eq at every recovery point (P,) and its tangents (k, P); `dinvs[j]` may be None (`StressOperator`,
    for one evaluation)."""
    return StressOperator(body, inv, dinvs)(q, dq)


def element_groups(body):
    """Element index of every stress recovery point of a flexible body (the KS groups)."""
    ne = len(body.mesh.elements)
    return np.repeat(np.arange(ne), body.inv.S_sigma.shape[0] // ne)


class KSAggregate:
    """Streaming, overflow-free KS per group of points (e.g. per element) over time."""

    def __init__(self, groups, rho=100.0, form='integral', k=0):
        if form not in ('integral', 'discrete'):
            raise ValueError(f"KS form must be 'integral' or 'discrete', got {form!r}")
        if not rho > 0:
            raise ValueError(f"KS parameter rho must be positive, got {rho}")
        self.groups = np.asarray(groups)          # (P,) group index of every point
        self.n_groups = int(self.groups.max()) + 1 if len(self.groups) else 0
        self.rho, self.form = float(rho), form
        self.m = np.full(self.n_groups, -np.inf)
        self.s = np.zeros(self.n_groups)
        self.ds = np.zeros((k, self.n_groups))
        self.total_weight = 0.0
        self._indicator = np.zeros((len(self.groups), self.n_groups))      # point p -> its group: Σ_p in one product
        self._indicator[np.arange(len(self.groups)), self.groups] = 1.0

    def add(self, g, dg=None, weight=1.0):
        """Add one time sample: g (P,) normalised stresses, dg (k, P) their tangents."""
        if self.form == 'discrete':
            weight = 1.0
        self.total_weight += weight
        gmax = np.full(self.n_groups, -np.inf)
        np.maximum.at(gmax, self.groups, g)
        m_new = np.maximum(self.m, gmax)
        scale = np.exp(self.rho * (self.m - m_new))          # rescale the old sums
        self.s *= scale
        self.ds *= scale
        e = weight * np.exp(self.rho * (g - m_new[self.groups]))
        self.s += np.bincount(self.groups, e, self.n_groups)
        if dg is not None and len(dg):
            self.ds += (e * dg) @ self._indicator
        self.m = m_new

    def value(self):
        """KS per group and its tangents (k, n_groups)."""
        s = self.s / self.total_weight if self.form == 'integral' else self.s
        return self.m + np.log(s) / self.rho, self.ds / self.s


class StressResponses:
    """The stress responses of a run: σ_eq/σ_lim of every flexible body at the state of a stepper, with
    the design tangents (`tangents`: DesignTangents, None without directions), and their KS per element
    (`KSAggregate` of `form` with parameter `rho`) over the samples added."""

    def __init__(self, bodies, stress_limit, rho=100.0, form='integral', tangents=None, k=0):
        if not stress_limit > 0.0:
            raise ValueError(f"stress_limit must be > 0, got {float(stress_limit)!r}")
        self.stress_limit, self.tangents, self.k = float(stress_limit), tangents, k
        self.flexible = [(i, b) for i, b in enumerate(bodies) if b.is_flexible]
        self.ks = {b.name: KSAggregate(element_groups(b), rho, form, self.k) for _, b in self.flexible}
        #: each flexible body's stress operator with its invariant tangents (fixed for the run: made once)
        self._stress = {i: StressOperator(b, b.inv, [tangents.dinv[j][i] for j in range(k)] if k else [])
                        for i, b in self.flexible}

    def normalised_stress(self, q):
        """{body: (σ_eq/σ_lim at every recovery point (P,), its tangents (k, P))} at state q."""
        dq, out = self.tangents.dq if self.k else np.zeros((0, 0)), {}
        for i, b in self.flexible:
            seq, dseq = self._stress[i](q, dq)
            out[b.name] = seq / self.stress_limit, dseq / self.stress_limit
        return out

    def sample(self, q, weight):
        """Add the stresses at state q to every body's KS with this weight (h/T, or h for KS sums)."""
        for name, (g, dg) in self.normalised_stress(q).items():
            self.ks[name].add(g, dg, weight=weight)

    def ks_values(self):
        """{body: (KS (n_el,), ∇KS (k, n_el))} over the samples so far."""
        return {name: agg.value() for name, agg in self.ks.items()}


def element_peak_stress(body, q):
    """The largest σ_eq = √(σ² + 3τ²) [Pa] (`kernels.von_mises`) over the recovery points of each element of a
    flexible body at state q."""
    sigma, tau = body.stresses(body.inv, q)
    return kernels.von_mises(sigma, tau).reshape(len(body.mesh.elements), -1).max(axis=1)
