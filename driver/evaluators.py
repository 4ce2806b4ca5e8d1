"""Evaluators: a design in, an `Evaluation` out (the structural mass, the KS of every element and their
design gradients, one simulation with direct-differentiation sensitivities in all design directions).

`InProcessEvaluator` runs the mechanism library in this process (scenes without a co-simulation input);
`CoupledEvaluator` the two FMUs through the fmpy master.  Every load case of a scene at once, on a runner:
driver/load_case_evaluator.py.
"""
import time
from dataclasses import dataclass, field

import numpy as np


@dataclass
class Evaluation:
    """Responses of one design with their gradients (rows: constraints, columns: design)."""
    mass: float
    mass_grad: np.ndarray
    ks: np.ndarray                  # normalised KS of every element (σ/σ_lim)
    ks_grad: np.ndarray             # (n_elements, n_design)
    labels: list                    # [(body, element)]
    timing: dict = field(default_factory=dict)


class InProcessEvaluator:
    """The mechanism library alone (scenes without a co-simulation input)."""

    def __init__(self, scene, stress_limit, ks_rho):
        self.scene, self.stress_limit, self.ks_rho = scene, stress_limit, ks_rho

    def __call__(self, design):
        from flexmbs.sensitivity import simulate_with_sensitivities
        t0 = time.perf_counter()
        r = simulate_with_sensitivities(self.scene, design, ks_rho=self.ks_rho, stress_limit=self.stress_limit)
        labels = [(b, e) for b, (v, _) in r.ks.items() for e in range(len(v))]
        ks = np.concatenate([v for v, _ in r.ks.values()])
        ks_grad = np.concatenate([g.T for _, g in r.ks.values()])
        wall = time.perf_counter() - t0
        timing = dict(total=wall, partials=r.stats['partials_time'], tangents=r.stats.get('tangent_time', 0.0))
        timing['simulation'] = r.stats['wall_time'] - timing['tangents']
        timing['overhead'] = wall - timing['simulation'] - timing['tangents'] - timing['partials']
        return Evaluation(r.mass, r.mass_tangent, ks, ks_grad, labels, timing)


class CoupledEvaluator:
    """One coupled co-simulation of the two FMUs through the fmpy master per design.

    The mechanism FMU gets the design and the KS settings as parameters and computes
    all design directions; the master carries them through the hydraulic FMU (force
    tangents) and back; mass, KS values and their gradients are read from the
    mechanism FMU's outputs at the end.  Settings come from the scene's
    `[cosimulation]` table (valve command, hydraulic parameters, communication step),
    or from a load case's scene (driver/load_cases.py), which the mechanism FMU built for
    `scene` runs through its `scene` parameter.  `end_time` [s] stops the master earlier
    than the scene's `solver.end_time`; `step` [s] replaces both the communication step and the
    mechanism step (the FMU parameter `solver.step_size`) of the scene; `progress(Progress)` is called every
    4 s of an evaluation and at its end (`cosimulate`'s protocol).  `fmus`: the (hydraulic, mechanism) FMU pair built
    for the scene file (default: built here).  With `keep_instances` the FMU instances stay
    instantiated between calls and are reset (fmi2Reset) before the next evaluation.
    """

    def __init__(self, scene, stress_limit, ks_rho, mechanism_start=None, hydraulic_start=None, end_time=None,
                 fmus=None, keep_instances=False, step=None, progress=None):
        from driver.fmus import build_pair
        from flexmbs.scene_schema import SceneError
        self.scene, self.stress_limit, self.ks_rho = scene, stress_limit, ks_rho
        self.mechanism_start = dict(mechanism_start or {})
        self.hydraulic_start = dict(hydraulic_start or {})
        self.k = len(scene.design)
        if scene.source is None:
            raise SceneError(f"scene {scene.name!r}: the coupled evaluator builds the mechanism FMU for a scene "
                             f"file; load the scene from its file")
        if end_time is not None and not end_time > 0.0:
            raise ValueError(f"end_time must be > 0 s, got {end_time!r}")
        self.hydraulic_fmu, self.mechanism_fmu = fmus or build_pair(scene.source, ndir=max(self.k, 1))
        self.end_time = end_time or scene.solver['end_time']
        if step is not None and not step > 0.0:
            raise ValueError(f"step must be > 0 s, got {step!r}")
        self.step, self.progress = step, progress
        if step is not None:
            self.mechanism_start['solver.step_size'] = float(step)
        self.bodies = {n: len(scene.mesh(n).elements) for n, b in scene.bodies.items() if b.flexible}
        self.kept = {} if keep_instances else None          # directions -> (mechanism, hydraulics)

    def __call__(self, design, directions=True, load_case=None):
        """Mass, KS and (with `directions`) their gradients at `design` (in the scene of `load_case`, if
        given): the derivatives of exactly this evaluation (the stabilisation gains carry their
        tangents through the master)."""
        from driver.fmu_slave import CoSimulationError, close_all
        from driver.master import CouplingDivergedError, communication_step, cosimulate, valve_command
        t0 = time.perf_counter()
        case = load_case or self.scene
        start = {f'design.{v.name}': float(x) for v, x in zip(self.scene.design, design)}
        start |= {'ks_rho': self.ks_rho, 'stress_limit': self.stress_limit, **self.mechanism_start}
        if load_case is not None:
            start['scene'] = str(load_case.source)
        hydraulic_start = dict(case.cosimulation['hydraulics'], **self.hydraulic_start)
        k = self.k if directions else 0
        mechanism, hydraulics = self._instances(k, start, hydraulic_start)
        try:
            cosimulate(mechanism, hydraulics, self.step or communication_step(case), self.end_time, k, valve_command(case),
                       stabilise=case.cosimulation['stabilise'], corrections=case.cosimulation['corrections'],
                       progress=self.progress, progress_interval=4.0)
        except (CoSimulationError, CouplingDivergedError):
            close_all((mechanism, hydraulics))          # a failed pair is freed, never kept
            raise
        mass = mechanism.read(['mass'] + [f'mass_tangent[{i}]' for i in range(k)])
        labels, ks, ks_grad = [], [], []
        for body, ne in self.bodies.items():
            ks.append(mechanism.read([f'ks_{body}[{e}]' for e in range(ne)]))
            ks_grad.append(mechanism.read([f'ks_{body}_tangent[{e},{i}]' for e in range(ne)
                                           for i in range(k)]).reshape(ne, k))
            labels += [(body, e) for e in range(ne)]
        if self.kept is None:
            for slave in (mechanism, hydraulics):
                slave.close()
        else:
            self.kept[k] = mechanism, hydraulics
        wall = time.perf_counter() - t0
        return Evaluation(mass[0], mass[1:], np.concatenate(ks), np.concatenate(ks_grad), labels,
                          dict(total=wall))

    def _instances(self, k, mechanism_start, hydraulic_start):
        """The FMU pair for k directions with these start values: kept instances reset, or new ones."""
        from driver.fmu_slave import open_pair
        kept = self.kept.pop(k, None) if self.kept is not None else None
        if kept is None:
            return open_pair(self.hydraulic_fmu, self.mechanism_fmu, k, mechanism_start, hydraulic_start)
        mechanism, hydraulics = kept
        mechanism.reset(dict({'sensitivities': k > 0}, **mechanism_start))
        hydraulics.reset(hydraulic_start)
        return mechanism, hydraulics
