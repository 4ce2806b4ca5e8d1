"""FlexibleMechanism FMU parameters a user sets through FMI, each run in a fresh host process
(pythonfmu keeps one slave module per process):

* `seed[i,j]`: a non-identity seed matrix S gives the tangents S · (identity-seed tangents)
  (direct differentiation is linear in the seed);
* `scene`: another shipped scene with the same interface runs that scene (the in-process
  stepper of that scene gives the same outputs; the build scene's differ);
* a variable communication step: steps that are multiples of the scene step give the
  uniform run's results exactly, KS included; others (substeps h' = H/⌈H/h⌉) stay within
  the second-order error of the generalized-α stepper."""
import numpy as np
import pytest

from driver.fmus import build_mechanism, build_pair
from flexmbs.cosim import MechanismStepper
from flexmbs.scene import load_scene
from test_mechanism_fmu import in_fresh_process
from test_simulate_cli import ROOT

FORCE = 2500.0            # N, constant actuator force (the lever rises slowly)
RUN = """
    import json
    import numpy as np
    from driver.fmu_slave import FmuSlave, mechanism_ports
    results = []
    for run, (start, steps) in enumerate({runs!r}):
        slave = FmuSlave({fmu!r}, f'm{{run}}', *mechanism_ports(0), start, {monitors!r})
        slave.exit_init()
        t, rows = 0.0, []
        for h in steps:
            slave.set([{force!r}] + [0.0] * (slave.n_in - 1))
            slave.step(t, h)
            t += h
            rows.append(slave.get().tolist())
        slave.close()
        results.append(rows)
    print(json.dumps(results))
    """


def fmu_runs(fmu, runs, monitors=(), force=FORCE):
    """Outputs after every step of each run [(start values, step sizes)], all in one host process."""
    return [np.array(r) for r in in_fresh_process(RUN.format(fmu=str(fmu), runs=runs, monitors=list(monitors),
                                                             force=force))]


@pytest.fixture(scope='module')
def lever_fmu():
    return build_pair(ROOT / 'models' / 'lever_cylinder.toml')[1]


def tangent_names(ndir):
    return ([f'stroke_tangent[{i}]' for i in range(ndir)] + [f'velocity_tangent[{i}]' for i in range(ndir)]
            + [f'ks_lever_tangent[{e},{i}]' for e in range(6) for i in range(ndir)])


def test_seed_matrix_combines_the_design_directions(lever_fmu):
    ndir, steps = 8, [4e-3] * 5
    seed = np.zeros((ndir, 3))
    seed[0], seed[1], seed[5] = [1.0, 2.0, 0.0], [0.0, 0.0, -1.0], [0.5, -0.25, 3.0]
    start = {f'seed[{i},{j}]': float(seed[i, j]) for i in range(ndir) for j in range(3)}
    identity, seeded = (r[-1, 2:] for r in fmu_runs(lever_fmu, [({}, steps), (start, steps)],
                                                     monitors=tangent_names(ndir)))

    def by_direction(values):
        stroke, velocity, ks = values[:ndir], values[ndir:2 * ndir], values[2 * ndir:].reshape(6, ndir)
        return np.column_stack([stroke, velocity, ks.T])                  # (ndir, 8)
    design_tangents = by_direction(identity)[:3]                          # default seed: identity rows 0..2
    expected = seed @ design_tangents
    assert np.abs(design_tangents).min(axis=1).max() > 0.0
    np.testing.assert_allclose(by_direction(seeded), expected, rtol=0, atol=1e-9 * np.abs(expected).max())


def test_scene_parameter_runs_another_scene_with_the_same_interface():
    fmu = build_mechanism(ROOT / 'models' / 'spin_up_beam.toml')
    steps, names = [5e-3] * 8, ['tip_deflection.uy', 'mass']
    own, other = fmu_runs(fmu, [({}, steps), ({'scene': 'spin_up_beam_omega6'}, steps)], monitors=names, force=0.0)
    reference = MechanismStepper(load_scene(ROOT / 'models' / 'spin_up_beam_omega6.toml'),
                                 seeds=np.zeros((0, 1)))
    uy = []
    for n, h in enumerate(steps):
        reference.do_step(n * h, h)
        uy.append(reference.recorded()[reference.columns.index(('tip_deflection.uy', 'm'))])
    np.testing.assert_allclose(other[:, 2], uy, rtol=1e-12, atol=0)
    assert np.abs(own[:, 2] / other[:, 2] - 4.0 / 6.0).max() < 0.01   # the load scales with Ω: Ω = 4 vs 6


def test_variable_communication_step(lever_fmu):
    names = ['tip.z', 'ks_lever[0]', 'ks_lever[3]']
    uniform, multiples, odd, fine = fmu_runs(lever_fmu, [
        ({}, [1e-3] * 24), ({}, [2e-3, 4e-3, 1e-3, 3e-3, 6e-3, 4e-3, 4e-3]),
        ({}, [2.5e-3, 4e-3, 1.5e-3, 3.5e-3, 6e-3, 3e-3, 3.5e-3]), ({}, [0.25e-3] * 96)], monitors=names)
    np.testing.assert_array_equal(multiples[-1], uniform[-1])             # same substeps of h = 1 ms
    # substeps of 0.83, 0.75, 0.875 ms instead of 1 ms: the error of the motion (stroke, tip height)
    # against a 4x finer run stays within that of the uniform 1 ms run (second order).  Velocity and
    # KS carry the stiff elastic vibration that generalized-α damps by h, so they are not compared.
    motion = [0, 2]
    assert np.all(np.abs(odd[-1, motion] - fine[-1, motion]) <= np.abs(uniform[-1, motion] - fine[-1, motion]))
