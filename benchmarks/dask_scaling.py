"""Load cases on dask.distributed: speed-up of 2 workers over serial, scheduling overhead, projection.

    python benchmarks/dask_scaling.py [--repeats 2] [--end-time 0.4] [--workers 2] [--noop 200]

The coarse weir's three load cases (models/tyrolean_weir_coarse_cases.toml) at the start
design, each case `--repeats` times, every co-simulation with all 8 design directions and
stopped at `--end-time`, through driver.runner exactly as `python -m driver optimize` and
`study` run them:

1. serial: SerialRunner in this process (kept FMU instances, reset between evaluations);
2. dask: DaskRunner, a LocalCluster of `--workers` single-threaded worker processes;
   one warm-up task per worker first (its FMU pair instantiated), then the same requests;
3. scheduling overhead: `--noop` empty tasks through the same client (throughput: wall
   per task of all submitted at once; latency: median round trip of one task).

Per-task cost t = mean wall of a serial evaluation; overhead per task in the parallel run
o = (W T_wall − Σ t_i) / N (scheduling, transfer and idle workers at the end).  Projection
on paper for W workers: cases/s = min(W / (t + o), 1 / s) with s the scheduler's time per
task (the no-op throughput), assuming t does not grow with W (no shared-core contention).
Writes benchmarks/results/dask_scaling.{json,txt}.
"""
import argparse
import dataclasses
import json
import os
import statistics
import sys
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
sys.path[:0] = [str(ROOT), str(ROOT / 'fmu_src')]

from driver.fmus import build_pair  # noqa: E402
from driver.load_cases import case_scene  # noqa: E402
from driver.runner import DaskRunner, Payload, Request, SerialRunner  # noqa: E402
from flexmbs.scene import load_scene  # noqa: E402

SCENE = ROOT / 'models' / 'tyrolean_weir_coarse_cases.toml'


def noop(i):
    return i


def load_average():
    return ' '.join(f'{x:.2f}' for x in os.getloadavg())


def main():
    ap = argparse.ArgumentParser(description=__doc__.split('\n')[0])
    ap.add_argument('--repeats', type=int, default=2, help='evaluations of each load case (default 2)')
    ap.add_argument('--end-time', type=float, default=0.4, help='co-simulated time per case [s] (default 0.4)')
    ap.add_argument('--workers', type=int, default=2, help='LocalCluster worker processes (default 2)')
    ap.add_argument('--noop', type=int, default=200, help='empty tasks for the overhead (default 200)')
    args = ap.parse_args()

    scene = load_scene(SCENE)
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
    text = '\n'.join(lines)
    print(text)
    out = ROOT / 'benchmarks' / 'results'
    out.mkdir(parents=True, exist_ok=True)
    (out / 'dask_scaling.txt').write_text(text + '\n')
    (out / 'dask_scaling.json').write_text(json.dumps(result, indent=1))


if __name__ == '__main__':
    main()
    sys.stdout.flush()
    os._exit(0)          # pythonfmu objects in this process crash the interpreter's teardown
