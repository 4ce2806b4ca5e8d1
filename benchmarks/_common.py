"""Shared helpers of the benchmark scripts: scenes with position outputs, errors, tables, profiles.

Importing this module puts fmu_src on sys.path, so the scripts run without PYTHONPATH.
"""
import argparse
import cProfile
import csv
import pstats
import subprocess
import sys
import time
import tomllib
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parent.parent
RESULTS = ROOT / 'benchmarks' / 'results'
sys.path.insert(0, str(ROOT / 'fmu_src'))

from flexmbs.scene import load_scene  # noqa: E402  (needs the path above)

# material points whose global positions measure the accuracy of a run
POSITION_OUTPUTS = {
    'flexible_pendulum': [dict(type='node_position', name='tip', body='beam', node=1),
                          dict(type='node_position', name='mid', body='beam', node=5)],
    'slider_crank': [dict(type='node_position', name='crank_pin', body='crank', node=1),
                     dict(type='node_position', name='rod_mid', body='rod', node=1),
                     dict(type='body_position', name='slider', body='slider')],
}


def scene(name, positions_only=True, **solver):
    """A shipped scene (models/NAME.toml) with solver settings overridden; with `positions_only`
    its outputs are replaced by the global positions of material points (POSITION_OUTPUTS)."""
    with (ROOT / 'models' / f'{name}.toml').open('rb') as fh:
        data = tomllib.load(fh)
    data['solver'].update(solver)
    if positions_only:
        data['outputs'] = POSITION_OUTPUTS[name]
    return load_scene(data)


def engine_state():
    """The engine version measured: HEAD and the engine files with uncommitted changes."""
    git = lambda *a: subprocess.run(['git', '-C', str(ROOT), *a], capture_output=True, text=True).stdout
    dirty = git('status', '--porcelain', '--', 'fmu_src').splitlines()
    return f"engine at {git('rev-parse', '--short', 'HEAD').strip()}" + (
        f" + uncommitted changes in {', '.join(line[3:] for line in dirty)}" if dirty else '')


def configuration(doc, full, quick, quick_help):
    """Parse the command line (`--quick`), print the engine version; returns the chosen settings."""
    ap = argparse.ArgumentParser(description=doc.split('\n')[0])
    ap.add_argument('--quick', action='store_true', help=quick_help)
    cfg = quick if ap.parse_args().quick else full
    print(engine_state())
    return cfg


def position_columns(columns):
    """Indices (P, 3) of the x, y, z columns of every recorded point (node positions, body origins)."""
    names = [c for c, _ in columns]
    return np.array([[i, i + 1, i + 2] for i, n in enumerate(names) if n.endswith(('.x', '.Rx'))])


def coinciding(times, ref_times):
    """Index pairs (i, j) with times[i] == ref_times[j] (to round-off): exact comparison, no interpolation."""
    j = np.clip(np.searchsorted(ref_times, times), 1, len(ref_times) - 1)
    j = np.where(np.abs(ref_times[j - 1] - times) < np.abs(ref_times[j] - times), j - 1, j)
    keep = np.abs(ref_times[j] - times) <= 1e-9 * max(1.0, ref_times[-1])
    return np.flatnonzero(keep), j[keep]


def position_error(times, values, ref_times, ref_values):
    """Max over coinciding times and points of |r - r_ref| (Euclidean); values are (n_t, P, 3) or
    (n_t, k, P, 3) for tangents (then the max is over directions too)."""
    i, j = coinciding(times, ref_times)
    return float(np.max(np.linalg.norm(values[i] - ref_values[j], axis=-1)))


def timed(fn):
    """Wall and CPU (process) time [s] of fn() and its result; on a loaded machine the CPU time
    is the steadier measure of the work done."""
    w0, c0 = time.perf_counter(), time.process_time()
    result = fn()
    return time.perf_counter() - w0, time.process_time() - c0, result


def table(headers, rows, path=None):
    """Print an aligned text table (and write it as CSV to `path`); returns the text."""
    cells = [[str(h) for h in headers]] + [[str(c) for c in r] for r in rows]
    widths = [max(len(r[i]) for r in cells) for i in range(len(headers))]
    lines = ['  '.join(c.rjust(w) for c, w in zip(r, widths)) for r in cells]
    lines.insert(1, '-' * len(lines[0]))
    text = '\n'.join(lines)
    print(text)
    if path is not None:
        RESULTS.mkdir(parents=True, exist_ok=True)
        with open(path, 'w', newline='') as fh:
            csv.writer(fh).writerows(cells)
    return text


def profile(fn):
    """Run fn() under cProfile, timed in CPU (process) time so that other processes on the
    machine do not distort the split; returns the pstats.Stats."""
    prof = cProfile.Profile(time.process_time)
    prof.runcall(fn)
    return pstats.Stats(prof)


def top_functions(stats, n=15):
    """The `n` functions with the largest internal time, as text."""
    rows = sorted(stats.stats.items(), key=lambda kv: -kv[1][2])[:n]
    out = [f"{'calls':>9} {'tottime':>8} {'cumtime':>8}  function"]
    root = str(ROOT) + '/'
    for (file, line, func), (_, nc, tt, ct, _) in rows:
        out.append(f"{nc:9d} {tt:8.3f} {ct:8.3f}  {file.replace(root, '')}:{line}({func})")
    return '\n'.join(out)


def cumtime(stats, fn):
    """Cumulative time [s] of a Python function (0 if never called)."""
    code = fn.__code__
    entry = stats.stats.get((code.co_filename, code.co_firstlineno, code.co_name))
    return entry[3] if entry else 0.0


def breakdown(stats, total_fn, parts):
    """Split the cumulative time of `total_fn` into `parts` [(label, [added fns], [subtracted fns])]
    plus 'other'; returns [(label, seconds, percent)]."""
    total = cumtime(stats, total_fn)
    rows = [(label, sum(cumtime(stats, f) for f in plus) - sum(cumtime(stats, f) for f in minus))
            for label, plus, minus in parts]
    rows.append(('other', total - sum(s for _, s in rows)))
    return [(label, s, 100.0 * s / total) for label, s in rows]


def breakdown_text(rows):
    return '\n'.join(f"  {label:<48} {s:8.3f} s  {pct:5.1f} %" for label, s, pct in rows)
