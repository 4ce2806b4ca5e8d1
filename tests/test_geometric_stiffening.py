"""Geometric (stress) stiffening of FFRF beam bodies against independent references.

* Southwell: the flapwise bending frequencies of a cantilever spinning about a
  perpendicular axis through its root follow ω² ≈ ω0² + α Ω².  Reference: an
  independent Hermite FE model (100 elements) with the exact centrifugal tension
  N(x) = ρAΩ²(L² − x²)/2 Gauss-integrated into its geometric stiffness; its small-Ω
  limit α1 = 1.1933 is the classical Southwell coefficient of a uniform beam without
  hub (Wright, Smith, Thresher & Wang 1982); α2 ≈ 6.48, and α drifts slightly with Ω.
* Tensioned cantilever: the frequencies under an axial tip tension P solve the
  closed-form characteristic equation of EI w'''' − P w'' + ρA ẅ = 0, clamped–free.
* The shipped spin-up beam scenes (Ω = 4 and 6 rad/s, stiffening on) follow the
  quasi-static deflection under the spin-up acceleration (cantilever under a linear
  inertial load, in-plane Southwell softening) over the whole run.

Frequencies come from the engine's own exact Jacobian: the elastic block of the body
residual linearised about the steady state (rotating or tensioned) that the same
residual defines (reference motion prescribed).
"""
from pathlib import Path

import numpy as np
import pytest
from scipy.linalg import eigh
from scipy.optimize import brentq

from flexmbs.fe.mesh import BeamMesh, Material
from flexmbs.fe.sections import make_section
from flexmbs.invariants import compute_invariants
from flexmbs.bodies import Body
from flexmbs.scene import load_scene
from flexmbs.simulation import simulate
from flexmbs.system import System

MODELS = Path(__file__).resolve().parents[1] / 'models'
L, E, RHO = 1.0, 2.1e11, 7850.0
SEC = make_section('rectangle', b=0.02, h=0.01)        # flapwise (z) bending uses Iy = b h³/12


def cantilever(n_el=16, stiffening=True):
    x = np.linspace(0.0, L, n_el + 1)
    mesh = BeamMesh(np.column_stack([x, 0 * x, 0 * x]), np.column_stack([np.arange(n_el), np.arange(1, n_el + 1)]),
                    [SEC] * n_el, [Material('steel', E, E / 2.6, RHO)] * n_el, np.tile([0.0, 1.0, 0.0], (n_el, 1)))
    inv = compute_invariants(mesh, 0)
    emap = -np.ones(mesh.n_dof, dtype=int)
    emap[6:] = 7 + np.arange(mesh.n_dof - 6)
    return Body('beam', inv, 0, gravity=(0, 0, 0), mesh=mesh, reference_node=0, elastic_map=emap,
                geometric_stiffening=stiffening), mesh


def elastic_blocks(body, q, qd, qdd):
    """Elastic residual and dense ∂/∂q, ∂/∂q̈ of the elastic–elastic block (`System.evaluate` of this body alone,
    its coordinates from 0, λ = 0)."""
    system = System([body], [], [], [])
    F = system.evaluate(0.0, q, qd, np.concatenate([qdd, np.zeros(system.m)]))
    return F[7:body.n], system.jacobian_dense('q')[7:body.n, 7:], system.jacobian_dense('z')[7:body.n, 7:body.n]


def steady_state(body, omega, tip_force=0.0):
    """Rotation Ω about z through the root (or rest), elastic state from Newton on R_f = F."""
    p = np.array([1.0, 0.0, 0.0, 0.0])
    q, qd, qdd = np.zeros(body.n), np.zeros(body.n), np.zeros(body.n)
    q[3:7] = p
    qd[3:7] = 0.5 * omega * np.array([0.0, 0.0, 0.0, 1.0])     # ṗ = ½ Ēᵀω̄ at p = identity
    qdd[3:7] = -0.25 * omega ** 2 * p                         # p̈ of uniform rotation
    f = np.zeros(body.nf)
    f[body.nf - 6] = tip_force                                # axial tip force (tip node ux)
    for _ in range(20):
        r, K, M = elastic_blocks(body, q, qd, qdd)
        dq = np.linalg.solve(K, f - r)
        q[7:] += dq
        if np.max(np.abs(dq)) < 1e-14:
            break
    return elastic_blocks(body, q, qd, qdd)


def flapwise_frequencies(K, M, n=2):
    """Lowest flapwise (uz, θy) frequencies [rad/s]; those DOFs decouple from the rest."""
    z = np.array([i for i in range(K.shape[0]) if i % 6 in (2, 4)])
    other = np.setdiff1d(np.arange(K.shape[0]), z)
    assert np.max(np.abs(K[np.ix_(z, other)])) < 1e-9 * np.max(np.abs(K))
    return np.sqrt(eigh(K[np.ix_(z, z)], M[np.ix_(z, z)], eigvals_only=True)[:n])


def southwell_reference(omega_ratio, n_el=100, n=2):
    """α of the independent reference model (unit EI, ρA, L) at Ω = omega_ratio · ω0."""
    h = L / n_el
    xg, wg = np.polynomial.legendre.leggauss(5)

    def matrices(Om2):
        K, M, G = (np.zeros((2 * n_el + 2,) * 2) for _ in range(3))
        for e in range(n_el):
            i = slice(2 * e, 2 * e + 4)
            K[i, i] += np.array([[12, 6 * h, -12, 6 * h], [6 * h, 4 * h * h, -6 * h, 2 * h * h],
                                 [-12, -6 * h, 12, -6 * h], [6 * h, 2 * h * h, -6 * h, 4 * h * h]]) / h ** 3
            M[i, i] += h / 420 * np.array([[156, 22 * h, 54, -13 * h], [22 * h, 4 * h * h, 13 * h, -3 * h * h],
                                           [54, 13 * h, 156, -22 * h], [-13 * h, -3 * h * h, -22 * h, 4 * h * h]])
            for xi, w in zip(xg, wg):
                s_ = (xi + 1) / 2
                dH = np.array([(6 * s_ * s_ - 6 * s_) / h, 1 - 4 * s_ + 3 * s_ * s_, (6 * s_ - 6 * s_ * s_) / h,
                               3 * s_ * s_ - 2 * s_])
                G[i, i] += Om2 * (L * L - (e * h + s_ * h) ** 2) / 2 * np.outer(dH, dH) * w * h / 2
        return K[2:, 2:], M[2:, 2:], G[2:, 2:]

    K, M, _ = matrices(0.0)
    w0 = np.sqrt(eigh(K, M, eigvals_only=True)[:n])
    Om = omega_ratio * w0[0]
    K, M, G = matrices(Om * Om)
    return (eigh(K + G, M, eigvals_only=True)[:n] - w0 ** 2) / Om ** 2


def test_southwell_coefficients_of_a_spinning_cantilever():
    assert southwell_reference(0.05)[0] == pytest.approx(1.1933, abs=1e-3)     # the classical value
    body, _ = cantilever()
    w0 = flapwise_frequencies(*steady_state(body, 0.0)[1:])
    for ratio in (0.5, 1.0, 2.0):
        Omega = ratio * w0[0]
        w = flapwise_frequencies(*steady_state(body, Omega)[1:])
        np.testing.assert_allclose((w ** 2 - w0 ** 2) / Omega ** 2, southwell_reference(ratio), rtol=5e-3)


def test_without_stiffening_the_flapwise_frequency_does_not_grow():
    body, _ = cantilever(stiffening=False)
    w0 = flapwise_frequencies(*steady_state(body, 0.0)[1:])
    w = flapwise_frequencies(*steady_state(body, w0[0])[1:])
    assert w[0] == pytest.approx(w0[0], rel=1e-6)            # linear FFRF: no Southwell effect


def tensioned_cantilever_frequency(P, EI, rhoA, mode):
    """Root of the clamped–free characteristic equation of a beam under axial tension P."""
    def det(w):
        t = P / EI
        s = np.sqrt(t * t / 4 + rhoA * w * w / EI)
        a, b = np.sqrt(s + t / 2), np.sqrt(s - t / 2)        # w = c1 cosh ax + c2 sinh ax + c3 cos bx + c4 sin bx
        M = np.array([[1, 0, 1, 0], [0, a, 0, b],
                      [a * a * np.cosh(a * L), a * a * np.sinh(a * L), -b * b * np.cos(b * L), -b * b * np.sin(b * L)],
                      [EI * a ** 3 * np.sinh(a * L) - P * a * np.sinh(a * L),
                       EI * a ** 3 * np.cosh(a * L) - P * a * np.cosh(a * L),
                       EI * b ** 3 * np.sin(b * L) + P * b * np.sin(b * L),
                       -EI * b ** 3 * np.cos(b * L) - P * b * np.cos(b * L)]])
        return np.linalg.det(M)
    grid = np.linspace(1.0, 4000.0, 40000)
    vals = [det(w) for w in grid]
    roots = [brentq(det, grid[i], grid[i + 1]) for i in range(len(grid) - 1) if vals[i] * vals[i + 1] < 0]
    return roots[mode]


def test_tensioned_cantilever_matches_closed_form():
    body, _ = cantilever(n_el=24)
    EI, rhoA = E * SEC.Iy, RHO * SEC.A
    P = 3.0 * EI / L ** 2                                        # a tension of the order of the buckling load
    w = flapwise_frequencies(*steady_state(body, 0.0, tip_force=P)[1:])
    for mode in (0, 1):
        assert w[mode] == pytest.approx(tensioned_cantilever_frequency(P, EI, rhoA, mode), rel=2e-3)


def quasi_static_tip_deflection(t, omega, T=15.0, L=10.0, EI=1.4e4, rhoA=1.2):
    """In-plane tip deflection of the spin-up beam if it followed its load quasi-statically: the
    inertial load ρA θ̈ x of the angular acceleration on a cantilever, w = −11 ρA θ̈ L⁵ / (120 EI),
    softened to first order in the rotating frame by the in-plane Southwell factor
    1 + (α1 − 1) θ̇² / ω1² (α1 = 1.1933, ω1² = 1.8751⁴ EI / (ρA L⁴)).  The load varies on 2π/T =
    0.42 rad/s, far below ω1 = 3.8 rad/s, so the dynamic response stays within a few per cent of it."""
    k = 2.0 * np.pi / T
    accel = np.where(t < T, omega / T * (1.0 - np.cos(k * t)), 0.0)
    rate = np.where(t < T, omega / T * (t - np.sin(k * t) / k), omega)
    w1_sq = 1.8751 ** 4 * EI / (rhoA * L ** 4)
    return -11.0 * rhoA * accel * L ** 5 / (120.0 * EI) / (1.0 + (1.1933 - 1.0) * rate ** 2 / w1_sq)


@pytest.mark.parametrize('scene, omega', [('spin_up_beam', 4.0), ('spin_up_beam_omega6', 6.0)])
def test_spin_up_beam_as_shipped_follows_the_quasi_static_deflection(scene, omega):
    """The shipped scene (geometric stiffening on) against the quasi-static reference over the whole
    run: within 3 % of its peak (0.40 m at Ω = 4, 0.57 m at Ω = 6), also after the spin-up where
    the reference is 0 and only the small free oscillation remains."""
    res = simulate(load_scene(MODELS / f'{scene}.toml').build())
    uy = res.column('tip_deflection.uy')
    reference = quasi_static_tip_deflection(res.times, omega)
    deviation = np.abs(uy - reference).max()
    print(scene, 'peak', np.abs(uy).max(), 'reference peak', np.abs(reference).max(), 'max deviation', deviation)
    assert deviation <= 0.03 * np.abs(reference).max()

