"""Import a file of numba kernels so that numba's disk cache holds across runs, processes and FMU instances.

numba (`cache=True`) files a compiled kernel under a folder named after the absolute path
of the kernel's source folder and validates it by a hash of the source file's contents.
Every FMU instance unpacks its package to a new temporary folder, whose resources may be
read-only, so kernels imported from there would be compiled anew in every process.
Instead `load(source, name, signatures)` copies the kernel file once, named by its content
digest, to

    <base>/<name>-<digest>/<name>.py

and imports it from there under the module name `<name>_<digest>`.  base is
`FLEXMBS_CACHE_DIR`, else `$XDG_CACHE_HOME/flexdesign`, else `~/.cache/flexdesign` (a
per-user writable folder, never the package folder; the system's temporary folder if that is
not writable); the digest covers the file and the numba version.  Any process that imports
the same kernel source, from the repository or from any unpacked FMU, uses the same folder
and so the same compiled code.  numba keeps its cache in that folder's `__pycache__` (or
under `NUMBA_CACHE_DIR` if the user set one, again keyed by this stable path).

The float64 variants that `signatures()` names are compiled or loaded from the cache on
import, under one file lock per kernel in the folder, so that processes starting together on
an empty cache (the two pytest-xdist workers) share the compile: each kernel is compiled once,
by whichever process takes it first.  The time this took is reported apart from run time
(`Loaded.seconds` wall, `Loaded.cpu_seconds` CPU).  Other argument types compile on first use
and are cached as well.

A kernel file must import nothing from its package: numba validates a cached kernel by the
contents of its own source file only.  The flexmbs engine (`flexmbs/compiled.py`) and the
hydraulic circuit (`hydraulics/compiled.py`) load theirs through this module; both FMUs
bundle it.
"""
import fcntl
import hashlib
import importlib.util
import os
import sys
import tempfile
import time
import warnings
from dataclasses import dataclass
from importlib.metadata import version
from pathlib import Path
from types import ModuleType
from typing import Callable


@dataclass(frozen=True)
class Loaded:
    """A kernel module and the time its import took (compile or cache load): wall and CPU seconds."""

    module: ModuleType
    seconds: float
    cpu_seconds: float


def digest(source: Path) -> str:
    """SHA-256 (16 hex digits) of the kernel source and the numba version."""
    h = hashlib.sha256(version('numba').encode())
    h.update(source.read_bytes())
    return h.hexdigest()[:16]


def cache_base() -> Path:
    """The per-user folder that holds the kernel copies (see the module docstring)."""
    base = os.environ.get('FLEXMBS_CACHE_DIR')
    if base:
        return Path(base)
    return Path(os.environ.get('XDG_CACHE_HOME') or Path.home() / '.cache') / 'flexdesign'


def _stable_copy(source: Path, target: Path) -> Path:
    """`source` copied to `target` (atomically: concurrent processes write the same bytes)."""
    if not target.exists():
        target.parent.mkdir(parents=True, exist_ok=True)
        fd, tmp = tempfile.mkstemp(dir=target.parent, suffix='.tmp')
        with os.fdopen(fd, 'wb') as fh:
            fh.write(source.read_bytes())
        os.replace(tmp, target)
    return target


def _import(path: Path, name: str) -> ModuleType:
    spec = importlib.util.spec_from_file_location(name, path)
    module = importlib.util.module_from_spec(spec)
    sys.modules[name] = module
    spec.loader.exec_module(module)
    return module


def _compile_shared(module: ModuleType, folder: Path, signatures: dict) -> None:
    """Compile (or load from the cache) every kernel's `signatures`, one file lock per kernel in `folder`:
    a kernel another process is compiling is left for last and then waited for (and loaded from the cache
    it wrote), so that processes starting together on an empty cache share the work instead of compiling
    everything once each or one after the other.  numba writes its cache files atomically."""
    pending = list(signatures.items())
    for blocking in (False, True):
        waiting = []
        for fn, sigs in pending:
            with open(folder / f'{fn}.lock', 'w') as lock:      # released when the file closes
                try:
                    fcntl.flock(lock, fcntl.LOCK_EX | (0 if blocking else fcntl.LOCK_NB))
                except BlockingIOError:
                    waiting.append((fn, sigs))
                    continue
                for sig in sigs:
                    getattr(module, fn).compile(sig)
        pending = waiting


def load(source: Path, name: str, signatures: Callable[[], dict]) -> Loaded:
    """The kernels of `source` from their stable copy `<name>.py`, the float64 variants of `signatures()`
    ({kernel name: [numba argument types, ...]}) compiled or loaded from the cache."""
    wall, cpu = time.perf_counter(), time.process_time()
    source = Path(source).resolve()
    key = digest(source)
    module_name = f'{name}_{key}'
    if module_name in sys.modules:
        return Loaded(sys.modules[module_name], 0.0, 0.0)
    folder = cache_base() / f'{name}-{key}'
    try:
        path = _stable_copy(source, folder / f'{name}.py')
    except OSError as err:                      # e.g. a read-only home: the system's temporary folder
        folder = Path(tempfile.gettempdir()) / f'flexdesign-{os.getuid()}' / f'{name}-{key}'
        warnings.warn(f'{name}: kernel cache {cache_base()} not writable ({err}); using {folder}')
        path = _stable_copy(source, folder / f'{name}.py')
    module = _import(path, module_name)
    _compile_shared(module, folder, signatures())
    return Loaded(module, time.perf_counter() - wall, time.process_time() - cpu)
