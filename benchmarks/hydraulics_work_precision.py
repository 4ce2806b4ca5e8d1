"""Work-precision of the hydraulic cylinder model: run time against error over H and sub-steps.

    python benchmarks/hydraulics_work_precision.py [--quick] [--repeats 3]

Scenario: a cleaning stroke under a prescribed, mechanism-like motion (valve opens, the
rod accelerates, decelerates into a hold at 0.35 m while the relief valve opens, the
valve reverses).  Inputs are the exact stroke and velocity at the communication points.
Errors: max |F - F_ref| / max |F_ref| at the common output times (every 20 ms), with
F_ref from H = 0.5 ms and 16 sub-steps (total error: coupling + integration), and against
the 16-sub-step run of the same H (integration error only).  Times are medians of
``--repeats`` runs.  Also measured: the cost of one CoolProp property call and the
overhead of 8 tangent directions.  Table to stdout, log-log plot to benchmarks/results/.
"""
from __future__ import annotations

import argparse
import statistics
import sys
import time
from pathlib import Path

import numpy as np
from CoolProp.CoolProp import PropsSI

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from hydraulics.circuit import CircuitParameters  # noqa: E402
from hydraulics.cylinder import HydraulicCylinder, simulate  # noqa: E402
from hydraulics.dual import Dual  # noqa: E402
from hydraulics.fluid import Fluid  # noqa: E402

T_END = 0.6
SAMPLE = 0.02


def motion(t):
    """Stroke and velocity: smooth rise 0.05 -> 0.35 m over 0.3 s, hold, then retract at 0.1 m/s."""
    s = np.clip(t / 0.3, 0.0, 1.0)
    x = 0.05 + 0.3 * (s - np.sin(2 * np.pi * s) / (2 * np.pi))
    v = np.where(t < 0.3, 0.3 / 0.3 * (1 - np.cos(2 * np.pi * s)), 0.0)
    x = np.where(t > 0.45, 0.35 - 0.1 * (t - 0.45), x)
    v = np.where(t > 0.45, -0.1, v)
    u = np.where(t < 0.45, 1.0, -1.0)
    return x, v, u


def run(h_comm: float, substeps: int, ndir: int = 0):
    """Force at the sample times, wall time and CoolProp calls of one run."""
    n = int(round(T_END / h_comm)) + 1
    x, v, u = motion(h_comm * np.arange(n))
    model = HydraulicCylinder(CircuitParameters(substeps=substeps), ndir,
                              [{"bore": 1.0}] + [{}] * (ndir - 1) if ndir else None)
    t0 = time.perf_counter()
    out = simulate(model, h_comm, x, v, u)
    elapsed = time.perf_counter() - t0
    every = int(round(SAMPLE / h_comm))
    return out["force"][::every], elapsed, model.circuit.fluid.property_calls


def property_call_cost(repeats: int) -> dict:
    """Median cost [s] of one pressure(rho, T) call (float, dual), of a p-T flash and of PropsSI."""
    fluid = Fluid("n-Dodecane")
    rho0, temperature, n = 735.0, 313.15, 20000
    calls = {"p(rho,T), floats": lambda r: fluid.pressure(r, temperature),
             "p(rho,T) + derivatives (dual)": lambda r: fluid.pressure(Dual(r, np.ones(3)), temperature),
             "rho(p,T) flash": lambda r: fluid.liquid_density(1e5 + (r - rho0) * 1e6, temperature),
             "PropsSI('P', 'D', rho, 'T', T) (not used)": lambda r: PropsSI("P", "D", r, "T", temperature,
                                                                             "n-Dodecane")}
    cost = {}
    for name, call in calls.items():
        samples = []
        for _ in range(repeats):
            t0 = time.perf_counter()
            for i in range(n):
                call(rho0 + 1e-3 * (i % 100))
            samples.append((time.perf_counter() - t0) / n)
        cost[name] = statistics.median(samples)
    return cost


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--quick", action="store_true", help="smaller grid, coarser reference")
    ap.add_argument("--repeats", type=int, default=3, help="timing repeats (median)")
    args = ap.parse_args(argv)
    comm = [0.02, 0.01, 0.005] if args.quick else [0.02, 0.01, 0.005, 0.002, 0.001]
    subs = [1, 2, 4, 8, 16]
    ref_h = 0.001 if args.quick else 0.0005
    ref, _, _ = run(ref_h, 16)
    scale = np.abs(ref).max()

    cost = property_call_cost(args.repeats)
    print("CoolProp n-Dodecane, one property call (median of %d x 20000):" % args.repeats)
    for name, c in cost.items():
        print(f"  {name:42s} {c * 1e6:7.2f} us")

    print("\nH [ms]  sub  h [ms]   run [s]  per step [ms]  CoolProp share  err total  err integration")
    rows = []
    for h_comm in comm:
        steps = int(round(T_END / h_comm))
        runs = {}
        for s in subs:
            results = [run(h_comm, s) for _ in range(args.repeats)]
            runs[s] = results[0][0], statistics.median(r[1] for r in results), results[0][2]
        for s, (f, t_med, calls) in runs.items():
            err = np.abs(f - ref).max() / scale
            integ = np.abs(f - runs[16][0]).max() / scale
            share = calls * cost["p(rho,T) + derivatives (dual)"] / t_med
            print(f"{h_comm * 1e3:6.1f}  {s:3d}  {h_comm / s * 1e3:6.3f}  {t_med:8.3f}  "
                  f"{t_med / steps * 1e3:13.3f}  {share:14.1%}  {err:9.2e}  "
                  + (f"{integ:15.2e}" if s != 16 else f"{'(16 sub-steps)':>15s}"))
            rows.append((h_comm, s, t_med, err, integ))

    h_t, s_t = 0.005, 4
    base = statistics.median(run(h_t, s_t)[1] for _ in range(args.repeats))
    tang = statistics.median(run(h_t, s_t, ndir=8)[1] for _ in range(args.repeats))
    print(f"\nTangent overhead, H = {h_t * 1e3:g} ms, {s_t} sub-steps: ndir = 0 {base:.3f} s, "
          f"ndir = 8 {tang:.3f} s (x{tang / base:.2f}; the interface Jacobian is always computed)")

    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, axes = plt.subplots(1, 2, figsize=(11, 4.5), sharex=True)
    for ax, col, what in ((axes[0], 3, "total error (vs H = %g ms, 16 sub-steps)" % (ref_h * 1e3)),
                          (axes[1], 4, "integration error (vs 16 sub-steps, same H)")):
        for h_comm in comm:
            sel = [r for r in rows if r[0] == h_comm and (col == 3 or r[1] != 16)]  # 16 is its own reference
            ax.loglog([r[2] for r in sel], [r[col] for r in sel], "o-", label=f"H = {h_comm * 1e3:g} ms")
            for r in sel:
                ax.annotate(str(r[1]), (r[2], r[col]), fontsize=7, textcoords="offset points", xytext=(3, 3))
        ax.set_xlabel("run time for 0.6 s simulated [s] (median)")
        ax.set_ylabel("max |F - F_ref| / max |F_ref|")
        ax.set_title(what, fontsize=10)
        ax.grid(True, which="both", alpha=0.3)
    axes[0].legend()
    fig.suptitle("HydraulicCylinder work-precision (labels: sub-steps per communication step)")
    out = ROOT / "benchmarks" / "results"
    out.mkdir(parents=True, exist_ok=True)
    fig.savefig(out / "hydraulics_work_precision.png", dpi=120, bbox_inches="tight")
    print(f"\nplot: {out / 'hydraulics_work_precision.png'}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
