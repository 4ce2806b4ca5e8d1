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
from flexmbs.sensitivity import simulate_with_sensitivities
from reduction_convergence import reduced
from weir_mesh_convergence import MODELS, load_data, standalone

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / 'tests'))
from test_sensitivity import response_groups, tangent_groups  # noqa: E402


def main(end_time):
    print(engine_state())
    data = standalone(load_data(MODELS / 'tyrolean_weir_coarse.toml'))
    data['solver']['newton_tol'] = 1e-14
    data, used = reduced(data, 10)
    scene = load_scene(data)
    lower, upper = (np.array([getattr(v, k) for v in scene.design]) for k in ('lower', 'upper'))
    x0 = np.clip(scene.start, lower + 0.01 * (upper - lower), upper - 0.01 * (upper - lower))
    res = simulate_with_sensitivities(scene, x0, end_time=end_time)
    _, node_cols = response_groups(res, scene)
    none = np.zeros((0, len(x0)))
    rows = []
    for j, var in enumerate(scene.design):
        delta = 1e-5 * x0[j]
        at = [response_groups(simulate_with_sensitivities(scene, x0 + s * delta * np.eye(len(x0))[j], none,
                                                          end_time=end_time), scene)[0] for s in (1, -1)]
        dd = tangent_groups(res, node_cols, j)
        for g in at[0]:
            fd = (at[0][g] - at[1][g]) / (2.0 * delta)
            error = np.max(np.abs(dd[g] - fd)) / np.max(np.abs(fd))
            rows.append((var.name, g, f'{np.max(np.abs(fd)):.4g}', f'{error:.2e}'))
    title = (f"Coarse weir stand-alone, reduced (modes {used}), {end_time} s, {res.stats['steps']} steps: "
             f"DDM against central differences of the whole run, delta = 1e-5 d")
    print(title)
    text = table(['design variable', 'response', 'max |FD|', 'max |DDM - FD| / max |FD|'], rows)
    worst = max(float(r[3]) for r in rows)
    print(f'worst: {worst:.2e}')
    RESULTS.mkdir(parents=True, exist_ok=True)
    (RESULTS / 'reduction_weir_sensitivity.txt').write_text(f'{engine_state()}\n{title}\n{text}\nworst: {worst:.2e}\n')


if __name__ == '__main__':
    main(float(sys.argv[1]) if len(sys.argv) > 1 else 0.4)
