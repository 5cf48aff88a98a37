"""Metrics, the time-series file and the plots of a simulation run.

``timeseries.csv`` (read back by :func:`read_timeseries`, and by the C
runtime's replay tool): one provenance comment line (``# stewart-codegen
provenance: key=value ...``: project version, parameter hash, mode, seed,
noise scale, controller and its settings; ``faults=`` the fault specs joined by
``;`` and ``plant_params_sha256=`` when the run had faults or a plant of other
parameters), one header row, then one row per
sample k with the columns, all written with ``%.17g`` (lossless for doubles):

    t, xi_0..xi_11 (true state), xi_hat_0..xi_hat_11 (estimate),
    y_0..y_11 (measurement), q_des_0..q_des_5, qd_des_0..qd_des_5,
    qdd_des_0..qdd_des_5 (reference), F_0..F_5 (the leg forces the controller
    commanded, N: a ``force-loss`` fault changes what the plant got, not these)
    and, for a run on P16 legs (``actuators=p16`` in the provenance line),
    duty_0..duty_5 (the duties the controller commanded, in [-1, 1])

State order: xi = (x, y, z, phi, theta, psi, their time derivatives); y =
(six leg lengths, phi, theta, psi, body rates omega_p). SI units.
"""
from __future__ import annotations

import math
from pathlib import Path

import numpy as np

#: the paper's convergence bounds (sec. 5.1) for e_t and e_l
R_T = 0.02
R_L = 0.01
STATE_NAMES = ("x", "y", "z", "phi", "theta", "psi",
               "xd", "yd", "zd", "phid", "thetad", "psid")

COLUMNS = (["t"] + [f"xi_{i}" for i in range(12)] + [f"xi_hat_{i}" for i in range(12)]
           + [f"y_{i}" for i in range(12)] + [f"q_des_{i}" for i in range(6)]
           + [f"qd_des_{i}" for i in range(6)] + [f"qdd_des_{i}" for i in range(6)]
           + [f"F_{i}" for i in range(6)])
#: the columns of a run on driven (P16) legs: the duties after the forces
DRIVEN_COLUMNS = COLUMNS + [f"duty_{i}" for i in range(6)]


PROVENANCE_PREFIX = "# stewart-codegen provenance:"


def provenance(result, params) -> dict:
    """What a run was made with: enough to refuse replaying it against other
    parameters or another controller configuration (values without spaces)."""
    from modelgen import __version__

    opt = result.options
    feedforward = (not opt.paper) if opt.feedforward is None else opt.feedforward
    noise_scale = opt.effective_noise_scale
    return {"version": __version__, "params_sha256": params.sha256,
            "mode": "paper" if opt.paper else "default", "seed": opt.seed,
            "noise_scale": float(noise_scale), "controller": opt.controller,
            "fl_at_true_state": int(opt.fl_at_true_state), "feedforward": int(feedforward),
            "velocity_reference": opt.velocity_reference,
            "use_ekf": int(opt.use_ekf), "saturate": int(opt.saturate),
            **_drive_provenance(opt), **_fault_provenance(result, params)}


def _drive_provenance(opt) -> dict:
    """The actuator issue's keys, only for a run on driven legs."""
    if getattr(opt, "actuators", "ideal") == "ideal":
        return {}
    return {"actuators": opt.actuators, "drive": opt.drive}


def longest_run(mask: np.ndarray) -> int:
    """The longest run of consecutive True samples in any column of mask (N, m)."""
    best = 0
    for col in np.atleast_2d(mask.T):
        run = 0
        for v in col:
            run = run + 1 if v else 0
            best = max(best, run)
    return best


def _fault_provenance(result, params) -> dict:
    """Issue 9's provenance keys, only when they say something: the fault specs
    (``;``-joined, no spaces) and the hash of a plant of other parameters."""
    out = {}
    if getattr(result, "faults", ()):
        out["faults"] = ";".join(result.faults)
    plant_sha = getattr(result, "plant_params_sha256", "")
    if plant_sha and plant_sha != params.sha256:
        out["plant_params_sha256"] = plant_sha
    return out


def format_provenance(prov: dict) -> str:
    return PROVENANCE_PREFIX + "".join(f" {k}={v}" for k, v in prov.items())


def parse_provenance(line: str) -> dict | None:
    """The key=value pairs of a provenance line (strings), None if it is not one."""
    if not line.startswith(PROVENANCE_PREFIX):
        return None
    return dict(tok.split("=", 1) for tok in line[len(PROVENANCE_PREFIX):].split() if "=" in tok)


def errors(result) -> tuple[np.ndarray, np.ndarray]:
    """Per-sample tracking error e_t = |xi - xi_des| and estimation error
    e_l = |xi_hat - xi| (plain 2-norms over all 12 states, as the paper)."""
    xi_des = np.hstack([result.q_des, result.qd_des])
    return (np.linalg.norm(result.xi - xi_des, axis=1),
            np.linalg.norm(result.xi_hat - result.xi, axis=1))


def condition_counts(conditions) -> dict:
    """Per status code, the samples in which that condition happened (bit
    ``1 << code`` of the (N,) conditions), whether or not it was the sample's
    most severe; {} without conditions."""
    if conditions is None:
        return {}
    c = np.asarray(conditions, dtype=np.uint64)
    counts = {code: int(np.count_nonzero((c >> np.uint64(code)) & np.uint64(1)))
              for code in range(1, 32)}
    return {str(code): n for code, n in counts.items() if n}


def metrics(result, params) -> dict:
    """The run's figures; keys are stable (docs/guides/simulation.md)."""
    dt = params.sample_time
    e_t, e_l = errors(result)
    xi_des = np.hstack([result.q_des, result.qd_des])
    track = result.xi - xi_des
    est = result.xi_hat - result.xi
    last = max(1, int(round(1.0 / dt)))
    absF = np.abs(result.F)
    k_peak = np.unravel_index(np.argmax(absF), absF.shape)
    at_limit = (result.F <= params.min_force + 1e-12) | (result.F >= params.max_force - 1e-12)
    duration = float(result.t[-1] - result.t[0])
    prov = provenance(result, params)
    m = {
        "version": prov["version"],
        "params_sha256": prov["params_sha256"],
        "scenario": result.reference.name,
        "plant": result.plant,
        "plant_params_sha256": getattr(result, "plant_params_sha256", "") or None,
        "faults": list(getattr(result, "faults", ())),
        "status_counts": ({str(int(c)): int(n) for c, n in
                           zip(*np.unique(result.status, return_counts=True))}
                          if result.status is not None else {}),
        "condition_counts": condition_counts(getattr(result, "conditions", None)),
        "mode": "paper" if result.options.paper else "default",
        "seed": result.options.seed,
        "backend": result.backend,
        "controller": result.options.controller,
        "ekf_tuning": result.tuning,
        "feedforward": bool((not result.options.paper) if result.options.feedforward is None
                            else result.options.feedforward),
        "fl_at_true_state": result.options.fl_at_true_state,
        "sensor_noise": result.options.effective_noise_scale > 0,
        # the simulated sensor sigma are sensor_std times noise_scale
        "noise_scale": result.options.effective_noise_scale,
        "velocity_reference": result.options.velocity_reference,
        "sensor_std": {"leg_length_m": params.leg_length_std,
                       "euler_angle_rad": params.euler_angle_std,
                       "body_rate_rad_s": params.body_rate_std},
        "sample_time": dt,
        "duration_s": duration,
        "n_samples": int(result.t.size),
        "e_t_final": float(e_t[-1]),
        "e_t_rms": float(np.sqrt(np.mean(e_t ** 2))),
        "e_t_last1s_rms": float(np.sqrt(np.mean(e_t[-last:] ** 2))),
        "e_l_final": float(e_l[-1]),
        "e_l_rms": float(np.sqrt(np.mean(e_l ** 2))),
        "e_l_last1s_rms": float(np.sqrt(np.mean(e_l[-last:] ** 2))),
        "tracking_rms": {n: float(v) for n, v in zip(STATE_NAMES, np.sqrt(np.mean(track ** 2, 0)))},
        "estimation_rms": {n: float(v) for n, v in zip(STATE_NAMES, np.sqrt(np.mean(est ** 2, 0)))},
        "peak_force": float(absF[k_peak]),
        "peak_force_leg": int(k_peak[1]) + 1,
        "peak_force_t": float(result.t[k_peak[0]]),
        "saturated_time_s": float(np.count_nonzero(at_limit.any(axis=1)) * dt),
        "r_t": R_T,
        "r_l": R_L,
        "time_outside_r_t_s": float(np.count_nonzero(e_t > R_T) * dt),
        "time_outside_r_l_s": float(np.count_nonzero(e_l > R_L) * dt),
        "actuators": getattr(result.options, "actuators", "ideal"),
        "drive": (result.options.drive if getattr(result.options, "actuators", "ideal") != "ideal"
                  else None),
        **duty_metrics(result, dt),
        "fk_init_iterations": result.fk_iterations,
        "sim_wall_s": result.sim_wall_s,
        # each of the N samples advances the plant by dt
        "realtime_factor": (result.t.size * dt / result.sim_wall_s if result.sim_wall_s > 0
                            else math.inf),
    }
    return m


def duty_metrics(result, dt: float) -> dict:
    """A run's duties (``result.duty`` (N, 6), sampled every ``dt`` s): the peak
    |duty| (``peak_duty``), the time any leg's duty is at +-1
    (``duty_saturated_s``) and the longest such stretch of one leg
    (``duty_saturated_longest_s``), s; each None with ideal legs."""
    duty = getattr(result, "duty", None)
    if duty is None:
        return {"peak_duty": None, "duty_saturated_s": None, "duty_saturated_longest_s": None}
    sat = np.abs(duty) >= 1.0 - 1e-12
    return {"peak_duty": float(np.abs(duty).max()),
            "duty_saturated_s": float(np.count_nonzero(sat.any(axis=1)) * dt),
            "duty_saturated_longest_s": float(longest_run(sat) * dt)}


#: printed under the metrics table of ``sim``: what the figures are
LEGEND = ("e_t = |xi - xi_des|, e_l = |xi_hat - xi|: 2-norms over all 12 states, mixed units "
          "(m, rad, m/s, rad/s); r_t, r_l: the paper's bounds",
          "per-axis rows: RMS over the run of each state's error, in its own unit "
          "(x y z m, phi theta psi rad, xd yd zd m/s, phid thetad psid rad/s)")


def _noise_line(m: dict) -> str:
    """The simulated sensor noise: the scale and the resulting sigma."""
    scale = m.get("noise_scale", 1.0 if m["sensor_noise"] else 0.0)
    if scale == 0:
        return "sensor noise: none (noise scale 0)"
    std = m["sensor_std"]
    return (f"sensor noise: {scale:g} x nominal = legs {scale * std['leg_length_m'] * 1e3:.3g} mm, "
            f"Euler angles {scale * math.degrees(std['euler_angle_rad']):.3g} deg, "
            f"body rates {scale * std['body_rate_rad_s']:.3g} rad/s")


def _fault_lines(m: dict) -> list[str]:
    """The faults and a mismatched plant, when the run had them."""
    lines = [f"fault: {spec}" for spec in m.get("faults", [])]
    sha = m.get("plant_params_sha256")
    if sha and sha != m["params_sha256"]:
        lines.append(f"plant: {m['plant']}, not the controller's model")
    return lines


def format_metrics(m: dict) -> str:
    """The metrics as an aligned text table."""
    velocity = m.get("velocity_reference", "paper")
    lines = [f"scenario {m['scenario']} ({m['duration_s']:g} s, {m['n_samples']} samples), "
             f"mode {m['mode']}, seed {m['seed']}, EKF tuning {m['ekf_tuning']}, "
             f"feed-forward {'on' if m['feedforward'] else 'off'}"
             + (", FL at the TRUE state (idealization)" if m["fl_at_true_state"] else ""),
             _noise_line(m),
             *_fault_lines(m),
             *([("conditions (samples): " + ", ".join(
                 f"{code} in {n}" for code, n in m["condition_counts"].items()))]
               if m.get("condition_counts") else []),
             "velocity reference: " + ("the scenario's qd_des" if velocity == "paper" else
                                       "zero (qd_des = 0 in the law and in e_t)"),
             "",
             f"{'':24s}{'final':>12s}{'RMS':>12s}{'last 1 s RMS':>14s}",
             f"{'tracking  e_t':24s}{m['e_t_final']:12.5f}{m['e_t_rms']:12.5f}{m['e_t_last1s_rms']:14.5f}"
             f"   (r_t = {m['r_t']}, outside for {m['time_outside_r_t_s']:.2f} s)",
             f"{'estimation e_l':24s}{m['e_l_final']:12.5f}{m['e_l_rms']:12.5f}{m['e_l_last1s_rms']:14.5f}"
             f"   (r_l = {m['r_l']}, outside for {m['time_outside_r_l_s']:.2f} s)",
             "",
             f"{'per-axis RMS':14s}" + "".join(f"{n:>9s}" for n in STATE_NAMES),
             f"{'  tracking':14s}" + "".join(f"{m['tracking_rms'][n]:9.2e}" for n in STATE_NAMES),
             f"{'  estimation':14s}" + "".join(f"{m['estimation_rms'][n]:9.2e}" for n in STATE_NAMES),
             *LEGEND,
             "",
             f"peak leg force {m['peak_force']:.3f} N (leg {m['peak_force_leg']} at t = "
             f"{m['peak_force_t']:.2f} s), at a force limit for {m['saturated_time_s']:.2f} s",
             *([f"P16 legs ({m['drive']} drive stage): peak |duty| {m['peak_duty']:.3f}, "
                f"a duty at +-1 for {m['duty_saturated_s']:.2f} s (longest on one leg "
                f"{m['duty_saturated_longest_s']:.2f} s)"] if m.get("peak_duty") is not None
               else []),
             f"loop: {m['sim_wall_s']:.3f} s wall ({m['backend']}), "
             f"{m['realtime_factor']:.0f}x real time"
             + (f"; plant {m['plant']}" if m.get("plant", "generated model") != "generated model"
                else "")]
    return "\n".join(lines)


def write_timeseries(result, path: str | Path, params) -> Path:
    """Write ``timeseries.csv`` (format in the module docstring) atomically."""
    path = Path(path)
    blocks = [result.t[:, None], result.xi, result.xi_hat, result.y, result.q_des,
              result.qd_des, result.qdd_des, result.F]
    duty = getattr(result, "duty", None)
    if duty is not None:
        blocks.append(duty)
    data = np.hstack(blocks)
    header = (format_provenance(provenance(result, params)) + "\n"
              + ",".join(COLUMNS if duty is None else DRIVEN_COLUMNS))
    tmp = path.with_name(f".{path.name}.tmp")
    np.savetxt(tmp, data, fmt="%.17g", delimiter=",", header=header, comments="")
    tmp.replace(path)
    return path


def read_timeseries(path: str | Path) -> dict[str, np.ndarray]:
    """Read ``timeseries.csv`` back: arrays ``t`` (N,), ``xi``, ``xi_hat``, ``y``
    (N, 12), ``q_des``, ``qd_des``, ``qdd_des``, ``F`` (N, 6), ``duty`` (N, 6) for a
    run on P16 legs (else None), and ``provenance`` (dict of strings, None for a
    file without the provenance line).

    Raises ValueError naming the problem for a file that is not a time series."""
    path = Path(path)
    if path.is_dir():
        raise ValueError(f"{path}: is a folder, not a timeseries.csv")
    try:
        with path.open(encoding="utf-8") as fh:
            first = fh.readline().strip()
            prov = parse_provenance(first)
            header = (fh.readline().strip() if prov is not None else first).split(",")
    except UnicodeDecodeError:
        raise ValueError(f"{path}: not a text file") from None
    if header not in (COLUMNS, DRIVEN_COLUMNS):
        raise ValueError(f"{path.name}: header is not the time-series format "
                         f"(expected {len(COLUMNS)} columns t, xi_0, ..., F_5, or "
                         f"{len(DRIVEN_COLUMNS)} with duty_0, ..., duty_5)")
    columns = header
    skip = 2 if prov is not None else 1
    try:
        data = np.loadtxt(path, delimiter=",", skiprows=skip, ndmin=2)
    except ValueError as exc:
        raise ValueError(f"{path.name}: not a numeric time series ({exc})") from None
    if data.shape[1] != len(columns) or data.shape[0] == 0:
        raise ValueError(f"{path.name}: expected rows of {len(columns)} numbers")
    cols = {name: i for i, name in enumerate(columns)}

    def block(prefix, n):
        return data[:, cols[f"{prefix}_0"]:cols[f"{prefix}_0"] + n]
    return {"t": data[:, 0], "xi": block("xi", 12), "xi_hat": block("xi_hat", 12),
            "y": block("y", 12), "q_des": block("q_des", 6), "qd_des": block("qd_des", 6),
            "qdd_des": block("qdd_des", 6), "F": block("F", 6),
            "duty": block("duty", 6) if "duty_0" in cols else None, "provenance": prov}


#: legend beside its panel, outside the data area (the layout makes room)
LEGEND_OUTSIDE = dict(loc="upper left", bbox_to_anchor=(1.01, 1.0), borderaxespad=0.0,
                      fontsize=7, frameon=False)


def _plot_state_panel(ax, t, true, est, des):
    """One coordinate: the estimate thin below, the truth thick and partly
    transparent above it (both stay visible where they coincide), the
    reference dashed on top. Arrays (N,), SI units."""
    ax.plot(t, est, color="tab:blue", lw=0.7, alpha=0.9, zorder=2, label="estimate (EKF)")
    ax.plot(t, true, color="tab:green", lw=2.6, alpha=0.55, zorder=3, label="true")
    ax.plot(t, des, "--", color="black", lw=0.9, zorder=4, label="desired")
    ax.legend(**LEGEND_OUTSIDE)
    ax.grid(True, alpha=0.3)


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

    labels_q = [("x", "m"), ("y", "m"), ("z", "m"), ("φ (roll)", "rad"), ("θ (pitch)", "rad"),
                ("ψ (yaw)", "rad")]
    for kind, offset, des, suffix in (("positions", 0, result.q_des, ""),
                                      ("velocities", 6, result.qd_des, "/s")):
        fig, axes = plt.subplots(3, 2, figsize=(13, 8), sharex=True, layout="constrained")
        for i, ax in enumerate(axes.T.ravel()):
            name, unit = labels_q[i]
            _plot_state_panel(ax, t, result.xi[:, offset + i], result.xi_hat[:, offset + i],
                              des[:, i])
            ax.set_ylabel(f"{'d' + name.split()[0] + '/dt' if offset else name} [{unit}{suffix}]")
        for ax in axes[-1]:
            ax.set_xlabel("time [s]")
        fig.suptitle(f"{kind.capitalize()}: {title}")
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
