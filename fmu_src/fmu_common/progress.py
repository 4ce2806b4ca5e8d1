"""The step count of a run and its progress reports: one protocol for the engine's runs (flexmbs.simulation)
and the co-simulation master (driver/master.py), which needs nothing else from the engine.

`step_count(end_time, h)` is the number of steps of a run; a `ProgressReporter` calls the user's
`progress(Progress)` about once per interval of wall time and after the last step.
"""
import math
import time
from dataclasses import dataclass


def step_count(end_time, h):
    """Steps of size h that cover [0, end_time]: ⌈end_time / h⌉ (1e-9 of slack for round-off), at least 1."""
    return max(1, math.ceil(end_time / h - 1e-9))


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


class ProgressReporter:
    """`progress(Progress)` about once per `interval` s of wall time and after the last of `n_steps` steps
    (none if `progress` is None); call it with the step count k and the time t after each step."""

    def __init__(self, progress, n_steps, end_time, interval=1.0):
        self.progress, self.n_steps, self.end_time, self.interval = progress, n_steps, end_time, interval
        self.wall0 = self.last_report = time.perf_counter()

    def __call__(self, k, t):
        if self.progress is None:
            return
        now = time.perf_counter()
        if now - self.last_report >= self.interval or k == self.n_steps:
            self.progress(Progress(t, self.end_time, k, self.n_steps, now - self.wall0))
            self.last_report = now
