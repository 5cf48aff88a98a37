"""Command line: ``python -m runtime_py sim step|dancing|FILE.csv``, ``replay LOG``,
``analyze``, ``design``, ``bench``, ``bench-c``, ``study faults|mismatch``, ``mc``, and the
board program's ``board-sil`` and ``board-bench``.

Exit codes: 0 success; 1 ``replay`` failed its tolerance (``mc consistency``:
outside its bands; ``design``: the proposed loop is unstable; ``identify``: the
log does not identify the drive, or the fit did not converge); 2 bad input
(parameter file, folder, log, option); 3 the simulation stopped (``mc``: a run
raised); 130 interrupted (Ctrl-C; ``hmi``'s way to stop exits 0).
"""
from __future__ import annotations

import argparse
import sys

from modelgen.cli_common import prog_name, start_command
from modelgen.params import ParameterError

from runtime_py.cli import analysis, bench, board, identify, pc, replay, sim, studies
from runtime_py.cli.inputs import add_model_options
from runtime_py.cli_common import UsageError


def build_parser() -> argparse.ArgumentParser:
    """The command line's parser (docs/reference/cli.md's synopses are tested against it)."""
    ap = argparse.ArgumentParser(prog=prog_name("runtime_py"), description=__doc__,
                                 formatter_class=argparse.RawDescriptionHelpFormatter)
    sub = ap.add_subparsers(dest="command", required=True)
    s = sim.add_sim_parser(sub)
    b = bench.add_bench_parser(sub)
    an, de = analysis.add_analysis_parsers(sub)
    lg = studies.add_legs_parser(sub)
    bc, bl = bench.add_bench_c_parsers(sub)
    rp = replay.add_replay_parser(sub)
    st = studies.add_study_parser(sub)
    mcp = studies.add_mc_parser(sub)
    bs, bb = board.add_board_parsers(sub)
    for p in (s, b, an, de, bc, bl, rp, st, lg, bs, bb, mcp):
        add_model_options(p)
    identify.add_identify_parsers(sub)
    pc.add_pc_parsers(sub)
    return ap


#: every command, by name
COMMANDS = {**sim.COMMANDS, **analysis.COMMANDS, **bench.COMMANDS, **studies.COMMANDS, **replay.COMMANDS,
            **board.COMMANDS, **identify.COMMANDS, **pc.COMMANDS}


def main(argv=None) -> int:
    start_command()             # warnings once per command, also when called in-process
    try:
        return _run(build_parser().parse_args(argv))
    except KeyboardInterrupt:   # Ctrl-C, at any moment: the command stopped, no traceback
        print("interrupted: the command stopped (Ctrl-C)", file=sys.stderr)
        return 130


def _run(args) -> int:
    """The command, its errors as one line and an exit code (the module docstring)."""
    try:
        return COMMANDS[args.command](args)
    except (ParameterError, UsageError) as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 2
    except OSError as exc:
        print(f"error: {exc.filename or ''}: {exc.strerror or exc}", file=sys.stderr)
        return 2
    except RuntimeError as exc:
        from modelgen.cc import CompileError
        from runtime_py.native.c_build import BuildError
        if not isinstance(exc, (CompileError, BuildError)):
            raise
        print(f"error: {exc}", file=sys.stderr)       # the compiler's own output follows
        return 2


if __name__ == "__main__":
    raise SystemExit(main())
