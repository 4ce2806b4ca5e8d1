"""The FMU pair of a coupled scene: HydraulicCylinder and FlexibleMechanism built for a scene file.

`build_pair(scene_file)` builds the mechanism FMU for the *contents* of that file (bundled
as its resources/scene.toml, see driver/build_fmus.py) into
``<dest>/scenes/<file stem>-<first 12 hex digits of its SHA-256>/FlexibleMechanism.fmu``
(the file name stays the model identifier): an edited copy of a shipped scene, even
with the same ``[scene] name``, gets its own build, and an unchanged file reuses its build.
The hydraulic FMU goes to ``<dest>/HydraulicCylinder.fmu`` for the default number of
directions; both FMUs for another number go to an ``ndir<n>/`` folder below theirs: a run
with another number of directions does not rebuild the FMUs that other runs are loading.  ``dest`` defaults to the
build folder (`build_fmus.build_folder()`: FLEXDESIGN_BUILD_DIR or ~/.cache/flexdesign/fmus).
"""
import hashlib
import sys
from pathlib import Path

from driver import build_fmus
from driver.build_fmus import DEFAULT_NDIR, SPECS, build_folder


def scene_build_folder(scene_file, dest=None):
    """Where the mechanism FMU for this scene file's contents goes."""
    scene_file = Path(scene_file)
    if not scene_file.is_file():
        raise FileNotFoundError(f"scene file {scene_file} does not exist")
    sha = hashlib.sha256(scene_file.read_bytes()).hexdigest()[:12]
    return Path(dest or build_folder()) / 'scenes' / f'{scene_file.stem}-{sha}'


def hydraulic_build_folder(ndir, dest=None):
    """Where the hydraulic FMU for `ndir` directions goes: `dest` for the default ndir, else dest/ndir<n>."""
    dest = Path(dest or build_folder())
    return dest if ndir == DEFAULT_NDIR else dest / f'ndir{ndir}'


def build_mechanism(scene_file, dest=None, ndir=DEFAULT_NDIR, force=False):
    """FlexibleMechanism.fmu for the scene file `scene_file` and `ndir` directions, rebuilt only when its digest
    changed."""
    if not _pythonfmu_usable():
        return _in_subprocess('build_mechanism', scene_file, dest, ndir, force)
    folder = scene_build_folder(scene_file, dest)
    folder = folder if ndir == DEFAULT_NDIR else folder / f'ndir{ndir}'
    return build_fmus.build([SPECS['FlexibleMechanism']], folder, ndir, force, Path(scene_file))[0]


def build_pair(scene_file, dest=None, ndir=DEFAULT_NDIR, force=False):
    """(HydraulicCylinder.fmu, FlexibleMechanism.fmu for the scene file `scene_file`)."""
    if not _pythonfmu_usable():
        return _in_subprocess('build_pair', scene_file, dest, ndir, force)
    hydraulic = build_fmus.build([SPECS['HydraulicCylinder']], hydraulic_build_folder(ndir, dest), ndir, force)[0]
    return hydraulic, build_mechanism(scene_file, dest, ndir, force)


def _pythonfmu_usable():
    """pythonfmu as installed, with its export binaries.  Once an FMU built by pythonfmu has run in
    this process, `pythonfmu` is the copy in that FMU's resources, which has no binaries: an FMU
    built with it would have none either."""
    import pythonfmu.builder
    return (Path(pythonfmu.builder.__file__).parent / 'resources' / 'binaries').is_dir()


def _in_subprocess(function, scene_file, dest, ndir, force):
    """Run `function` of this module in a fresh interpreter with this process's sys.path; returns its FMU
    paths (its build messages go to this process's stdout)."""
    import json
    import subprocess
    path = [p for p in sys.path if Path(p).name != 'resources']     # not an FMU's resources folder
    code = (f"import json, sys; sys.path[:] = {path!r}; "
            f"from driver.fmus import {function}; "
            f"r = {function}({str(scene_file)!r}, {None if dest is None else str(dest)!r}, {ndir}, {force}); "
            f"print('FMU paths: ' + json.dumps([str(x) for x in (r if isinstance(r, tuple) else (r,))]))")
    out = subprocess.run([sys.executable, '-c', code], capture_output=True, text=True)
    if out.returncode:
        raise build_fmus.BuildError(f"the FMU build in a fresh interpreter failed:\n{out.stderr[-3000:]}")
    lines = out.stdout.strip().splitlines()
    print('\n'.join(lines[:-1]), flush=True)
    paths = [Path(p) for p in json.loads(lines[-1].removeprefix('FMU paths: '))]
    return tuple(paths) if len(paths) > 1 else paths[0]
