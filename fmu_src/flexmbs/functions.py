"""Time functions with exact first and second derivatives: f(t) -> (f, ḟ, f̈).

Used by prescribed motions (driving constraints) and by loads.  Each function is
given in a scene as a table, e.g. ``{type = "sine", amplitude = 0.1, frequency = 2}``.
"""
import math

import numpy as np


class TimeFunction:
    """Base: subclasses implement `__call__(t) -> (f, df, ddf)`."""
    params = ()

    def __init__(self, **kw):
        unknown = set(kw) - set(self.params)
        if unknown:
            raise ValueError(f"time function '{self.kind}': unknown key(s) {sorted(unknown)}; allowed {list(self.params)}")
        missing = [p for p in self.required if p not in kw]
        if missing:
            raise ValueError(f"time function '{self.kind}': missing key(s) {missing}")
        for k, v in kw.items():
            if isinstance(v, bool) or not isinstance(v, (int, float)) or not math.isfinite(v):
                raise ValueError(f"time function '{self.kind}': {k} must be a finite number, got {v!r}")
            setattr(self, k, float(v))
        self.validate()

    required = ()

    def validate(self):
        pass


class Constant(TimeFunction):
    kind, params, required = 'constant', ('value',), ('value',)

    def __call__(self, t):
        return self.value, 0.0, 0.0


class Polynomial(TimeFunction):
    """f = c0 + c1 t + c2 t² + c3 t³."""
    kind, params = 'polynomial', ('c0', 'c1', 'c2', 'c3')
    c0 = c1 = c2 = c3 = 0.0

    def __call__(self, t):
        return (self.c0 + t * (self.c1 + t * (self.c2 + t * self.c3)),
                self.c1 + t * (2 * self.c2 + 3 * self.c3 * t), 2 * self.c2 + 6 * self.c3 * t)


class Sine(TimeFunction):
    """f = offset + amplitude·sin(2π·frequency·t + phase)."""
    kind, params, required = 'sine', ('amplitude', 'frequency', 'phase', 'offset'), ('amplitude', 'frequency')
    phase = offset = 0.0

    def __call__(self, t):
        w = 2.0 * math.pi * self.frequency
        s, c = math.sin(w * t + self.phase), math.cos(w * t + self.phase)
        return self.offset + self.amplitude * s, self.amplitude * w * c, -self.amplitude * w * w * s


class SmoothStep(TimeFunction):
    """Cosine ramp from `start_value` at t0 to `end_value` at t1 (C¹; f̈ jumps at the ends)."""
    kind, params, required = 'smooth_step', ('t0', 't1', 'start_value', 'end_value'), ('t1', 'end_value')
    t0 = start_value = 0.0

    def validate(self):
        if self.t1 <= self.t0:
            raise ValueError(f"time function 'smooth_step': t1 must be > t0, got t0={self.t0}, t1={self.t1}")

    def __call__(self, t):
        d = self.end_value - self.start_value
        if t <= self.t0:
            return self.start_value, 0.0, 0.0
        if t >= self.t1:
            return self.end_value, 0.0, 0.0
        T = self.t1 - self.t0
        x = math.pi * (t - self.t0) / T
        return (self.start_value + 0.5 * d * (1 - math.cos(x)), 0.5 * d * math.sin(x) * math.pi / T,
                0.5 * d * math.cos(x) * (math.pi / T) ** 2)


class SpinUp(TimeFunction):
    """θ(t) = (Ω/T)(t²/2 + (T/2π)²(cos(2πt/T) − 1)) for t < T, then Ω(t − T/2) (spin-up beam)."""
    kind, params, required = 'spin_up', ('omega', 'T'), ('omega', 'T')

    def validate(self):
        if self.T <= 0:
            raise ValueError(f"time function 'spin_up': T must be positive, got {self.T}")

    def __call__(self, t):
        W, T = self.omega, self.T
        if t >= T:
            return W * (t - 0.5 * T), W, 0.0
        k = 2.0 * math.pi / T
        return ((W / T) * (0.5 * t * t + (math.cos(k * t) - 1.0) / (k * k)),
                (W / T) * (t - math.sin(k * t) / k), (W / T) * (1.0 - math.cos(k * t)))


class Piecewise(TimeFunction):
    """Piecewise cosine blend through (times[i], values[i]): C¹, flat at every knot."""
    kind = 'piecewise'

    def __init__(self, times, values):
        t, v = np.asarray(times, dtype=float), np.asarray(values, dtype=float)
        if t.ndim != 1 or t.shape != v.shape or len(t) < 2:
            raise ValueError("time function 'piecewise': times and values must be equal-length lists (>= 2)")
        if not np.all(np.isfinite(t)) or not np.all(np.isfinite(v)):
            raise ValueError("time function 'piecewise': times and values must be finite")
        if np.any(np.diff(t) <= 0):
            raise ValueError(f"time function 'piecewise': times must increase strictly, got {list(t)}")
        self.t, self.v = t, v
        self.segments = [SmoothStep(t0=t[i], t1=t[i + 1], start_value=v[i], end_value=v[i + 1])
                         for i in range(len(t) - 1)]

    def __call__(self, t):
        if t <= self.t[0]:
            return self.v[0], 0.0, 0.0
        if t >= self.t[-1]:
            return self.v[-1], 0.0, 0.0
        return self.segments[int(np.searchsorted(self.t, t, side='right')) - 1](t)


KINDS = {c.kind: c for c in (Constant, Polynomial, Sine, SmoothStep, SpinUp, Piecewise)}


def make_function(spec, where):
    """Build a time function from a scene table or a bare number; `where` names the key for errors."""
    if isinstance(spec, (int, float)) and not isinstance(spec, bool):
        return Constant(value=spec)
    if not isinstance(spec, dict) or 'type' not in spec:
        raise ValueError(f"{where}: a time function is a number or a table with 'type' in {sorted(KINDS)}, got {spec!r}")
    kw = dict(spec)
    kind = kw.pop('type')
    if kind not in KINDS:
        raise ValueError(f"{where}: unknown time function type {kind!r}; choose from {sorted(KINDS)}")
    try:
        return KINDS[kind](**kw)
    except (TypeError, ValueError) as exc:
        raise ValueError(f"{where}: {exc}") from None
