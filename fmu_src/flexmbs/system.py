"""The assembled DAE: residual of eq. (1) and its sparse Jacobians.

Unknowns of a time step are z = [q̈, λ].  The residual is

    F(z; q, q̇, t) = [ Σ_bodies r_b + Σ_forces (−Q) + Φ_qᵀ λ ;  Φ̈ + 2α_B Φ̇ + β_B² Φ ]

and its partials are assembled as three sparse matrices with fixed patterns:
J_q = ∂F/∂q, J_q̇ = ∂F/∂q̇ and J_z = ∂F/∂z.  The generalized-α iteration matrix is
S = J_z + γ' J_q̇ + β' J_q (with the q̈-columns of J_q, J_q̇).  The patterns are those of the parts (bodies,
applied forces, joints, in this order), fixed at build; an evaluation only writes the data arrays, which
`kernels.weighted_scatter` sums into the data of a precomputed CSC structure (or a dense matrix) in one pass.

F and the Jacobian data are two kernel calls, the bodies' (`kernels.bodies_residual` or
`kernels.bodies_jacobian`) and the rest (`kernels.joints_and_forces`), on the typed records packed once at
build: the bodies (`bodies.BodySet`), the markers (`markers.MarkerSet`), the joint equations
(`joints.ConstraintSet`) and the applied forces (`forces.ForceTables`); the time functions are evaluated in
Python into the records, once per t.  Geometric stiffening is added afterwards, in numpy
(`BodySet.add_geometric_forces`).
"""
import numpy as np
import scipy.sparse as sp

from .compiled import kernels
from .bodies import BodySet, common_state
from .forces import ForceTables
from .joints import ConstraintSet
from .markers import MarkerSet

KINDS = ('q', 'qd', 'z')


class System:
    """Bodies, markers, joints and forces; evaluates F and its Jacobians at (t, q, q̇, z)."""

    def __init__(self, bodies, markers, joints, forces, baumgarte=(10.0, 10.0)):
        self.bodies, self.markers, self.joints, self.forces = bodies, markers, joints, forces
        self.n = sum(b.n for b in bodies)
        self.alpha_B, self.beta_B = (float(c) for c in baumgarte)
        self.markerset = MarkerSet(markers, self.n)
        self.constraints = ConstraintSet([e for j in joints for e in j.equations], self.markerset, self.n, bodies,
                                         (self.alpha_B, self.beta_B))
        for f in forces:
            f.bind(self.markerset)
        self.force_tables = ForceTables(forces, self.markerset)
        self.m = self.constraints.m
        self.N = self.n + self.m
        self.bodyset = BodySet(bodies)
        parts = {'bodies': dict.fromkeys(KINDS, self.bodyset.pattern), 'forces': self.force_tables.pattern,
                 'joints': self.constraints.pattern}
        #: (rows, cols) of the Jacobian data per kind, the parts one after the other
        self.pattern, self._data, views = {}, {}, {}
        for kind in KINDS:
            blocks = [(part, pattern[kind]) for part, pattern in parts.items() if kind in pattern]
            self.pattern[kind] = tuple(np.concatenate([b[i] for _, b in blocks]).astype(np.int64) for i in (0, 1))
            self._data[kind] = np.zeros(len(self.pattern[kind][0]))
            start = 0
            for part, (rows, _) in blocks:
                views[f'{part}_{kind}'] = self._data[kind][start:start + len(rows)]
                start += len(rows)
        self._jacobian = kernels.pack(kernels.Jacobian, np.float64, **views)
        self._no_jacobian = {}
        self._build_structure()

    # ----------------------------------------------------------------------------- evaluation
    def jets(self, q, qd, qdd):
        return self.markerset.jets(q, qd, qdd)

    def residual(self, t, q, qd, z):
        """F(z; q, q̇, t) only (used for complex-step and finite-difference checks)."""
        return self._evaluate(t, q, qd, z, jacobian=False)

    def evaluate(self, t, q, qd, z):
        """F and the Jacobian data (float64); call `iteration_matrix` / `jq_times` afterwards."""
        return self._evaluate(t, q, qd, z, jacobian=True)

    def _evaluate(self, t, q, qd, z, jacobian):
        n = self.n
        q, qd, qdd = common_state(q, qd, z[:n])
        dt = q.dtype
        lam = np.ascontiguousarray(z[n:], dtype=dt)
        F = np.zeros(self.N, dtype=dt)
        if jacobian:
            record = self._jacobian
        else:
            record = self._no_jacobian.get(dt)
            if record is None:
                record = self._no_jacobian[dt] = kernels.no_jacobian(dt)
        bodies, markers, joints, forces = self.records(t)
        if jacobian:
            kernels.bodies_jacobian(q, qd, qdd, bodies, F, record.bodies_q, record.bodies_qd, record.bodies_z)
        else:
            kernels.bodies_residual(q, qd, qdd, bodies, F)
        kernels.joints_and_forces(q, qd, qdd, lam, markers, joints, forces, F, record)
        if jacobian:
            self.bodyset.add_geometric_stiffness(q, F, self._data['q'])
        else:
            self.bodyset.add_geometric_forces(q, F)
        return F

    def records(self, t):
        """The records (bodies, markers, joints, forces) of the kernels at time t."""
        return self.bodyset.record, self.markerset.record, self.constraints.at(t), self.force_tables.at(t)

    def residual_records(self, t):
        """`records(t)` for the compiled Newton iterations (`kernels.modified_newton`); None if a body has
        geometric stiffening, whose forces the kernels leave out (`residual` adds them)."""
        return None if self.bodyset.geometric_stiffening else self.records(t)

    # ----------------------------------------------------------------------------- matrices
    def _build_structure(self):
        pattern, N = self.pattern, self.N
        keys_all = np.concatenate([pattern[k][0] * N + pattern[k][1] for k in KINDS])
        uniq, pos = np.unique(keys_all, return_inverse=True)
        rows, cols = uniq // N, uniq % N
        order = np.lexsort((rows, cols))                 # CSC: by column, then row
        csc_pos = np.empty_like(order)
        csc_pos[order] = np.arange(len(order))
        indptr = np.concatenate([[0], np.cumsum(np.bincount(cols, minlength=N))])
        # dense S column-major (Fortran order), as LAPACK's getrf factors it in place without a copy
        column_major = np.concatenate([pattern[k][1] * N + pattern[k][0] for k in KINDS])
        self._structure = dict(pos=csc_pos[pos], indices=rows[order], indptr=indptr, nnz=len(uniq),
                               flat=column_major)

    def iteration_matrix(self, beta_p, gamma_p, dense=False):
        """S = J_z + γ' J_q̇ + β' J_q from the last `evaluate`: dense (Fortran-ordered) or CSC."""
        st, values = self._structure, self._data
        data = np.zeros(self.N * self.N if dense else st['nnz'])
        kernels.weighted_scatter(data, st['flat'] if dense else st['pos'], values['q'], values['qd'], values['z'],
                                 float(beta_p), float(gamma_p))
        if dense:
            return data.reshape((self.N, self.N), order='F')
        return sp.csc_matrix((data, st['indices'], st['indptr']), shape=(self.N, self.N))

    def state_jacobian_times(self, dq, dqd):
        """J_q ∇q + J_q̇ ∇q̇ for k tangent rows (k × n each) at once, one sparse product -> (k × N); the CSR
        matrix [J_q J_q̇] is built once, later evaluations only rewrite its data."""
        pattern, st = self.pattern, self._structure
        if 'state' not in st:
            keys = np.concatenate([pattern['q'][0] * (2 * self.n) + pattern['q'][1],
                                   pattern['qd'][0] * (2 * self.n) + self.n + pattern['qd'][1]])
            uniq, pos = np.unique(keys, return_inverse=True)
            rows = uniq // (2 * self.n)
            indptr = np.concatenate([[0], np.cumsum(np.bincount(rows, minlength=self.N))])
            st['state'] = dict(pos=pos, matrix=sp.csr_matrix((np.zeros(len(uniq)), uniq % (2 * self.n), indptr),
                                                             shape=(self.N, 2 * self.n)))
        s = st['state']
        J = s['matrix']
        J.data[:] = 0.0
        kernels.weighted_scatter(J.data, s['pos'], self._data['q'], self._data['qd'], np.zeros(0), 1.0, 1.0)
        return (J @ np.hstack([dq, dqd]).T).T

    def jacobian_dense(self, kind):
        """Dense J_kind from the last `evaluate` (tests and diagnostics)."""
        rows, cols = self.pattern[kind]
        ncol = self.N if kind == 'z' else self.n
        J = np.zeros(self.N * ncol)
        kernels.scatter_add(J, rows * ncol + cols, self._data[kind])
        return J.reshape(self.N, ncol)
