"""Compiled kernels of the hot path: numba's `njit` with an on-disk cache.

`kernel(fn)` compiles `fn` on its first call for the argument types it gets (float64,
and complex128 for the complex-step checks: one source, both types) and stores the
machine code in numba's cache, so a later process loads it instead of compiling.

Cache directory: `<base>/flexmbs-<digest>` with base `FLEXMBS_CACHE_DIR`, else
`NUMBA_CACHE_DIR`, else `$XDG_CACHE_HOME/flexdesign/numba` (default `~/.cache/flexdesign/numba`): a per-user
writable folder, never the package folder, which inside an FMU may be read-only.  The
digest covers every source file of the package and the numba version: numba
invalidates a cached kernel when its own file changes but not when a kernel it calls
(in another file) does, so without the digest an edit of `kinematics.py` could leave
stale machine code in `markers.py`'s kernels.  This is set through `NUMBA_CACHE_DIR`
before numba is imported (if the host process imported numba earlier, numba's own
choice applies).  Numba keys an entry by the source file's path and modification
time, so FMU instances unpacked to the same folder share it; instances in one process
share the compiled code in memory.
"""
import hashlib
import os
import sys
from importlib.metadata import version
from pathlib import Path

PACKAGE = Path(__file__).resolve().parent


def source_digest():
    """SHA-256 (16 hex digits) over the package's Python sources and the numba version."""
    h = hashlib.sha256(version('numba').encode())
    for f in sorted(PACKAGE.rglob('*.py')):
        h.update(str(f.relative_to(PACKAGE)).encode())
        h.update(f.read_bytes())
    return h.hexdigest()[:16]


def cache_dir():
    """The folder for compiled kernels (see the module docstring)."""
    base = (os.environ.get('FLEXMBS_CACHE_DIR') or os.environ.get('NUMBA_CACHE_DIR')
            or Path(os.environ.get('XDG_CACHE_HOME') or Path.home() / '.cache') / 'flexdesign' / 'numba')
    return Path(base) / f'flexmbs-{source_digest()}'


if 'numba' not in sys.modules:
    os.environ['NUMBA_CACHE_DIR'] = str(cache_dir())

import numba  # noqa: E402  (reads NUMBA_CACHE_DIR on import)


def kernel(fn):
    """`fn` compiled in nopython mode, cached on disk; IEEE semantics on division by zero
    (inf/NaN as numpy gives them, which the stepper reports as a failed residual)."""
    return numba.njit(cache=True, error_model='numpy')(fn)
