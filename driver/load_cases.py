"""Load cases (`[[load_cases]]` of a scene, docs/scene_format.md) as scene files of their own.

A load case is its scene with the point and torque forces named in `force_scale` scaled,
another valve command and other hydraulic start values (`flexmbs.scene_schema.LoadCase`, checked
when the scene is loaded).  `case_scene(scene, case)` writes exactly that scene: the base
file's TOML with the case applied and `[[load_cases]]` left out, into
``build/scenes/<base build folder>/load_cases/<case>-<sha>.toml`` (content-addressed, so a
file never changes under a running worker), and loads it.  The mechanism FMU built for the
base scene runs it through its `scene` parameter (the same interface: designs, bodies,
elements, outputs), so every case of a scene shares one FMU pair and one build.

Scaling a force component f(t) by s: a number times s; a time function with its linear
coefficients times s (`LINEAR_KEYS`: every kind of flexmbs.functions is linear in these).
"""
import copy
import hashlib
import re
import tomllib

import tomli_w

from driver.fmus import scene_build_folder

#: keys of each time-function kind in which f(t) is linear (f scales with them)
LINEAR_KEYS = {'constant': ('value',), 'polynomial': ('c0', 'c1', 'c2', 'c3'), 'sine': ('amplitude', 'offset'),
               'smooth_step': ('start_value', 'end_value'), 'spin_up': ('omega',), 'piecewise': ('values',)}
#: the vector key of each scalable force kind
FORCE_VECTOR = {'point': 'force', 'torque': 'torque'}


def scaled(component, factor):
    """A force component (number or time-function table) times `factor`."""
    if isinstance(component, dict):
        out = dict(component)
        for key in LINEAR_KEYS[component['type']]:
            if key in out:
                out[key] = [factor * v for v in out[key]] if isinstance(out[key], list) else factor * out[key]
        return out
    return factor * component


def scene_data(scene):
    """The parsed TOML of the file the scene was loaded from."""
    with open(scene.source, 'rb') as fh:
        return tomllib.load(fh)


def case_data(data, case, scene_name):
    """The scene's TOML data with `case` applied, named '<scene name> [<case name>]', without `[[load_cases]]`."""
    data = copy.deepcopy(data)
    data.pop('load_cases', None)
    data.setdefault('scene', {})['name'] = f'{scene_name} [{case.name}]'

    for force in data.get('forces', []):
        if force['name'] in case.force_scale:
            key = FORCE_VECTOR[force['type']]
            force[key] = [scaled(c, case.force_scale[force['name']]) for c in force[key]]
    cosimulation = data.setdefault('cosimulation', {})
    if case.valve_command is not None:
        cosimulation['valve_command'] = case.valve_command
    cosimulation['hydraulics'] = dict(case.hydraulics)
    return data


def case_scene(scene, case):
    """The load case as a scene loaded from its own file (written once per content)."""
    from driver.scenes import load_scene
    text = tomli_w.dumps(case_data(scene_data(scene), case, scene.name))
    sha = hashlib.sha256(text.encode()).hexdigest()[:12]
    path = scene_build_folder(scene.source) / 'load_cases' / f"{re.sub(r'[^A-Za-z0-9_.-]', '_', case.name)}-{sha}.toml"
    if not path.is_file():
        path.parent.mkdir(parents=True, exist_ok=True)
        partial = path.with_suffix(f'.{id(text)}.part')
        partial.write_text(text)
        partial.replace(path)                          # atomic: a reader never sees half a file
    return load_scene(path)


def load_case(scene, table):
    """A load case from a `[[load_cases]]`-style table, checked as the scene's own cases are."""
    from driver.scenes import load_scene
    data = scene_data(scene)
    data['load_cases'] = [table]
    return load_scene(data).load_cases[0]
