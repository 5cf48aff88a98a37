"""Command line: ``python -m runtime_py sim step|dancing|FILE.csv``, ``replay LOG``,
``analyze``, ``bench``, ``bench-c``, ``study faults|mismatch``, ``mc``, and the
board program's ``board-sil`` and ``board-bench``.

Exit codes: 0 success, 1 ``replay`` failed its tolerance (``mc consistency``:
outside its bands), 2 bad input (parameter file, folder, log, option), 3 the
simulation stopped (``mc``: a run raised), 130 ``mc`` interrupted.
"""
from __future__ import annotations

import argparse
import json
import math
import sys
from pathlib import Path

import numpy as np

from modelgen import paths
from modelgen.cli_common import (display_path, load_command_params, positive_int, prog_name,
                                 start_command)
from modelgen.params import ParameterError

from runtime_py.cli_common import UsageError


def _compiled(params, generated: Path):
    """The compiled model of ``generated``, refusing a folder made from other parameters."""
    from runtime_py.native.compiled import (
        CompiledModel, GeneratedError, ProvenanceError, read_manifest,
    )

    generated = Path(generated)
    if not generated.is_dir():
        raise UsageError(f"{generated}: not a folder of generated code "
                         "(run `python -m modelgen generate --out FOLDER`)")
    try:
        read_manifest(generated)
        cm = CompiledModel(generated)
        cm.check_params(params)
    except (GeneratedError, ProvenanceError) as exc:
        raise UsageError(str(exc)) from None
    return cm


def _output_folder(path: Path) -> Path:
    """An output folder that can be written (made when the run writes): refused
    if it is an existing file."""
    if path.exists() and not path.is_dir():
        raise UsageError(f"{path}: exists and is not a folder (--out names the output folder)")
    return path


def _write_run(result, params, out: Path, plots: bool, m: dict | None, json_path) -> list[Path]:
    from runtime_py.report.output import write_plots, write_timeseries

    out.mkdir(parents=True, exist_ok=True)
    written = [write_timeseries(result, out / "timeseries.csv", params)]
    if plots:
        written += write_plots(result, params, out)
    if json_path and m is not None:
        json_path.parent.mkdir(parents=True, exist_ok=True)
        json_path.write_text(json.dumps(m, indent=2, sort_keys=True) + "\n")
        written.append(json_path)
    return written


def _fault_schedule(args, ref, params):
    """The ``--fault`` specs as a schedule over the run (None without any)."""
    from runtime_py.sim.faults import schedule
    try:
        return schedule(args.fault, ref.t.size, params.sample_time)
    except ValueError as exc:
        raise UsageError(f"--fault: {exc}") from None


def _plant(args, ref, params, actuators: str = "ideal", compiled=None):
    """The truth of a run: None for the generated model of the controller's
    own parameters (the loop's default), a MuJoCo model (``--plant mujoco``),
    or the generated model of ``--plant-params`` (with ``--plant mujoco``: the
    MuJoCo model of those parameters; with ``--loop c``: the parametric plant
    of ``compiled`` with those parameters)."""
    if args.plant == "mujoco":
        truth = load_command_params(args.plant_params) if args.plant_params is not None else params
        try:
            from runtime_py.sim.plant_mujoco import MujocoPlant
            return MujocoPlant(truth, ref.xi0)
        except (ImportError, ValueError) as exc:
            raise UsageError(str(exc)) from None
    if args.plant_params is None:
        return None
    if args.loop == "c":      # the parametric plant: nothing generated, nothing compiled
        from runtime_py.sim.plants import ParametricPlant
        try:
            return ParametricPlant.from_params(compiled, load_command_params(args.plant_params),
                                               ref.xi0, params, str(args.plant_params),
                                               driven=actuators == "p16")
        except ValueError as exc:
            raise UsageError(f"--plant-params {args.plant_params}: {exc} (--loop c perturbs "
                             "the physical parameters only)") from None
    from runtime_py.sim.plants import mismatched_plant
    try:
        return mismatched_plant(load_command_params(args.plant_params), str(args.plant_params),
                                ref.xi0, params, driven=actuators == "p16")
    except ValueError as exc:
        raise UsageError(f"--plant-params: {exc}") from None


def _loop_options(args) -> str:
    """The controller of the run; the options ``--loop c`` cannot have refused,
    one line each (exit 2)."""
    if args.loop == "python":
        return args.controller or "python"
    for given, why in ((args.controller == "python", "--controller python"),
                       (args.backend == "casadi", "--backend casadi"),
                       (args.plant == "mujoco", "--plant mujoco"),
                       (args.fl_at_true_state, "--fl-at-true-state")):
        if given:
            raise UsageError(f"--loop c runs the C controller on the compiled generated plant: "
                             f"{why} is for --loop python")
    return "c"


def cmd_sim(args) -> int:
    from runtime_py.sim import scenarios
    from runtime_py.report.output import format_metrics, metrics
    from runtime_py.native.c_build import BuildError
    from runtime_py.sim.c_loop import CLoopError
    from runtime_py.sim.loop import (
        CasadiBackend, CompiledBackend, SimOptions, SimulationError, simulate,
    )
    from modelgen.model import build_model

    if args.no_noise and args.noise_scale not in (None, 0.0):
        print("error: --no-noise is --noise-scale 0; give one of them", file=sys.stderr)
        return 2
    noise_scale = 0.0 if args.no_noise else (1.0 if args.noise_scale is None else args.noise_scale)
    params = load_command_params(args.params)
    name = args.scenario if args.scenario in scenarios.SCENARIOS else Path(args.scenario).stem
    out = _output_folder(args.out or paths.out_root() / (name + ("-paper" if args.paper else "")))
    if args.json and args.json.is_dir():
        raise UsageError(f"{args.json}: is a folder (--json names the metrics file)")
    try:
        ref = scenarios.load(args.scenario, params.sample_time, params=params)
    except scenarios.TrajectoryError as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 2
    compiled = _compiled(params, args.generated)
    # the symbolic model (a second of CasADi) only for the backend that runs it
    backend = CasadiBackend(build_model(params), args.generated) if args.backend == "casadi" \
        else CompiledBackend(compiled)
    actuators = args.actuators or params.drive.model
    if actuators != "ideal" and args.plant != "generated":
        raise UsageError("--actuators p16 runs on the generated model (MuJoCo has no drive "
                         "model): --plant mujoco is for ideal legs")
    controller = _loop_options(args)
    opts = SimOptions(paper=args.paper, seed=args.seed, noise_scale=noise_scale,
                      velocity_reference=args.velocity_reference,
                      fl_at_true_state=args.fl_at_true_state, progress=sys.stderr.isatty(),
                      controller=controller, actuators=actuators, drive=args.drive,
                      loop=args.loop)
    faults = _fault_schedule(args, ref, params)
    plant = _plant(args, ref, params, actuators, compiled)
    try:
        result = simulate(ref, params, backend, opts, plant=plant, faults=faults)
    except SimulationError as exc:
        print(f"error: {exc}", file=sys.stderr)
        if exc.result is not None:
            m = metrics(exc.result, params)
            m["stopped"] = str(exc)
            written = _write_run(exc.result, params, out, not args.no_plots, m, args.json)
            print(f"the {exc.result.t.size} samples before the stop (t = 0 to "
                  f"{exc.result.t[-1]:.2f} s) are in "
                  + ", ".join(display_path(p) for p in written), file=sys.stderr)
        return 3
    except (ValueError, BuildError, CLoopError) as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 3
    m = metrics(result, params)
    print(format_metrics(m))
    written = _write_run(result, params, out, not args.no_plots, m, args.json)
    print()
    print("wrote " + ", ".join(display_path(p) for p in written))
    return 0


def cmd_bench(args) -> int:
    from runtime_py.bench.realtime import run_benchmark

    params = load_command_params(args.params)
    return run_benchmark(params, _compiled(params, args.generated), repeats=args.repeats)


def cmd_bench_loop(args) -> int:
    from modelgen.model import build_model
    from runtime_py.bench.c_loop import run_benchmark

    params = load_command_params(args.params)
    return run_benchmark(params, _compiled(params, args.generated), build_model(params),
                         repeats=args.repeats)


def cmd_bench_c(args) -> int:
    from runtime_py.bench.c_step import print_arm_profile, run_benchmark

    params = load_command_params(args.params)
    if args.arm_profile:
        return print_arm_profile(_compiled(params, args.generated))
    return run_benchmark(params, _compiled(params, args.generated))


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
    import re
    import subprocess
    from runtime_py.native.c_build import BuildError, build
    from runtime_py.report.output import read_timeseries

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
    _compiled(params, args.generated)            # refuses generated/ of other parameters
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


def cmd_study(args) -> int:
    """``study faults|mismatch|drive``: one table row per fault, plant variant, or
    law and drive stage on P16 legs."""
    from runtime_py.sim import scenarios
    from runtime_py.studies import tables as study
    from runtime_py.sim.loop import CompiledBackend, SimOptions

    if args.seed < 0:
        raise UsageError(f"--seed must be >= 0, not {args.seed}")
    if args.duration is not None and not args.duration > 0:
        raise UsageError(f"--duration must be > 0 s, not {args.duration:g}")
    if args.which == "lab":
        return _study_lab(args)
    if args.which == "stuck":
        return _study_stuck(args)
    params = load_command_params(args.params)
    backend = CompiledBackend(_compiled(params, args.generated))
    ref = scenarios.load(args.scenario or "step", params.sample_time, params=params)
    try:
        ref = study.truncate(ref, args.duration, params.sample_time)
    except ValueError as exc:
        raise UsageError(str(exc)) from None
    args.controller = args.controller or "python"
    opts = SimOptions(seed=args.seed, controller=args.controller)
    if args.which == "faults":
        rows, columns = study.study_faults(ref, params, backend, opts), study.FAULT_COLUMNS
    elif args.which == "drive":
        rows, columns = study.study_drive(ref, params, backend, opts), study.DRIVE_COLUMNS
    else:
        rows, columns = study.study_mismatch(ref, params, backend, opts), study.MISMATCH_COLUMNS
    print(f"study {args.which}: {ref.name}, {ref.t[-1] - ref.t[0]:g} s, {args.controller} "
          f"controller, seed {args.seed}; r_t = {study.R_T}")
    print(study.table(rows, columns, args.markdown))
    return 0


def _study_lab(args) -> int:
    """``study lab``: :mod:`runtime_py.studies.lab`'s cases, one row each."""
    from runtime_py.studies import tables as study
    from runtime_py.studies import lab
    from runtime_py.sim.loop import CompiledBackend

    for option in ("scenario", "controller"):
        if getattr(args, option) is not None:
            raise UsageError(f"study lab: --{option} does not apply (each case names its "
                             "scenario; the cases run the C controller)")
    params = load_command_params(args.params)
    backend = CompiledBackend(_compiled(params, args.generated))
    rows = lab.study_lab(params, backend, seed=args.seed, duration=args.duration)
    rows += lab.study_sweeps(params, backend, seed=args.seed, duration=args.duration)
    span = "" if args.duration is None else f", the first {args.duration:g} s of each scenario"
    print(f"study lab: C controller, seed {args.seed}{span}; r_t = {study.R_T}")
    print(study.table(rows, lab.LAB_COLUMNS, args.markdown))
    print(lab.summary(rows))
    return 0


def _study_stuck(args) -> int:
    """``study stuck``: :mod:`runtime_py.studies.stuck`'s cases, one row each."""
    from runtime_py.studies import tables as study
    from runtime_py.studies import stuck
    from runtime_py.sim.loop import CompiledBackend
    from runtime_py.reference.channel_health import OBSERVABLE_STD_GROWTH as STD_GROWTH

    for option in ("scenario", "controller", "duration"):
        if getattr(args, option) is not None:
            raise UsageError(f"study stuck: --{option} does not apply (each case names its "
                             "scenario and runs whole in the C loop)")
    params = load_command_params(args.params)
    backend = CompiledBackend(_compiled(params, args.generated))
    print(f"study stuck: C loop, seed {args.seed}; times after the fault's start")
    print(study.table(stuck.study_stuck(params, backend, seed=args.seed), stuck.COLUMNS,
                      args.markdown))
    print(f"\nthe pose without some channels, at home (observable: every pose std at most "
          f"{STD_GROWTH:g} times the one of all twelve)")
    print(study.table(stuck.observability_rows(backend), stuck.OBSERVABILITY_COLUMNS,
                      args.markdown))
    return 0


def cmd_legs(args) -> int:
    """Leg speeds and forces a scenario demands, from the reference and from the loop,
    and which P16 gear ratio can deliver them."""
    from runtime_py.sim import scenarios
    from runtime_py.studies.legs import (
        has_jumps, reference_demand, run_demand, summary, variants, verdict_text,
    )
    from runtime_py.sim.loop import CompiledBackend, SimOptions, SimulationError, simulate

    params = load_command_params(args.params)
    compiled = _compiled(params, args.generated)
    try:
        ref = scenarios.load(args.scenario, params.sample_time, params=params)
    except scenarios.TrajectoryError as exc:
        raise UsageError(str(exc)) from None
    ref_demand = reference_demand(ref, compiled)
    from_ref = summary(ref_demand)
    try:
        res = simulate(ref, params, CompiledBackend(compiled), SimOptions(seed=0))
    except SimulationError as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 3
    run_dem = run_demand(res, compiled)
    from_run = summary(run_dem)
    print(f"leg demand of '{ref.name}' ({ref.t[-1]:g} s; all six legs, all samples)")
    print(f"{'':34s}{'peak |speed|':>14s}{'RMS |speed|':>13s}{'peak |F|':>10s}{'RMS |F|':>9s}")
    for label, d in (("reference (exact linearization)", from_ref),
                     ("closed loop (default mode, seed 0)", from_run)):
        print(f"{label:34s}{d['peak_speed'] * 1e3:11.1f} mm/s{d['rms_speed'] * 1e3:8.1f} mm/s"
              f"{d['peak_force']:8.2f} N{d['rms_force']:7.2f} N")
    print(f"largest stroke used by one leg along the reference: {from_ref['stroke'] * 1e3:.1f} mm"
          " (a step in the reference is a jump: its speed shows in the closed loop only)")
    print(f"peak |leg acceleration|: reference {from_ref['peak_accel']:.3f} m/s^2, closed loop "
          f"{from_run['peak_accel']:.3f} m/s^2 (of the plant under the commanded forces)")
    jumps = has_jumps(ref_demand, params.sample_time)
    rows = variants(params.drive, {"reference": ref_demand, "loop": run_dem})
    print("P16 variants at full duty (same motor and screw, 12 V through the L298N: the drive\n"
          "model's force-speed line) against every sample of every leg: |F| + eta_d m_r |s_ddot|\n"
          "at its |speed|. Can it? demanded / available speed at the worst sample (F .. x stall:\n"
          "a force beyond the stall force while moving)")
    print(f"{'gear':6s}{'no-load speed':>14s}{'stall force':>13s}{'m_r':>10s}"
          f"{'F at peak speed: ref, loop':>29s}   {'reference':12s}closed loop")

    def at_peak(v):
        return f"{v['force_at_peak_speed']:.1f} N" if v["force_at_peak_speed"] >= 0 else "too fast"
    for row in rows:
        r, lp = row["reference"], row["loop"]
        print(f"{row['gear_ratio']:>3d}:1 {r['no_load_speed'] * 1e3:9.1f} mm/s{r['stall_force']:11.1f} N"
              f"{r['reflected_inertia']:7.0f} kg{at_peak(r):>16s}, {at_peak(lp):>10s}   "
              f"{verdict_text(None if jumps else r):12s}{verdict_text(lp)}")
    for name, label in (("reference", "the reference"), ("loop", "the closed loop")):
        if name == "reference" and jumps:
            print("feasible for the reference: not a question (its legs jump; the closed loop "
                  "shows what the jumps cost)")
            continue
        ok = [f"{row['gear_ratio']}:1" for row in rows if row[name]["feasible"]]
        if ok:
            print(f"feasible for {label}: {', '.join(ok)}")
        else:
            best = min(rows, key=lambda row: (row[name]["ratio"], row[name]["stall_ratio"]))
            how = (f"{best[name]['ratio']:.2f}x too slow" if math.isfinite(best[name]["ratio"])
                   else f"its force {best[name]['stall_ratio']:.1f}x its stall force")
            print(f"feasible for {label}: none (closest {best['gear_ratio']}:1, {how})")
    return 0


def cmd_analyze(args) -> int:
    from modelgen.control_design import hover_linearization, lqr_gain
    from modelgen.model import build_model
    from runtime_py.studies.analysis import (
        closed_loop_spectral_radius, paper_dancing_readings, paper_stability_thresholds,
    )

    params = load_command_params(args.params)
    compiled = _compiled(params, args.generated)
    model = build_model(params)
    a = hover_linearization(params, model)
    print("geometric stiffness at the home pose under the holding forces, diag dqdd/dq (1/s^2):")
    print("  " + "  ".join(f"{n} {v:+.2f}" for n, v in zip(("x", "y", "z", "phi", "theta", "psi"),
                                                         np.diag(a[6:, :6]))))
    for paper in (True, False):
        kp = np.diag(lqr_gain(params, paper=paper)[:, :6])
        rho = closed_loop_spectral_radius(params, compiled, paper, model)
        print(f"{'paper' if paper else 'default'} loop: Kp = {np.array2string(kp, precision=3)}; "
              f"closed loop at hover, spectral radius {rho:.6f} "
              f"({'UNSTABLE' if rho > 1 else 'stable'})")
    th = paper_stability_thresholds(params, compiled)
    print("the paper's loop at hover becomes stable, one change at a time, if:")
    print(f"  EKF measurement noise R on the leg lengths < {th['R_legs']:.2f} m^2 (paper 10)")
    print(f"  EKF process noise Q on the velocities > {th['Q_velocities']:.2f} (paper 5)")
    print(f"  the geometric stiffness were < {th['stiffness_scale']:.3f} x this platform's")
    print("paper's loop on 'dancing', no noise, exact linearization, e_t at t = 20 s:")
    for reading, value in paper_dancing_readings(params).items():
        print(f"  {reading:52s} {value:.5f}")
    return 0


def cmd_board_sil(args) -> int:
    """The board program's sim backend against the Python loop, same noise."""
    from runtime_py.native.c_build import BuildError
    from runtime_py.sim import scenarios
    from runtime_py.studies import sil

    params = load_command_params(args.params)
    compiled = _compiled(params, args.generated)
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
    _compiled(params, args.generated)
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


def _add_board_parsers(sub):
    bs = sub.add_parser("board-sil", help="the board program's sim backend against the Python "
                                          "loop, on the same noise")
    bs.add_argument("scenario", help="step, dancing, or a CSV file")
    bs.add_argument("--actuators", choices=("ideal", "p16"), default=None,
                    help="the legs (default: the parameter file's actuators.model)")
    bs.add_argument("--drive", choices=("static", "feedforward", "governed", "servo"),
                    default="servo", help="the drive stage on P16 legs (default servo)")
    bs.add_argument("--seed", type=int, default=0, help="sensor noise seed (default 0)")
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


def _add_fault_options(s, plant: bool = True) -> None:
    """``sim``'s options of issue 9: faults and a plant of other parameters."""
    from runtime_py.sim.faults import help_text
    s.add_argument("--fault", action="append", default=[], metavar="SPEC",
                   help="inject a fault (repeatable): NAME[,t=S][,d=S][,leg=1-6][,channel=CH]"
                        "[,value=X]; " + help_text())
    if not plant:
        return
    s.add_argument("--plant-params", type=Path, default=None, metavar="FILE",
                   help="the true platform generated from this parameter file (the controller "
                        "keeps --params/--generated)")


def _add_study_parser(sub):
    st = sub.add_parser("study", help="robustness tables: each fault of a list, plants of "
                                      "perturbed parameters, or a real lab's first-day faults "
                                      "against the figures set for them (lab)")
    st.add_argument("which", choices=("faults", "mismatch", "drive", "lab", "stuck"))
    st.add_argument("--scenario", choices=("step", "dancing"), default=None,
                    help="default step (not with lab: its cases name their scenarios)")
    st.add_argument("--controller", choices=("python", "c"), default=None,
                    help="default python (not with lab: it runs the C controller)")
    st.add_argument("--markdown", action="store_true", help="print a Markdown table")
    st.add_argument("--duration", type=float, default=None, metavar="S",
                    help="only the first S seconds of the scenario")
    st.add_argument("--seed", type=int, default=0, help="sensor noise seed (default 0)")
    return st


# ---- issue 13, section 3: Monte Carlo studies (runtime_py/studies) --------------
def cmd_mc(args) -> int:
    """``mc SCENARIO|consistency --runs N``: many runs, written as they end (studies.mc)."""
    from runtime_py.studies import mc
    from runtime_py.studies.store import StoreError
    from runtime_py.studies.variants import VaryError, check_varies, parse_vary

    params = load_command_params(args.params)
    _compiled(params, args.generated)      # refuses code of other parameters; compiles it once
    consistency = args.scenario == "consistency"
    loop = args.loop or ("python" if consistency else "c")
    controller = args.controller or ("c" if loop == "c" else "python")
    if controller == "c" and consistency:
        raise UsageError("mc consistency needs the filter's innovations, which only the Python "
                         "controller exposes: use --controller python")
    if loop == "c" and consistency:
        raise UsageError("mc consistency runs the Python loop (the filter's covariance and "
                         "innovations each sample): use --loop python")
    if loop == "c" and controller != "c":
        raise UsageError("--loop c runs the C controller: drop --controller python or use "
                         "--loop python")
    try:
        varies = [parse_vary(v) for v in args.vary]
        check_varies(varies, params)
        study = mc.Study(args.scenario, args.runs, params, args.params, args.generated,
                         args.out or paths.out_root() / f"mc-{Path(args.scenario).stem}",
                         seed=args.seed, varies=varies, faults=args.fault,
                         controller=controller, loop=loop, paper=args.paper,
                         duration=args.duration,
                         workers=args.workers or mc.default_workers(), dask=args.dask,
                         plots=not args.no_plots, progress=sys.stderr.isatty())
        _check_mc_run(study)
        return mc.run_study(study)
    except (VaryError, StoreError, mc.StudyInputError) as exc:
        raise UsageError(str(exc)) from None
    except mc.RunError as exc:
        print(f"error: {exc}; the finished runs are kept (the same command resumes)",
              file=sys.stderr)
        return 3


def _check_mc_run(study) -> None:
    """The scenario, duration and faults, checked here rather than in every worker."""
    from runtime_py.sim import scenarios
    from runtime_py.studies import tables as robustness
    from runtime_py.studies.mc import StudyInputError

    dt = study.params.sample_time
    try:
        ref = robustness.truncate(scenarios.load(study.reference_name, dt, params=study.params),
                                  study.duration, dt)
    except (scenarios.TrajectoryError, ValueError, OSError) as exc:
        raise StudyInputError(str(exc)) from None
    try:
        from runtime_py.sim.faults import schedule
        schedule(study.faults, ref.t.size, dt)
    except ValueError as exc:
        raise StudyInputError(f"--fault: {exc}") from None


def _add_mc_parser(sub):
    mcp = sub.add_parser("mc", help="Monte Carlo study: many runs with their own seeds, "
                                    "perturbed plants and faults; or the EKF consistency study")
    mcp.add_argument("scenario", help="step, dancing, a CSV file, or consistency (the EKF's "
                                      "NEES and NIS on step)")
    mcp.add_argument("--runs", type=positive_int, default=50, help="number of runs (default 50)")
    mcp.add_argument("--vary", action="append", default=[], metavar="KEY=SPREAD",
                     help="perturb the plant's parameter KEY (table.key of the parameter file) "
                          "uniformly within +-SPREAD relative, per run (repeatable)")
    _add_fault_options(mcp, plant=False)
    where = mcp.add_mutually_exclusive_group()
    where.add_argument("--workers", type=positive_int, default=None, metavar="K",
                       help="local worker processes (default: the CPU count; 1: this process)")
    where.add_argument("--dask", default=None, metavar="ADDRESS",
                       help="run on the Dask scheduler at ADDRESS (e.g. tcp://host:8786)")
    mcp.add_argument("--out", type=Path, default=None,
                     help="the study's folder (default out/mc-<scenario>); the same command on "
                          "it resumes the study")
    mcp.add_argument("--seed", type=int, default=0, help="the study's seed (default 0)")
    mcp.add_argument("--duration", type=float, default=None, metavar="S",
                     help="only the first S seconds of the scenario")
    mcp.add_argument("--loop", choices=("python", "c"), default=None,
                     help="the closed loop: c (the default; one C call per run, the C "
                          "controller) or python (the default of consistency)")
    mcp.add_argument("--controller", choices=("python", "c"), default=None,
                     help="the controller of --loop python (default python)")
    mcp.add_argument("--paper", action="store_true", help="the paper's loop (as sim --paper)")
    mcp.add_argument("--no-plots", action="store_true", help="write no histograms or plots")
    return mcp


# ---- issue 10, section 4: identifying a leg's drive from a bench log ---------
def cmd_excite(args) -> int:
    """Write a duty profile for one leg on the bench (``t,duty`` CSV), or with
    ``--kinematic`` the pose trajectory of a kinematic calibration."""
    from modelgen import __version__
    from runtime_py.identify.fit import LogError, excitation, write_excitation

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
    import hashlib
    from runtime_py.identify.fit import (
        LogError, format_result, fragment_text, identify, plot_format, read_log, write_fragment,
        write_plot,
    )

    params = load_command_params(args.params)
    try:
        t, duty, y, _ = read_log(args.log)
        sha = hashlib.sha256(Path(args.log).read_bytes()).hexdigest()
        out = args.out or args.log.with_name(args.log.stem + "-actuators.toml")
        if out.is_dir():
            raise LogError(f"{out}: is a folder (--out names the TOML fragment)")
        if args.plot:
            plot_format(args.plot)
        result = identify(t, duty, y, params, leg=args.leg, f_load=args.load)
        print(f"identify: leg {args.leg}, {display_path(args.log)} ({t.size} samples), load "
              f"{args.load:g} N, parameters {params.source_name}")
        print(format_result(result))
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


#: the identification commands (dispatched by main)
IDENTIFY_COMMANDS = {"excite": cmd_excite, "identify": cmd_identify, "calibrate": cmd_calibrate}


def _add_identify_parsers(sub) -> None:
    """``excite`` and ``identify`` (issue 10, section 4)."""
    from runtime_py.identify.fit import EXCITATION_KINDS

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
    ex.add_argument("--seed", type=int, default=0, help="--kinematic: the poses' seed (default 0)")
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
# ---- end of issue 10, section 4 ------------------------------------------------


# ---- issue 12, section 2: the animation and the operator HMI -----------------------
def cmd_animate(args) -> int:
    from runtime_py.pc.animate import animate
    from runtime_py.report.output import read_timeseries

    params = load_command_params(args.params)
    if args.fps < 1:
        raise UsageError(f"--fps must be >= 1, not {args.fps}")
    if args.stride is not None and args.stride < 1:
        raise UsageError(f"--stride must be >= 1, not {args.stride}")
    out = args.out or args.log.with_name(args.log.stem + ".gif")
    try:
        prov = read_timeseries(args.log)["provenance"] or {}
        if prov.get("params_sha256") not in (None, params.sha256):
            print(f"warning: {args.log.name} was made with parameters {prov['params_sha256'][:12]}, "
                  f"drawn with {params.sha256[:12]} (give --params)", file=sys.stderr)
        path, n = animate(args.log, out, params, fps=args.fps, stride=args.stride)
    except ValueError as exc:
        raise UsageError(str(exc)) from None
    print(f"wrote {path} ({n} frames at {args.fps} fps)")
    return 0


def cmd_keygen(args) -> int:
    """``keygen [FILE]``: a new link key (docs/link.md, "Keys")."""
    from runtime_py.pc import link_auth
    path = args.file or link_auth.default_key_path()
    try:
        written = link_auth.write_key(path, force=args.force)
    except link_auth.KeyError_ as exc:
        raise UsageError(str(exc)) from None
    print(f"wrote the link key {written} (mode 600): copy it to the board's configuration "
          f"folder (docs/link.md, \"Keys\") and to every PC that commands the board")
    return 0


def cmd_deploy(args) -> int:
    """``deploy --host HOST``: the board program onto a myRIO over SSH (runtime_py/pc/deploy.py)."""
    from runtime_py.pc import deploy
    if not 1 <= args.port <= 65535:
        raise UsageError(f"--port {args.port}: not a TCP port (1-65535)")
    if args.timeout <= 0:
        raise UsageError(f"--timeout {args.timeout:g}: must be > 0 s")
    params = load_command_params(args.params)
    try:
        return deploy.main(args, params.sha256)
    except deploy.InputError as exc:
        raise UsageError(str(exc)) from None


def cmd_hmi(args) -> int:
    if args.sim:
        raise UsageError("--sim was removed: the page runs on the board program's host build "
                         "(--sil, the default)")
    from runtime_py.pc.hmi.server import main as hmi_main
    return hmi_main(args)


def _add_pc_parsers(sub) -> None:
    an = sub.add_parser("animate", help="a timeseries.csv as a 3D animation (GIF, MP4 with "
                                        "ffmpeg) with the pose error and leg forces")
    an.add_argument("log", type=Path, help="a timeseries.csv (sim, board-sil or board log)")
    an.add_argument("--out", type=Path, default=None,
                    help="the animation, .gif or .mp4 (default <LOG>.gif beside the log)")
    an.add_argument("--fps", type=int, default=20, help="frames per second (default 20)")
    an.add_argument("--stride", type=int, default=None, metavar="K",
                    help="samples per frame (default: real time at --fps)")
    an.add_argument("--params", type=Path, default=None,
                    help="parameter file (default: the shipped one)")
    kg = sub.add_parser("keygen", help="a new key for the authenticated link (a file, mode 600)")
    kg.add_argument("file", nargs="?", type=Path, default=None,
                    help="where (default: ~/.config/stewart/link.key, or $XDG_CONFIG_HOME's)")
    kg.add_argument("--force", action="store_true", help="replace an existing key file")
    from runtime_py.pc.deploy import DEFAULT_BITFILE, DEFAULT_BOARD_ARGS
    dp = sub.add_parser("deploy", help="the board program, its key and its start at boot onto a "
                                       "myRIO over SSH, then its self-test (docs/first-power-up.md)")
    dp.add_argument("--host", required=True, help="the board's name or address")
    dp.add_argument("--user", default="admin", help="the SSH user (default admin, NI Linux "
                                                    "Real-Time's administrator)")
    dp.add_argument("--port", type=int, default=22, help="the SSH port (default 22)")
    dp.add_argument("--identity", type=Path, default=None, metavar="FILE",
                    help="the SSH private key (default: your SSH agent and ~/.ssh's keys)")
    dp.add_argument("--known-hosts", type=Path, default=None, metavar="FILE",
                    help="the known hosts file (default ~/.ssh/known_hosts): an unknown host "
                         "key is refused")
    dp.add_argument("--program", type=Path,
                    default=paths.build_root() / "runtime_c" / "myrio-board" / "board" / "stewart_board",
                    help="the board program, built for the myRIO with NI's sources "
                         "(default build/runtime_c/myrio-board/board/stewart_board)")
    dp.add_argument("--library", type=Path,
                    default=paths.build_root() / "runtime_c" / "myrio" / "libstewart_controller.so",
                    help="the controller library for LabVIEW or C callers (default: make run's "
                         "myRIO build)")
    dp.add_argument("--no-library", action="store_true", help="do not copy the library")
    dp.add_argument("--key", type=Path, default=None,
                    help="the link key (default ~/.config/stewart/link.key; runtime_py keygen)")
    dp.add_argument("--dir", default="/home/admin/stewart",
                    help="the board's folder for the program and library (default /home/admin/stewart)")
    dp.add_argument("--board-args", default=DEFAULT_BOARD_ARGS, metavar="ARGS",
                    help=f"the program's arguments at boot (default \"{DEFAULT_BOARD_ARGS}\"; "
                         "--key is added)")
    dp.add_argument("--bitfile", default=DEFAULT_BITFILE,
                    help=f"the FPGA personality's bitfile expected on the board (default {DEFAULT_BITFILE})")
    dp.add_argument("--root", default="/", metavar="DIR",
                    help="every board path under DIR (tests on an ordinary SSH server; "
                         "update-rc.d is then not run)")
    dp.add_argument("--remote-prefix", default="", metavar="CMD",
                    help="run the board program through CMD (tests: qemu-arm -L SYSROOT)")
    dp.add_argument("--timeout", type=float, default=15.0, help="the SSH connect timeout, s")
    dp.add_argument("--params", type=Path, default=None,
                    help="the parameter file the program was generated from (recorded in "
                         "board.conf; default: the shipped one)")
    dp.add_argument("--dry-run", action="store_true", help="print every step, do nothing")
    hm = sub.add_parser("hmi", help="the operator HMI in the browser (local web server)")
    where = hm.add_mutually_exclusive_group()
    where.add_argument("--board", default=None, metavar="HOST:PORT",
                       help="the board program over the UDP link (docs/link.md)")
    where.add_argument("--sil", action="store_true",
                       help="the default: start the host build of stewart_board (--io sim) "
                            "on a free port and connect to it over the link")
    # removed (the page runs on the board program's host build): one line, exit 2
    hm.add_argument("--sim", action="store_true", help=argparse.SUPPRESS)
    hm.add_argument("--key", type=Path, default=None,
                    help="the board's link key file (--board; default ~/.config/stewart/link.key)")
    hm.add_argument("--port", type=int, default=8712, help="HTTP port (default 8712; 0: any)")
    hm.add_argument("--bind", default="127.0.0.1", metavar="HOST",
                    help="the address to listen on (default 127.0.0.1, this machine only); "
                         "another is warned about: the token in the printed URL is all that "
                         "guards it (docs/hmi.md)")
    hm.add_argument("--no-browser", action="store_true", help="do not open a browser")
    hm.add_argument("--params", type=Path, default=None,
                    help="parameter file (default: the shipped one); generated/ must match it")
    hm.add_argument("--generated", type=Path, default=paths.default_generated(),
                    help="folder of the generated code (default: generated/ of the checkout)")


PC_COMMANDS = {"animate": cmd_animate, "deploy": cmd_deploy, "hmi": cmd_hmi, "keygen": cmd_keygen}


def build_parser() -> argparse.ArgumentParser:
    """The command line's parser (docs/reference/cli.md's synopses are tested against it)."""
    ap = argparse.ArgumentParser(prog=prog_name("runtime_py"), description=__doc__,
                                 formatter_class=argparse.RawDescriptionHelpFormatter)
    sub = ap.add_subparsers(dest="command", required=True)
    s = sub.add_parser("sim", help="simulate a scenario in closed loop")
    s.add_argument("scenario", help="step, dancing, or a CSV file (t, q_des[, qd_des[, qdd_des]])")
    s.add_argument("--paper", action="store_true",
                   help="the paper's loop: no feed-forward, its LQR weights and EKF tuning")
    s.add_argument("--seed", type=int, default=0, help="sensor noise seed (default 0)")
    s.add_argument("--out", type=Path, default=None,
                   help="output folder (default out/<scenario>[-paper])")
    s.add_argument("--no-plots", action="store_true", help="write no PNG figures")
    s.add_argument("--json", type=Path, default=None, help="write the metrics as JSON here")
    s.add_argument("--noise-scale", type=float, default=None, metavar="X",
                   help="every sensor standard deviation times X (default 1; 0 = noise-free)")
    s.add_argument("--no-noise", action="store_true", help="noise-free sensors: --noise-scale 0")
    s.add_argument("--velocity-reference", choices=("paper", "zero"), default="paper",
                   help="qd_des of the law and of e_t: the scenario's (default) or zero, the "
                        "reading that gives the paper's dancing e_t ~ 0.13")
    s.add_argument("--fl-at-true-state", action="store_true",
                   help="idealization: evaluate M, h, J of the linearization at the true state")
    s.add_argument("--backend", choices=("compiled", "casadi"), default="compiled",
                   help="generated C (default) or CasADi's virtual machine")
    s.add_argument("--controller", choices=("python", "c"), default=None,
                   help="EKF and control law of the Python runtime (default) or of the C "
                        "runtime (runtime_c/, built with CMake, called through ctypes)")
    s.add_argument("--loop", choices=("python", "c"), default="python",
                   help="the loop in Python (default), or the whole run in one C call "
                        "(runtime_c/sim/, with the C controller; the same results)")
    s.add_argument("--actuators", choices=("ideal", "p16"), default=None,
                   help="the legs: ideal force sources, or P16 actuators on L298N bridges "
                        "driven by duty (default: the parameter file's actuators.model)")
    s.add_argument("--drive", choices=("static", "feedforward", "governed", "servo"),
                   default="servo",
                   help="with P16 legs, how forces become duties: the static force map; "
                        "plus the drive's inertia fed forward; plus the leg-speed reference "
                        "governor; plus a per-leg position loop on the potentiometers "
                        "(default)")
    _add_fault_options(s)
    s.add_argument("--plant", choices=("generated", "mujoco"), default="generated",
                   help="the truth: the generated model's plant_step (default) or MuJoCo, "
                        "an independent physics engine (runtime_py/sim/plant_mujoco.py)")
    b = sub.add_parser("bench", help="real-time factor, compiled C against CasADi's VM")
    b.add_argument("--repeats", type=positive_int, default=3, help="runs per backend (best is kept)")
    an = sub.add_parser("analyze", help="stability of the loops and closed-form references")
    lg = sub.add_parser("legs", help="leg speeds and forces a scenario demands (reference, loop) "
                                  "and which P16 gear ratio can deliver them")
    lg.add_argument("scenario", help="step, dancing, or a CSV file")
    bc = sub.add_parser("bench-c", help="one control step of the C runtime: host time, "
                                        "instruction counts, myRIO estimate, ratio to Python")
    bc.add_argument("--arm-profile", action="store_true",
                    help="instead: the ARM step's instructions by function (qemu-arm)")
    bl = sub.add_parser("bench-loop", help="the plant's instructions per sample, its sub-steps' "
                                           "accuracy, the C loop's real-time factor")
    bl.add_argument("--repeats", type=positive_int, default=3,
                    help="runs of the C loop (the Python loops: half as many; best is kept)")
    rp = sub.add_parser("replay", help="replay a timeseries.csv through the C controller")
    rp.add_argument("log", type=Path, help="a timeseries.csv written by `sim`")
    rp.add_argument("--paper", action="store_true",
                    help="the paper's mode (a log's recorded mode is used; this must match it)")
    rp.add_argument("--tolerance", type=float, default=REPLAY_TOLERANCE,
                    help=f"pass bound on the relative difference (default {REPLAY_TOLERANCE:g})")
    rp.add_argument("--drive", choices=("static", "feedforward", "governed", "servo"), default=None,
                    help="the drive stage of a log on P16 legs (a log's recorded one is used; "
                         "this must match it)")
    rp.add_argument("--target", choices=("host", "myrio"), default="host",
                    help="host build, or the myRIO (Cortex-A9) build run under qemu-arm")
    rp.add_argument("--out", type=Path, default=None,
                    help="output CSV (default replay-<target>.csv beside the log)")
    st = _add_study_parser(sub)
    mcp = _add_mc_parser(sub)
    bs, bb = _add_board_parsers(sub)
    for p in (s, b, an, bc, bl, rp, st, lg, bs, bb, mcp):
        p.add_argument("--params", type=Path, default=None,
                       help="parameter file (default: the shipped one); generated/ must match it")
        p.add_argument("--generated", type=Path, default=paths.default_generated(),
                       help="folder of the generated code (default: generated/ of the "
                            "checkout; installed: ./generated if present, else the shipped one)")
    _add_identify_parsers(sub)
    _add_pc_parsers(sub)
    return ap


def main(argv=None) -> int:
    start_command()             # warnings once per command, also when called in-process
    args = build_parser().parse_args(argv)
    try:
        return {"sim": cmd_sim, "bench": cmd_bench, "analyze": cmd_analyze, "bench-c": cmd_bench_c,
                "bench-loop": cmd_bench_loop,
                "replay": cmd_replay, "study": cmd_study, "legs": cmd_legs, "mc": cmd_mc,
                "board-sil": cmd_board_sil, "board-bench": cmd_board_bench,
                **IDENTIFY_COMMANDS, **PC_COMMANDS}[args.command](args)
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
