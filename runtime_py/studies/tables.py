"""The studies behind the robustness tables (docs/guides/faults.md, docs/results/): ``runtime_py study faults``
(each fault of a built-in list, one row each) and ``runtime_py study mismatch``
(plants generated from variants of the controller's parameters).

Every row is one closed-loop run with the same seed; "stable" means the run
completed without a leg leaving its limits (or the plant state turning
non-finite). e_t, e_l are the 2-norms of ``runtime_py.report.metrics.errors``.
"""
from __future__ import annotations

import dataclasses
import json
import math
import tempfile
import warnings
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from modelgen.params import load_params
from runtime_py.report.metrics import R_T, duty_metrics, errors
from runtime_py.sim.faults import schedule
from runtime_py.sim.loop import simulate
from runtime_py.sim.options import SimulationError
from runtime_py.sim.plants import mismatched_plant
from runtime_py.sim.scenarios import Reference

#: a reference jump (m or rad in one sample) beyond which e_t may leave r_t by design
JUMP = 5e-3

#: the study's faults: (spec, what it is); d={rest} lasts from t to the run's end
FAULTS = (
    ("imu-dropout,t=10,d=1", "IMU lost for 1 s"),
    ("imu-dropout,t=10,d=5", "IMU lost for 5 s"),
    ("imu-dropout,t=2,d={rest}", "IMU lost for good (the issue's d=60 does not fit after "
                              "t=10: from t=2 s to the end)"),
    ("gyro-dropout,t=10,d=1", "gyro lost for 1 s"),
    ("encoder-dropout,leg=2,t=10,d=1", "leg 2 encoder lost for 1 s"),
    ("encoder-spike,t=20,leg=3,value=0.05", "leg 3 reads 5 cm long for one sample"),
    ("encoder-stuck,t=30,d=0.5,leg=2", "leg 2 encoder frozen for 0.5 s"),
    ("imu-bias,t=12,d=0.03,channel=wx,value=30", "wx + 30 rad/s for 3 samples"),
    ("noise-scale,value=5", "all sensor noise x5"),
    ("force-loss,leg=4,value=0.5", "leg 4 delivers half its force, from the start"),
    ("force-loss,leg=4,value=0.5,t=5", "leg 4 delivers half its force, from 5 s on"),
    ("delay,value=1", "measurements one sample late"),
    ("set,channel=wx,value=35,t=10,d=0.03", "wx = 35 rad/s (in range) for 3 samples"),
    ("set,channel=wx,value=5,t=10,d=1", "wx stuck at 5 rad/s for 1 s"),
)


@dataclass
class Run:
    """One study run: the result (up to the stop if it stopped) and the stop message."""

    result: object
    stopped: str | None


def run(ref: Reference, params, backend, options, plant=None, faults=None) -> Run:
    """The closed loop, returning a :class:`Run` instead of raising on a stop."""
    try:
        return Run(simulate(ref, params, backend, options, plant=plant, faults=faults), None)
    except SimulationError as exc:
        return Run(exc.result, str(exc))


def truncate(ref: Reference, duration: float | None, dt: float) -> Reference:
    """The first ``duration`` s of ``ref`` (all of it for None). A duration
    longer than the reference is refused (ValueError): the run would end
    before it, and the user who asked for it would not know."""
    if duration is None:
        return ref
    if not duration > 0:
        raise ValueError(f"--duration must be > 0 s, not {duration:g}")
    length = (ref.t.size - 1) * dt
    if duration > length + 0.5 * dt:
        raise ValueError(f"--duration {duration:g} s is longer than the scenario "
                         f"{ref.name!r} ({length:g} s)")
    return ref.head(min(ref.t.size, int(round(duration / dt)) + 1))


def fit_spec(spec: str, duration: float) -> str:
    """``spec`` for a run of ``duration`` s: a start within the run's last 2 s
    (or after it) moved to its middle, so short runs have every row, and
    ``{rest}`` replaced by the time from the start to the run's end."""
    parts = spec.split(",")
    start = 0.0
    for i, p in enumerate(parts):
        if p.startswith("t="):
            start = float(p[2:])
            if start > duration - 2:
                start = duration / 2
                parts[i] = f"t={start:g}"
    return ",".join(parts).replace("{rest}", f"{duration - start:g}")


def reference_jumps(ref: Reference) -> np.ndarray:
    """Samples k at which q_des jumps (a step of the scenario)."""
    dq = np.abs(np.diff(ref.q_des, axis=0)).max(axis=1)
    return np.flatnonzero(dq > JUMP) + 1


def recovery(t: np.ndarray, e_t: np.ndarray, k_end: int, jumps: np.ndarray) -> str:
    """Time (s) after sample ``k_end`` (the fault's end) from which e_t stays
    below r_t up to the next reference jump (or the run's end), "never" if it
    does not get there, "-" if the fault lasts to the end."""
    if k_end >= t.size:
        return "-"
    later = jumps[jumps > k_end]
    k_stop = int(later[0]) if later.size else t.size
    above = np.flatnonzero(e_t[k_end:k_stop] >= R_T)
    if above.size == 0:
        return "0"
    k = k_end + int(above[-1]) + 1
    return "never" if k >= k_stop else f"{t[k] - t[k_end]:.2f}"


def stable_text(r: Run) -> str:
    """"yes", or "no (stops at T s)" for a run that stopped."""
    if r.stopped is None:
        return "yes"
    t = r.result.t[-1] if r.result is not None else 0.0
    return f"no (stops at {t:.2f} s)"


def status_counts_text(result) -> str:
    """"code:count ..." of the statuses of a run's samples."""
    codes, counts = np.unique(result.status, return_counts=True)
    return " ".join(f"{int(c)}:{int(n)}" for c, n in zip(codes, counts))


def fault_row(spec: str, r: Run, base_e_t: np.ndarray, n_samples: int, dt: float,
              jumps: np.ndarray) -> dict:
    """The figures of one fault run of ``n_samples`` samples (``base_e_t``: the
    fault-free e_t); peaks are taken from the fault's start on."""
    res = r.result
    row = {"fault": spec, "stable": stable_text(r)}
    if res is None:
        return row
    e_t, e_l = errors(res)
    k0, k1 = (0, n_samples) if spec == "none" else schedule([spec], n_samples, dt).windows[0]
    k0 = min(k0, res.t.size - 1)
    n = min(e_t.size, base_e_t.size)
    row.update({
        "peak_e_t": float(e_t[k0:].max()), "peak_de_t": float(np.abs(e_t[:n] - base_e_t[:n]).max()),
        "final_e_t": float(e_t[-1]), "peak_e_l": float(e_l[k0:].max()),
        "final_e_l": float(e_l[-1]),
        "recovery_s": recovery(res.t, e_t, k1, jumps) if r.stopped is None else "never",
        "status": status_counts_text(res)})
    return row


def study_faults(ref: Reference, params, backend, options) -> list[dict]:
    """One row per fault of FAULTS, after a fault-free row ("none")."""
    dt = params.sample_time
    duration = float(ref.t[-1] - ref.t[0])
    base = run(ref, params, backend, options)
    base_e_t = errors(base.result)[0]
    jumps = reference_jumps(ref)
    rows = [fault_row("none", base, base_e_t, ref.t.size, dt, jumps)]
    for template, _ in FAULTS:
        spec = fit_spec(template, duration)
        r = run(ref, params, backend, options, faults=schedule([spec], ref.t.size, dt))
        rows.append(fault_row(spec, r, base_e_t, ref.t.size, dt, jumps))
    return rows


# ---- model mismatch ------------------------------------------------------------

def dump_toml(doc: dict) -> str:
    """TOML text of a parameter document (top-level scalars, then tables of
    scalars, strings and nested lists of numbers): enough for ``Params.raw``."""
    def value(v):
        if isinstance(v, bool):
            return "true" if v else "false"
        if isinstance(v, (int, float)):
            return repr(v)
        if isinstance(v, str):
            return json.dumps(v)
        return "[" + ", ".join(value(x) for x in v) + "]"
    lines = [f"{k} = {value(v)}" for k, v in doc.items() if not isinstance(v, dict)]
    for name, table in doc.items():
        if isinstance(table, dict):
            lines += ["", f"[{name}]"] + [f"{k} = {value(v)}" for k, v in table.items()]
    return "\n".join(lines) + "\n"


def _scaled(doc, changes):
    """A deep copy of ``doc`` with (table, key, factor) applied."""
    out = json.loads(json.dumps(doc))
    for table, key, factor in changes:
        out[table][key] = out[table][key] * factor
    return out


def joint_errors(doc, params, size=0.002, seed=20260):
    """``doc`` with explicit joints: the ring's plus a fixed pseudo-random
    offset of ``size`` m in a random direction per joint."""
    rng = np.random.default_rng(seed)
    out = json.loads(json.dumps(doc))
    geo = {k: v for k, v in out["geometry"].items() if k in ("base_joints", "platform_joints")}
    for key, joints in (("base_joints", params.base_joints), ("platform_joints",
                                                             params.platform_joints)):
        d = rng.standard_normal((6, 3))
        d *= size / np.linalg.norm(d, axis=1, keepdims=True)
        geo[key] = (np.asarray(joints) + d).tolist()
    out["geometry"] = geo
    return out


def mismatch_variants(params) -> list[tuple[str, dict]]:
    """(label, parameter document) of each plant of the mismatch study. Leg
    masses scale with their transverse inertias (the same legs, heavier)."""
    doc = params.raw
    legs = ("bottom_mass", "top_mass", "bottom_inertia_transverse", "top_inertia_transverse")
    com = json.loads(json.dumps(doc))
    com["platform"]["com_offset"] = [0.01, 0.0, 0.0]
    return [("nominal (the controller's model)", doc),
            ("platform mass +1 % (for scale)", _scaled(doc, [("platform", "mass", 1.01)])),
            ("platform mass +50 %", _scaled(doc, [("platform", "mass", 1.5)])),
            ("platform mass -30 %", _scaled(doc, [("platform", "mass", 0.7)])),
            ("leg masses +30 %", _scaled(doc, [("legs", k, 1.3) for k in legs])),
            ("leg masses -30 %", _scaled(doc, [("legs", k, 0.7) for k in legs])),
            ("COM 1 cm off in x", com),
            ("joints 2 mm off", joint_errors(doc, params))]


def steady_sag(result, ref: Reference, window_s: float = 5.0) -> float:
    """Mean z error (m) over the last ``window_s`` of the run's last
    constant-z_des segment (the whole segment if shorter); nan if none."""
    n = result.t.size
    z_des = ref.q_des[:n, 2]
    change = np.flatnonzero(np.diff(z_des) != 0)
    k_start = int(change[-1]) + 1 if change.size else 0
    dt = result.t[1] - result.t[0] if n > 1 else 1.0
    k_start = max(k_start, n - int(round(window_s / dt)))
    return float(np.mean(result.xi[k_start:n, 2] - z_des[k_start:])) if k_start < n else math.nan


def mismatch_row(label: str, r: Run, ref: Reference) -> dict:
    row = {"plant": label, "stable": stable_text(r)}
    if r.result is None:
        return row
    e_t, e_l = errors(r.result)
    row.update({"final_e_t": float(e_t[-1]), "rms_e_t": float(np.sqrt(np.mean(e_t ** 2))),
                "final_e_l": float(e_l[-1]), "rms_e_l": float(np.sqrt(np.mean(e_l ** 2))),
                "sag_mm": 1e3 * steady_sag(r.result, ref) if r.stopped is None else math.nan})
    return row


def study_mismatch(ref: Reference, params, backend, options) -> list[dict]:
    """One row per plant of :func:`mismatch_variants`, each generated (once,
    cached by its hash) from a parameter file written to a temporary folder."""

    rows = []
    with tempfile.TemporaryDirectory(prefix="stewart-mismatch-") as tmp:
        for i, (label, doc) in enumerate(mismatch_variants(params)):
            plant = None
            if i > 0:
                path = Path(tmp, f"plant{i}.toml")
                path.write_text(dump_toml(doc))
                with warnings.catch_warnings():      # the controller's inertia, warned already
                    warnings.simplefilter("ignore")
                    plant_params = load_params(path)
                plant = mismatched_plant(plant_params, label, ref.xi0, params)
            rows.append(mismatch_row(label, run(ref, params, backend, options, plant=plant), ref))
    return rows


# ---- tables --------------------------------------------------------------------

def _cell(v) -> str:
    if isinstance(v, float):
        return "nan" if math.isnan(v) else f"{v:.4g}"
    return str(v)


FAULT_COLUMNS = (("fault", "fault"), ("stable", "stable"), ("peak_e_t", "peak e_t"),
                 ("peak_de_t", "peak |de_t|"), ("final_e_t", "final e_t"),
                 ("peak_e_l", "peak e_l"), ("final_e_l", "final e_l"),
                 ("recovery_s", "recovery s"), ("status", "status:count"))
MISMATCH_COLUMNS = (("plant", "plant"), ("stable", "stable"), ("final_e_t", "final e_t"),
                    ("rms_e_t", "RMS e_t"), ("final_e_l", "final e_l"), ("rms_e_l", "RMS e_l"),
                    ("sag_mm", "z sag mm"))


def table(rows: list[dict], columns, markdown: bool) -> str:
    """Rows as an aligned text table or a Markdown table (missing cells blank)."""
    head = [title for _, title in columns]
    body = [[_cell(r.get(key, "")) for key, _ in columns] for r in rows]
    if markdown:
        lines = ["| " + " | ".join(head) + " |", "|" + "---|" * len(head)]
        return "\n".join(lines + ["| " + " | ".join(b) + " |" for b in body])
    widths = [max(len(x) for x in col) for col in zip(head, *body)]
    fmt = "  ".join(f"{{:<{w}}}" for w in widths)
    return "\n".join(fmt.format(*line).rstrip() for line in [head, *body])


# ---- the loop on P16 legs: which law and drive stage (issue 10, section 3) ------

#: the drive stages of the study, in the order of docs/guides/legs.md
DRIVE_STAGES = ("static", "feedforward", "governed", "servo")
#: the other drive: what every main parameter of a real actuator might be off by
OTHER_DRIVE = (("actuators", "coulomb_friction", 1.3), ("actuators", "rotor_inertia", 1.3),
               ("actuators", "bridge_drop", 1.2), ("actuators", "torque_constant", 0.9),
               ("actuators", "efficiency_driving", 0.9), ("platform", "mass", 1.1))
OTHER_DRIVE_LABEL = ("other drive: friction, rotor inertia +30 %, bridge drop +20 %, "
                     "motor constant, efficiency -10 %, platform +10 %")


def drive_row(law: str, stage: str, plant_label: str, r: Run, dt: float) -> dict:
    row = {"law": law, "drive": stage, "plant": plant_label, "stable": stable_text(r)}
    if r.result is None:
        return row
    e_t, e_l = errors(r.result)
    duty = duty_metrics(r.result, dt)
    row.update({"final_e_t": float(e_t[-1]), "final_e_l": float(e_l[-1]),
                "peak_duty": duty["peak_duty"], "sat_s": duty["duty_saturated_s"],
                "sat_longest_s": duty["duty_saturated_longest_s"]})
    return row


def study_drive(ref: Reference, params, backend, options) -> list[dict]:
    """The paper's law and the default law, each with every drive stage, on
    P16 legs: on the controller's own drive model and on :data:`OTHER_DRIVE`."""

    rows = []
    with tempfile.TemporaryDirectory(prefix="stewart-drive-") as tmp:
        path = Path(tmp, "other-drive.toml")
        doc = json.loads(json.dumps(params.raw))
        table = doc.setdefault("actuators", {})
        for section, key, _ in OTHER_DRIVE:     # a file without them: the defaults
            if section == "actuators":
                table.setdefault(key, getattr(params.drive, key))
        path.write_text(dump_toml(_scaled(doc, list(OTHER_DRIVE))))
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")
            other = load_params(path)
        for plant_label in ("the controller's model", OTHER_DRIVE_LABEL):
            for law in ("paper", "default"):
                for stage in DRIVE_STAGES:
                    plant = (None if plant_label.startswith("the controller") else
                             mismatched_plant(other, "other drive", ref.xi0, params, driven=True))
                    opts = dataclasses.replace(options, paper=law == "paper", actuators="p16",
                                               drive=stage)
                    rows.append(drive_row(law, stage, plant_label.split(":")[0],
                                          run(ref, params, backend, opts, plant=plant),
                                          params.sample_time))
    return rows


DRIVE_COLUMNS = (("plant", "plant"), ("law", "law"), ("drive", "drive stage"),
                 ("stable", "stable"), ("final_e_t", "final e_t"), ("final_e_l", "final e_l"),
                 ("peak_duty", "peak |duty|"), ("sat_s", "duty at ±1 s"),
                 ("sat_longest_s", "longest s"))
