"""Run a built scene with the generalized-α stepper and record its outputs.

`simulate(built)` integrates to the end time, recording every output at t0 and every
`every`-th step (and at the end); `progress(Progress)` is called about once per
`progress_interval` seconds of wall time.  A `SolverError` propagates unchanged.

The pieces of every run of a scene, shared with the sensitivity run (sensitivity.py):
`step_count`, `new_stepper`, the `Recorder` of the outputs and `run_steps`, the one
stepping loop.  `step_count` and `ProgressReporter`, the one progress protocol, are
fmu_common.progress's, shared with the co-simulation master (driver/master.py).
"""
import math
import time
from dataclasses import dataclass

import numpy as np

from fmu_common.progress import ProgressReporter, step_count

from .integrator import GeneralizedAlpha
from .statics import StaticError


def new_stepper(built, h, tangents=None, t0=0.0):
    """The generalized-α stepper of a built scene with its solver settings (and design tangents)."""
    s = built.solver
    return GeneralizedAlpha(built.system, built.q0, built.qd0, h, t0=t0, rho_inf=s['rho_inf'], tol=s['newton_tol'],
                            max_iter=s['max_iterations'], tangents=tangents)


def start(stepper, built):
    """The scene's start (`[solver] start`): "static" solves the static equilibrium at t0 (statics.py) with the
    scene's input actuator (`input = true`, whose force a co-simulation partner sets) held at its length, its
    force the holding force, and returns the `StaticSolution`; "given" keeps the scene's q0, q̇0 and returns
    None.  Then `stepper.initialize()` as before."""
    if built.solver['start'] != 'static':
        return None
    if len(built.inputs) > 1:
        raise StaticError(f"static start: holds one input actuator, the scene has {len(built.inputs)}")
    return stepper.start_static(built.inputs[0] if built.inputs else None)


@dataclass
class Result:
    """Recorded outputs: `data[i, j]` is column j at `times[i]`; `groups` maps output names to columns."""
    name: str
    times: np.ndarray
    columns: list          # [(name, unit)]
    data: np.ndarray
    groups: dict           # output name -> slice of columns
    stats: dict

    def column(self, name):
        """Values of one column by name."""
        names = [c for c, _ in self.columns]
        if name not in names:
            raise KeyError(f"no column {name!r}; columns: {names}")
        return self.data[:, names.index(name)]

    def to_csv(self, path):
        header = ','.join(['time [s]'] + [f'{c} [{u}]' for c, u in self.columns])
        np.savetxt(path, np.column_stack([self.times, self.data]), delimiter=',', header=header, comments='',
                   fmt='%.10g')

    def to_npz(self, path):
        np.savez(path, times=self.times, data=self.data, columns=np.array([c for c, _ in self.columns]),
                 units=np.array([u for _, u in self.columns]))


class Recorder:
    """The scene's outputs at t0, after every `every`-th of `n_steps` steps and after the last:
    `times` (n_rec,), `data` (n_rec, columns) and, with k directions, `tangents` (n_rec, k, columns)."""

    def __init__(self, built, n_steps, every, k=0):
        self.built, self.n_steps, self.every, self.k = built, n_steps, every, k
        self.columns = [c for o in built.outputs for c in o.columns]
        n_rec = n_steps // every + 1 + (n_steps % every != 0)
        self.times, self.data = np.zeros(n_rec), np.zeros((n_rec, len(self.columns)))
        self.tangents = np.zeros((n_rec, k, len(self.columns)))
        self.n = 0

    @property
    def groups(self):
        """Output name -> slice of its columns."""
        groups, start = {}, 0
        for o in self.built.outputs:
            groups[o.name] = slice(start, start + len(o.columns))
            start += len(o.columns)
        return groups

    def record(self, stepper):
        b, i = self.built, self.n
        self.times[i] = stepper.t
        if b.outputs:
            self.data[i] = np.concatenate([o.values(stepper, b) for o in b.outputs])
            if self.k:
                self.tangents[i] = np.concatenate([o.tangents(stepper, b) for o in b.outputs], axis=1)
        self.n += 1

    def after_step(self, stepper, step):
        if step % self.every == 0 or step == self.n_steps:
            self.record(stepper)


def run_steps(stepper, n_steps, after_step, progress=None, progress_interval=1.0):
    """The stepping loop of a run: `stepper.step()` n_steps times, `after_step(stepper, k)` after step k
    (1-based), `progress(Progress)` about once per `progress_interval` s of wall time and after the last
    step.  Returns the wall time [s]."""
    report = ProgressReporter(progress, n_steps, n_steps * stepper.h, progress_interval)
    for k in range(1, n_steps + 1):
        stepper.step()
        after_step(stepper, k)
        report(k, stepper.t)
    return time.perf_counter() - report.wall0


def simulate(built, end_time=None, step_size=None, progress=None, every=None, progress_interval=1.0):
    """Integrate `built` (a BuiltScene) from t = 0 to `end_time` (default: the scene's solver settings)."""
    s = built.solver
    end_time = s['end_time'] if end_time is None else float(end_time)
    h = s['step_size'] if step_size is None else float(step_size)
    every = s['output_every'] if every is None else int(every)
    if not (end_time > 0 and h > 0 and every >= 1):
        raise ValueError(f"need end_time > 0, step_size > 0, every >= 1; got {end_time}, {h}, {every}")
    n_steps = step_count(end_time, h)
    stepper = new_stepper(built, h)
    recorder = Recorder(built, n_steps, every)
    wall0 = time.perf_counter()
    start(stepper, built)
    stepper.initialize()
    recorder.record(stepper)
    run_steps(stepper, n_steps, recorder.after_step, progress, progress_interval)
    wall = time.perf_counter() - wall0
    stats = dict(steps=n_steps, newton_iterations=stepper.newton_iterations, wall_time=wall,
                 steps_per_second=n_steps / wall if wall > 0 else math.inf, step_size=h,
                 coordinates=built.system.n, constraints=built.system.m)
    return Result(built.scene.name, recorder.times, recorder.columns, recorder.data, recorder.groups, stats)
