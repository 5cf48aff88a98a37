"""``runtime_py animate LOG.csv``: any ``timeseries.csv`` (simulation, SIL or
board log) as an animation of the platform in 3D, with the pose error and the
leg forces (or duties) beside it.

The geometry is the parameter file's: base joints b_i, platform joints p_i in
the platform frame, and the platform's joints in the world at pose q =
(x, y, z, phi, theta, psi): (x, y, z) + R(phi, theta, psi) p_i with the ZYX
rotation of the model (``modelgen.params.rotation_matrix_np``), the same
kinematics as the generated ``leg_lengths``. Drawn per frame: the base, the
six legs from b_i to the platform's joints, coloured by the commanded force
(or duty, on P16 legs), the platform at the true pose (a simulation or SIL
log; on the board the truth is ``nan`` and the estimate is drawn), the
estimate as a thin outline, and the desired pose as a grey ghost.

GIF through matplotlib's PillowWriter; MP4 (``--out X.mp4``) only where
ffmpeg is installed.
"""
from __future__ import annotations

import shutil
from pathlib import Path

import numpy as np

from modelgen.params import Params, rotation_matrix_np
from runtime_py.report.timeseries import read_timeseries


def platform_points(params: Params, q: np.ndarray) -> np.ndarray:
    """(6, 3) the platform joints in the world frame at pose q (6,)."""
    q = np.asarray(q, dtype=float)
    return q[:3] + params.platform_joints @ rotation_matrix_np(q[3:]).T


def pose_for_drawing(log: dict) -> tuple[np.ndarray, str]:
    """(N, 6) the pose drawn solid and its name: the true pose where the log has
    it (simulation, SIL), else the estimate (a board log: ``xi`` is nan)."""
    q_true = log["xi"][:, :6]
    if np.all(np.isfinite(q_true)):
        return q_true, "true"
    return log["xi_hat"][:, :6], "estimate"


def pose_error(log: dict) -> tuple[np.ndarray, np.ndarray]:
    """(N, 3) position error (mm) and (N, 3) angle error (deg) of the drawn pose
    against the desired one."""
    q, _ = pose_for_drawing(log)
    e = q - log["q_des"]
    return e[:, :3] * 1e3, np.degrees(e[:, 3:])


def _loop(points: np.ndarray) -> np.ndarray:
    return np.vstack([points, points[:1]])


def _hexagon_order(points: np.ndarray) -> np.ndarray:
    """The joints sorted by their angle about the centre (a non-crossing outline)."""
    c = points[:, :2] - points[:, :2].mean(axis=0)
    return points[np.argsort(np.arctan2(c[:, 1], c[:, 0]))]


def _leg_colours(log: dict):
    """(values (N, 6), label, norm, cmap): what colours the legs, the duties
    over their full signed range or the forces over the log's own range."""
    import matplotlib
    from matplotlib import colors

    duty = log["duty"]
    if duty is not None:      # duties: the full range, signed
        return duty, "duty", colors.Normalize(-1.0, 1.0), matplotlib.colormaps["coolwarm"]
    values = log["F"]         # forces: the log's own range (the limits dwarf them)
    lo, hi = np.percentile(values, [1, 99])
    norm = colors.Normalize(float(lo), float(max(hi, lo + 1e-6)))
    return values, "F [N]", norm, matplotlib.colormaps["plasma"]


def _platform_axes(fig, gs, params: Params, q_des: np.ndarray, drawn: str, norm, cmap,
                   label: str) -> dict:
    """The 3D view: the base, and the lines the frames move (``plat``, ``est``,
    ``ghost``, ``legs``, ``title``)."""
    from matplotlib import cm

    ax3 = fig.add_subplot(gs[:, 0], projection="3d")
    base = _hexagon_order(params.base_joints)
    ax3.plot(*_loop(base).T, color="black", lw=2.0)
    ax3.plot_trisurf(base[:, 0], base[:, 1], base[:, 2], color="0.8", alpha=0.4)
    reach = float(np.max(np.abs(params.base_joints[:, :2]))) * 1.15
    ax3.set_xlim(-reach, reach)
    ax3.set_ylim(-reach, reach)
    zmax = float(np.nanmax(q_des[:, 2])) + float(np.max(np.abs(params.platform_joints))) * 0.6
    ax3.set_zlim(0, max(zmax, 1e-3))
    ax3.set_box_aspect((1, 1, max(zmax, 1e-3) / (2 * reach)))
    ax3.set_xlabel("x [m]", fontsize=7)
    ax3.set_ylabel("y [m]", fontsize=7)
    ax3.set_zlabel("z [m]", fontsize=7)
    ax3.tick_params(labelsize=6)
    ghost, = ax3.plot([], [], [], color="0.5", lw=1.2, ls="--", label="desired")
    plat, = ax3.plot([], [], [], color="tab:green", lw=2.5, label=drawn)
    est, = ax3.plot([], [], [], color="tab:blue", lw=0.8,
                    label="estimate" if drawn == "true" else "_")
    legs = [ax3.plot([], [], [], lw=3.0)[0] for _ in range(6)]
    ax3.legend(loc="upper left", fontsize=7, frameon=False)
    fig.colorbar(cm.ScalarMappable(norm=norm, cmap=cmap), ax=ax3, shrink=0.5, pad=0.08,
                 label=f"leg {label}")
    title = ax3.set_title("", fontsize=9)
    return {"plat": plat, "est": est, "ghost": ghost, "legs": legs, "title": title}


def _time_axes(fig, gs, t: np.ndarray, dt: float, e_pos, e_ang, values, label: str,
               drawn: str) -> list:
    """The three panels over time (position and attitude errors, the legs'
    values) and their cursors (the frames move them)."""
    axp, axa, axf = (fig.add_subplot(gs[i, 1]) for i in range(3))
    for ax, series, names, unit in ((axp, e_pos, "xyz", "mm"), (axa, e_ang, "φθψ", "deg")):
        for i in range(3):
            ax.plot(t, series[:, i], lw=0.9, label=names[i])
        ax.set_ylabel(f"{drawn} − desired\n[{unit}]", fontsize=7)
        ax.legend(loc="upper right", fontsize=6, ncol=3, frameon=False)
    for i in range(6):
        axf.plot(t, values[:, i], lw=0.8, label=f"{i + 1}")
    axf.set_ylabel(f"leg {label}", fontsize=7)
    axf.set_xlabel("time [s]", fontsize=7)
    axf.legend(loc="upper right", fontsize=6, ncol=6, frameon=False)
    cursors = []
    for ax in (axp, axa, axf):
        ax.grid(True, alpha=0.3)
        ax.tick_params(labelsize=6)
        ax.set_xlim(t[0], t[-1] if t[-1] > t[0] else t[0] + dt)
        cursors.append(ax.axvline(t[0], color="black", lw=0.8))
    return cursors


def animate(log_path: str | Path, out: str | Path, params: Params, fps: int = 20,
            stride: int | None = None, dpi: int = 72) -> tuple[Path, int]:
    """Write the animation of ``log_path`` to ``out`` (GIF, or MP4 with ffmpeg);
    return (path, number of frames). ``stride``: samples per frame (default:
    real time at ``fps``)."""
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    from matplotlib import animation


    out = Path(out)
    suffix = out.suffix.lower()
    if suffix not in (".gif", ".mp4"):
        raise ValueError(f"{out.name}: the animation is a .gif or an .mp4")
    if suffix == ".mp4" and shutil.which("ffmpeg") is None:
        raise ValueError("MP4 needs ffmpeg, which is not installed: write a .gif")
    log = read_timeseries(log_path)
    t = log["t"]
    dt = float(t[1] - t[0]) if t.size > 1 else params.sample_time
    if stride is None:
        stride = max(1, int(round(1.0 / (fps * dt))))
    frames = np.arange(0, t.size, stride)
    q_draw, drawn = pose_for_drawing(log)
    q_hat, q_des = log["xi_hat"][:, :6], log["q_des"]
    values, label, norm, cmap = _leg_colours(log)
    e_pos, e_ang = pose_error(log)

    fig = plt.figure(figsize=(10, 5), layout="constrained")
    gs = fig.add_gridspec(3, 2, width_ratios=(1.15, 1))
    art = _platform_axes(fig, gs, params, q_des, drawn, norm, cmap, label)
    cursors = _time_axes(fig, gs, t, dt, e_pos, e_ang, values, label, drawn)
    plat, est, ghost, legs, title = (art[k] for k in ("plat", "est", "ghost", "legs", "title"))
    order_p = np.argsort(np.arctan2(params.platform_joints[:, 1], params.platform_joints[:, 0]))

    def outline(q):
        return _loop(platform_points(params, q)[order_p]).T

    def draw(k):
        for line, q in ((plat, q_draw[k]), (est, q_hat[k]), (ghost, q_des[k])):
            x, y, z = outline(q)
            line.set_data_3d(x, y, z)
        top = platform_points(params, q_draw[k])
        for i, line in enumerate(legs):
            seg = np.vstack([params.base_joints[i], top[i]]).T
            line.set_data_3d(seg[0], seg[1], seg[2])
            line.set_color(cmap(norm(values[k, i])))
        for c in cursors:
            c.set_xdata([t[k], t[k]])
        title.set_text(f"t = {t[k]:6.2f} s   |e_pos| = {np.linalg.norm(e_pos[k]):.1f} mm")
        return [plat, est, ghost, *legs, *cursors, title]

    anim = animation.FuncAnimation(fig, draw, frames=frames, blit=False)
    writer = (animation.PillowWriter(fps=fps) if suffix == ".gif"
              else animation.FFMpegWriter(fps=fps))
    out.parent.mkdir(parents=True, exist_ok=True)
    anim.save(out, writer=writer, dpi=dpi)
    plt.close(fig)
    return out, int(frames.size)
