"""The compiled kernels (`kernels.py`), imported so that numba's disk cache holds across runs,
processes and FMU instances.

numba (`cache=True`) files a compiled kernel under a folder named after the absolute path
of the kernel's source folder and validates it by a hash of the source file's contents.
Every FMU instance unpacks the package to a new temporary folder, whose resources may be
read-only, so kernels imported from there would be compiled anew (about a minute) in every
process.  Instead `kernels.py` is copied once, named by its content digest, to

    <base>/kernels-<digest>/flexmbs_kernels.py

and imported from there under the module name `flexmbs_kernels_<digest>`.  base is
`FLEXMBS_CACHE_DIR`, else `$XDG_CACHE_HOME/flexdesign`, else `~/.cache/flexdesign` (a
per-user writable folder, never the package folder); the digest covers the file and the
numba version.  Any process that imports the same kernel source, from the repository or
from any unpacked FMU, uses the same folder and so the same compiled code.  numba keeps
its cache in that folder's `__pycache__` (or under `NUMBA_CACHE_DIR` if the user set one,
again keyed by this stable path).

The float64 variants of the kernels the engine calls (`float64_signatures`) are compiled
or loaded from the cache on import, under one file lock per kernel in the folder, so that
processes starting together on an empty cache (the two pytest-xdist workers) share the
compile: each kernel is compiled once, by whichever process takes it first; the time this took
is `LOAD_SECONDS` (wall; `LOAD_CPU_SECONDS` CPU: compile time is reported apart from run time).  Other argument types
(complex128 in the complex-step checks) compile on first use and are cached as well.
"""
import fcntl
import hashlib
import importlib.util
import os
import sys
import tempfile
import time
import warnings
from importlib.metadata import version
from pathlib import Path

SOURCE = Path(__file__).resolve().parent / 'kernels.py'


def float64_signatures():
    """The float64 argument types of the kernels the engine calls from Python: state, packed bodies, state
    slices, dense invariants, marker jets and the tables of `System` C-contiguous (`bodies.BodySet`, `Body.motion`,
    `Invariants.kernel_arrays`, `ConstraintSet`, `forces.ForceTables`), CSR, table and marker indices int64.
    (numba types, not strings: numba files a kernel compiled for a string signature under another
    cache key than the same kernel compiled as a callee.)"""
    from numba import types as t
    V, M, T, I, I2 = t.float64[::1], t.float64[:, ::1], t.float64[:, :, ::1], t.int64[::1], t.int64[:, ::1]
    B = t.boolean[:, ::1]
    csr = (V, I, I)
    return {                 # the most expensive first (bodies_jacobian: about half of the compile)
        'bodies_jacobian': [(V, V, V, V, I, I2, V, V, V, V)],
        'body_terms': [(V,) * 8 + (t.float64, V, M, M, T) + csr * 3 + (M, M, t.float64, t.float64)],
        'bodies_residual': [(V, V, V, V, I, I2, V)],
        'marker_jets': [(V, V, V, I2, I2, I2, V, M, T, B)],
        'gbar_transpose_jacobian': [(V,)],
        'levi_civita': [()],
        'marker_hessian': [(V, V, M, t.boolean[::1], V)],
        'joint_phi': [(M, M, M, I, I, I, V, V, V, M)],
        'constraint_terms': [(M, M, M, T, T, T, M, M, T, B, I, I, I, V, V, V, M, M, M, M, V, t.float64, t.float64,
                              t.boolean)],
        'actuator_kinematics': [(M, M, T, T, t.int64, t.int64)],
        'actuator_length_hessian': [(M, T, M, M, T, B, t.int64, t.int64)],
        'system_residual': [(V, V, V, V, V, I, I2, I2, I2, I2, V, M, T, B, I2, I, I, I, V, V, V, M, I2, I,
                             t.float64, t.float64, I, M, I2, I2, M, I2, M, V)],
        'actuator_force': [(t.float64,) * 6],
        'newton_update': [(V, V, V, t.int64)],
        'scaled_correction': [(V, V, t.int64)],
        'scatter_add': [(V, I, V)],
        'weighted_scatter': [(V, I, V, V, V, t.float64, t.float64)],
        **{fn: [(V,)] for fn in ('skew', 'gbar', 'rotation_homogeneous')},
        **{fn: [(V, V)] for fn in ('cross', 'd_rot_times', 'd_rot_transpose_times')},
    }


def kernel_digest():
    """SHA-256 (16 hex digits) of the kernel source and the numba version."""
    h = hashlib.sha256(version('numba').encode())
    h.update(SOURCE.read_bytes())
    return h.hexdigest()[:16]


def cache_base():
    """The per-user folder that holds the kernel copies (see the module docstring)."""
    base = os.environ.get('FLEXMBS_CACHE_DIR')
    if base:
        return Path(base)
    return Path(os.environ.get('XDG_CACHE_HOME') or Path.home() / '.cache') / 'flexdesign'


def _stable_copy(folder):
    """`kernels.py` copied into `folder` (atomically: concurrent processes write the same bytes)."""
    target = folder / 'flexmbs_kernels.py'
    if not target.exists():
        folder.mkdir(parents=True, exist_ok=True)
        fd, tmp = tempfile.mkstemp(dir=folder, suffix='.tmp')
        with os.fdopen(fd, 'wb') as fh:
            fh.write(SOURCE.read_bytes())
        os.replace(tmp, target)
    return target


def _import(path, name):
    spec = importlib.util.spec_from_file_location(name, path)
    module = importlib.util.module_from_spec(spec)
    sys.modules[name] = module
    spec.loader.exec_module(module)
    return module


def _compile_shared(module, folder, signatures):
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


def load():
    """The kernel module from its stable copy, float64 kernels compiled or loaded from the cache."""
    digest = kernel_digest()
    name = f'flexmbs_kernels_{digest}'
    if name in sys.modules:
        return sys.modules[name]
    folder = cache_base() / f'kernels-{digest}'
    try:
        path = _stable_copy(folder)
    except OSError as err:                      # e.g. a read-only home: the system's temporary folder
        folder = Path(tempfile.gettempdir()) / f'flexdesign-{os.getuid()}' / f'kernels-{digest}'
        warnings.warn(f'flexmbs: kernel cache {cache_base()} not writable ({err}); using {folder}')
        path = _stable_copy(folder)
    module = _import(path, name)
    _compile_shared(module, folder, float64_signatures())
    return module


_wall, _cpu = time.perf_counter(), time.process_time()
kernels = load()
LOAD_SECONDS = time.perf_counter() - _wall
LOAD_CPU_SECONDS = time.process_time() - _cpu
