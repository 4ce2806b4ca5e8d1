"""Exports of the coupled system: an SSP 1.0 file and the FMI cross-check layout.

`write_ssp(path, ...)` packs both FMUs (resources/*.fmu) and a SystemStructure.ssd with every
coupling signal and its design tangents (`connections(ndir)`, for the ndir directions both FMUs
are built with):

    mechanism.stroke, velocity, stroke_tangent[i], velocity_tangent[i]  → hydraulics.(same names)
    mechanism.holding_force, holding_force_tangent[i]                   → hydraulics.(same names), read at
                                                                           initialisation (initial_force_balance)
    hydraulics.force, force_tangent[i]                                  → mechanism.actuator_force(_tangent[i])
    hydraulics.dforce_dstroke, dforce_dvelocity (+ _tangent[i])         → mechanism.actuator_force_dstroke,
                                                                           _dvelocity (+ _tangent[i])

the interface Jacobian (the stabilisation gains) with its tangents included (the mechanism's
`actuator_force_rate` inputs, the drift of the master's correction passes, stay at 0), so that a fixed-step
host runs the master's stabilised Jacobi scheme (driver/master.py) on values and tangents alike and
the mechanism's outputs `mass_tangent[i]`, `ks_<body>_tangent[e,i]` are the design gradients of the
host's own run.  Direction i is fixed by parameters the file sets (`direction_parameters`):
the mechanism's `sensitivities = true` and `seed[i,j]` (direction i = design variable i, the
identity), the hydraulics' `parameter_seed[i] = ''` (no circuit parameter moves with direction i:
the cylinder's tangents are those of its stroke and velocity inputs, as in the master's runs).
The system is named after the scene, the start values are inline parameter sets of the
components, all named `PARAMETER_SET`, and the default experiment carries the stop time and the
step (an OSP annotation).  The start values are also the system's defaults: each FMU copy in the
file carries them (`with_start_values`: resources/start_values.json, applied by the FMU at
instantiation, and the same start attributes in its modelDescription), so a host that applies no
parameter set starts the system as the file says.

Hosts: libcosimpy (OSP) applies the components' parameter sets and the step; ecospy applies
the set it is told at `init(parameter_set='start')`, and without one starts from the FMU
copies' defaults, which are the same.  FMPy's `fmpy.ssp` (0.3.32) starts every connector at
0, sets no input before the FMUs' initialisation and passes outputs on only after every FMU
has stepped: the cylinder initialises and takes its first step at stroke 0 while the lever
is at its initial stroke, and the lever fails (the mechanism's Discard, at the step where the
master fails with those first inputs; tests/test_ssp.py).  That is the host's algorithm, not
something a file can set: fmpy.ssp is no host for this system.

`export_cross_check(root, ...)` writes ``fmus/2.0/cs/linux64/<tool>/<version>/<Model>/``
for both FMUs: the FMU, `<Model>_in.csv` (the inputs each received in a coupled master
run, at the communication points), `<Model>_ref.csv` (the FMU driven stand-alone by
those inputs in fmpy), `<Model>_ref.opt` and `ReadMe.txt`.
"""
import io
import json
import shutil
import zipfile
from pathlib import Path
from xml.etree.ElementTree import Element, SubElement, fromstring, indent, tostring

import numpy as np
from fmpy import read_model_description, simulate_fmu
from fmpy.util import read_csv, write_csv

from driver.fmu_slave import hydraulic_ports, mechanism_ports

SSD = 'http://ssp-standard.org/SSP1/SystemStructureDescription'
SSC = 'http://ssp-standard.org/SSP1/SystemStructureCommon'
SSV = 'http://ssp-standard.org/SSP1/SystemStructureParameterValues'
OSP = 'http://opensimulationplatform.com/SSP/OSPAnnotations'
TOOL, VERSION = 'flexdesign', '0.1.0'
PARAMETER_SET = 'start'


def connections(ndir):
    """(start element, connector, end element, connector) of every coupling signal for ndir directions: the
    mechanism outputs feed the hydraulic inputs of the same names (the kinematics, and the static start's
    holding force, which the cylinder reads at initialisation), the hydraulic outputs the mechanism inputs of
    the same position (driver.fmu_slave ports) but `actuator_force_rate`, the drift of the master's correction
    passes, which a host that repeats no step leaves at 0."""
    mechanism_in, mechanism_out = mechanism_ports(ndir)
    hydraulic_in, hydraulic_out = hydraulic_ports(ndir)
    holding = ['holding_force'] + [f'holding_force_tangent[{i}]' for i in range(ndir)]
    kinematics = [name for name in hydraulic_in if name != 'valve_command']
    fed = [name for name in mechanism_in if not name.startswith('actuator_force_rate')]
    return ([('mechanism', a, 'hydraulics', b) for a, b in zip(mechanism_out + holding, kinematics + holding,
                                                               strict=True)]
            + [('hydraulics', a, 'mechanism', b) for a, b in zip(hydraulic_out, fed, strict=True)])


def directions(model_description):
    """ndir of an FMU of the pair: the number of its `stroke_tangent[i]` variables."""
    return sum(v.name.startswith('stroke_tangent[') for v in model_description.modelVariables)


def direction_parameters(ndir, n_design):
    """Start values that fix what direction i means for both FMUs: the mechanism's tangents on and
    direction i = design variable i (seed = identity, zero rows past the design), the hydraulics'
    parameter_seed[i] = '' (no circuit parameter moves with the design)."""
    seeds = {f'mechanism.seed[{i},{j}]': float(i == j) for i in range(ndir) for j in range(n_design)}
    return ({'mechanism.sensitivities': True} | seeds
            | {f'hydraulics.parameter_seed[{i}]': '' for i in range(ndir)})


def _parameter_value(value):
    """(SSV element, value text) of a start value: ssv:String, ssv:Boolean, ssv:Integer or ssv:Real."""
    if isinstance(value, str):
        return 'ssv:String', value
    if isinstance(value, bool):
        return 'ssv:Boolean', 'true' if value else 'false'
    if isinstance(value, int):
        return 'ssv:Integer', str(value)
    return 'ssv:Real', repr(float(value))


def _connectors(parent, names, model_description):
    kinds = {v.name: v.causality for v in model_description.modelVariables}
    box = SubElement(parent, 'ssd:Connectors')
    for name in names:
        c = SubElement(box, 'ssd:Connector', name=name, kind=kinds[name])
        SubElement(c, 'ssc:Real')


def with_start_values(fmu, values):
    """The bytes of a copy of the FMU archive `fmu` whose parameters and inputs start at `values` ({name:
    value}): resources/start_values.json, which the FMU applies when it is instantiated
    (fmu_boundary.CheckedSlave.apply_start_values), and the same start attributes in its modelDescription."""
    buffer = io.BytesIO()
    with zipfile.ZipFile(fmu) as source, zipfile.ZipFile(buffer, 'w', zipfile.ZIP_DEFLATED) as copy:
        for item in source.infolist():
            data = source.read(item)
            if item.filename == 'modelDescription.xml' and values:
                md = fromstring(data)
                variables = {v.get('name'): v for v in md.iter('ScalarVariable')}
                for name, value in values.items():
                    if name not in variables:
                        raise KeyError(f"{fmu.name}: no variable {name!r} to start at {value!r}")
                    typed = next(iter(variables[name]))
                    typed.set('start', ('true' if value else 'false') if isinstance(value, bool) else
                              value if isinstance(value, str) else repr(value))
                data = b"<?xml version='1.0' encoding='UTF-8'?>\n" + tostring(md)
            copy.writestr(item, data)
        copy.writestr('resources/start_values.json', json.dumps(values, indent=1))
    return buffer.getvalue()


def write_ssp(path, scene, mechanism_fmu, hydraulic_fmu, start=None, step=4e-3, end_time=1.0):
    """SSP archive of the pair coupled for `scene` (its name names the system), values and tangents
    connected (`connections`); `start` = {'mechanism.x': value, ...} start values on top of
    `direction_parameters`: in each component's parameter set `PARAMETER_SET` and in its FMU copy
    (`with_start_values`), so that a host that applies no parameter set runs them too.  FMUs built for
    different numbers of directions are refused (ValueError naming both)."""
    fmus = {'mechanism': Path(mechanism_fmu), 'hydraulics': Path(hydraulic_fmu)}
    descriptions = {name: read_model_description(fmu) for name, fmu in fmus.items()}
    ndir = {name: directions(md) for name, md in descriptions.items()}
    if ndir['mechanism'] != ndir['hydraulics']:
        raise ValueError(f"the FMUs are built for different numbers of directions: {fmus['mechanism']} has "
                         f"{ndir['mechanism']}, {fmus['hydraulics']} has {ndir['hydraulics']}")
    n_design = sum(v.name.startswith('design.') for v in descriptions['mechanism'].modelVariables)
    start = direction_parameters(ndir['mechanism'], n_design) | dict(start or {})
    links = connections(ndir['mechanism'])
    root = Element('ssd:SystemStructureDescription', {'xmlns:ssd': SSD, 'xmlns:ssc': SSC, 'xmlns:ssv': SSV,
                                                      'xmlns:osp': OSP, 'name': scene, 'version': '1.0'})
    system = SubElement(root, 'ssd:System', name=scene)
    elements = SubElement(system, 'ssd:Elements')
    for name, fmu in fmus.items():
        comp = SubElement(elements, 'ssd:Component', name=name, type='application/x-fmu-sharedlibrary',
                          source=f'resources/{name}.fmu')
        ports = [c[1] for c in links if c[0] == name] + [c[3] for c in links if c[2] == name]
        _connectors(comp, ports, descriptions[name])
        binding = SubElement(SubElement(comp, 'ssd:ParameterBindings'), 'ssd:ParameterBinding')
        params = SubElement(SubElement(SubElement(binding, 'ssd:ParameterValues'), 'ssv:ParameterSet',
                                       version='1.0', name=PARAMETER_SET), 'ssv:Parameters')
        for key, value in start.items():
            if key.startswith(f'{name}.'):
                kind, text = _parameter_value(value)
                SubElement(SubElement(params, 'ssv:Parameter', name=key.removeprefix(f'{name}.')), kind, value=text)
    conns = SubElement(system, 'ssd:Connections')
    for a, ca, b, cb in links:
        SubElement(conns, 'ssd:Connection', startElement=a, startConnector=ca, endElement=b, endConnector=cb)
    experiment = SubElement(root, 'ssd:DefaultExperiment', startTime='0', stopTime=repr(end_time))
    annotation = SubElement(SubElement(experiment, 'ssd:Annotations'), 'ssc:Annotation',
                            type='com.opensimulationplatform')
    SubElement(SubElement(annotation, 'osp:Algorithm'), 'osp:FixedStepAlgorithm', baseStepSize=repr(step))
    indent(root)
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    with zipfile.ZipFile(path, 'w', zipfile.ZIP_DEFLATED) as z:
        z.writestr('SystemStructure.ssd', b"<?xml version='1.0' encoding='UTF-8'?>\n" + tostring(root))
        for name, fmu in fmus.items():
            values = {k.removeprefix(f'{name}.'): v for k, v in start.items() if k.startswith(f'{name}.')}
            z.writestr(f'resources/{name}.fmu', with_start_values(fmu, values))
    return path


def export_cross_check(root, scene, fmus, inputs, outputs, step, end_time):
    """Cross-check folders; `fmus[model]` = FMU path, `inputs[model]` = (times, {name: values}) recorded
    in the coupled run of `scene`, `outputs[model]` = output names of the reference.  Returns the model
    folders."""
    folders = []
    for model, fmu in fmus.items():
        folder = Path(root) / 'fmus' / '2.0' / 'cs' / 'linux64' / TOOL / VERSION / model
        folder.mkdir(parents=True, exist_ok=True)
        shutil.copy(fmu, folder / f'{model}.fmu')
        times, signals = inputs[model]
        table = np.zeros(len(times), dtype=[('time', float)] + [(n, float) for n in signals])
        table['time'] = times
        for name, values in signals.items():
            table[name] = values
        write_csv(folder / f'{model}_in.csv', table)
        ref = run_cross_check(folder, model, step, end_time, outputs[model])
        write_csv(folder / f'{model}_ref.csv', ref)
        (folder / f'{model}_ref.opt').write_text(f'StartTime, 0.0\nStopTime, {end_time!r}\n'
                                                 f'StepSize, {step!r}\nRelTol, 1e-6\n')
        (folder / 'ReadMe.txt').write_text(
            f"{model}: FMI 2.0 co-simulation FMU exported by {TOOL} {VERSION} (pythonfmu).\n"
            f"{model}_in.csv holds the inputs it received in the coupled {scene} run (mechanism + "
            f"hydraulic cylinder, Gauss-Seidel, communication step {step} s);\n{model}_ref.csv is the FMU driven "
            f"stand-alone by these inputs in FMPy with the same step.\n")
        folders.append(folder)
    return folders


def run_cross_check(folder, model, step, end_time, outputs):
    """The FMU of a cross-check folder driven by its _in.csv (fmpy, fixed step): the result array."""
    return simulate_fmu(str(Path(folder) / f'{model}.fmu'), stop_time=end_time, step_size=step,
                        output_interval=step, input=read_csv(Path(folder) / f'{model}_in.csv'), output=outputs)
