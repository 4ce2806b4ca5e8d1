"""Record the shipped scenes' results of one engine version, for the regression guard
`tests/test_engine_regression.py` (issue 13: a rewritten engine must reproduce them to the bounds
there, set from their measured spread between machines, issue 29).

Every `models/*.toml` runs a short horizon (HORIZON) with design tangents in every design
direction (the weir scenes with the stand-alone servo drive of benchmarks/weir_mesh_convergence.py);
the outputs, their tangents, the KS values and tangents and the final state go to one .npz.

    python3 tests/engine_reference/make_reference.py --engine PATH/fmu_src --out FILE.npz

`--engine` selects the engine checkout (default: this tree's fmu_src).  The stored reference
`engine_python_0a15627.npz` was made with the engine at tag `engine-python-0a15627`:

    git worktree add /tmp/engine-old engine-python-0a15627
    python3 tests/engine_reference/make_reference.py --engine /tmp/engine-old/fmu_src \\
        --out tests/engine_reference/engine_python_0a15627.npz
"""
import argparse
import importlib.util
import sys
import tomllib
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[2]
MODELS = ROOT / 'models'
# simulated time per scene [s]: long enough to pass the start-up transient and, on the weir,
# the first load ramp (0.1-0.2 s) into the stroke
HORIZON = {'flexible_pendulum': 0.2, 'slider_crank': 0.2, 'lever_cylinder': 0.2, 'spin_up_beam': 1.0,
           'spin_up_beam_omega6': 1.0, 'tyrolean_weir': 0.5, 'tyrolean_weir_coarse': 0.5}


def scene_data(name):
    """The scene dict of models/NAME.toml; the weir scenes get the stand-alone servo drive."""
    with (MODELS / f'{name}.toml').open('rb') as fh:
        data = tomllib.load(fh)
    data.setdefault('scene', {}).setdefault('name', name)
    data['solver'].pop('start', None)      # the tagged engine starts from the scene's q0 (start = "given")
    if name.startswith('tyrolean_weir'):
        data['solver']['step_size'] = 0.02     # the weir scenes' step when the reference was recorded
    if name.startswith('tyrolean_weir'):
        spec = importlib.util.spec_from_file_location('weir_mesh_convergence',
                                                      ROOT / 'benchmarks' / 'weir_mesh_convergence.py')
        weir = importlib.util.module_from_spec(spec)
        spec.loader.exec_module(weir)
        data = weir.standalone(data)
    return data


def record(name, load_scene, simulate_with_sensitivities):
    """Arrays of one short run of scene `name`, keyed 'NAME/field'."""
    scene = load_scene(scene_data(name))
    res = simulate_with_sensitivities(scene, end_time=HORIZON[name])
    out = {'columns': np.array([c for c, _ in res.columns]), 'design': scene.build().design_values,
           'times': res.times, 'data': res.data, 'tangents': res.tangents, 'mass': np.array(res.mass),
           'mass_tangent': res.mass_tangent, 'newton_iterations': np.array(res.stats['newton_iterations'])}
    for body, (ks, dks) in res.ks.items():
        out[f'ks.{body}'], out[f'dks.{body}'] = ks, dks
    return {f'{name}/{k}': np.asarray(v) for k, v in out.items()}


def main():
    ap = argparse.ArgumentParser(description=__doc__.split('\n')[0])
    ap.add_argument('--engine', default=str(ROOT / 'fmu_src'), help='fmu_src directory of the engine to run')
    ap.add_argument('--out', required=True, help='.npz file to write')
    args = ap.parse_args()
    sys.path.insert(0, str(Path(args.engine).resolve()))
    from flexmbs.scene import load_scene
    from flexmbs.sensitivity import simulate_with_sensitivities
    import flexmbs
    print(f'engine: {Path(flexmbs.__file__).parent}')
    arrays = {}
    for name in HORIZON:
        arrays.update(record(name, load_scene, simulate_with_sensitivities))
        print(f'{name}: {arrays[name + "/data"].shape[0]} records')
    np.savez_compressed(args.out, **arrays)


if __name__ == '__main__':
    main()
