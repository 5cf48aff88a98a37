"""``replay LOG``: a time series through the C controller, against the log."""
from __future__ import annotations

import math
import re
import subprocess
import sys
from pathlib import Path

import numpy as np

from modelgen.cli_common import display_path, load_command_params, positive_float

from runtime_py.cli.inputs import compiled_model
from runtime_py.cli_common import UsageError


#: replay parity bound: max |C - log| relative to each column's largest |log| value
REPLAY_TOLERANCE = 1e-9


def replay_mode(prov: dict | None, params, paper_flag: bool) -> str:
    """The mode to replay a log in, refusing one the C controller cannot judge.

    ``prov`` is the log's provenance (None for a log without one: then the mode
    is the flag's and the parameters cannot be checked)."""
    from runtime_py.native.compiled import check_provenance, ProvenanceError

    wanted = "paper" if paper_flag else None
    if prov is None:
        return wanted or "default"
    try:
        check_provenance(prov.get("params_sha256", ""), params, "the log")
    except ProvenanceError as exc:
        raise UsageError(str(exc)) from None
    mode = prov.get("mode", "default")
    if wanted and mode != wanted:
        raise UsageError(f"the log was made in the {mode} mode, not the paper mode: "
                         "replay it without --paper")
    settings = {"fl_at_true_state": "0", "use_ekf": "1", "saturate": "1",
                "velocity_reference": "paper",
                "feedforward": "0" if mode == "paper" else "1"}
    odd = [f"{k}={prov[k]}" for k, v in settings.items() if k in prov and prov[k] != v]
    if odd:
        raise UsageError("cannot judge this log: it was made with controller settings the C "
                         f"controller does not have ({', '.join(odd)})")
    return mode


def replay_drive(prov: dict | None, drive_flag: str | None, has_duty: bool) -> str | None:
    """The drive stage to replay a log in (None: ideal legs): the one its
    provenance line records (``actuators=p16 drive=...``), which ``--drive``
    must match; for a log without the line, ``--drive``'s."""
    from runtime_py.reference.controller import DRIVE_STAGES

    if prov is None:
        if has_duty and drive_flag is None:
            raise UsageError("the log has duty columns but no provenance line: give the drive "
                             "stage it was run with (--drive static|feedforward|governed|servo)")
        return drive_flag
    actuators = prov.get("actuators", "ideal")
    if actuators == "ideal":
        if drive_flag is not None:
            raise UsageError("the log was run on ideal legs (no actuators=p16 in its provenance "
                             "line): replay it without --drive")
        if has_duty:
            raise UsageError("the log has duty columns but its provenance line names no "
                             "actuators=p16: cannot tell its drive stage")
        return None
    drive = prov.get("drive")
    if actuators != "p16" or drive not in DRIVE_STAGES[1:]:
        raise UsageError(f"cannot judge this log: its legs (actuators={actuators} drive={drive}) "
                         "are not the C controller's (actuators=p16 with drive=static, "
                         "feedforward, governed or servo)")
    if drive_flag is not None and drive_flag != drive:
        raise UsageError(f"the log was run with drive={drive}, not {drive_flag}: replay it "
                         "without --drive")
    return drive


def cmd_replay(args) -> int:
    """Build the C runtime for the target and replay a time series through it;
    pass if its forces and estimates (and a log on P16 legs: its duties) equal the
    log's within REPLAY_TOLERANCE."""
    from runtime_py.native.c_build import BuildError, build
    from runtime_py.report.timeseries import read_timeseries

    params = load_command_params(args.params)
    try:
        log = read_timeseries(args.log)
    except (OSError, ValueError) as exc:
        raise UsageError(str(exc)) from None
    mode = replay_mode(log["provenance"], params, args.paper)
    drive = replay_drive(log["provenance"], args.drive, log["duty"] is not None)
    if log["provenance"] is None:
        print(f"warning: {display_path(args.log)} has no provenance line: the parameters and "
              f"mode it was made with cannot be checked (replaying in the {mode} mode)",
              file=sys.stderr)
    compiled_model(params, args.generated)            # refuses generated/ of other parameters
    try:
        out_dir = build(args.target, args.generated)
    except BuildError as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 2
    exe = ([str(out_dir / "stewart_replay")] + (["--paper"] if mode == "paper" else [])
           + (["--drive", drive] if drive is not None else []))
    if args.target == "myrio":
        exe = ["qemu-arm", "-L", "/usr/arm-linux-gnueabi"] + exe
    out = args.out or args.log.with_name(f"replay-{args.target}.csv")
    with open(args.log) as fin, open(out, "w") as fout:
        proc = subprocess.run(exe, stdin=fin, stdout=fout, stderr=subprocess.PIPE, text=True)
    if proc.returncode not in (0, 1):      # 1: the tool's own comparison failed
        print(proc.stderr.strip(), file=sys.stderr)
        return 2
    rep = np.loadtxt(out, delimiter=",", skiprows=1, ndmin=2)
    print(f"C controller ({args.target}{' under qemu-arm' if args.target == 'myrio' else ''}, "
          f"{mode} mode{f', {drive} drive stage' if drive else ''}) replayed {rep.shape[0]} "
          f"samples of {display_path(args.log)}")
    bad = re.search(r"(\d+) of \d+ steps did not return STEWART_OK", proc.stderr)
    print(f"  steps not STEWART_OK: {bad.group(1) if bad else 0}")
    worst = 0.0
    compared = [("F", rep[:, 1:7], log["F"]), ("xi_hat", rep[:, 7:19], log["xi_hat"])]
    if drive is not None and log["duty"] is not None:
        compared.append(("duty", rep[:, 19:25], log["duty"]))
    for name, a, b in compared:
        scale = np.maximum(np.abs(b).max(axis=0), 1e-300)
        rel = float((np.abs(a - b) / scale).max()) if a.shape == b.shape else math.inf
        worst = max(worst, rel)
        print(f"  {name:7s} max |C - log| {np.abs(a - b).max() if a.shape == b.shape else math.inf:.2e}, "
              f"relative to each column's scale {rel:.2e}")
    written = [out]
    if args.target == "myrio":
        written.append(out_dir / "libstewart_controller.so")
    print("wrote " + ", ".join(display_path(p) for p in written))
    ok = worst <= args.tolerance
    print(f"replay: {'PASS' if ok else 'FAIL'}: largest relative difference {worst:.2e} "
          f"(tolerance {args.tolerance:g})")
    return 0 if ok else 1


def add_replay_parser(sub):
    """``replay``'s parser."""
    rp = sub.add_parser("replay", help="replay a timeseries.csv through the C controller")
    rp.add_argument("log", type=Path, help="a timeseries.csv written by `sim`")
    rp.add_argument("--paper", action="store_true",
                    help="the paper's mode (a log's recorded mode is used; this must match it)")
    rp.add_argument("--tolerance", type=positive_float, default=REPLAY_TOLERANCE,
                    help=f"pass bound on the relative difference (default {REPLAY_TOLERANCE:g})")
    rp.add_argument("--drive", choices=("static", "feedforward", "governed", "servo"), default=None,
                    help="the drive stage of a log on P16 legs (a log's recorded one is used; "
                         "this must match it)")
    rp.add_argument("--target", choices=("host", "myrio"), default="host",
                    help="host build, or the myRIO (Cortex-A9) build run under qemu-arm")
    rp.add_argument("--out", type=Path, default=None,
                    help="output CSV (default replay-<target>.csv beside the log)")
    return rp


#: the command of this group (dispatched by runtime_py.cli.main)
COMMANDS = {"replay": cmd_replay}
