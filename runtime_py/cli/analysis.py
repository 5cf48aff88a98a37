"""``analyze`` and ``design``: the loop's stability and margins (python-control), and
LQR weights from bandwidth and damping targets."""
from __future__ import annotations

import math
import sys
from pathlib import Path

import numpy as np

from modelgen import paths
from modelgen.cli_common import load_command_params, positive_float

from runtime_py.cli.inputs import compiled_model, output_folder
from runtime_py.cli_common import UsageError


def _paper_figures(params, compiled) -> None:
    """The closed forms and thresholds of the paper's loop (the first part of ``analyze``)."""
    from modelgen.control_design import hover_linearization, lqr_gain
    from modelgen.model import build_model
    from runtime_py.studies.analysis import (
        closed_loop_spectral_radius, paper_dancing_readings, paper_stability_thresholds,
    )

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


def _reference(args, params):
    from runtime_py.sim import scenarios
    try:
        return scenarios.load(args.scenario, params.sample_time, params=params)
    except scenarios.TrajectoryError as exc:
        raise UsageError(str(exc)) from None


def _print_margins(m, title: str, markdown: bool) -> None:
    from runtime_py.studies.margins_report import markdown_table, text_table
    if markdown:
        print(f"\n**{title}**\n")
        print("\n".join(markdown_table(m)))
    else:
        print("\n".join(text_table(m, title)))


def _margins_along(args, params, compiled, K=None, label: str = "the default loop"):
    """The margins at hover, and along --scenario if given: the worst's Margins."""
    from runtime_py.studies.margins import linearize_loop, margins
    from runtime_py.studies.margins_report import along_scenario, worst

    loop = linearize_loop(params, compiled, K=K)
    at_hover = margins(loop)
    _print_margins(at_hover, f"{label} at hover (z = 0.4 m), broken at each axis", args.markdown)
    if args.scenario is None:
        return loop, at_hover, at_hover
    ref = _reference(args, params)
    points = along_scenario(params, compiled, ref, args.every, K=K)
    where, pose, m = worst(points)
    print(f"{label} along '{args.scenario}' ({len(points)} frozen poses: its start and every "
          f"{args.every:g} s): smallest delay margin at {where}, pose "
          f"{np.array2string(pose, precision=3)}")
    _print_margins(m, f"{label} at the worst pose of '{args.scenario}'", args.markdown)
    return loop, at_hover, m


def cmd_analyze(args) -> int:
    """The paper's closed forms, then the default loop's margins (and the check of
    the delay margin against the simulated breaking delay with --breaking-delay)."""
    params = load_command_params(args.params)
    compiled = compiled_model(params, args.generated)
    if args.breaking_delay and args.scenario is None:
        raise UsageError("--breaking-delay simulates a scenario: give --scenario step|dancing|FILE")
    out = None if args.no_plots else output_folder(args.out or paths.out_root() / "analyze")
    if not args.margins_only:
        _paper_figures(params, compiled)
    loop, at_hover, m = _margins_along(args, params, compiled)
    if out is not None:
        from runtime_py.studies.margins_report import write_plots
        written = write_plots(out, loop, at_hover)
        print("figures: " + ", ".join(str(p) for p in written))
    if args.breaking_delay:
        from runtime_py.studies.delay import simulated_breaking_delay
        print(f"simulating '{args.scenario}' with every force late, until the loop breaks "
              "(a scan of whole samples, then a bisection) ...", file=sys.stderr)
        sim = simulated_breaking_delay(params, compiled, _reference(args, params))
        predicted = m.uniform_delay_s
        ratio = sim / predicted if math.isfinite(sim) and predicted > 0 else math.nan
        print(f"delay margin, predicted (worst pose) {1e3 * predicted:.1f} ms; the simulated "
              f"loop breaks at {1e3 * sim:.1f} ms ({ratio:.2f} x the prediction)")
    return 0


def _targets(text: str, what: str) -> np.ndarray:
    try:
        values = np.array([float(v) for v in text.split(",")])
    except ValueError:
        raise UsageError(f"--{what} takes one number or six, comma-separated, not {text!r}") \
            from None
    if values.size not in (1, 6):
        raise UsageError(f"--{what} takes one number or six (x, y, z, phi, theta, psi), "
                         f"not {values.size}")
    return values


def cmd_design(args) -> int:
    """LQR weights for bandwidth and damping targets, and the margins they give."""
    from runtime_py.studies import design

    params = load_command_params(args.params)
    compiled = compiled_model(params, args.generated)
    r = np.diag(params.input_weight)
    try:
        weights = design.state_weights(_targets(args.bandwidth, "bandwidth"),
                                       _targets(args.damping, "damping"), r)
    except ValueError as exc:
        raise UsageError(str(exc)) from None
    K = design.lqr_gain_of(weights, r)
    print(f"{'axis':6s} {'now: wn':>9s} {'zeta':>6s} {'wb':>7s}   {'proposed: wn':>13s} "
          f"{'zeta':>6s} {'wb':>7s}   (rad/s)")
    from modelgen.control_design import lqr_gain
    now = design.axis_targets(lqr_gain(params))
    for name, a, b in zip(("x", "y", "z", "phi", "theta", "psi"), now, design.axis_targets(K)):
        print(f"{name:6s} {a[0]:9.3f} {a[1]:6.3f} {a[2]:7.3f}   {b[0]:13.3f} {b[1]:6.3f} "
              f"{b[2]:7.3f}")
    print("proposed [control] weights for the parameter file (input_weight unchanged):")
    print("state_weight = [" + ", ".join(f"{w:.6g}" for w in weights) + "]")
    _, at_hover, m = _margins_along(args, params, compiled, K=K, label="the proposed loop")
    if at_hover.poles_radius >= 1 or m.poles_radius >= 1:
        print("error: the proposed loop is unstable (the estimator's lag leaves it no margin): "
              "ask for a lower bandwidth", file=sys.stderr)
        return 1
    return 0


def add_analysis_parsers(sub):
    """``analyze``'s and ``design``'s parsers."""
    an = sub.add_parser("analyze", help="stability of the loops, closed-form references, and "
                                        "the default loop's margins (gain, phase, delay) per "
                                        "axis at hover and along a scenario")
    de = sub.add_parser("design", help="LQR weights from bandwidth and damping targets, and "
                                       "the margins they give")
    for p in (an, de):
        p.add_argument("--scenario", default=None, metavar="S",
                       help="also linearize along this scenario (step, dancing, or a CSV file)"
                            ": its start pose and its reference every --every s")
        p.add_argument("--every", type=positive_float, default=2.0, metavar="S",
                       help="seconds between the scenario's frozen poses (default 2)")
        p.add_argument("--markdown", action="store_true", help="the margins as Markdown tables")
    an.add_argument("--margins-only", action="store_true",
                    help="leave out the paper's closed forms and thresholds")
    an.add_argument("--breaking-delay", action="store_true",
                    help="simulate --scenario with every force late until the loop breaks, "
                         "against the predicted delay margin")
    an.add_argument("--out", type=Path, default=None,
                    help="folder of bode.png, nyquist.png, step.png (default out/analyze)")
    an.add_argument("--no-plots", action="store_true", help="write no figures")
    de.add_argument("--bandwidth", required=True, metavar="RAD_S",
                    help="closed-loop -3 dB bandwidth per axis, rad/s: one, or six "
                         "(x,y,z,phi,theta,psi)")
    de.add_argument("--damping", default="1.0", metavar="ZETA",
                    help="damping ratio per axis, >= 0.7071 (one, or six; default 1)")
    return an, de


COMMANDS = {"analyze": cmd_analyze, "design": cmd_design}
