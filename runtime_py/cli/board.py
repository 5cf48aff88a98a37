"""``board-sil`` and ``board-bench``: the board program against the Python loop, and its
loop's latency."""
from __future__ import annotations

import sys
from pathlib import Path

from modelgen.cli_common import display_path, load_command_params, seed

from runtime_py.cli.inputs import compiled_model
from runtime_py.cli_common import UsageError


def cmd_board_sil(args) -> int:
    """The board program's sim backend against the Python loop, same noise."""
    from runtime_py.native.c_build import BuildError
    from runtime_py.sim import scenarios
    from runtime_py.studies import sil

    params = load_command_params(args.params)
    compiled = compiled_model(params, args.generated)
    try:
        scenarios.load(args.scenario, params.sample_time, params=params)
        if args.duration is not None and not args.duration > 0:
            raise UsageError(f"--duration must be > 0 s, not {args.duration:g}")
        res = sil.sil_compare(args.scenario, params, compiled, args.actuators or params.drive.model,
                              args.drive, args.seed, args.duration, args.target, args.controller,
                              args.out, args.generated)
    except scenarios.TrajectoryError as exc:
        raise UsageError(str(exc)) from None
    except BuildError as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 2
    if res["exit_code"] != 0 or "board" not in res:
        print(f"error: stewart_board exited with {res['exit_code']}: {res['stderr'].strip()}",
              file=sys.stderr)
        return 3
    b, p, diff = res["board"], res["python"], res["difference"]
    worst = max(diff.values())
    where = f"{args.target} build" + (" under qemu-arm" if args.target == "myrio" else "")
    print(f"board SIL: {b['scenario']} ({b['duration_s']:g} s, {b['n_samples']} samples), "
          f"{b['actuators']} legs{', ' + b['drive'] + ' drive stage' if b['drive'] else ''}, seed "
          f"{args.seed}, noise shared through {display_path(res['noise'])}; stewart_board "
          f"({where}) against simulate() with the {args.controller} controller")
    print("  largest relative difference, per column group: "
          + ", ".join(f"{k} {v:.1e}" for k, v in diff.items())
          + f" (bound {sil.SIL_TOLERANCE:g})")
    print(f"  {'metric':26s}{'stewart_board':>16s}{'runtime_py':>16s}")
    for key in sil.SIL_METRICS:
        fb, fp = b.get(key), p.get(key)
        if fb is None and fp is None:
            continue
        print(f"  {key:26s}{fb:>16.6g}{fp:>16.6g}")
    print("wrote " + ", ".join(display_path(res[k]) for k in ("noise", "log", "json"))
          + ", " + display_path(res["folder"] / "python.json"))
    ok = worst <= sil.SIL_TOLERANCE
    print(f"board SIL: {'PASS' if ok else 'FAIL'}: largest relative difference {worst:.2e}")
    return 0 if ok else 1


def cmd_board_bench(args) -> int:
    """Latency of the board program's loop at 100 Hz and 1 kHz, with and without SCHED_FIFO."""
    from runtime_py.native import board
    from runtime_py.native.c_build import BuildError

    params = load_command_params(args.params)
    compiled_model(params, args.generated)
    try:
        rows = board.bench(args.target, args.seconds, generated=args.generated,
                           dt=params.sample_time)
    except ValueError as exc:
        raise UsageError(str(exc)) from None
    except (BuildError, RuntimeError) as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 2
    print(board.format_bench(rows, args.target, args.seconds))
    return 0


def add_board_parsers(sub):
    bs = sub.add_parser("board-sil", help="the board program's sim backend against the Python "
                                          "loop, on the same noise")
    bs.add_argument("scenario", help="step, dancing, or a CSV file")
    bs.add_argument("--actuators", choices=("ideal", "p16"), default=None,
                    help="the legs (default: the parameter file's actuators.model)")
    bs.add_argument("--drive", choices=("static", "feedforward", "governed", "servo"),
                    default="servo", help="the drive stage on P16 legs (default servo)")
    bs.add_argument("--seed", type=seed, default=0, help="sensor noise seed (default 0)")
    bs.add_argument("--duration", type=float, default=None, metavar="S",
                    help="only the first S seconds of the scenario")
    bs.add_argument("--target", choices=("host", "myrio"), default="host",
                    help="the host build, or the myRIO build under qemu-arm")
    bs.add_argument("--controller", choices=("python", "c"), default="c",
                    help="the Python loop's controller (default c, the board's own)")
    bs.add_argument("--out", type=Path, default=None,
                    help="folder for the noise file, the board's log and JSON, the Python "
                         "metrics (default: a temporary folder)")
    bb = sub.add_parser("board-bench", help="latency of the board program's loop at 100 Hz "
                                            "and 1 kHz, with and without SCHED_FIFO")
    bb.add_argument("--seconds", type=float, default=5.0,
                    help="wall time per run (default 5; at most 6 at 1 kHz)")
    bb.add_argument("--target", choices=("host", "myrio"), default="host",
                    help="the host build, or the myRIO build under qemu-arm")
    return bs, bb


#: the commands of this group (dispatched by runtime_py.cli.main)
COMMANDS = {"board-sil": cmd_board_sil, "board-bench": cmd_board_bench}
