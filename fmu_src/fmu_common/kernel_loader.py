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
per-user writable folder, never the package folder); the digest covers the file and the numba
version.  Any process that imports the same kernel source, from the repository or from any
unpacked FMU, uses the same folder and so the same compiled code.  numba keeps its cache in
that folder's `__pycache__` (or under `NUMBA_CACHE_DIR` if the user set one, again keyed by
this stable path).

A cache that cannot be used — a file where a folder should be, a read-only or full file
system, a kernel copy whose bytes differ from the source — never fails the import: the
kernels go to `<system temporary folder>/flexdesign-<uid>/` instead, with one warning per
kernel file.  Digest folders of the same kernel file that no process has loaded for
`STALE_DAYS` are removed (each load touches its folder's `last_used` stamp).

Kernels compile on their first call, for the argument types of that call, so a run compiles
only what it uses (the complex-step checks their complex128 variants, a scene without
reduction or geometric stiffening none of the kernels only those call).  The few variants
that `signatures()` names, the ones every run calls, are compiled or loaded from the cache on
import under one file lock per kernel, so that processes starting together on an empty cache
share that compile.  Every compile is announced on stderr (`CompileReport`): what is compiled,
its time, and a line every few seconds while one compile lasts; a warm cache prints nothing.

A kernel file must import nothing from its package: numba validates a cached kernel by the
contents of its own source file only.  The flexmbs engine (`flexmbs/compiled.py`) and the
hydraulic circuit (`hydraulics/compiled.py`) load theirs through this module; both FMUs
bundle it.
"""
import fcntl
import hashlib
import importlib.util
import os
import shutil
import sys
import tempfile
import threading
import time
import warnings
from dataclasses import dataclass
from importlib.metadata import version
from pathlib import Path
from types import ModuleType
from typing import Callable

from numba.core import event

#: digest folders not loaded for this many days are removed when a sibling is loaded
STALE_DAYS = 14
#: name of the stamp file each load touches
LAST_USED = 'last_used'


@dataclass(frozen=True)
class Loaded:
    """A kernel module, its folder, and the time its import took (copy, import and the eager variants'
    compile or cache load): wall and CPU seconds."""

    module: ModuleType
    folder: Path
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


def fallback_base() -> Path:
    """The per-user folder in the system's temporary folder, where an unusable cache falls back to."""
    return Path(tempfile.gettempdir()) / f'flexdesign-{os.getuid()}'


def _write_atomically(target: Path, data: bytes) -> None:
    """`data` into `target` through a temporary file and a rename (readers never see half a file)."""
    fd, tmp = tempfile.mkstemp(dir=target.parent, suffix='.tmp')
    try:
        with os.fdopen(fd, 'wb') as fh:
            fh.write(data)
        os.replace(tmp, target)
    except BaseException:
        Path(tmp).unlink(missing_ok=True)
        raise


def _prepare(source: Path, folder: Path, name: str) -> Path:
    """`folder` holding a writable copy of `source` as `<name>.py` with exactly its bytes (rewritten if it
    differs), its `last_used` stamp touched; OSError if the folder cannot be used."""
    folder.mkdir(parents=True, exist_ok=True)
    data = source.read_bytes()
    target = folder / f'{name}.py'
    if not target.is_file() or target.read_bytes() != data:
        _write_atomically(target, data)
    stamp = folder / LAST_USED
    _write_atomically(stamp, b'')             # also proves the folder writable (numba writes __pycache__ here)
    return target


def discard_unreadable_numba_files(pycache: Path) -> list:
    """Remove the numba cache index files (`.nbi`: the numba version, then the pickled source stamp and
    index) in `pycache` that do not unpickle (truncated or overwritten), with their data files (`.nbc`):
    numba would raise on them at the kernel's first call; without them it compiles again.  Run with the kernel
    module imported: an index names its kernel's argument types, which may be the module's own classes (named
    tuples); so do the data files.  (numba writes both atomically.)"""
    import pickle
    removed = []
    for index in sorted(pycache.glob('*.nbi')):
        try:
            with index.open('rb') as fh:
                pickle.load(fh)
                pickle.loads(fh.read())
        except FileNotFoundError:
            continue
        except Exception:                     # noqa: BLE001  (any unreadable index is discarded)
            stem = index.name.removesuffix('.nbi')          # <module>.<kernel>-<line>.py311
            for related in (index, *pycache.glob(f'{stem}.*.nbc')):
                related.unlink(missing_ok=True)
                removed.append(related)
    return removed


def prune_stale(base: Path, name: str, keep: Path, days: float = STALE_DAYS) -> list:
    """Remove the digest folders `<base>/<name>-*` other than `keep` not loaded for `days`; the removed ones."""
    removed = []
    limit = time.time() - days * 86400.0
    for folder in base.glob(f'{name}-*'):
        if folder == keep or not folder.is_dir():
            continue
        stamp = folder / LAST_USED
        try:
            used = (stamp if stamp.exists() else folder).stat().st_mtime
            if used < limit:
                shutil.rmtree(folder)
                removed.append(folder)
        except OSError:                      # another process's folder, removed or in use: leave it
            continue
    return removed


def cache_folder(source: Path, name: str, key: str) -> Path:
    """The digest folder of this kernel file, prepared: in the cache base, else (one warning) in the
    system's temporary folder."""
    folder = cache_base() / f'{name}-{key}'
    try:
        _prepare(source, folder, name)
        prune_stale(folder.parent, name, folder)
        return folder
    except OSError as err:
        fallback = fallback_base() / f'{name}-{key}'
        warnings.warn(f'{name}: kernel cache {folder} is not usable ({err}); compiling into {fallback} instead '
                      f'(set FLEXMBS_CACHE_DIR to a writable folder to keep compiled kernels)', stacklevel=3)
        _prepare(source, fallback, name)
        return fallback


def _import(path: Path, name: str) -> ModuleType:
    spec = importlib.util.spec_from_file_location(name, path)
    module = importlib.util.module_from_spec(spec)
    sys.modules[name] = module
    spec.loader.exec_module(module)
    return module


class CompileReport:
    """Announces on stderr every compile of a kernel of the loaded kernel files (numba's "numba:compile"
    event, fired on a cache miss only): one line per kernel and signature when it is compiled, with its
    time and the total so far, and a line every `heartbeat` s while one compile lasts (4 s: with the
    thread's 1 s wake-up, never more than 5 s without a line).  `cpu_seconds`:
    the CPU time of all compiles in this process."""

    def __init__(self, stream=None, heartbeat=4.0):
        self.stream, self.heartbeat = stream, heartbeat
        self.labels = {}                      # kernel module name -> (label, folder)
        self.active = []                      # [(kernel name, start wall time)], callees last
        self.count, self.cpu_seconds, self.wall_seconds = 0, 0.0, 0.0
        self._outer_start, self._last_line = None, 0.0
        self._lock = threading.Lock()
        self._wake = threading.Event()
        self._installed = False

    def watch(self, module_name, label, folder):
        """Report the compiles of the kernels of module `module_name`, named `label`, cached in `folder`."""
        self.labels[module_name] = (label, folder)
        if not self._installed:
            event.register('numba:compile', _Listener(self))
            threading.Thread(target=self._beat, name='kernel compile report', daemon=True).start()
            self._installed = True

    def _print(self, text):
        print(text, file=self.stream or sys.stderr, flush=True)

    def start(self, module_name, kernel):
        label, folder = self.labels[module_name]
        with self._lock:
            if not self.active:
                self._outer_start = (time.perf_counter(), time.process_time())
            if self.count == 0 and not self.active:
                self._print(f'{label}: compiling kernels into {folder} (once per kernel and argument types; '
                            f'later runs load them from there)')
            self.active.append((f'{label}.{kernel}', time.perf_counter()))
            self._last_line = time.perf_counter()
        self._wake.set()

    def end(self):
        with self._lock:
            name, t0 = self.active.pop()
            self.count += 1
            now = time.perf_counter()
            if not self.active:
                wall0, cpu0 = self._outer_start
                self.wall_seconds += now - wall0
                self.cpu_seconds += time.process_time() - cpu0
            self._print(f'  compiled {name} in {now - t0:.1f} s '
                        f'[{self.count} compiled, {self.wall_seconds + self._running():.1f} s so far]')
            self._last_line = now

    def _running(self):
        return time.perf_counter() - self._outer_start[0] if self.active else 0.0

    def _beat(self):
        """While a compile runs, a line whenever `heartbeat` s passed without one."""
        while True:
            self._wake.wait()
            time.sleep(min(1.0, self.heartbeat))
            with self._lock:
                if not self.active:
                    self._wake.clear()
                    continue
                now = time.perf_counter()
                if now - self._last_line >= self.heartbeat:
                    name, t0 = self.active[-1]
                    self._print(f'  ... still compiling {name} ({now - t0:.0f} s)')
                    self._last_line = now


class _Listener(event.Listener):
    """numba event listener that hands the compiles of watched kernel modules to a CompileReport."""

    def __init__(self, report):
        self.report = report

    @staticmethod
    def _watched(report, ev):
        module_name = getattr(ev.data['dispatcher'].py_func, '__module__', None)
        return module_name if module_name in report.labels else None

    def on_start(self, ev):
        module_name = self._watched(self.report, ev)
        if module_name is not None:
            self.report.start(module_name, ev.data['dispatcher'].py_func.__name__)

    def on_end(self, ev):
        if self._watched(self.report, ev) is not None:
            self.report.end()


#: the process's compile report (every kernel file loaded through this module)
REPORT = CompileReport()


def _lock_file(folder: Path, kernel: str):
    """The open lock file of a kernel in `folder`, or None if it cannot be created (then no sharing)."""
    try:
        return open(folder / f'{kernel}.lock', 'a')
    except OSError:
        return None


def _compile_shared(module: ModuleType, folder: Path, signatures: dict) -> None:
    """Compile (or load from the cache) every kernel's `signatures`, one file lock per kernel in `folder`:
    a kernel another process is compiling is left for last and then waited for (and loaded from the cache
    it wrote), so that processes starting together on an empty cache share the work instead of compiling
    everything once each or one after the other.  numba writes its cache files atomically."""
    pending = list(signatures.items())
    for blocking in (False, True):
        waiting = []
        for fn, sigs in pending:
            lock = _lock_file(folder, fn)
            try:
                if lock is not None:
                    try:
                        fcntl.flock(lock, fcntl.LOCK_EX | (0 if blocking else fcntl.LOCK_NB))
                    except BlockingIOError:
                        waiting.append((fn, sigs))
                        continue
                for sig in sigs:
                    getattr(module, fn).compile(sig)
            finally:
                if lock is not None:
                    lock.close()                 # releases the lock
        pending = waiting


def load(source: Path, name: str, signatures: Callable[[], dict] = dict) -> Loaded:
    """The kernels of `source` from their stable copy `<name>.py`; the variants of `signatures()`
    ({kernel name: [numba argument types, ...]}) compiled or loaded from the cache now, all others on
    their first call."""
    wall, cpu = time.perf_counter(), time.process_time()
    source = Path(source).resolve()
    key = digest(source)
    module_name = f'{name}_{key}'
    if module_name in sys.modules:
        module = sys.modules[module_name]
        return Loaded(module, Path(module.__file__).parent, 0.0, 0.0)
    folder = cache_folder(source, name, key)
    module = _import(folder / f'{name}.py', module_name)
    discard_unreadable_numba_files(folder / '__pycache__')
    REPORT.watch(module_name, name, folder)
    _compile_shared(module, folder, signatures())
    return Loaded(module, folder, time.perf_counter() - wall, time.process_time() - cpu)
