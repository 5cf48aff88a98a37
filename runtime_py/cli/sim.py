"""``sim``: a scenario in closed loop (its plant, faults and loop options)."""
from __future__ import annotations

import json
import sys
from pathlib import Path

import numpy as np

from modelgen import paths
from modelgen.cli_common import display_path, load_command_params, nonnegative_float, seed

from runtime_py.cli.inputs import check_writable, compiled_model, output_folder
from runtime_py.cli_common import UsageError


def _write_run(result, params, out: Path, plots: bool, m: dict | None, json_path) -> list[Path]:
    from runtime_py.report.plots import write_plots
    from runtime_py.report.timeseries import write_timeseries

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
        faults = schedule(args.fault, ref.t.size, params.sample_time)
        if faults is not None and getattr(args, "loop", "python") == "c":
            from runtime_py.sim.c_loop import fault_table
            fault_table(faults)              # the kinds the C loop has, refused before the run
        return faults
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


def _why_it_fell(params, compiled) -> str:
    """A stop's cause when the legs cannot hold the platform at its home pose
    (the gravity-holding forces outside the legs' force limits), else ""."""
    home = np.asarray(params.home_pose, dtype=float)
    hold = np.asarray(compiled.fl_forces(home, np.zeros(6), np.zeros(6))).ravel()
    out = (hold > params.max_force) | (hold < params.min_force) | ~np.isfinite(hold)
    if not out.any():
        return ""
    i = int(np.argmax(np.where(out, np.abs(np.nan_to_num(hold, nan=np.inf)), -1.0)))
    return (f" (the cause: the legs cannot hold this platform, leg {i + 1} needs {hold[i]:.4g} N "
            f"at the home pose, outside [{params.min_force:g}, {params.max_force:g}] N; the "
            f"forces saturate and it falls: lighten it or give stronger legs)")


def cmd_sim(args) -> int:
    from runtime_py.sim import scenarios
    from runtime_py.report.metrics import format_metrics, metrics
    from runtime_py.native.c_build import BuildError
    from runtime_py.sim.c_loop import CLoopError
    from runtime_py.sim.backends import CasadiBackend, CompiledBackend
    from runtime_py.sim.loop import simulate
    from runtime_py.sim.options import SimOptions, SimulationError
    from modelgen.model import build_model

    if args.no_noise and args.noise_scale not in (None, 0.0):
        print("error: --no-noise is --noise-scale 0; give one of them", file=sys.stderr)
        return 2
    noise_scale = 0.0 if args.no_noise else (1.0 if args.noise_scale is None else args.noise_scale)
    params = load_command_params(args.params)
    name = args.scenario if args.scenario in scenarios.SCENARIOS else Path(args.scenario).stem
    out = output_folder(args.out or paths.out_root() / (name + ("-paper" if args.paper else "")))
    if args.json and args.json.is_dir():
        raise UsageError(f"{args.json}: is a folder (--json names the metrics file)")
    if args.json:
        check_writable(args.json, "--json names the metrics file")
    try:
        ref = scenarios.load(args.scenario, params.sample_time, params=params)
    except scenarios.TrajectoryError as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 2
    compiled = compiled_model(params, args.generated)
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
        print(f"error: {exc}{_why_it_fell(params, compiled)}", file=sys.stderr)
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


def add_fault_options(s, plant: bool = True) -> None:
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


def add_sim_parser(sub):
    """``sim``'s parser."""
    s = sub.add_parser("sim", help="simulate a scenario in closed loop")
    s.add_argument("scenario", help="step, dancing, or a CSV file (t, q_des[, qd_des[, qdd_des]])")
    s.add_argument("--paper", action="store_true",
                   help="the paper's loop: no feed-forward, its LQR weights and EKF tuning")
    s.add_argument("--seed", type=seed, default=0, help="sensor noise seed (default 0)")
    s.add_argument("--out", type=Path, default=None,
                   help="output folder (default out/<scenario>[-paper])")
    s.add_argument("--no-plots", action="store_true", help="write no PNG figures")
    s.add_argument("--json", type=Path, default=None, help="write the metrics as JSON here")
    s.add_argument("--noise-scale", type=nonnegative_float, default=None, metavar="X",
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
                        "(runtime_c/src/sim/, with the C controller; the same results)")
    s.add_argument("--actuators", choices=("ideal", "p16"), default=None,
                   help="the legs: ideal force sources, or P16 actuators on L298N bridges "
                        "driven by duty (default: the parameter file's actuators.model)")
    s.add_argument("--drive", choices=("static", "feedforward", "governed", "servo"),
                   default="servo",
                   help="with P16 legs, how forces become duties: the static force map; "
                        "plus the drive's inertia fed forward; plus the leg-speed reference "
                        "governor; plus a per-leg position loop on the potentiometers "
                        "(default)")
    add_fault_options(s)
    s.add_argument("--plant", choices=("generated", "mujoco"), default="generated",
                   help="the truth: the generated model's plant_step (default) or MuJoCo, "
                        "an independent physics engine (runtime_py/sim/plant_mujoco.py)")
    return s


#: the command of this group (dispatched by runtime_py.cli.main)
COMMANDS = {"sim": cmd_sim}
