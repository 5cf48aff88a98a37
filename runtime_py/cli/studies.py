"""``study``, ``mc`` and ``legs``: the robustness tables, the Monte Carlo studies and
the legs' demand."""
from __future__ import annotations

import math
import sys
from pathlib import Path

import numpy as np

from modelgen import paths
from modelgen.cli_common import load_command_params, positive_int, seed

from runtime_py.cli.inputs import compiled_model
from runtime_py.cli.sim import add_fault_options
from runtime_py.cli_common import UsageError


def cmd_study(args) -> int:
    """``study faults|mismatch|drive``: one table row per fault, plant variant, or
    law and drive stage on P16 legs."""
    from runtime_py.sim import scenarios
    from runtime_py.studies import tables as study
    from runtime_py.sim.backends import CompiledBackend
    from runtime_py.sim.options import SimOptions

    if args.seed < 0:
        raise UsageError(f"--seed must be >= 0, not {args.seed}")
    if args.duration is not None and not args.duration > 0:
        raise UsageError(f"--duration must be > 0 s, not {args.duration:g}")
    if args.which == "lab":
        return _study_lab(args)
    if args.which == "stuck":
        return _study_stuck(args)
    params = load_command_params(args.params)
    backend = CompiledBackend(compiled_model(params, args.generated))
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
    from runtime_py.sim.backends import CompiledBackend

    for option in ("scenario", "controller"):
        if getattr(args, option) is not None:
            raise UsageError(f"study lab: --{option} does not apply (each case names its "
                             "scenario; the cases run the C controller)")
    params = load_command_params(args.params)
    backend = CompiledBackend(compiled_model(params, args.generated))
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
    from runtime_py.sim.backends import CompiledBackend
    from runtime_py.reference.channel_health import OBSERVABLE_STD_GROWTH as STD_GROWTH

    for option in ("scenario", "controller", "duration"):
        if getattr(args, option) is not None:
            raise UsageError(f"study stuck: --{option} does not apply (each case names its "
                             "scenario and runs whole in the C loop)")
    params = load_command_params(args.params)
    backend = CompiledBackend(compiled_model(params, args.generated))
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
    from runtime_py.sim.backends import CompiledBackend
    from runtime_py.sim.loop import simulate
    from runtime_py.sim.options import SimOptions, SimulationError

    params = load_command_params(args.params)
    compiled = compiled_model(params, args.generated)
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


def add_study_parser(sub):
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


def add_legs_parser(sub):
    """``legs``' parser."""
    lg = sub.add_parser("legs", help="leg speeds and forces a scenario demands (reference, loop) "
                                  "and which P16 gear ratio can deliver them")
    lg.add_argument("scenario", help="step, dancing, or a CSV file")
    return lg


# ---- issue 13, section 3: Monte Carlo studies (runtime_py/studies) --------------
# ---- issue 13, section 3: Monte Carlo studies (runtime_py/studies) --------------
def cmd_mc(args) -> int:
    """``mc SCENARIO|consistency --runs N``: many runs, written as they end (studies.mc)."""
    from runtime_py.studies import mc
    from runtime_py.studies.store import StoreError
    from runtime_py.studies.variants import VaryError, check_varies, parse_vary

    params = load_command_params(args.params)
    compiled_model(params, args.generated)      # refuses code of other parameters; compiles it once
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
        faults = schedule(study.faults, ref.t.size, dt)
        if faults is not None and study.loop == "c":
            from runtime_py.sim.c_loop import fault_table
            fault_table(faults)              # the kinds the C loop has
    except ValueError as exc:
        raise StudyInputError(f"--fault: {exc}") from None


def add_mc_parser(sub):
    mcp = sub.add_parser("mc", help="Monte Carlo study: many runs with their own seeds, "
                                    "perturbed plants and faults; or the EKF consistency study")
    mcp.add_argument("scenario", help="step, dancing, a CSV file, or consistency (the EKF's "
                                      "NEES and NIS on step)")
    mcp.add_argument("--runs", type=positive_int, default=50, help="number of runs (default 50)")
    mcp.add_argument("--vary", action="append", default=[], metavar="KEY=SPREAD",
                     help="perturb the plant's parameter KEY (table.key of the parameter file) "
                          "uniformly within +-SPREAD relative, per run (repeatable)")
    add_fault_options(mcp, plant=False)
    where = mcp.add_mutually_exclusive_group()
    where.add_argument("--workers", type=positive_int, default=None, metavar="K",
                       help="local worker processes (default: the CPU count; 1: this process)")
    where.add_argument("--dask", default=None, metavar="ADDRESS",
                       help="run on the Dask scheduler at ADDRESS (e.g. tcp://host:8786)")
    mcp.add_argument("--out", type=Path, default=None,
                     help="the study's folder (default out/mc-<scenario>); the same command on "
                          "it resumes the study")
    mcp.add_argument("--seed", type=seed, default=0, help="the study's seed (default 0)")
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


#: the commands of this group (dispatched by runtime_py.cli.main)
COMMANDS = {"study": cmd_study, "legs": cmd_legs, "mc": cmd_mc}
