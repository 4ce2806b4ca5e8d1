"""Spread of the regression guard's numbers across compiled targets and solver paths (issue 29).

tests/test_engine_regression.py compares every shipped scene's outputs, design tangents and KS
gradients with the stored reference of the numpy engine at 0a15627.  Round-off differs between
machines: numba compiles the kernels for the host CPU, OpenBLAS picks its kernels for the CPU at
load time, numpy dispatches its loops by CPU feature.  Every variant records the guard's scenes
(tests/engine_reference/make_reference.py, same horizons) in a process of its own:

    host        this engine, kernels for this CPU, 1 BLAS thread, the dense LU (what the tests run)
    again       the same once more: run-to-run reproducibility
    generic     NUMBA_CPU_NAME=generic (x86-64 without FMA, AVX), compiled into an empty
                FLEXMBS_CACHE_DIR of its own (the shared kernel cache stays untouched)
    BLAS x2     FLEXMBS_BLAS_THREADS=2
    sparse LU   SuperLU instead of LAPACK getrf/getrs (GeneralizedAlpha.dense = False; every
                shipped scene is below the dense limit of 250 unknowns)
    OB Sandy    OPENBLAS_CORETYPE=Sandybridge (OpenBLAS's AVX kernels without FMA)
    OB Nehalem  OPENBLAS_CORETYPE=Nehalem (its SSE kernels)
    np no V3    NPY_DISABLE_CPU_FEATURES=X86_V3 (numpy's loops without AVX2, FMA3)
    CI target   generic, OB Nehalem and np no V3 together: the second target of .ci/run
    0a15627     the numpy engine of the reference itself (`git archive 0a15627 fmu_src`), run here

The tables give, per scene and group (values: outputs, mass, KS values; tangents: of the outputs
and the mass; KS gradients), the largest relative deviation in the guard's own measure
(`test_engine_regression.deviations`): from the host run (the spread of this engine) and from the
stored reference (what the guard checks; the column 0a15627 is the reference's own spread between
the machine that recorded it and this one).  The bound it suggests per group is MARGIN times the
largest deviation from the reference, rounded up to 1, 2 or 5 times a power of ten.

    python3 benchmarks/regression_spread.py        # a few minutes; the generic variants compile
"""
import argparse
import math
import os
import platform
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

from _common import RESULTS, ROOT

sys.path.insert(0, str(ROOT / 'tests'))
import test_engine_regression as guard  # noqa: E402  (needs the path above)

GROUPS = ('values', 'tangents', 'KS gradients')
#: the bound suggested per group: MARGIN times the largest measured deviation from the reference
MARGIN = 10.0
#: the second compiled target of .ci/run: numba, OpenBLAS and numpy each below this CPU
CI_TARGET = {'NUMBA_CPU_NAME': 'generic', 'OPENBLAS_CORETYPE': 'Nehalem', 'NPY_DISABLE_CPU_FEATURES': 'X86_V3'}
#: variant: (environment, sparse LU) of this engine
VARIANTS = {
    'host': ({}, False),
    'again': ({}, False),
    'generic': ({'NUMBA_CPU_NAME': 'generic'}, False),
    'BLAS x2': ({'FLEXMBS_BLAS_THREADS': '2'}, False),
    'sparse LU': ({}, True),
    'OB Sandy': ({'OPENBLAS_CORETYPE': 'Sandybridge'}, False),
    'OB Nehalem': ({'OPENBLAS_CORETYPE': 'Nehalem'}, False),
    'np no V3': ({'NPY_DISABLE_CPU_FEATURES': 'X86_V3'}, False),
    'CI target': (CI_TARGET, False),
}
#: the engine that recorded the stored reference (tests/engine_reference/make_reference.py)
REFERENCE_ENGINE = '0a15627'
WIDTH = 12


def record(out, sparse_lu):
    """The guard's scenes recorded by this process (this engine) into the .npz `out`, with what it ran on
    in 'target'."""
    import llvmlite.binding
    import numba
    from threadpoolctl import threadpool_info
    from flexmbs import sensitivity, simulation
    from flexmbs.scene import load_scene
    if sparse_lu:
        def sparse_lu_stepper(*args, **kwargs):
            """simulation.new_stepper on the SuperLU path (as tests/test_newton.py forces it)."""
            stepper = simulation.new_stepper(*args, **kwargs)
            stepper.dense = False
            return stepper
        sensitivity.new_stepper = sparse_lu_stepper
    arrays = {}
    for k, name in enumerate(guard.MAKER.HORIZON):
        t0 = time.perf_counter()
        arrays.update(guard.MAKER.record(name, load_scene, sensitivity.simulate_with_sensitivities))
        print(f'  {name}: {time.perf_counter() - t0:.1f} s' + ' (with loading or compiling the kernels)' * (k == 0),
              flush=True)
    blas = sorted({(p['architecture'], p['num_threads']) for p in threadpool_info() if p['user_api'] == 'blas'})
    arrays['target'] = np.array(
        f"numba CPU {numba.config.CPU_NAME or llvmlite.binding.get_host_cpu_name()}; OpenBLAS (kernels, threads) "
        f"{blas}; numpy dispatch without {os.environ.get('NPY_DISABLE_CPU_FEATURES') or 'nothing'}; "
        f"{'sparse' if sparse_lu else 'dense'} LU")
    np.savez(out, **arrays)


def run_variant(label, folder):
    """Arrays of one variant of this engine, recorded by a child process (its own environment)."""
    env, sparse_lu = VARIANTS[label]
    env = os.environ | env
    out = folder / f'{label.replace(" ", "_")}.npz'
    t0 = time.perf_counter()
    if 'NUMBA_CPU_NAME' in env:
        env['FLEXMBS_CACHE_DIR'] = str(folder / 'kernel_cache')
        print(f'{label}: kernels for {env["NUMBA_CPU_NAME"]} in {env["FLEXMBS_CACHE_DIR"]} '
              f'(compiled by the first such variant: minutes)', flush=True)
    print(f'{label}: recording the scenes ...', flush=True)
    subprocess.run([sys.executable, __file__, '--record', str(out)] + ['--sparse-lu'] * sparse_lu, env=env, check=True)
    print(f'{label}: {time.perf_counter() - t0:.0f} s', flush=True)
    return dict(np.load(out))


def run_reference_engine(folder):
    """Arrays of the engine that recorded the stored reference, run here by make_reference.py."""
    engine = folder / REFERENCE_ENGINE
    engine.mkdir()
    print(f'{REFERENCE_ENGINE}: the numpy engine (git archive {REFERENCE_ENGINE} fmu_src), recording the scenes ...',
          flush=True)
    archive = subprocess.run(['git', 'archive', REFERENCE_ENGINE, 'fmu_src'], cwd=ROOT, check=True,
                             capture_output=True).stdout
    subprocess.run(['tar', 'x', '-C', str(engine)], input=archive, check=True)
    out = folder / f'{REFERENCE_ENGINE}.npz'
    subprocess.run([sys.executable, str(ROOT / 'tests' / 'engine_reference' / 'make_reference.py'),
                    '--engine', str(engine / 'fmu_src'), '--out', str(out)], check=True)
    return dict(np.load(out)) | {'target': np.array(f'the numpy engine at {REFERENCE_ENGINE}, on this machine')}


def group_maxima(arrays, reference):
    """{(scene, group): largest relative deviation of arrays from reference}."""
    worst = {}
    for name in guard.MAKER.HORIZON:
        scene = {k: v for k, v in arrays.items() if k.startswith(name + '/')}
        for key, dev in guard.deviations(name, scene, reference).items():
            cell = (name, guard.field_group(key.split('/')[1]))
            worst[cell] = max(worst.get(cell, 0.0), dev)
    return worst


def table(title, columns):
    """Rows scene x group, one column per variant ({label: {(scene, group): deviation}})."""
    head = f"{'scene':21s} {'group':13s}" + ''.join(f'{label:>{WIDTH}s}' for label in columns)
    lines = [title, head, '-' * len(head)]
    for name in guard.MAKER.HORIZON:
        for group in GROUPS:
            lines.append(f'{name:21s} {group:13s}' + ''.join(f'{col[(name, group)]:{WIDTH}.2e}' for col in columns.values()))
    return lines


def cpu_description():
    """'MODEL NAME (cpu family F, model M; LLVM host CPU NAME)' from /proc/cpuinfo and llvmlite."""
    import llvmlite.binding
    info = {}
    for line in Path('/proc/cpuinfo').read_text().splitlines():
        key, _, value = line.partition(':')
        info.setdefault(key.strip(), value.strip())
    return (f"{info.get('model name', platform.processor())} (cpu family {info.get('cpu family')}, model "
            f"{info.get('model')}; LLVM host CPU {llvmlite.binding.get_host_cpu_name()})")


def round_up_125(x):
    """The smallest 1, 2 or 5 times a power of ten that is ≥ x."""
    decade = 10.0 ** math.floor(math.log10(x))
    return next(m * decade for m in (1, 2, 5, 10) if m * decade >= x * (1 - 1e-12))


def main():
    ap = argparse.ArgumentParser(description=__doc__.split('\n')[0])
    ap.add_argument('--record', help='(child) record the scenes into this .npz and exit')
    ap.add_argument('--sparse-lu', action='store_true', help='(child) force the sparse LU')
    args = ap.parse_args()
    if args.record:
        record(args.record, args.sparse_lu)
        return
    started = time.strftime('%Y-%m-%d %H:%M UTC', time.gmtime())
    with tempfile.TemporaryDirectory() as tmp:
        runs = {label: run_variant(label, Path(tmp)) for label in VARIANTS}
        runs[REFERENCE_ENGINE] = run_reference_engine(Path(tmp))
    host = runs['host']
    commit = subprocess.run(['git', 'describe', '--always', '--dirty'], cwd=ROOT, capture_output=True,
                            text=True).stdout.strip()
    lines = [f'# benchmarks/regression_spread.py at {commit}, {started}: {cpu_description()}, {os.cpu_count()} cores, numpy {np.__version__}; '
             f'scenes and horizons of tests/engine_reference/make_reference.py; relative deviations in the measure of '
             f'tests/test_engine_regression.py', '']
    lines += [f'{label:11s} {str(arrays["target"])}' for label, arrays in runs.items()] + ['']
    lines += table('largest relative deviation of this engine from its host run (the spread):',
                   {label: group_maxima(runs[label], host) for label in VARIANTS if label != 'host'})
    from_reference = {label: group_maxima(arrays, guard.REFERENCE) for label, arrays in runs.items()}
    lines += [''] + table('largest relative deviation from the stored reference (what the guard checks):',
                          from_reference)
    lines += ['', 'Newton iterations of the run:', f"{'scene':21s}" + ''.join(f'{label:>{WIDTH}s}' for label in runs)]
    for name in guard.MAKER.HORIZON:
        lines.append(f'{name:21s}' + ''.join(f'{int(a[name + "/newton_iterations"]):{WIDTH}d}' for a in runs.values()))
    lines += ['', f'bound per group: {MARGIN:g}x the largest deviation from the reference, rounded up to 1, 2 or 5 '
                  f'times a power of ten']
    for group in GROUPS:
        largest = max(col[(name, group)] for col in from_reference.values() for name in guard.MAKER.HORIZON)
        lines.append(f'{group:13s} largest {largest:.2e}  bound {round_up_125(MARGIN * largest):.0e}')
    text = '\n'.join(lines) + '\n'
    print(text)
    RESULTS.mkdir(exist_ok=True)
    (RESULTS / 'regression_spread.txt').write_text(text)


if __name__ == '__main__':
    main()
