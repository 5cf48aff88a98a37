"""The report of a leg drive's identification: the fit table as printed
(:func:`format_result`) and the plot of measured against simulated
(:func:`write_plot`)."""
from __future__ import annotations

import math
from pathlib import Path

import numpy as np

from modelgen import drive as drv

from runtime_py.identify.fit import IdentResult
from runtime_py.identify.io import LogError, atomic_write


def plot_format(path) -> str:
    """The image format a plot file's suffix names (png without one); LogError
    for one matplotlib cannot write or for a folder."""
    from matplotlib.backends.backend_agg import FigureCanvasAgg
    from matplotlib.figure import Figure

    path = Path(path)
    if path.is_dir():
        raise LogError(f"{path}: is a folder (--plot names the image file)")
    fmt = path.suffix.lstrip(".").lower() or "png"
    supported = FigureCanvasAgg(Figure()).get_supported_filetypes()
    if fmt not in supported:
        raise LogError(f"{path.name}: matplotlib cannot write .{fmt} (give one of "
                       f"{', '.join('.' + k for k in sorted(supported))})")
    return fmt


def write_plot(result: IdentResult, path, title: str = "") -> Path:
    """Measured and simulated pot voltage over the log, the residual and the
    duty (matplotlib, Agg), atomically; the format from the file's suffix."""
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    path = Path(path)
    fmt = plot_format(path)
    t = result.t
    fig, axes = plt.subplots(3, 1, figsize=(12, 8), sharex=True, layout="constrained",
                             gridspec_kw={"height_ratios": [3, 1.4, 1.2]})
    ax = axes[0]
    ax.plot(t, result.measured, lw=0.8, color="0.45", label="measured")
    ax.plot(t, result.simulated, lw=1.0, color="C3", label="simulated (fitted model)")
    if result.calibration is not None:
        c = result.calibration
        for v, lab in ((c.v_retracted, "retracted stop"), (c.v_extended, "extended stop")):
            ax.axhline(v, lw=0.6, ls=":", color="C0")
        ax.axvline(t[result.fit_start], lw=0.8, ls="--", color="C0",
                   label="the fit starts (after the sweep)")
    ax.set_ylabel("pot voltage [V]")
    ax.legend(loc="upper right", fontsize=8)
    ax.set_title(title or f"leg {result.leg}: RMS residual {result.rms_v * 1e3:.2f} mV "
                 f"({result.rms_m * 1e3:.3f} mm), fit {result.fit_percent:.2f} %")
    r = np.where(result.used, result.simulated - result.measured, np.nan)
    axes[1].plot(t, r * 1e3, lw=0.6, color="C3")
    axes[1].set_ylabel("simulated -\nmeasured [mV]")
    axes[2].plot(t, result.duty, lw=0.8, color="C2")
    axes[2].set_ylabel("duty")
    axes[2].set_ylim(-1.05, 1.05)
    axes[2].set_xlabel("time [s]")
    for a in axes:
        a.grid(True, alpha=0.3)

    def write(tmp):
        fig.savefig(tmp, dpi=110, format=fmt)
    try:
        return atomic_write(path, write)
    finally:
        plt.close(fig)


def format_result(result: IdentResult) -> str:
    """The fit table (parameter, value, 95 % interval, unit, status), the fit's
    quality, the leg-side values and the notes, as printed by the command."""
    lines = [f"{'parameter':24s}{'value':>14s}{'95 % interval':>26s}  {'unit':10s}status"]
    for e in result.estimates:
        if math.isfinite(e.ci):
            rel = f" ({100 * e.ci / abs(e.value):.2g} %)" if e.value else ""
            ci = f"+- {e.ci:.3g}{rel}"
        else:
            ci = "-"
        status = {"fitted": "fitted", "sweep": "fitted (end-stop sweep)",
                  "residuals": "from the residuals", "held": "held (parameter file)"}[e.status]
        if e.name in ("s0", "v0"):
            status = "fitted (start of the fit, not written)"
        lines.append(f"{e.name:24s}{e.value:14.6g}{ci:>26s}  {e.unit:10s}{status}")
    d = result.drive
    r_total = d.motor_resistance + d.bridge_resistance
    lines += ["",
              f"fit: {int(result.used.sum())} samples from t = {result.t[result.fit_start]:.2f} s,"
              f" RMS residual {result.rms_v * 1e3:.3f} mV = {result.rms_m * 1e6:.1f} um, fit "
              f"{result.fit_percent:.2f} %, {result.nfev} simulations, {result.wall_s:.1f} s"
              + ("" if result.converged else " (NOT CONVERGED)"),
              f"leg side: X = {d.force_constant:.4g} N/A, m_r = {d.reflected_inertia:.4g} kg, "
              f"F_c = {d.coulomb_leg:.4g} N, c = {d.viscous_leg:.4g} N s/m, time constant "
              f"m_r R / X^2 = {1e3 * d.reflected_inertia * r_total / d.force_constant ** 2:.3g} ms,"
              f" no-load speed {1e3 * drv.no_load_speed(d):.3g} mm/s"]
    lines += ["notes:"] + [f"  - {n}" for n in result.notes]
    return "\n".join(lines)
