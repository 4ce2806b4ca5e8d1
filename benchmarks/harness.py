"""The benchmark harness: timing, repeats taken in turns, medians, tables, results files, plots, profiles.

Every benchmark script (engine.py, reduction.py, fmu.py, suite.py) is a command line of subcommands
built by `cli`; a subcommand writes what it prints to benchmarks/results/<name>.txt (and its numbers
to <name>.json) through `Report`, and its figures to <name>.png through `save_plot`.

Importing this module puts the repository root (driver, hydraulics) and fmu_src first on sys.path,
so the scripts run from a fresh clone without PYTHONPATH and measure this tree.
"""
import argparse
import cProfile
import json
import os
import pstats
import statistics
import subprocess
import sys
import tarfile
import time
import tomllib
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parent.parent
#: where results go; BENCHMARK_RESULTS=DIR redirects them (a trial run that must not overwrite the committed files)
RESULTS = Path(os.environ.get('BENCHMARK_RESULTS', ROOT / 'benchmarks' / 'results'))
MODELS = ROOT / 'models'
sys.path[:0] = [str(ROOT), str(ROOT / 'fmu_src')]


# ------------------------------------------------------------------------------------------ command line
def cli(doc, commands, argv=None):
    """Parse `argv` into one of `commands` {name: (add_arguments(parser), run(args))}, print the engine
    version and run it; `doc` is the script's docstring (its first line the description)."""
    parser = argparse.ArgumentParser(description=doc, formatter_class=argparse.RawDescriptionHelpFormatter)
    sub = parser.add_subparsers(dest='command', required=True, metavar='COMMAND')
    for name, (add_arguments, run) in commands.items():
        p = sub.add_parser(name, help=(run.__doc__ or '').split('\n')[0], description=run.__doc__,
                           formatter_class=argparse.RawDescriptionHelpFormatter)
        add_arguments(p)
        p.set_defaults(run=run)
    args = parser.parse_args(argv)
    if not getattr(args, 'worker', None):
        print(engine_state(), flush=True)
    return args.run(args)


def quick_option(what):
    """The arguments of a subcommand whose only option is --quick (`what` it does)."""
    return lambda parser: parser.add_argument('--quick', action='store_true', help=what)


def git(*args, tree=ROOT):
    """stdout of `git -C TREE ARGS` (stripped)."""
    return subprocess.run(['git', '-C', str(tree), *args], capture_output=True, text=True).stdout.strip()


def engine_state():
    """The engine version measured: HEAD and the engine files with uncommitted changes."""
    dirty = git('status', '--porcelain', '--', 'fmu_src', 'hydraulics', 'driver').splitlines()
    return f"engine at {git('rev-parse', '--short', 'HEAD')}" + (
        f" + uncommitted changes in {', '.join(line.split(maxsplit=1)[1] for line in dirty)}" if dirty else '')


def commit_of(rev):
    """The full commit id of a git revision of this repository; SystemExit naming it if there is none
    (a tag or branch that a fresh clone lacks, a mistyped id)."""
    found = subprocess.run(['git', '-C', str(ROOT), 'rev-parse', '--verify', '--quiet', f'{rev}^{{commit}}'],
                           capture_output=True, text=True)
    if found.returncode != 0:
        raise SystemExit(f"reference {rev!r} is not a commit of this repository ({ROOT}): give a commit id, "
                         f"tag or branch that `git rev-parse {rev}` finds (e.g. `git log --oneline`)")
    return found.stdout.strip()


def checkout(rev, paths, into):
    """`paths` (e.g. ['fmu_src']) of git revision `rev` extracted under the folder `into` (git archive);
    returns `into`."""
    commit = commit_of(rev)
    into.mkdir(parents=True, exist_ok=True)
    archive = into / 'tree.tar'
    subprocess.run(['git', '-C', str(ROOT), 'archive', '-o', str(archive), commit, *paths], check=True)
    with tarfile.open(archive) as tf:
        tf.extractall(into, filter='data')
    archive.unlink()
    return into


# ------------------------------------------------------------------------------------------------ timing
def timed(fn):
    """Wall time (perf_counter) and CPU time (process_time) [s] of fn(), and its result; on a loaded
    machine the CPU time is the steadier measure of the work done."""
    w0, c0 = time.perf_counter(), time.process_time()
    result = fn()
    return time.perf_counter() - w0, time.process_time() - c0, result


def in_turns(jobs, repeats, progress=True):
    """Run every job of {label: fn} once per round, `repeats` rounds, so that all see the same machine
    load; returns {label: [(wall, cpu, result), ...]}."""
    runs = {label: [] for label in jobs}
    for r in range(repeats):
        for label, job in jobs.items():
            runs[label].append(timed(job))
        if progress:
            print(f'  round {r + 1}/{repeats} (wall/CPU [s]): '
                  + ', '.join(f'{label}: {runs[label][-1][0]:.2f}/{runs[label][-1][1]:.2f}' for label in jobs),
                  flush=True)
    return runs


def median(values):
    return statistics.median(values)


def cpu_per_call(fn, calls, repeats):
    """Median over `repeats` of the CPU time [s] per call of fn, over `calls` calls each (one call first
    to warm up)."""
    fn()
    times = []
    for _ in range(repeats):
        t0 = time.process_time()
        for _ in range(calls):
            fn()
        times.append((time.process_time() - t0) / calls)
    return median(times)


class WallTimer:
    """Wraps method `name` of class `cls` and adds up the wall time spent in it (`total` [s])."""

    def __init__(self, cls, name):
        self.total, inner = 0.0, getattr(cls, name)

        def wrapped(*args, **kwargs):
            t0 = time.perf_counter()
            try:
                return inner(*args, **kwargs)
            finally:
                self.total += time.perf_counter() - t0
        setattr(cls, name, wrapped)


# ------------------------------------------------------------------------------------ tables and results
def table(headers, rows):
    """An aligned text table (right-aligned columns, a rule under the header)."""
    cells = [[str(h) for h in headers]] + [[str(c) for c in r] for r in rows]
    widths = [max(len(r[i]) for r in cells) for i in range(len(headers))]
    lines = ['  '.join(c.rjust(w) for c, w in zip(r, widths)) for r in cells]
    lines.insert(1, '-' * len(lines[0]))
    return '\n'.join(lines)


class Report:
    """What a benchmark prints, collected for benchmarks/results/<name>.txt, and its numbers for
    <name>.json: `line` and `table` print at once; `write` saves both files."""

    def __init__(self, name):
        self.name, self.lines, self.data = name, [engine_state(), ''], {}

    def line(self, *text):
        for t in text:
            print(t, flush=True)
            self.lines.append(str(t))

    def table(self, headers, rows, title=None, key=None):
        """Print a table (under `title`); its rows also go to the JSON under `key` (default: title)."""
        if title:
            self.line('', title)
        self.line(table(headers, rows))
        self.data[key or title or f'table {len(self.data) + 1}'] = dict(headers=list(headers),
                                                                         rows=[list(r) for r in rows])

    def write(self, mode='w'):
        """Write <name>.txt (mode 'a': appended) and <name>.json; returns the text path."""
        RESULTS.mkdir(parents=True, exist_ok=True)
        path = RESULTS / f'{self.name}.txt'
        with path.open(mode) as fh:
            fh.write('\n'.join(self.lines) + '\n')
        (RESULTS / f'{self.name}.json').write_text(json.dumps(self.data, indent=1, default=_plain) + '\n')
        print(f'wrote {path} and {path.with_suffix(".json").name}', flush=True)
        return path


def _plain(value):
    """JSON form of numpy scalars and arrays (and anything else as its text)."""
    if isinstance(value, np.generic):
        return value.item()
    if isinstance(value, np.ndarray):
        return value.tolist()
    return str(value)


def figure(*args, **kwargs):
    """A matplotlib figure and axes (Agg backend: no display needed)."""
    import matplotlib
    matplotlib.use('Agg')
    import matplotlib.pyplot as plt
    return plt.subplots(*args, **kwargs)


def save_plot(fig, name, dpi=120):
    """Save a figure as benchmarks/results/<name>.png; returns the path."""
    RESULTS.mkdir(parents=True, exist_ok=True)
    path = RESULTS / f'{name}.png'
    fig.tight_layout()
    fig.savefig(path, dpi=dpi)
    print(f'plot: {path}', flush=True)
    return path


# ---------------------------------------------------------------------------------------------- profiles
def profile(fn):
    """Run fn() under cProfile, timed in CPU (process) time so that other processes on the machine do
    not distort the split; returns the pstats.Stats."""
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


def cumtime(stats, name):
    """Cumulative time [s] of the function 'module:Qual.name' (e.g. 'flexmbs.integrator:GeneralizedAlpha.step');
    0 if it was never called, None if it no longer exists (a profile split names what it measures by
    text, so that an engine reworked inside still runs the benchmark: the part is then reported n/a)."""
    import importlib
    module, _, qualname = name.partition(':')
    try:
        fn = importlib.import_module(module)
        for attr in qualname.split('.'):
            fn = getattr(fn, attr)
    except (ImportError, AttributeError):
        return None
    code = getattr(getattr(fn, 'py_func', fn), '__code__', None)      # numba dispatchers: their Python
    if code is None:
        return None
    entry = stats.stats.get((code.co_filename, code.co_firstlineno, code.co_name))
    return entry[3] if entry else 0.0


def breakdown(stats, total, parts):
    """Split the cumulative time of the function `total` into `parts` [(label, [added], [subtracted])]
    (names as `cumtime` takes them) plus 'other'; returns text, one line per part with seconds and
    percent (n/a for a part naming a function that no longer exists)."""
    whole = cumtime(stats, total) or float('nan')
    rows = []
    for label, plus, minus in parts:
        times = [cumtime(stats, f) for f in plus + minus]
        rows.append((label, None if None in times else sum(times[:len(plus)]) - sum(times[len(plus):])))
    rows.append(('other', whole - sum(s for _, s in rows if s is not None)))
    return '\n'.join(f"  {label:<60} " + ('     n/a' if s is None else f"{s:8.3f} s  {100.0 * s / whole:5.1f} %")
                     for label, s in rows)


# ----------------------------------------------------------------------------- scenes and position errors
#: material points whose global positions measure the accuracy of a run
POSITION_OUTPUTS = {
    'flexible_pendulum': [dict(type='node_position', name='tip', body='beam', node=1),
                          dict(type='node_position', name='mid', body='beam', node=5)],
    'slider_crank': [dict(type='node_position', name='crank_pin', body='crank', node=1),
                     dict(type='node_position', name='rod_mid', body='rod', node=1),
                     dict(type='body_position', name='slider', body='slider')],
}


def scene_data(name):
    """The dict of the shipped scene models/NAME.toml."""
    with (MODELS / f'{name}.toml').open('rb') as fh:
        return tomllib.load(fh)


def scene(name, positions_only=True, **solver):
    """A shipped scene with solver settings overridden; with `positions_only` its outputs are replaced
    by the global positions of material points (POSITION_OUTPUTS)."""
    from flexmbs.scene import load_scene
    data = scene_data(name)
    data['solver'].update(solver)
    if positions_only:
        data['outputs'] = POSITION_OUTPUTS[name]
    return load_scene(data)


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
