"""The metrics of a simulation run (:func:`metrics`: the tracking and estimation
errors against the paper's bounds, forces, duties, statuses) and their table
(:func:`format_metrics`)."""
from __future__ import annotations

import math

import numpy as np

from runtime_py.report.timeseries import STATE_NAMES, provenance


#: the paper's convergence bounds (sec. 5.1) for e_t and e_l
R_T = 0.02
R_L = 0.01


def longest_run(mask: np.ndarray) -> int:
    """The longest run of consecutive True samples in any column of mask (N, m)."""
    best = 0
    for col in np.atleast_2d(mask.T):
        run = 0
        for v in col:
            run = run + 1 if v else 0
            best = max(best, run)
    return best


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
