"""CPU seconds per simulated second of this engine against the numpy engine at a git tag, in one run.

Scenes: the stand-alone Tyrolean weir cycle (servo drive of weir_mesh_convergence.py, 3.2 s),
the flexible pendulum and the slider-crank (0.5 s each).  Every (engine, scene) runs in its own
process: each reference engine is `git archive`d from its tag or commit (default
`engine-python-0a15627`, the last pure-numpy engine; `--reference` may be given several times)
into a temporary folder.  Reported per run: CPU time of the time loop
(process time, after one short warm-up run), CPU s per simulated s, ms per step, Newton
iterations per step, the warm-up's time, and for this engine the time its import took to load
the compiled kernels from the cache (`flexmbs.compiled.LOAD_CPU_SECONDS`).  The compile time
proper is measured with an empty kernel cache, for every compiled engine (this one and each compiled
reference, one after the other): a first process compiles, a second fresh process must only load.  With ``--repeat N`` every (engine, scene) runs N times, the engines
alternating, and the median CPU time is reported (with the least and the greatest).

    python benchmarks/engine_speed.py [--quick] [--reference TAG ...] [--repeat N]

Writes benchmarks/results/engine_speed.txt.
"""
import argparse
import json
import os
import subprocess
import sys
import tarfile
import tempfile
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parent.parent
RESULTS = ROOT / 'benchmarks' / 'results'
SCENES = {'tyrolean_weir': 3.2, 'flexible_pendulum': 0.5, 'slider_crank': 0.5}


def worker(engine, name, end_time):
    """Run one scene on the engine at `engine` (an fmu_src folder); print a JSON line."""
    sys.path.insert(0, str(engine))
    sys.path.insert(0, str(ROOT / 'benchmarks'))
    sys.path.append(str(ROOT))                           # hydraulics (scene checks of the co-simulation table)
    import tomllib
    from flexmbs.scene import load_scene
    from flexmbs.simulation import simulate
    with (ROOT / 'models' / f'{name}.toml').open('rb') as fh:
        data = tomllib.load(fh)
    data.setdefault('scene', {}).setdefault('name', name)
    if name.startswith('tyrolean_weir'):
        from weir_mesh_convergence import standalone       # scene data only; flexmbs is already imported
        data = standalone(data)
    import flexmbs
    assert Path(flexmbs.__file__).resolve().parent == (engine / 'flexmbs').resolve(), flexmbs.__file__
    compiled = sys.modules.get('flexmbs.compiled')       # None for the numpy engine
    t0 = time.process_time()
    simulate(load_scene(data).build(), end_time=max(0.02, end_time / 50))
    warm_up = time.process_time() - t0
    built = load_scene(data).build()
    t0 = time.process_time()
    r = simulate(built, end_time=end_time)
    cpu = time.process_time() - t0
    print(json.dumps(dict(cpu=cpu, warm_up=warm_up, kernel_load=compiled and compiled.LOAD_CPU_SECONDS,
                          kernel_load_wall=compiled and compiled.LOAD_SECONDS, steps=r.stats['steps'],
                          newton=r.stats['newton_iterations'], end_time=end_time)))


def run(engine, name, end_time, env=None):
    out = subprocess.run([sys.executable, __file__, '--worker', str(engine), name, str(end_time)],
                         capture_output=True, text=True, env=env, check=True)
    return json.loads(out.stdout.strip().splitlines()[-1])


def main():
    ap = argparse.ArgumentParser(description=__doc__.split('\n')[0])
    ap.add_argument('--quick', action='store_true', help='a tenth of the simulated time')
    ap.add_argument('--reference', action='append', help='git tag or commit of a reference engine (repeatable; '
                    'default engine-python-0a15627)')
    ap.add_argument('--repeat', type=int, default=1, help='runs of each (engine, scene); the median is reported')
    ap.add_argument('--worker', nargs=3, help=argparse.SUPPRESS)
    a = ap.parse_args()
    if a.worker:
        return worker(Path(a.worker[0]), a.worker[1], float(a.worker[2]))
    scale = 0.1 if a.quick else 1.0
    references = a.reference or ['engine-python-0a15627']
    head = subprocess.run(['git', '-C', str(ROOT), 'rev-parse', '--short', 'HEAD'], capture_output=True,
                          text=True).stdout.strip()
    lines = [f'this engine: {head} (+ working tree); references: {", ".join(references)}']
    with tempfile.TemporaryDirectory() as tmp:
        engines = {}
        for i, ref in enumerate(references):
            archive, folder = Path(tmp) / f'ref{i}.tar', Path(tmp) / f'ref{i}'
            subprocess.run(['git', '-C', str(ROOT), 'archive', '-o', str(archive), ref, 'fmu_src'], check=True)
            with tarfile.open(archive) as tf:
                tf.extractall(folder, filter='data')
            engines[ref] = folder / 'fmu_src'
        engines['this engine'] = ROOT / 'fmu_src'
        for i, (engine_label, eng) in enumerate(engines.items()):
            if not (eng / 'flexmbs' / 'compiled.py').exists():
                continue                                   # the numpy engine compiles nothing
            cold = dict(os.environ, FLEXMBS_CACHE_DIR=str(Path(tmp) / f'kernel-cache-{i}'))
            for label in ('compiling the kernels into an empty cache', 'a second fresh process, same cache'):
                first = run(eng, 'flexible_pendulum', 0.02, env=cold)
                lines.append(f'{engine_label}, {label}: import {first["kernel_load"]:.1f} s CPU '
                             f'({first["kernel_load_wall"]:.1f} s wall), then the first run {first["warm_up"]:.2f} s CPU')
        hdr = (f'{"scene":18s} {"engine":22s} {"sim [s]":>7s} {"steps":>6s} {"CPU [s]":>8s} {"CPU s/sim s":>11s} '
               f'{"ms/step":>8s} {"Newton/step":>11s} {"warm-up [s]":>11s} {"CPU range [s]":>14s}')
        lines += ['', hdr, '-' * len(hdr)]
        ratios = []
        for name, T in SCENES.items():
            runs = {label: [] for label in engines}
            for _ in range(a.repeat):
                for label, eng in engines.items():
                    runs[label].append(run(eng, name, T * scale))
            res = {}
            for label, rs in runs.items():
                cpus = sorted(r['cpu'] for r in rs)
                r = res[label] = dict(rs[0], cpu=float(np.median(cpus)))
                lines.append(f'{name:18s} {label:22s} {r["end_time"]:7.2f} {r["steps"]:6d} {r["cpu"]:8.2f} '
                             f'{r["cpu"] / r["end_time"]:11.2f} {1e3 * r["cpu"] / r["steps"]:8.2f} '
                             f'{r["newton"] / r["steps"]:11.2f} {r["warm_up"]:11.2f} '
                             f'{cpus[0]:6.2f}-{cpus[-1]:<6.2f}')
            ratios += [f'{ref} / this engine, {name}: {res[ref]["cpu"] / res["this engine"]["cpu"]:.2f}x'
                       for ref in references]
        lines += ['', f'CPU time of a reference / this engine (medians of {a.repeat} runs each):'] + ['  ' + r for r in sorted(ratios)]
    text = '\n'.join(lines)
    print(text)
    RESULTS.mkdir(parents=True, exist_ok=True)
    (RESULTS / 'engine_speed.txt').write_text(text + '\n')


if __name__ == '__main__':
    main()
