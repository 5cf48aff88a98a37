"""Command line: ``python -m modelgen {generate,check,info,summary,bench}``."""
from __future__ import annotations

import argparse
import sys
import time
import warnings
from pathlib import Path

import numpy as np

from .params import DEFAULT_PARAMS_PATH, ParameterError, ParameterWarning, load_params

DEFAULT_OUT = Path(__file__).resolve().parent.parent / "generated"


def _load(path):
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always", ParameterWarning)
        params = load_params(path)
    for w in caught:
        print(f"warning: {w.message}", file=sys.stderr)
    return params


def _rel(path: Path) -> str:
    try:
        return str(Path(path).resolve().relative_to(Path.cwd()))
    except ValueError:
        return str(path)


def cmd_generate(args) -> int:
    from .codegen import generate

    params = _load(args.params)
    t0 = time.perf_counter()
    files = generate(params, args.out)
    dt = time.perf_counter() - t0
    print(f"generated {len(files)} files in {_rel(args.out)} from {params.source_name} "
          f"(sha256 {params.sha256[:12]}) in {dt:.2f} s")
    return 0


def cmd_check(args) -> int:
    from .codegen import check

    params = _load(args.params)
    result = check(params, args.out)
    if result.ok:
        print(f"{_rel(args.out)} is up to date with {params.source_name}")
        return 0
    for label, names in (("differs", result.differing), ("missing", result.missing),
                         ("not generated", result.extra)):
        for n in names:
            print(f"{_rel(Path(args.out) / n)}: {label}", file=sys.stderr)
    print(f"{_rel(args.out)} is stale: run `python -m modelgen generate"
          + (f" --params {args.params}" if args.params else "") + "`", file=sys.stderr)
    return 1


def cmd_info(args) -> int:
    from .codegen import operation_count, operation_count_exact
    from .model import build_model

    params = _load(args.params)
    model = build_model(params)
    print(f"{'function':24s} {'operations':>10s}  inputs -> outputs")
    for name, f in zip(model.GENERATED, model.generated_functions()):
        ins = ", ".join(f"{f.name_in(i)}[{f.size1_in(i)}x{f.size2_in(i)}]" for i in range(f.n_in()))
        outs = ", ".join(f"{f.name_out(i)}[{f.size1_out(i)}x{f.size2_out(i)}]"
                         for i in range(f.n_out()))
        approx = "" if operation_count_exact(f) else "~"
        print(f"{f.name():24s} {approx + str(operation_count(f)):>10s}  {ins} -> {outs}")
    return 0


def cmd_summary(args) -> int:
    """The main job of this stage: generate, compile, print the model summary."""
    from .codegen import generate
    from .compiled import CompiledModel, build_library

    params = _load(args.params)
    t0 = time.perf_counter()
    generate(params, args.out)
    t1 = time.perf_counter()
    lib = build_library(args.out)
    t2 = time.perf_counter()
    cm = CompiledModel(args.out, library=lib)
    print(f"parameters {params.source_name} (sha256 {params.sha256[:12]}), "
          f"leg energy: {params.leg_energy}")
    print(f"generated {_rel(args.out)} in {t1 - t0:.2f} s, compiled {lib.name} in {t2 - t1:.2f} s")
    print()
    print(f"{'function':22s} {'operations':>10s}  inputs -> outputs   (~: estimated)")
    for name, f in cm.functions.items():
        ins = ", ".join(f"{n}[{s[0]}x{s[1]}]" for n, s in f.inputs)
        outs = ", ".join(f"{n}[{s[0]}x{s[1]}]" for n, s in f.outputs)
        ops = ("" if f.operations_exact else "~") + str(f.operations)
        print(f"{name:22s} {ops:>10s}  {ins} -> {outs}")
    print()
    home = params.home_pose
    zeros = np.zeros(6)
    s = cm.leg_lengths(home)
    F = cm.fl_forces(home, zeros, zeros)
    qdd = cm.forward_dynamics(home, zeros, F)
    np.set_printoptions(precision=8, suppress=False, linewidth=120)
    print(f"home pose q = {home}")
    print(f"  leg lengths s (m)           = {s}")
    print(f"  gravity-holding forces F (N) = {F}")
    print(f"  forward dynamics under F    = {qdd}  (m/s^2, rad/s^2: should be ~0)")
    q, conv, iters, res = cm.fk_newton(s + 1e-3, home)
    print(f"  forward kinematics of s + 1 mm from home: {int(iters[0])} iterations, "
          f"converged={bool(conv[0])}, residual {res[0]:.2e} m")
    return 0


def cmd_bench(args) -> int:
    from .bench import run_benchmark

    return run_benchmark(_load(args.params), repeats=args.repeats)


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(prog="modelgen", description=__doc__)
    sub = ap.add_subparsers(dest="command", required=True)

    def add(name, fn, help, out=True):
        p = sub.add_parser(name, help=help)
        p.add_argument("--params", type=Path, default=None,
                       help=f"parameter file (default: the shipped {DEFAULT_PARAMS_PATH.name})")
        if out:
            p.add_argument("--out", type=Path, default=DEFAULT_OUT,
                           help="output folder (default: generated/)")
        p.set_defaults(fn=fn)
        return p

    add("generate", cmd_generate, "emit the C code and manifest")
    add("check", cmd_check, "fail if the output folder is not what the parameters produce")
    add("info", cmd_info, "print each function's operation count and sizes", out=False)
    add("summary", cmd_summary, "generate, compile and print a summary of the model")
    b = add("bench", cmd_bench, "measure generation, compile and per-call times", out=False)
    b.add_argument("--repeats", type=int, default=5, help="timing batches per function")
    args = ap.parse_args(argv)
    try:
        return args.fn(args)
    except ParameterError as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 2
    except FileNotFoundError as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 2


if __name__ == "__main__":
    raise SystemExit(main())
