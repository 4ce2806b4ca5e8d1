"""`python -m driver cosim` and `optimize` as a user runs them (a subprocess each): the files they
write, checked against independent computations, and the errors a user meets (one line, exit
status, no traceback)."""
import csv
import json
import re
import subprocess
import zipfile
from pathlib import Path
from xml.etree.ElementTree import fromstring

import numpy as np
import pytest
from fmpy import read_model_description
from fmpy.cross_check.validate_vendor_repo import validate_test_fmu
from fmpy.util import read_csv

from driver.library_slaves import library_pair
from driver.master import cosimulate
from driver.ssp import SSD, SSV
from flexmbs.scene import load_scene
from test_simulate_cli import run_driver

ROOT = Path(__file__).resolve().parent.parent
LEVER = (ROOT / 'models' / 'lever_cylinder.toml').read_text()


def read_table(path):
    rows = list(csv.reader(open(path)))
    return rows[0], np.array(rows[1:], dtype=float)


def short_lever(tmp_path, cosimulation, name='lever_cylinder'):
    """lever_cylinder (same mechanism) run for 40 ms with its [cosimulation] table replaced, as scene `name`."""
    shipped = LEVER[LEVER.index('[cosimulation]'):LEVER.index('[materials.steel]')]
    text = LEVER.replace('end_time = 1.0 ', 'end_time = 0.04').replace(shipped, f'[cosimulation]\n{cosimulation}\n\n')
    text = text.replace('name = "lever_cylinder"', f'name = "{name}"')
    assert 'end_time = 0.04' in text and f'name = "{name}"' in text
    path = tmp_path / 'short_lever.toml'
    path.write_text(text)
    return path


def ssd_root(path):
    """The SystemStructure.ssd of an SSP file, parsed."""
    with zipfile.ZipFile(path) as z:
        return fromstring(z.read('SystemStructure.ssd'))


def ssp_parameter(path, component, name):
    """The ssv:Real start value of `component`'s parameter `name` in an SSP file written by cosim."""
    value = ssd_root(path).find(f".//ssd:Component[@name='{component}']//ssv:Parameter[@name='{name}']/ssv:Real",
                                {'ssd': SSD, 'ssv': SSV})
    return float(value.get('value'))


def ssp_settings(path):
    """(valve_command start value of the hydraulics, OSP base step) of an SSP file written by cosim."""
    base = next(e for e in ssd_root(path).iter() if e.tag.endswith('FixedStepAlgorithm'))
    return ssp_parameter(path, 'hydraulics', 'valve_command'), float(base.get('baseStepSize'))


def test_cosim_writes_histories_and_a_cross_check_that_reproduces_them(tmp_path, c_host):
    """The scene's [cosimulation] step (4 ms) and valve command (1) run when no flag gives them; each FMU of
    the cross-check, driven by its inputs, reproduces the coupled histories in fmpy (`_ref.csv`) and in a C host.
    The scene's name (lever_xc) names the outputs, the SSP system and the cross-check's ReadMe."""
    scene = short_lever(tmp_path, 'step = 4e-3\nvalve_command = 1.0', name='lever_xc')
    proc = run_driver('cosim', '--scene', str(scene), '--end-time', '0.04', '--out', str(tmp_path),
                      '--cross-check', str(tmp_path / 'xc'), '--no-plot')
    assert proc.returncode == 0, proc.stderr[-3000:]
    head, table = read_table(tmp_path / 'lever_xc_cosim.csv')
    assert len(table) == 11 and table[-1, 0] == 0.04                      # t = 0, 4 ms, ..., 40 ms
    assert {f'stroke_tangent[{i}] [m]' for i in range(3)} <= set(head)    # all 3 design directions
    printed = float(re.search(r'structural mass ([\d.]+) kg', proc.stdout).group(1))
    mass = load_scene(ROOT / 'models' / 'lever_cylinder.toml').structural_mass()
    assert printed == float(f'{mass:.5g}')
    assert ssp_settings(tmp_path / 'lever_xc.ssp') == (1.0, 4e-3)
    root = ssd_root(tmp_path / 'lever_xc.ssp')
    assert root.get('name') == root.find('ssd:System', {'ssd': SSD}).get('name') == 'lever_xc'
    folders = {p.name: p for p in (tmp_path / 'xc').glob('fmus/2.0/cs/linux64/*/*/*')}
    assert set(folders) == {'FlexibleMechanism', 'HydraulicCylinder'}
    for model, folder in folders.items():
        assert validate_test_fmu(str(folder)) == [], model
        assert 'coupled lever_xc run' in (folder / 'ReadMe.txt').read_text()
    # each FMU driven stand-alone by the inputs it received reproduces the coupled histories
    # (written with 10 significant digits); the cylinder's initial force differs: the master
    # initialises it with the mechanism's initial velocity, _in.csv carries the first step's secant
    mechanism = read_csv(folders['FlexibleMechanism'] / 'FlexibleMechanism_ref.csv')
    hydraulics = read_csv(folders['HydraulicCylinder'] / 'HydraulicCylinder_ref.csv')
    stroke, force = table[:, head.index('stroke [m]')], table[:, head.index('force [N]')]
    np.testing.assert_allclose(mechanism['stroke'], stroke, rtol=1e-9, atol=0)
    np.testing.assert_allclose(hydraulics['force'][1:], force[1:], rtol=1e-9, atol=1e-9 * np.abs(force).max())
    np.testing.assert_allclose(mechanism['mass'], mass, rtol=1e-12)
    for model, folder in folders.items():
        assert_c_host_reproduces(c_host, folder, model, tmp_path / model)


def assert_c_host_reproduces(c_host, folder, model, workdir):
    """A C host (tests/c_host/fmi2_host.c, no Python in the process, only PATH set) driving the cross-check
    FMU by `<model>_in.csv` gives `<model>_ref.csv` (fmpy's run) to 1e-9, the bound of the coupled histories
    above.  (Bit for bit before this session's engine merges, compiled joints and the fresh last Newton
    iteration; since then the mechanism's stroke differs by 1 ulp and its velocity by 3e-12 relative after
    10 steps: the two host processes differ at round-off, which is not explained yet.)"""
    zipfile.ZipFile(folder / f'{model}.fmu').extractall(workdir)
    md = read_model_description(folder / f'{model}.fmu')
    vr = {v.name: v.valueReference for v in md.modelVariables}
    inputs, reference = read_csv(folder / f'{model}_in.csv'), read_csv(folder / f'{model}_ref.csv')
    step = float(dict(line.split(', ') for line in (folder / f'{model}_ref.opt').read_text().splitlines())['StepSize'])
    ins, outs = inputs.dtype.names[1:], reference.dtype.names[1:]
    run = subprocess.run([str(c_host), str(workdir), md.coSimulation.modelIdentifier, md.guid,
                          ','.join(str(vr[n]) for n in outs), str(len(reference) - 1), repr(step),
                          '--input', str(folder / f'{model}_in.csv'), ','.join(str(vr[n]) for n in ins)],
                         capture_output=True, text=True, timeout=900, env={'PATH': '/usr/bin:/bin'})
    assert run.returncode == 0, run.stdout[-2000:] + run.stderr[-2000:]
    rows = np.array([line.split()[1:] for line in run.stdout.splitlines() if line.startswith('row ')], dtype=float)
    assert ['terminate 0', 'freed 0'] == run.stdout.splitlines()[-2:], run.stdout[-2000:]
    assert rows.shape == (len(reference), 1 + len(outs)), run.stdout[-2000:]
    np.testing.assert_allclose(rows[:, 0], reference['time'], rtol=1e-15, atol=1e-15)
    for k, name in enumerate(outs):
        np.testing.assert_allclose(rows[:, 1 + k], reference[name], rtol=1e-9, atol=1e-9 * np.abs(reference[name]).max(),
                                   err_msg=f'{model}.{name}')


def test_cosim_refuses_a_valve_command_out_of_range():
    proc = run_driver('cosim', '--valve', '5')
    assert proc.returncode == 2 and 'argument --valve: must be in [-1, 1], got 5' in proc.stderr
    proc = run_driver('cosim', '--step', '0')
    assert proc.returncode == 2 and 'argument --step: must be > 0, got 0' in proc.stderr
    proc = run_driver('cosim', '--corrections', '21')
    assert proc.returncode == 2 and '--corrections must be in 0..20, got 21' in proc.stderr
    proc = run_driver('cosim', '--corrections', '1', '--plain')
    assert proc.returncode == 2 and 'not with --plain or --scheme jacobi' in proc.stderr


def test_cosim_runs_the_scene_cosimulation_settings_unless_flags_override_them(tmp_path):
    """[cosimulation] step = 2 ms, valve_command = 0.5, hydraulics = { initial_pressure_a = 3 bar }: the run
    without flags is the in-process coupling (library slaves, which apply the hydraulics table) at 2 ms and
    u = 0.5 to the scene's end time 0.04 s, chamber A starting at 3 bar; the run with --step 4e-3 --valve 1
    --end-time 0.02 that at 4 ms and u = 1 to 0.02 s.  The SSP file carries the settings that ran, the
    hydraulic parameter included; the cross-check, which runs the FMUs at their default parameters, is
    refused for this scene."""
    path = short_lever(tmp_path, 'step = 2e-3\nvalve_command = 0.5\nhydraulics = { initial_pressure_a = 3e5 }',
                       name='lever_settings')
    scene = load_scene(path)
    for flags, step, valve, end in (((), 2e-3, 0.5, 0.04), (('--step', '4e-3', '--valve', '1', '--end-time', '0.02'),
                                                            4e-3, 1.0, 0.02)):
        proc = run_driver('cosim', '--scene', str(path), '--directions', '0', '--out', str(tmp_path), '--no-plot',
                          *flags)
        assert proc.returncode == 0, proc.stderr[-3000:]
        head, table = read_table(tmp_path / 'lever_settings_cosim.csv')
        reference = cosimulate(*library_pair(scene), step, end, 0, lambda t: valve, stabilise=True,
                               corrections=scene.cosimulation['corrections'])
        np.testing.assert_allclose(table[:, 0], reference.times, rtol=1e-12)
        np.testing.assert_allclose(table[:, head.index('stroke [m]')], reference.stroke, rtol=1e-9)
        assert abs(table[0, head.index('hydraulics.pressure_a [Pa]')] - 3e5) <= 1.0
        assert ssp_settings(tmp_path / 'lever_settings.ssp') == (valve, step)
        assert ssp_parameter(tmp_path / 'lever_settings.ssp', 'hydraulics', 'initial_pressure_a') == 3e5
    proc = run_driver('cosim', '--scene', str(path), '--directions', '0', '--out', str(tmp_path), '--no-plot',
                      '--cross-check', str(tmp_path / 'xc'))
    assert proc.returncode == 2 and 'the cross-check runs each FMU with its default parameters' in proc.stderr
    assert 'initial_pressure_a' in proc.stderr and not (tmp_path / 'xc').exists()


def test_optimize_two_iterations_write_a_consistent_result(tmp_path):
    scene = short_lever(tmp_path, 'step = 4e-3\nvalve_command = 1.0')
    out = tmp_path / 'out'
    proc = run_driver('optimize', str(scene), '--max-iter', '2', '--out', str(out))
    assert proc.returncode == 0, proc.stderr[-3000:]
    assert 'evaluator CoupledEvaluator' in proc.stdout
    lever = load_scene(scene)
    history = json.loads((out / 'history.json').read_text())['history']
    optimum = json.loads((out / 'optimum.json').read_text())
    assert len(history) == 2 and (out / 'history.csv').read_text().count('\n') == 3
    # masses the FMU reported against the scene's own beam masses at the same designs
    for entry in history:
        assert entry['mass'] == pytest.approx(lever.structural_mass(entry['design']), rel=1e-12)
    assert history[0]['design'] == lever.start.tolist()
    design = [optimum['design'][v.name]['optimal'] for v in lever.design]
    lever.check_design(design)                                               # within the bounds
    assert history[1]['design'] != history[0]['design']                     # the optimiser moved the design
    assert optimum['optimal_mass'] == history[-1]['mass'] and optimum['iterations'] == 2
    for png in ('ks_per_element.png', 'convergence.png', 'mechanism_stress.png'):
        assert (out / png).read_bytes()[:8] == b'\x89PNG\r\n\x1a\n'


@pytest.mark.parametrize('command, message', [
    ('optimize', "error: the evaluation of a design failed: FMU 'hydraulics': fmi2DoStep returned Discard"),
    ('cosim', "error: the co-simulation failed: FMU 'hydraulics': fmi2DoStep returned Discard")])
def test_a_failing_co_simulation_is_one_message_and_frees_both_fmus(tmp_path, command, message):
    """A hydraulic step that Discards (one Newton iteration allowed): exit status 1, one message naming the FMU and
    the call, no traceback; both instances are freed (FmuSlave.close removes the folder each FMU was extracted
    to, and nothing else of the run goes to the temporary folder)."""
    scene = short_lever(tmp_path, 'valve_command = 1.0\nhydraulics = { max_newton_iterations = 1 }')
    temporary = tmp_path / 'tmp'
    temporary.mkdir()
    scene_arguments = (str(scene), '--max-iter', '2') if command == 'optimize' else ('--scene', str(scene))
    proc = run_driver(command, *scene_arguments, '--out', str(tmp_path / 'out'), '--no-plot', TMPDIR=str(temporary))
    assert proc.returncode == 1, proc.stderr[-3000:]
    assert message in proc.stderr
    assert 'Traceback' not in proc.stderr
    assert list(temporary.iterdir()) == []


def test_optimize_refuses_an_mma_move_limit_for_another_optimizer(tmp_path):
    scene = short_lever(tmp_path, 'valve_command = 1.0')
    proc = run_driver('optimize', str(scene), '--move', '0.1', '--out', str(tmp_path / 'out'))
    assert proc.returncode == 2 and "--move is MMA's move limit" in proc.stderr and '--optimizer mma' in proc.stderr
    proc = run_driver('optimize', str(scene), '--optimizer', 'mma', '--move', '0', '--out', str(tmp_path / 'out'))
    assert proc.returncode == 2 and '--move must be in (0, 1]' in proc.stderr
    assert not (tmp_path / 'out').exists()


def test_optimize_rejects_a_misspelt_hydraulic_parameter_before_building(tmp_path):
    scene = short_lever(tmp_path, 'hydraulics = { initial_presure_a = 7e5 }')
    proc = run_driver('optimize', str(scene), '--out', str(tmp_path / 'out'))
    assert proc.returncode == 2
    assert 'cosimulation.hydraulics.initial_presure_a: unknown hydraulic parameter' in proc.stderr


def test_simulate_refuses_a_scene_with_open_co_simulation_inputs(tmp_path):
    proc = run_driver('simulate', 'tyrolean_weir_coarse', '--out', str(tmp_path))
    assert proc.returncode == 2 and "actuator 'cylinder' is a co-simulation input" in proc.stderr
    assert not list(tmp_path.glob('*.csv'))
    proc = run_driver('simulate', 'lever_cylinder', '--open-inputs', '--end-time', '0.01', '--no-plot',
                      '--out', str(tmp_path))
    assert proc.returncode == 0, proc.stderr
    assert (tmp_path / 'lever_cylinder.csv').is_file()
