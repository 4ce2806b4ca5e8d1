"""What `python -m driver optimize` reports of an optimum: the summary (optimum.json and its line), the
plots (KS per element, convergence, the mechanism at its most loaded instant) and the re-run motion
(VTK series and GIF, driver/paraview.py)."""
import json

import numpy as np


def write_optimum(out, scene, result):
    """The summary of `result` (an OptimisationResult of `scene`) as a dict, also written to `out/optimum.json`:
    masses [kg], the mass reduction, max KS/limit, the active elements (KS > 0.995) and the design [its units]."""
    d0 = scene.check_design()
    summary = dict(scene=scene.name, converged=result.converged, reason=result.reason,
                   iterations=len(result.history), initial_mass=result.history[0]['mass'],
                   optimal_mass=result.evaluation.mass,
                   mass_reduction=1.0 - result.evaluation.mass / result.history[0]['mass'],
                   max_ks_over_limit=float(result.evaluation.ks.max()),
                   active_elements=[list(l) for l, k in zip(result.evaluation.labels, result.evaluation.ks)
                                    if k > 0.995],
                   design={v.name: dict(initial=float(x0), optimal=float(x), unit=v.unit)
                           for v, x0, x in zip(scene.design, d0, result.design)})
    (out / 'optimum.json').write_text(json.dumps(summary, indent=1))
    return summary


def summary_line(summary, out):
    """The last line `optimize` prints: mass before and after, max KS, active elements, where the results are."""
    lighter = summary['mass_reduction']
    return (f"mass {summary['initial_mass']:.3f} kg -> {summary['optimal_mass']:.3f} kg "
            f"({100 * abs(lighter):.1f} % {'lighter' if lighter >= 0 else 'heavier'}), "
            f"max KS {summary['max_ks_over_limit']:.4f} of the limit, "
            f"{len(summary['active_elements'])} active elements; results in {out}")


def write_optimum_motion(out, scene, design, step, stress_limit):
    """Re-run `design` of `scene`, values only (driver.paraview.record_motion; `step` [s]: the coupled run's
    communication and mechanism step, None: the scene's), and write the mechanism at its most loaded instant
    (mechanism_stress.png), the VTK series and the GIF."""
    from driver.paraview import record_motion, write_motion
    print(f"re-running the optimum of {scene.name} (values only) for the motion: VTK series and animation")
    motion = record_motion(scene, design, step_size=step, coupling=None if step is None else {'step': step})
    plot_mechanism(out, scene, motion, stress_limit)
    write_motion(out, motion, stress_limit)


def plot_results(out, scene, result, stress_limit):
    """KS per element at the optimum (Fig. 2 of the study), convergence history."""
    import matplotlib
    matplotlib.use('Agg')
    import matplotlib.pyplot as plt
    ev = result.evaluation
    bodies = list(dict.fromkeys(b for b, _ in ev.labels))        # '<body>' or '<body> [<case>]'
    cols = min(len(bodies), 2)
    rows = -(-len(bodies) // cols)
    fig, axes = plt.subplots(rows, cols, figsize=(5 * cols, 3.6 * rows), squeeze=False, sharey=True)
    for ax, b in zip(axes.flat, bodies):
        sel = [i for i, (bb, _) in enumerate(ev.labels) if bb == b]
        ax.bar(np.arange(len(sel)), ev.ks[sel] * stress_limit / 1e6, color='tab:blue')
        ax.axhline(stress_limit / 1e6, color='tab:red', lw=1.5, label=f'limit {stress_limit / 1e6:.0f} MPa')
        ax.set_title(b)
        ax.set_xlabel('element')
        ax.grid(alpha=0.3, axis='y')
    for ax in axes.flat[len(bodies):]:
        ax.set_visible(False)
    axes[0, 0].set_ylabel('KS estimate of max. σ_eq [MPa]')
    axes[0, 0].legend()
    fig.suptitle('Maximum stress over the motion at the optimum (KS)')
    fig.tight_layout()
    fig.savefig(out / 'ks_per_element.png', dpi=120)
    plt.close(fig)

    h = result.history
    fig, ax1 = plt.subplots(figsize=(6, 3.6))
    it = [e['iteration'] for e in h]
    ax1.plot(it, [e['mass'] for e in h], 'o-', color='tab:blue')
    ax1.set_xlabel('iteration')
    ax1.set_ylabel('structural mass [kg]', color='tab:blue')
    ax2 = ax1.twinx()
    ax2.plot(it, [e['max_constraint'] * stress_limit / 1e6 for e in h], 's--', color='tab:red')
    ax2.axhline(stress_limit / 1e6, color='tab:red', lw=0.8)
    ax2.set_ylabel('max KS stress [MPa]', color='tab:red')
    ax1.grid(alpha=0.3)
    fig.tight_layout()
    fig.savefig(out / 'convergence.png', dpi=120)
    plt.close(fig)


def plot_mechanism(out, scene, motion, stress_limit):
    """The mechanism at the most loaded instant of `motion` (driver.paraview.record_motion: the design re-run,
    values only), beams coloured by their equivalent stress."""
    import matplotlib
    matplotlib.use('Agg')
    import matplotlib.pyplot as plt

    t, bodies = motion.most_loaded()
    fig = plt.figure(figsize=(7.5, 5.5))
    ax = fig.add_subplot(projection='3d')
    cmap = plt.get_cmap('viridis')
    worst = max(stress.max() for _, _, stress in bodies.values())
    for xyz, elements, stress in bodies.values():
        for (i, j), sv in zip(elements, stress):
            ax.plot(*xyz[[i, j]].T, color=cmap(min(sv / stress_limit, 1.0)), lw=3)
    sm = plt.cm.ScalarMappable(cmap=cmap, norm=plt.Normalize(0, stress_limit / 1e6))
    fig.colorbar(sm, ax=ax, shrink=0.7, label='σ_eq [MPa]')
    ax.set_title(f'{scene.name} at t = {t:.2f} s (most loaded instant, max {worst / 1e6:.1f} MPa)')
    ax.set_xlabel('x [m]')
    ax.set_ylabel('y [m]')
    ax.set_zlabel('z [m]')
    fig.tight_layout()
    fig.savefig(out / 'mechanism_stress.png', dpi=120)
    plt.close(fig)
