"""Whether a mode count keeps the Craig–Bampton mode tracking along an optimisation history.

    python3 benchmarks/reduction_mode_tracking.py SCENE HISTORY [--modes 4-25]

For every flexible body of SCENE (a path or a shipped name), every count N of fixed-interface
modes and every design of HISTORY (a history.json of `python -m driver optimize`): the smallest
cosine of the principal angles between the N lowest fixed-interface modes at that design and at
the scene's start design (the tracking reference, docs/reduction.md; the reduction is refused
below reduction.MIN_OVERLAP = 0.05), and the smallest relative gap (ω_{N+1} − ω_N)/ω_N (below
reduction.MIN_GAP = 1e-4 the count cuts a cluster and is refused).  Both minima over the
history; a count with cosine near 1 and a clear gap at every design is one the optimiser can
run with.  Writes benchmarks/results/reduction_mode_tracking_<scene>_<folder of HISTORY>.txt.
"""
import argparse
import json
import sys
from pathlib import Path

import numpy as np
import scipy.linalg as sla

from _common import RESULTS, ROOT, table
from flexmbs.invariants import compute_invariants, reduction_matrix
from flexmbs.reduction import MIN_GAP, MIN_OVERLAP, boundary_coordinates
from flexmbs.scene import load_scene

sys.path.insert(0, str(ROOT))
from driver.optimize import reduced_scene  # noqa: E402
from driver.scenes import resolve_scene  # noqa: E402


def fixed_interface_problem(scene, body, design):
    """(K_ii, M_ii) of a reduced body at a design: the interior block after the reference condition."""
    spec = scene.bodies[body]
    mesh = scene.mesh(body, design)
    nodal = compute_invariants(mesh, spec.reference_node)
    keep = reduction_matrix(mesh.n_dof, mesh.node_dofs(spec.reference_node))[1]
    interior = np.setdiff1d(np.arange(nodal.nf), boundary_coordinates(keep, spec.interface_dofs))
    pick = np.ix_(interior, interior)
    return nodal.K.toarray()[pick], nodal.Mff.toarray()[pick]


def main():
    ap = argparse.ArgumentParser(description=__doc__.split('\n')[0])
    ap.add_argument('scene')
    ap.add_argument('history', type=Path)
    ap.add_argument('--modes', default='4-25', help='range of mode counts, FIRST-LAST (default 4-25)')
    a = ap.parse_args()
    first, last = (int(x) for x in a.modes.split('-'))
    base = load_scene(resolve_scene(a.scene))
    flexible = [n for n, b in base.bodies.items() if b.flexible]
    # a scene with every flexible body reduced (0 modes): the interface nodes the reduction uses
    scene = reduced_scene(base, dict.fromkeys(flexible, 0), Path('/tmp') / 'reduction_mode_tracking')
    designs = [np.array(h['design']) for h in json.loads(a.history.read_text())['history']]
    rows = []
    for body in flexible:
        spectra = []
        for d in [scene.start] + designs:
            K, M = fixed_interface_problem(scene, body, d)
            lam, psi = sla.eigh(K, M)
            spectra.append((np.sqrt(np.maximum(lam, 0.0)), psi, M))
        _, psi0, _ = spectra[0]
        for n in range(first, min(last, len(psi0) - 1) + 1):
            cosine = min(np.linalg.svd(psi[:, :n].T @ M @ psi0[:, :n], compute_uv=False).min()
                         for _, psi, M in spectra)
            gap = min((w[n] - w[n - 1]) / w[n - 1] for w, _, _ in spectra)
            usable = cosine >= MIN_OVERLAP and gap >= MIN_GAP
            rows.append((body, n, f'{cosine:.3f}', f'{gap:.2e}', 'yes' if usable else 'no'))
    title = (f"{base.name}: fixed-interface modes along {a.history} ({len(designs)} designs and the start), "
             f"minima over the designs")
    print(title)
    text = table(['body', 'modes', 'min principal cosine to start', 'min relative gap', 'usable'], rows)
    RESULTS.mkdir(parents=True, exist_ok=True)
    (RESULTS / f'reduction_mode_tracking_{base.name}_{a.history.resolve().parent.name}.txt').write_text(f'{title}\n{text}\n')


if __name__ == '__main__':
    main()
