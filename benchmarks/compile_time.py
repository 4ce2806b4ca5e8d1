"""CPU seconds to compile the engine's kernels into an empty cache, per scene, for a flexdesign tree.

    python benchmarks/compile_time.py [--tree DIR] [--label TEXT] [--scenes NAME ...] [--end-time T]

For each scene, two fresh interpreters run the same work with the tree DIR on PYTHONPATH and
FLEXMBS_CACHE_DIR set to one new, empty folder: import the engine (`flexmbs.compiled`, which
compiles whatever the tree compiles on import) and run `simulate_with_sensitivities` of the
scene to `--end-time` (all design directions, KS and stress tangents: what the mechanism FMU
runs).  The first run fills the cache, the second loads it; compile CPU = CPU(cold) − CPU(warm)
(CPU of the measured block only, the interpreter start and numpy import excluded); `variants`:
the kernel variants compiled (trees whose kernel_loader reports its compiles).  So the
number is the compile a user's first run of that scene pays, whether the tree compiles on
import or on first call.  Prints a table and appends it to benchmarks/results/compile_time.txt.
"""
import argparse
import json
import os
import subprocess
import sys
import tempfile
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
RESULT = ROOT / 'benchmarks' / 'results' / 'compile_time.txt'
SCENES = ('tyrolean_weir_coarse', 'slider_crank', 'spin_up_beam')

WORK = """
import json, time, sys
import numpy as np
wall, cpu = time.perf_counter(), time.process_time()
import flexmbs.compiled
from flexmbs.scene import load_scene
from flexmbs.sensitivity import simulate_with_sensitivities
r = simulate_with_sensitivities(load_scene({scene!r}), end_time={end_time!r})
kernel_loader = flexmbs.compiled.kernel_loader      # top-level in older trees, fmu_common's since
count = getattr(getattr(kernel_loader, 'REPORT', None), 'count', None)   # trees with a compile report
print(json.dumps(dict(cpu=time.process_time() - cpu, wall=time.perf_counter() - wall, steps=r.stats['steps'],
                      compiled=count)))
"""


def run(tree, scene_file, end_time, cache):
    """{cpu, wall, steps} of one interpreter doing WORK with the kernel cache `cache`."""
    env = dict(os.environ, PYTHONPATH=os.pathsep.join([str(tree), str(tree / 'fmu_src')]),
               FLEXMBS_CACHE_DIR=str(cache))
    env.pop('NUMBA_CACHE_DIR', None)
    out = subprocess.run([sys.executable, '-c', WORK.format(scene=str(scene_file), end_time=end_time)],
                         capture_output=True, text=True, env=env, cwd=tempfile.gettempdir())
    if out.returncode:
        raise RuntimeError(f'{scene_file}: {out.stderr[-2000:]}')
    return json.loads(out.stdout.strip().splitlines()[-1])


def main():
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument('--tree', type=Path, default=ROOT, help='flexdesign tree (default: this checkout)')
    parser.add_argument('--label', default='', help='what is measured (written with the table)')
    parser.add_argument('--scenes', nargs='+', default=SCENES, help=f'shipped scenes (default: {" ".join(SCENES)})')
    parser.add_argument('--end-time', type=float, default=0.1, help='simulated time of each run [s] (default 0.1)')
    args = parser.parse_args()
    tree = args.tree.resolve()
    lines = [f'{args.label or tree}: compile CPU into an empty cache (load average {os.getloadavg()[0]:.2f} at '
             f'the start, 2 cores)',
             f"  {'scene':24s} {'cold CPU [s]':>12} {'warm CPU [s]':>12} {'compile CPU [s]':>15} {'cold wall [s]':>13} {'variants':>8}"]
    print(lines[0], flush=True)
    print(lines[1], flush=True)
    for name in args.scenes:
        with tempfile.TemporaryDirectory() as cache:
            cold = run(tree, tree / 'models' / f'{name}.toml', args.end_time, cache)
            warm = run(tree, tree / 'models' / f'{name}.toml', args.end_time, cache)
        lines.append(f"  {name:24s} {cold['cpu']:12.1f} {warm['cpu']:12.1f} {cold['cpu'] - warm['cpu']:15.1f} "
                     f"{cold['wall']:13.1f} {cold['compiled'] if cold['compiled'] is not None else '-':>8}")
        print(lines[-1], flush=True)
    RESULT.parent.mkdir(parents=True, exist_ok=True)
    with RESULT.open('a') as fh:
        fh.write('\n'.join(lines) + '\n')


if __name__ == '__main__':
    main()
