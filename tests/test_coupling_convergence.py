"""The default coupled weir run is a converged approximation of the coupled models: the scene's
coupling (stabilised Gauss–Seidel with `[cosimulation] corrections` passes per step, what
`python -m driver optimize` runs) against the reference coupling of the same models at the same
step (driver.master.monolithic: every step corrected until the mechanism's force at the step end
meets the hydraulic force to 1e-2 N).  And the `corrections` key is checked at load."""
import numpy as np
import pytest

from driver.build_fmus import shipped
from driver.library_slaves import library_pair
from driver.master import communication_step, cosimulate, valve_command
from driver.monolithic import monolithic
from flexmbs.scene import SceneError, load_scene

WEIR = shipped("models") / "tyrolean_weir_coarse.toml"


def coupled_run(scene, reference):
    """Per-element KS (all bodies) and the stroke history of the scene's coupled cycle."""
    mechanism, hydraulics = library_pair(scene)
    H, T, u = communication_step(scene), scene.solver['end_time'], valve_command(scene)
    c = scene.cosimulation
    if reference:
        r = monolithic(mechanism, hydraulics, H, T, u)
    else:
        r = cosimulate(mechanism, hydraulics, H, T, 0, u, stabilise=c['stabilise'], corrections=c['corrections'])
    return np.concatenate([v for v, _ in mechanism.m.ks_values().values()]), r.stroke, r


def test_default_weir_coupling_is_converged_to_the_reference_coupling():
    """Issue 10's criterion: every element's KS within 0.5 %, the stroke within 1e-3 m."""
    scene = load_scene(WEIR)
    ks, stroke, run = coupled_run(scene, reference=False)
    ks_ref, stroke_ref, ref = coupled_run(scene, reference=True)
    assert np.all(run.passes[1:] == 1 + scene.cosimulation['corrections'])
    assert np.abs(ref.mismatch).max() <= 1e-2
    ks_error = np.abs(ks / ks_ref - 1.0)
    print(f'KS error {ks_error.max():.2e} (element {ks_error.argmax()}), stroke error '
          f'{np.abs(stroke - stroke_ref).max():.2e} m, reference passes {ref.passes.mean():.2f}')
    assert ks_ref.max() > 1.0                          # the initial design violates the limit: the KS matter
    assert ks_error.max() <= 5e-3
    assert np.abs(stroke - stroke_ref).max() <= 1e-3


@pytest.mark.parametrize('table, message', [
    ('corrections = -1', 'must be an integer >= 0'),
    ('corrections = 21', 'must be at most 20'),
    ('corrections = 1.5', 'must be an integer >= 0'),
    ('stabilise = false\ncorrections = 2', 'needs stabilise = true'),
])
def test_corrections_key_is_checked_at_load(tmp_path, table, message):
    text = WEIR.read_text().replace('[cosimulation]\n', f'[cosimulation]\n{table}\n', 1)
    path = tmp_path / 'weir.toml'
    path.write_text(text)
    with pytest.raises(SceneError, match='cosimulation.corrections') as err:
        load_scene(path)
    assert message in str(err.value)
