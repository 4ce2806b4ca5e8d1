"""Suite-wide settings: the longest tests are collected first.

With `pytest -n 2 --dist loadgroup` (README, .ci/run) the workers take the tests in collection
order; the longest ones (the coarse weir optimisation, its two groups of coupled central
differences, the hydraulic tangent differences, the leak checks) start first, so that no worker
is left with a long test when the other has finished.  Each module's tests stay together and in
their order, so module fixtures are set up once per worker.
"""

#: node-id prefixes (relative to tests/), longest first; the rest keeps the file order
LONGEST_FIRST = (
    'test_optimize.py::test_coarse_optimisation',
    'test_optimize.py',
    'test_hydraulics_tangents.py',
    'test_fmu_boundary.py',
    'test_master.py',
    'test_weir_model.py',
)


def _rank(item):
    nodeid = item.nodeid.removeprefix('tests/')
    return next((k for k, prefix in enumerate(LONGEST_FIRST) if nodeid.startswith(prefix)), len(LONGEST_FIRST))


def pytest_collection_modifyitems(items):
    items.sort(key=_rank)          # stable: the order inside each rank is the collection order
