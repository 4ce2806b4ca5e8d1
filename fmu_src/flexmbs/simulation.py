"""Run a built scene with the generalized-α stepper and record its outputs.

`simulate(built)` integrates to the end time, recording every output at t0 and every
`every`-th step (and at the end); `progress(Progress)` is called about once per
`progress_interval` seconds of wall time.  A `SolverError` propagates unchanged.
"""
import math
import time
from dataclasses import dataclass

import numpy as np

from .integrator import GeneralizedAlpha


@dataclass
class Progress:
    """State of a running simulation, handed to the progress callback."""
    t: float
    end_time: float
    steps: int
    n_steps: int
    wall_time: float

    @property
    def fraction(self):
        return self.steps / self.n_steps

    @property
    def steps_per_second(self):
        return self.steps / self.wall_time if self.wall_time > 0 else math.inf

    @property
    def eta(self):
        """Estimated remaining wall time [s]."""
        return (self.n_steps - self.steps) / self.steps_per_second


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


def simulate(built, end_time=None, step_size=None, progress=None, every=None, progress_interval=1.0):
    """Integrate `built` (a BuiltScene) from t = 0 to `end_time` (default: the scene's solver settings)."""
    s = built.solver
    end_time = s['end_time'] if end_time is None else float(end_time)
    h = s['step_size'] if step_size is None else float(step_size)
    every = s['output_every'] if every is None else int(every)
    if not (end_time > 0 and h > 0 and every >= 1):
        raise ValueError(f"need end_time > 0, step_size > 0, every >= 1; got {end_time}, {h}, {every}")
    n_steps = max(1, math.ceil(end_time / h - 1e-9))
    stepper = GeneralizedAlpha(built.system, built.q0, built.qd0, h, rho_inf=s['rho_inf'], tol=s['newton_tol'],
                               max_iter=s['max_iterations'])
    columns = [c for o in built.outputs for c in o.columns]
    groups, start = {}, 0
    for o in built.outputs:
        groups[o.name] = slice(start, start + len(o.columns))
        start += len(o.columns)
    n_rec = n_steps // every + 1 + (n_steps % every != 0)
    times, data = np.zeros(n_rec), np.zeros((n_rec, len(columns)))

    def record(i):
        times[i] = stepper.t
        if built.outputs:
            data[i] = np.concatenate([o.values(stepper, built) for o in built.outputs])

    wall0 = time.perf_counter()
    stepper.initialize()
    record(0)
    rec, last_report = 1, wall0
    for k in range(1, n_steps + 1):
        stepper.step()
        if k % every == 0 or k == n_steps:
            record(rec)
            rec += 1
        now = time.perf_counter()
        if progress is not None and (now - last_report >= progress_interval or k == n_steps):
            progress(Progress(stepper.t, n_steps * h, k, n_steps, now - wall0))
            last_report = now
    wall = time.perf_counter() - wall0
    stats = dict(steps=n_steps, newton_iterations=stepper.newton_iterations, wall_time=wall,
                 steps_per_second=n_steps / wall if wall > 0 else math.inf, step_size=h,
                 coordinates=built.system.n, constraints=built.system.m)
    return Result(built.scene.name, times, columns, data, groups, stats)
