"""The margins' tables (text, Markdown), the loop along a scenario, and the figures.

Frozen poses along a scenario: the loop is linearized at the scenario's start
pose (``reference.xi0``) and at its reference pose every ``every_s`` seconds,
each at zero velocity with its own steady-state EKF gain. It is a quasi-static
view of a time-varying loop (the platform moves between them): the figure to
read is the worst over the poses.
"""
from __future__ import annotations

import math
from pathlib import Path

import numpy as np

from runtime_py.studies.margins import AXES, Margins, linearize_loop, margins, axis_loop_response


def along_scenario(params, compiled, reference, every_s: float = 2.0, paper: bool = False,
                   K=None) -> list[tuple[str, np.ndarray, Margins]]:
    """(label, pose (6,), margins) at the start pose and every ``every_s`` s of
    the reference."""
    poses = [("start", np.asarray(reference.xi0[:6], float))]
    step = max(1, int(round(every_s / params.sample_time)))
    for k in range(0, reference.t.size, step):
        poses.append((f"t = {reference.t[k]:g} s", np.asarray(reference.q_des[k], float)))
    return [(label, pose, margins(linearize_loop(params, compiled, paper, pose=pose, K=K)))
            for label, pose in poses]


def worst(points) -> tuple[str, np.ndarray, Margins]:
    """The point of the smallest uniform delay margin."""
    return min(points, key=lambda p: p[2].uniform_delay_s)


def _db(gm: float) -> str:
    return "inf" if not math.isfinite(gm) else f"{20 * math.log10(gm):+.1f} dB"


def _ms(s: float) -> str:
    return "inf" if not math.isfinite(s) else f"{1e3 * s:.1f}"


def text_table(m: Margins, title: str) -> list[str]:
    """The axes' margins and the loop's figures as fixed-width lines."""
    lines = [title,
             f"  {'axis':6s} {'gain margin':>18s} {'phase margin':>13s} {'crossover':>10s} "
             f"{'delay margin':>13s} {'peak |S|':>9s}",
             f"  {'':6s} {'':>18s} {'deg':>13s} {'rad/s':>10s} {'ms':>13s} {'':>9s}"]
    for name in AXES:
        a = m.axes[name]
        gm = f"{a['gain_margin']:.3g} ({_db(a['gain_margin'])})"
        lines.append(f"  {name:6s} {gm:>18s} {a['phase_margin_deg']:13.1f} "
                     f"{a['gain_crossover']:10.3f} {_ms(a['delay_margin_s']):>13s} "
                     f"{a['sensitivity_peak']:9.2f}")
    lines += [f"  worst axis: {m.worst_axis} (delay margin "
              f"{_ms(m.axes[m.worst_axis]['delay_margin_s'])} ms)",
              f"  the same delay on all six forces: delay margin {_ms(m.uniform_delay_s)} ms "
              f"(crossover {m.uniform_crossover:.3f} rad/s)",
              f"  peaks over frequency: sensitivity |S| {m.sensitivity_peak:.2f}, complementary "
              f"|T| {m.complementary_peak:.2f} (largest singular values)",
              f"  closed loop: largest |pole| {m.poles_radius:.6f} "
              f"({'UNSTABLE: the margins of an unstable loop are not margins' if m.poles_radius >= 1 else 'stable'})"]
    return lines


def markdown_table(m: Margins) -> list[str]:
    """The axes' margins as a Markdown table, then the loop's figures."""
    lines = ["| axis | gain margin | phase margin (deg) | crossover (rad/s) | delay margin (ms) "
             "| peak \\|S\\| |", "|---|---|---|---|---|---|"]
    for name in AXES:
        a = m.axes[name]
        lines.append(f"| {name} | {a['gain_margin']:.3g} ({_db(a['gain_margin'])}) | "
                     f"{a['phase_margin_deg']:.1f} | {a['gain_crossover']:.3f} | "
                     f"{_ms(a['delay_margin_s'])} | {a['sensitivity_peak']:.2f} |")
    lines += ["", f"All six forces late by the same delay: delay margin "
              f"{_ms(m.uniform_delay_s)} ms. Peaks: |S| {m.sensitivity_peak:.2f}, "
              f"|T| {m.complementary_peak:.2f}. Closed loop: largest |pole| "
              f"{m.poles_radius:.6f}."]
    return lines


def write_plots(out: Path, loop, m: Margins) -> list[Path]:
    """bode.png (each axis's L_i), nyquist.png (the worst axis's), step.png (the
    linear closed loop's step response per axis, 1 cm or 0.01 rad): their paths."""
    import control
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    out.mkdir(parents=True, exist_ok=True)
    w = m.omega
    responses = {name: axis_loop_response(m.m, i) for i, name in enumerate(AXES)}
    fig, (ax_mag, ax_ph) = plt.subplots(2, 1, sharex=True, figsize=(8, 6))
    for name, li in responses.items():
        ax_mag.semilogx(w, 20 * np.log10(np.abs(li)), label=name)
        ax_ph.semilogx(w, np.degrees(np.unwrap(np.angle(li))), label=name)
    ax_mag.axhline(0, color="k", lw=0.5)
    ax_mag.set_ylabel("|L_i| (dB)")
    ax_ph.set_ylabel("phase of L_i (deg)")
    ax_ph.set_xlabel("frequency (rad/s)")
    ax_mag.legend(ncol=6, fontsize="small")
    ax_mag.set_title("each axis broken at the law's input, the others closed")
    paths = [out / "bode.png", out / "nyquist.png", out / "step.png"]
    fig.savefig(paths[0], dpi=110)
    plt.close(fig)
    fig, ax = plt.subplots(figsize=(6, 6))
    li = responses[m.worst_axis]
    ax.plot(li.real, li.imag, label=f"{m.worst_axis}, omega > 0")
    ax.plot(li.real, -li.imag, "--", label="omega < 0")
    ax.plot([-1], [0], "r+", ms=12)
    ax.set_xlim(-3, 1)
    ax.set_ylim(-2, 2)
    ax.set_xlabel("Re L")
    ax.set_ylabel("Im L")
    ax.set_title(f"Nyquist, worst axis ({m.worst_axis})")
    ax.legend()
    fig.savefig(paths[1], dpi=110)
    plt.close(fig)
    resp = control.step_response(loop.reference_loop(), T=np.arange(0, 4.0, loop.dt))
    fig, ax = plt.subplots(figsize=(8, 4))
    for i, name in enumerate(AXES):
        ax.plot(resp.time, resp.outputs[i, i], label=name)
    ax.set_xlabel("time (s)")
    ax.set_ylabel("axis / its reference step")
    ax.set_title("linear closed loop: a unit step of each axis's reference")
    ax.legend(ncol=6, fontsize="small")
    fig.savefig(paths[2], dpi=110)
    plt.close(fig)
    return paths
