"""Linearised natural frequencies of the coupled weir: what the coupled cycle's step has to resolve.

    python benchmarks/coupled_modes.py [--scene tyrolean_weir]

At the static start (flexmbs/statics.py) the mechanism is linearised, K = ∂R/∂q at q̇ = q̈ = 0 (the
static matrix, gravity's geometric terms included), M = ∂R/∂q̈, with the joints as constraints, and
the cylinder enters as a spring of stiffness k_a along its length ℓ (K += k_a ℓ_qᵀ ℓ_q):

    [ K + k_a ℓ_qᵀ ℓ_q   Φ_qᵀ ] [v]      [ M  0 ] [v]
    [ Φ_q               0    ] [μ] = ω² [ 0  0 ] [μ]

for the cylinder free (k_a = 0), on its oil column (k_a = −∂F/∂x of the hydraulic cylinder with the
valve closed, at the start and in the hold at full stroke, from a coupled run's interface Jacobian)
and rigid (held).  Damping: the structure's Rayleigh damping gives ζ = β_R ω / 2 per mode; the oil
column's is the cylinder's ∂F/∂v over the mode's effective mass, with the seal friction saturated
while the cylinder moves (F_c tanh(v/v_s), v_s = 1 mm/s, leaves the viscous 3000 N s/m).  Prints the
lowest modes with the share of kinetic energy per body and writes
benchmarks/results/coupled_modes.txt.
"""
import argparse
import sys
import warnings
from pathlib import Path

import numpy as np
import scipy.linalg as sla

ROOT = Path(__file__).resolve().parents[1]
sys.path[:0] = [str(ROOT / 'fmu_src'), str(ROOT)]

from driver.library_slaves import library_pair  # noqa: E402
from driver.master import cosimulate, valve_command  # noqa: E402
from flexmbs.scene import load_scene  # noqa: E402
from flexmbs.statics import static_equilibrium  # noqa: E402


def linearised(built, held):
    """K (N × N, the static matrix without the held actuator's row), M (n × n) and ℓ_q at the static start."""
    solution = static_equilibrium(built.system, built.q0, 0.0, held=held)
    system, n = built.system, built.system.n
    zero = np.zeros(n)
    saved = held.input_force, held.k, held.c
    held.input_force, held.k, held.c = solution.holding_force, 0.0, 0.0
    system.evaluate(0.0, solution.q, zero, np.concatenate([zero, solution.lam]))
    K = np.zeros((system.N, system.N))
    K[:, :n] = system.jacobian_dense('q')
    Jz = system.jacobian_dense('z')
    K[:, n:] = Jz[:, n:]
    l_q = np.zeros(n)
    l_q[held.idx] = held.motion(solution.q, zero, zero)[2]
    held.input_force, held.k, held.c = saved
    return K, Jz[:n, :n], l_q, solution


def modes(K, M, l_q, k_a, n, rigid=False):
    """Natural frequencies [Hz] (ascending) and mode shapes (n × modes) with the cylinder a spring k_a [N/m]
    (or rigid: its length held)."""
    N = len(K)
    A = K.copy()
    A[:n, :n] += k_a * np.outer(l_q, l_q)
    if rigid:
        A = np.block([[A, np.r_[l_q, np.zeros(N - n)][:, None]], [np.r_[l_q, np.zeros(N - n + 1)][None, :]]])
    B = np.zeros_like(A)
    B[:n, :n] = M
    w2, V = sla.eig(A, B)
    finite = np.isfinite(w2) & (np.abs(w2.imag) < 1e-6 * np.abs(w2.real) + 1e-9) & (w2.real > 1e-6)
    order = np.argsort(w2.real[finite])
    return np.sqrt(w2.real[finite][order]) / (2 * np.pi), V[:n, finite][:, order].real


def energy_shares(v, M, bodies):
    """Kinetic-energy share of each body in mode shape v."""
    total = v @ M @ v
    return {b.name: float(v[b.idx] @ M[np.ix_(b.idx, b.idx)] @ v[b.idx] / total) for b in bodies}


def oil_stiffness(scene):
    """−∂F/∂x [N/m] of the hydraulics at the start (valve closed) and in the hold at full stroke, from a coupled
    run of the first 1.6 s at the scene's steps (the interface Jacobian the master passes as gains)."""
    mechanism, hydraulics = library_pair(scene, k=0)
    with warnings.catch_warnings():
        warnings.simplefilter('ignore')
        run = cosimulate(mechanism, hydraulics, scene.solver['step_size'], 1.6, 0, valve_command(scene),
                         'gauss-seidel', True, scene.cosimulation['corrections'])
    start = -run.gains[1, 0]
    hold = -run.gains[np.searchsorted(run.times, 1.45), 0]
    return start, hold, run


def main():
    ap = argparse.ArgumentParser(description=__doc__.split('\n')[0])
    ap.add_argument('--scene', default='tyrolean_weir')
    ap.add_argument('--modes', type=int, default=16)
    args = ap.parse_args()
    scene = load_scene(ROOT / 'models' / f'{args.scene}.toml')
    built = scene.build()
    held = built.inputs[0]
    K, M, l_q, solution = linearised(built, held)
    n = built.system.n
    k_start, k_hold, run = oil_stiffness(scene)
    rayleigh = {name: b.rayleigh for name, b in scene.bodies.items() if b.flexible}
    lines = [f"{scene.name}: linearised at the static start ({solution.summary()})",
             f"oil column stiffness -dF/dx: {k_start:.3e} N/m at the start, {k_hold:.3e} N/m in the hold at full "
             f"stroke (interface Jacobian of the coupled run, H = {scene.solver['step_size']:g} s)",
             f"Rayleigh damping of the flexible bodies: {rayleigh}", '']
    for label, k_a, rigid in (('cylinder free (k_a = 0)', 0.0, False), ('oil column, start', k_start, False),
                              ('oil column, hold', k_hold, False), ('cylinder rigid', 0.0, True)):
        f, V = modes(K, M, l_q, k_a, n, rigid)
        lines.append(f"{label}:")
        for i in range(min(args.modes, len(f))):
            shares = energy_shares(V[:, i], M, built.system.bodies)
            top = ', '.join(f"{name} {share:.0%}" for name, share in sorted(shares.items(), key=lambda x: -x[1])
                            if share >= 0.05)
            stretch = abs(l_q @ V[:, i]) / np.max(np.abs(V[:, i]))
            zeta = 2e-4 * 2 * np.pi * f[i] / 2
            lines.append(f"  mode {i + 1}: {f[i]:8.2f} Hz  kinetic energy: {top}; cylinder stretch "
                         f"{stretch:.2e} per unit shape; Rayleigh zeta {zeta:.2%}")
        lines.append('')
    t, force = run.times, run.force
    for a, b, what in ((0.85, 1.15, 'extension'), (1.35, 1.6, 'hold')):
        s = (t > a) & (t < b)
        y = force[s] - np.polyval(np.polyfit(t[s], force[s], 2), t[s])
        spectrum = np.abs(np.fft.rfft(y * np.hanning(len(y))))
        frequencies = np.fft.rfftfreq(len(y), t[1] - t[0])
        lines.append(f"cylinder force in the {what} ({a}-{b} s), coupled run: ringing at "
                     f"{frequencies[np.argmax(spectrum[1:]) + 1]:.2f} Hz, {y.std():.0f} N rms about its trend")
    text = '\n'.join(lines)
    print(text)
    out = ROOT / 'benchmarks' / 'results' / f'coupled_modes_{args.scene}.txt'
    out.write_text(text + '\n')
    print(f'wrote {out}')


if __name__ == '__main__':
    main()
