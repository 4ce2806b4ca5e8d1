"""The progress line the commands print while a simulation runs (`progress(Progress)` of
`flexmbs.simulation.simulate` and `driver.master.cosimulate`)."""
import sys


def print_progress(p, stream=sys.stderr):
    """One progress line: simulated time, percentage, steps/s and the remaining wall time."""
    print(f"  t = {p.t:8.4f} s  {100 * p.fraction:5.1f} %  {p.steps_per_second:7.0f} steps/s  "
          f"ETA {p.eta:6.1f} s", file=stream, flush=True)
