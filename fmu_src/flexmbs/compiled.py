"""The compiled kernels (`kernels.py`), imported through `kernel_loader` so that numba's disk cache
holds across runs, processes and FMU instances.

`kernel_loader.load` copies `kernels.py` once, named by its content digest, to
`<base>/flexmbs_kernels-<digest>/flexmbs_kernels.py` and imports it from there (base:
`FLEXMBS_CACHE_DIR`, else `$XDG_CACHE_HOME/flexdesign`, else `~/.cache/flexdesign`; an unusable
cache falls back to the system's temporary folder; see `kernel_loader`).  No kernel is compiled on
import: each compiles on its first call, for the argument types the engine passes, and is cached,
so a run compiles only the kernels (and argument types) its scene and options call: the
tyrolean_weir_coarse scene with all design directions compiles 60 kernel variants, 11 of them the
hydraulic circuit's (benchmarks/results/compile_time.txt), a scene without joints or actuators fewer.
Every compile is announced on stderr (`kernel_loader.CompileReport`; its CPU time is
`kernel_loader.REPORT.cpu_seconds`).  `LOAD_SECONDS` (wall) and `LOAD_CPU_SECONDS` (CPU) are
the time of the import itself (copying and importing the kernel file).
"""
from pathlib import Path

from fmu_common import kernel_loader

SOURCE = Path(__file__).resolve().parent / 'kernels.py'

_loaded = kernel_loader.load(SOURCE, 'flexmbs_kernels')
kernels = _loaded.module
LOAD_SECONDS = _loaded.seconds
LOAD_CPU_SECONDS = _loaded.cpu_seconds
