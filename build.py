#!/usr/bin/env python3
"""Build every FMU of the project into build/ (FMI 2.0 co-simulation, pythonfmu).

    python build.py                 # build what changed (idempotent)
    python build.py --force         # rebuild all
    python build.py --ndir 4        # number of design directions (default $FMU_NDIR or 8)
    python build.py --dest DIR      # another output folder
    python build.py --scene FILE    # the mechanism FMU for another scene file

Each FMU is a :class:`FmuSpec` in ``FMUS``: the pythonfmu script, the project files
and packages bundled next to it in the FMU's ``resources/`` folder (which pythonfmu
puts on ``sys.path``, so a bundled package imports as in the repository), whether
its ``__init__`` takes the build-wide number of design directions ``ndir`` (passed
to pythonfmu as the new default of that argument), and whether it bundles a scene
file: the mechanism FMU carries the scene it is built for as ``resources/scene.toml``
(default ``models/tyrolean_weir.toml``), so its contents, not its name, decide the
build, and the installed packages it needs at run time.  An FMU is rebuilt only when a
digest of its sources, the wrapper sources, its scene file, the build arguments and the
pythonfmu version has changed (stored in ``<dest>/<name>.fmu.sha256``).  Builds are safe to run
concurrently (parallel test workers, two shells): a build into ``dest`` holds an exclusive lock on
``<dest>/.build.lock``, and the compiled wrapper, cached once per interpreter in
``build/.wrapper/`` for every destination, is compiled under the lock of that cache.

pythonfmu writes the FMU; :func:`build_fmu` then replaces its binary by the corrected
pythonfmu wrapper (fmu_wrapper/: upstream's C++ sources plus a documented patch,
compiled here with g++ against this interpreter's libpython; linux64 only, so the
stock win64 binary is dropped) and adds ``resources/requirements.json`` (Python
version and packages, checked by the FMU when it is loaded) and ``resources/guid.txt``
(the GUID, which the wrapper compares with the host's at fmi2Instantiate).
"""
from __future__ import annotations

import argparse
import contextlib
import fcntl
import hashlib
import importlib.metadata
import json
import os
import shutil
import subprocess
import sys
import sysconfig
import tempfile
import xml.etree.ElementTree as ET
import zipfile
from dataclasses import dataclass
from pathlib import Path

ROOT = Path(__file__).resolve().parent
WRAPPER = ROOT / "fmu_wrapper"
WRAPPER_SOURCES = WRAPPER / "pythonfmu-0.7.0"
WRAPPER_PATCH = WRAPPER / "pythonfmu-0.7.0-flexdesign.patch"
#: the compiled wrappers, one per interpreter and wrapper source digest, shared by every build destination
WRAPPER_CACHE = ROOT / "build" / ".wrapper"
LOCK_FILE = ".build.lock"


@dataclass(frozen=True)
class FmuSpec:
    """One FMU: name (model identifier, file <name>.fmu), script, bundled files, run-time packages, ndir
    argument, and whether it bundles the scene file it is built for as resources/scene.toml."""

    name: str
    script: str
    project_files: tuple[str, ...] = ()
    requirements: tuple[str, ...] = ()
    takes_ndir: bool = True
    bundles_scene: bool = False


BOUNDARY = ("fmu_src/fmu_boundary.py", "fmu_src/fmi_xml.py")       # the FMI boundary both adapters share
KERNEL_LOADER = "fmu_src/kernel_loader.py"                         # the numba kernel cache both packages use
FMUS = [
    FmuSpec("HydraulicCylinder", "hydraulics/hydraulic_cylinder_fmu.py", ("hydraulics", KERNEL_LOADER, *BOUNDARY),
            ("numpy", "CoolProp", "numba")),
    FmuSpec("FlexibleMechanism", "fmu_src/mechanism_fmu.py",
            ("fmu_src/flexmbs", KERNEL_LOADER, *BOUNDARY, "models"),
            ("numpy", "scipy", "numba", "threadpoolctl"), bundles_scene=True),
]
#: number of design directions of a build unless told otherwise
DEFAULT_NDIR = 8
#: the scene of the default mechanism build (the scene the driver optimises)
DEFAULT_SCENE = ROOT / "models" / "tyrolean_weir.toml"
#: name of the bundled scene file in the FMU's resources
BUNDLED_SCENE = "scene.toml"


def _sources(spec: FmuSpec) -> list[Path]:
    """Script, every file of the bundled project files and the wrapper sources, sorted, without caches."""
    files = [ROOT / spec.script]
    for entry in (*spec.project_files, WRAPPER.name):
        path = ROOT / entry
        files += sorted(p for p in path.rglob("*") if p.is_file() and "__pycache__" not in p.parts
                        and p.suffix != ".pyc") if path.is_dir() else [path]
    return files


def digest(spec: FmuSpec, newargs: dict, pythonfmu_version: str, scene: Path | None = None) -> str:
    """SHA-256 over source paths and contents, the bundled scene's contents, build arguments and
    pythonfmu version."""
    h = hashlib.sha256(f"{spec}|{sorted(newargs.items())}|{pythonfmu_version}".encode())
    for f in _sources(spec):
        h.update(str(f.relative_to(ROOT)).encode())
        h.update(f.read_bytes())
    if scene is not None:
        h.update(b"scene:" + Path(scene).read_bytes())
    return h.hexdigest()


def up_to_date(fmu: Path, stamp: Path, key: str) -> bool:
    """The FMU exists, its stamp matches the digest, and it carries its linux64 binary."""
    if not (fmu.exists() and stamp.exists() and stamp.read_text().strip() == key):
        return False
    with zipfile.ZipFile(fmu) as z:
        return any(n.startswith("binaries/linux64/") for n in z.namelist())


@contextlib.contextmanager
def exclusive_lock(folder: Path):
    """Hold an exclusive advisory lock (flock) on ``<folder>/.build.lock``: one build per folder at a time,
    across processes; released when the block ends or the process dies."""
    folder.mkdir(parents=True, exist_ok=True)
    with open(folder / LOCK_FILE, "a") as handle:
        fcntl.flock(handle, fcntl.LOCK_EX)
        try:
            yield
        finally:
            fcntl.flock(handle, fcntl.LOCK_UN)


def wrapper_library(cache: Path = WRAPPER_CACHE) -> Path:
    """The corrected pythonfmu wrapper for this interpreter, compiled once into ``cache``.

    Upstream sources + patch (fmu_wrapper/README.md), linked against this interpreter's
    libpython (found at run time through RUNPATH), which the wrapper starts as this
    interpreter (PYTHONFMU_PYTHON_EXECUTABLE) when the host is not Python.
    """
    cfg = sysconfig.get_config_vars()
    if not cfg.get("Py_ENABLE_SHARED"):
        sys.exit(f"build.py: {sys.executable} has no shared libpython; the FMU wrapper links it")
    libdir, version = cfg["LIBDIR"], cfg["LDVERSION"]
    command = ["g++", "-shared", "-fPIC", "-O2", "-std=c++17", "-Isrc", f"-I{sysconfig.get_paths()['include']}",
               f'-DPYTHONFMU_PYTHON_EXECUTABLE="{sys.executable}"', "src/pythonfmu/fmi2.cpp",
               "src/pythonfmu/PySlaveInstance.cpp", "-o", "libpythonfmu-export.so", f"-L{libdir}",
               f"-lpython{version}", f"-Wl,-rpath,{libdir}"]
    h = hashlib.sha256(" ".join(command).encode())
    for f in sorted(p for p in WRAPPER.rglob("*") if p.is_file()):
        h.update(f.read_bytes())
    library = cache / h.hexdigest()[:16] / "libpythonfmu-export.so"
    with exclusive_lock(cache):
        if not library.exists():
            _compile_wrapper(command, library)
    return library


def _compile_wrapper(command: list[str], library: Path):
    """Patch a copy of the upstream wrapper sources and compile them with ``command`` into ``library``."""
    if shutil.which("g++") is None:
        sys.exit("build.py: g++ is needed to compile the FMU wrapper (apt-get install g++)")
    with tempfile.TemporaryDirectory() as tmp:
        work = Path(tmp) / "wrapper"
        shutil.copytree(WRAPPER_SOURCES, work)
        subprocess.run(["patch", "-p1", "--quiet", "-i", str(WRAPPER_PATCH)], cwd=work, check=True)
        subprocess.run(command, cwd=work, check=True)
        library.parent.mkdir(parents=True, exist_ok=True)
        os.replace(work / "libpythonfmu-export.so", library)


def requirements(spec: FmuSpec) -> dict:
    """resources/requirements.json: Python major.minor and the packages with the versions built with."""
    return dict(fmu=spec.name, python=f"{sys.version_info.major}.{sys.version_info.minor}",
                packages={p: importlib.metadata.version(p) for p in spec.requirements})


def build_fmu(spec: FmuSpec, fmu: Path, newargs: dict | None = None, scene: Path | None = None) -> Path:
    """Build one FMU to the path ``fmu`` (bundling the scene file ``scene`` as resources/scene.toml):
    pythonfmu, then the corrected wrapper, requirements.json and guid.txt."""
    from pythonfmu.builder import FmuBuilder
    for path in (ROOT / "fmu_src", ROOT):          # the adapters import fmu_boundary, fmi_xml, flexmbs
        if str(path) not in sys.path:
            sys.path.insert(0, str(path))
    library = wrapper_library()
    binary = f"binaries/linux64/{spec.name}.so"
    with tempfile.TemporaryDirectory(dir=fmu.parent) as tmp:
        files = [ROOT / p for p in spec.project_files]
        if scene is not None:
            files.append(Path(tmp) / BUNDLED_SCENE)
            shutil.copyfile(scene, files[-1])
        stock = FmuBuilder.build_FMU(ROOT / spec.script, dest=Path(tmp) / fmu.name, project_files=files,
                                     newargs=newargs or None)
        out = Path(tmp) / "fmu.zip"
        with zipfile.ZipFile(stock) as src, zipfile.ZipFile(out, "w", zipfile.ZIP_DEFLATED) as dst:
            for name in src.namelist():
                if not name.startswith("binaries/"):
                    dst.writestr(name, src.read(name))
            guid = ET.fromstring(src.read("modelDescription.xml")).get("guid")
            dst.writestr("resources/guid.txt", guid + "\n")           # checked by the wrapper's fmi2Instantiate
            dst.write(library, binary)
            dst.writestr("resources/requirements.json", json.dumps(requirements(spec), indent=1) + "\n")
        os.replace(out, fmu)
    return fmu


def build(specs=FMUS, dest: Path = ROOT / "build", ndir: int = DEFAULT_NDIR, force: bool = False,
          scene: Path = DEFAULT_SCENE) -> list[Path]:
    """Build the FMUs of ``specs`` into ``dest`` (the mechanism for the scene file ``scene``);
    skip those whose digest is unchanged."""
    try:
        import pythonfmu
    except ImportError:
        sys.exit("build.py: pythonfmu is not installed; install it with `pip install pythonfmu` "
                 "(the project needs pythonfmu>=0.6.5)")
    dest = Path(dest).resolve()
    dest.mkdir(parents=True, exist_ok=True)
    scene = Path(scene).resolve()
    if any(spec.bundles_scene for spec in specs) and not scene.is_file():
        sys.exit(f"build.py: scene file {scene} does not exist")
    built = []
    with exclusive_lock(dest):
        for spec in specs:
            fmu = dest / f"{spec.name}.fmu"
            stamp = dest / f"{spec.name}.fmu.sha256"
            newargs = {"ndir": ndir} if spec.takes_ndir else {}
            key = digest(spec, newargs, pythonfmu.__version__, scene if spec.bundles_scene else None)
            if not force and up_to_date(fmu, stamp, key):
                print(f"{fmu}: up to date")
            else:
                build_fmu(spec, fmu, newargs, scene if spec.bundles_scene else None)
                stamp.write_text(key + "\n")
                what = [f"{k}={v}" for k, v in newargs.items()] + ([f"scene {scene}"] if spec.bundles_scene else [])
                print(f"{fmu}: built ({', '.join(what) or 'no build arguments'})")
            built.append(fmu)
    return built


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description="Build every FMU of the project.")
    parser.add_argument("--dest", type=Path, default=ROOT / "build", help="output folder (default build/)")
    parser.add_argument("--ndir", type=int, default=int(os.environ.get("FMU_NDIR", DEFAULT_NDIR)),
                        help="number of design directions (default $FMU_NDIR or 8)")
    parser.add_argument("--force", action="store_true", help="rebuild even if the sources are unchanged")
    parser.add_argument("--scene", type=Path, default=DEFAULT_SCENE,
                        help="scene file the mechanism FMU is built for (default models/tyrolean_weir.toml)")
    args = parser.parse_args(argv)
    if args.ndir < 1:
        parser.error("--ndir must be >= 1")
    build(FMUS, args.dest, args.ndir, args.force, args.scene)
    return 0


if __name__ == "__main__":
    sys.exit(main())
