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
∂(Aᵀv)/∂p, ∂(Ḡᵀv)/∂p, ṽ and a × b are compiled kernels (`kernels.py`, loaded by `compiled.py`),
callable from Python and from other kernels.
"""
from .compiled import kernels

# compiled (kernels.py), callable from Python and from other kernels
skew, cross, gbar = kernels.skew, kernels.cross, kernels.gbar
rotation_homogeneous, bilinear = kernels.rotation_homogeneous, kernels.bilinear
d_rot_times, d_rot_transpose_times = kernels.d_rot_times, kernels.d_rot_transpose_times
gbar_transpose_jacobian = kernels.gbar_transpose_jacobian          # ∂(Ḡ(p)ᵀ v)/∂p (4×4), constant in p
