"""Our Craig–Bampton reduced pendulum against Exudyn's modal pendulum, 4 and 10 modes, in one run.

    PYTHONPATH=fmu_src python3 benchmarks/reduction_exudyn.py [--steps 4e-3,2e-3,1e-3,5e-4] [--repeats 3]

The flexible pendulum of benchmarks/exudyn_comparison.py (8 elements, pinned, released
horizontal, 1 s; its FE model, Exudyn's ObjectFFRFreducedOrder fed with our exact FFRF
matrices, the same generalized-α with ρ∞ = 0.8): Exudyn with the k lowest clamped-at-pin
eigenmodes ("exudyn-cmsk", Exudyn's usual modal body), ours Craig–Bampton reduced to the tip
interface node (6 coordinates) plus k fixed-interface modes ("flexmbs-cbk", docs/reduction.md),
k = 4 and 10.  Error: the global tip position at t = 1 s against the NODAL body's run at
h_ref (our nodal body, the FE model both reduce), so it contains the truncation error of the
modes and the time-step error.  Wall times: median of `--repeats` runs interleaved over codes
and h (benchmarks/exudyn_comparison.measure).  Time at equal error: for every Exudyn row, our
reduced body's wall time log-log interpolated at that error (None outside our measured range).
Writes benchmarks/results/reduction_exudyn.txt.
"""
import argparse

import numpy as np

from exudyn_comparison import GRAV, RESULTS, Exudyn, Ours, beam_mesh, clamped_modes, exu, measure, time_at_error
from flexmbs.invariants import compute_invariants, reduction_matrix
from flexmbs.model import Model
from flexmbs.reduction import boundary_coordinates, craig_bampton, full_basis, reduce_invariants


class ReducedOurs(Ours):
    """Our pendulum with the beam Craig–Bampton reduced: the pin node is the reference node, the tip
    node the interface, plus `modes` fixed-interface modes.  Jacobian evaluations are not counted."""

    def __init__(self, mesh, rho_inf, tol, modes):
        self.label = f'flexmbs-cb{modes}'
        self.mesh, self.rho_inf, self.tol = mesh, rho_inf, tol
        self.tip = mesh.n_nodes - 1
        inv = compute_invariants(mesh, 0)
        keep = reduction_matrix(mesh.n_dof, mesh.node_dofs(0))[1]
        tip_dofs = np.arange(mesh.n_dof)[mesh.node_dofs(self.tip)]
        Phi = craig_bampton(inv.K, inv.Mff, boundary_coordinates(keep, tip_dofs), modes).Phi
        full = full_basis(Phi, keep, mesh.n_dof)
        m = Model(gravity=GRAV)
        self.body = m.add_flexible_body('beam', mesh, reference_node=0, basis=full,
                                        invariants=reduce_invariants(inv, Phi, full[mesh.element_dofs]))
        m.add_revolute('pin', 'ground', 'beam', (0.0, 0.0, 0.0), (0.0, 1.0, 0.0))
        self.system, self.q0, self.qd0 = m.build()
        self.tip_idx = self.body.node_elastic_idx(self.tip)
        self.dofs = f'n={self.system.n} + m={self.system.m} (N={self.system.N})'
        self.n_jac, self.newton_per_step = 0, float('nan')


def main():
    ap = argparse.ArgumentParser(description=__doc__.split('\n')[0])
    ap.add_argument('--steps', default='4e-3,2e-3,1e-3,5e-4', help='step sizes h [s]')
    ap.add_argument('--h-ref', type=float, default=1.25e-4, help='step size of the nodal reference run')
    ap.add_argument('--repeats', type=int, default=3)
    a = ap.parse_args()
    hs = [float(x) for x in a.steps.split(',')]
    mesh = beam_mesh(8)
    inv = compute_invariants(mesh, 0)
    nodal = Ours(mesh, 0.8, 1e-10)
    reference = nodal.run(a.h_ref)[2]
    codes = [c for k in (4, 10) for c in (ReducedOurs(mesh, 0.8, 1e-10, k),
                                           Exudyn(mesh, inv, clamped_modes(inv, k)[0], f'exudyn-cms{k}', 0.8))]
    rows = measure(codes, hs, a.repeats)
    for r in rows:
        r['err'] = float(np.linalg.norm(np.array(r['tip']) - reference))
    by = {c.label: [r for r in rows if r['code'] == c.label] for c in codes}
    lines = [f'Exudyn {exu.__version__}; flexible pendulum, 8 elements, 1 s, rho_inf = 0.8; error: global '
             f'tip position at 1 s against our nodal body at h = {a.h_ref:g} s; wall: median of {a.repeats}', '']
    hdr = f'{"code":14s} {"DOFs":>24s} {"h [s]":>8s} {"wall [s]":>9s} {"per step":>10s} {"tip error [m]":>13s}'
    lines += [hdr, '-' * len(hdr)]
    lines += [f'{r["code"]:14s} {r["dofs"]:>24s} {r["h"]:8.2e} {r["wall"]:9.3f} {r["per_step_us"]:8.0f}us '
              f'{r["err"]:13.2e}' for r in rows]
    lines += ['', 'at equal error: our reduced body\'s wall time / Exudyn\'s (ours interpolated at Exudyn\'s error):']
    for k in (4, 10):
        for e in by[f'exudyn-cms{k}']:
            parts = []
            for m in (4, 10):
                t = time_at_error(by[f'flexmbs-cb{m}'], e['err'])
                parts.append(f'flexmbs-cb{m}: ' + ('outside range' if t is None else f'{t / e["wall"]:.2f}x'))
            lines.append(f'  exudyn-cms{k} h = {e["h"]:.2e}, err {e["err"]:.2e} m: ' + ', '.join(parts))
    text = '\n'.join(lines)
    print(text)
    RESULTS.mkdir(parents=True, exist_ok=True)
    (RESULTS / 'reduction_exudyn.txt').write_text(text + '\n')


if __name__ == '__main__':
    main()
