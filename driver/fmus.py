"""The FMU pair of a coupled scene: HydraulicCylinder and FlexibleMechanism built for a scene file.

`build_pair(scene_file)` builds the mechanism FMU for the *contents* of that file (bundled
as its resources/scene.toml, see build.py) into
``<dest>/scenes/<file stem>-<first 12 hex digits of its SHA-256>/FlexibleMechanism.fmu``
(the file name stays the model identifier): an edited copy of a shipped scene, even
with the same ``[scene] name``, gets its own build, and an unchanged file reuses its build.
The hydraulic FMU goes to ``<dest>/HydraulicCylinder.fmu`` (build.py's default build) for
build.py's default number of directions, and to ``<dest>/ndir<n>/`` for another one: a run
with another number of directions does not rebuild the FMU that other runs are loading.
"""
import hashlib
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
for _path in (ROOT, ROOT / 'fmu_src'):        # build.py, and this tree's flexmbs before any installed copy
    if str(_path) not in sys.path:
        sys.path.insert(0, str(_path))

import build  # noqa: E402  (the repository's build.py)

SPECS = {spec.name: spec for spec in build.FMUS}


def scene_build_folder(scene_file, dest=ROOT / 'build'):
    """Where the mechanism FMU for this scene file's contents goes."""
    scene_file = Path(scene_file)
    if not scene_file.is_file():
        raise FileNotFoundError(f"scene file {scene_file} does not exist")
    sha = hashlib.sha256(scene_file.read_bytes()).hexdigest()[:12]
    return Path(dest) / 'scenes' / f'{scene_file.stem}-{sha}'


def hydraulic_build_folder(ndir, dest=ROOT / 'build'):
    """Where the hydraulic FMU for `ndir` directions goes: `dest` for build.py's default, else dest/ndir<n>."""
    return Path(dest) if ndir == build.DEFAULT_NDIR else Path(dest) / f'ndir{ndir}'


def build_mechanism(scene_file, dest=ROOT / 'build', ndir=build.DEFAULT_NDIR, force=False):
    """FlexibleMechanism.fmu for the scene file `scene_file`, rebuilt only when its digest changed."""
    if not _pythonfmu_usable():
        return _in_subprocess('build_mechanism', scene_file, dest, ndir, force)
    folder = scene_build_folder(scene_file, dest)
    return build.build([SPECS['FlexibleMechanism']], folder, ndir, force, Path(scene_file))[0]


def build_pair(scene_file, dest=ROOT / 'build', ndir=build.DEFAULT_NDIR, force=False):
    """(HydraulicCylinder.fmu, FlexibleMechanism.fmu for the scene file `scene_file`)."""
    if not _pythonfmu_usable():
        return _in_subprocess('build_pair', scene_file, dest, ndir, force)
    hydraulic = build.build([SPECS['HydraulicCylinder']], hydraulic_build_folder(ndir, dest), ndir, force)[0]
    return hydraulic, build_mechanism(scene_file, dest, ndir, force)


def _pythonfmu_usable():
    """pythonfmu as installed, with its export binaries.  Once an FMU built by pythonfmu has run in
    this process, `pythonfmu` is the copy in that FMU's resources, which has no binaries: an FMU
    built with it would have none either."""
    import pythonfmu.builder
    return (Path(pythonfmu.builder.__file__).parent / 'resources' / 'binaries').is_dir()


def _in_subprocess(function, scene_file, dest, ndir, force):
    """Run `function` of this module in a fresh interpreter; returns its FMU paths."""
    import json
    import os
    import subprocess
    code = (f"import json, sys; sys.path[:0] = [{str(ROOT)!r}, {str(ROOT / 'fmu_src')!r}]; "
            f"from driver.fmus import {function}; "
            f"r = {function}({str(scene_file)!r}, {str(dest)!r}, {ndir}, {force}); "
            f"print(json.dumps([str(x) for x in (r if isinstance(r, tuple) else (r,))]))")
    out = subprocess.run([sys.executable, '-c', code], capture_output=True, text=True, check=True, cwd=ROOT,
                         env=dict(os.environ))
    paths = [Path(p) for p in json.loads(out.stdout.strip().splitlines()[-1])]
    return tuple(paths) if len(paths) > 1 else paths[0]
