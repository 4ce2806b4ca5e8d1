"""The load-case evaluator: every `[[load_cases]]` of a scene at one design as one Evaluation
(driver/evaluators.py), on a runner (driver/runner.py)."""
import dataclasses
import time

import numpy as np

from driver.evaluators import Evaluation
from driver.runner import Payload, Request


class LoadCaseError(RuntimeError):
    """A load case of a multi-case evaluation failed (the message names it and the others' results)."""


class LoadCaseEvaluator:
    """Every `[[load_cases]]` of the scene at one design, the cases in parallel on a runner
    (driver/runner.py), each one coupled co-simulation of the scene's FMU pair (CoupledEvaluator).

    One Evaluation: the constraints are the KS of every element in every case, labelled
    ('<body> [<case>]', element), with the gradients each case's FMUs computed; the mass is the
    scene's (the same in every case).  `end_time` [s] stops every case earlier than the scene's.
    """

    def __init__(self, scene, stress_limit, ks_rho, runner, end_time=None):
        from driver.fmus import build_pair
        from driver.load_cases import case_scene
        self.scene, self.runner = scene, runner
        fmus = tuple(Payload.of(p) for p in build_pair(scene.source, ndir=max(len(scene.design), 1)))
        self.scenes = {c.name: case_scene(scene, c) for c in scene.load_cases}
        self.requests = [Request(name, Payload.of(scene.source), fmus, (), stress_limit, ks_rho, Payload.of(s.source),
                                 end_time) for name, s in self.scenes.items()]

    def __call__(self, design):
        t0 = time.perf_counter()
        outcomes = self.runner.map([dataclasses.replace(r, design=tuple(float(x) for x in design))
                                    for r in self.requests])
        failed = [o for o in outcomes if o.error is not None]
        if failed:
            done = ', '.join(f'{o.name} (max KS {o.evaluation.ks.max():.4f})' for o in outcomes if o.error is None)
            raise LoadCaseError('; '.join(f'load case {o.name!r} failed: {o.error}' for o in failed)
                                + f'; completed: {done or "none"}')
        evaluations = [o.evaluation for o in outcomes]
        return Evaluation(evaluations[0].mass, evaluations[0].mass_grad, np.concatenate([e.ks for e in evaluations]),
                          np.concatenate([e.ks_grad for e in evaluations]),
                          [(f'{b} [{o.name}]', e) for o in outcomes for b, e in o.evaluation.labels],
                          dict(total=time.perf_counter() - t0, cases={o.name: o.wall for o in outcomes}))

    def most_loaded_case(self, evaluation):
        """The scene of the load case with the largest KS in `evaluation`."""
        label = evaluation.labels[int(np.argmax(evaluation.ks))][0]
        return self.scenes[label[label.rindex('[') + 1:-1]]

    def close(self):
        self.runner.close()
