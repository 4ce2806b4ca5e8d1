"""Co-simulation stepper of a scene: the mechanism as a slave, without FMI.

`MechanismStepper(scene, design, seeds)` builds the scene, its design partials and a
generalized-α stepper with direct-differentiation tangents.  A master calls
`set_inputs(force, force_tangent, F_x, F_v, F_x_tangent, F_v_tangent, rate, rate_tangent)` and then
`do_step(t, H)`, which runs n = ⌈H/h⌉ substeps of h' = H/n.  F_x = ∂F/∂x_in,
F_v = ∂F/∂v_in are the interface Jacobian of the force source's last step of length H
(the hydraulic cylinder's dforce_dstroke, dforce_dvelocity): a perturbation a + bτ of
its stroke path changes F by F_x a + F_v b, so a spring–damper has K = F_x,
D = F_v − H F_x.  During the step the input actuator carries the linear force law
(stabilised coupling; F_x = F_v = 0 and ρ = 0 give the plain zero-order hold)

    F(t) = F_in + ρ (t − t_n) + K (x(t) − x_n) + D (v(t) − v_n),   x = ℓ − ℓ_r,  v = ℓ̇

about the stroke x_n and velocity v_n at the start of the step (ℓ_r = retracted
length, the actuator's `free_length`); ρ [N/s] is the force source's drift that the law does not
predict (the valve-driven pressure change: the master's correction passes set it, driver/master.py),
a ramp in time, so that every substep sees the force of its own time.  With the scene's own
spring–damper k_s, c_s, ℓ0 the actuator gets k = k_s − K, c = c_s − D and, at the end t of a substep,
the external part

    u(t) = F_in + ρ (t − t_n) + K (ℓ0 − ℓ_n) − D v_n

so that the implicit integrator treats K, D exactly.  K and D depend on the design
(the force source's state does), so their tangents ∇K = ∇F_x, ∇D = ∇F_v − H ∇F_x
are inputs too, and the engine's pseudo-load −∇F ∂ℓ/∂q takes

    ∇u = ∇F_in + ∇ρ (t − t_n) + ∇K (ℓ0 − ℓ_n) − K ∇ℓ_n − ∇D v_n − D ∇v_n,   ∇k = −∇K,   ∇c = −∇D:

the tangents are the derivatives of the coupled scheme as it runs, gains included.

Responses accumulated over the substeps, with tangents (k directions):
KS of every element of every flexible body on g = σ_eq/σ_lim (integral form,
weights h', see responses.py), current peak equivalent stress per element, the
structural mass (constant) and the scene's recorded outputs.  `get_state()` /
`set_state()` copy everything that determines the continuation.
"""
import copy
import math

import numpy as np

from .forces import ActuatorTangents
from .integrator import DesignTangents
from .outputs import node_positions
from .responses import StressResponses, element_peak_stress
from .sensitivity import DesignPartials
from .simulation import new_stepper, run_steps, start, step_count

#: solver settings a master may override (keys of Scene.solver)
SOLVER_KEYS = ('step_size', 'rho_inf', 'baumgarte_alpha', 'baumgarte_beta', 'newton_tol')


class MechanismStepper:
    """One mechanism slave: scene + design + seed directions; state in plain attributes.

    `seeds` is a (k × n_design) matrix (None: identity, k = 0 rows: no tangents at all);
    `solver` overrides entries of the scene's solver settings (SOLVER_KEYS); `partials` are the
    scene's `DesignPartials` at this design if the caller keeps them (computed here otherwise).
    """

    def __init__(self, scene, design=None, seeds=None, ks_rho=100.0, stress_limit=100e6, solver=None, t0=0.0,
                 partials=None):
        unknown = set(solver or {}) - set(SOLVER_KEYS)
        if unknown:
            raise ValueError(f"unknown solver setting {sorted(unknown)[0]!r} (allowed: {SOLVER_KEYS})")
        scene = copy.copy(scene)                  # Scene.build reads the Baumgarte parameters from scene.solver
        scene.solver = dict(scene.solver, **(solver or {}))
        self.scene = scene
        self.built = built = scene.build(design)
        s = built.solver
        nd = len(built.design)
        self.seeds = np.eye(nd) if seeds is None else np.asarray(seeds, dtype=float).reshape(-1, nd)
        self.k = k = len(self.seeds)
        if len(built.inputs) > 1:
            raise ValueError(f"scene {scene.name!r} has {len(built.inputs)} input actuators; the stepper couples one")
        self.actuator = built.inputs[0] if built.inputs else None
        if k and partials is None:
            partials = DesignPartials(scene, built.design_values)
        elif k and not np.array_equal(partials.design, built.design_values):
            raise ValueError(f"design partials are for the design {partials.design.tolist()}, "
                             f"not for {built.design_values.tolist()}")
        self.tangents = DesignTangents(partials.seeded(built, self.seeds), built.inputs) if k else None
        self.mass = scene.structural_mass(built.design_values)
        self.mass_tangent = self.seeds @ partials.mass_gradient if k else np.zeros(0)
        self.responses = StressResponses(built.system.bodies, stress_limit, ks_rho, 'integral', self.tangents, k)
        self.h = s['step_size']
        self.stepper = self._new_stepper(self.h, t0)
        a = self.actuator
        self._scene_kc = (a.k, a.c) if a is not None else (0.0, 0.0)
        self.retracted_length = a.l0 if a is not None else 0.0
        self.set_inputs(0.0)
        #: the static start (None for `start = "given"`): the input actuator is held at its length, and its
        #: force, the holding force, is what the force source starts with (the hydraulic chamber pressure)
        self.static = start(self.stepper, self.built)
        if self.static is not None and self.actuator is not None:
            self.set_inputs(self.static.holding_force, self.static.dforce)
        self.stepper.initialize()

    def _new_stepper(self, h, t0):
        return new_stepper(self.built, h, self.tangents, t0)

    # ----------------------------------------------------------------------------- inputs
    def set_inputs(self, force, force_tangent=None, dforce_dstroke=0.0, dforce_dvelocity=0.0,
                   dforce_dstroke_tangent=None, dforce_dvelocity_tangent=None, force_rate=0.0, force_rate_tangent=None):
        """Actuator force F_in [N], the interface Jacobian F_x [N/m], F_v [N s/m], the drift ρ [N/s], and their
        tangents (k,)."""
        self.force = float(force)
        self.gains = (float(dforce_dstroke), float(dforce_dvelocity))
        self.force_rate = float(force_rate)
        self.input_tangents = tuple(np.zeros(self.k) if t is None else np.asarray(t, float)[:self.k]
                                    for t in (force_tangent, dforce_dstroke_tangent, dforce_dvelocity_tangent,
                                              force_rate_tangent))

    def _apply_force_law(self, dt):
        """Actuator k, c and the part of u (and of the tangents of u, k, c) that is constant over the step, for
        the linear force law about the current state (see module doc); returns (u_0, ∇u_0)."""
        a = self.actuator
        if a is None:
            return 0.0, None
        K = self.gains[0]
        D = self.gains[1] - dt * K
        length, velocity, dl, dv = self.actuator_motion()
        a.k, a.c = self._scene_kc[0] - K, self._scene_kc[1] - D
        u0 = self.force + K * (a.l0 - length) - D * velocity
        if not self.k:
            return u0, None
        dF, dK, dFv, _ = self.input_tangents
        dD = dFv - dt * dK
        self.tangents.actuator_tangents[a] = ActuatorTangents(
            du=dF + dK * (a.l0 - length) - K * dl - dD * velocity - D * dv, dk=-dK, dc=-dD)
        return u0, self.tangents.actuator_tangents[a].du.copy()

    def _ramp(self, u0, du0, elapsed):
        """u = u_0 + ρ τ and ∇u = ∇u_0 + ∇ρ τ at τ = `elapsed` [s] into the step."""
        a = self.actuator
        if a is None:
            return
        a.input_force = u0 + self.force_rate * elapsed
        if du0 is not None:
            self.tangents.actuator_tangents[a].du = du0 + self.input_tangents[3] * elapsed

    # ----------------------------------------------------------------------------- stepping
    def do_step(self, t, dt):
        """Advance from t to t + dt in ⌈dt/h⌉ equal substeps; KS samples after each substep."""
        st = self.stepper
        if not math.isclose(t, st.t, rel_tol=1e-12, abs_tol=1e-12):
            raise ValueError(f"do_step at t = {float(t)!r} s, but the mechanism is at t = {st.t!r} s")
        if not dt > 0.0:
            raise ValueError(f"communication step must be > 0, got {float(dt)!r}")
        n = step_count(dt, self.h)
        if not math.isclose(st.h, dt / n, rel_tol=1e-12):
            state = st.get_state()
            st = self.stepper = self._new_stepper(dt / n, st.t)
            st.set_state(state)
        u0, du0 = self._apply_force_law(dt)
        if st.n_steps == 0:
            self._ramp(u0, du0, 0.0)
            st.initialize()                 # consistent q̈0, λ0 (and tangents) with the inputs of the first step
        h = st.h
        self._ramp(u0, du0, h)              # the force at the end of the first substep

        def after_substep(stepper, j):
            self.responses.sample(stepper.q, weight=stepper.h)
            self._ramp(u0, du0, (j + 1) * h)
        run_steps(st, n, after_substep)
        return self

    # ----------------------------------------------------------------------------- outputs
    def holding_force(self):
        """Force [N] the input actuator carries in the static start and its tangents (k,): what the force source
        must start with for the mechanism to start at rest (0 and zeros for `start = "given"`)."""
        if self.static is None or self.actuator is None:
            return 0.0, np.zeros(self.k)
        return self.static.holding_force, (self.static.dforce if self.k else np.zeros(0))

    def actuator_motion(self):
        """ℓ [m], ℓ̇ [m/s], ∇ℓ, ∇ℓ̇ (k,) of the input actuator from one evaluation of its motion
        (0, 0 and zeros without an input actuator; zero tangents without directions)."""
        if self.actuator is None:
            return 0.0, 0.0, np.zeros(self.k), np.zeros(self.k)
        st = self.stepper
        motion = self.actuator.motion(st.q, st.qd, st.qdd)
        if not self.k:
            return motion[0], motion[1], np.zeros(0), np.zeros(0)
        return (*motion[:2], *self.actuator.length_tangents(motion, self.tangents.dq, self.tangents.dqd))

    def kinematics(self):
        """Actuator length ℓ [m] and lengthening velocity ℓ̇ [m/s] (0, 0 without an input actuator)."""
        if self.actuator is None:
            return 0.0, 0.0
        st = self.stepper
        return self.actuator.motion(st.q, st.qd, st.qdd)[:2]

    def kinematics_tangents(self):
        """∇ℓ, ∇ℓ̇ (k,) each."""
        return self.actuator_motion()[2:]

    def interface_outputs(self):
        """Stroke x = ℓ − ℓ_r [m], velocity v = ℓ̇ [m/s] and their tangents ∇x = ∇ℓ, ∇v (k,)."""
        length, velocity, dl, dv = self.actuator_motion()
        return length - self.retracted_length, velocity, dl, dv

    @property
    def stroke(self):
        """Stroke x = ℓ − ℓ_r [m] and velocity v = ℓ̇ [m/s]."""
        return self.interface_outputs()[:2]

    @property
    def time(self):
        """The mechanism's time t [s]."""
        return self.stepper.t

    def deformed_bodies(self):
        """{body: (node positions (n_nodes, 3) [m], element node pairs, peak σ_eq of each element [Pa])} of
        every flexible body at the current state (for plots)."""
        q = self.stepper.q
        return {b.name: (node_positions(b, q), b.mesh.elements, element_peak_stress(b, q))
                for _, b in self.responses.flexible}

    def element_stress(self):
        """{body: current peak σ_eq of each element [Pa]}."""
        return {b.name: element_peak_stress(b, self.stepper.q) for _, b in self.responses.flexible}

    def ks_values(self):
        """{body: (KS (n_el,), ∇KS (k, n_el))} over the samples so far; before the first step, the
        current peak normalised stress per element (tangents 0)."""
        if self.stepper.n_steps:
            return self.responses.ks_values()
        limit = self.responses.stress_limit
        return {name: (s / limit, np.zeros((self.k, len(s)))) for name, s in self.element_stress().items()}

    def recorded(self, element_stress=None):
        """Values of the scene's recorded outputs, in the order of their columns; `element_stress`: the
        current `element_stress()` if the caller has it (the scene's element_stress outputs are those values)."""
        b = self.built
        if not b.outputs:
            return np.zeros(0)
        return np.concatenate([element_stress[o.body.name] if element_stress is not None and o.kind == 'element_stress'
                               else o.values(self.stepper, b) for o in b.outputs])

    @property
    def columns(self):
        return [c for o in self.built.outputs for c in o.columns]

    # ----------------------------------------------------------------------------- state
    #: what changes in a KSAggregate as samples are added (the rest is fixed at construction)
    KS_SUMS = ('m', 's', 'ds', 'total_weight')

    def get_state(self):
        """A copy of everything that determines the continuation: the stepper (incl. tangents;
        `GeneralizedAlpha.get_state` copies), the running KS sums (KS_SUMS) of every body and the inputs."""
        ks = {name: {key: _copied(getattr(agg, key)) for key in self.KS_SUMS}
              for name, agg in self.responses.ks.items()}
        return dict(stepper=self.stepper.get_state(), h=self.stepper.h, ks=ks,
                    inputs=(self.force, self.gains, self.force_rate, tuple(t.copy() for t in self.input_tangents)))

    def set_state(self, state):
        if not math.isclose(self.stepper.h, state['h'], rel_tol=1e-12):
            self.stepper = self._new_stepper(state['h'], 0.0)
        self.stepper.set_state(state['stepper'])                 # copies
        for name, sums in state['ks'].items():
            agg = self.responses.ks[name]
            for key, value in sums.items():
                setattr(agg, key, _copied(value))
        force, gains, rate, (dF, dK, dFv, drate) = state['inputs']
        self.set_inputs(force, dF.copy(), *gains, dK.copy(), dFv.copy(), rate, drate.copy())


def _copied(value):
    """A copy of an array; a number as it is."""
    return value.copy() if isinstance(value, np.ndarray) else value
