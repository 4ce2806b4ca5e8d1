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
# matrix forms of the tensors, so that the hot paths are plain matrix products
C_IA_JB = np.transpose(C_ROT, (0, 2, 1, 3)).reshape(12, 12)     # (i a), (j b)
C_JA_IB = np.transpose(C_ROT, (1, 2, 0, 3)).reshape(12, 12)     # (j a), (i b)
C_AB_IJ = np.transpose(C_ROT, (2, 3, 0, 1)).reshape(16, 9)      # (a b), (i j)
G_BA_I = np.transpose(G_BAR, (2, 1, 0)).reshape(16, 3)          # (b a), i


def d_rot_times(p, v):
    """∂(A(p) v)/∂p (3×4) = 2 Σ_jb C[:, j, :, b] v_j p_b."""
    return 2.0 * (C_IA_JB @ np.outer(v, p).ravel()).reshape(3, 4)


def d_rot_transpose_times(p, v):
    """∂(A(p)ᵀ v)/∂p (3×4) = 2 Σ_ib C[i, :, :, b] v_i p_b."""
    return 2.0 * (C_JA_IB @ np.outer(v, p).ravel()).reshape(3, 4)


def gbar_transpose_jacobian(v):
    """∂(Ḡ(p)ᵀ v)/∂p (4×4), constant in p."""
    return (G_BA_I @ v).reshape(4, 4)
