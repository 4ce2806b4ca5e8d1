"""Geometric stiffening with the Craig–Bampton basis: the reduced spin-up beam against the nodal one.

    python3 benchmarks/reduction_spin_up.py [--quick]

The shipped spin-up beam (models/spin_up_beam.toml: 10 elements, geometric stiffening on,
Ω = 4 rad/s, T = 15 s, 20 s, h = 5 ms), its beam reduced to the interface nodes (hub and tip)
plus N fixed-interface modes (the next count the scene accepts: the circular section has
equal bending pairs), against the nodal beam: max over the run of the in-plane tip deflection
error |u_y − u_y,nodal| relative to max |u_y,nodal|, and of the axial tip displacement error
|u_x − u_x,nodal| (the centrifugal stretch, which sets the axial force N_e = ā_e·η) relative to
max |u_x,nodal|; CPU seconds of one run.  Writes benchmarks/results/reduction_spin_up.txt.
"""
import time

import numpy as np

from _common import RESULTS, ROOT, configuration, engine_state, table
from flexmbs.scene import load_scene
from flexmbs.simulation import simulate
from reduction_convergence import reduced

FULL = dict(modes=[4, 8, 16, 24, 54], end_time=20.0)
QUICK = dict(modes=[4, 16], end_time=2.0)


def tip(data, end_time):
    """(u_x, u_y of the tip in the beam frame over time, CPU s) of one run."""
    c0 = time.process_time()
    res = simulate(load_scene(data).build(), end_time=end_time)
    cpu = time.process_time() - c0
    names = [name for name, _ in res.columns]
    return (res.data[:, names.index('tip_deflection.ux')], res.data[:, names.index('tip_deflection.uy')]), cpu


def main():
    cfg = configuration(__doc__, FULL, QUICK, 'two mode counts, 2 s')
    import tomllib
    with (ROOT / 'models' / 'spin_up_beam.toml').open('rb') as fh:
        data = tomllib.load(fh)
    (ux0, uy0), cpu0 = tip(data, cfg['end_time'])
    rows = [('nodal', 60, '-', '-', f'{np.abs(uy0).max():.4g}', f'{cpu0:.1f}')]
    for modes in cfg['modes']:
        print(*rows[-1], flush=True)
        rdata, used = reduced(data, modes)
        (ux, uy), cpu = tip(rdata, cfg['end_time'])
        rows.append((used['beam'], 6 + used['beam'], f'{np.abs(uy - uy0).max() / np.abs(uy0).max():.2e}',
                     f'{np.abs(ux - ux0).max() / np.abs(ux0).max():.2e}', f'{np.abs(uy).max():.4g}', f'{cpu:.1f}'))
    title = (f"Spin-up beam, geometric stiffening, {cfg['end_time']:g} s: reduced (interface hub + tip, N modes) "
             f"against nodal")
    print(title)
    text = table(['modes', 'elastic coordinates', 'tip u_y error / max', 'tip u_x error / max', 'max |u_y| [m]',
                  'CPU s'], rows)
    RESULTS.mkdir(parents=True, exist_ok=True)
    (RESULTS / 'reduction_spin_up.txt').write_text(f'{engine_state()}\n{title}\n{text}\n')


if __name__ == '__main__':
    main()
