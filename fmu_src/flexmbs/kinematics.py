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
differentiation of anything built on it is exact.  `skew`, `rotation_homogeneous` and
`gbar` are compiled kernels (`compiled.py`), callable from Python and from other kernels.
"""
import numpy as np

from .compiled import kernel


@kernel
def skew(v):
    """Cross-product matrix ṽ with ṽ w = v × w."""
    S = np.zeros((3, 3)) + 0.0 * v[0]        # element-wise fill: numba builds nested lists slowly
    S[0, 1], S[0, 2], S[1, 2] = -v[2], v[1], -v[0]
    S[1, 0], S[2, 0], S[2, 1] = v[2], -v[1], v[0]
    return S


@kernel
def rotation_homogeneous(p):
    """A(p) = (p0² − θ·θ) I + 2 θ θᵀ + 2 p0 θ̃ (rotation matrix times |p|²) = C(p, p)."""
    return bilinear(p, p)


@kernel
def bilinear(p, w):
    """C(p, w) = (p0 w0 − θ_p·θ_w) I + θ_p θ_wᵀ + θ_w θ_pᵀ + p0 θ̃_w + w0 θ̃_p, the symmetric
    bilinear form with C(p, p) = A(p); ∂(A(p) v)/∂p_a = 2 C(p, e_a) v."""
    C = np.empty((3, 3), dtype=(p[:1] * w[:1]).dtype)
    s = p[0] * w[0] - p[1] * w[1] - p[2] * w[2] - p[3] * w[3]
    for i in range(3):
        for j in range(3):
            C[i, j] = p[1 + i] * w[1 + j] + w[1 + i] * p[1 + j]
        C[i, i] += s
    C[0, 1] -= p[0] * w[3] + w[0] * p[3]
    C[1, 0] += p[0] * w[3] + w[0] * p[3]
    C[0, 2] += p[0] * w[2] + w[0] * p[2]
    C[2, 0] -= p[0] * w[2] + w[0] * p[2]
    C[1, 2] -= p[0] * w[1] + w[0] * p[1]
    C[2, 1] += p[0] * w[1] + w[0] * p[1]
    return C


@kernel
def d_rot_times(p, v):
    """∂(A(p) v)/∂p (3×4) = 2 [C(p, e_a) v]_a:  2(p0 v + θ×v) and, for a = k = 1..3,
    2(−θ_k v + θ v_k + e_k (θ·v) + p0 e_k×v)."""
    D = np.empty((3, 4), dtype=(p[:1] * v[:1]).dtype)
    th_v = p[1] * v[0] + p[2] * v[1] + p[3] * v[2]
    D[0, 0] = 2.0 * (p[0] * v[0] + p[2] * v[2] - p[3] * v[1])
    D[1, 0] = 2.0 * (p[0] * v[1] + p[3] * v[0] - p[1] * v[2])
    D[2, 0] = 2.0 * (p[0] * v[2] + p[1] * v[1] - p[2] * v[0])
    for k in range(3):
        for i in range(3):
            D[i, 1 + k] = 2.0 * (p[1 + i] * v[k] - p[1 + k] * v[i])
        D[k, 1 + k] += 2.0 * th_v
    # p0 e_k × v: e_0×v = (0, −v2, v1), e_1×v = (v2, 0, −v0), e_2×v = (−v1, v0, 0)
    D[1, 1] -= 2.0 * p[0] * v[2]
    D[2, 1] += 2.0 * p[0] * v[1]
    D[0, 2] += 2.0 * p[0] * v[2]
    D[2, 2] -= 2.0 * p[0] * v[0]
    D[0, 3] -= 2.0 * p[0] * v[1]
    D[1, 3] += 2.0 * p[0] * v[0]
    return D


@kernel
def d_rot_transpose_times(p, v):
    """∂(A(p)ᵀ v)/∂p (3×4) = ∂(A(p̄) v)/∂p̄ with p̄ = (p0, −θ) (Aᵀ(p) = A(p̄)), columns 1..3 negated."""
    pbar = p.copy()
    pbar[1:] = -pbar[1:]
    D = d_rot_times(pbar, v)
    D[:, 1:] = -D[:, 1:]
    return D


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


@kernel
def gbar(p):
    """Ḡ(p) = 2 [−θ, −θ̃ + p0 I] (3×4), ω̄ = Ḡ(p) ṗ."""
    G = np.empty((3, 4), dtype=p.dtype)
    G[0, 0], G[0, 1], G[0, 2], G[0, 3] = -p[1], p[0], p[3], -p[2]
    G[1, 0], G[1, 1], G[1, 2], G[1, 3] = -p[2], -p[3], p[0], p[1]
    G[2, 0], G[2, 1], G[2, 2], G[2, 3] = -p[3], p[2], -p[1], p[0]
    return 2.0 * G


C_ROT = _quadratic_tensor()
G_BAR = _gbar_tensor()
# matrix forms of the tensors, so that the hot paths are plain matrix products
C_AB_IJ = np.transpose(C_ROT, (2, 3, 0, 1)).reshape(16, 9)      # (a b), (i j)
G_BA_I = np.transpose(G_BAR, (2, 1, 0)).reshape(16, 3)          # (b a), i


def gbar_transpose_jacobian(v):
    """∂(Ḡ(p)ᵀ v)/∂p (4×4), constant in p."""
    return (G_BA_I @ v).reshape(4, 4)
