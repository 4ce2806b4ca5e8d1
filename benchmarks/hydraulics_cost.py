"""Cost of one hydraulic communication step, today's code against earlier git refs; tabular CoolProp backends.

    python benchmarks/hydraulics_cost.py [--quick] [--repeats 3] [--refs REF ...]

1. The hydraulic cylinder's inputs (stroke, velocity, valve command and their tangents) and its
   call sequence (steps, get/set state of the correction passes) are recorded from one coupled run
   of each scene (driver.master.cosimulate, the scene's [cosimulation] settings, k = design
   directions).  The recording is replayed into the cylinder of each ref (its hydraulics/ extracted
   by git archive; the first ref is the baseline) and of this checkout, each in a fresh interpreter,
   in turn, `--repeats` times: CPU time per communication step (median over the steps, then over
   the repeats), its ratio to the baseline and to the last ref, and CoolProp property calls per step;
   every variant's outputs are compared with the baseline's.  This checkout's kernels are then
   compiled into an empty kernel cache and loaded from it, each in a fresh interpreter: the CPU time
   of both is reported apart (the replays load them from the warm cache, outside the timed steps).
2. CoolProp's tabular backends (BICUBIC&HEOS, TTSE&HEOS) against HEOS for the default fluid over
   the pressures and temperatures the cylinder sees: relative errors of p(rho, T) (the input pair
   of the time loop), of rho(p, T) and of (dp/drho)_T; the cost of building the tables on first use
   (in an empty table directory) and of one call; whether second partial derivatives (needed for
   the tangents of the interface Jacobian) are available.

Results: benchmarks/results/hydraulics_cost.{txt,json}.
"""
from __future__ import annotations

import argparse
import json
import os
import pickle
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np
from _common import RESULTS, ROOT, load_scene  # noqa: E402  (puts fmu_src on sys.path)

#: hydraulics/ as on main before issue 13 (186e73a, the baseline), on main before the compiled tape
#: (77d275b: the difference matrix, the extrapolated guess, one tangent pass in Python duals) and on main
#: before Newton on the expanded equation of state (682a616: the compiled tape, chord Newton with CoolProp at
#: every iterate; the last ref, the "vs" column).  Earlier versions to pass with --refs: 4b9f395 (chord
#: Newton with the merged tangent pass) and 32d001c (the balance over node arrays in numpy, measured and
#: reverted).
REFS = ('186e73a', '77d275b', '682a616')
SCENES = {'tyrolean_weir_coarse': 8, 'lever_cylinder': 3}      # scene -> design directions k
FLUID = 'n-Dodecane'
TEMPERATURES = (303.15, 313.15, 323.15)                         # K
PRESSURES = (1.0e5, 1.0e6, 5.0e6, 1.0e7, 1.9e7)                 # Pa, tank to relief line


# ------------------------------------------------------------------------------- recording and replay
def record(scene_name: str, k: int, end_time: float | None) -> dict:
    """The hydraulic calls of one coupled run: [('set', inputs) | ('get_state',) | ('set_state',) | ('step', t, h)]."""
    sys.path.insert(0, str(ROOT))
    from driver.library_slaves import library_pair
    from driver.master import communication_step, cosimulate, valve_command
    scene = load_scene(ROOT / 'models' / f'{scene_name}.toml')
    mechanism, hydraulic = library_pair(scene, k=k)
    calls = []
    for name in ('set', 'step', 'get_state', 'set_state'):
        method = getattr(hydraulic, name)

        def recorded(*args, _name=name, _method=method):
            calls.append((_name,) + tuple(np.array(a) if _name == 'set' else a for a in args
                                          if _name in ('set', 'step')))
            return _method(*args)
        setattr(hydraulic, name, recorded)
    cos = scene.cosimulation
    cosimulate(mechanism, hydraulic, communication_step(scene), end_time or scene.solver['end_time'], k,
               valve_command(scene), stabilise=cos['stabilise'], corrections=cos['corrections'])
    return dict(calls=calls, k=k, hydraulics=dict(cos['hydraulics']), step=communication_step(scene))


def replay(recording: dict) -> dict:
    """Replay the calls into a HydraulicCylinder (the `hydraulics` first on sys.path): CPU [s] and CoolProp
    calls per step, the outputs after every step [F, F_x, F_v, tangents]."""
    from hydraulics.circuit import CircuitParameters
    from hydraulics.cylinder import HydraulicCylinder
    k = recording['k']
    cyl = HydraulicCylinder(CircuitParameters(**recording['hydraulics']), k)
    fluid = cyl.circuit.fluid
    cpu, calls, outputs, saved, started = [], [], [], None, False
    for call in recording['calls']:
        if call[0] == 'set':
            v = call[1]
            cyl.set_inputs(v[0], v[1], v[2], v[3:3 + k], v[3 + k:3 + 2 * k])
            if not started:
                cyl.initialize()
                started = True
        elif call[0] == 'get_state':
            saved = cyl.get_state()
        elif call[0] == 'set_state':
            cyl.set_state(saved)
        else:
            n0, c0 = fluid.property_calls, time.process_time()
            o = cyl.do_step(call[1], call[2])
            cpu.append(time.process_time() - c0)
            calls.append(fluid.property_calls - n0)
            outputs.append(np.concatenate([[o.force, o.dforce_dstroke, o.dforce_dvelocity], o.force_tangent,
                                           o.dforce_dstroke_tangent, o.dforce_dvelocity_tangent]).tolist())
    return dict(cpu=cpu, calls=calls, outputs=outputs, module=sys.modules['hydraulics.cylinder'].__file__)


def relative_difference(outputs, reference) -> float:
    """max over the outputs of max_steps |outputs - reference| / max_steps |reference|."""
    outputs, reference = np.array(outputs), np.array(reference)
    scale = np.abs(reference).max(axis=0)
    return float((np.abs(outputs - reference).max(axis=0) / np.where(scale > 0, scale, 1.0)).max())


def compile_time() -> dict:
    """CPU and wall seconds of this checkout's kernel import into an empty kernel cache, then from the warm cache
    (fresh interpreters; `hydraulics.compiled.LOAD_CPU_SECONDS`, `LOAD_SECONDS`)."""
    code = ("import json, sys; sys.path[:0] = [sys.argv[1], sys.argv[1] + '/fmu_src']; "
            "from hydraulics import compiled as c; print(json.dumps([c.LOAD_CPU_SECONDS, c.LOAD_SECONDS]))")
    with tempfile.TemporaryDirectory() as cache:
        env = dict(os.environ, FLEXMBS_CACHE_DIR=cache)
        runs = [json.loads(subprocess.run([sys.executable, '-c', code, str(ROOT)], env=env, check=True,
                                          capture_output=True, text=True).stdout) for _ in range(2)]
    return dict(cold_cpu_s=runs[0][0], cold_wall_s=runs[0][1], warm_cpu_s=runs[1][0], warm_wall_s=runs[1][1])


def ref_tree(ref: str, into: Path) -> Path:
    """hydraulics/ of git ref `ref`, extracted under `into`."""
    archive = subprocess.run(['git', '-C', str(ROOT), 'archive', ref, 'hydraulics'], capture_output=True, check=True)
    subprocess.run(['tar', '-x', '-C', str(into)], input=archive.stdout, check=True)
    return into


def replay_in(root: Path, recording_file: Path) -> dict:
    """Replay in a fresh interpreter with `root`'s hydraulics first on sys.path."""
    out = recording_file.with_suffix(f'.{root.name}.json')
    subprocess.run([sys.executable, __file__, '--replay', str(recording_file), '--root', str(root),
                    '--out', str(out)], check=True)
    return json.loads(out.read_text())


# ------------------------------------------------------------------------------- tabular backends
def tabular_backends() -> dict:
    """Errors of BICUBIC&HEOS and TTSE&HEOS against HEOS, first-use and per-call cost (fresh table directory)."""
    import CoolProp.CoolProp as CP
    heos = CP.AbstractState('HEOS', FLUID)
    result = {}
    with tempfile.TemporaryDirectory() as tables:
        CP.set_config_string(CP.ALTERNATIVE_TABLES_DIRECTORY, tables)
        for backend in ('BICUBIC&HEOS', 'TTSE&HEOS'):
            w0 = time.perf_counter()
            tab = CP.AbstractState(backend, FLUID)
            tab.update(CP.PT_INPUTS, 1e6, 313.15)              # builds (or loads) the tables
            first_use = time.perf_counter() - w0
            rows = []
            for T in TEMPERATURES:
                for p in PRESSURES:
                    heos.update(CP.PT_INPUTS, p, T)
                    rho, dpdrho = heos.rhomass(), heos.first_partial_deriv(CP.iP, CP.iDmass, CP.iT)
                    tab.update(CP.PT_INPUTS, p, T)
                    rho_tab = tab.rhomass()
                    tab.update(CP.DmassT_INPUTS, rho, T)
                    p_tab, dpdrho_tab = tab.p(), tab.first_partial_deriv(CP.iP, CP.iDmass, CP.iT)
                    rows.append(dict(T=T, p=p, p_error=p_tab / p - 1.0, rho_error=rho_tab / rho - 1.0,
                                     dpdrho_error=dpdrho_tab / dpdrho - 1.0))
            try:
                tab.second_partial_deriv(CP.iP, CP.iDmass, CP.iT, CP.iDmass, CP.iT)
                second = 'available'
            except ValueError as exc:
                second = f'not available ({exc})'
            result[backend] = dict(first_use_s=first_use, rows=rows, second_partials=second,
                                   call_us={name: call_cost(state, pair, x, 313.15) for name, state, pair, x in
                                            (('p(rho,T) tabular', tab, CP.DmassT_INPUTS, 745.0),
                                             ('rho(p,T) tabular', tab, CP.PT_INPUTS, 1e7),
                                             ('p(rho,T) HEOS', heos, CP.DmassT_INPUTS, 745.0),
                                             ('rho(p,T) HEOS', heos, CP.PT_INPUTS, 1e7))})
        CP.set_config_string(CP.ALTERNATIVE_TABLES_DIRECTORY, '')
    return result


def call_cost(state, pair, x, T, n=20000) -> float:
    """Median [us] of 3 x n updates (x varied by 1e-6 relative)."""
    samples = []
    for _ in range(3):
        t0 = time.perf_counter()
        for i in range(n):
            state.update(pair, x * (1.0 + 1e-6 * (i % 100)), T)
        samples.append((time.perf_counter() - t0) / n * 1e6)
    return statistics.median(samples)


# ------------------------------------------------------------------------------- main
def main():
    ap = argparse.ArgumentParser(description=__doc__.split('\n')[0])
    ap.add_argument('--quick', action='store_true', help='coupled runs of 0.4 s, 1 repeat, no tabular tables')
    ap.add_argument('--repeats', type=int, default=3)
    ap.add_argument('--refs', nargs='+', default=list(REFS),
                    help=f'git refs of earlier hydraulics, the first is the baseline (default {" ".join(REFS)})')
    ap.add_argument('--replay', type=Path, help=argparse.SUPPRESS)
    ap.add_argument('--root', type=Path, help=argparse.SUPPRESS)
    ap.add_argument('--out', type=Path, help=argparse.SUPPRESS)
    args = ap.parse_args()
    if args.replay:
        sys.path.insert(0, str(args.root))
        args.out.write_text(json.dumps(replay(pickle.loads(args.replay.read_bytes()))))
        return
    repeats = 1 if args.quick else args.repeats
    head = subprocess.run(['git', '-C', str(ROOT), 'rev-parse', '--short', 'HEAD'], capture_output=True,
                          text=True).stdout.strip()
    status = subprocess.run(['git', '-C', str(ROOT), 'status', '--porcelain', 'hydraulics'], capture_output=True,
                            text=True).stdout.strip()
    this = f"{head}{'+changes' if status else ''} (this checkout)"
    lines = [f"hydraulics of {', '.join(args.refs)} and {this}; CPU per communication step, median over steps, "
             f"then over {repeats} repeats in turn; ratio = baseline ({args.refs[0]}) / variant", '']
    main_ref = args.refs[-1]
    header = (f"{'scene':<22} {'k':>2} {'H [s]':>6} {'steps':>6} {'variant':<32} {'CPU [ms]':>9} {'ratio':>7} "
              f"{'vs ' + main_ref:>11} {'CoolProp calls':>14} {'ratio':>6} {'max rel. diff':>13} "
              f"{'vs ' + main_ref:>11}")
    lines += [header, '-' * len(header)]
    report = dict(head=this, refs=args.refs, repeats=repeats, scenes={})
    with tempfile.TemporaryDirectory() as tmp:
        tmp = Path(tmp)
        variants = {}
        for ref in args.refs:
            (tmp / ref).mkdir()
            variants[ref] = ref_tree(ref, tmp / ref)
        variants[this] = ROOT
        for scene, k in SCENES.items():
            rec_file = tmp / f'{scene}.pkl'
            rec = record(scene, k, 0.4 if args.quick else None)
            rec_file.write_bytes(pickle.dumps(rec))
            runs = {name: [] for name in variants}
            for _ in range(repeats):
                for name, root in variants.items():
                    runs[name].append(replay_in(root, rec_file))
            cpu = {n: statistics.median(statistics.median(r['cpu']) for r in rs) * 1e3 for n, rs in runs.items()}
            calls = {n: float(np.mean(rs[0]['calls'])) for n, rs in runs.items()}
            base = args.refs[0]
            base_out = np.array(runs[base][0]['outputs'])
            diff, diff_main = ({n: relative_difference(rs[0]['outputs'], runs[ref][0]['outputs'])
                                for n, rs in runs.items()} for ref in (base, main_ref))
            for n in variants:
                lines.append(f"{scene:<22} {k:>2} {rec['step']:>6g} {len(base_out):>6} {n:<32} {cpu[n]:>9.2f} "
                             f"{cpu[base] / cpu[n]:>6.2f}x {cpu[main_ref] / cpu[n]:>10.2f}x "
                             f"{calls[n]:>14.1f} {calls[base] / calls[n]:>5.2f}x "
                             f"{diff[n]:>13.1e} {diff_main[n]:>11.1e}")
                print(lines[-1], flush=True)
            report['scenes'][scene] = dict(k=k, step=rec['step'], steps=len(base_out), cpu_ms=cpu,
                                           coolprop_calls_per_step=calls, max_relative_output_difference=diff,
                                           max_relative_output_difference_to_last_ref=diff_main,
                                           modules={n: rs[0]['module'] for n, rs in runs.items()})
    lines += ['', "max rel. diff: largest |variant - baseline| / max |baseline| over the steps of any output "
                  f"(F, F_x, F_v and their k tangents); vs {main_ref}: the same against {main_ref}'s outputs", '']
    compiled = compile_time()
    report['kernel_compile'] = compiled
    lines += [f"kernels of this checkout (hydraulics/compiled.py): {compiled['cold_cpu_s']:.1f} s CPU "
              f"({compiled['cold_wall_s']:.1f} s wall) to compile into an empty cache, {compiled['warm_cpu_s']:.2f} s "
              f"CPU ({compiled['warm_wall_s']:.2f} s wall) to load them from it (numba's import included)", '']
    if not args.quick:
        tab = tabular_backends()
        report['tabular'] = tab
        for backend, r in tab.items():
            lines.append(f"{backend} vs HEOS, {FLUID}: tables built in {r['first_use_s']:.1f} s (empty table "
                         f"directory); second partial derivatives {r['second_partials']}")
            lines.append('  ' + ', '.join(f"{n} {us:.2f} us" for n, us in r['call_us'].items()))
            lines.append(f"  {'T [K]':>7} {'p [Pa]':>9} {'p(rho,T) rel.':>14} {'rho(p,T) rel.':>14} "
                         f"{'dp/drho rel.':>13}")
            lines += [f"  {row['T']:>7.2f} {row['p']:>9.3g} {row['p_error']:>14.2e} {row['rho_error']:>14.2e} "
                      f"{row['dpdrho_error']:>13.2e}" for row in r['rows']]
            lines.append('')
    text = '\n'.join(lines)
    print(text)
    RESULTS.mkdir(parents=True, exist_ok=True)
    (RESULTS / 'hydraulics_cost.txt').write_text(text + '\n')
    (RESULTS / 'hydraulics_cost.json').write_text(json.dumps(report, indent=1) + '\n')


if __name__ == '__main__':
    main()
