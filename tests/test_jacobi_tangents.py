"""Tangents of the Jacobi scheme (the scheme of the SSP hosts): the master's stabilised Jacobi
co-simulation of lever_cylinder in process (the mechanism and cylinder libraries behind the
master's algorithm) against central differences of the whole co-simulation in every design
variable; the tangents include those of the interface-Jacobian gains.  The difference falls
as δ² (measured 4e-4, 4e-5, 4e-6, 4e-7 at δ/d = 1e-3 … 3e-5: truncation of the differences,
not of the tangents); δ = 1e-5 d puts it near 4e-8."""
import numpy as np

from driver.library_slaves import library_pair
from driver.master import cosimulate
from flexmbs.scene import load_scene
from test_simulate_cli import ROOT

H, T = 4e-3, 0.04


def jacobi_run(scene, design, k):
    mechanism, cylinder = library_pair(scene, design, k, {'newton_tol': 1e-14}, {'newton_tolerance': 1e-13})
    return cosimulate(mechanism, cylinder, H, T, k, scheme='jacobi', stabilise=True)


def test_jacobi_tangents_match_central_differences():
    scene = load_scene(ROOT / 'models' / 'lever_cylinder.toml')
    d0 = scene.start
    nominal = jacobi_run(scene, d0, len(d0))
    worst = {}
    for j, var in enumerate(scene.design):
        delta = 1e-5 * d0[j]
        plus, minus = (jacobi_run(scene, d0 + s * delta * np.eye(len(d0))[j], 0) for s in (1, -1))
        for key, tangent in (('stroke', nominal.stroke_tangent), ('velocity', nominal.velocity_tangent),
                             ('force', nominal.force_tangent)):
            fd = (getattr(plus, key) - getattr(minus, key)) / (2 * delta)
            assert np.abs(fd).max() > 0.0, (var.name, key)
            worst[(var.name, key)] = np.abs(tangent[:, j] - fd).max() / np.abs(fd).max()
    print('worst relative tangent error', max(worst.values()), max(worst, key=worst.get))
    assert max(worst.values()) <= 1e-6, worst
