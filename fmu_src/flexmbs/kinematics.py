"""Euler-parameter kinematics with exact polynomial derivatives.

Orientation of a body frame is given by Euler parameters p = [p0, p1, p2, p3] with
the normalisation constraint p·p = 1 (enforced by the solver as a constraint).

We use the *homogeneous* rotation matrix (Shabana, Dynamics of Multibody Systems, eq. 2.66)

    A(p) = (p0² − θ·θ) I + 2 θ θᵀ + 2 p0 θ̃ ,      θ = [p1, p2, p3],

which equals the rotation matrix on |p| = 1 and is a quadratic form in p:
A(p) = C(p, p) with the symmetric bilinear form C (`bilinear`).  All derivatives of A
with respect to p are therefore exact, constant-coefficient polynomials.

The body-frame angular velocity is ω̄ = Ḡ(p) ṗ with Ḡ = 2Ē, Ē = [−θ, −θ̃ + p0 I];
Ḡ is linear in p, Ḡ(p) p = 0 and Ḡ(ṗ) ṗ = 0, hence ω̄̇ = Ḡ(p) p̈.

Every function here is complex-safe (no conjugation), so complex-step
differentiation of anything built on it is exact.  A(p), C(p, w), Ḡ(p), ∂(A v)/∂p,
∂(Aᵀv)/∂p, ṽ and a × b are compiled kernels (`kernels.py`, loaded by `compiled.py`),
callable from Python and from other kernels; the constant tensor of Ḡ below is numpy.
"""
import numpy as np

from .compiled import kernels

# compiled (kernels.py), callable from Python and from other kernels
skew, cross, gbar = kernels.skew, kernels.cross, kernels.gbar
rotation_homogeneous, bilinear = kernels.rotation_homogeneous, kernels.bilinear
d_rot_times, d_rot_transpose_times = kernels.d_rot_times, kernels.d_rot_transpose_times


def _gbar_tensor():
    """Gt[i, a, b] with Ḡ(p)_ib = Σ_a Gt[i, a, b] p_a (Ḡ is linear in p)."""
    Gt = np.zeros((3, 4, 4))
    for a in range(4):
        Gt[:, a, :] = gbar(np.eye(4)[a])
    return Gt


G_BAR = _gbar_tensor()
# matrix form of the tensor, so that the hot path is a plain matrix product
G_BA_I = np.transpose(G_BAR, (2, 1, 0)).reshape(16, 3)          # (b a), i


def gbar_transpose_jacobian(v):
    """∂(Ḡ(p)ᵀ v)/∂p (4×4), constant in p."""
    return (G_BA_I @ v).reshape(4, 4)
