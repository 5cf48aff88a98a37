"""The plots of a simulation run (matplotlib, Agg): the states against the reference,
the estimate, the errors, the forces and duties (:func:`write_plots`)."""
from __future__ import annotations

from pathlib import Path

import numpy as np

from runtime_py.report.metrics import R_L, R_T, errors


#: legend beside its panel, outside the data area (the layout makes room)
LEGEND_OUTSIDE = dict(loc="upper left", bbox_to_anchor=(1.01, 1.0), borderaxespad=0.0,
                      fontsize=7, frameon=False)


def _plot_state_panel(ax, t, true, est, des):
    """One coordinate: the truth a wide light band, the estimate a thin dark line
    on top of it (visible where they coincide: the band shows around it), the
    reference dashed. Arrays (N,), SI units. The figure carries one legend."""
    ax.plot(t, true, color="tab:green", lw=3.0, alpha=0.35, zorder=2, label="true")
    ax.plot(t, est, color="tab:blue", lw=0.8, zorder=3, label="estimate (EKF)")
    ax.plot(t, des, "--", color="black", lw=0.9, zorder=4, label="desired")
    ax.grid(True, alpha=0.3)


LABELS_Q = [("x", "m"), ("y", "m"), ("z", "m"), ("φ (roll)", "rad"), ("θ (pitch)", "rad"),
            ("ψ (yaw)", "rad")]


def state_figure(plt, result, offset: int, des, heading: str):
    """The six coordinates of the pose (``offset`` 0) or of its rates (6): one
    panel each, one legend for the figure."""
    suffix = "/s" if offset else ""
    fig, axes = plt.subplots(3, 2, figsize=(13, 8), sharex=True, layout="constrained")
    for i, ax in enumerate(axes.T.ravel()):
        name, unit = LABELS_Q[i]
        _plot_state_panel(ax, result.t, result.xi[:, offset + i], result.xi_hat[:, offset + i],
                          des[:, i])
        ax.set_ylabel(f"{'d' + name.split()[0] + '/dt' if offset else name} [{unit}{suffix}]")
    for ax in axes[-1]:
        ax.set_xlabel("time [s]")
    fig.suptitle(heading)
    handles, names = axes[0, 0].get_legend_handles_labels()
    fig.legend(handles, names, loc="outside upper right", ncol=3, fontsize=8,
               frameon=False)                       # once for the six panels
    return fig


def write_plots(result, params, out_dir: str | Path) -> list[Path]:
    """PNG figures in the style of the paper's Figures 9-13, each panel with
    its legend beside it."""
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    out_dir = Path(out_dir)
    t = result.t
    title = (f"{result.reference.name}, "
             f"{'paper mode' if result.options.paper else 'default mode'}")
    files = []

    def save(fig, ax, ylabel, heading, path):
        ax.set_xlabel("time [s]")
        ax.set_ylabel(ylabel)
        ax.grid(True, which="both", alpha=0.3)
        ax.set_title(heading)
        ax.legend(**LEGEND_OUTSIDE)
        fig.savefig(path, dpi=110)
        plt.close(fig)
        return path

    for kind, offset, des in (("positions", 0, result.q_des), ("velocities", 6, result.qd_des)):
        fig = state_figure(plt, result, offset, des, f"{kind.capitalize()}: {title}")
        path = out_dir / f"{kind}.png"
        fig.savefig(path, dpi=110)
        plt.close(fig)
        files.append(path)

    fig, ax = plt.subplots(figsize=(11, 4.5), layout="constrained")
    for i in range(6):
        ax.plot(t, result.F[:, i], lw=1.0, label=f"leg {i + 1}")
    files.append(save(fig, ax, "leg force F [N]", f"Leg forces (limits ±{params.max_force:g} N): "
                      f"{title}", out_dir / "forces.png"))
    if getattr(result, "duty", None) is not None:
        fig, ax = plt.subplots(figsize=(11, 4.5), layout="constrained")
        for i in range(6):
            ax.plot(t, result.duty[:, i], lw=1.0, label=f"leg {i + 1}")
        ax.set_ylim(-1.05, 1.05)
        files.append(save(fig, ax, "duty", f"Leg duties (P16 legs, {result.options.drive} "
                          f"drive stage): {title}", out_dir / "duties.png"))

    e_t, e_l = errors(result)
    fig, ax = plt.subplots(figsize=(11, 4.5), layout="constrained")
    ax.semilogy(t, np.maximum(e_t, 1e-12), color="tab:red", lw=1.0,
                label="tracking $e_t = \\|\\xi - \\xi_{des}\\|$")
    ax.semilogy(t, np.maximum(e_l, 1e-12), color="tab:blue", lw=1.0,
                label="estimation $e_l = \\|\\hat\\xi - \\xi\\|$")
    ax.axhline(R_T, color="tab:red", ls="--", lw=0.8, label=f"$r_t$ = {R_T}")
    ax.axhline(R_L, color="tab:blue", ls="--", lw=0.8, label=f"$r_l$ = {R_L}")
    files.append(save(fig, ax, "error norm [mixed: m, rad, m/s, rad/s]", f"Errors: {title}",
                      out_dir / "errors.png"))
    return files
