"""The assembled DAE: residual of eq. (1) and its sparse Jacobians.

Unknowns of a time step are z = [q̈, λ].  The residual is

    F(z; q, q̇, t) = [ Σ_bodies r_b + Σ_forces (−Q) + Φ_qᵀ λ ;  Φ̈ + 2α_B Φ̇ + β_B² Φ ]

and its partials are assembled as three sparse matrices with fixed patterns:
J_q = ∂F/∂q, J_q̇ = ∂F/∂q̇ and J_z = ∂F/∂z.  The generalized-α iteration matrix is
S = J_z + γ' J_q̇ + β' J_q (with the q̈-columns of J_q, J_q̇).  Patterns are recorded on
the first evaluation; later evaluations only produce data arrays, which
`kernels.weighted_scatter` sums into the data of a precomputed CSC structure (or a dense
matrix) in one pass.

F itself is one kernel call, `kernels.system_residual`, on tables packed once at build: the bodies
(`bodies.BodySet`), the markers (`markers.MarkerSet`), the joint equations (`joints.ConstraintSet`) and the
applied forces (`forces.ForceTables`); the time functions are evaluated in Python, once per t.  An
evaluation with the Jacobian computes the bodies' part of F with their partials (`kernels.bodies_jacobian`,
the same `body_terms`), the rest by the same `system_residual` call on a table of no bodies, then the
partials of the other parts.
"""
import numpy as np
import scipy.sparse as sp

from .compiled import kernels
from .bodies import BodySet, common_state
from .forces import ForceTables
from .joints import ConstraintSet
from .markers import MarkerSet

KINDS = ('q', 'qd', 'z')


class _Triplets:
    """COO data for the three Jacobians.  The first pass records the index arrays; later
    passes write each block into its fixed slice of a preallocated data array."""

    def __init__(self):
        self.frozen = False
        self.rows = {k: [] for k in KINDS}
        self.cols = {k: [] for k in KINDS}
        self.data = {k: [] for k in KINDS}
        self._cursor = dict.fromkeys(KINDS, 0)

    def start(self):
        self._cursor = dict.fromkeys(KINDS, 0)

    def slot(self, kind, rows, cols):
        """The data array this pass of the entries (rows[i], cols[i]), to be filled by the caller:
        a view into the frozen data, or a new array recorded with its indices."""
        if self.frozen:
            c = self._cursor[kind]
            self._cursor[kind] = c + len(rows)
            return self.data[kind][c:c + len(rows)]
        self.rows[kind].append(np.asarray(rows))
        self.cols[kind].append(np.asarray(cols))
        self.data[kind].append(np.zeros(len(rows)))
        return self.data[kind][-1]

    def add(self, kind, rows, cols, block):
        """Dense block on rows × cols, or (1-D block) entries at (rows[i], cols[i])."""
        if self.frozen:
            c = self._cursor[kind]
            self._cursor[kind] = c + block.size
            self.data[kind][c:c + block.size] = block.ravel()
            return
        block = np.asarray(block)
        if block.ndim == 2:
            r, c = np.meshgrid(rows, cols, indexing='ij')
            self.rows[kind].append(r.ravel())
            self.cols[kind].append(c.ravel())
        else:
            self.rows[kind].append(np.asarray(rows))
            self.cols[kind].append(np.asarray(cols))
        self.data[kind].append(block.ravel())

    def freeze(self):
        for k in KINDS:
            cat = lambda x, dt: np.concatenate(x).astype(dt) if x else np.zeros(0, dt)
            self.rows[k], self.cols[k] = cat(self.rows[k], np.int64), cat(self.cols[k], np.int64)
            self.data[k] = cat(self.data[k], float)
        self.frozen = True

    def values(self, kind):
        return self.data[kind]


class System:
    """Bodies, markers, joints and forces; evaluates F and its Jacobians at (t, q, q̇, z)."""

    def __init__(self, bodies, markers, joints, forces, baumgarte=(10.0, 10.0)):
        self.bodies, self.markers, self.joints, self.forces = bodies, markers, joints, forces
        self.n = sum(b.n for b in bodies)
        self.markerset = MarkerSet(markers, self.n)
        self.constraints = ConstraintSet([e for j in joints for e in j.equations], self.markerset, self.n, bodies)
        for f in forces:
            f.bind(self.markerset)
        self.force_tables = ForceTables(forces, self.markerset)
        self.m = self.constraints.m
        self.N = self.n + self.m
        self.alpha_B, self.beta_B = (float(c) for c in baumgarte)
        self.bodyset = BodySet(bodies)
        bs, ms, cs = self.bodyset, self.markerset, self.constraints
        markers_terms = (ms.R_idx, ms.p_idx, ms.e_idx, ms.delta, ms.y0, ms.L, ms.valid, ms.cols, cs.eq, cs.a, cs.b)
        constraint_rows = (cs.p_idx, cs.force_rows)
        self._residual_tables = {False: ((bs.floats, bs.indices, bs.table) + markers_terms, constraint_rows),
                                 # with the Jacobian `bodies_jacobian` adds the bodies' part: a table of no bodies
                                 True: ((bs.floats, bs.indices, bs.table[:0]) + markers_terms, constraint_rows)}
        self._trip = _Triplets()
        self._structure = None

    # ----------------------------------------------------------------------------- evaluation
    def jets(self, q, qd, qdd):
        return self.markerset.jets(q, qd, qdd)

    def residual(self, t, q, qd, z):
        """F(z; q, q̇, t) only (used for complex-step and finite-difference checks)."""
        return self._evaluate(t, q, qd, z, jacobian=False)

    def evaluate(self, t, q, qd, z):
        """F and the Jacobian data; call `iteration_matrix` / `jq_times` afterwards."""
        return self._evaluate(t, q, qd, z, jacobian=True)

    def _evaluate(self, t, q, qd, z, jacobian):
        n = self.n
        q, qd, qdd = common_state(q, qd, z[:n])
        dt = q.dtype
        lam = np.ascontiguousarray(z[n:], dtype=dt)
        F = np.zeros(self.N, dtype=dt)
        if jacobian:
            self._trip.start()
            self.bodyset.jacobian(q, qd, qdd, F, *(self._trip.slot(kind, *self.bodyset.pattern) for kind in KINDS))
        kernels.system_residual(q, qd, qdd, lam, *self._kernel_tables(t, jacobian), F)
        if jacobian:
            self._jacobian(t, q, qd, qdd, lam)
        else:
            self.bodyset.add_geometric_forces(q, F)
        return F

    def _kernel_tables(self, t, jacobian):
        bodies_markers_terms, constraint_rows = self._residual_tables[jacobian]
        return (*bodies_markers_terms, *self.constraints.coefficients(t), *constraint_rows, self.alpha_B,
                self.beta_B, *self.force_tables.at(t))

    def residual_tables(self, t):
        """The arguments of `kernels.system_residual` between the state (q, q̇, q̈, λ) and F at time t, for the
        compiled Newton iterations (`kernels.modified_newton`); None if a body has geometric stiffening, whose
        forces the kernel leaves out (`residual` adds them)."""
        return None if self.bodyset.geometric_stiffening else self._kernel_tables(t, False)

    def _jacobian(self, t, q, qd, qdd, lam):
        """The Jacobian data of the markers' forces and of the constraints at (t, q, q̇, q̈, λ) into the triplets,
        after the bodies' (patterns recorded on the first call)."""
        trip = self._trip
        jets = self.jets(q, qd, qdd)
        ms = self.markerset
        for f in self.forces:
            Jq, Jqd = f.jacobian(t, jets, ms, q, qd)
            trip.add('q', f.idx, f.idx, Jq)
            if Jqd is not None:
                trip.add('qd', f.idx, f.idx, Jqd)
        self.constraints.jacobian_values(t, jets, ms, q, qd, qdd, lam, self.alpha_B, self.beta_B, trip.add)
        if not trip.frozen:
            trip.freeze()
            self._build_structure()

    # ----------------------------------------------------------------------------- matrices
    def _build_structure(self):
        trip, N = self._trip, self.N
        keys_all = np.concatenate([trip.rows[k] * N + trip.cols[k] for k in KINDS])
        uniq, pos = np.unique(keys_all, return_inverse=True)
        rows, cols = uniq // N, uniq % N
        order = np.lexsort((rows, cols))                 # CSC: by column, then row
        csc_pos = np.empty_like(order)
        csc_pos[order] = np.arange(len(order))
        indptr = np.concatenate([[0], np.cumsum(np.bincount(cols, minlength=N))])
        # dense S column-major (Fortran order), as LAPACK's getrf factors it in place without a copy
        column_major = np.concatenate([trip.cols[k] * N + trip.rows[k] for k in KINDS])
        self._structure = dict(pos=csc_pos[pos], indices=rows[order], indptr=indptr, nnz=len(uniq),
                               flat=column_major)

    def iteration_matrix(self, beta_p, gamma_p, dense=False):
        """S = J_z + γ' J_q̇ + β' J_q from the last `evaluate`: dense (Fortran-ordered) or CSC."""
        trip, st = self._trip, self._structure
        data = np.zeros(self.N * self.N if dense else st['nnz'])
        kernels.weighted_scatter(data, st['flat'] if dense else st['pos'], trip.values('q'), trip.values('qd'),
                                 trip.values('z'), float(beta_p), float(gamma_p))
        if dense:
            return data.reshape((self.N, self.N), order='F')
        return sp.csc_matrix((data, st['indices'], st['indptr']), shape=(self.N, self.N))

    def state_jacobian_times(self, dq, dqd):
        """J_q ∇q + J_q̇ ∇q̇ for k tangent rows (k × n each) at once, one sparse product -> (k × N); the CSR
        matrix [J_q J_q̇] is built once, later evaluations only rewrite its data."""
        trip, st = self._trip, self._structure
        if 'state' not in st:
            keys = np.concatenate([trip.rows['q'] * (2 * self.n) + trip.cols['q'],
                                   trip.rows['qd'] * (2 * self.n) + self.n + trip.cols['qd']])
            uniq, pos = np.unique(keys, return_inverse=True)
            rows = uniq // (2 * self.n)
            indptr = np.concatenate([[0], np.cumsum(np.bincount(rows, minlength=self.N))])
            st['state'] = dict(pos=pos, matrix=sp.csr_matrix((np.zeros(len(uniq)), uniq % (2 * self.n), indptr),
                                                             shape=(self.N, 2 * self.n)))
        s = st['state']
        J = s['matrix']
        J.data[:] = 0.0
        kernels.weighted_scatter(J.data, s['pos'], trip.values('q'), trip.values('qd'), np.zeros(0), 1.0, 1.0)
        return (J @ np.hstack([dq, dqd]).T).T

    def jacobian_dense(self, kind):
        """Dense J_kind from the last `evaluate` (tests and diagnostics)."""
        trip = self._trip
        ncol = self.N if kind == 'z' else self.n
        J = np.zeros(self.N * ncol)
        kernels.scatter_add(J, trip.rows[kind] * ncol + trip.cols[kind], trip.values(kind))
        return J.reshape(self.N, ncol)
