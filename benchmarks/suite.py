"""The test suite and the runners: CPU time per test, the regression guard's spread across compiled targets,
the first run's timeline, load cases on dask.

    python benchmarks/suite.py cpu-time [-- PYTEST ARGUMENTS ...]
    python benchmarks/suite.py regression-spread
    python benchmarks/suite.py first-run [--tree DIR] [--label TEXT] [--max-iter 1]
    python benchmarks/suite.py dask [--repeats 2] [--end-time 0.4] [--workers 2] [--noop 200]

Each subcommand prints its tables and writes them to benchmarks/results/ (`python benchmarks/suite.py
COMMAND --help` names the files).  This file is also the pytest plugin of `cpu-time` (`-p suite`).
"""
import argparse
import dataclasses
import math
import os
import platform
import re
import resource
import selectors
import shutil
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np
import pytest

import harness as H


# ---------------------------------------------------------------------------------- CPU time per test
#: where the plugin appends `cpu<TAB>wall<TAB>node id` per test (every xdist worker)
CPU_FILE = Path(os.environ.get('SUITE_CPU_FILE', H.RESULTS / 'suite_cpu_per_test.tsv'))


def own_and_children_cpu():
    """CPU seconds of this process and of its waited-for children."""
    own, children = resource.getrusage(resource.RUSAGE_SELF), resource.getrusage(resource.RUSAGE_CHILDREN)
    return own.ru_utime + own.ru_stime + children.ru_utime + children.ru_stime


@pytest.hookimpl(hookwrapper=True)
def pytest_runtest_protocol(item, nextitem):
    """The plugin's hook: CPU and wall seconds of one test, appended to CPU_FILE.  A test's
    module and session fixtures are counted in the first test that uses them."""
    cpu, wall = own_and_children_cpu(), time.perf_counter()
    yield
    CPU_FILE.parent.mkdir(parents=True, exist_ok=True)
    with CPU_FILE.open('a') as fh:
        fh.write(f'{own_and_children_cpu() - cpu:.1f}\t{time.perf_counter() - wall:.1f}\t{item.nodeid}\n')


def cpu_time_arguments(p):
    p.add_argument('pytest_args', nargs=argparse.REMAINDER,
                   help='arguments of pytest after --, e.g. -- -q tests/test_fe_beam.py (default: -q -n 2 --dist '
                        'loadgroup tests)')


def cpu_time(a):
    """The test suite's time split by test: CPU and wall seconds per test.

    Runs `python -m pytest -p suite ARGS` (default ARGS: -q -n 2 --dist loadgroup tests, the whole suite,
    about 16 min) with this file as a plugin that appends `cpu<TAB>wall<TAB>node id` per test to
    benchmarks/results/suite_cpu_per_test.tsv (emptied first) from every xdist worker; CPU time, unlike
    wall time, hardly moves with the other jobs on the machine.  Then sums per test file.
    Writes benchmarks/results/suite_cpu_time.{txt,json} beside the .tsv.
    """
    args = a.pytest_args[1:] if a.pytest_args[:1] == ['--'] else a.pytest_args
    args = args or ['-q', '-n', '2', '--dist', 'loadgroup', 'tests']
    CPU_FILE.unlink(missing_ok=True)
    env = dict(os.environ, PYTHONPATH=os.pathsep.join([str(H.ROOT / 'benchmarks'), os.environ.get('PYTHONPATH', '')]),
               SUITE_CPU_FILE=str(CPU_FILE))
    print(f'python -m pytest -p suite {" ".join(args)} (per-test times into {CPU_FILE}) ...', flush=True)
    wall, _, run = H.timed(lambda: subprocess.run([sys.executable, '-m', 'pytest', '-p', 'suite', *args],
                                                  cwd=H.ROOT, env=env))
    tests = [line.split('\t') for line in CPU_FILE.read_text().splitlines()] if CPU_FILE.exists() else []
    per_file = {}
    for cpu, test_wall, node in tests:
        f = per_file.setdefault(node.split('::')[0], [0, 0.0, 0.0])
        f[0] += 1
        f[1] += float(cpu)
        f[2] += float(test_wall)
    report = H.Report('suite_cpu_time')
    report.line(f'pytest {" ".join(args)}: exit code {run.returncode}, {len(tests)} tests, {wall:.1f} s wall for '
                f'the command, CPU sum {sum(float(t[0]) for t in tests):.1f} s')
    report.table(['test file', 'tests', 'CPU [s]', 'wall [s]'],
                 [[f, n, f'{c:.1f}', f'{w:.1f}'] for f, (n, c, w) in sorted(per_file.items(), key=lambda kv: -kv[1][1])],
                 title='per test file, by CPU time')
    report.write()
    return run.returncode


# ------------------------------------------------------------------------ regression guard's spread
def regression_guard():
    """tests/test_engine_regression.py as a module (its reference, deviation measure and scene maker)."""
    sys.path.insert(0, str(H.ROOT / 'tests'))
    import test_engine_regression
    return test_engine_regression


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
    guard = regression_guard()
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
    subprocess.run([sys.executable, __file__, 'regression-spread', '--record', str(out)] + ['--sparse-lu'] * sparse_lu,
                   env=env, check=True)
    print(f'{label}: {time.perf_counter() - t0:.0f} s', flush=True)
    return dict(np.load(out))


def run_reference_engine(folder):
    """Arrays of the engine that recorded the stored reference, run here by make_reference.py."""
    print(f'{REFERENCE_ENGINE}: the numpy engine (git archive {REFERENCE_ENGINE} fmu_src), recording the scenes ...',
          flush=True)
    engine = H.checkout(REFERENCE_ENGINE, ['fmu_src'], folder / REFERENCE_ENGINE)
    out = folder / f'{REFERENCE_ENGINE}.npz'
    subprocess.run([sys.executable, str(H.ROOT / 'tests' / 'engine_reference' / 'make_reference.py'),
                    '--engine', str(engine / 'fmu_src'), '--out', str(out)], check=True)
    return dict(np.load(out)) | {'target': np.array(f'the numpy engine at {REFERENCE_ENGINE}, on this machine')}


def group_maxima(arrays, reference):
    """{(scene, group): largest relative deviation of arrays from reference}."""
    guard = regression_guard()
    worst = {}
    for name in guard.MAKER.HORIZON:
        scene = {k: v for k, v in arrays.items() if k.startswith(name + '/')}
        for key, dev in guard.deviations(name, scene, reference).items():
            cell = (name, guard.field_group(key.split('/')[1]))
            worst[cell] = max(worst.get(cell, 0.0), dev)
    return worst


def spread_table(title, columns):
    """Rows scene x group, one column per variant ({label: {(scene, group): deviation}})."""
    guard = regression_guard()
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


def regression_spread_arguments(p):
    p.add_argument('--record', help=argparse.SUPPRESS)          # (child) record the scenes into this .npz
    p.add_argument('--sparse-lu', action='store_true', help=argparse.SUPPRESS)


def regression_spread(a):
    """Spread of the regression guard's numbers across compiled targets and solver paths (issue 29).

    tests/test_engine_regression.py compares every shipped scene's outputs, design tangents and KS gradients
    with the stored reference of the numpy engine at 0a15627.  Every variant records the guard's scenes
    (tests/engine_reference/make_reference.py, same horizons) in a process of its own: host (this engine, 1
    BLAS thread, dense LU), again (run-to-run), generic (NUMBA_CPU_NAME=generic, into an empty kernel cache of
    its own), BLAS x2, sparse LU, OB Sandy / OB Nehalem (OPENBLAS_CORETYPE), np no V3
    (NPY_DISABLE_CPU_FEATURES=X86_V3), CI target (the second target of .ci/run), and 0a15627 (the numpy
    engine of the reference itself, run here).  The tables give, per scene and group, the largest relative
    deviation in the guard's own measure from the host run and from the stored reference; the bound it
    suggests per group is MARGIN times the largest deviation from the reference, rounded up to 1, 2 or 5
    times a power of ten.  A few minutes; the generic variants compile.
    Writes benchmarks/results/regression_spread.{txt,json}.
    """
    if a.record:
        return record(a.record, a.sparse_lu)
    guard = regression_guard()
    started = time.strftime('%Y-%m-%d %H:%M UTC', time.gmtime())
    with tempfile.TemporaryDirectory() as tmp:
        runs = {label: run_variant(label, Path(tmp)) for label in VARIANTS}
        runs[REFERENCE_ENGINE] = run_reference_engine(Path(tmp))
    host = runs['host']
    lines = [f"# benchmarks/suite.py regression-spread at {H.git('describe', '--always', '--dirty')}, {started}: "
             f"{cpu_description()}, {os.cpu_count()} cores, numpy {np.__version__}; scenes and horizons of "
             f"tests/engine_reference/make_reference.py; relative deviations in the measure of "
             f"tests/test_engine_regression.py", '']
    lines += [f'{label:11s} {str(arrays["target"])}' for label, arrays in runs.items()] + ['']
    lines += spread_table('largest relative deviation of this engine from its host run (the spread):',
                          {label: group_maxima(runs[label], host) for label in VARIANTS if label != 'host'})
    from_reference = {label: group_maxima(arrays, guard.REFERENCE) for label, arrays in runs.items()}
    lines += [''] + spread_table('largest relative deviation from the stored reference (what the guard checks):',
                                 from_reference)
    lines += ['', 'Newton iterations of the run:', f"{'scene':21s}" + ''.join(f'{label:>{WIDTH}s}' for label in runs)]
    for name in guard.MAKER.HORIZON:
        lines.append(f'{name:21s}' + ''.join(f'{int(r[name + "/newton_iterations"]):{WIDTH}d}' for r in runs.values()))
    lines += ['', f'bound per group: {MARGIN:g}x the largest deviation from the reference, rounded up to 1, 2 or 5 '
                  f'times a power of ten']
    for group in GROUPS:
        largest = max(col[(name, group)] for col in from_reference.values() for name in guard.MAKER.HORIZON)
        lines.append(f'{group:13s} largest {largest:.2e}  bound {round_up_125(MARGIN * largest):.0e}')
    report = H.Report('regression_spread')
    report.line(*lines)
    report.data['from_reference'] = {label: {f'{s} / {g}': v for (s, g), v in col.items()}
                                     for label, col in from_reference.items()}
    report.write()


# ------------------------------------------------------------------------------------ first-run timeline
FIRST_ITERATION = re.compile(r'^\s*1\s+\d')


def timeline(command, cwd, env):
    """[(seconds since start, stream name, line)] of a command, and its exit code."""
    t0 = time.perf_counter()
    proc = subprocess.Popen(command, cwd=cwd, env=env, stdout=subprocess.PIPE, stderr=subprocess.PIPE)
    selector = selectors.DefaultSelector()
    selector.register(proc.stdout, selectors.EVENT_READ, 'stdout')
    selector.register(proc.stderr, selectors.EVENT_READ, 'stderr')
    lines, open_streams = [], 2
    while open_streams:
        for key, _ in selector.select():
            line = key.fileobj.readline()
            if not line:
                selector.unregister(key.fileobj)
                open_streams -= 1
                continue
            lines.append((time.perf_counter() - t0, key.data, line.decode(errors='replace').rstrip()))
    code = proc.wait()
    lines.append((time.perf_counter() - t0, 'exit', f'exit code {code}'))
    return lines, code


def first_run_arguments(p):
    p.add_argument('--tree', type=Path, default=H.ROOT, help='flexdesign tree to run (default: this checkout)')
    p.add_argument('--label', default='', help='what is measured (written with the summary)')
    p.add_argument('--max-iter', type=int, default=1)


def first_run(a):
    """First-run timeline of `python -m driver optimize --max-iter 1` into an empty kernel cache and build folder.

    Runs the command from an empty temporary working directory with the flexdesign tree DIR on PYTHONPATH
    (default: this checkout), FLEXMBS_CACHE_DIR and FLEXDESIGN_BUILD_DIR set to empty temporary folders (a
    tree whose FMUs go to <tree>/build has that folder removed first), and time-stamps every line it writes
    to stdout and stderr.  Prints the seconds to the first line, to the first optimisation iteration, the
    longest silence between two lines and the total, then every line with its time; appends the summary to
    benchmarks/results/first_run_timeline.txt (the timeline itself to first_run_timeline.json).
    """
    tree = a.tree.resolve()
    shutil.rmtree(tree / 'build', ignore_errors=True)          # trees that build their FMUs in the source tree
    print(f'python -m driver optimize --max-iter {a.max_iter} of {tree} into an empty kernel cache (minutes) ...',
          flush=True)
    with tempfile.TemporaryDirectory() as tmp:
        tmp = Path(tmp)
        for name in ('cwd', 'kernels', 'fmus'):
            (tmp / name).mkdir()
        env = dict(os.environ, PYTHONPATH=os.pathsep.join([str(tree), str(tree / 'fmu_src')]),
                   FLEXMBS_CACHE_DIR=str(tmp / 'kernels'), FLEXDESIGN_BUILD_DIR=str(tmp / 'fmus'),
                   PYTHONUNBUFFERED='1')
        lines, code = timeline([sys.executable, '-m', 'driver', 'optimize', '--max-iter', str(a.max_iter),
                                '--out', str(tmp / 'out')], tmp / 'cwd', env)
    first = lines[0][0]
    iteration = next((t for t, s, text in lines if s == 'stdout' and FIRST_ITERATION.match(text)), float('nan'))
    stamps = [0.0] + [t for t, _, _ in lines]
    silence = max(b - a for a, b in zip(stamps, stamps[1:]))
    summary = (f"{a.label or tree}: first line {first:.1f} s, first iteration {iteration:.1f} s, "
               f"longest silence {silence:.1f} s, total {lines[-1][0]:.1f} s, exit code {code} "
               f"(load average {os.getloadavg()[0]:.2f} at the end, 2 cores)")
    print(summary)
    for t, stream, text in lines:
        print(f'{t:7.1f} {stream:6s} {text}')
    report = H.Report('first_run_timeline')
    report.lines = [summary]                     # the .txt is a list of summaries, one per run
    report.data['timeline'] = lines
    report.write(mode='a')
    return code


# ----------------------------------------------------------------------------------------- dask scaling
DASK_SCENE = H.MODELS / 'tyrolean_weir_coarse_cases.toml'


def noop(i):
    return i


def load_average():
    return ' '.join(f'{x:.2f}' for x in os.getloadavg())


def dask_arguments(p):
    p.add_argument('--repeats', type=int, default=2, help='evaluations of each load case (default 2)')
    p.add_argument('--end-time', type=float, default=0.4, help='co-simulated time per case [s] (default 0.4)')
    p.add_argument('--workers', type=int, default=2, help='LocalCluster worker processes (default 2)')
    p.add_argument('--noop', type=int, default=200, help='empty tasks for the overhead (default 200)')


def dask(args):
    """Load cases on dask.distributed: speed-up of 2 workers over serial, scheduling overhead, projection.

    The coarse weir's three load cases (models/tyrolean_weir_coarse_cases.toml) at the start design, each
    case --repeats times, every co-simulation with all 8 design directions and stopped at --end-time,
    through driver.runner exactly as `python -m driver optimize` and `study` run them: 1. serial
    (SerialRunner in this process); 2. dask (DaskRunner, a LocalCluster of --workers single-threaded
    worker processes, one warm-up task per worker first); 3. scheduling overhead: --noop empty tasks
    through the same client.  Per-task cost t = mean wall of a serial evaluation; overhead per task
    o = (W T_wall − Σ t_i) / N; projection for W workers: cases/s = min(W / (t + o), 1 / s) with s the
    scheduler's time per task, assuming t does not grow with W.
    Writes benchmarks/results/dask_scaling.{txt,json}.
    """
    from driver.fmus import build_pair
    from driver.load_cases import case_scene
    from driver.runner import DaskRunner, Payload, Request, SerialRunner
    from flexmbs.scene import load_scene
    scene = load_scene(DASK_SCENE)
    fmus = tuple(Payload.of(p) for p in build_pair(scene.source))
    base = [Request(c.name, Payload.of(scene.source), fmus, tuple(scene.start), 100e6, 100.0,
                    Payload.of(case_scene(scene, c).source), args.end_time) for c in scene.load_cases]
    requests = [dataclasses.replace(r, name=f'{r.name} #{i}') for i in range(args.repeats) for r in base]
    quiet = lambda *a: None                      # noqa: E731
    print(f'{len(requests)} requests ({len(base)} load cases x {args.repeats}), end time {args.end_time:g} s, '
          f'8 directions; load average before: {load_average()}', flush=True)

    SerialRunner().map(base[:1], quiet)          # warm-up: this process's FMU pair instantiated
    t0 = time.perf_counter()
    serial = SerialRunner().map(requests, quiet)
    serial_wall = time.perf_counter() - t0
    assert all(o.error is None for o in serial), [o.error for o in serial]
    t_task = statistics.mean(o.wall for o in serial)
    print(f'serial: {serial_wall:.1f} s, {t_task:.2f} s per case', flush=True)

    runner = DaskRunner(workers=args.workers)
    try:
        runner.map(base[:runner.workers], quiet)  # warm-up: one task per worker (usually)
        t0 = time.perf_counter()
        parallel = runner.map(requests, quiet)
        parallel_wall = time.perf_counter() - t0
        assert all(o.error is None for o in parallel), [o.error for o in parallel]
        identical = all(a.evaluation.ks.tobytes() == b.evaluation.ks.tobytes()
                        and a.evaluation.ks_grad.tobytes() == b.evaluation.ks_grad.tobytes()
                        for a, b in zip(serial, parallel))
        client = runner.client
        t0 = time.perf_counter()
        client.gather(client.map(noop, range(args.noop), pure=False))
        scheduler_per_task = (time.perf_counter() - t0) / args.noop
        trips = []
        for i in range(20):
            t0 = time.perf_counter()
            client.submit(noop, i, pure=False).result()
            trips.append(time.perf_counter() - t0)
        latency = statistics.median(trips)
        workers = runner.workers
    finally:
        runner.close()

    tasks_parallel = sum(o.wall for o in parallel)
    overhead = (workers * parallel_wall - tasks_parallel) / len(requests)
    rows = [(w, min(w / (t_task + overhead), 1.0 / scheduler_per_task)) for w in (1, 2, 8, 64)]
    result = dict(requests=len(requests), end_time=args.end_time, workers=workers, serial_wall=serial_wall,
                  parallel_wall=parallel_wall, speed_up=serial_wall / parallel_wall, per_task=t_task,
                  per_task_on_workers=tasks_parallel / len(requests), overhead_per_task=overhead,
                  scheduler_per_task=scheduler_per_task, round_trip=latency, identical_to_serial=identical,
                  projection={str(w): c for w, c in rows}, load_average_after=load_average(),
                  cpu_count=os.cpu_count())
    lines = [f'dask scaling: {len(requests)} coupled evaluations of the coarse weir load cases (8 directions, '
             f'{args.end_time:g} s each), {os.cpu_count()} cores; load average after: {result["load_average_after"]}',
             '',
             '| quantity | value |', '|---|---|',
             f'| serial wall (SerialRunner, this process) | {serial_wall:.1f} s |',
             f'| {workers} workers wall (LocalCluster) | {parallel_wall:.1f} s |',
             f'| speed-up | {result["speed_up"]:.2f} |',
             f'| per-task cost t (serial mean) | {t_task:.2f} s |',
             f'| per-task cost on the workers (mean) | {result["per_task_on_workers"]:.2f} s |',
             f'| overhead per task o = (W T − Σt)/N | {overhead:.3f} s |',
             f'| scheduler time per task s ({args.noop} no-op tasks) | {1e3 * scheduler_per_task:.2f} ms |',
             f'| round trip of one no-op task (median of 20) | {1e3 * latency:.2f} ms |',
             f'| parallel results identical to serial | {identical} |',
             '', '| workers W | projected cases/s = min(W/(t+o), 1/s) |', '|---|---|']
    lines += [f'| {w} | {c:.3f} |' for w, c in rows]
    report = H.Report('dask_scaling')
    report.line(*lines)
    report.data = result
    report.write()
    sys.stdout.flush()
    os._exit(0)          # pythonfmu objects in this process crash the interpreter's teardown




COMMANDS = {
    'cpu-time': (cpu_time_arguments, cpu_time),
    'regression-spread': (regression_spread_arguments, regression_spread),
    'first-run': (first_run_arguments, first_run),
    'dask': (dask_arguments, dask),
}

if __name__ == '__main__':
    sys.exit(H.cli(__doc__, COMMANDS))
