"""Regression guard (issue 13): the shipped scenes give the results of the engine at tag
`engine-python-0a15627` (the pure numpy engine) to 1e-10 relative.

The reference `tests/engine_reference/engine_python_0a15627.npz` was written by
`tests/engine_reference/make_reference.py` running that tagged engine; this test runs the same
script's scenes on the current engine.  Each recorded column (outputs, their design tangents,
KS values and tangents, mass) is compared relative to its largest magnitude over the run.
This guards against changes of the computed numbers; it proves nothing about their correctness
(that is what the other tests do).
"""
import importlib.util
from pathlib import Path

import numpy as np
import pytest

from flexmbs.scene import load_scene
from flexmbs.sensitivity import simulate_with_sensitivities

HERE = Path(__file__).resolve().parent / 'engine_reference'
REL = 1e-10


def _maker():
    spec = importlib.util.spec_from_file_location('make_reference', HERE / 'make_reference.py')
    mod = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(mod)
    return mod


MAKER = _maker()
REFERENCE = np.load(HERE / 'engine_python_0a15627.npz')


def relative_deviation(value, ref):
    """max |value − ref| / max |ref| per last-axis column (1 for a column that is zero in ref but not in value)."""
    value, ref = np.atleast_1d(value), np.atleast_1d(ref)
    axes = tuple(range(ref.ndim - 1))
    scale = np.max(np.abs(ref), axis=axes) if ref.ndim > 1 else np.abs(ref)
    dev = np.max(np.abs(value - ref), axis=axes) if ref.ndim > 1 else np.abs(value - ref)
    return np.max(np.where(scale > 0, dev / np.where(scale > 0, scale, 1.0), np.where(dev > 0, 1.0, 0.0)))


@pytest.mark.parametrize('name', list(MAKER.HORIZON))
def test_shipped_scene_matches_the_python_engine(name):
    arrays = MAKER.record(name, load_scene, simulate_with_sensitivities)
    keys = sorted(k for k in REFERENCE.files if k.startswith(name + '/') and not k.endswith('newton_iterations'))
    assert sorted(k for k in arrays if not k.endswith('newton_iterations')) == keys
    np.testing.assert_array_equal(arrays[f'{name}/times'], REFERENCE[f'{name}/times'])
    worst = {k: relative_deviation(arrays[k], REFERENCE[k]) for k in keys}
    bad = {k: v for k, v in worst.items() if not v <= REL}
    assert not bad, f"{name}: relative deviation above {REL}: {bad}"
