"""Euler-parameter kinematics with exact polynomial derivatives.

Orientation of a body frame is given by Euler parameters p = [p0, p1, p2, p3] with
the normalisation constraint p·p = 1 (enforced by the solver as a constraint).

We use the *homogeneous* rotation matrix (Shabana, Dynamics of Multibody Systems, eq. 2.66)

    A(p) = (p0² − θ·θ) I + 2 θ θᵀ + 2 p0 θ̃ ,      θ = [p1, p2, p3],

which equals the rotation matrix on |p| = 1 and is a quadratic form in p:
A_ij = pᵀ C_ij p with a constant tensor C (3×3×4×4).  All derivatives of A with
respect to p are therefore exact, constant-coefficient polynomials.

The body-frame angular velocity is ω̄ = Ḡ(p) ṗ with Ḡ = 2Ē, Ē = [−θ, −θ̃ + p0 I];
Ḡ is linear in p, Ḡ(p) p = 0 and Ḡ(ṗ) ṗ = 0, hence ω̄̇ = Ḡ(p) p̈.

Every function here is complex-safe (no conjugation), so complex-step
differentiation of anything built on it is exact.
"""
import numpy as np


def skew(v):
    """Cross-product matrix ṽ with ṽ w = v × w."""
    return np.array([[0.0 * v[0], -v[2], v[1]],
                     [v[2], 0.0 * v[0], -v[0]],
                     [-v[1], v[0], 0.0 * v[0]]])


def rotation_homogeneous(p):
    """A(p) = (p0² − θ·θ) I + 2 θ θᵀ + 2 p0 θ̃ (rotation matrix times |p|²)."""
    p0, th = p[0], p[1:]
    return (p0 * p0 - th @ th) * np.eye(3) + 2.0 * np.outer(th, th) + 2.0 * p0 * skew(th)


def _quadratic_tensor():
    """C[i, j] with A_ij(p) = pᵀ C[i, j] p, by polarisation of the quadratic form."""
    E = np.eye(4)
    C = np.zeros((3, 3, 4, 4))
    for a in range(4):
        for b in range(4):
            C[:, :, a, b] = 0.25 * (rotation_homogeneous(E[a] + E[b]) - rotation_homogeneous(E[a] - E[b]))
    return C


def _gbar_tensor():
    """Gt[i, a, b] with Ḡ(p)_ib = Σ_a Gt[i, a, b] p_a (Ḡ is linear in p)."""
    Gt = np.zeros((3, 4, 4))
    for a in range(4):
        Gt[:, a, :] = gbar(np.eye(4)[a])
    return Gt


def gbar(p):
    """Ḡ(p) = 2 [−θ, −θ̃ + p0 I] (3×4), ω̄ = Ḡ(p) ṗ."""
    p0, th = p[0], p[1:]
    return 2.0 * np.column_stack([-th, -skew(th) + p0 * np.eye(3)])


C_ROT = _quadratic_tensor()
G_BAR = _gbar_tensor()


def rot_times(p, v):
    """A(p) v."""
    return np.einsum('ijab,j,a,b->i', C_ROT, v, p, p)


def d_rot_times(p, v):
    """∂(A(p) v)/∂p (3×4) = 2 Σ_j C[:, j] v_j p."""
    return 2.0 * np.einsum('ijab,j,b->ia', C_ROT, v, p)


def d_rot_transpose_times(p, v):
    """∂(A(p)ᵀ v)/∂p (3×4)."""
    return 2.0 * np.einsum('ijab,i,b->ja', C_ROT, v, p)


def rot_bilinear(v, p, w):
    """Σ_ab C[:, :, a, b] p_a w_b applied to v: the polarised form B(p, w) v (3,)."""
    return np.einsum('ijab,j,a,b->i', C_ROT, v, p, w)


def gbar_transpose_jacobian(v):
    """∂(Ḡ(p)ᵀ v)/∂p (4×4), constant in p."""
    return np.einsum('iab,i->ba', G_BAR, v)


def hessian_rot(f, v):
    """∂²(f · A(p) v)/∂p² (4×4), constant in p."""
    return 2.0 * np.einsum('ijab,i,j->ab', C_ROT, f, v)


def mixed_rot(f, p):
    """∂²(f · A(p) v)/∂p ∂v (4×3)."""
    return 2.0 * np.einsum('ijab,i,b->aj', C_ROT, f, p)
