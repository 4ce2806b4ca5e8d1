"""FlexibleMechanism FMU: compliance (fmpy validate, units and descriptions), stand-alone run in fmpy
against the in-process reference loop (simulate_with_sensitivities), independent instances, reset and
re-instantiation, get/set FMU state, and bad parameters set through FMI (error naming the parameter; the process survives)."""
import json
import os
import subprocess
import sys
from pathlib import Path
import textwrap

import numpy as np
import pytest
from fmpy import read_model_description
from fmpy.validation import validate_fmu
from pythonfmu import Fmi2Causality, Real

from driver.fmus import build_mechanism, build_pair
from driver.fmu_slave import FmuSlave
from flexmbs.cosim import MechanismStepper
from flexmbs.scene import load_scene
from flexmbs.sensitivity import DesignPartials, simulate_with_sensitivities
from mechanism_fmu import FlexibleMechanism, scene_interface, shared_design_partials

ROOT = Path(__file__).resolve().parents[1]          # the checkout

H, T = 4e-3, 0.02


@pytest.fixture(scope='module')
def pair():
    return build_pair(ROOT / 'models' / 'lever_cylinder.toml')


@pytest.fixture(scope='module')
def slider_crank_fmu():
    return build_mechanism(ROOT / 'models' / 'slider_crank.toml')


def test_fmus_validate_with_units_and_descriptions(pair, slider_crank_fmu):
    for fmu in (*pair, slider_crank_fmu):
        assert validate_fmu(str(fmu)) == [], fmu
        md = read_model_description(fmu)
        assert md.coSimulation.canGetAndSetFMUstate or 'Hydraulic' in str(fmu)
        for v in md.modelVariables:
            assert v.description, v.name
            if 'Mechanism' in str(fmu) and v.type == 'Real' and v.name.startswith(
                    ('stroke', 'velocity', 'mass', 'stress_', 'actuator_force')):
                assert v.unit, v.name


def in_fresh_process(code):
    """Run `code` in a new interpreter (pythonfmu keeps per-process state between FMUs; a host is one
    process); its last stdout line is JSON."""
    out = subprocess.run([sys.executable, '-c', textwrap.dedent(code)], capture_output=True, text=True, timeout=300,
                         cwd=ROOT, env=dict(os.environ, PYTHONPATH=f"{ROOT}{os.pathsep}{ROOT / 'fmu_src'}"))
    assert out.returncode == 0, out.stderr[-2000:]
    return json.loads(out.stdout.strip().splitlines()[-1])


def test_stand_alone_fmpy_run_matches_the_reference_loop(slider_crank_fmu):
    md = read_model_description(slider_crank_fmu)
    names = [v.name for v in md.modelVariables if v.causality == 'output' and
             v.name.startswith(('mass', 'ks_rod', 'slider.'))]
    final = in_fresh_process(f"""
        import json
        from fmpy import simulate_fmu
        r = simulate_fmu({str(slider_crank_fmu)!r}, stop_time={T}, step_size={H}, output_interval={H},
                         output={names!r})
        print(json.dumps({{n: float(r[-1][n]) for n in {names!r}}}))""")
    ref = simulate_with_sensitivities(load_scene(ROOT / 'models' / 'slider_crank.toml'), end_time=T)
    assert final['mass'] == pytest.approx(ref.mass, rel=1e-14)
    np.testing.assert_allclose([final[f'mass_tangent[{i}]'] for i in range(3)], ref.mass_tangent, rtol=1e-12)
    ks, dks = ref.ks['rod']
    np.testing.assert_allclose([final[f'ks_rod[{e}]'] for e in range(len(ks))], ks, rtol=1e-12)
    np.testing.assert_allclose([[final[f'ks_rod_tangent[{e},{i}]'] for e in range(len(ks))] for i in range(3)],
                               dks, rtol=1e-10, atol=1e-14)
    cols = [c for c, _ in ref.columns]
    assert final['slider.Rx'] == pytest.approx(ref.data[-1, cols.index('slider.Rx')], rel=1e-12)


def _run(slave, steps, t0=0.0, force=2500.0):
    out = []
    for n in range(steps):
        slave.set([force] + [0.0] * (slave.n_in - 1))
        slave.step(t0 + n * H, H)
        out.append(slave.get())
    return np.array(out)


def _mechanism(pair, name, start=None):
    from driver.fmu_slave import mechanism_ports
    slave = FmuSlave(pair[1], name, *mechanism_ports(8), start)
    slave.exit_init()
    return slave


def test_instances_independent_reset_reinstantiate_and_state(pair):
    a = _mechanism(pair, 'a')
    b = _mechanism(pair, 'b', {'design.inner_h': 0.06})
    alone = _run(a, 4)
    a.close()
    a = _mechanism(pair, 'a2')                                         # re-instantiated
    both = np.array([np.concatenate([_run(a, 1, n * H), _run(b, 1, n * H)], axis=1)[0] for n in range(4)])
    np.testing.assert_array_equal(both[:, :alone.shape[1]], alone)
    assert np.abs(both[:, alone.shape[1]:] - alone).max() > 0.0        # b has its own design
    a._call('fmi2Reset')
    a._call('fmi2SetupExperiment', False, 0.0, 0.0, False, 0.0)
    a._call('fmi2EnterInitializationMode')
    a.exit_init()
    np.testing.assert_array_equal(_run(a, 4), alone)
    state = a.fmu.getFMUState()
    first = _run(a, 3, 4 * H)
    a.fmu.setFMUState(state)
    np.testing.assert_array_equal(_run(a, 3, 4 * H), first)
    for s in (a, b):
        s.close()


@pytest.mark.parametrize('name, value', [('design.inner_h', 0.5), ('solver.rho_inf', 2.0), ('scene', 'nope'),
                                         ('stress_limit', -1.0)])
def test_bad_parameter_gives_an_error_naming_it(pair, name, value):
    """Set through FMI in a host process, which then runs a good instance and exits normally."""
    result = in_fresh_process(f"""
        import json
        import numpy as np
        from driver.fmu_slave import CoSimulationError, FmuSlave, mechanism_ports
        bad = FmuSlave({str(pair[1])!r}, 'bad', *mechanism_ports(8), {{{name!r}: {value!r}}})
        try:
            bad.exit_init()
            message = ''
        except CoSimulationError as exc:
            message = str(exc)
        # not freed: fmi2FreeInstance of a mechanism instance whose initialisation raised crashes the
        # interpreter's garbage collector later (pythonfmu 0.7.0; see docs/fmu_and_master.md)
        good = FmuSlave({str(pair[1])!r}, 'good', *mechanism_ports(8))
        good.exit_init()
        good.set([2500.0] + [0.0] * (good.n_in - 1))
        good.step(0.0, {H})
        print(json.dumps(dict(message=message, finite=bool(np.isfinite(good.get()).all()))))""")
    # pythonfmu turns the raised exception into Fatal after our Error log line
    assert 'fmi2ExitInitializationMode returned' in result['message']
    assert f'[Error] invalid parameter {name}' in result['message'] and result['finite']


def test_instances_share_the_invariant_partials_of_one_design_and_only_of_that_design():
    """mechanism_fmu keeps ∂I/∂d per scene content and design: the same design gives the same object, another
    design its own partials, equal to a fresh DesignPartials; a stepper refuses partials of another design."""
    interface = scene_interface(ROOT / 'models' / 'slider_crank.toml')
    start = interface.scene.check_design()
    first = shared_design_partials(interface, start)
    assert shared_design_partials(interface, list(start)) is first
    moved = start * np.linspace(0.9, 1.1, len(start))
    shared, fresh = shared_design_partials(interface, moved), DesignPartials(interface.scene, moved)
    assert shared is not first
    np.testing.assert_array_equal(shared.mass_gradient, fresh.mass_gradient)
    for name, parts in fresh.bodies.items():
        for mine, theirs in zip(shared.bodies[name], parts):
            assert (mine is None) == (theirs is None)
            if theirs is not None:
                for field in ('Sbar', 'h', 'J1', 'Kg', 'axial'):
                    np.testing.assert_array_equal(getattr(mine, field), getattr(theirs, field))
                for field in ('S', 'Mff', 'K', 'S_sigma'):
                    assert (getattr(mine, field) != getattr(theirs, field)).nnz == 0, field
    with pytest.raises(ValueError, match='design partials are for the design'):
        MechanismStepper(interface.scene, moved, partials=first)


def test_the_array_finiteness_check_covers_every_real_output(tmp_path):
    """CheckedSlave.do_step answers OK only with finite outputs; the mechanism checks its one output array at
    once (`outputs_finite`) instead of reading each output.  Every Real output reads its own position of that
    array and every position is read by one output: a NaN at any position is named, by exactly one output."""
    (tmp_path / 'scene.toml').write_text((ROOT / 'models' / 'slider_crank.toml').read_text())
    (tmp_path / 'models').symlink_to(ROOT / 'models')
    fmu = FlexibleMechanism(instance_name='probe', resources=str(tmp_path))
    assert fmu.outputs_finite() and fmu.non_finite_outputs() == []
    outputs = [v for v in fmu.vars.values() if v.causality == Fmi2Causality.output and isinstance(v, Real)]
    assert len(outputs) > 10 and len(outputs) == len(fmu.values)
    named = []
    for position in range(len(fmu.values)):
        fmu.values[position] = np.nan
        assert not fmu.outputs_finite()
        named += fmu.non_finite_outputs()
        fmu.values[position] = 0.0
    assert sorted(named) == sorted(f'{v.name} = nan' for v in outputs)


def test_stepper_state_restores_the_continuation_bit_for_bit():
    """MechanismStepper.get_state copies everything that determines the continuation (incl. the KS sums):
    stepping on, restoring and stepping again gives the same outputs bit for bit; the KS aggregates'
    attributes other than the copied sums (KS_SUMS) do not change while stepping."""
    scene = load_scene(ROOT / 'models' / 'lever_cylinder.toml')
    stepper = MechanismStepper(scene)
    k = stepper.k

    def run(t0, n):
        out = []
        for i in range(n):
            stepper.set_inputs(2500.0 + 100.0 * i, np.linspace(1.0, 2.0, k), 1e3, 10.0, np.ones(k), np.ones(k))
            stepper.do_step(t0 + i * T, T)
            ks = stepper.ks_values()
            out.append(np.concatenate([np.ravel(a) for a in (*stepper.interface_outputs(), stepper.recorded(),
                                                             *[np.ravel(part) for body in ks.values() for part in body])]))
        return np.array(out)

    run(0.0, 2)
    fixed = {name: {key: value for key, value in vars(agg).items() if key not in MechanismStepper.KS_SUMS}
             for name, agg in stepper.responses.ks.items()}
    state = stepper.get_state()
    first = run(2 * T, 3)
    stepper.set_state(state)
    np.testing.assert_array_equal(run(2 * T, 3), first)
    for name, agg in stepper.responses.ks.items():
        for key, value in fixed[name].items():
            assert np.array_equal(getattr(agg, key), value), (name, key)


def test_recorded_outputs_reuse_the_element_stresses_exactly():
    """`recorded(element_stress())` (the FMU's outputs after a step) gives the scene's element_stress columns
    from the stresses already computed: the same numbers as the outputs' own evaluation."""
    scene = load_scene(ROOT / 'models' / 'slider_crank.toml')
    stepper = MechanismStepper(scene, seeds=np.zeros((0, len(scene.design))))
    stepper.do_step(0.0, T)
    assert any(o.kind == 'element_stress' for o in stepper.built.outputs)
    np.testing.assert_array_equal(stepper.recorded(stepper.element_stress()), stepper.recorded())
