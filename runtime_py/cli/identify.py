"""``excite``, ``identify`` and ``calibrate`` (issue 10, section 4; issue 20, section 5):
an excitation for the bench or the platform, a leg drive's fit to a bench log, the
leg offsets' (and joint errors') fit to a log."""
from __future__ import annotations

import argparse
import hashlib
import math
import sys
from pathlib import Path

import numpy as np

from modelgen.cli_common import (display_path, load_command_params, positive_int,
                                 progress_line, seed)

from runtime_py.cli_common import UsageError


# ---- issue 10, section 4: identifying a leg's drive from a bench log ---------
def cmd_excite(args) -> int:
    """Write a duty profile for one leg on the bench (``t,duty`` CSV), or with
    ``--kinematic`` the pose trajectory of a kinematic calibration."""
    from modelgen import __version__
    from runtime_py.identify.excitation import excitation
    from runtime_py.identify.io import LogError, write_excitation

    params = load_command_params(args.params)
    if args.kinematic:
        return _excite_kinematic(args, params)
    try:
        t, duty = excitation(args.kind, args.amplitude, args.duration, params.sample_time,
                             params=params, f_load=args.load)
    except LogError as exc:
        raise UsageError(str(exc)) from None
    prov = {"version": __version__, "params_sha256": params.sha256, "command": "excite",
            "leg": args.leg, "kind": args.kind, "amplitude": args.amplitude,
            "duration": args.duration, "load": args.load, "sample_time": params.sample_time}
    try:
        out = write_excitation(args.out, t, duty, prov)
    except LogError as exc:
        raise UsageError(str(exc)) from None
    print(f"excitation '{args.kind}' for leg {args.leg}: {t.size} samples of "
          f"{params.sample_time:g} s ({t[-1]:.1f} s), peak |duty| {np.abs(duty).max():.2f}, "
          f"load {args.load:g} N; the nominal leg stays inside its stroke"
          + (" apart from the deliberate end-stop sweep" if args.kind in ("all", "sweep") else ""))
    print(f"run it on the board from rest and log t, duty, pot_voltage every sample, then "
          f"`identify LOG.csv --leg {args.leg}" + (f" --load {args.load:g}" if args.load else "")
          + "`")
    print(f"wrote {display_path(out)}")
    return 0


def _excite_kinematic(args, params) -> int:
    """``excite --kinematic``: holds at poses over the workspace (issue 20, section 5)."""
    from runtime_py.identify import calibration as cal

    bench_only = [f"--{k}" for k, default in (("kind", "all"), ("amplitude", 0.8),
                                              ("duration", 10.0), ("load", 0.0))
                  if getattr(args, k) != default]
    if bench_only or args.leg != 1:
        raise UsageError(f"--kinematic takes --poses, --hold, --seed and --out, not "
                         f"{', '.join(bench_only or ['--leg'])} (those are the leg bench's)")
    shortest = cal.SETTLE_S + cal.AVERAGE_S
    if not (math.isfinite(args.hold) and args.hold >= shortest):
        raise UsageError(f"--hold {args.hold:g}: must be at least {shortest:g} s (the platform "
                         f"settles for {cal.SETTLE_S:g} s, then the fit averages {cal.AVERAGE_S:g} s)")
    if args.out.suffix.lower() != ".csv":
        raise UsageError(f"--out {args.out}: the trajectory is a .csv file (sim's scenario format)")
    try:
        poses = cal.excitation_poses(params, args.poses, args.seed)
        rows = cal.excitation_rows(params, poses, args.hold)
        samples = int(round(cal.AVERAGE_S / params.sample_time))
        ci_none, _ = cal.design_intervals(params, poses, samples, "none")
        ci_all, _ = cal.design_intervals(params, poses, samples, "all")
        out = cal.write_trajectory(args.out, rows)
    except cal.CalibrationError as exc:
        raise UsageError(str(exc)) from None
    print(f"kinematic excitation: {len(poses)} poses held {args.hold:g} s (every leg "
          f"{1e3 * cal.LEG_MARGIN:g} mm inside its limits), {rows[-1, 0]:.1f} s in all")
    print(f"expected 95 % intervals of the leg offsets with the sensors of "
          f"{params.source_name}: +- {1e3 * ci_none.max():.3f} mm (offsets alone), "
          f"+- {1e3 * ci_all.max():.3f} mm (--joints all)")
    print(f"run it (`runtime_py sim {display_path(out)} --loop c --no-plots --out DIR`, or on the "
          "platform with its time series logged), then `runtime_py calibrate DIR/timeseries.csv`")
    print(f"wrote {display_path(out)}")
    return 0


def cmd_calibrate(args) -> int:
    """Fit the leg offsets (and joint errors) to a log; exit 0, 2 (input) or 4 (fit)."""
    from runtime_py.identify import calibration as cal

    params = load_command_params(args.params)
    out = args.out or args.log.with_name(args.log.stem + "-calibration.toml")
    try:
        if out.is_dir():
            raise cal.CalibrationError(f"--out {out}: is a folder (it names the TOML fragment)")
        log = cal.read_log(args.log)
        holds = cal.holds_of(log["t"], log["y"], log["q_des"], args.hold)
        result = cal.fit(holds, params, args.joints)
        text = cal.fragment_text(result, params, args.log.name, cal.file_sha256(args.log))
        print(f"calibrate: {display_path(args.log)} ({log['t'].size} samples), parameters "
              f"{params.source_name}")
        print(cal.format_result(result))
        written = cal.atomic_write(out, lambda tmp: Path(tmp).write_text(text, encoding="utf-8"))
    except cal.CalibrationError as exc:
        print(f"error: {exc}", file=sys.stderr)
        return exc.exit_code
    print(f"wrote {display_path(written)}: add it to the parameter file, then `python -m modelgen "
          "generate --params FILE`")
    return cal.EXIT_OK


def cmd_identify(args) -> int:
    """Fit the leg drive to a bench log; print the table, write the fragment and plot."""
    from runtime_py.identify.fit import identify
    from runtime_py.identify.io import LogError, fragment_text, read_log, write_fragment
    from runtime_py.identify.report import format_result, plot_format, write_plot

    params = load_command_params(args.params)
    try:
        t, duty, y, _ = read_log(args.log)
        sha = hashlib.sha256(Path(args.log).read_bytes()).hexdigest()
        out = args.out or args.log.with_name(args.log.stem + "-actuators.toml")
        if out.is_dir():
            raise LogError(f"{out}: is a folder (--out names the TOML fragment)")
        if args.plot:
            plot_format(args.plot)
        progress_line(f"fitting leg {args.leg}'s drive to {t.size} samples (a simulation of the "
                      "log per step of the fit: seconds to a minute) ...")
        result = identify(t, duty, y, params, leg=args.leg, f_load=args.load)
        print(f"identify: leg {args.leg}, {display_path(args.log)} ({t.size} samples), load "
              f"{args.load:g} N, parameters {params.source_name}")
        print(format_result(result))
        why = result.not_identified()
        if why:         # a fragment that says "paste this" would be garbage: none written
            written = [write_plot(result, args.plot)] if args.plot else []
            print(f"error: {display_path(args.log)} does not identify leg {args.leg}'s drive: "
                  + "; ".join(why) + f". No fragment written ({display_path(out)} untouched): "
                  "log the leg under a bench excitation (runtime_py excite) and fit that",
                  file=sys.stderr)
            if written:
                print("wrote " + ", ".join(display_path(p) for p in written))
            return 1
        written = [write_fragment(out, fragment_text(result, params, args.log.name, sha))]
        if args.plot:
            written.append(write_plot(result, args.plot))
    except LogError as exc:
        raise UsageError(str(exc)) from None
    print("wrote " + ", ".join(display_path(p) for p in written))
    return 0 if result.converged else 1


def _leg_number(text: str) -> int:
    """argparse type: a leg, 1-6."""
    try:
        value = int(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"{text!r} is not a leg number (1-6)") from None
    if not 1 <= value <= 6:
        raise argparse.ArgumentTypeError(f"legs are numbered 1-6, not {value}")
    return value


#: the commands of this group (dispatched by runtime_py.cli.main)
COMMANDS = {"excite": cmd_excite, "identify": cmd_identify, "calibrate": cmd_calibrate}


def add_identify_parsers(sub) -> None:
    """``excite`` and ``identify`` (issue 10, section 4)."""
    from runtime_py.identify.excitation import EXCITATION_KINDS

    ex = sub.add_parser("excite", help="a duty profile for one leg on the bench: end-stop "
                                       "sweep, steps, ramps, chirp")
    ex.add_argument("--out", type=Path, required=True, help="the CSV to write (t, duty)")
    ex.add_argument("--leg", type=_leg_number, default=1, help="the leg it is for (1-6, recorded)")
    ex.add_argument("--amplitude", type=float, default=0.8, metavar="A",
                    help="peak |duty| of the steps, ramps and chirp (default 0.8)")
    ex.add_argument("--duration", type=float, default=10.0, metavar="S",
                    help="seconds of each of the steps, ramps and chirp (default 10)")
    ex.add_argument("--kind", choices=EXCITATION_KINDS, default="all",
                    help="all (default): the end-stop sweep, then steps, ramps and chirp")
    ex.add_argument("--load", type=float, default=0.0, metavar="F",
                    help="constant axial load on the leg, N (positive resists extension)")
    idn = sub.add_parser("identify", help="fit a leg's drive to a bench log (t, duty, "
                                          "pot_voltage); write the [actuators] fragment")
    idn.add_argument("log", type=Path, help="CSV with columns t, duty, pot_voltage")
    idn.add_argument("--leg", type=_leg_number, default=1, help="the leg logged (1-6)")
    idn.add_argument("--load", type=float, default=0.0, metavar="F",
                     help="the constant axial load during the log, N (positive resists "
                          "extension; a hanging mass m: m g)")
    idn.add_argument("--out", type=Path, default=None,
                     help="the TOML fragment (default <LOG>-actuators.toml beside the log)")
    idn.add_argument("--plot", type=Path, default=None, help="measured against simulated (PNG)")
    from runtime_py.identify.calibration import HOLD_S, JOINT_MODES, POSES
    ex.add_argument("--kinematic", action="store_true",
                    help="instead: a pose trajectory (sim's CSV scenario) of holds over the "
                         "workspace for `calibrate` (leg offsets, joint errors)")
    ex.add_argument("--poses", type=positive_int, default=POSES,
                    help=f"--kinematic: poses to hold (default {POSES})")
    ex.add_argument("--hold", type=float, default=HOLD_S, metavar="S",
                    help=f"--kinematic: seconds of each hold (default {HOLD_S:g})")
    ex.add_argument("--seed", type=seed, default=0, help="--kinematic: the poses' seed (default 0)")
    cal = sub.add_parser("calibrate", help="fit leg-length offsets (and joint errors) to the "
                                           "log of a kinematic excitation; write [calibration]")
    cal.add_argument("log", type=Path, help="timeseries.csv of `sim` (raw readings y, q_des)")
    cal.add_argument("--out", type=Path, default=None,
                     help="the TOML fragment (default <LOG>-calibration.toml beside the log)")
    cal.add_argument("--joints", choices=JOINT_MODES, default="none",
                     help="none (default): the six offsets; all: also the 30 identifiable "
                          "joint-error directions (docs/calibration.md)")
    cal.add_argument("--hold", type=float, default=HOLD_S, metavar="S",
                     help=f"the excitation's hold time (default {HOLD_S:g})")
    for p in (ex, idn, cal):
        p.add_argument("--params", type=Path, default=None,
                       help="parameter file (default: the shipped one)")
