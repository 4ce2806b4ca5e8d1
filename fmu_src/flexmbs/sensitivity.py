"""Semi-analytical design sensitivity analysis of a scene (eq. 2–3 of the method).

Before the run, once per design: the partials ∂I/∂d_i of every flexible body's
invariants (mass field, stiffness, stress-recovery matrices, structural mass) by
central differences of the pure invariant step (`invariants.design_partials`).
Directions are a seed matrix (k × n_design, default identity): direction j has the
invariant tangent Σ_i seed[j, i] ∂I/∂d_i.  During the run the generalized-α stepper
advances the tangents of q, q̇, q̈, λ by direct differentiation (`integrator.py`);
responses (outputs, stresses, KS, mass) carry their tangents.  With k = 0 nothing of
this is done and the cost is that of the plain simulation.
"""
import time
from dataclasses import dataclass

import numpy as np

from .integrator import DesignTangents
from .invariants import design_partials
from .responses import StressResponses
from .simulation import Recorder, new_stepper, run_steps, start, step_count


class DesignPartials:
    """∂I/∂d_i of every flexible body of a scene at one design, and ∂(structural mass)/∂d_i."""

    def __init__(self, scene, design, rel_step=1e-5):
        self.design = scene.check_design(design)
        self.n = len(self.design)
        self.bodies = {}
        for name, spec in scene.bodies.items():
            if spec.flexible:
                parts = design_partials(lambda d, nm=name: scene.body_invariants(nm, d), self.design, rel_step,
                                        scene.body_variables(name))
                self.bodies[name] = [p if p is not None and _nonzero(p) else None for p in parts]
        self.mass_gradient = np.array([sum(p[i].mass for p in self.bodies.values() if p[i] is not None)
                                       for i in range(self.n)])

    def seeded(self, built, seeds):
        """Invariant tangents dinv[j][b] for the bodies of `built` in the order of its system."""
        seeds = np.atleast_2d(np.asarray(seeds, dtype=float))
        if seeds.shape[1] != self.n:
            raise ValueError(f"seed matrix needs {self.n} columns (design variables), got shape {seeds.shape}")
        dinv = []
        for row in seeds:
            per_body = []
            for b in built.system.bodies:
                parts = self.bodies.get(b.name)
                terms = [(c, p) for c, p in zip(row, parts or []) if c != 0.0 and p is not None]
                if not terms:
                    per_body.append(None)
                    continue
                acc = terms[0][1].combine(terms[0][1], terms[0][0], 0.0)
                for c, p in terms[1:]:
                    acc = acc.combine(p, 1.0, c)
                per_body.append(acc.for_compute())
            dinv.append(per_body)
        return dinv


def _nonzero(inv):
    return inv.mass != 0.0 or abs(inv.m) > 0.0 or abs(inv.K).max() > 0.0


@dataclass
class SensitivityResult:
    """Values and tangents (k × …) of the responses of one run."""
    times: np.ndarray
    columns: list
    data: np.ndarray            # (n_rec, n_cols)
    tangents: np.ndarray        # (n_rec, k, n_cols)
    ks: dict                    # body -> (KS (n_el,), dKS (k, n_el)) of the normalised stress σ_eq/σ_lim
    mass: float
    mass_tangent: np.ndarray    # (k,)
    seeds: np.ndarray
    stats: dict


def simulate_with_sensitivities(scene, design=None, seeds=None, ks_rho=100.0, ks_form='integral',
                                stress_limit=100e6, end_time=None, step_size=None, rel_step=1e-5,
                                progress=None, every=None):
    """One run of the scene with the direct-differentiation tangents of all responses, recorded at t0,
    every `every`-th step (default: the scene's solver.output_every) and at the end; the KS samples
    every step; `progress(Progress)` as in `simulate`."""
    built = scene.build(design)
    s = built.solver
    nd = len(built.design)
    seeds = np.eye(nd) if seeds is None else np.atleast_2d(np.asarray(seeds, dtype=float)).reshape(-1, nd)
    k = len(seeds)
    t0 = time.perf_counter()
    partials = DesignPartials(scene, built.design_values, rel_step) if k else None
    t_partials = time.perf_counter() - t0
    tangents = DesignTangents(partials.seeded(built, seeds), built.inputs) if k else None
    end_time = s['end_time'] if end_time is None else float(end_time)
    h = s['step_size'] if step_size is None else float(step_size)
    every = s['output_every'] if every is None else int(every)
    n_steps = step_count(end_time, h)
    st = new_stepper(built, h, tangents)
    responses = StressResponses(built.system.bodies, stress_limit, ks_rho, ks_form, tangents, k)
    recorder = Recorder(built, n_steps, every, k)

    def after_step(stepper, step):
        """KS sample of every flexible body (weights h/T), then the outputs."""
        responses.sample(stepper.q, weight=1.0 / n_steps)
        recorder.after_step(stepper, step)

    start(st, built)
    st.initialize()
    recorder.record(st)
    wall = run_steps(st, n_steps, after_step, progress)
    mass = scene.structural_mass(built.design_values)
    return SensitivityResult(
        times=recorder.times, columns=recorder.columns, data=recorder.data, tangents=recorder.tangents,
        ks=responses.ks_values(), mass=mass,
        mass_tangent=seeds @ partials.mass_gradient if k else np.zeros(0), seeds=seeds,
        stats=dict(wall_time=wall, partials_time=t_partials, tangent_time=st.tangent_time, steps=n_steps,
                   directions=k, newton_iterations=st.newton_iterations))
