"""The reference coupling of the mechanism and the hydraulics: Gauss–Seidel steps corrected until the
force law meets the hydraulic force at every step end (values only), against which the schemes'
coupling error is measured (tests/test_coupling_convergence.py, `benchmarks/fmu.py cosim-work-precision`).
"""
import numpy as np

from driver.master import constant_command, cosimulate


def monolithic(mechanism, hydraulic, step, end_time, command=constant_command(), tolerance=1e-2, progress=None,
               progress_interval=1.0):
    """The reference coupling: Gauss–Seidel whose steps are corrected until the mechanism's force at the
    step end meets the hydraulic force, |F_law(t_n+1) − F_n+1| ≤ `tolerance` [N] (values; the first step
    holds F_0 as every scheme does).  Raises if a step needs more than MAX_COUPLING_CORRECTIONS passes.
    `progress`, `progress_interval`: as `cosimulate`'s."""
    from flexmbs.scene_schema import MAX_COUPLING_CORRECTIONS
    r = cosimulate(mechanism, hydraulic, step, end_time, 0, command, corrections=MAX_COUPLING_CORRECTIONS,
                   tolerance=tolerance, progress=progress, progress_interval=progress_interval)
    worst = int(np.argmax(np.abs(r.mismatch)))
    if abs(r.mismatch[worst]) > tolerance:
        raise RuntimeError(f"monolithic coupling: no convergence at t = {worst * step:g} s (force mismatch "
                           f"{r.mismatch[worst]:.3g} N after {r.passes[worst]} passes)")
    return r
