"""``bench``, ``bench-c`` and ``bench-loop``: the benchmarks of the loop and the C controller."""
from __future__ import annotations

from modelgen.cli_common import load_command_params, positive_int

from runtime_py.cli.inputs import compiled_model


def cmd_bench(args) -> int:
    from runtime_py.bench.realtime import run_benchmark

    params = load_command_params(args.params)
    return run_benchmark(params, compiled_model(params, args.generated), repeats=args.repeats)


def cmd_bench_loop(args) -> int:
    from modelgen.model import build_model
    from runtime_py.bench.c_loop import run_benchmark

    params = load_command_params(args.params)
    return run_benchmark(params, compiled_model(params, args.generated), build_model(params),
                         repeats=args.repeats)


def cmd_bench_c(args) -> int:
    from runtime_py.bench.c_step import print_arm_profile, run_benchmark

    params = load_command_params(args.params)
    if args.arm_profile:
        return print_arm_profile(compiled_model(params, args.generated))
    return run_benchmark(params, compiled_model(params, args.generated))


def add_bench_parser(sub):
    """``bench``'s parser."""
    b = sub.add_parser("bench", help="real-time factor, compiled C against CasADi's VM")
    b.add_argument("--repeats", type=positive_int, default=3, help="runs per backend (best is kept)")
    return b


def add_bench_c_parsers(sub):
    """``bench-c``'s and ``bench-loop``'s parsers."""
    bc = sub.add_parser("bench-c", help="one control step of the C runtime: host time, "
                                        "instruction counts, myRIO estimate, ratio to Python")
    bc.add_argument("--arm-profile", action="store_true",
                    help="instead: the ARM step's instructions by function (qemu-arm)")
    bl = sub.add_parser("bench-loop", help="the plant's instructions per sample, its sub-steps' "
                                           "accuracy, the C loop's real-time factor, the Python "
                                           "loop's fast path against its reference implementation")
    bl.add_argument("--repeats", type=positive_int, default=3,
                    help="runs of the C loop (the Python loops: half as many; best is kept)")
    return bc, bl


#: the commands of this group (dispatched by runtime_py.cli.main)
COMMANDS = {"bench": cmd_bench, "bench-c": cmd_bench_c, "bench-loop": cmd_bench_loop}
