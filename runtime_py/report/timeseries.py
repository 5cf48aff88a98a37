"""The time-series file of a simulation run and its provenance line.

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

from pathlib import Path

import numpy as np

from modelgen import __version__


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


def _first_bad_row(path: Path, skip: int, ncols: int) -> str:
    """What is wrong with the first malformed data row of a time series (read
    only when the one-pass parse has failed), in the file's own line numbers."""
    with path.open(encoding="utf-8") as fh:
        for lineno, line in enumerate(fh, start=1):
            if lineno <= skip or not line.strip():
                continue
            cells = line.rstrip("\n").split(",")
            if len(cells) != ncols:
                return (f"row {lineno}: {len(cells)} values, a time-series row has {ncols} "
                        "(a file cut short while it was written?)")
            for cell in cells:
                try:
                    float(cell)
                except ValueError:
                    return f"row {lineno}: not a number: {cell.strip()!r}"
    return "not a numeric time series"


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
    except ValueError:
        raise ValueError(f"{path.name}: {_first_bad_row(path, skip, len(columns))}") from None
    if data.shape[1] != len(columns) or data.shape[0] == 0:
        raise ValueError(f"{path.name}: expected rows of {len(columns)} numbers")
    cols = {name: i for i, name in enumerate(columns)}

    def block(prefix, n):
        return data[:, cols[f"{prefix}_0"]:cols[f"{prefix}_0"] + n]
    return {"t": data[:, 0], "xi": block("xi", 12), "xi_hat": block("xi_hat", 12),
            "y": block("y", 12), "q_des": block("q_des", 6), "qd_des": block("qd_des", 6),
            "qdd_des": block("qdd_des", 6), "F": block("F", 6),
            "duty": block("duty", 6) if "duty_0" in cols else None, "provenance": prov}
