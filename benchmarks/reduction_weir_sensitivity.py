"""DDM against central differences of the whole reduced simulation on the coarse weir.

    python3 benchmarks/reduction_weir_sensitivity.py [END_TIME]

The stand-alone coarse weir (servo drive of benchmarks/weir_mesh_convergence.py), both bodies
reduced to 10 fixed-interface modes (or the next count the scene accepts), Newton tolerance
1e-14, run to END_TIME (default 0.4 s) at a design 1 % of each range inside the bounds (the
start lies on bounds; off the start the mode tracking is exercised too).  For every design
variable: max |DDM − FD| / max |FD| of the node outputs, the KS of every body and the mass,
δ = 1e-5 d, with the response groups of tests/test_sensitivity.py.  Writes
benchmarks/results/reduction_weir_sensitivity.txt.
"""
import sys
from pathlib import Path

import numpy as np

from _common import RESULTS, engine_state, table
from flexmbs.scene import load_scene
from reduction_convergence import reduced
from weir_mesh_convergence import MODELS, load_data, standalone

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / 'tests'))
from test_reduction import ddm_against_central_differences  # noqa: E402


def main(end_time):
    print(engine_state())
    data = standalone(load_data(MODELS / 'tyrolean_weir_coarse.toml'))
    data['solver']['newton_tol'] = 1e-14
    data, used = reduced(data, 10)
    scene = load_scene(data)
    lower, upper = (np.array([getattr(v, k) for v in scene.design]) for k in ('lower', 'upper'))
    x0 = np.clip(scene.start, lower + 0.01 * (upper - lower), upper - 0.01 * (upper - lower))
    errors = ddm_against_central_differences(scene, x0, end_time=end_time)
    rows = [(var, g, f'{scale:.4g}', f'{error:.2e}') for (var, g), (scale, error) in errors.items()]
    steps = round(end_time / scene.solver['step_size'])
    title = (f"Coarse weir stand-alone, reduced (modes {used}), {end_time} s, {steps} steps: "
             f"DDM against central differences of the whole run, delta = 1e-5 d")
    print(title)
    text = table(['design variable', 'response', 'max |FD|', 'max |DDM - FD| / max |FD|'], rows)
    worst = max(float(r[3]) for r in rows)
    print(f'worst: {worst:.2e}')
    RESULTS.mkdir(parents=True, exist_ok=True)
    (RESULTS / 'reduction_weir_sensitivity.txt').write_text(f'{engine_state()}\n{title}\n{text}\nworst: {worst:.2e}\n')


if __name__ == '__main__':
    main(float(sys.argv[1]) if len(sys.argv) > 1 else 0.4)
