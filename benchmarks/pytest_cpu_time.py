"""pytest plugin: CPU seconds (the test process and its waited-for children) and wall seconds per test.

    PYTHONPATH=benchmarks python3 -m pytest -q -n 2 --dist loadgroup -p pytest_cpu_time tests

appends `cpu<TAB>wall<TAB>node id` per test to $SUITE_CPU_FILE (default benchmarks/results/suite_cpu_per_test.tsv;
remove it first) from every xdist worker.  CPU time, unlike wall time, hardly moves with the other jobs on
the machine: this is how the suite's time is split by test (README, docs/benchmarks.md).  A test's module
and session fixtures are counted in the first test that uses them.
"""
import os
import resource
import time
from pathlib import Path

import pytest

OUT = Path(os.environ.get('SUITE_CPU_FILE', Path(__file__).resolve().parent / 'results' / 'suite_cpu_per_test.tsv'))


def _cpu():
    own, children = resource.getrusage(resource.RUSAGE_SELF), resource.getrusage(resource.RUSAGE_CHILDREN)
    return own.ru_utime + own.ru_stime + children.ru_utime + children.ru_stime


@pytest.hookimpl(hookwrapper=True)
def pytest_runtest_protocol(item, nextitem):
    cpu, wall = _cpu(), time.perf_counter()
    yield
    OUT.parent.mkdir(parents=True, exist_ok=True)
    with OUT.open('a') as fh:
        fh.write(f'{_cpu() - cpu:.1f}\t{time.perf_counter() - wall:.1f}\t{item.nodeid}\n')
