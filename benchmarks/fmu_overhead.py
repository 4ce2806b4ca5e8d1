"""Per-call overhead of the two FMUs and the master's FMU slave in one coupled evaluation, two trees side by side.

    nice -n 10 python benchmarks/fmu_overhead.py --before DIR [--end-time T] [--repeats 3] [--scene FILE]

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
from driver.optimize import CoupledEvaluator
scene = load_scene(scene_file)
design = [d.start for d in scene.design]
evaluate = CoupledEvaluator(scene, 100e6, 100.0, end_time=end_time)
last = None

def run():
    global last
    t0 = time.perf_counter()
    last = evaluate(design)
    return time.perf_counter() - t0

def cumulative(stats, test):
    return sum(entry[3] for key, entry in stats.stats.items() if test(*key))

def profile():
    profiler = cProfile.Profile()
    profiler.enable()
    wall = run()
    profiler.disable()
    stats = pstats.Stats(profiler)
    calls = {name: cumulative(stats, lambda f, line, fn: f.endswith('fmpy/fmi2.py') and fn == name)
             for name in fmi_calls}
    engines = sum(cumulative(stats, lambda f, line, fn: f.endswith(end) and fn == fn_name)
                  for end, fn_name in engine_steps)
    return dict(total=wall, calls=calls, engines=engines)

print(marker + json.dumps(dict(ready=run())), flush=True)
for command in sys.stdin:
    command = command.strip()
    if command == 'eval':
        answer = dict(wall=run())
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


def overhead(profile):
    """Seconds in the per-step FMI calls outside the engines' steps."""
    return sum(profile['calls'].values()) - profile['engines']


def main():
    ap = argparse.ArgumentParser(description=__doc__.split('\n')[0])
    ap.add_argument('--before', type=Path, required=True, help='tree of the code to compare with')
    ap.add_argument('--scene', type=Path, default=Path('models/tyrolean_weir.toml'),
                    help='scene file, relative to each tree (default: the weir)')
    ap.add_argument('--end-time', type=float, default=None, help="stop the master at T s (default: the scene's)")
    ap.add_argument('--repeats', type=int, default=3)
    args = ap.parse_args()
    trees = {'before': args.before.resolve(), 'this branch': ROOT}
    git = lambda tree, *a: subprocess.run(['git', '-C', str(tree), *a], capture_output=True, text=True).stdout.strip()
    children = {name: Child(tree, tree / args.scene, args.end_time) for name, tree in trees.items()}
    walls = {name: [] for name in trees}
    for _ in range(args.repeats):
        for name, child in children.items():
            walls[name].append(child.ask('eval')['wall'])
    results = {name: child.ask('result') for name, child in children.items()}
    profiles = {name: child.ask('profile') for name, child in children.items()}
    for child in children.values():
        child.close()

    flat = {name: np.concatenate([[r['mass']], r['mass_grad'], r['ks'], np.ravel(r['ks_grad'])])
            for name, r in results.items()}
    difference = float(np.max(np.abs(flat['before'] - flat['this branch'])))
    end = f"{args.end_time:g} s" if args.end_time else "the scene's end time"
    lines = [f"coupled evaluation of {args.scene} to {end}, {args.repeats} evaluations per tree taken in turns",
             f"before: {trees['before']} ({git(trees['before'], 'rev-parse', '--short', 'HEAD') or 'no git'})",
             f"this branch: {git(ROOT, 'rev-parse', '--short', 'HEAD')}",
             "",
             f"{'':28s}{'before':>12s}{'this branch':>14s}{'ratio':>8s}"]
    row = lambda label, a, b, unit='s': lines.append(f"{label:28s}{a:11.3f}{unit}{b:13.3f}{unit}{b / a:8.2f}")
    row('wall, median', statistics.median(walls['before']), statistics.median(walls['this branch']))
    lines.append(f"{'  evaluations':28s}{' '.join(f'{w:.2f}' for w in walls['before']):>12s}"
                 f"{' '.join(f'{w:.2f}' for w in walls['this branch']):>14s}")
    p, q = profiles['before'], profiles['this branch']
    row('profiled evaluation', p['total'], q['total'])
    row('  engines\' steps', p['engines'], q['engines'])
    row('  adapter overhead', overhead(p), overhead(q))
    for call in FMI_CALLS:
        a, b = p['calls'][call], q['calls'][call]
        if call == 'fmi2DoStep':
            a, b, call = a - p['engines'], b - q['engines'], 'fmi2DoStep minus engines'
        row(f"    {call}", a, b)
    lines.append(f"{'  overhead share of total':28s}{100 * overhead(p) / p['total']:11.1f}%"
                 f"{100 * overhead(q) / q['total']:13.1f}%")
    lines.append(f"max |difference| of mass, KS and their gradients: {difference:.3g}")
    text = '\n'.join(lines)
    print(text)
    RESULTS.mkdir(parents=True, exist_ok=True)
    (RESULTS / 'fmu_overhead.txt').write_text(text + '\n')
    (RESULTS / 'fmu_overhead.json').write_text(json.dumps(dict(walls=walls, profiles=profiles,
                                                               max_difference=difference), indent=1))


if __name__ == '__main__':
    main()
