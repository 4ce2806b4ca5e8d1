"""Per-call overhead of the two FMUs and the master's FMU slave in one coupled evaluation, two trees side by side.

    nice -n 10 python benchmarks/fmu_overhead.py --before DIR [--label TEXT] [--end-time T] [--repeats 3] [--scene FILE]

DIR is a checkout of the code to compare with (e.g. ``git worktree add DIR main`` or
``git archive main | tar -x -C DIR``).  Each tree runs in its own child process (its own
sys.path, its own FMU builds in <tree>/build): one coupled evaluation of the weir
(driver.optimize.CoupledEvaluator at the scene's start design, stress limit 100 MPa,
KS rho 100, all design directions) to warm up, then the two children take turns, one
evaluation at a time, `--repeats` times each (wall time, median), then one evaluation each
under cProfile.  The profile splits the time in the per-step FMI calls (fmpy's fmi2DoStep,
fmi2SetReal, fmi2GetReal, fmi2Get/Set/FreeFMUstate, counted from the master's side) into the
engines' steps (flexmbs.cosim.MechanismStepper.do_step, hydraulics.cylinder.HydraulicCylinder.do_step)
and the rest, the adapter overhead: the FMI boundary's checks and state copies, the outputs,
the wrappers.  The last unprofiled evaluations of the two trees are compared: mass, KS and
their gradients (max |difference|, 0 if the arithmetic is the same).

Prints a table and writes it to benchmarks/results/fmu_overhead.txt (.json beside it).
"""
import argparse
import json
import os
import statistics
import subprocess
import sys
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parent.parent
RESULTS = ROOT / 'benchmarks' / 'results'

#: the per-step FMI calls, as fmpy's functions (fmpy/fmi2.py) that the master's FmuSlave calls
FMI_CALLS = ('fmi2DoStep', 'fmi2SetReal', 'fmi2GetReal', 'fmi2GetFMUstate', 'fmi2SetFMUstate', 'fmi2FreeFMUstate')
#: the engines' steps inside fmi2DoStep: (file name ending, function)
ENGINE_STEPS = (('flexmbs/cosim.py', 'do_step'), ('hydraulics/cylinder.py', 'do_step'))

#: the child's answers start with this (other lines on its stdout, e.g. the FMU builds, are passed on)
ANSWER = 'answer: '
#: the child: reads commands (eval, profile, result) on stdin, answers one line ANSWER + JSON each
CHILD = r'''
import cProfile, json, pstats, sys, time
from pathlib import Path
scene_file, end_time, fmi_calls, engine_steps, marker = json.loads(sys.argv[1])
from flexmbs.scene import load_scene
from flexmbs.cosim import MechanismStepper
from hydraulics.cylinder import HydraulicCylinder
from driver.fmu_slave import FmuSlave
from driver.evaluators import CoupledEvaluator
seconds = {}

def timed(cls, method, key=None):
    """cls.method accumulating its wall time in seconds[key or its first argument] (the FMUs import these
    modules from this tree's sys.path: the same classes)."""
    plain = getattr(cls, method)
    def wrapper(self, *args):
        t0 = time.perf_counter()
        try:
            return plain(self, *args)
        finally:
            name = key or args[0]
            seconds[name] = seconds.get(name, 0.0) + time.perf_counter() - t0
    setattr(cls, method, wrapper)

timed(FmuSlave, '_call')
for cls, (end, method) in zip((MechanismStepper, HydraulicCylinder), engine_steps):
    timed(cls, method, 'engines')
scene = load_scene(scene_file)
design = [d.start for d in scene.design]
evaluate = CoupledEvaluator(scene, 100e6, 100.0, end_time=end_time)
last = None

def run():
    global last
    seconds.clear()
    t0 = time.perf_counter()
    last = evaluate(design)
    wall = time.perf_counter() - t0
    return dict(total=wall, calls={name: seconds.get(name, 0.0) for name in fmi_calls},
                engines=seconds.get('engines', 0.0))

def cumulative(stats, test):
    return sum(entry[3] for key, entry in stats.stats.items() if test(*key))

def profile():
    profiler = cProfile.Profile()
    profiler.enable()
    wall = run()['total']
    profiler.disable()
    stats = pstats.Stats(profiler)
    calls = {name: cumulative(stats, lambda f, line, fn: f.endswith('fmpy/fmi2.py') and fn == name)
             for name in fmi_calls}
    engines = sum(cumulative(stats, lambda f, line, fn: f.endswith(end) and fn == fn_name)
                  for end, fn_name in engine_steps)
    return dict(total=wall, calls=calls, engines=engines)

run()
print(marker + json.dumps('ready'), flush=True)
for command in sys.stdin:
    command = command.strip()
    if command == 'eval':
        answer = run()
    elif command == 'profile':
        answer = profile()
    else:
        answer = dict(mass=float(last.mass), mass_grad=last.mass_grad.tolist(), ks=last.ks.tolist(),
                      ks_grad=last.ks_grad.tolist())
    print(marker + json.dumps(answer), flush=True)
'''


class Child:
    """One tree's evaluator in its own interpreter."""

    def __init__(self, tree, scene_file, end_time):
        env = dict(os.environ, PYTHONPATH=f"{tree}{os.pathsep}{tree / 'fmu_src'}")
        self.process = subprocess.Popen(
            [sys.executable, '-c', CHILD, json.dumps([str(scene_file), end_time, FMI_CALLS, ENGINE_STEPS, ANSWER])],
            cwd=tree, env=env, stdin=subprocess.PIPE, stdout=subprocess.PIPE, text=True)
        self.ready = self._answer()

    def _answer(self):
        for line in self.process.stdout:
            if line.startswith(ANSWER):
                return json.loads(line.removeprefix(ANSWER))
            print(line, end='', file=sys.stderr)
        raise RuntimeError(f"child exited with {self.process.wait()}")

    def ask(self, command):
        self.process.stdin.write(command + '\n')
        self.process.stdin.flush()
        return self._answer()

    def close(self):
        self.process.stdin.close()
        self.process.wait()


def split(run):
    """{quantity: seconds} of one evaluation: total, engines' steps, adapter overhead (the per-step FMI
    calls outside the engines' steps) and its parts by FMI call."""
    parts = dict(run['calls'], fmi2DoStep=run['calls']['fmi2DoStep'] - run['engines'])
    return dict(total=run['total'], engines=run['engines'], overhead=sum(parts.values()), **parts)


def table(title, before, after):
    """Lines of the median split of the evaluations `before` and `after` (lists of runs)."""
    medians = [{key: statistics.median(split(run)[key] for run in runs) for key in split(runs[0])}
               for runs in (before, after)]
    labels = dict(total=title, engines="  engines' steps", overhead='  adapter overhead',
                  fmi2DoStep='    fmi2DoStep minus engines', **{c: f'    {c}' for c in FMI_CALLS[1:]})
    lines = [f"{label:30s}{medians[0][key]:10.3f} s{medians[1][key]:12.3f} s{medians[1][key] / medians[0][key]:8.2f}"
             for key, label in labels.items()]
    share = [100 * m['overhead'] / m['total'] for m in medians]
    return lines + [f"{'  overhead share of the total':30s}{share[0]:10.1f} %{share[1]:12.1f} %"]


def listing(runs):
    return ' '.join(f"{run['total']:.2f}" for run in runs)


def main():
    ap = argparse.ArgumentParser(description=__doc__.split('\n')[0])
    ap.add_argument('--before', type=Path, required=True, help='tree of the code to compare with')
    ap.add_argument('--scene', type=Path, default=Path('models/tyrolean_weir.toml'),
                    help='scene file, relative to each tree (default: the weir)')
    ap.add_argument('--end-time', type=float, default=None, help="stop the master at T s (default: the scene's)")
    ap.add_argument('--repeats', type=int, default=3)
    ap.add_argument('--label', help="what the tree --before is (default: its git HEAD)")
    args = ap.parse_args()
    trees = {'before': args.before.resolve(), 'this branch': ROOT}
    git = lambda tree, *a: subprocess.run(['git', '-C', str(tree), *a], capture_output=True, text=True).stdout.strip()
    children = {name: Child(tree, tree / args.scene, args.end_time) for name, tree in trees.items()}
    runs = {name: [] for name in trees}
    for _ in range(args.repeats):
        for name, child in children.items():
            runs[name].append(child.ask('eval'))
    results = {name: child.ask('result') for name, child in children.items()}
    profiles = {name: child.ask('profile') for name, child in children.items()}
    for child in children.values():
        child.close()

    flat = {name: np.concatenate([[r['mass']], r['mass_grad'], r['ks'], np.ravel(r['ks_grad'])])
            for name, r in results.items()}
    difference = float(np.max(np.abs(flat['before'] - flat['this branch'])))
    end = f"{args.end_time:g} s" if args.end_time else "the scene's end time"
    lines = [f"coupled evaluation of {args.scene} to {end}, {args.repeats} evaluations per tree taken in turns",
             f"before: {trees['before']} ({args.label or git(trees['before'], 'rev-parse', '--short', 'HEAD')})",
             f"this branch: {git(ROOT, 'rev-parse', '--short', 'HEAD')}", "",
             f"{'':30s}{'before':>12s}{'this branch':>14s}{'ratio':>8s}",
             *table(f'evaluation, median of {args.repeats}', runs['before'], runs['this branch']),
             *(f"  the evaluations, {name} [s]: {listing(runs[name])}" for name in trees),
             *table('under cProfile', [profiles['before']], [profiles['this branch']]),
             f"max |difference| of mass, KS and their gradients: {difference:.3g}"]
    text = '\n'.join(lines)
    print(text)
    RESULTS.mkdir(parents=True, exist_ok=True)
    (RESULTS / 'fmu_overhead.txt').write_text(text + '\n')
    (RESULTS / 'fmu_overhead.json').write_text(json.dumps(dict(runs=runs, profiles=profiles,
                                                               max_difference=difference), indent=1))


if __name__ == '__main__':
    main()
