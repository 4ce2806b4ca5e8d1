"""Scene files: validation messages name the key path, building and a short run round trip."""
import re
from pathlib import Path

import numpy as np
import pytest

from driver.scenes import load_scene as load_checked_scene
from flexmbs.scene import load_scene
from flexmbs.scene_schema import SceneError
from flexmbs.simulation import simulate

MODELS = Path(__file__).resolve().parent.parent / 'models'


def base():
    """A small valid scene: a pinned 2-element beam with a rigid weight, an actuator and all output kinds."""
    return {
        'scene': {'name': 'mini', 'gravity': [0.0, 0.0, -9.81]},
        'solver': {'step_size': 1e-3, 'end_time': 0.01},
        'materials': {'steel': {'E': 210e9, 'G': 81e9, 'rho': 7850.0}},
        'sections': {'bar': {'kind': 'rectangle', 'b': 0.02}},
        'design': [{'name': 'h', 'section': 'bar', 'dimension': 'h', 'lower': 0.005, 'upper': 0.05,
                    'start': 0.01}],
        'bodies': {
            'beam': {'type': 'flexible', 'nodes': [[0, 0, 0], [1, 0, 0]],
                     'members': [{'from': 0, 'to': 1, 'elements': 2, 'section': 'bar', 'material': 'steel',
                                  'orientation': [0, 1, 0]}]},
            'weight': {'type': 'rigid', 'mass': 0.5, 'inertia': [1e-3, 1e-3, 1e-3], 'position': [1, 0, 0]},
        },
        'joints': [{'name': 'pin', 'type': 'revolute', 'body1': 'ground', 'body2': 'beam', 'point': [0, 0, 0],
                    'axis': [0, 1, 0]},
                   {'name': 'tip', 'type': 'fixed', 'body1': 'beam', 'body2': 'weight', 'point': [1, 0, 0]}],
        'forces': [{'name': 'spring', 'type': 'actuator', 'body1': 'ground', 'point1': [1, 0, 1], 'body2': 'beam',
                    'point2': [1, 0, 0], 'stiffness': 100.0, 'input': True},
                   {'name': 'push', 'type': 'point', 'body': 'weight', 'point': [1, 0, 0],
                    'force': [0, 0, {'type': 'sine', 'amplitude': 1.0, 'frequency': 5.0}]}],
        'outputs': [{'type': 'node_position', 'name': 'tip', 'body': 'beam', 'node': 1},
                    {'type': 'node_displacement', 'body': 'beam', 'node': 2},
                    {'type': 'element_stress', 'body': 'beam'},
                    {'type': 'joint_reaction', 'joint': 'pin'},
                    {'type': 'actuator', 'actuator': 'spring'},
                    {'type': 'body_position', 'body': 'weight'}],
    }


def rejected(edit, path, match=''):
    """The scene `base()` after `edit(d)` is rejected with a message starting with `path`."""
    d = base()
    edit(d)
    with pytest.raises(SceneError) as info:
        load_scene(d).build()
    msg = str(info.value)
    assert msg.startswith(path + ':'), msg
    assert re.search(match, msg), msg
    return msg


def member(d):
    return d['bodies']['beam']['members'][0]


# ------------------------------------------------------------------------------------ validation
@pytest.mark.parametrize('edit, path, match', [
    (lambda d: d.update(extra=1), 'extra', 'unknown key'),
    (lambda d: d['solver'].update(stepsize=1e-3), 'solver.stepsize', 'unknown key'),
    (lambda d: member(d).update(sectoin='bar'), 'bodies.beam.members[0].sectoin', 'unknown key'),
    (lambda d: d['joints'][0].update(angle={'type': 'spin_up', 'omega': 4, 'T': 1, 'x': 1}), 'joints[0].angle',
     'unknown key'),
    (lambda d: d['outputs'][0].update(colour='red'), 'outputs[0].colour', 'unknown key'),
])
def test_unknown_keys(edit, path, match):
    rejected(edit, path, match)


@pytest.mark.parametrize('edit, path', [
    (lambda d: d['solver'].pop('step_size'), 'solver.step_size'),
    (lambda d: d.pop('solver'), 'solver'),
    (lambda d: d['materials']['steel'].pop('rho'), 'materials.steel.rho'),
    (lambda d: member(d).pop('section'), 'bodies.beam.members[0].section'),
    (lambda d: d['bodies']['weight'].pop('inertia'), 'bodies.weight.inertia'),
    (lambda d: d['joints'][0].pop('axis'), 'joints[0].axis'),
    (lambda d: d['sections']['bar'].pop('b'), 'sections.bar.b'),
])
def test_missing_fields(edit, path):
    rejected(edit, path, 'missing')


@pytest.mark.parametrize('edit, path, value', [
    (lambda d: d['solver'].update(end_time='2'), 'solver.end_time', "'2'"),
    (lambda d: d['bodies']['beam']['nodes'].__setitem__(1, [1, 0]), 'bodies.beam.nodes[1]', r'\[1, 0\]'),
    (lambda d: member(d).update(elements=2.5), 'bodies.beam.members[0].elements', '2.5'),
    (lambda d: d['forces'][0].update(input='yes'), 'forces[0].input', "'yes'"),
    (lambda d: d['joints'][0].update(type='hinge'), 'joints[0].type', "'hinge'"),
    (lambda d: d['bodies']['beam'].update(type='elastic'), 'bodies.beam.type', "'elastic'"),
    (lambda d: d['materials'].update(steel=3), 'materials.steel', '3'),
])
def test_wrong_types(edit, path, value):
    rejected(edit, path, value)


@pytest.mark.parametrize('edit, path, value', [
    (lambda d: d['materials']['steel'].update(E=-1.0), 'materials.steel.E', '-1.0'),
    (lambda d: d['materials']['steel'].update(G=0.0), 'materials.steel.G', '0.0'),
    (lambda d: d['materials']['steel'].update(rho=0), 'materials.steel.rho', '0'),
    (lambda d: d['sections']['bar'].update(b=-0.02), 'sections.bar.b', '-0.02'),
    (lambda d: d['bodies']['weight'].update(mass=0.0), 'bodies.weight.mass', '0.0'),
    (lambda d: d['bodies']['weight'].update(inertia=[1.0, -1.0, 1.0]), 'bodies.weight.inertia', 'positive definite'),
    (lambda d: d['bodies']['weight'].update(inertia=[1.0, 1.0, 3.0]), 'bodies.weight.inertia', 'triangle'),
    (lambda d: d['bodies']['weight'].update(inertia=[[1, 0.5, 0], [0, 1, 0], [0, 0, 1]]), 'bodies.weight.inertia',
     'symmetric'),
    (lambda d: d['solver'].update(step_size=0.0), 'solver.step_size', '0.0'),
    (lambda d: d['solver'].update(rho_inf=1.5), 'solver.rho_inf', '1.5'),
    (lambda d: d['forces'][0].update(stiffness=-5.0), 'forces[0].stiffness', '-5.0'),
])
def test_non_physical_values(edit, path, value):
    rejected(edit, path, value)


def test_wall_thicker_than_tube_is_rejected():
    def edit(d):
        d['sections']['bar'] = {'kind': 'tube', 'd': 0.02, 't': 0.012}
        d['design'] = []
    rejected(edit, 'sections.bar', 'wall thickness')


def test_zero_length_elements():
    rejected(lambda d: member(d).update(to=0), 'bodies.beam.members[0]', 'zero-length')
    msg = rejected(lambda d: d['bodies']['beam']['nodes'].__setitem__(1, [0, 0, 0]), 'bodies.beam.members[0]',
                   'zero-length')
    assert '[0, 1]' in msg


def test_undefined_nodes():
    rejected(lambda d: member(d).update(to=5), 'bodies.beam.members[0].to', 'node 5 is not defined')
    rejected(lambda d: d['bodies']['beam'].update(reference_node=2), 'bodies.beam.reference_node', 'not defined')
    rejected(lambda d: d['outputs'][0].update(node=3), 'outputs[0].node', 'node 3 is not defined')
    rejected(lambda d: d['bodies']['beam']['nodes'].append([2, 0, 0]), 'bodies.beam.nodes[2]', 'not connected')


def test_references_to_missing_items():
    rejected(lambda d: d['joints'][0].update(body2='bem'), 'joints[0].body2', "unknown body.*'bem'")
    rejected(lambda d: d['forces'][1].update(body='ground'), 'forces[1].body', 'unknown body')
    rejected(lambda d: member(d).update(section='arm'), 'bodies.beam.members[0].section', "unknown section.*'arm'")
    rejected(lambda d: member(d).update(material='alu'), 'bodies.beam.members[0].material', 'unknown material')
    rejected(lambda d: d['outputs'][3].update(joint='hinge'), 'outputs[3].joint', 'unknown joint')
    rejected(lambda d: d['outputs'][4].update(actuator='push'), 'outputs[4].actuator', 'unknown actuator')
    rejected(lambda d: d['outputs'][2].update(body='weight'), 'outputs[2].body', 'unknown flexible body')
    rejected(lambda d: d['joints'][1].update(body2='beam'), 'joints[1].body2', 'must differ from body1')


def test_duplicate_names():
    rejected(lambda d: d['joints'][1].update(name='pin'), 'joints[1].name', "duplicate joint name, got 'pin'")
    rejected(lambda d: d['forces'][1].update(name='spring'), 'forces[1].name', 'duplicate force name')
    rejected(lambda d: d['outputs'][1].update(name='tip'), 'outputs[1].name', 'duplicate output name')
    rejected(lambda d: d['design'].append(dict(d['design'][0], dimension='b')), 'design[1].name',
             'duplicate design variable')
    rejected(lambda d: d['bodies'].update(ground={'type': 'rigid'}), 'bodies.ground', 'reserved')


def test_geometry_errors():
    rejected(lambda d: member(d).update(orientation=[2, 0, 0]), 'bodies.beam.members[0].orientation', 'parallel')
    rejected(lambda d: d['joints'][1].update(point=[0.9, 0, 0]), 'joints[1]', 'not a node of flexible body')
    rejected(lambda d: d['bodies']['weight'].update(orientation=[1, 1, 0, 0]), 'bodies.weight.orientation',
             'unit norm')


def test_time_function_and_material_errors():
    rejected(lambda d: d['joints'][0].update(angle={'type': 'spin_up', 'omega': 4}), 'joints[0].angle', 'missing')
    rejected(lambda d: d['forces'][1].update(force=[0, 0]), 'forces[1].force', 'list of 3')
    rejected(lambda d: d['materials']['steel'].update(nu=0.3), 'materials.steel', 'exactly one of G')
    rejected(lambda d: d['forces'].append({'name': 'twist', 'type': 'torque', 'body': 'weight', 'torque': [0, 0, 1],
                                           'point': [1, 0, 0]}), 'forces[2].point', 'only on a flexible body')


def test_design_variable_errors():
    rejected(lambda d: d['design'][0].update(start=0.1), 'design[0].start', r'\[0.005, 0.05\]')
    rejected(lambda d: d['design'][0].update(dimension='d'), 'design[0].dimension', "'d'")
    rejected(lambda d: d['design'][0].update(upper=0.001, start=0.001), 'design[0]', 'must be < upper')
    rejected(lambda d: d['sections']['bar'].update(h=0.01), 'sections.bar.h', "design variable 'h'")


def test_design_bounds_are_checked_at_build():
    scene = load_scene(base())
    with pytest.raises(SceneError, match=r'design\.h: 0\.1 m is outside its bounds \[0\.005, 0\.05\]'):
        scene.build([0.1])
    with pytest.raises(SceneError, match=r'design: expected 1 finite values'):
        scene.build([0.01, 0.02])


def test_invalid_toml_file(tmp_path):
    bad = tmp_path / 'bad.toml'
    bad.write_text('[solver]\nstep_size = \n')
    with pytest.raises(SceneError, match='bad.toml: invalid TOML'):
        load_scene(bad)


# ------------------------------------------------------------------------------------ building and running
def test_round_trip_outputs_shapes_and_units():
    d = base()
    built = load_scene(d).build()
    assert [f.name for f in built.inputs] == ['spring']
    result = simulate(built, end_time=0.005)
    units = dict(result.columns)
    ne = 2
    assert result.data.shape == (6, 3 + 3 + ne + 5 + 3 + 7)   # revolute: 5 equations
    assert result.times[-1] == pytest.approx(0.005)
    assert units['tip.x'] == 'm' and units['beam.node2.uz'] == 'm'
    assert [units[f'beam.e{e}'] for e in range(ne)] == ['Pa'] * ne
    assert units['pin.lambda0'] == 'N' and units['pin.lambda3'] == 'N m'
    assert (units['spring.length'], units['spring.velocity'], units['spring.force']) == ('m', 'm/s', 'N')
    assert units['weight.Rx'] == 'm' and units['weight.p0'] == '-'
    np.testing.assert_allclose(result.data[0, :3], [1.0, 0.0, 0.0], atol=1e-12)
    assert result.column('spring.length')[0] == pytest.approx(1.0)
    assert result.column('tip.z')[-1] < 0.0                     # falling
    assert np.all(np.isfinite(result.data)) and result.stats['steps'] == 5


def test_mesh_node_numbering_and_design_purity():
    scene = load_scene(base())
    mesh = scene.mesh('beam')
    np.testing.assert_allclose(mesh.nodes, [[0, 0, 0], [1, 0, 0], [0.5, 0, 0]])
    assert scene.structural_mass([0.02]) == pytest.approx(7850.0 * 0.02 * 0.02 * 1.0)
    a, b = scene.body_invariants('beam', [0.01]), scene.body_invariants('beam', [0.01])
    assert (a.K != b.K).nnz == 0 and a.m == b.m
    assert scene.body_invariants('beam', [0.02]).m == pytest.approx(2 * a.m)
    with pytest.raises(SceneError, match='not a flexible body'):
        scene.body_invariants('weight', [0.01])


def test_spin_up_beam_has_the_benchmark_properties():
    built = load_scene(MODELS / 'spin_up_beam.toml').build()
    mesh = built.meshes['beam']
    sec, mat = mesh.sections[0], mesh.materials[0]
    assert mat.E * sec.A == pytest.approx(2.8e7, rel=1e-12)
    assert mat.E * sec.Iy == pytest.approx(1.4e4, rel=1e-12) and sec.Iz == sec.Iy
    assert mat.rho * sec.A == pytest.approx(1.2, rel=1e-12)
    assert mesh.lengths.sum() == pytest.approx(10.0)


@pytest.mark.parametrize('path', sorted(MODELS.glob('*.toml')), ids=lambda p: p.stem)
def test_shipped_scenes_run(path):
    scene = load_scene(path)
    assert scene.name == path.stem and len(scene.design) >= 1 and scene.outputs
    built = scene.build()
    result = simulate(built, end_time=5 * built.solver['step_size'], every=1)
    assert result.data.shape == (6, sum(len(o.columns) for o in built.outputs))
    assert np.all(np.isfinite(result.data))



def test_messages_show_plain_numbers_not_numpy_reprs():
    scene = load_scene(MODELS / 'lever_cylinder.toml')
    with pytest.raises(SceneError) as err:
        scene.check_design(np.array([0.05, np.nan, 0.04]))
    assert str(err.value).endswith('got [0.05, nan, 0.04]')


def weir_data(**cosimulation):
    """The coarse weir's scene data with entries of its [cosimulation] table replaced."""
    import tomllib
    with open(MODELS / 'tyrolean_weir_coarse.toml', 'rb') as fh:
        d = tomllib.load(fh)
    d['cosimulation'].update(cosimulation)
    return d


@pytest.mark.parametrize('change, message', [
    ({'hydraulics': {'bore': [0.05]}},
     'cosimulation.hydraulics.bore: must be a number, a boolean or a string (a hydraulic FMU parameter), got [0.05]'),
    ({'valve_command': {'type': 'sine', 'amplitude': 1.2, 'frequency': 1.0}},
     'cosimulation.valve_command: the valve command must stay in [-1, 1], got 1.0'),
    ({'step': 10.0}, 'cosimulation.step: must not exceed solver.end_time = 2.4 s, got 10.0'),
    ({'step': -1e-3}, 'cosimulation.step: must be positive, got -0.001'),
    ({'stabilize': True}, 'cosimulation.stabilize: unknown key'),
])
def test_cosimulation_table_is_checked_at_load(change, message):
    assert load_scene(weir_data()).cosimulation['hydraulics'] == {'initial_force_balance': True}
    with pytest.raises(SceneError) as err:
        load_scene(weir_data(**change))
    assert str(err.value).startswith(message), str(err.value)


@pytest.mark.parametrize('hydraulics, message', [
    ({'initial_presure_a': 7e5}, 'cosimulation.hydraulics.initial_presure_a: unknown hydraulic parameter'),
    ({'initial_pressure_a': -7e5}, 'cosimulation.hydraulics.initial_pressure_a: must be > 0, got -700000.0'),
    ({'initial_pressure_a': '7 bar'}, "cosimulation.hydraulics.initial_pressure_a: must be a finite number, got '7 bar'"),
    ({'fluid': 'Wasser'}, "cosimulation.hydraulics.fluid: unknown CoolProp fluid 'Wasser'"),
    ({'substeps': 0}, 'cosimulation.hydraulics.substeps: must be an integer >= 1, got 0'),
    ({'initial_force_balance': 'yes'}, "cosimulation.hydraulics.initial_force_balance: must be true or false, got 'yes'"),
])
def test_the_driver_load_checks_the_hydraulic_start_values_as_the_hydraulic_fmu(hydraulics, message):
    """driver.scenes.load_scene (what every driver command calls) refuses what hydraulics.circuit refuses,
    naming the key; the engine's load keeps the values as written (next test)."""
    assert load_checked_scene(weir_data()).cosimulation['hydraulics'] == {'initial_force_balance': True}
    with pytest.raises(SceneError) as err:
        load_checked_scene(weir_data(hydraulics=hydraulics))
    assert str(err.value).startswith(message), str(err.value)


def test_the_engines_load_keeps_hydraulic_values_unchecked_and_never_loads_the_hydraulics():
    """flexmbs.scene.load_scene (what the mechanism FMU calls: it never uses the hydraulics table) keeps the
    table's values as written, misspelt names included, and imports neither the hydraulics package nor CoolProp,
    whose fluid library costs seconds per process; the driver's load refuses the misspelt name (test above)."""
    import os
    import subprocess
    import sys
    code = ("import sys, tomllib; from flexmbs.scene import load_scene\n"
            f"d = tomllib.load(open({str(MODELS / 'tyrolean_weir_coarse.toml')!r}, 'rb'))\n"
            "d['cosimulation']['hydraulics']['initial_presure_a'] = 1.0\n"
            "print(load_scene(d).cosimulation['hydraulics'], 'hydraulics' in sys.modules, 'CoolProp' in sys.modules)")
    out = subprocess.run([sys.executable, '-c', code], capture_output=True, text=True, check=True,
                         cwd=MODELS.parent, env=dict(os.environ, PYTHONPATH=f'{MODELS.parent}:{MODELS.parent / "fmu_src"}'))
    assert out.stdout.split() == ["{'initial_force_balance':", "True,", "'initial_presure_a':", "1.0}", 'False', 'False']
