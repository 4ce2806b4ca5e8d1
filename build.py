#!/usr/bin/env python3
"""Build every FMU of the project into build/ (FMI 2.0 co-simulation, pythonfmu).

    python build.py                 # build what changed (idempotent)
    python build.py --force         # rebuild all
    python build.py --ndir 4        # number of design directions (default $FMU_NDIR or 8)
    python build.py --dest DIR      # another output folder

Each FMU is a :class:`FmuSpec` in ``FMUS``: the pythonfmu script, the project files
and packages bundled next to it in the FMU's ``resources/`` folder (which pythonfmu
puts on ``sys.path``, so a bundled package imports as in the repository), and whether
its ``__init__`` takes the build-wide number of design directions ``ndir`` (passed
to pythonfmu as the new default of that argument).  An FMU is rebuilt only when a
digest of its sources, the build arguments and the pythonfmu version has changed
(stored in ``<dest>/<name>.fmu.sha256``).
"""
from __future__ import annotations

import argparse
import hashlib
import os
import sys
import tempfile
from dataclasses import dataclass
from pathlib import Path

ROOT = Path(__file__).resolve().parent


@dataclass(frozen=True)
class FmuSpec:
    """One FMU: name (model identifier, file <name>.fmu), script, bundled files, ndir argument."""

    name: str
    script: str
    project_files: tuple[str, ...] = ()
    takes_ndir: bool = True


FMUS = [
    FmuSpec("HydraulicCylinder", "hydraulics/hydraulic_cylinder_fmu.py", ("hydraulics",)),
    FmuSpec("FlexibleMechanism", "fmu_src/mechanism_fmu.py", ("fmu_src/flexmbs", "fmu_src/fmi_xml.py", "models")),
]


def _sources(spec: FmuSpec) -> list[Path]:
    """Script and every file of the bundled project files, sorted, without caches."""
    files = [ROOT / spec.script]
    for entry in spec.project_files:
        path = ROOT / entry
        files += sorted(p for p in path.rglob("*") if p.is_file() and "__pycache__" not in p.parts
                        and p.suffix != ".pyc") if path.is_dir() else [path]
    return files


def digest(spec: FmuSpec, newargs: dict, pythonfmu_version: str) -> str:
    """SHA-256 over source paths and contents, build arguments and pythonfmu version."""
    h = hashlib.sha256(f"{spec}|{sorted(newargs.items())}|{pythonfmu_version}".encode())
    for f in _sources(spec):
        h.update(str(f.relative_to(ROOT)).encode())
        h.update(f.read_bytes())
    return h.hexdigest()


def up_to_date(fmu: Path, stamp: Path, key: str) -> bool:
    """The FMU exists, its stamp matches the digest, and it carries its linux64 binary."""
    import zipfile
    if not (fmu.exists() and stamp.exists() and stamp.read_text().strip() == key):
        return False
    with zipfile.ZipFile(fmu) as z:
        return any(n.startswith("binaries/linux64/") for n in z.namelist())


def build(specs=FMUS, dest: Path = ROOT / "build", ndir: int = 8, force: bool = False) -> list[Path]:
    """Build the FMUs of ``specs`` into ``dest``; skip those whose digest is unchanged."""
    try:
        import pythonfmu
        from pythonfmu.builder import FmuBuilder
    except ImportError:
        sys.exit("build.py: pythonfmu is not installed; install it with `pip install pythonfmu` "
                 "(the project needs pythonfmu>=0.6.5)")
    if str(ROOT) not in sys.path:
        sys.path.insert(0, str(ROOT))
    dest = Path(dest).resolve()
    dest.mkdir(parents=True, exist_ok=True)
    built = []
    for spec in specs:
        fmu = dest / f"{spec.name}.fmu"
        stamp = dest / f"{spec.name}.fmu.sha256"
        newargs = {"ndir": ndir} if spec.takes_ndir else {}
        key = digest(spec, newargs, pythonfmu.__version__)
        if not force and up_to_date(fmu, stamp, key):
            print(f"{fmu.relative_to(dest.parent)}: up to date")
        else:
            with tempfile.TemporaryDirectory(dir=dest) as tmp:
                out = FmuBuilder.build_FMU(ROOT / spec.script, dest=Path(tmp) / fmu.name,
                                           project_files=[ROOT / p for p in spec.project_files],
                                           newargs=newargs or None)
                os.replace(out, fmu)
            stamp.write_text(key + "\n")
            print(f"{fmu.relative_to(dest.parent)}: built ({', '.join(f'{k}={v}' for k, v in newargs.items()) or 'no build arguments'})")
        built.append(fmu)
    return built


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description="Build every FMU of the project.")
    parser.add_argument("--dest", type=Path, default=ROOT / "build", help="output folder (default build/)")
    parser.add_argument("--ndir", type=int, default=int(os.environ.get("FMU_NDIR", "8")),
                        help="number of design directions (default $FMU_NDIR or 8)")
    parser.add_argument("--force", action="store_true", help="rebuild even if the sources are unchanged")
    args = parser.parse_args(argv)
    if args.ndir < 1:
        parser.error("--ndir must be >= 1")
    build(FMUS, args.dest, args.ndir, args.force)
    return 0


if __name__ == "__main__":
    sys.exit(main())
