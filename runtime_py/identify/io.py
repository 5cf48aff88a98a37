"""The files of a leg drive's identification: bench logs (``t, duty, pot_voltage``;
:func:`read_log`, :func:`check_log`, :func:`write_log`), excitation profiles
(:func:`write_excitation`), the ``[actuators]`` TOML fragment of an identified
drive and its merging into a parameter file (:func:`fragment_text`,
:func:`merge_fragment`), each written atomically (:func:`atomic_write`)."""
from __future__ import annotations

import csv
import dataclasses
import os
import re
from pathlib import Path

import numpy as np

from modelgen.drive import DriveParams
from runtime_py.report.timeseries import format_provenance


class LogError(ValueError):
    """A bench log or an excitation request that cannot be used: one line."""


#: a log shorter than this is refused
MIN_SAMPLES = 200


#: every [actuators] field identify can determine, in table order, with its unit
FIT_UNITS = {"torque_constant": "N m/A", "rotor_inertia": "kg m^2",
             "coulomb_friction": "N m", "viscous_friction": "N m s/rad", "bridge_drop": "V",
             "efficiency_driving": "", "efficiency_backdriven": "", "pot_gain": "V/m",
             "pot_offset": "V", "pot_noise_std": "V"}


def check_log(t: np.ndarray, duty: np.ndarray, y: np.ndarray, rows=None) -> None:
    """Refuse a log the fit cannot use (LogError naming the row: ``rows`` (N,)
    the file's line numbers, default the sample index + 1)."""
    rows = np.arange(1, t.size + 1) if rows is None else rows
    if not (t.size == duty.size == y.size):
        raise LogError("t, duty and pot_voltage must have the same length")
    if t.size < MIN_SAMPLES:
        raise LogError(f"the log has {t.size} samples; the fit needs at least {MIN_SAMPLES}")
    for name, a in (("t", t), ("duty", duty), ("pot_voltage", y)):
        bad = ~np.isfinite(a)
        if bad.any():
            k = int(np.argmax(bad))
            raise LogError(f"row {rows[k]}: {name} is not a finite number")
    dt = np.diff(t)
    if (dt <= 0).any():
        k = int(np.argmax(dt <= 0)) + 1
        raise LogError(f"row {rows[k]}: time does not increase (t = {t[k]:g} s after "
                       f"{t[k - 1]:g} s)")
    med = float(np.median(dt))
    if (dt > 5 * med).any():
        k = int(np.argmax(dt > 5 * med)) + 1
        raise LogError(f"row {rows[k]}: a gap of {dt[k - 1]:g} s in the log (sample time "
                       f"{med:g} s)")
    if (np.abs(duty) > 1 + 1e-9).any():
        k = int(np.argmax(np.abs(duty) > 1 + 1e-9))
        raise LogError(f"row {rows[k]}: duty {duty[k]:g} is outside [-1, 1]")


LOG_COLUMNS = ("t", "duty", "pot_voltage")


def read_log(path) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """A bench log: CSV with a header row naming at least ``t`` (s), ``duty``
    ([-1, 1]) and ``pot_voltage`` (V), in any order, other columns ignored;
    ``#`` lines (a provenance line) and blank lines skipped. Returns t, duty,
    pot_voltage and the rows' line numbers, (N,) each; LogError names the row
    of a bad cell, a missing column, a short log, time that does not increase.
    OSError for a file that cannot be opened."""
    path = Path(path)
    if path.is_dir():
        raise LogError(f"{path}: is a folder, not a log")
    try:
        text = path.read_text(encoding="utf-8")
    except UnicodeDecodeError:
        raise LogError(f"{path.name}: not a text file") from None
    header, rows, lines = None, [], []
    for lineno, row in enumerate(csv.reader(text.splitlines()), start=1):
        if not row or all(not c.strip() for c in row) or row[0].lstrip().startswith("#"):
            continue
        if header is None:
            header = [c.strip() for c in row]
            missing = [c for c in LOG_COLUMNS if c not in header]
            if missing:
                raise LogError(f"{path.name}: row {lineno}: no column {', '.join(map(repr, missing))} "
                               f"in the header (it has {', '.join(header)}; a log needs "
                               f"{', '.join(LOG_COLUMNS)})")
            idx = [header.index(c) for c in LOG_COLUMNS]
            continue
        if len(row) < len(header):
            raise LogError(f"{path.name}: row {lineno}: {len(row)} cells, the header has "
                           f"{len(header)}")
        values = []
        for name, i in zip(LOG_COLUMNS, idx):
            try:
                values.append(float(row[i]))
            except ValueError:
                raise LogError(f"{path.name}: row {lineno}: {name} is not a number: "
                               f"{row[i].strip()!r}") from None
        rows.append(values)
        lines.append(lineno)
    if header is None:
        raise LogError(f"{path.name}: empty (a log has a header row {','.join(LOG_COLUMNS)} "
                       "and one row per sample)")
    data = np.array(rows, float).reshape(-1, 3)
    t, duty, y = data.T
    try:
        check_log(t, duty, y, rows=np.array(lines))
    except LogError as exc:
        raise LogError(f"{path.name}: {exc}") from None
    return t, duty, y, np.array(lines)


def atomic_write(path: Path, write, error=None) -> Path:
    """write(tmp_path) then rename onto path: an existing file is replaced whole
    or left as it was, never half-written. A folder for path raises ``error``
    (LogError by default) with one line."""
    path = Path(path)
    if path.is_dir():
        raise (error or LogError)(f"{path}: is a folder (give a file name)")
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = path.with_name(f".{path.name}.{os.getpid()}.tmp")
    try:
        write(tmp)
        os.replace(tmp, path)
    finally:
        if tmp.exists():
            tmp.unlink()
    return path


def write_excitation(path, t: np.ndarray, duty: np.ndarray, provenance: dict) -> Path:
    """The duty profile as CSV: a provenance comment line, ``t,duty``, one row per
    sample (``%.17g``)."""

    def write(tmp):
        np.savetxt(tmp, np.column_stack([t, duty]), fmt="%.17g", delimiter=",",
                   header=format_provenance(provenance) + "\nt,duty", comments="")
    return atomic_write(path, write)


def write_log(path, t: np.ndarray, duty: np.ndarray, pot_volts: np.ndarray,
              provenance: dict | None = None) -> Path:
    """A bench log (``t,duty,pot_voltage``) as ``read_log`` reads it."""

    head = (format_provenance(provenance) + "\n" if provenance else "") + ",".join(LOG_COLUMNS)

    def write(tmp):
        np.savetxt(tmp, np.column_stack([t, duty, pot_volts]), fmt="%.17g", delimiter=",",
                   header=head, comments="")
    return atomic_write(path, write)


def _toml_value(v) -> str:
    if isinstance(v, str):
        return f'"{v}"'
    if isinstance(v, bool):
        return "true" if v else "false"
    if isinstance(v, int):
        return str(v)
    return repr(float(v))


#: the first words of a fragment's comment header
FRAGMENT_MARK = "# [actuators] identified by `runtime_py identify`"


def fragment_text(result, params, source: str = "", source_sha256: str = "") -> str:
    """The ``[actuators]`` section of the identified drive (``result``, a
    :class:`runtime_py.identify.fit.IdentResult`), as TOML: a comment
    header (the log, the leg, the load, the fit's quality, what was fitted with
    its 95 % interval and what was held), then every [actuators] key. Fitted
    values are rounded to 6 significant digits, held ones are the file's."""
    est = {e.name: e for e in result.estimates}
    used = int(result.used.sum())
    dt = float(np.median(np.diff(result.t)))
    lines = [f"{FRAGMENT_MARK} from {source or 'a log'}"
             + (f" (sha256 {source_sha256[:12]})" if source_sha256 else "")
             + f", leg {result.leg}, load {result.f_load:g} N",
             f"# fit: {used} samples ({dt:g} s) from t = {result.t[result.fit_start]:.2f} s, RMS "
             f"residual {result.rms_v * 1e3:.3f} mV = {result.rms_m * 1e6:.1f} um, fit "
             f"{result.fit_percent:.2f} %" + ("" if result.converged else " (NOT CONVERGED)"),
             "# determined from the log (95 % interval):"]
    for e in result.estimates:
        if e.status in ("fitted", "sweep") and e.name in FIT_UNITS:
            lines.append(f"#   {e.name} = {e.value:.6g} +- {e.ci:.2g} {e.unit}".rstrip()
                         + (" (end-stop sweep)" if e.status == "sweep" else ""))
    lines.append(f"#   pot_noise_std = {est['pot_noise_std'].value:.3g} V (from the residuals)")
    lines.append(f"# held at the values of {params.source_name}: "
                 + ", ".join(n for n in result.held))
    lines.append("#   (and every other key below; R = motor_resistance + bridge_resistance is "
                 "not identifiable from a log: measure it)")
    lines.append("# paste this over the [actuators] section of the parameter file (or add it), "
                 "then run `python -m modelgen generate --params FILE`")
    lines.append("[actuators]")
    for f in dataclasses.fields(DriveParams):
        name = f.name
        if name == "model":
            lines.append('model = "p16"                      # the drive these values are for')
            continue
        value = getattr(result.drive, name)
        e = est.get(name)
        if e is not None and e.status in ("fitted", "sweep", "residuals"):
            value = float(f"{value:.6g}")
            note = {"fitted": "fitted", "sweep": "end-stop sweep",
                    "residuals": "from the residuals"}[e.status]
        else:
            value = getattr(params.drive, name)
            note = "held"
        lines.append(f"{name} = {_toml_value(value)}".ljust(40) + f"# {note}")
    return "\n".join(lines) + "\n"


def write_fragment(path, text: str) -> Path:
    """Write the TOML fragment atomically (a temporary file, then a rename)."""
    return atomic_write(path, lambda tmp: Path(tmp).write_text(text, encoding="utf-8"))


def merge_fragment(params_text: str, fragment: str) -> str:
    """A parameter file's text with its ``[actuators]`` section (if any, up to
    the next table) replaced by the fragment's, or the fragment appended."""
    out, skipping = [], False
    for line in params_text.splitlines():
        header = re.match(r"\s*\[([^\]]+)\]", line)
        if header:
            skipping = header.group(1).strip() == "actuators"
            if skipping:            # an earlier fragment's comment header goes with it
                k = len(out)
                while k > 0 and out[k - 1].startswith("#"):
                    k -= 1
                if k < len(out) and out[k].startswith(FRAGMENT_MARK):
                    del out[k:]
        if not skipping:
            out.append(line)
    return "\n".join(out).rstrip("\n") + "\n\n" + fragment
