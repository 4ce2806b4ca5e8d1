"""The VTK time series and the animation of driver/paraview.py, read back with independent readers (meshio for
the .vtu files, the XML of the .pvd collection, Pillow for the GIF) and checked against the engine's own
outputs: stand-alone, the flexible pendulum's recorded tip position and element stresses of
`python -m driver simulate --vtk` (its NPZ); coupled, the lever_cylinder mechanism FMU's `tip.*` and `stress_lever[e]`
outputs in the master's run through both FMUs (the motion is re-run in process: equal to round-off)."""
from pathlib import Path
from xml.etree.ElementTree import parse

import meshio
import numpy as np
import pytest
from PIL import Image

from driver.cli import main
from driver.fmu_slave import close_all, open_pair
from driver.fmus import build_pair
from driver.master import communication_step, cosimulate, valve_command
from driver.paraview import (ANIMATION_FRAMES, DEFAULT_STRESS_LIMIT, BodyMotion, Motion, animation_frames, record_motion,
                             write_animation, write_motion)
from flexmbs.scene import load_scene

ROOT = Path(__file__).resolve().parents[1]          # the checkout
LIMIT = DEFAULT_STRESS_LIMIT


def read_series(pvd):
    """{body: [(t, meshio.Mesh)]} of a .pvd collection, in file order."""
    series = {}
    for item in parse(pvd).getroot().iter('DataSet'):
        series.setdefault(item.get('name'), []).append((float(item.get('timestep')), meshio.read(pvd.parent / item.get('file'))))
    return series


def test_simulate_vtk_holds_the_engines_node_positions_and_element_stresses(tmp_path):
    """`python -m driver simulate flexible_pendulum --vtk --every 2`: the series has the frames of the run's NPZ,
    the tip node where its `tip` output is, the element stresses of its `stress` output."""
    assert main(['simulate', 'flexible_pendulum', '--end-time', '0.05', '--every', '2', '--vtk', '--no-plot',
                 '--out', str(tmp_path)]) == 0
    npz = np.load(tmp_path / 'flexible_pendulum.npz')
    columns = list(npz['columns'])
    tip = npz['data'][:, [columns.index(f'tip.{c}') for c in 'xyz']]
    elements = load_scene(ROOT / 'models' / 'flexible_pendulum.toml').mesh('beam').elements
    stress = npz['data'][:, [columns.index(f'stress.e{e}') for e in range(len(elements))]]
    assert not (tmp_path / 'flexible_pendulum_motion.gif').exists()              # --no-plot
    frames = read_series(tmp_path / 'flexible_pendulum_motion.pvd')['beam']
    assert len(frames) == len(npz['times']) == 26
    np.testing.assert_allclose([t for t, _ in frames], npz['times'], rtol=0, atol=1e-12)
    first = frames[0][1].points
    for n, (t, mesh) in enumerate(frames):
        assert mesh.cells[0].type == 'line'
        np.testing.assert_array_equal(mesh.cells[0].data, elements)
        np.testing.assert_allclose(mesh.points[1], tip[n], rtol=0, atol=1e-12)
        np.testing.assert_allclose(mesh.cell_data['sigma_eq'][0], stress[n], rtol=1e-12, atol=1e-6)
        np.testing.assert_allclose(mesh.cell_data['sigma_eq_over_limit'][0], stress[n] / LIMIT, rtol=1e-12, atol=1e-14)
        np.testing.assert_allclose(mesh.point_data['displacement'], mesh.points - first, rtol=0, atol=1e-15)
    assert np.abs(frames[-1][1].point_data['displacement']).max() > 1e-3      # the pendulum moves
    assert stress.max() > 1e5                                                  # and is stressed


def test_vtk_and_animation_of_a_coupled_run_are_the_fmus_motion(tmp_path):
    scene_file = ROOT / 'models' / 'lever_cylinder.toml'
    scene, end = load_scene(scene_file), 0.04
    names = [f'tip.{c}' for c in 'xyz'] + [f'stress_lever[{e}]' for e in range(len(scene.mesh('lever').elements))]
    mechanism, hydraulics = open_pair(*build_pair(scene_file), 0, hydraulic_start=scene.cosimulation['hydraulics'])
    fmu = []                                                      # after each communication step
    try:
        cosimulate(mechanism, hydraulics, communication_step(scene), end, 0, valve_command(scene),
                   stabilise=scene.cosimulation['stabilise'], corrections=scene.cosimulation['corrections'],
                   after_step=lambda n: fmu.append(mechanism.read(names)))
    finally:
        close_all((mechanism, hydraulics))
    fmu = np.array(fmu)
    motion = record_motion(scene, end_time=end)
    pvd, gif = write_motion(tmp_path, motion, LIMIT)
    frames = read_series(pvd)['lever']
    assert len(frames) == len(fmu) + 1 == 11                     # and the initial state
    for n, (t, mesh) in enumerate(frames[1:], 1):
        np.testing.assert_allclose(t, n * communication_step(scene), rtol=1e-12)
        np.testing.assert_allclose(mesh.points[2], fmu[n - 1, :3], rtol=0, atol=1e-10)
        np.testing.assert_allclose(mesh.cell_data['sigma_eq'][0], fmu[n - 1, 3:], rtol=1e-8, atol=1e-3)
    assert np.ptp(fmu[:, 3:]) > 1e5
    with Image.open(gif) as image:
        assert image.n_frames == min(len(frames), ANIMATION_FRAMES) and image.size == (512, 384)


def test_animation_is_refused_unless_it_is_a_gif(tmp_path):
    motion = record_motion(load_scene(ROOT / 'models' / 'flexible_pendulum.toml'), end_time=2e-3)
    with pytest.raises(ValueError, match=r'name it \*\.gif'):
        write_animation(tmp_path / 'cycle.mp4', motion, LIMIT)


def test_animation_frames_are_evenly_spaced_with_the_most_loaded_one():
    times = np.arange(161) * 0.015
    stress = np.zeros((161, 2))
    stress[57, 1] = 1.0
    motion = Motion('m', times, {'b': BodyMotion(np.array([[0, 1], [1, 2]]), np.zeros((161, 3, 3)), stress)})
    frames = animation_frames(motion)
    assert len(frames) == ANIMATION_FRAMES and {0, 57, 160} <= set(frames)
    assert np.ptp(np.diff([f for f in frames if f != 57])) <= 1
