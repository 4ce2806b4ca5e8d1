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


def equivalent_stress_with_tangents(body, inv, dinvs, q, dq):
    """σ_eq at every recovery point (P,) and its tangents (k, P); `dinvs[j]` may be None."""
    qf = q[body.f_idx]
    sig, tau = inv.S_sigma @ qf, inv.S_tau @ qf
    seq = np.sqrt(sig * sig + 3.0 * tau * tau)
    k = len(dinvs)
    if not k:
        return seq, np.zeros((0, len(seq)))
    dqf = np.ascontiguousarray(dq[:, body.f_idx].T)            # (nf, k): all directions in one product
    dsig, dtau = (inv.S_sigma @ dqf).T, (inv.S_tau @ dqf).T
    for j, dinv in enumerate(dinvs):
        if dinv is not None:
            dsig[j] += dinv.S_sigma @ qf
            dtau[j] += dinv.S_tau @ qf
    safe = np.where(seq > 0.0, seq, 1.0)
    return seq, np.where(seq > 0.0, (sig * dsig + 3.0 * tau * dtau) / safe, 0.0)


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
