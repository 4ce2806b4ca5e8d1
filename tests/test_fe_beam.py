"""Verification of the 3D Euler-Bernoulli beam FE (flexmbs.fe) against closed-form references.

Every check is made for a beam along the body x axis and for a beam inclined in
space (not parallel to any axis, not starting at the origin), on several meshes.
"""


import numpy as np
import pytest
import scipy.linalg as sla
import scipy.sparse.linalg as spla
from scipy.optimize import brentq

from flexmbs.compiled import kernels
from flexmbs.fe import beam
from flexmbs.fe.mesh import BeamMesh, Material
from flexmbs.fe.sections import make_section

STEEL = Material("steel", E=210e9, G=81e9, rho=7850.0)
RECT = make_section("rectangle", b=0.03, h=0.05)  # Iy != Iz: bending planes separate
LENGTH = 2.0

# name: (start point, axis direction, vref)
ORIENTATIONS = {
    "aligned": (np.zeros(3), np.array([1.0, 0.0, 0.0]), np.array([0.0, 1.0, 0.0])),
    "inclined": (np.array([0.3, -0.2, 0.5]), np.array([1.0, 2.0, 2.0]) / 3.0, np.array([0.0, 0.0, 1.0])),
}
MESHES = (1, 3, 8)


def straight_beam(orientation, n, sec=RECT, mat=STEEL, L=LENGTH):
    """Straight beam of n equal elements; returns the mesh and its local axes ex, ey, ez."""
    a, d, vref = ORIENTATIONS[orientation]
    mesh = BeamMesh([a, a + L * d], [[0, 1]], [sec], [mat], [vref]).refined(n)
    return mesh, mesh.frames[0]


TIP = 1  # refined() keeps the original node indices: node 1 is the free end

def clamped_solve(mesh, f):
    """Static solution with node 0 clamped."""
    free = np.arange(6, mesh.n_dof)
    u = np.zeros(mesh.n_dof)
    u[free] = spla.spsolve(mesh.stiffness()[free][:, free].tocsc(), f[free])
    return u


def nodal_load(mesh, node, force=np.zeros(3), moment=np.zeros(3)):
    f = np.zeros(mesh.n_dof)
    f[mesh.node_dofs(node)] = np.concatenate([force, moment])
    return f


def assert_vector(actual, expected, rtol=1e-9):
    """Componentwise agreement to rtol times the size of the expected vector."""
    assert np.allclose(actual, expected, rtol=0, atol=rtol * np.abs(expected).max())


def assert_zero(actual, scale, rtol=1e-9):
    """Zero up to rtol times a reference magnitude."""
    assert np.abs(actual).max() <= rtol * scale


def tip_response(mesh, f):
    u = clamped_solve(mesh, f)[mesh.node_dofs(TIP)]
    return u[:3], u[3:]


# ----------------------------------------------------------------------------- sections

@pytest.mark.parametrize("ratio, k1, k2", [(1, 0.141, 0.208), (2, 0.229, 0.246), (4, 0.281, 0.282),
                                           (10, 0.312, 0.312)])
@pytest.mark.parametrize("long_axis", ["y", "z"])
def test_rectangle_properties_vs_roark(ratio, k1, k2, long_axis):
    """A, Iy, Iz; J = k1 a c^3 and tau_max = T / (k2 a c^2) (Roark, Table 10.7, case 4)."""
    a, c = 0.01 * ratio, 0.01
    b, h = (a, c) if long_axis == "y" else (c, a)
    sec = make_section("rectangle", b=b, h=h)
    assert sec.A == pytest.approx(b * h)
    assert sec.Iy == pytest.approx(b * h**3 / 12)
    assert sec.Iz == pytest.approx(h * b**3 / 12)
    assert sec.Ip == pytest.approx(sec.Iy + sec.Iz)
    assert sec.J == pytest.approx(k1 * a * c**3, rel=3e-3)
    assert 1.0 / (sec.torsion_factor.max() * a * c**2) == pytest.approx(k2, rel=3e-3)
    # the maximum shear is at the middle of a long side; none at the corners
    long_mid = np.array([0.0, h / 2]) if long_axis == "y" else np.array([b / 2, 0.0])
    at_long_mid = np.all(np.isclose(sec.points, long_mid), axis=1)
    assert sec.torsion_factor[at_long_mid] == pytest.approx(sec.torsion_factor.max())
    corners = np.all(np.isclose(np.abs(sec.points), [b / 2, h / 2]), axis=1)
    assert corners.sum() == 4 and np.all(sec.torsion_factor[corners] == 0.0)


def test_thin_rectangle_torsion_limit():
    sec = make_section("rectangle", b=1.0, h=0.001)
    assert sec.J == pytest.approx(1.0 * 0.001**3 / 3, rel=1e-3)


def test_rect_tube_hand_values():
    sec = make_section("rect_tube", b=0.1, h=0.2, t=0.01)
    assert sec.A == pytest.approx(0.1 * 0.2 - 0.08 * 0.18)
    assert sec.Iy == pytest.approx((0.1 * 0.2**3 - 0.08 * 0.18**3) / 12)
    assert sec.Iz == pytest.approx((0.2 * 0.1**3 - 0.18 * 0.08**3) / 12)
    Am = 0.09 * 0.19
    assert sec.J == pytest.approx(4 * Am**2 * 0.01 / (2 * (0.09 + 0.19)))  # Bredt
    assert np.allclose(sec.torsion_factor, 1 / (2 * Am * 0.01))
    assert np.allclose(np.abs(sec.points[:4]), [0.05, 0.1])


def test_circle_and_tube_hand_values():
    d = 0.04
    circle = make_section("circle", d=d)
    assert circle.A == pytest.approx(np.pi * d**2 / 4)
    assert circle.Iy == pytest.approx(np.pi * d**4 / 64) and circle.Iz == circle.Iy
    assert circle.J == pytest.approx(np.pi * d**4 / 32) and circle.Ip == pytest.approx(circle.J)
    assert np.allclose(circle.torsion_factor, 16 / (np.pi * d**3))
    assert np.allclose(np.linalg.norm(circle.points, axis=1), d / 2)
    tube = make_section("tube", d=d, t=0.002)
    di = d - 0.004
    assert tube.A == pytest.approx(np.pi * (d**2 - di**2) / 4)
    assert tube.Iy == pytest.approx(np.pi * (d**4 - di**4) / 64)
    assert tube.J == pytest.approx(np.pi * (d**4 - di**4) / 32)
    assert np.allclose(tube.torsion_factor, (d / 2) / tube.J)
    rm = (d - 0.002) / 2  # thin-walled (Bredt) limit J = 2 pi rm^3 t, error O((t/rm)^2)
    assert tube.J == pytest.approx(2 * np.pi * rm**3 * 0.002, rel=(0.002 / rm) ** 2)


@pytest.mark.parametrize("kind, dims, message", [
    ("rectangle", {"b": -0.1, "h": 0.2}, "b = -0.1"),
    ("rectangle", {"b": 0.1, "h": 0.0}, "h = 0.0"),
    ("rectangle", {"b": 0.1, "h": float("nan")}, "h = nan"),
    ("rectangle", {"b": 0.1}, "missing \\['h'\\]"),
    ("rectangle", {"b": 0.1, "h": 0.1, "t": 0.01}, "unknown \\['t'\\]"),
    ("rect_tube", {"b": 0.1, "h": 0.2, "t": 0.05}, "t = 0.05.*b = 0.1"),
    ("rect_tube", {"b": 0.1, "h": 0.2, "t": -0.01}, "t = -0.01"),
    ("circle", {"d": -1}, "d = -1"),
    ("tube", {"d": 0.1, "t": 0.06}, "t = 0.06.*d = 0.1"),
    ("hexagon", {"d": 0.1}, "unknown section kind 'hexagon'"),
])
def test_section_errors_name_the_dimension(kind, dims, message):
    with pytest.raises(ValueError, match=message):
        make_section(kind, **dims)


def test_material_errors_name_the_field():
    with pytest.raises(ValueError, match="E = -1"):
        Material("bad", E=-1, G=1, rho=1)
    with pytest.raises(ValueError, match="rho = 0"):
        Material("bad", E=1, G=1, rho=0)


# ----------------------------------------------------------------------------- element

def test_element_frame():
    frame = beam.element_frame([1, 1, 1], [2, 3, 3], [0, 0, 1])
    assert np.allclose(frame @ frame.T, np.eye(3)) and np.linalg.det(frame) == pytest.approx(1.0)
    assert np.allclose(frame[0], np.array([1, 2, 2]) / 3)
    assert abs(np.cross(frame[0], [0, 0, 1]) @ frame[1]) < 1e-12  # ey in the plane of ex and vref
    assert frame[1] @ [0, 0, 1] > 0
    with pytest.raises(ValueError, match="zero length"):
        beam.element_frame([1, 1, 1], [1, 1, 1], [0, 0, 1])
    with pytest.raises(ValueError, match="parallel"):
        beam.element_frame([0, 0, 0], [0, 0, 2], [0, 0, -1])


def test_local_mass_is_the_classical_consistent_matrix():
    """rho A L / 420 Hermite matrix (Przemieniecki) plus axial and twist rotary parts."""
    rho, L, sec = 7.0, 1.3, RECT
    A, Ip = sec.A, sec.Ip
    bend = np.array([[156, 22 * L, 54, -13 * L], [22 * L, 4 * L**2, 13 * L, -3 * L**2],
                     [54, 13 * L, 156, -22 * L], [-13 * L, -3 * L**2, -22 * L, 4 * L**2]]) / 420
    ref = np.zeros((12, 12))
    ref[np.ix_([0, 6], [0, 6])] = A * np.array([[2, 1], [1, 2]]) / 6
    ref[np.ix_([3, 9], [3, 9])] = Ip * np.array([[2, 1], [1, 2]]) / 6
    ref[np.ix_([1, 5, 7, 11], [1, 5, 7, 11])] = A * bend
    sign = np.diag([1, -1, 1, -1])  # thy = -dw/dx
    ref[np.ix_([2, 4, 8, 10], [2, 4, 8, 10])] = A * sign @ bend @ sign
    assert np.allclose(beam.local_mass(rho, sec, L), rho * L * ref, rtol=1e-13, atol=0)


# ----------------------------------------------------------------------------- statics

@pytest.mark.parametrize("orientation", ORIENTATIONS)
@pytest.mark.parametrize("n", MESHES)
def test_cantilever_tip_load_both_planes(orientation, n):
    """Tip deflection P L^3 / (3 E I) and rotation P L^2 / (2 E I), with signs."""
    mesh, (ex, ey, ez) = straight_beam(orientation, n)
    P, E, L = 150.0, STEEL.E, LENGTH
    u, th = tip_response(mesh, nodal_load(mesh, TIP, force=P * ey))
    assert_vector(u, P * L**3 / (3 * E * RECT.Iz) * ey)
    assert_vector(th, P * L**2 / (2 * E * RECT.Iz) * ez)
    u, th = tip_response(mesh, nodal_load(mesh, TIP, force=P * ez))
    assert_vector(u, P * L**3 / (3 * E * RECT.Iy) * ez)
    assert_vector(th, -P * L**2 / (2 * E * RECT.Iy) * ey)


@pytest.mark.parametrize("orientation", ORIENTATIONS)
@pytest.mark.parametrize("n", MESHES)
def test_cantilever_distributed_load_both_planes(orientation, n):
    """Uniform line load q (consistent load = s^T g, g = q / (rho A)): tip q L^4 / (8 E I)."""
    mesh, (ex, ey, ez) = straight_beam(orientation, n)
    q, E, L = 80.0, STEEL.E, LENGTH
    s = mesh.mass_field().s
    g_per_q = 1.0 / (STEEL.rho * RECT.A)
    for direction, EI in ((ey, E * RECT.Iz), (ez, E * RECT.Iy)):
        u, _ = tip_response(mesh, s.T @ (q * g_per_q * direction))
        assert_vector(u, q * L**4 / (8 * EI) * direction)


@pytest.mark.parametrize("orientation", ORIENTATIONS)
@pytest.mark.parametrize("n", MESHES)
def test_axial_and_torsion(orientation, n):
    """Axial elongation P L / (E A) and twist T L / (G J)."""
    mesh, (ex, ey, ez) = straight_beam(orientation, n)
    P, T, L = 5e4, 300.0, LENGTH
    u, th = tip_response(mesh, nodal_load(mesh, TIP, force=P * ex))
    assert_vector(u, P * L / (STEEL.E * RECT.A) * ex)
    assert_zero(th, P / (STEEL.E * RECT.A))
    u, th = tip_response(mesh, nodal_load(mesh, TIP, moment=T * ex))
    assert_vector(th, T * L / (STEEL.G * RECT.J) * ex)
    assert_zero(u, T * L**2 / (STEEL.G * RECT.J))


# ----------------------------------------------------------------------------- eigenfrequencies

def beam_roots(sign, guesses):
    """Roots of 1 + sign * cos(x) cosh(x) = 0 (clamped-free: +1, free-free: -1)."""
    f = lambda x: 1.0 + sign * np.cos(x) * np.cosh(x)
    return [brentq(f, g - 0.3, g + 0.3, xtol=1e-14) for g in guesses]


CLAMPED_FREE = beam_roots(+1, [1.8751, 4.6941])
FREE_FREE = beam_roots(-1, [4.7300, 7.8532])
FAMILIES = ("axial", "bend_xy", "bend_xz", "torsion")


def classified_modes(mesh, frame, clamped):
    """Eigenfrequencies of the dense K, M grouped by family (local DOF groups carrying the modal mass)."""
    K, M = mesh.stiffness().toarray(), mesh.mass().toarray()
    keep = np.arange(6 if clamped else 0, mesh.n_dof)
    lam, phi = sla.eigh(K[np.ix_(keep, keep)], M[np.ix_(keep, keep)])
    modes = np.zeros((mesh.n_dof, len(lam)))
    modes[keep] = phi
    T = np.kron(np.eye(2 * mesh.n_nodes), frame)
    local = T @ modes
    Mloc = T @ M @ T.T
    dof = np.arange(mesh.n_dof) % 6
    groups = {"axial": [0], "bend_xy": [1, 5], "bend_xz": [2, 4], "torsion": [3]}
    share = {}
    for name, members in groups.items():
        masked = np.where(np.isin(dof, members)[:, None], local, 0.0)
        share[name] = np.einsum("im,ij,jm->m", masked, Mloc, masked)
    shares = np.array([share[f] for f in FAMILIES])  # modes are M-normalised: columns sum to 1
    omega = np.sqrt(np.abs(lam))
    n_rigid = 0 if clamped else 6
    assert np.all(omega[:n_rigid] < 1e-4 * omega[n_rigid])
    flexible = np.arange(len(lam)) >= n_rigid
    assert np.all(shares[:, flexible].max(axis=0) > 0.999), "modes mix families"
    family = np.array(FAMILIES)[shares.argmax(axis=0)]
    return {f: omega[flexible & (family == f)] for f in FAMILIES}


def bending_omega(beta_L, EI, sec=RECT, L=LENGTH):
    return np.array(beta_L) ** 2 / L**2 * np.sqrt(EI / (STEEL.rho * sec.A))


def errors_by_mesh(orientation, clamped, exact, family, n_modes, meshes):
    errs = []
    for n in meshes:
        mesh, frame = straight_beam(orientation, n)
        omega = classified_modes(mesh, frame, clamped)[family][:n_modes]
        errs.append(omega / exact - 1.0)
    return np.array(errs)


def assert_converging(errs, finest_tol):
    """FE frequencies from above (consistent mass), error shrinking with every refinement."""
    assert np.all(errs > -1e-10)
    assert np.all(np.diff(np.abs(errs), axis=0) < 0)
    assert np.all(np.abs(errs[-1]) < finest_tol)


@pytest.mark.parametrize("orientation", ORIENTATIONS)
@pytest.mark.parametrize("family, EI", [("bend_xy", STEEL.E * RECT.Iz), ("bend_xz", STEEL.E * RECT.Iy)])
@pytest.mark.parametrize("clamped, roots, nominal, finest_tol", [
    (True, CLAMPED_FREE, [1.8751, 4.6941], 1e-5),
    (False, FREE_FREE, [4.7300, 7.8532], 1e-4),  # after the 6 rigid-body modes
], ids=["clamped-free", "free-free"])
def test_bending_frequencies(orientation, family, EI, clamped, roots, nominal, finest_tol):
    """omega = (beta L)^2 / L^2 sqrt(E I / (rho A)), both bending planes."""
    assert roots == pytest.approx(nominal, abs=1e-4)
    errs = errors_by_mesh(orientation, clamped, bending_omega(roots, EI), family, 2, (2, 4, 8, 16))
    assert_converging(errs, finest_tol)


@pytest.mark.parametrize("orientation", ORIENTATIONS)
def test_clamped_free_torsion_frequencies(orientation):
    """omega_k = (2k - 1) pi / (2 L) sqrt(G J / (rho Ip))."""
    k = np.array([1, 2])
    exact = (2 * k - 1) * np.pi / (2 * LENGTH) * np.sqrt(STEEL.G * RECT.J / (STEEL.rho * RECT.Ip))
    errs = errors_by_mesh(orientation, True, exact, "torsion", 2, (2, 4, 8, 16))
    assert_converging(errs, 5e-3)


# ----------------------------------------------------------------------------- mass field

def rod_second_moment(a, d, L, rhoA):
    """integral rho A r r^T ds for r = a + s d, s in [0, L]."""
    return rhoA * (L * np.outer(a, a) + L**2 / 2 * (np.outer(a, d) + np.outer(d, a)) + L**3 / 3 * np.outer(d, d))


def field_moments(F, u):
    """3x3 matrix u^T Mkl u."""
    return np.array([[u @ F.Mkl[k][l] @ u for l in range(3)] for k in range(3)])


@pytest.fixture(params=[(o, n) for o in ORIENTATIONS for n in MESHES], ids=lambda p: f"{p[0]}-{p[1]}")
def rod(request):
    """(mesh, start a, direction d, rho A, L, mass field) of the straight RECT beam."""
    orientation, n = request.param
    mesh, _ = straight_beam(orientation, n)
    a, d, _ = ORIENTATIONS[orientation]
    return mesh, a, d, STEEL.rho * RECT.A, LENGTH, mesh.mass_field()


def test_mass_field_of_a_rod(rod):
    mesh, a, d, rhoA, L, F = rod
    x0 = mesh.x0
    assert F.m == pytest.approx(rhoA * L) and mesh.structural_mass() == pytest.approx(rhoA * L)
    assert np.allclose(F.s @ x0 / F.m, a + L / 2 * d)
    assert abs(sum(F.Mkl[k][k] for k in range(3)) + F.Mrot - mesh.mass()).max() < 1e-12 * abs(mesh.mass()).max()
    second = field_moments(F, x0)
    assert np.allclose(second, rod_second_moment(a, d, L, rhoA), rtol=1e-12, atol=0)
    if not a.any():  # the aligned rod from the origin: rho A L^3 / 3 about its end
        assert second[0, 0] == pytest.approx(rhoA * L**3 / 3)


def test_mass_field_of_rigid_fields(rod):
    """Rigid translation c and rigid rotation w (u_i = w x x_i, theta_i = w) integrate exactly."""
    mesh, a, d, rhoA, L, F = rod
    c, w = np.array([0.3, -1.1, 0.7]), np.array([0.4, 0.9, -0.5])
    u_c = np.tile(np.concatenate([c, np.zeros(3)]), mesh.n_nodes)
    u_w = np.concatenate([np.concatenate([np.cross(w, x), w]) for x in mesh.nodes])
    assert np.allclose(F.s @ u_c, F.m * c)
    assert np.allclose(field_moments(F, u_c), F.m * np.outer(c, c))
    S2 = rod_second_moment(a, d, L, rhoA)
    inertia = np.trace(S2) * np.eye(3) - S2  # integral rho A (r.r I - r r^T)
    assert np.trace(field_moments(F, u_w)) == pytest.approx(w @ inertia @ w, rel=1e-12)
    assert np.allclose(F.s @ u_w, np.cross(w, F.s @ mesh.x0))
    J0 = STEEL.rho * RECT.Ip * L * np.outer(d, d)
    assert np.allclose(F.J0, J0) and np.allclose(F.J1 @ u_w, J0 @ w)
    assert u_w @ F.Mrot @ u_w == pytest.approx(w @ J0 @ w)
    # linear twist theta(s) = kappa s d: integral rho Ip theta ds and integral rho Ip theta^2 ds
    kappa = 0.7
    arc = (mesh.nodes - a) @ d
    u_twist = np.concatenate([np.concatenate([np.zeros(3), kappa * s_i * d]) for s_i in arc])
    rhoIp = STEEL.rho * RECT.Ip
    assert np.allclose(F.J1 @ u_twist, rhoIp * kappa * L**2 / 2 * d)
    assert u_twist @ F.Mrot @ u_twist == pytest.approx(rhoIp * kappa**2 * L**3 / 3)


def test_centreline_shape_reproduces_rigid_rotation():
    L, w = 1.7, np.array([0.2, -0.3, 0.5])
    x1 = np.array([0.0, 0.0, 0.0])
    x2 = L * np.array([1.0, 0.0, 0.0])
    u = np.concatenate([np.cross(w, x1), w, np.cross(w, x2), w])
    xi = np.linspace(0, 1, 7)
    r = xi[:, None] * x2
    assert np.allclose(beam.centreline_shape(xi, L) @ u, np.cross(w, r))


# ----------------------------------------------------------------------------- stresses

def element_end_stress(mesh, u, element, end):
    S_sigma, S_tau, rows = mesh.stress_matrices()
    P = rows.shape[1] // 2
    r = rows[element, end * P:(end + 1) * P]
    return (S_sigma @ u)[r], (S_tau @ u)[r]


@pytest.mark.parametrize("orientation", ORIENTATIONS)
@pytest.mark.parametrize("n", MESHES)
def test_cantilever_root_bending_stress(orientation, n):
    """Root sigma = -/+ P L c / I (top fibre in compression for an upward tip load); tip free."""
    mesh, (ex, ey, ez) = straight_beam(orientation, n)
    P, L = 150.0, LENGTH
    y, z = RECT.points.T
    b, h = RECT.dims["b"], RECT.dims["h"]
    for direction, stress_per_PL, c, I in ((ey, -y / RECT.Iz, b / 2, RECT.Iz), (ez, -z / RECT.Iy, h / 2, RECT.Iy)):
        u = clamped_solve(mesh, nodal_load(mesh, TIP, force=P * direction))
        sigma, tau = element_end_stress(mesh, u, 0, 0)
        assert_vector(sigma, P * L * stress_per_PL)
        assert_zero(tau, P * L * c / I)
        assert np.abs(sigma).max() == pytest.approx(P * L * c / I)
        sigma_tip, _ = element_end_stress(mesh, u, n - 1, 1)
        assert_zero(sigma_tip, P * L * c / I)
        # continuity of the linear moment across the interior nodes
        for e in range(n - 1):
            assert_vector(element_end_stress(mesh, u, e, 1)[0], element_end_stress(mesh, u, e + 1, 0)[0])


@pytest.mark.parametrize("orientation", ORIENTATIONS)
def test_axial_stress_and_tube_torsion_shear(orientation):
    tube = make_section("tube", d=0.06, t=0.004)
    mesh, (ex, ey, ez) = straight_beam(orientation, 3, sec=tube)
    N, T = 2e4, 500.0
    u = clamped_solve(mesh, nodal_load(mesh, TIP, force=N * ex))
    for e in range(3):
        for end in (0, 1):
            sigma, tau = element_end_stress(mesh, u, e, end)
            assert_vector(sigma, np.full(len(sigma), N / tube.A))
            assert_zero(tau, N / tube.A)
    u = clamped_solve(mesh, nodal_load(mesh, TIP, moment=T * ex))
    sigma, tau = element_end_stress(mesh, u, 1, 0)
    assert_vector(tau, np.full(len(tau), T * 0.03 / tube.J))
    assert_zero(sigma, T * 0.03 / tube.J)


@pytest.mark.parametrize("orientation", ORIENTATIONS)
def test_von_mises_on_combined_load(orientation):
    """Tube under tension N, tip force P (along ey) and torque T: root maximum
    sqrt((N/A + P L r / I)^2 + 3 (T r / J)^2) at the fibre y = -r."""
    tube = make_section("tube", d=0.06, t=0.004)
    mesh, (ex, ey, ez) = straight_beam(orientation, 4, sec=tube)
    N, P, T, r = 2e4, 300.0, 500.0, 0.03
    u = clamped_solve(mesh, nodal_load(mesh, TIP, force=N * ex + P * ey, moment=T * ex))
    sigma, tau = element_end_stress(mesh, u, 0, 0)
    s_eq = kernels.von_mises(sigma, tau)
    hand = np.sqrt((N / tube.A + P * LENGTH * r / tube.Iz) ** 2 + 3 * (T * r / tube.J) ** 2)
    assert s_eq.max() == pytest.approx(hand, rel=1e-9)
    assert np.allclose(tube.points[np.argmax(s_eq)], [-r, 0.0])


# ----------------------------------------------------------------------------- mesh

def two_nodes(**overrides):
    args = dict(nodes=[[0, 0, 0], [1, 0, 0]], elements=[[0, 1]], sections=[RECT], materials=[STEEL],
                vrefs=[[0, 1, 0]])
    args.update(overrides)
    return args


@pytest.mark.parametrize("overrides, message", [
    (dict(nodes=[[0, 0, 0], [0, 0, 0]]), "element 0 \\[0, 1\\] has zero length"),
    (dict(elements=[[0, 2]]), "element 0: node indices \\[0, 2\\]"),
    (dict(elements=[[1, 1]]), "element 0 \\[1, 1\\] connects a node to itself"),
    (dict(nodes=[[0, 0, 0], [1, 0, 0], [2, 0, 0]], elements=[[0, 1], [1, 2], [2, 1]],
          sections=[RECT] * 3, materials=[STEEL] * 3, vrefs=[[0, 1, 0]] * 3),
     "element 2 \\[2, 1\\] duplicates element 1"),
    (dict(nodes=[[0, 0, 0], [1, np.nan, 0]]), "element 0 \\[0, 1\\]: non-finite"),
    (dict(vrefs=[[2, 0, 0]]), "element 0 \\[0, 1\\]: vref"),
    (dict(materials=[]), "materials has 0 entries for 1 elements"),
    (dict(nodes=[[0, 0, 0], [1, 0, 0], [2, 0, 0]]), "node 2 is not connected"),
])
def test_mesh_validation(overrides, message):
    with pytest.raises(ValueError, match=message):
        BeamMesh(**two_nodes(**overrides))


def test_refined_and_dofs():
    mesh = BeamMesh(**two_nodes()).refined(4)
    assert mesh.n_nodes == 5 and mesh.n_dof == 30 and len(mesh.elements) == 4
    assert mesh.structural_mass() == pytest.approx(STEEL.rho * RECT.A * 1.0)
    assert np.allclose(mesh.nodes[mesh.elements[:, 0], 0], [0, 0.25, 0.5, 0.75])
    assert list(range(30))[mesh.node_dofs(2)] == [12, 13, 14, 15, 16, 17]
    assert np.allclose(mesh.x0.reshape(5, 6)[:, 3:], 0) and np.allclose(mesh.x0.reshape(5, 6)[:, :3], mesh.nodes)


def test_assembly_of_500_elements():
    """A fine mesh assembles to the same beam: tip deflection P L³ / (3 E I) and the rigid
    translational mass ρ A L of the consistent mass matrix (its timing: benchmarks, not here)."""
    mesh, (ex, ey, ez) = straight_beam("inclined", 500)
    P, E, L = 150.0, STEEL.E, LENGTH
    u, _ = tip_response(mesh, nodal_load(mesh, TIP, force=P * ey))
    assert_vector(u, P * L**3 / (3 * E * RECT.Iz) * ey, rtol=1e-5)   # round-off: cond(K) grows like n⁴
    M = mesh.mass()
    for axis in range(3):
        rigid = np.zeros(mesh.n_dof)
        rigid[axis::6] = 1.0
        assert rigid @ (M @ rigid) == pytest.approx(STEEL.rho * RECT.A * L, rel=1e-10)
    S_sigma, S_tau, rows = mesh.stress_matrices()
    assert S_sigma.shape == S_tau.shape == (rows.size, mesh.n_dof) and rows.shape[0] == 500
