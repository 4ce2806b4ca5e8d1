"""The mechanism and the hydraulic cylinder as in-process slaves with the FMUs' vector interface
(`set(inputs)`, `step(t, H)`, `get()`, get/set state), so that the master's algorithm runs on the
libraries as it runs on the FMUs.
"""
import numpy as np


class LibraryMechanism:
    """MechanismStepper behind the mechanism FMU's vector interface."""

    def __init__(self, stepper):
        self.m, self.k, self.n_coupling, self.monitors = stepper, stepper.k, 2 + 2 * stepper.k, []

    def exit_init(self):
        return self.get()

    def set(self, v):
        k = self.k
        self.m.set_inputs(v[0], v[1:1 + k], v[1 + k], v[2 + k], v[3 + k:3 + 2 * k], v[3 + 2 * k:3 + 3 * k],
                          v[3 + 3 * k], v[4 + 3 * k:4 + 4 * k])

    def step(self, t, h):
        self.m.do_step(t, h)

    def substeps(self, step):
        """Mechanism substeps ⌈H/h⌉ of a communication step H."""
        from fmu_common.progress import step_count
        return step_count(step, self.m.h)

    def holding_force(self):
        """[F_hold, ∇F_hold (k)] of the static start (zeros for start = "given")."""
        force, tangent = self.m.holding_force()
        return np.concatenate([[force], tangent])

    def get(self):
        (x, v), (dx, dv) = self.m.stroke, self.m.kinematics_tangents()
        return np.concatenate([[x, v], dx, dv])

    def get_state(self):
        return self.m.get_state()

    def set_state(self, state):
        self.m.set_state(state)

    def free_state(self, state):
        pass


class LibraryHydraulic:
    """HydraulicCylinder behind the hydraulic FMU's vector interface."""

    def __init__(self, cylinder):
        self.c, self.k, self.n_coupling, self.monitors = cylinder, cylinder.ndir, 3 + 3 * cylinder.ndir, []
        self.out = None

    def exit_init(self):
        self.out = self.c.initialize()
        return self.get()

    def set(self, v):
        k = self.k
        self.c.set_inputs(v[0], v[1], v[2], v[3:3 + k], v[3 + k:3 + 2 * k])

    def set_holding_force(self, v):
        """[F_hold, ∇F_hold (k)]: the force chamber A starts to balance (with `initial_force_balance`)."""
        self.c.set_holding_force(v[0], v[1:1 + self.k])

    def step(self, t, h):
        self.out = self.c.do_step(t, h)

    def get(self):
        o = self.out
        return np.concatenate([[o.force], o.force_tangent, [o.dforce_dstroke, o.dforce_dvelocity],
                               o.dforce_dstroke_tangent, o.dforce_dvelocity_tangent])

    def get_state(self):
        return self.c.get_state(), self.out

    def set_state(self, state):
        self.c.set_state(state[0])
        self.out = state[1]

    def free_state(self, state):
        pass


def library_pair(scene, design=None, k=0, mechanism_solver=None, hydraulic_parameters=None):
    """The scene's mechanism and its `[cosimulation]` hydraulic cylinder as in-process slaves with
    k design directions (the cylinder's start values from the scene, then `hydraulic_parameters`)."""
    from flexmbs.cosim import MechanismStepper
    from hydraulics.circuit import CircuitParameters
    from hydraulics.cylinder import HydraulicCylinder
    seeds = np.eye(k, len(scene.design))
    mechanism = MechanismStepper(scene, design, seeds, solver=mechanism_solver)
    params = CircuitParameters(**dict(scene.cosimulation['hydraulics'], **(hydraulic_parameters or {})))
    return LibraryMechanism(mechanism), LibraryHydraulic(HydraulicCylinder(params, k))
