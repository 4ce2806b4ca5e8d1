"""The user's scene file is what runs: the mechanism FMU is built for the contents of the file given,
not for a shipped scene of the same name, and a scene whose name is not shipped runs too.

The scenes are short copies (0.1 s) of the coarse weir written to a temporary folder:
`copy` with the shipped [scene] name, `light` the same with half the steel density (same name),
`renamed` with a name that is not shipped.  Mass is linear in the density, so the FMU of `light`
must report half the mass of `copy`, and `copy` the structural mass of its scene in process.
"""
from pathlib import Path

import numpy as np
import pytest

from driver.build_fmus import DEFAULT_NDIR
from driver.fmus import build_mechanism, scene_build_folder
from driver.evaluators import CoupledEvaluator
from flexmbs.scene import load_scene

ROOT = Path(__file__).resolve().parents[1]          # the checkout

SHIPPED = ROOT / 'models' / 'tyrolean_weir_coarse.toml'


def write(folder, name, **changes):
    text = SHIPPED.read_text().replace('end_time = 2.4', 'end_time = 0.1')
    for old, new in changes.items():
        assert old in text
        text = text.replace(old, new)
    path = folder / f'{name}.toml'
    path.write_text(text)
    return path


@pytest.fixture(scope='module')
def scenes(tmp_path_factory):
    folder = tmp_path_factory.mktemp('user_scenes')
    return dict(copy=write(folder, 'copy'),
                light=write(folder, 'light', **{'rho = 7850.0': 'rho = 3925.0'}),
                renamed=write(folder, 'renamed', **{'name = "tyrolean_weir_coarse"': 'name = "my_weir"'}))


def evaluate(path):
    scene = load_scene(path)
    return scene, CoupledEvaluator(scene, 100e6, 100.0)(scene.start, directions=False)


def test_the_file_given_runs_not_the_shipped_one(scenes):
    scene, copy = evaluate(scenes['copy'])
    _, light = evaluate(scenes['light'])
    assert copy.mass == pytest.approx(scene.structural_mass(scene.start), rel=1e-12)
    assert light.mass == pytest.approx(0.5 * copy.mass, rel=1e-12)
    assert scene_build_folder(scenes['copy']) != scene_build_folder(scenes['light'])


def test_a_scene_with_a_name_that_is_not_shipped_runs(scenes):
    _, copy = evaluate(scenes['copy'])
    scene, renamed = evaluate(scenes['renamed'])
    assert scene.name == 'my_weir'
    np.testing.assert_array_equal(renamed.ks, copy.ks)


def test_an_unchanged_file_reuses_its_build_and_an_edited_one_is_rebuilt(scenes, tmp_path):
    path = write(tmp_path, 'edited')
    first = build_mechanism(path, tmp_path / 'build')
    stamp = first.stat().st_mtime_ns
    assert build_mechanism(path, tmp_path / 'build') == first and first.stat().st_mtime_ns == stamp
    path.write_text(path.read_text().replace('rho = 7850.0', 'rho = 7800.0'))
    second = build_mechanism(path, tmp_path / 'build')
    assert second != first and second.exists()


def test_cosim_runs_a_scene_file_given_by_path(tmp_path):
    import subprocess
    import sys
    scene = tmp_path / 'my_lever.toml'
    scene.write_text((ROOT / 'models' / 'lever_cylinder.toml').read_text().replace(
        'name = "lever_cylinder"', 'name = "my_lever"'))
    out = subprocess.run([sys.executable, '-m', 'driver', 'cosim', '--scene', str(scene), '--end-time', '0.02',
                          '--no-plot', '--out', str(tmp_path / 'out')], cwd=ROOT, capture_output=True, text=True)
    assert out.returncode == 0, out.stderr
    assert (tmp_path / 'out' / 'my_lever_cosim.csv').is_file()


@pytest.mark.parametrize('command', ['cosim', 'simulate'])
def test_a_scene_with_a_bad_hydraulic_parameter_is_refused_at_load_naming_the_key(tmp_path, command):
    """The engine carries `[cosimulation] hydraulics` as data; the driver's load checks it as the hydraulic FMU
    does (driver/scenes.py) before any build or step."""
    import subprocess
    import sys
    scene = write(tmp_path, 'bad_bore', **{'hydraulics = { initial_force_balance = true }':
                                           'hydraulics = { initial_force_balance = true, bore = -0.05 }'})
    args = ['--scene', str(scene)] if command == 'cosim' else [str(scene)]
    out = subprocess.run([sys.executable, '-m', 'driver', command, *args, '--no-plot', '--out', str(tmp_path / 'out')],
                         cwd=ROOT, capture_output=True, text=True)
    assert out.returncode == 2, out.stderr
    assert 'cosimulation.hydraulics.bore: must be > 0, got -0.05' in out.stderr, out.stderr
    assert not (tmp_path / 'out').exists()


def test_another_number_of_directions_builds_beside_the_default_build(scenes, tmp_path):
    """The mechanism FMU declares its directions (mass_tangent[i], ...): a run with another number builds its own
    FMU in an ndir<n> folder and leaves the default one, which other runs may be loading, untouched."""
    from fmpy import read_model_description
    path = write(tmp_path, 'directions')
    default = build_mechanism(path, tmp_path / 'build')
    stamp = default.stat().st_mtime_ns
    three = build_mechanism(path, tmp_path / 'build', ndir=3)
    assert three.parent == default.parent / 'ndir3' and default.stat().st_mtime_ns == stamp
    for fmu, ndir in ((default, DEFAULT_NDIR), (three, 3)):
        names = {v.name for v in read_model_description(str(fmu)).modelVariables}
        assert {n for n in names if n.startswith('mass_tangent[')} == {f'mass_tangent[{i}]' for i in range(ndir)}
