"""The FMU pair of a coupled scene: HydraulicCylinder and FlexibleMechanism built for that scene.

build.py builds the mechanism FMU for its default scene; `build_pair(scene)` builds it
for any shipped scene into ``<dest>/<scene>/FlexibleMechanism.fmu`` (the file name stays
the model identifier), passing the scene as pythonfmu's new default of ``__init__``,
with build.py's digest deciding whether a rebuild is needed.
"""
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
for _path in (ROOT, ROOT / 'fmu_src'):        # build.py, and this tree's flexmbs before any installed copy
    if str(_path) not in sys.path:
        sys.path.insert(0, str(_path))

import build  # noqa: E402  (the repository's build.py)

SPECS = {spec.name: spec for spec in build.FMUS}


def build_mechanism(scene, dest=ROOT / 'build', ndir=8, force=False):
    """FlexibleMechanism.fmu wrapping `scene` (a name in models/), rebuilt only when its digest changed."""
    if not _pythonfmu_usable():
        return _in_subprocess('build_mechanism', scene, dest, ndir, force)
    import pythonfmu
    from pythonfmu.builder import FmuBuilder
    spec = SPECS['FlexibleMechanism']
    folder = Path(dest) / scene
    folder.mkdir(parents=True, exist_ok=True)
    fmu, stamp = folder / f'{spec.name}.fmu', folder / f'{spec.name}.fmu.sha256'
    newargs = {'ndir': ndir, 'scene': scene}
    key = build.digest(spec, newargs, pythonfmu.__version__)
    if force or not build.up_to_date(fmu, stamp, key):
        FmuBuilder.build_FMU(ROOT / spec.script, dest=fmu, project_files=[ROOT / p for p in spec.project_files],
                             newargs=newargs)
        stamp.write_text(key + '\n')
    return fmu


def build_pair(scene, dest=ROOT / 'build', ndir=8, force=False):
    """(HydraulicCylinder.fmu, FlexibleMechanism.fmu for `scene`)."""
    if not _pythonfmu_usable():
        return _in_subprocess('build_pair', scene, dest, ndir, force)
    hydraulic = build.build([SPECS['HydraulicCylinder']], Path(dest), ndir, force)[0]
    return hydraulic, build_mechanism(scene, dest, ndir, force)


def _pythonfmu_usable():
    """pythonfmu as installed, with its export binaries.  Once an FMU built by pythonfmu has run in
    this process, `pythonfmu` is the copy in that FMU's resources, which has no binaries: an FMU
    built with it would have none either."""
    import pythonfmu.builder
    return (Path(pythonfmu.builder.__file__).parent / 'resources' / 'binaries').is_dir()


def _in_subprocess(function, scene, dest, ndir, force):
    """Run `function` of this module in a fresh interpreter; returns its FMU paths."""
    import json
    import os
    import subprocess
    code = (f"import json, sys; sys.path[:0] = [{str(ROOT)!r}, {str(ROOT / 'fmu_src')!r}]; "
            f"from driver.fmus import {function}; "
            f"r = {function}({scene!r}, {str(dest)!r}, {ndir}, {force}); "
            f"print(json.dumps([str(x) for x in (r if isinstance(r, tuple) else (r,))]))")
    out = subprocess.run([sys.executable, '-c', code], capture_output=True, text=True, check=True, cwd=ROOT,
                         env=dict(os.environ))
    paths = [Path(p) for p in json.loads(out.stdout.strip().splitlines()[-1])]
    return tuple(paths) if len(paths) > 1 else paths[0]
