"""The flexible bodies' motion for ParaView and as an animation: a VTK time series (.pvd of .vtu files) and a GIF.

`record_motion(scene, design)` re-runs a design, values only, and keeps every flexible body's
deformed centre line at t = 0 and after each communication step (`MechanismStepper.deformed_bodies`):
a scene with a co-simulation input runs coupled in process (the mechanism and cylinder libraries
behind the master's algorithm, with the scene's `[cosimulation]` step, valve command, stabilisation
and corrections, as the FMU run of `optimize`; tests/test_paraview.py: equal to the FMUs' outputs to
round-off), any other scene stand-alone, the steps of `flexmbs.simulation.simulate` (the solver
step, or `step_size`, ⌈end_time / h⌉ of them), its input actuators at zero force.

`write_vtk(folder, stem, motion)` writes `<stem>.pvd`, a ParaView collection with one part per
flexible body, and `<stem>/<body>_<n>.vtu` per frame n (VTK XML UnstructuredGrid, ASCII, every
value with 17 significant digits): the nodes at their global positions R + A(x0 + u) [m], the
beam elements as VTK_LINE cells numbered as the FMU's `ks_<body>[e]`, point data `displacement`
[m] (global position minus the one at t = 0) and cell data `sigma_eq` [Pa] (the element's peak
von Mises stress √(σ² + 3τ²) over its recovery points) and `sigma_eq_over_limit` [-].
`write_animation(path, motion, stress_limit)` renders the cycle off-screen (matplotlib Agg) into an
animated GIF (matplotlib's Pillow writer), the beams coloured by σ_eq / σ_lim.
"""
from dataclasses import dataclass
from pathlib import Path
from xml.etree.ElementTree import Element, SubElement, indent, tostring

import numpy as np

#: VTK cell type of a 2-node line
VTK_LINE = 3
#: σ_lim [Pa] of `sigma_eq_over_limit` and of the colours when the caller has none (`simulate`, `cosim`): the
#: default of `optimize --stress-limit` and of the mechanism FMU's `stress_limit`
DEFAULT_STRESS_LIMIT = 100e6
#: frames of an animation at most (the motion is subsampled evenly, the first, last and most loaded frame kept)
ANIMATION_FRAMES = 48


@dataclass
class BodyMotion:
    """One flexible body over the frames: element node pairs (n_el, 2), node positions (n_frames, n_nodes, 3)
    [m], element peak σ_eq (n_frames, n_el) [Pa]."""
    elements: np.ndarray
    positions: np.ndarray
    stress: np.ndarray


@dataclass
class Motion:
    """Frames at `times` [s] (n_frames,) of every flexible body {name: BodyMotion}."""
    scene: str
    times: np.ndarray
    bodies: dict

    def most_loaded_frame(self):
        """The index of the frame with the peak element stress."""
        return int(np.argmax(np.max([b.stress.max(axis=1) for b in self.bodies.values()], axis=0)))

    def most_loaded(self):
        """(t, {body: (node positions, elements, element σ_eq)}) at the frame of the peak element stress."""
        n = self.most_loaded_frame()
        return self.times[n], {name: (b.positions[n], b.elements, b.stress[n]) for name, b in self.bodies.items()}


def record_motion(scene, design=None, end_time=None, step_size=None, every=1, coupled=None, coupling=None):
    """The motion of `scene` at `design` (default: its start), values only (module doc): a frame at t = 0, after
    every `every`-th step and after the last.  `end_time` [s] (default: the scene's); `step_size` [s]: the
    mechanism's solver step (default: the scene's); `coupled`: run with the hydraulic cylinder (default: if the
    scene has a co-simulation input; False: its input actuators at zero force); `coupling`: keyword arguments of
    driver.master.cosimulate that replace the scene's (step, command, scheme, stabilise, corrections)."""
    from flexmbs.cosim import MechanismStepper
    from fmu_common.progress import step_count
    from driver.library_slaves import library_pair
    from driver.master import communication_step, cosimulate, valve_command
    from driver.scenes import has_cosimulation_input

    end_time = scene.solver['end_time'] if end_time is None else float(end_time)
    coupled = has_cosimulation_input(scene) if coupled is None else coupled
    solver = None if step_size is None else {'step_size': float(step_size)}
    if coupled:
        mechanism, hydraulics = library_pair(scene, design, mechanism_solver=solver)
        stepper = mechanism.m
        settings = dict(step=communication_step(scene), command=valve_command(scene),
                        stabilise=scene.cosimulation['stabilise'], corrections=scene.cosimulation['corrections'])
        settings |= coupling or {}
        n_steps = step_count(end_time, settings['step'])
    else:
        stepper = MechanismStepper(scene, design, seeds=np.zeros((0, len(scene.design))), solver=solver)
        n_steps = step_count(end_time, stepper.h)                 # the steps of flexmbs.simulation.simulate
    times, frames = [], []

    def record(n):
        if n % every == 0 or n == n_steps:
            times.append(stepper.time)
            frames.append(stepper.deformed_bodies())

    record(0)
    if coupled:
        cosimulate(mechanism, hydraulics, end_time=end_time, k=0, after_step=record, **settings)
    else:
        for n in range(1, n_steps + 1):
            stepper.do_step(stepper.time, stepper.h)
            record(n)
    bodies = {name: BodyMotion(np.asarray(elements, dtype=np.int64), np.array([f[name][0] for f in frames]),
                               np.array([f[name][2] for f in frames]))
              for name, (_, elements, _) in frames[0].items()}
    return Motion(scene.name, np.array(times), bodies)


def _data_array(parent, values, name=None, components=1, kind='Float64'):
    attributes = {'type': kind, 'format': 'ascii'}
    if name is not None:
        attributes['Name'] = name
    if components > 1:
        attributes['NumberOfComponents'] = str(components)
    text = ' '.join(f'{v:.17g}' if kind == 'Float64' else str(int(v)) for v in np.ravel(values))
    SubElement(parent, 'DataArray', attributes).text = text


def _xml(root):
    indent(root)
    return b'<?xml version="1.0"?>\n' + tostring(root) + b'\n'


def vtu_text(positions, elements, displacement, stress, stress_limit):
    """A VTK XML UnstructuredGrid (bytes) of one body at one frame (module doc)."""
    root = Element('VTKFile', type='UnstructuredGrid', version='1.0', byte_order='LittleEndian',
                   header_type='UInt64')
    piece = SubElement(SubElement(root, 'UnstructuredGrid'), 'Piece', NumberOfPoints=str(len(positions)),
                       NumberOfCells=str(len(elements)))
    _data_array(SubElement(piece, 'Points'), positions, components=3)
    cells = SubElement(piece, 'Cells')
    _data_array(cells, elements, 'connectivity', kind='Int64')
    _data_array(cells, 2 * np.arange(1, len(elements) + 1), 'offsets', kind='Int64')
    _data_array(cells, np.full(len(elements), VTK_LINE), 'types', kind='UInt8')
    _data_array(SubElement(piece, 'PointData', Vectors='displacement'), displacement, 'displacement', components=3)
    cell_data = SubElement(piece, 'CellData', Scalars='sigma_eq')
    _data_array(cell_data, stress, 'sigma_eq')
    _data_array(cell_data, stress / stress_limit, 'sigma_eq_over_limit')
    return _xml(root)


def write_vtk(folder, stem, motion, stress_limit):
    """`folder/<stem>.pvd` and `folder/<stem>/<body>_<n>.vtu` (module doc); returns the .pvd path."""
    folder = Path(folder)
    (folder / stem).mkdir(parents=True, exist_ok=True)
    root = Element('VTKFile', type='Collection', version='1.0', byte_order='LittleEndian')
    collection = SubElement(root, 'Collection')
    for part, (name, body) in enumerate(motion.bodies.items()):
        for n, t in enumerate(motion.times):
            file = f'{stem}/{name}_{n:04d}.vtu'
            (folder / file).write_bytes(vtu_text(body.positions[n], body.elements, body.positions[n] - body.positions[0],
                                                 body.stress[n], stress_limit))
            SubElement(collection, 'DataSet', timestep=f'{t:.17g}', group='', part=str(part), name=name, file=file)
    path = folder / f'{stem}.pvd'
    path.write_bytes(_xml(root))
    return path


def animation_frames(motion, most=ANIMATION_FRAMES):
    """Indices of at most `most` frames of `motion`, evenly spaced, the first, the last and the most loaded
    (`Motion.most_loaded`) included."""
    n = len(motion.times)
    even = np.round(np.linspace(0, n - 1, min(n, most - 1))).astype(int)
    return np.unique(np.append(even, motion.most_loaded_frame()))


def write_animation(path, motion, stress_limit, fps=12):
    """The motion as an animated GIF at `path` (matplotlib, off-screen; Pillow writer), the beams coloured by
    σ_eq / σ_lim (viridis, clipped at 1), at most ANIMATION_FRAMES frames (`animation_frames`); returns the path."""
    import matplotlib
    matplotlib.use('Agg')
    import matplotlib.pyplot as plt
    from matplotlib.animation import FuncAnimation, PillowWriter
    from mpl_toolkits.mplot3d.art3d import Line3DCollection

    path = Path(path)
    if path.suffix.lower() != '.gif':
        raise ValueError(f"{path}: the animation is written as a GIF (Pillow); name it *.gif")
    cmap = plt.get_cmap('viridis')
    everything = np.concatenate([b.positions.reshape(-1, 3) for b in motion.bodies.values()])
    low, high = everything.min(axis=0), everything.max(axis=0)
    centre, half = (low + high) / 2, max((high - low).max() / 2, 1e-9)
    fig = plt.figure(figsize=(6.4, 4.8))
    ax = fig.add_subplot(projection='3d')
    ax.set(xlim=(centre[0] - half, centre[0] + half), ylim=(centre[1] - half, centre[1] + half),
           zlim=(centre[2] - half, centre[2] + half), xlabel='x [m]', ylabel='y [m]', zlabel='z [m]')
    lines = {name: ax.add_collection3d(Line3DCollection(body.positions[0][body.elements], linewidths=2.5),
                                       autolim=False) for name, body in motion.bodies.items()}
    fig.colorbar(plt.cm.ScalarMappable(cmap=cmap, norm=plt.Normalize(0, stress_limit / 1e6)), ax=ax, shrink=0.7,
                 label='σ_eq [MPa]')
    title = ax.set_title('')

    def draw(n):
        for name, body in motion.bodies.items():
            lines[name].set_segments(body.positions[n][body.elements])
            lines[name].set_color(cmap(np.minimum(body.stress[n] / stress_limit, 1.0)))
        peak = max(b.stress[n].max() for b in motion.bodies.values())
        title.set_text(f'{motion.scene}: t = {motion.times[n]:.2f} s, max σ_eq {peak / 1e6:.1f} MPa')
        return list(lines.values()) + [title]

    path.parent.mkdir(parents=True, exist_ok=True)
    FuncAnimation(fig, draw, frames=animation_frames(motion), blit=False).save(
        path, writer=PillowWriter(fps=fps), dpi=80)
    plt.close(fig)
    return path


def write_motion(folder, motion, stress_limit=DEFAULT_STRESS_LIMIT, animation=True, stem=None):
    """The VTK series `<stem>.pvd` (+ its .vtu folder) and, with `animation`, `<stem>.gif` in `folder` (stem:
    default `<scene>_motion`): the paths written."""
    stem = stem or f'{motion.scene}_motion'.replace(' ', '_')
    written = [write_vtk(folder, stem, motion, stress_limit)]
    if animation:
        written.append(write_animation(Path(folder) / f'{stem}.gif', motion, stress_limit))
    return written
