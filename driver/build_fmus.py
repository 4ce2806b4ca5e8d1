"""`python -m driver build`: build the project's FMUs (FMI 2.0 co-simulation, pythonfmu).

    python -m driver build                 # build what changed (idempotent)
    python -m driver build --force         # rebuild all
    python -m driver build --ndir 4        # number of design directions (default $FMU_NDIR or 8)
    python -m driver build --dest DIR      # another output folder
    python -m driver build --scene FILE    # the mechanism FMU for another scene file

(`python build.py ...` in a checkout runs the same.)  The FMUs go to `--dest`, by default the
build folder `build_folder()`: `FLEXDESIGN_BUILD_DIR`, else `$XDG_CACHE_HOME/flexdesign/fmus`,
else `~/.cache/flexdesign/fmus` — never the installed package or the source tree.

Each FMU is a :class:`FmuSpec` in ``FMUS``: the pythonfmu script, the modules, packages and
shipped folders bundled next to it in the FMU's ``resources/`` folder (which pythonfmu puts on
``sys.path``, so a bundled package imports as installed), whether its ``__init__`` takes the
build-wide number of design directions ``ndir`` (passed to pythonfmu as the new default of that
argument), and whether it bundles a scene file: the mechanism FMU carries the scene it is built
for as ``resources/scene.toml`` (default: the shipped ``tyrolean_weir``), so its contents, not
its name, decide the build, and the installed packages it needs at run time.  Sources are found
where Python imports them from (`importlib`), and the shipped scenes and wrapper sources where
the package keeps them (`shipped`), so a build works from a checkout, an editable install or a
wheel alike.  An FMU is rebuilt only when a digest of its sources, the wrapper sources, its scene
file, the build arguments and the pythonfmu version has changed (stored in
``<dest>/<name>.fmu.sha256``).  Builds are safe to run concurrently (parallel test workers, two
shells): a build into ``dest`` holds an exclusive lock on ``<dest>/.build.lock``, and the compiled
wrapper, cached once per interpreter in ``<build folder>/.wrapper/`` for every destination, is
compiled under the lock of that cache.

pythonfmu writes the FMU; :func:`build_fmu` then replaces its binary by the corrected pythonfmu
wrapper (fmu_wrapper/: upstream's C++ sources plus a documented patch, applied here in Python and
compiled with g++ against this interpreter's shared libpython; linux64 only, so the stock win64
binary is dropped) and adds ``resources/requirements.json`` (Python version and packages, checked by
the FMU when it is loaded) and ``resources/guid.txt`` (the GUID, which the wrapper compares with the
host's at fmi2Instantiate).  What a build needs beyond Python (g++, a shared libpython, pythonfmu) is
checked before anything is built (`missing_prerequisites`); a failed build raises `BuildError`.
"""
from __future__ import annotations

import contextlib
import fcntl
import hashlib
import importlib.machinery
import importlib.metadata
import importlib.util
import json
import os
import re
import shutil
import subprocess
import sys
import sysconfig
import tempfile
import time
import xml.etree.ElementTree as ET
import zipfile
from dataclasses import dataclass
from pathlib import Path

PACKAGE = Path(__file__).resolve().parent
WRAPPER_VERSION = "pythonfmu-0.7.0"
LOCK_FILE = ".build.lock"
#: seconds between the lines that tell a long compile is still running
HEARTBEAT = 4.0
#: number of design directions of a build unless told otherwise
DEFAULT_NDIR = 8
#: the shipped scene of the default mechanism build (the scene the driver optimises)
DEFAULT_SCENE_NAME = "tyrolean_weir"
#: name of the bundled scene file in the FMU's resources
BUNDLED_SCENE = "scene.toml"


class BuildError(RuntimeError):
    """An FMU cannot be built; the message names what is missing and how to get it."""


def shipped(folder: str) -> Path:
    """A folder the package ships (``models``, ``fmu_wrapper``): inside the installed package
    (``driver/<folder>``, pyproject.toml's package data), else in the checkout next to ``driver/``."""
    installed = PACKAGE / folder
    return installed if installed.is_dir() else PACKAGE.parent / folder


def build_folder() -> Path:
    """Where FMUs are built by default (see the module docstring)."""
    base = os.environ.get("FLEXDESIGN_BUILD_DIR")
    if base:
        return Path(base)
    return Path(os.environ.get("XDG_CACHE_HOME") or Path.home() / ".cache") / "flexdesign" / "fmus"


def default_scene() -> Path:
    return shipped("models") / f"{DEFAULT_SCENE_NAME}.toml"


def module_source(name: str) -> Path:
    """The file (module) or folder (package) Python imports top-level `name` from, without importing it and
    never the copy in a loaded FMU's resources folder (on sys.path and in sys.modules once an FMU has run in
    this process; the folder goes when the FMU is freed)."""
    path = [p for p in sys.path if Path(p).name != "resources"]
    spec = None
    for finder in sys.meta_path:                 # the path finder and an editable install's finder
        if spec is None and hasattr(finder, "find_spec"):
            spec = finder.find_spec(name, path if finder is importlib.machinery.PathFinder else None)
    if spec is None or spec.origin is None:
        raise BuildError(f"cannot find the module {name!r} that the FMUs bundle; install flexdesign "
                         f"(pip install .) or run from a checkout with fmu_src on sys.path")
    origin = Path(spec.origin)
    return origin.parent if spec.submodule_search_locations is not None else origin


@dataclass(frozen=True)
class FmuSpec:
    """One FMU: name (model identifier, file <name>.fmu), its script (package, file name), the modules and
    packages and the shipped folders it bundles, run-time packages, ndir argument, and whether it bundles
    the scene file it is built for as resources/scene.toml."""

    name: str
    script: tuple[str | None, str]
    modules: tuple[str, ...] = ()
    folders: tuple[str, ...] = ()
    requirements: tuple[str, ...] = ()
    takes_ndir: bool = True
    bundles_scene: bool = False

    def script_path(self) -> Path:
        package, file = self.script
        return (module_source(package) / file) if package else module_source(Path(file).stem)

    def project_files(self) -> list[Path]:
        """The files and folders put into resources/ (each under its own name)."""
        return [module_source(m) for m in self.modules] + [shipped(f) for f in self.folders]


#: the package both FMUs bundle (FMI boundary, modelDescription additions, kernel cache, step count and progress)
SHARED = "fmu_common"
FMUS = [
    FmuSpec("HydraulicCylinder", ("hydraulics", "hydraulic_cylinder_fmu.py"), ("hydraulics", SHARED),
            requirements=("numpy", "CoolProp", "numba")),
    FmuSpec("FlexibleMechanism", (None, "mechanism_fmu.py"), ("flexmbs", SHARED), ("models",),
            ("numpy", "scipy", "numba", "threadpoolctl"), bundles_scene=True),
]
SPECS = {spec.name: spec for spec in FMUS}


# ------------------------------------------------------------------------------------ prerequisites
def missing_prerequisites(which=shutil.which, config=None) -> list[str]:
    """What a build needs beyond Python and is missing, each with how to get it."""
    config = sysconfig.get_config_vars() if config is None else config
    missing = []
    if which("g++") is None:
        missing.append("g++ (the C++ compiler of the FMU wrapper): Debian/Ubuntu `apt-get install g++`, "
                       "Fedora `dnf install gcc-c++`")
    library = Path(config.get("LIBDIR") or "") / (config.get("LDLIBRARY") or "")
    if not config.get("Py_ENABLE_SHARED") or not library.is_file():
        missing.append(f"a shared libpython for {sys.executable} (the FMU wrapper links it; found: "
                       f"{'none' if not config.get('Py_ENABLE_SHARED') else f'no {library}'}): Debian/Ubuntu "
                       f"`apt-get install libpython{config.get('VERSION', '3')}`, pyenv "
                       f"`PYTHON_CONFIGURE_OPTS=--enable-shared pyenv install ...`, or a Python built with "
                       f"--enable-shared")
    if importlib.util.find_spec("pythonfmu") is None:
        missing.append("pythonfmu (>= 0.6.5): `pip install pythonfmu`")
    return missing


def check_prerequisites() -> None:
    """BuildError naming every missing prerequisite, if any."""
    missing = missing_prerequisites()
    if missing:
        raise BuildError("building the FMUs needs " + "; and ".join(missing))


# ------------------------------------------------------------------------------------ the wrapper
def apply_patch(patch: str, folder: Path) -> None:
    """Apply a unified diff (``diff -ru a/... b/...``, paths below `folder` after the first component) to the
    files in `folder`; every hunk's context must match exactly at its line (BuildError otherwise)."""
    files = re.split(r"^--- ", patch, flags=re.M)[1:]
    for block in files:
        lines = block.splitlines(keepends=True)
        target = folder / lines[1].split("\t")[0].split(None, 1)[1].strip().split("/", 1)[1]   # +++ b/<path>
        text = target.read_text().splitlines(keepends=True)
        out, pos, i = [], 0, 2
        while i < len(lines):
            header = re.match(r"@@ -(\d+)(?:,(\d+))? \+\d+(?:,\d+)? @@", lines[i])
            if not header:
                raise BuildError(f"{target.name}: cannot read the patch line {lines[i]!r}")
            start, old, new = int(header.group(1)) - 1, [], []
            i += 1
            while i < len(lines) and not lines[i].startswith("@@"):
                tag, body = lines[i][0], lines[i][1:]
                if tag in " -":
                    old.append(body)
                if tag in " +":
                    new.append(body)
                i += 1
            if text[start:start + len(old)] != old:
                raise BuildError(f"{target}: the patch hunk at line {start + 1} does not match the sources")
            out += text[pos:start] + new
            pos = start + len(old)
        target.write_text("".join(out + text[pos:]))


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


def wrapper_library(cache: Path | None = None) -> Path:
    """The corrected pythonfmu wrapper for this interpreter, compiled once into ``cache``
    (default ``<build folder>/.wrapper``).

    Upstream sources + patch (fmu_wrapper/README.md), linked against this interpreter's
    libpython (found at run time through RUNPATH), which the wrapper starts as this
    interpreter (PYTHONFMU_PYTHON_EXECUTABLE) when the host is not Python.
    """
    cache = build_folder() / ".wrapper" if cache is None else cache
    wrapper = shipped("fmu_wrapper")
    cfg = sysconfig.get_config_vars()
    libdir, version = cfg["LIBDIR"], cfg["LDVERSION"]
    command = ["g++", "-shared", "-fPIC", "-O2", "-std=c++17", "-Isrc", f"-I{sysconfig.get_paths()['include']}",
               f'-DPYTHONFMU_PYTHON_EXECUTABLE="{sys.executable}"', "src/pythonfmu/fmi2.cpp",
               "src/pythonfmu/PySlaveInstance.cpp", "-o", "libpythonfmu-export.so", f"-L{libdir}",
               f"-lpython{version}", f"-Wl,-rpath,{libdir}"]
    h = hashlib.sha256(" ".join(command).encode())
    for f in sorted(p for p in wrapper.rglob("*") if p.is_file() and "__pycache__" not in p.parts):
        h.update(f.read_bytes())
    library = cache / h.hexdigest()[:16] / "libpythonfmu-export.so"
    with exclusive_lock(cache):
        if not library.exists():
            print(f"compiling the FMU wrapper ({WRAPPER_VERSION} + patch, g++; once per interpreter) into "
                  f"{library.parent} ...", flush=True)
            t0 = time.perf_counter()
            _compile_wrapper(wrapper, command, library)
            print(f"  compiled the FMU wrapper in {time.perf_counter() - t0:.1f} s", flush=True)
    return library


def _compile_wrapper(wrapper: Path, command: list[str], library: Path):
    """Patch a copy of the upstream wrapper sources and compile them with ``command`` into ``library``."""
    with tempfile.TemporaryDirectory() as tmp:
        work = Path(tmp) / "wrapper"
        shutil.copytree(wrapper / WRAPPER_VERSION, work)
        apply_patch((wrapper / f"{WRAPPER_VERSION}-flexdesign.patch").read_text(), work)
        with tempfile.TemporaryFile("w+") as errors:
            compiler = subprocess.Popen(command, cwd=work, stdout=subprocess.DEVNULL, stderr=errors, text=True)
            t0 = time.perf_counter()
            while True:
                try:
                    code = compiler.wait(timeout=HEARTBEAT)
                    break
                except subprocess.TimeoutExpired:
                    print(f"  ... still compiling the FMU wrapper ({time.perf_counter() - t0:.0f} s)", flush=True)
            if code:
                errors.seek(0)
                raise BuildError(f"g++ could not compile the FMU wrapper:\n{errors.read()[-3000:]}")
        library.parent.mkdir(parents=True, exist_ok=True)
        os.replace(work / "libpythonfmu-export.so", library)


# ------------------------------------------------------------------------------------ one FMU
def _sources(spec: FmuSpec) -> list[tuple[str, Path]]:
    """(name in the digest, file) of the script, every bundled file and the wrapper sources, sorted, without
    caches."""
    files = [(spec.script[1], spec.script_path())]
    for entry in (*spec.project_files(), shipped("fmu_wrapper")):
        if entry.is_dir():
            files += sorted((f"{entry.name}/{p.relative_to(entry)}", p) for p in entry.rglob("*")
                            if p.is_file() and "__pycache__" not in p.parts and p.suffix != ".pyc")
        else:
            files.append((entry.name, entry))
    return files


def digest(spec: FmuSpec, newargs: dict, pythonfmu_version: str, scene: Path | None = None) -> str:
    """SHA-256 over source names and contents, the bundled scene's contents, build arguments and
    pythonfmu version."""
    h = hashlib.sha256(f"{spec}|{sorted(newargs.items())}|{pythonfmu_version}".encode())
    for name, f in _sources(spec):
        h.update(name.encode())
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


def requirements(spec: FmuSpec) -> dict:
    """resources/requirements.json: Python major.minor and the packages with the versions built with."""
    return dict(fmu=spec.name, python=f"{sys.version_info.major}.{sys.version_info.minor}",
                packages={p: importlib.metadata.version(p) for p in spec.requirements})


@contextlib.contextmanager
def _script_importable(script: Path):
    """The FMU script importable under its module name from its own file while pythonfmu builds: its `newargs`
    rewrite imports the module by name and cuts the script's source at the line numbers of what it imported, so
    a copy of the module from a loaded FMU's resources folder (in sys.modules and on sys.path once an FMU ran in
    this process, with pythonfmu's own rewrite of its defaults) would corrupt the script."""
    name, folder = script.stem, str(script.parent)
    loaded = sys.modules.get(name)
    if loaded is not None and Path(getattr(loaded, "__file__", "") or "").resolve() != script.resolve():
        del sys.modules[name]
    sys.path.insert(0, folder)
    try:
        yield
    finally:
        sys.path.remove(folder)


def build_fmu(spec: FmuSpec, fmu: Path, newargs: dict | None = None, scene: Path | None = None) -> Path:
    """Build one FMU to the path ``fmu`` (bundling the scene file ``scene`` as resources/scene.toml):
    pythonfmu, then the corrected wrapper, requirements.json and guid.txt."""
    from pythonfmu.builder import FmuBuilder
    library = wrapper_library()
    binary = f"binaries/linux64/{spec.name}.so"
    with tempfile.TemporaryDirectory(dir=fmu.parent) as tmp:
        files = spec.project_files()
        if scene is not None:
            files.append(Path(tmp) / BUNDLED_SCENE)
            shutil.copyfile(scene, files[-1])
        with _script_importable(spec.script_path()):
            stock = FmuBuilder.build_FMU(spec.script_path(), dest=Path(tmp) / fmu.name, project_files=files,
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


def build(specs=FMUS, dest: Path | None = None, ndir: int = DEFAULT_NDIR, force: bool = False,
          scene: Path | None = None) -> list[Path]:
    """Build the FMUs of ``specs`` into ``dest`` (default: the build folder; the mechanism for the scene
    file ``scene``, default the shipped tyrolean_weir); skip those whose digest is unchanged.  Each FMU
    built is announced before and after (a build takes seconds)."""
    dest = Path(build_folder() if dest is None else dest).resolve()
    scene = Path(default_scene() if scene is None else scene).resolve()
    if any(spec.bundles_scene for spec in specs) and not scene.is_file():
        raise BuildError(f"scene file {scene} does not exist")
    if importlib.util.find_spec("pythonfmu") is None:
        check_prerequisites()
    import pythonfmu
    try:
        dest.mkdir(parents=True, exist_ok=True)
    except OSError as err:
        raise BuildError(f"cannot create the build folder {dest} ({err}); set FLEXDESIGN_BUILD_DIR to a writable "
                         f"folder") from None
    built = []
    with exclusive_lock(dest):
        for spec in specs:
            fmu = dest / f"{spec.name}.fmu"
            stamp = dest / f"{spec.name}.fmu.sha256"
            newargs = {"ndir": ndir} if spec.takes_ndir else {}
            bundled = scene if spec.bundles_scene else None
            key = digest(spec, newargs, pythonfmu.__version__, bundled)
            if not force and up_to_date(fmu, stamp, key):
                print(f"{fmu}: up to date", flush=True)
            else:
                check_prerequisites()
                what = [f"{k}={v}" for k, v in newargs.items()] + ([f"scene {scene}"] if bundled else [])
                print(f"building {fmu} ({', '.join(what) or 'no build arguments'}) ...", flush=True)
                t0 = time.perf_counter()
                build_fmu(spec, fmu, newargs, bundled)
                stamp.write_text(key + "\n")
                print(f"{fmu}: built in {time.perf_counter() - t0:.1f} s", flush=True)
            built.append(fmu)
    return built


# ------------------------------------------------------------------------------------ CLI
def add_arguments(parser):
    parser.add_argument("--dest", type=Path, default=None,
                        help="output folder (default $FLEXDESIGN_BUILD_DIR or ~/.cache/flexdesign/fmus)")
    parser.add_argument("--ndir", type=int, default=int(os.environ.get("FMU_NDIR", DEFAULT_NDIR)),
                        help="number of design directions (default $FMU_NDIR or 8)")
    parser.add_argument("--force", action="store_true", help="rebuild even if the sources are unchanged")
    parser.add_argument("--scene", type=Path, default=None,
                        help=f"scene file the mechanism FMU is built for (default: the shipped {DEFAULT_SCENE_NAME})")


def run(args) -> int:
    if args.ndir < 1:
        print("error: --ndir must be >= 1", file=sys.stderr)
        return 2
    try:
        build(FMUS, args.dest, args.ndir, args.force, args.scene)
    except BuildError as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 1
    return 0
