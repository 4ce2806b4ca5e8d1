"""First-run timeline of `python -m driver optimize --max-iter 1` into an empty kernel cache and build folder.

    python benchmarks/first_run_timeline.py [--tree DIR] [--label TEXT]

Runs the command from an empty temporary working directory with the flexdesign tree DIR on
PYTHONPATH (default: this checkout), FLEXMBS_CACHE_DIR and FLEXDESIGN_BUILD_DIR set to empty
temporary folders (a tree whose FMUs go to <tree>/build has that folder removed first), and
time-stamps every line it writes to stdout and stderr.  Prints the seconds to the first line,
to the first optimisation iteration (the line starting with "  1 "), the longest silence
between two lines and the total, then every line with its time; appends the summary to
benchmarks/results/first_run_timeline.txt.
"""
import argparse
import os
import re
import selectors
import shutil
import subprocess
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
RESULT = ROOT / 'benchmarks' / 'results' / 'first_run_timeline.txt'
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


def main():
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument('--tree', type=Path, default=ROOT, help='flexdesign tree to run (default: this checkout)')
    parser.add_argument('--label', default='', help='what is measured (written with the summary)')
    parser.add_argument('--max-iter', type=int, default=1)
    args = parser.parse_args()
    tree = args.tree.resolve()
    shutil.rmtree(tree / 'build', ignore_errors=True)          # trees that build their FMUs in the source tree
    with tempfile.TemporaryDirectory() as tmp:
        tmp = Path(tmp)
        for name in ('cwd', 'kernels', 'fmus'):
            (tmp / name).mkdir()
        env = dict(os.environ, PYTHONPATH=os.pathsep.join([str(tree), str(tree / 'fmu_src')]),
                   FLEXMBS_CACHE_DIR=str(tmp / 'kernels'), FLEXDESIGN_BUILD_DIR=str(tmp / 'fmus'),
                   PYTHONUNBUFFERED='1')
        lines, code = timeline([sys.executable, '-m', 'driver', 'optimize', '--max-iter', str(args.max_iter),
                                '--out', str(tmp / 'out')], tmp / 'cwd', env)
    first = lines[0][0]
    iteration = next((t for t, s, text in lines if s == 'stdout' and FIRST_ITERATION.match(text)), float('nan'))
    stamps = [0.0] + [t for t, _, _ in lines]
    silence = max(b - a for a, b in zip(stamps, stamps[1:]))
    total = lines[-1][0]
    load = os.getloadavg()[0]
    summary = (f"{args.label or tree}: first line {first:.1f} s, first iteration {iteration:.1f} s, "
               f"longest silence {silence:.1f} s, total {total:.1f} s, exit code {code} "
               f"(load average {load:.2f} at the end, 2 cores)")
    print(summary)
    for t, stream, text in lines:
        print(f'{t:7.1f} {stream:6s} {text}')
    RESULT.parent.mkdir(parents=True, exist_ok=True)
    with RESULT.open('a') as fh:
        fh.write(summary + '\n')
    return code


if __name__ == '__main__':
    sys.exit(main())
