"""Suite-wide settings: the longest tests are collected first, and run in that order.

With `pytest -n 2 --dist loadgroup` (README, .ci/run) the workers take the work units (an
xdist_group, or a single test) in collection order; the longest ones (the coarse weir
optimisation, the group of coupled central differences of the weir at its default design,
the coupled weir against its reference coupling, the FMU boundary's sweeps and leak checks,
the hydraulic tangent differences) start first, so that no worker is left with a long test
when the other has finished.  pytest-xdist would sort the groups by their number of tests
instead (`--loadscope-reorder`, its default): this order replaces it.  Each module's tests
stay together and in their order, so module fixtures are set up once per worker.
"""
import os
import shutil
import subprocess
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parent.parent
# the FMUs of a test session go to this checkout's build/ (not the user's build folder, which other
# checkouts and sessions on the machine share); subprocesses inherit it
os.environ.setdefault('FLEXDESIGN_BUILD_DIR', str(ROOT / 'build'))

#: node-id prefixes (relative to tests/), longest first (measured CPU times); the rest keeps the file order
LONGEST_FIRST = (
    'test_optimize.py::test_coarse_optimisation',
    'test_optimize.py::test_coupled_gradients_match_central_differences[default',
    'test_optimize.py::test_coupled_gradients_match_central_differences[moved',
    'test_coupling_convergence.py',
    'test_fmu_boundary.py',
    'test_hydraulics_tangents.py',
    'test_master.py',
    'test_cli_coupled.py',
    'test_weir_model.py',
)


def pytest_configure(config):
    if hasattr(config.option, 'loadscopereorder'):        # pytest-xdist: keep the collection order below
        config.option.loadscopereorder = False


def _rank(item):
    nodeid = item.nodeid.removeprefix('tests/')
    return next((k for k, prefix in enumerate(LONGEST_FIRST) if nodeid.startswith(prefix)), len(LONGEST_FIRST))


def pytest_collection_modifyitems(items):
    items.sort(key=_rank)          # stable: the order inside each rank is the collection order


@pytest.fixture(scope='session')
def c_host(tmp_path_factory):
    """tests/c_host/fmi2_host.c compiled with gcc (which build.py's g++ brings along): a C FMI host."""
    assert shutil.which('gcc'), 'gcc is needed to compile the C host tests/c_host/fmi2_host.c'
    host = tmp_path_factory.mktemp('c_host') / 'fmi2_host'
    subprocess.run(['gcc', '-O1', '-Wall', '-Werror', '-o', str(host), str(ROOT / 'tests' / 'c_host' / 'fmi2_host.c')],
                   check=True)
    return host
