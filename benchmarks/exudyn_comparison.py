"""Side-by-side work-precision benchmark: flexmbs against Exudyn on the same FE model.

Model: flexible pendulum, steel beam L = 1 m, 20 mm x 10 mm rectangle (bending about
y in the swing plane x-z), N Euler-Bernoulli elements (default 8), pinned at x = 0 by a
revolute about the global y axis, released horizontal, gravity -9.81 m/s^2 along z, no
damping, simulated for 1 s.

Route to "the same FE model" in Exudyn (see docs/exudyn_comparison.md):
ObjectFFRFreducedOrder (Exudyn's FFRF body with modal coordinates, C++ terms, no
Python user functions) fed with OUR FE model: its constant FFRF matrices
(mass, inertia, centre of mass, mPhitTPsi, mPhitTPsiTilde, mXRefTildePsi,
mXRefTildePsiTilde, mPsiTildePsi, mPsiTildePsiTilde, reduced M and K) are computed
here from the inertia shape integrals of our beam mesh (flexmbs.invariants), i.e. the
exact integrals of the Hermite beam field, instead of Exudyn's nodal-mass
approximation (which assumes 3 translational DOFs per node).  With the basis
Phi = identity on the elastic DOFs ("exudyn-full") Exudyn integrates literally the
same 48 elastic coordinates as flexmbs (body frame clamped at the pin node); with
Phi = the k lowest clamped-at-pin eigenmodes ("exudyn-cms") it is Exudyn's usual
modally reduced body.  Gravity is applied as m g at the weighted mean of virtual mesh
nodes at the Gauss points (exact consistent load, including the deformation-dependent
gravity moment, which Exudyn's LoadMassProportional on this object leaves out).  Tip
positions are compared as GLOBAL positions of the tip material point.

Run (exudyn is a benchmark-only dependency, not in pyproject.toml):

    pip install exudyn==1.13.6
    PYTHONPATH=fmu_src python benchmarks/exudyn_comparison.py

Writes benchmarks/results/exudyn_comparison.{png,json,txt} and a cProfile of a
flexmbs step (benchmarks/results/exudyn_comparison_profile.txt); with another number of elements
than 8 the names end in _<N>el (exudyn_comparison_16el.txt, ...).
"""
import argparse
import cProfile
import io
import json
import pstats
import sys
import time
import warnings
from pathlib import Path

import numpy as np

try:
    sys.exudynFast = True          # Exudyn's documented 'fast' module (no range checks), if the CPU has AVX2
    import exudyn as exu
    import exudyn.itemInterface as eii
except ImportError:
    sys.exit("exudyn_comparison: the Python package 'exudyn' is not installed.\n"
             "It is a benchmark-only dependency (not in pyproject.toml): pip install exudyn==1.13.6")

from flexmbs.fe.beam import centreline_shape, transformation
from flexmbs.fe.mesh import BeamMesh, Material
from flexmbs.fe.sections import make_section
from flexmbs.integrator import GeneralizedAlpha, alpha_parameters
from flexmbs.invariants import compute_invariants, reduction_matrix
from flexmbs.compiled import kernels
from flexmbs.model import Model

warnings.filterwarnings('ignore', category=DeprecationWarning, module='exudyn')

RESULTS = Path(__file__).resolve().parent / 'results'
L, B, H = 1.0, 0.02, 0.01
E, G, RHO = 210e9, 81e9, 7850.0
GRAV = (0.0, 0.0, -9.81)
T_END = 1.0

EPS = np.zeros((3, 3, 3))
EPS[0, 1, 2] = EPS[1, 2, 0] = EPS[2, 0, 1] = 1.0
EPS[0, 2, 1] = EPS[2, 1, 0] = EPS[1, 0, 2] = -1.0


def skew(v):
    return np.array([[0.0, -v[2], v[1]], [v[2], 0.0, -v[0]], [-v[1], v[0], 0.0]])


def beam_mesh(n_el):
    x = np.linspace(0.0, L, n_el + 1)
    nodes = np.column_stack([x, np.zeros_like(x), np.zeros_like(x)])
    els = np.column_stack([np.arange(n_el), np.arange(1, n_el + 1)])
    sec = make_section('rectangle', b=B, h=H)
    mat = Material('steel', E, G, RHO)
    return BeamMesh(nodes, els, [sec] * n_el, [mat] * n_el, np.tile([0.0, 1.0, 0.0], (n_el, 1)))


# ================================================================================= flexmbs
class Ours:
    label = 'flexmbs'

    def __init__(self, mesh, rho_inf, tol):
        self.mesh, self.rho_inf, self.tol = mesh, rho_inf, tol
        m = Model(gravity=GRAV)
        self.body = m.add_flexible_body('beam', mesh, reference_node=0)
        m.add_revolute('pin', 'ground', 'beam', (0.0, 0.0, 0.0), (0.0, 1.0, 0.0))
        self.system, self.q0, self.qd0 = m.build()
        self.tip = mesh.n_nodes - 1
        self.tip_idx = self.body.node_elastic_idx(self.tip)
        self.dofs = f'n={self.system.n} + m={self.system.m} (N={self.system.N})'
        self.n_ode2 = self.system.n
        self.newton_per_step = self.jac_per_step = float('nan')
        # count Jacobian evaluations (= factorisations) without touching the engine: wrap the
        # bound method on this System instance only
        self.n_jac = 0
        evaluate = self.system.evaluate

        def counting_evaluate(*args, **kw):
            self.n_jac += 1
            return evaluate(*args, **kw)
        self.system.evaluate = counting_evaluate

    def stepper(self, h):
        return GeneralizedAlpha(self.system, self.q0, self.qd0, h=h, rho_inf=self.rho_inf, tol=self.tol)

    def run(self, h):
        """Wall time of stepper construction + consistent initial values + all steps; tip at T."""
        n = int(round(T_END / h))
        t0 = time.perf_counter()
        st = self.stepper(h).initialize()
        j0 = self.n_jac
        for _ in range(n):
            st.step()
        wall = time.perf_counter() - t0
        self.newton_per_step = st.newton_iterations / n
        self.jac_per_step = (self.n_jac - j0) / n
        q = st.q
        tip = q[self.body.R_idx] + kernels.rotation_homogeneous(q[self.body.p_idx]) @ (self.mesh.nodes[self.tip]
                                                                               + q[self.tip_idx])
        return wall, n, tip


# ================================================================================= Exudyn
def exudyn_ffrf_matrices(inv, Phi):
    """Constant ObjectFFRFreducedOrder matrices from our exact inertia shape integrals.

    Exudyn's matrices are M-weighted sums over nodes (e.g. mPsiTildePsiTilde = Psi~^T M Psi~);
    here each is the corresponding volume integral of the beam field u = u0 + S q with
    S = N B Phi (psi_j = column j of S):
      inertia            = int rho u0~^T u0~            = tr(P0) I - P0 (+ J0, twist rotary inertia)
      mPhitTPsi  (3,nm)  = int rho psi_j                = Sbar Phi
      mPhitTPsiTilde     = int rho psi_j~               = skew(Sbar Phi e_j) per block j
      mXRefTildePsi      = int rho u0~^T psi_j          (- J1 Phi, twist rotary coupling)
      mXRefTildePsiTilde = int rho u0~^T psi_j~         = (int u0.psi_j) I - int psi_j u0^T
      mPsiTildePsi       = int rho psi_i~^T psi_j       = -int psi_i x psi_j
      mPsiTildePsiTilde  = int rho psi_i~^T psi_j~      = (int psi_i.psi_j) I - int psi_j psi_i^T
    using a~^T b~ = (a.b) I - b a^T; all from h_kl = int rho S_k u0_l and S_kl = int rho S_k^T S_l.
    """
    nf = inv.nf
    nm = Phi.shape[1]
    I3 = np.eye(3)
    A = np.array([[Phi.T @ (inv.S[(3 * k + l) * nf:(3 * k + l + 1) * nf] @ Phi) for l in range(3)]
                  for k in range(3)])                          # A[k,l,i,j] = int S_k,i S_l,j
    hm = np.einsum('kln,nj->klj', inv.h, Phi)                 # hm[k,l,j] = int S_k,j u0_l
    Sb = inv.Sbar @ Phi
    trA = A[0, 0] + A[1, 1] + A[2, 2]
    trh = hm[0, 0] + hm[1, 1] + hm[2, 2]
    PtPt = np.einsum('rc,ij->irjc', I3, trA) - np.einsum('crij->irjc', A)
    PtP = -np.einsum('ast,stij->iaj', EPS, A)
    XtPt = np.einsum('rc,j->rjc', I3, trh) - np.einsum('rcj->rjc', hm)
    XtP = -np.einsum('ast,tsj->aj', EPS, hm) - inv.J1 @ Phi
    PhtPt = np.stack([skew(Sb[:, j]) for j in range(nm)], axis=1)
    return dict(mass=inv.m, inertia=np.trace(inv.P0) * I3 - inv.P0 + inv.J0, centerOfMass=inv.I1 / inv.m,
                mPsiTildePsi=PtP.reshape(3 * nm, nm), mPsiTildePsiTilde=PtPt.reshape(3 * nm, 3 * nm),
                mPhitTPsi=Sb, mPhitTPsiTilde=PhtPt.reshape(3, 3 * nm),
                mXRefTildePsi=XtP, mXRefTildePsiTilde=XtPt.reshape(3, 3 * nm),
                M=np.asarray(Phi.T @ (inv.Mff @ Phi)), K=np.asarray(Phi.T @ (inv.K @ Phi)))


def clamped_modes(inv, k):
    """k lowest eigenmodes of (K_ff, M_ff) (body frame clamped at the pin node), mass-normalised."""
    from scipy.linalg import eigh
    w2, V = eigh(inv.K.toarray(), inv.Mff.toarray())
    return V[:, :k], np.sqrt(np.abs(w2[:k])) / (2 * np.pi)


def gravity_points(mesh, n_gauss=2):
    """Material points and weights that reproduce the exact gravity load of the beam field.

    Gauss points of every element (2 per element integrate the cubic Hermite field exactly):
    body-frame reference positions x_g, weights w_g = rho A L_e W_g and the rows N(x_g) of the
    full FE vector (translation of the centreline point).  A force m g at the w-weighted mean
    of these points does the virtual work sum_g w_g g . dr(x_g) = int rho g . dr dV exactly,
    including the deformation-dependent part of the gravity moment.
    """
    xi, W = np.polynomial.legendre.leggauss(n_gauss)
    xi, W = 0.5 * (xi + 1.0), 0.5 * W
    pos, wts, rows = [], [], []
    for e, (n1, n2) in enumerate(mesh.elements):
        frame, Le = mesh.frames[e], mesh.lengths[e]
        rhoA = mesh.materials[e].rho * mesh.sections[e].A
        N = frame.T @ centreline_shape(xi, Le) @ transformation(frame)      # (G, 3, 12) body frame
        for g in range(n_gauss):
            pos.append(mesh.nodes[n1] + xi[g] * (mesh.nodes[n2] - mesh.nodes[n1]))
            wts.append(rhoA * Le * W[g])
            r = np.zeros((3, mesh.n_dof))
            r[:, mesh.element_dofs[e]] = N[g]
            rows.append(r)
    return np.array(pos), np.array(wts), np.concatenate(rows)


class Exudyn:
    def __init__(self, mesh, inv, Phi, label, rho_inf):
        self.label, self.rho_inf = label, rho_inf
        self.tip = mesh.n_nodes - 1
        nm = Phi.shape[1]
        d = exudyn_ffrf_matrices(inv, Phi)
        Bred, _ = reduction_matrix(mesh.n_dof, mesh.node_dofs(0))
        trans = np.arange(mesh.n_dof).reshape(-1, 6)[:, :3].ravel()
        BPhi = Bred @ Phi
        # Exudyn's "mesh nodes" are only rows of the mode basis (used by markers and outputs, the
        # inertia terms come from the matrices above): the FE nodes, then virtual nodes at the
        # Gauss points that carry the exact gravity load (see gravity_points).
        gpos, gw, grows = gravity_points(mesh)
        n_nodes = mesh.n_nodes
        mode_basis = np.vstack([np.asarray(BPhi[trans]), np.asarray(grows @ BPhi)])
        ref_pos = np.concatenate([mesh.nodes.ravel(), gpos.ravel()])
        S_g = np.asarray(grows @ BPhi).reshape(len(gw), 3, -1)
        self.gravity_check = max(abs(gw.sum() - inv.m) / inv.m, np.max(np.abs(gw @ gpos - inv.I1)),
                                 np.max(np.abs(np.einsum('g,gkj->kj', gw, S_g) - d['mPhitTPsi'])))
        if self.gravity_check > 1e-10:
            raise RuntimeError(f'gravity points do not reproduce m, I1, Sbar ({self.gravity_check:.2e})')

        self.SC = exu.SystemContainer()
        mbs = self.mbs = self.SC.AddSystem()
        nR = mbs.AddNode(eii.NodeRigidBodyEP(referenceCoordinates=[0, 0, 0, 1, 0, 0, 0], initialVelocities=[0] * 7))
        nG = mbs.AddNode(eii.NodeGenericODE2(numberOfODE2Coordinates=nm, referenceCoordinates=[0] * nm,
                                             initialCoordinates=[0] * nm, initialCoordinates_t=[0] * nm))
        Mc, Kc = exu.MatrixContainer(), exu.MatrixContainer()
        Mc.SetWithDenseMatrix(d['M'], useDenseMatrix=False)
        Kc.SetWithDenseMatrix(d['K'], useDenseMatrix=False)
        self.obj = mbs.AddObject(eii.ObjectFFRFreducedOrder(
            nodeNumbers=[nR, nG], massMatrixReduced=Mc, stiffnessMatrixReduced=Kc,
            modeBasis=mode_basis, referencePositions=ref_pos,
            mass=d['mass'], inertia=d['inertia'], centerOfMass=d['centerOfMass'],
            mPsiTildePsi=d['mPsiTildePsi'], mPsiTildePsiTilde=d['mPsiTildePsiTilde'],
            mPhitTPsi=d['mPhitTPsi'], mPhitTPsiTilde=d['mPhitTPsiTilde'],
            mXRefTildePsi=d['mXRefTildePsi'], mXRefTildePsiTilde=d['mXRefTildePsiTilde'],
            computeFFRFterms=True, visualization=eii.VObjectFFRFreducedOrder(show=False)))
        # gravity: m g at the mass-weighted mean of the Gauss points (exact, C++ only).  Exudyn's
        # LoadMassProportional on a MarkerBodyMass of this object uses the undeformed centre of mass
        # in the gravity moment (2.7e-5 m tip difference at t = 1 s, see docs/exudyn_comparison.md).
        m_grav = mbs.AddMarker(eii.MarkerSuperElementPosition(
            bodyNumber=self.obj, meshNodeNumbers=list(range(n_nodes, n_nodes + len(gw))),
            weightingFactors=list(gw / gw.sum())))
        mbs.AddLoad(eii.LoadForceVector(markerNumber=m_grav, loadVector=list(gw.sum() * np.array(GRAV))))
        # revolute about global y: the joint's z axis is the markers' y axis (Rx(-90 deg) maps e_z to e_y)
        Rx = np.array([[1.0, 0.0, 0.0], [0.0, 0.0, 1.0], [0.0, -1.0, 0.0]])
        HT = np.eye(4)
        HT[:3, :3] = Rx
        ground = mbs.AddObject(eii.ObjectGround())
        mG = mbs.AddMarker(eii.MarkerBodyRigid(bodyNumber=ground, localHT=HT))
        mB = mbs.AddMarker(eii.MarkerNodeRigid(nodeNumber=nR, localHT=HT))   # frame node = pin node
        mbs.AddObject(eii.ObjectJointRevoluteZ(markerNumbers=[mG, mB]))
        mbs.Assemble()
        self.n_ode2, self.n_ae = mbs.systemData.ODE2Size(), mbs.systemData.AEsize()
        self.dofs = f'ODE2={self.n_ode2} + AE={self.n_ae} (N={self.n_ode2 + self.n_ae})'
        self.newton_per_step = float('nan')

    def settings(self, h):
        s = exu.SimulationSettings()
        ti = s.timeIntegration
        ti.numberOfSteps, ti.endTime, ti.verboseMode = int(round(T_END / h)), T_END, 0
        ti.adaptiveStep = False                                 # fixed step size h
        ti.generalizedAlpha.spectralRadius = self.rho_inf
        ti.generalizedAlpha.useNewmark = False                  # generalized-alpha, not Newmark
        ti.generalizedAlpha.useIndex2Constraints = False        # Exudyn default: index-3 constraints
        ti.generalizedAlpha.computeInitialAccelerations = True
        s.solution.file.write = False                           # no solution file
        s.solution.sensors.active = False
        s.show.computationTime = False
        s.show.statistics = False
        return s

    def run(self, h):
        """Wall time of SolveDynamic (solver initialisation + all steps, no output); tip at T."""
        s = self.settings(h)
        t0 = time.perf_counter()
        self.mbs.SolveDynamic(s)
        wall = time.perf_counter() - t0
        n = int(round(T_END / h))
        it = self.mbs.sys['dynamicSolver'].it
        self.newton_per_step = it.newtonStepsCount / n
        self.jac_per_step = it.newtonJacobiCount / n
        tip = np.array(self.mbs.GetObjectOutputSuperElement(self.obj, exu.OutputVariableType.Position,
                                                            meshNodeNumber=self.tip))
        return wall, n, tip


# ================================================================================= benchmark
def measure(codes, hs, repeats):
    """Median wall time per (code, h); repeats interleaved over codes and h, so that the load of
    other processes on the machine hits all codes alike."""
    walls, info = {}, {}
    for rep in range(repeats):
        for code in codes:
            for h in hs:
                wall, n, tip = code.run(h)
                walls.setdefault((code.label, h), []).append(wall)
                info[(code.label, h)] = (n, tip, code.newton_per_step, getattr(code, 'jac_per_step', None))
        print(f'  repeat {rep + 1}/{repeats} done', flush=True)
    rows = []
    for code in codes:
        for h in hs:
            w = walls[(code.label, h)]
            n, tip, nit, njac = info[(code.label, h)]
            rows.append(dict(code=code.label, h=h, steps=n, dofs=code.dofs, wall=float(np.median(w)), walls=w,
                             per_step_us=float(np.median(w)) / n * 1e6, tip=tip.tolist(), newton_per_step=nit,
                             jac_per_step=nit if njac is None else njac))
    return rows


def time_at_error(rows, err):
    """log-log interpolation of wall time at a given error (None outside the measured range)."""
    e = np.array([r['err'] for r in rows])
    t = np.array([r['wall'] for r in rows])
    ok = e > 0
    e, t = e[ok], t[ok]
    if len(e) < 2 or not (e.min() <= err <= e.max()):
        return None
    order = np.argsort(e)
    return float(np.exp(np.interp(np.log(err), np.log(e[order]), np.log(t[order]))))


def profile_ours(ours, h, n_steps, top=18):
    st = ours.stepper(h).initialize()
    for _ in range(20):
        st.step()                                               # first steps build the patterns
    pr = cProfile.Profile()
    pr.enable()
    for _ in range(n_steps):
        st.step()
    pr.disable()
    out = io.StringIO()
    ps = pstats.Stats(pr, stream=out)
    total = ps.total_tt
    ps.sort_stats('tottime').print_stats(top)
    ps.sort_stats('cumulative').print_stats(top)
    return out.getvalue(), total / n_steps, st.newton_iterations / (n_steps + 20)


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.split('\n')[0])
    ap.add_argument('--elements', type=int, default=8)
    ap.add_argument('--steps', default='4e-3,2e-3,1e-3,5e-4,2.5e-4', help='step sizes h [s]')
    ap.add_argument('--h-ref', type=float, default=6.25e-5, help='step size of each code\'s reference run')
    ap.add_argument('--repeats', type=int, default=3)
    ap.add_argument('--modes', type=int, default=10, help='eigenmodes of the reduced Exudyn body (0: skip)')
    ap.add_argument('--rho-inf', type=float, default=0.8)
    ap.add_argument('--tol', type=float, default=1e-10, help='flexmbs Newton tolerance')
    ap.add_argument('--profile-steps', type=int, default=300)
    a = ap.parse_args(argv)
    hs = [float(x) for x in a.steps.split(',')]
    RESULTS.mkdir(parents=True, exist_ok=True)
    stem = 'exudyn_comparison' + ('' if a.elements == 8 else f'_{a.elements}el')

    mesh = beam_mesh(a.elements)
    inv = compute_invariants(mesh, 0)
    ours = Ours(mesh, a.rho_inf, a.tol)
    codes = [ours, Exudyn(mesh, inv, np.eye(inv.nf), 'exudyn-full', a.rho_inf)]
    if a.modes:
        Phi, freqs = clamped_modes(inv, a.modes)
        codes.append(Exudyn(mesh, inv, Phi, f'exudyn-cms{a.modes}', a.rho_inf))
    am, af, gam, bet = alpha_parameters(a.rho_inf)
    import flexmbs
    print(f'flexmbs from {Path(flexmbs.__file__).parent}; Exudyn {exu.GetVersionString()}; flexible pendulum, {a.elements} elements, '
          f'nf = {inv.nf} elastic DOFs, T = {T_END} s, rho_inf = {a.rho_inf} '
          f'(alpha_m={am:.4f}, alpha_f={af:.4f}, gamma={gam:.4f}, beta={bet:.4f})')
    if a.modes:
        print(f'exudyn-cms{a.modes}: clamped-at-pin modes {np.round(freqs, 1).tolist()} Hz')

    refs = {}
    for code in codes:
        print(f'{code.label}: {code.dofs}; reference run h = {a.h_ref:g} s', flush=True)
        refs[code.label] = code.run(a.h_ref)[2]
    rows = measure(codes, hs, a.repeats)
    for r in rows:
        r['err'] = float(np.linalg.norm(np.array(r['tip']) - refs[r['code']]))
    for r in rows:
        r['err_vs_flexmbs_ref'] = float(np.linalg.norm(np.array(r['tip']) - refs['flexmbs']))

    # ------------------------------------------------------------------ table
    lines = [f'reference tip positions (global, t = {T_END} s, h_ref = {a.h_ref:g} s):']
    for k, v in refs.items():
        lines.append(f'  {k:14s} [{v[0]:+.10f}, {v[1]:+.10f}, {v[2]:+.10f}]  '
                     f'|diff to flexmbs| = {np.linalg.norm(v - refs["flexmbs"]):.2e} m')
    lines.append('')
    hdr = (f'{"code":14s} {"h [s]":>8s} {"steps":>6s} {"DOFs":>26s} {"wall [s]":>9s} {"per step":>10s} '
           f'{"Newton/step":>11s} {"Jac/step":>8s} {"err own ref":>11s} {"err vs flexmbs ref":>18s}')
    lines += [hdr, '-' * len(hdr)]
    for r in rows:
        lines.append(f'{r["code"]:14s} {r["h"]:8.2e} {r["steps"]:6d} {r["dofs"]:>26s} {r["wall"]:9.3f} '
                     f'{r["per_step_us"]:8.0f}us {r["newton_per_step"]:11.2f} {r["jac_per_step"]:8.2f} {r["err"]:11.2e} '
                     f'{r["err_vs_flexmbs_ref"]:18.2e}')
    lines.append('')
    by = {c.label: [r for r in rows if r['code'] == c.label] for c in codes}
    lines.append('speed ratio at equal accuracy (wall time of flexmbs / wall time of Exudyn, '
                 'log-log interpolation of time vs own-reference error):')
    for r in by['flexmbs']:
        parts = []
        for c in codes[1:]:
            te = time_at_error(by[c.label], r['err'])
            parts.append(f'{c.label}: ' + ('outside range' if te is None else f'{r["wall"] / te:.2f}x'))
        lines.append(f'  at err = {r["err"]:.2e} m (flexmbs h = {r["h"]:.2e}): ' + ', '.join(parts))
    for c in codes[1:]:
        lines.append(f'wall-time (= per-step cost) ratio flexmbs / {c.label} at equal h, and error ratio: '
                     + ', '.join(f'h={r["h"]:.2e}: {r["wall"] / e["wall"]:.2f} (err {r["err"] / e["err"]:.2f})'
                                 for r, e in zip(by['flexmbs'], by[c.label])))
    lines.append('(the error is not monotone in h: the tip error is a phase error of the elastic vibration and '
                 'changes sign near h = 1e-3 in both codes, so equal h is equal accuracy here)')
    prof, step_s, nit = profile_ours(ours, 1e-3, a.profile_steps)
    (RESULTS / f'{stem}_profile.txt').write_text(prof)
    lines.append(f'\nflexmbs cProfile, h = 1e-3, {a.profile_steps} steps: {step_s * 1e6:.0f} us/step under the '
                 f'profiler, {nit:.2f} Newton iterations/step; top functions by own time:')
    body = prof.split('\n')
    start = next(i for i, s in enumerate(body) if s.strip().startswith('ncalls'))
    lines += ['  ' + s for s in body[start:start + 16] if s.strip()]
    text = '\n'.join(lines)
    print('\n' + text)
    (RESULTS / f'{stem}.txt').write_text(text + '\n')
    (RESULTS / f'{stem}.json').write_text(json.dumps(
        dict(rows=rows, refs={k: v.tolist() for k, v in refs.items()}, args=vars(a),
             exudyn=exu.GetVersionString()), indent=1))

    # ------------------------------------------------------------------ plot
    import matplotlib
    matplotlib.use('Agg')
    import matplotlib.pyplot as plt
    fig, ax = plt.subplots(figsize=(6.5, 4.8))
    for c, mk in zip(codes, 'os^'):
        rr = by[c.label]
        ax.loglog([r['err'] for r in rr], [r['wall'] for r in rr], mk + '-', label=f'{c.label} ({c.dofs})')
        for r in rr:
            ax.annotate(f'{r["h"]:.1e}', (r['err'], r['wall']), fontsize=6, textcoords='offset points',
                        xytext=(3, 3))
    ax.set_xlabel('global tip position error at t = 1 s vs own h_ref run [m]')
    ax.set_ylabel('wall time for 1 s (median of %d) [s]' % a.repeats)
    ax.set_title(f'Flexible pendulum, {a.elements} beam elements, rho_inf = {a.rho_inf}')
    ax.grid(True, which='both', alpha=0.3)
    ax.legend(fontsize=7)
    fig.tight_layout()
    fig.savefig(RESULTS / f'{stem}.png', dpi=130)
    print(f'\nwrote {RESULTS / stem}.png, .txt, .json, _profile.txt')


if __name__ == '__main__':
    main()
