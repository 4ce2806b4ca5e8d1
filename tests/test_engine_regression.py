"""Regression guard (issue 13): the shipped scenes give the results of the engine at tag
`engine-python-0a15627` (the pure numpy engine) to the relative bounds BOUNDS.

The reference `tests/engine_reference/engine_python_0a15627.npz` was written by
`tests/engine_reference/make_reference.py` running that tagged engine; this test runs the same
script's scenes on the current engine.  Every output (a node position, the reactions of a joint, the
stresses of a body: one group of columns) is compared relative to its largest magnitude over the
run, and so are its design tangents as relative sensitivities d_j ∂y/∂d_j over all directions
together (a tangent that is zero in exact arithmetic, such as the stress of a pendulum under its own
weight with respect to the section width, is round-off in both engines); KS values and tangents
likewise over the elements, the mass and its gradient.  This guards against changes of the computed
numbers; it proves nothing about their correctness (that is what the other tests do).

The bounds, per group of fields (issue 29), come from the spread of these numbers between machines,
measured by `benchmarks/suite.py regression-spread` (`benchmarks/results/regression_spread.txt`): every
scene under each compiled target and solver path (the host CPU; numba's generic x86-64 target;
OpenBLAS's Sandybridge and Nehalem kernels; numpy's loops without AVX2; 2 BLAS threads; the sparse
LU) and the numpy engine of the reference itself, run on the measuring machine, deviated from the
reference by at most 2.1e-12 (values), 4.3e-9 (tangents) and 1.3e-9 (KS gradients).  The tangents'
and KS gradients' spread is OpenBLAS's (numba's target and numpy's dispatch change no bit), and the
reference's own engine deviates from it by as much as this one: the round-off of the machine that
recorded it.  Each bound is 10x the largest deviation, rounded up to 1, 2 or 5 times a power of ten.
"""
import importlib.util
from pathlib import Path

import numpy as np
import pytest

from flexmbs.scene import load_scene
from flexmbs.sensitivity import simulate_with_sensitivities

HERE = Path(__file__).resolve().parent / 'engine_reference'
#: bound of the relative deviation from the reference per group of fields (see the module docstring)
BOUNDS = {'values': 5e-11, 'tangents': 5e-8, 'KS gradients': 2e-8}
#: the fields that are design tangents, compared as d_j ∂y/∂d_j
TANGENT_FIELDS = ('tangents', 'mass_tangent')


def _maker():
    spec = importlib.util.spec_from_file_location('make_reference', HERE / 'make_reference.py')
    mod = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(mod)
    return mod


MAKER = _maker()
REFERENCE = np.load(HERE / 'engine_python_0a15627.npz')


def field_group(field):
    """The group of a recorded field, which sets its bound: 'KS gradients' (dks.BODY), 'tangents' (of
    the outputs and the mass) or 'values' (outputs, mass, KS values)."""
    if field.startswith('dks.'):
        return 'KS gradients'
    return 'tangents' if field in TANGENT_FIELDS else 'values'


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


def reference_rows(name, times, reference):
    """Rows of `reference` recorded at `times`: the engine at the tag recorded the sensitivity
    run at every step, since 2bbb057 it honours the scene's `output_every`."""
    ref_times = reference[f'{name}/times']
    rows = np.abs(ref_times[:, None] - times[None, :]).argmin(axis=0)
    np.testing.assert_allclose(ref_times[rows], times, rtol=0, atol=1e-12)
    return rows


def compared(name, field, value):
    """A recorded field as it is compared, and its groups of last-axis columns: a tangent as
    d_j ∂y/∂d_j (one unit over all directions j); the outputs' fields per output, others as one group."""
    value = np.atleast_1d(value)
    if field_group(field) != 'values':
        design = REFERENCE[f'{name}/design']
        value = value * (design[:, None] if value.ndim > 1 else design)
    if field in ('data', 'tangents'):
        return value, output_groups(REFERENCE[f'{name}/columns'])
    return value, [np.arange(value.shape[-1])]


def deviations(name, arrays, reference=REFERENCE):
    """Relative deviation of every compared field of scene `name` from `reference` (by default the
    stored one), keyed 'NAME/field'."""
    rows = reference_rows(name, arrays[f'{name}/times'], reference)
    worst = {}
    for k in arrays:
        field = k.split('/')[1]
        if field in ('columns', 'times', 'design', 'newton_iterations'):
            continue
        ref = np.atleast_1d(reference[k])
        if field in ('data', 'tangents'):
            ref = ref[rows]
        value, groups = compared(name, field, arrays[k])
        worst[k] = relative_deviation(value, compared(name, field, ref)[0], groups)
    return worst


def exceeding(name, arrays):
    """The fields of scene `name` whose deviation from the stored reference is above their group's bound."""
    return {k: v for k, v in deviations(name, arrays).items() if not v <= BOUNDS[field_group(k.split('/')[1])]}


@pytest.mark.parametrize('name', list(MAKER.HORIZON))
def test_shipped_scene_matches_the_python_engine(name):
    arrays = MAKER.record(name, load_scene, simulate_with_sensitivities)
    assert sorted(arrays) == sorted(k for k in REFERENCE.files if k.startswith(name + '/'))
    for field in ('columns', 'design'):
        np.testing.assert_array_equal(arrays[f'{name}/{field}'], REFERENCE[f'{name}/{field}'])
    bad = exceeding(name, arrays)
    assert not bad, f"{name}: relative deviation above the bound of its group {BOUNDS}: {bad}"


def perturbed_reference(name, field, change):
    """The stored arrays of scene `name` with the largest compared entry of the first group of `field`
    multiplied by 1 + change: a relative deviation of exactly `change`."""
    arrays = {k: REFERENCE[k] for k in REFERENCE.files if k.startswith(name + '/')}
    value = np.atleast_1d(arrays[f'{name}/{field}']).copy()
    scaled, groups = compared(name, field, value)
    first = groups[0]
    at = np.unravel_index(np.argmax(np.abs(scaled[..., first])), scaled[..., first].shape)
    value[at[:-1] + (first[at[-1]],)] *= 1.0 + change
    arrays[f'{name}/{field}'] = value
    return arrays


@pytest.mark.parametrize('field', ['data', 'ks.rod', 'tangents', 'mass_tangent', 'dks.rod'])
def test_guard_flags_a_change_just_above_the_bound_and_passes_one_just_below(field):
    """The reference itself passes with zero deviation; one entry changed by 1.1 times its group's bound
    is flagged (that field alone), one changed by 0.9 times the bound passes."""
    name, bound = 'slider_crank', BOUNDS[field_group(field)]
    assert not exceeding(name, perturbed_reference(name, field, 0.0))
    assert max(deviations(name, perturbed_reference(name, field, 0.0)).values()) == 0.0
    for factor, flagged in ((1.1, [f'{name}/{field}']), (0.9, [])):
        arrays = perturbed_reference(name, field, factor * bound)
        assert deviations(name, arrays)[f'{name}/{field}'] == pytest.approx(factor * bound, rel=1e-6)
        assert list(exceeding(name, arrays)) == flagged
