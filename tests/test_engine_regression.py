"""Regression guard (issue 13): the shipped scenes give the results of the engine at tag
`engine-python-0a15627` (the pure numpy engine) to 1e-10 relative.

The reference `tests/engine_reference/engine_python_0a15627.npz` was written by
`tests/engine_reference/make_reference.py` running that tagged engine; this test runs the same
script's scenes on the current engine.  Every output (a node position, the reactions of a joint, the
stresses of a body: one group of columns) is compared relative to its largest magnitude over the
run, and so are its design tangents as relative sensitivities d_j ∂y/∂d_j over all directions
together (a tangent that is zero in exact arithmetic, such as the stress of a pendulum under its own
weight with respect to the section width, is round-off in both engines); KS values and tangents
likewise over the elements, the mass and its gradient.  This guards against changes of the computed
numbers; it proves nothing about their correctness (that is what the other tests do).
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


def relative_deviation(value, ref, groups):
    """max over groups of max |value − ref| / max |ref| over a group of last-axis columns (all times
    and directions); a group that is zero in ref must stay zero."""
    worst = 0.0
    for g in groups:
        dev, scale = np.max(np.abs(value[..., g] - ref[..., g])), np.max(np.abs(ref[..., g]))
        worst = max(worst, dev / scale if scale > 0 else (np.inf if dev > 0 else 0.0))
    return worst


def output_groups(columns):
    """Column indices of each output (the name before the first '.': one vector quantity)."""
    prefix = np.array([c.split('.')[0] for c in columns])
    return [np.flatnonzero(prefix == p) for p in dict.fromkeys(prefix)]


def reference_rows(name, times):
    """Rows of the reference recorded at `times`: the engine at the tag recorded the sensitivity
    run at every step, since 2bbb057 it honours the scene's `output_every`."""
    ref_times = REFERENCE[f'{name}/times']
    rows = np.abs(ref_times[:, None] - times[None, :]).argmin(axis=0)
    np.testing.assert_allclose(ref_times[rows], times, rtol=0, atol=1e-12)
    return rows


def deviations(name, arrays):
    """Relative deviation of every recorded field of scene `name` from the reference."""
    outputs = output_groups(REFERENCE[f'{name}/columns'])
    rows = reference_rows(name, arrays[f'{name}/times'])
    design = REFERENCE[f'{name}/design']
    worst = {}
    for k in arrays:
        field = k.split('/')[1]
        if field in ('columns', 'times', 'design', 'newton_iterations'):
            continue
        value, ref = np.atleast_1d(arrays[k]), np.atleast_1d(REFERENCE[k])
        if field in ('data', 'tangents'):
            ref = ref[rows]
        if field in ('tangents', 'mass_tangent') or field.startswith('dks'):      # d_j ∂y/∂d_j: one unit
            d = design[:, None] if ref.ndim > 1 else design
            value, ref = value * d, ref * d
        groups = outputs if field in ('data', 'tangents') else [np.arange(ref.shape[-1])]
        worst[k] = relative_deviation(value, ref, groups)
    return worst


@pytest.mark.parametrize('name', list(MAKER.HORIZON))
def test_shipped_scene_matches_the_python_engine(name):
    arrays = MAKER.record(name, load_scene, simulate_with_sensitivities)
    assert sorted(arrays) == sorted(k for k in REFERENCE.files if k.startswith(name + '/'))
    for field in ('columns', 'design'):
        np.testing.assert_array_equal(arrays[f'{name}/{field}'], REFERENCE[f'{name}/{field}'])
    bad = {k: v for k, v in deviations(name, arrays).items() if not v <= REL}
    assert not bad, f"{name}: relative deviation above {REL}: {bad}"


def test_guard_detects_a_relative_change_of_1e_9():
    """The comparison flags the reference itself perturbed by 1e-9 in one output."""
    name = 'slider_crank'
    arrays = {k: REFERENCE[k] for k in REFERENCE.files if k.startswith(name + '/')}
    assert max(deviations(name, arrays).values()) == 0.0
    data = arrays[f'{name}/data'].copy()
    first = output_groups(arrays[f'{name}/columns'])[0]
    data[-1, first[0]] += 1e-9 * np.max(np.abs(data[:, first]))
    arrays[f'{name}/data'] = data
    assert deviations(name, arrays)[f'{name}/data'] > REL
