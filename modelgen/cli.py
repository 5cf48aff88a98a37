"""Command line: ``python -m modelgen {generate,check,info,summary,bench,init,fmu}``.

Exit codes: 0 success, 1 ``check`` found stale files, 2 bad input (parameter
file, folder, option) or, for ``fmu``, no compiler or a failed compile, 4
``summary`` refused to overwrite another platform's code.
"""
from __future__ import annotations

import argparse
import json
import os
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

from . import contracts_emit, paths
from .cli_common import (command_warnings, display_path, load_command_params, positive_int,
                         progress_line, prog_name, start_command)
from .params import DEFAULT_PARAMS_PATH, ParameterError


def cmd_generate(args) -> int:
    from .codegen import generate

    params = load_command_params(args.params)
    t0 = time.perf_counter()
    progress_line(f"generating from {params.source_name}: the model, its derivatives, the exact "
                  "gains and tuning, the C (5-10 s) ...")
    files = generate(params, args.out)
    dt = time.perf_counter() - t0
    print(f"generated {len(files)} files in {display_path(args.out)} from {params.source_name} "
          f"(sha256 {params.sha256[:12]}) in {dt:.2f} s")
    if paths.CHECKOUT and contracts_emit.write_python_module(paths.CHECKOUT):
        print(f"generated {contracts_emit.PYTHON_MODULE.as_posix()} from modelgen/contracts/")
    return 0


def cmd_check(args) -> int:
    from .codegen import check

    params = load_command_params(args.params)
    progress_line(f"regenerating from {params.source_name} to compare (5-10 s) ...")
    result = check(params, args.out)
    module_stale = bool(paths.CHECKOUT) and contracts_emit.python_module_stale(paths.CHECKOUT)
    if module_stale:
        print(f"{contracts_emit.PYTHON_MODULE.as_posix()}: differs from modelgen/contracts/",
              file=sys.stderr)
    if result.ok and not module_stale:
        print(f"{display_path(args.out)} is up to date with {params.source_name}")
        return 0
    for label, names in (("differs", result.differing), ("missing", result.missing),
                         ("not generated", result.extra)):
        for n in names:
            print(f"{display_path(Path(args.out) / n)}: {label}", file=sys.stderr)
    print(f"{display_path(args.out)} is stale: run `python -m modelgen generate"
          + (f" --params {args.params}" if args.params else "") + "`", file=sys.stderr)
    return 1


def cmd_info(args) -> int:
    from .codegen import operation_count, operation_count_exact
    from .model import build_model

    params = load_command_params(args.params)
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
    """The main job of this stage: generate (when needed), print the model summary.

    The output folder is (re)generated only when it is missing or was made from
    these very parameters; a folder of another platform is never overwritten
    (that takes an explicit ``generate``).
    """
    from .codegen import check, generate, read_params_sha256
    from .model import build_model

    params = load_command_params(args.params)
    out = Path(args.out)
    t0 = time.perf_counter()
    present = read_params_sha256(out)
    if present is not None and present != params.sha256:
        print(f"error: {display_path(out)} holds the code of another parameter file (sha256 "
              f"{present[:12]}), not of {params.source_name} (sha256 {params.sha256[:12]}); "
              f"it is left as it is: run `python -m modelgen generate"
              f"{' --params ' + str(args.params) if args.params else ''} "
              f"--out {display_path(out)}` "
              "to replace it, or choose another --out", file=sys.stderr)
        return 4
    if present is None or not check(params, out).ok:
        generate(params, out)
        what = "generated"
    else:
        what = "up to date:"
    t1 = time.perf_counter()
    model = build_model(params)
    print(f"parameters {params.source_name} (sha256 {params.sha256[:12]}), "
          f"leg energy: {params.leg_energy}")
    print(f"{what} {display_path(out)} ({t1 - t0:.2f} s)")
    b, pwm = params.board, params.board.pwm_setting
    print(f"board: PWM {pwm.achieved_hz:.6g} Hz (requested {b.pwm_frequency:.6g}; divider "
          f"{pwm.divider}, counter maximum {pwm.counter_max}, {pwm.steps} steps of "
          f"{100 * pwm.resolution:.3g} %), loop {b.loop_rate:.6g} Hz, IMU {b.imu_source}, "
          f"E-stop {b.estop_pin or 'none'}")
    print()
    manifest = json.loads((out / "manifest.json").read_text())
    print(f"{'function':22s} {'operations':>10s}  inputs -> outputs   (~: estimated)")
    for f in manifest["functions"]:
        ins = ", ".join(f"{io['name']}[{io['shape'][0]}x{io['shape'][1]}]" for io in f["inputs"])
        outs = ", ".join(f"{io['name']}[{io['shape'][0]}x{io['shape'][1]}]" for io in f["outputs"])
        ops = ("" if f["operations_exact"] else "~") + str(f["operations"])
        print(f"{f['name']:22s} {ops:>10s}  {ins} -> {outs}")
    print()
    home = params.home_pose
    zeros = np.zeros(6)
    s = np.array(model.leg_lengths(home)).ravel()
    F = np.array(model.fl_forces(home, zeros, zeros)).ravel()
    qdd = np.array(model.forward_dynamics(home, zeros, F)).ravel()
    np.set_printoptions(precision=8, suppress=False, linewidth=120)
    print(f"home pose q = {home}   (symbolic model, CasADi)")
    print(f"  leg lengths s (m)           = {s}")
    print(f"  gravity-holding forces F (N) = {F}")
    print(f"  forward dynamics under F    = {qdd}  (m/s^2, rad/s^2: should be ~0)")
    q, conv, iters, res = (np.array(v).ravel() for v in model.fk_newton(s + 1e-3, home))
    print(f"  forward kinematics of s + 1 mm from home: {int(iters[0])} iterations, "
          f"converged={bool(conv[0])}, residual {res[0]:.2e} m")
    return 0


def cmd_bench(args) -> int:
    from .bench import run_benchmark

    return run_benchmark(load_command_params(args.params), repeats=args.repeats)


def cmd_fmu(args) -> int:
    from .cc import CompileError
    from .fmu_closed_loop import build_closed_loop_fmu
    from .fmu_export import FmuError, build_plant_fmu

    params = load_command_params(args.params)
    build, name = ((build_closed_loop_fmu, "stewart_closed_loop.fmu") if args.closed_loop
                   else (build_plant_fmu, "stewart_plant.fmu"))
    out = args.out if args.out is not None else paths.out_root() / name
    t0 = time.perf_counter()
    try:
        build(params, args.generated, out,
              progress=lambda line: print(line, file=sys.stderr, flush=True))
    except (FmuError, CompileError) as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 2
    print(f"wrote {display_path(out)} (FMI 2.0 co-simulation, sample time "
          f"{params.sample_time:g} s) in {time.perf_counter() - t0:.1f} s")
    return 0


def cmd_init(args) -> int:
    """A commented copy of the shipped defaults at ``args.file``, never over a file."""

    target = Path(args.file)
    if target.is_dir():
        print(f"error: {target} is a folder: give the new parameter file's name "
              f"(e.g. {target / 'my_platform.toml'})", file=sys.stderr)
        return 2
    if target.exists() or target.is_symlink():
        print(f"error: {target} exists: modelgen init writes a new file only (remove it, or "
              "give another name)", file=sys.stderr)
        return 2
    if target.suffix != ".toml":
        print(f"error: {target}: a parameter file's name ends in .toml", file=sys.stderr)
        return 2
    if not target.parent.is_dir():
        print(f"error: {target.parent} is not a folder", file=sys.stderr)
        return 2
    text = DEFAULT_PARAMS_PATH.read_text()
    fd, tmp = tempfile.mkstemp(prefix=f".{target.name}.", suffix=".part", dir=target.parent)
    try:
        with os.fdopen(fd, "w") as handle:
            handle.write(text)
        umask = os.umask(0)
        os.umask(umask)
        os.chmod(tmp, 0o666 & ~umask)
        os.link(tmp, target)              # fails if the name appeared meanwhile: never over a file
    except FileExistsError:
        print(f"error: {target} exists: modelgen init writes a new file only", file=sys.stderr)
        return 2
    finally:
        Path(tmp).unlink(missing_ok=True)
    print(f"wrote {display_path(target)}: the default platform's parameters, each commented; "
          f"edit them, then `python -m modelgen generate --params {display_path(target)} "
          "--out DIR`")
    return 0


def build_parser() -> argparse.ArgumentParser:
    """The command line's parser (docs/reference/cli.md's synopses are tested against it)."""
    ap = argparse.ArgumentParser(prog=prog_name("modelgen"), description=__doc__,
                                 formatter_class=argparse.RawDescriptionHelpFormatter)
    sub = ap.add_subparsers(dest="command", required=True)

    def add(name, fn, help, out=True):
        p = sub.add_parser(name, help=help)
        p.add_argument("--params", type=Path, default=None,
                       help=f"parameter file (default: the shipped {DEFAULT_PARAMS_PATH.name})")
        if out:
            p.add_argument("--out", type=Path, default=paths.generate_out(),
                           help="output folder (default: generated/ of the checkout, or of "
                                "the current directory when installed)")
        p.set_defaults(fn=fn)
        return p

    add("generate", cmd_generate, "emit the C code and manifest")
    add("check", cmd_check, "fail if the output folder is not what the parameters produce")
    add("info", cmd_info, "print each function's operation count and sizes", out=False)
    add("summary", cmd_summary, "generate when needed (never over another platform) and print the model summary")
    b = add("bench", cmd_bench, "measure generation, compile and per-call times", out=False)
    b.add_argument("--repeats", type=positive_int, default=5, help="timing batches per function")
    i = sub.add_parser("init", help="write a commented copy of the default parameter file")
    i.add_argument("file", type=Path, help="the new parameter file (.toml; never overwritten)")
    i.set_defaults(fn=cmd_init)
    f = add("fmu", cmd_fmu, "build an FMI 2.0 co-simulation FMU of the plant (or the closed loop)", out=False)
    f.add_argument("--generated", type=Path, default=paths.default_generated(),
                   help="the generated code to build it from (default: generated/)")
    f.add_argument("--closed-loop", action="store_true",
                   help="the closed loop instead: the plant and the C controller, the "
                        "reference as its inputs (docs/guides/fmu.md)")
    f.add_argument("--out", type=Path, default=None,
                   help="the FMU's file (default: out/stewart_plant.fmu, with --closed-loop "
                        "out/stewart_closed_loop.fmu)")
    return ap


def main(argv=None) -> int:
    start_command()             # warnings once per command, also when called in-process
    try:
        return _run(build_parser().parse_args(argv))
    except KeyboardInterrupt:   # Ctrl-C, at any moment: one line, no traceback
        print("interrupted: the command stopped (Ctrl-C)", file=sys.stderr)
        return 130


def _run(args) -> int:
    from .codegen import GenerationError
    from .exact import ExactError
    try:
        with command_warnings():
            return args.fn(args)
    except (ParameterError, GenerationError) as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 2
    except ExactError as exc:
        print(f"error: the controller's LQR and EKF design failed for this parameter file "
              f"({exc}): a mass, inertia, weight or noise in it is far from what the "
              "design can work with", file=sys.stderr)
        return 2
    except OSError as exc:
        print(f"error: {exc.filename or ''}: {exc.strerror or exc}", file=sys.stderr)
        return 2


if __name__ == "__main__":
    raise SystemExit(main())
