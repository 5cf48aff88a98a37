"""``python -m runtime_py bench-loop``: the plant and the closed loop in C.

Figures printed, all measured in one run:

- plant_step's x86-64 instructions per sample (callgrind on a harness that
  calls one generated function, the difference of a 150- and a 50-call run):
  as it was built before (RK4 in MX over the MX forward dynamics, 4 sub-steps,
  the former default), around one shared SX forward dynamics with 4 sub-steps
  and with the default sub-steps, the parametric plant, and plant_step_driven;
- the sub-steps' accuracy: one sample of RK4 with n sub-steps against 64 (P16
  legs: 80) from the states of closed-loop runs (``modelgen.plant.substep_errors``),
  beside the sensor noise;
- the real-time factor on "step" (60 s) of the Python loop (the default
  ``sim``: the Python controller on the generated ekf_step), of the Python
  loop with the C controller, and of the C loop (``--loop c``), best of
  several runs each; the C loop's instructions per sample (callgrind on
  ``stewart_sim_bench``), split into the controller, the plant and the rest;
- the Python loop's fast path (runtime_py.reference.fast, the default) against
  the reference implementation it replaced (``controller="python-reference"``):
  the ratio of their real-time factors in this run, and both instructions per
  sample (callgrind on the interpreter, the difference of two run lengths).
"""
from __future__ import annotations

import dataclasses
import os
import pickle
import re
import shutil
import subprocess
import sys
import tempfile
from pathlib import Path

import casadi as cs
import numpy as np

from modelgen import plant as mp
from modelgen.cc import compiler
from modelgen.physics import NLEG, NX

from runtime_py.sim import scenarios
from runtime_py.sim.backends import CompiledBackend
from runtime_py.sim.loop import simulate
from runtime_py.sim.options import SimOptions, SimulationError

HARNESS = r"""
#include <stdio.h>
#include <stdlib.h>
#include "f.h"
#define SZ(k) (f_SZ_##k > 0 ? f_SZ_##k : 1)
static const double XI[12] = {XI_VALUES};
static const double U[6] = {U_VALUES};
static const double THETA[THETA_N] = {THETA_VALUES};
int main(int argc, char **argv)
{
    long n = argc > 1 ? atol(argv[1]) : 100;
    static double w[SZ(W)];
    static int iw[SZ(IW)];
    const double *arg[SZ(ARG)];
    double *res[SZ(RES)];
    double xi[12], next[12], sum = 0.0;
    for (long k = 0; k < n; ++k) {
        for (int i = 0; i < 12; ++i) xi[i] = XI[i] * (1.0 + 1e-9 * (double)k);
        arg[0] = xi; arg[1] = U; arg[2] = THETA; res[0] = next;
        if (f(arg, res, iw, w, 0)) return 1;
        sum += next[2];
    }
    printf("%.17g\n", sum);
    return 0;
}
"""


def old_plant_step(model, substeps: int) -> cs.Function:
    """plant_step as built before the shared forward dynamics (tests/test_plant.py
    checks the new one against it bit for bit): RK4 in MX over the MX
    forward_dynamics, whose kernels each evaluate their own R(phi, theta, psi)."""
    h = model.params.sample_time / substeps
    xim, Fm = cs.MX.sym("xi", NX), cs.MX.sym("F", NLEG)

    def f_ode(x):
        return cs.vertcat(x[6:], model.forward_dynamics(x[:6], x[6:], Fm))
    k1 = f_ode(xim)
    k2 = f_ode(xim + h / 2 * k1)
    k3 = f_ode(xim + h / 2 * k2)
    k4 = f_ode(xim + h * k3)
    rk4 = cs.Function("rk4_substep", [xim, Fm], [xim + h / 6 * (k1 + 2 * k2 + 2 * k3 + k4)])
    out = (rk4.fold(substeps)(xim, cs.repmat(Fm, 1, substeps))[:, -1] if substeps > 1
           else rk4(xim, Fm))
    return cs.Function("f", [xim, Fm], [out])


def _fmt(values) -> str:
    return ", ".join(repr(float(v)) for v in values)


def callgrind_per_call(f: cs.Function, xi, u, theta, tmp: Path, tag: str) -> float | None:
    """x86-64 instructions per call of ``f`` (named "f" in its C), compiled as
    runtime_c compiles (-O3, no contraction); None without valgrind."""
    if shutil.which("valgrind") is None:
        return None
    folder = tmp / tag
    folder.mkdir()
    cg = cs.CodeGenerator("f.c", {"with_header": True, "avoid_stack": True, "casadi_int": "int"})
    cg.add(f)
    cg.generate(str(folder) + os.sep)
    src = (HARNESS.replace("XI_VALUES", _fmt(xi)).replace("U_VALUES", _fmt(u))
           .replace("THETA_N", str(len(theta))).replace("THETA_VALUES", _fmt(theta)))
    (folder / "main.c").write_text(src)
    exe = folder / "bench"
    subprocess.run([compiler(), "-O3", "-ffp-contract=off", "-std=c99", "-I", str(folder),
                    "-o", str(exe), str(folder / "main.c"), str(folder / "f.c"), "-lm"],
                   check=True)
    counts = []
    for n in (50, 150):
        proc = subprocess.run(["valgrind", "--tool=callgrind",
                               f"--callgrind-out-file={folder / f'cg.{n}'}",
                               "--toggle-collect=f", str(exe), str(n)],
                              capture_output=True, text=True, check=True)
        counts.append(int(re.search(r"Collected : (\d+)", proc.stderr).group(1)))
    return (counts[1] - counts[0]) / 100


def _renamed(f: cs.Function) -> cs.Function:
    """``f`` as an MX function named "f" (the harness calls f)."""
    args = [cs.MX.sym(f.name_in(i), f.sparsity_in(i)) for i in range(f.n_in())]
    return cs.Function("f", args, f.call(args))


def plant_instructions(params, model) -> list[tuple[str, float | None]]:
    """(label, instructions per sample) of each plant construction."""
    from modelgen.bench import sample_inputs

    inputs = sample_inputs(model, params)
    xi, F = inputs["plant_step"]
    xd, duty = inputs["plant_step_driven"]
    theta = mp.plant_parameters(params)
    shared4 = modelgen_model(params.replace(plant_substeps=4)).plant_step
    n, nd = params.plant_substeps, params.drive.plant_substeps
    rows = [("before: RK4 in MX over the MX forward dynamics, 4 sub-steps",
             old_plant_step(model, 4), xi, F),
            ("one shared SX forward dynamics, 4 sub-steps", shared4, xi, F),
            (f"one shared SX forward dynamics, {n} sub-step{'s' * (n != 1)} (default)",
             model.plant_step, xi, F),
            (f"parametric (plant_step_param), {n} sub-step{'s' * (n != 1)}",
             model.plant_step_param, xi, F),
            (f"P16 legs (plant_step_driven), {nd} sub-steps", model.plant_step_driven, xd, duty)]
    out = []
    with tempfile.TemporaryDirectory(prefix="stewart-bench-plant-") as tmp:
        for i, (label, f, x, u) in enumerate(rows):
            out.append((label, callgrind_per_call(_renamed(f), x, u, theta, Path(tmp), str(i))))
    return out


def modelgen_model(params):
    from modelgen.model import build_model
    return build_model(params)


def accuracy_tables(params, model, backend) -> dict[str, dict[int, np.ndarray]]:
    """Per leg type, n -> (4,) the largest one-sample error of n sub-steps over
    the states of closed-loop runs (module docstring)."""
    runs = {"ideal": [("step", SimOptions()), ("dancing", SimOptions()),
                      ("step", SimOptions(paper=True))],
            "p16": [("step", SimOptions(actuators="p16")),
                    ("dancing", SimOptions(actuators="p16"))]}
    tables = {}
    for legs, cases in runs.items():
        worst: dict[int, np.ndarray] = {}
        for name, opt in cases:
            ref = scenarios.load(name, params.sample_time, params=params)
            opt = dataclasses.replace(opt, controller="c", loop="c")
            try:
                res = simulate(ref, params, backend, opt)
            except SimulationError as exc:      # the paper's loop: its states up to the stop
                res = exc.result
            idx = np.linspace(0, res.t.size - 1, 300).astype(int)
            u = res.duty[idx] if legs == "p16" else res.F[idx]
            subs = (5, 10, 20) if legs == "p16" else (1, 2, 4, 8)
            e = mp.substep_errors(model, res.xi[idx], u, subs, 80 if legs == "p16" else 64,
                                  driven=legs == "p16")
            for n, v in e.items():
                worst[n] = np.maximum(worst.get(n, 0), v)
        tables[legs] = worst
    return tables


def loop_rates(params, backend, repeats: int) -> dict[str, float]:
    """Best wall time (s) of each loop on the 60 s "step" scenario."""
    ref = scenarios.step(params.sample_time)
    cases = {"Python loop, Python controller (sim)": (SimOptions(), max(1, repeats // 2)),
             PY_REFERENCE: (SimOptions(controller="python-reference"), max(1, repeats // 2)),
             "Python loop, C controller (--controller c)": (SimOptions(controller="c"),
                                                            max(1, repeats // 2)),
             "C loop (--loop c)": (SimOptions(controller="c", loop="c"), repeats),
             "P16 legs: Python loop, C controller": (
                 SimOptions(controller="c", actuators="p16"), 1),
             "P16 legs: C loop": (SimOptions(controller="c", loop="c", actuators="p16"),
                                  max(1, repeats // 2))}
    return {label: min(simulate(ref, params, backend, opt).sim_wall_s for _ in range(reps))
            for label, (opt, reps) in cases.items()}


#: the label of the Python controller's reference implementation, the loop's before the fast path
PY_REFERENCE = "Python loop, reference Python controller (before)"

#: one run of the Python loop on the first N samples of "step" (python -c SCRIPT
#: PICKLE N CONTROLLER; PICKLE holds the parameters, the generated folder, the library)
PY_LOOP_SCRIPT = """
import pickle, sys, warnings
warnings.simplefilter("ignore")
from runtime_py.native.compiled import CompiledModel
from runtime_py.sim import scenarios
from runtime_py.sim.backends import CompiledBackend
from runtime_py.sim.loop import simulate
from runtime_py.sim.options import SimOptions
with open(sys.argv[1], "rb") as fh:
    params, generated, library = pickle.load(fh)
backend = CompiledBackend(CompiledModel(generated, library=library))
ref = scenarios.step(params.sample_time).head(int(sys.argv[2]))
simulate(ref, params, backend, SimOptions(controller=sys.argv[3]))
"""


def python_loop_instructions(params, compiled,
                             samples: tuple[int, int] = (100, 500)) -> dict[str, float] | None:
    """x86-64 instructions per sample of the Python loop (callgrind on the whole
    interpreter, the difference of two run lengths of "step": start-up, imports
    and the library's loading cancel), per controller: "python" (the fast path)
    and "python-reference"; None without valgrind."""
    if shutil.which("valgrind") is None:
        return None
    # one BLAS thread: OpenBLAS's helper threads spin for about 0.1 s of wall
    # time after a call (the loop's first samples make a few), idle work that
    # callgrind counts at a length its serialized scheduling decides (tens of
    # thousands of instructions per sample, different in every run)
    env = dict(os.environ, OPENBLAS_NUM_THREADS="1", PYTHONPATH=os.pathsep.join(
        [str(Path(__file__).resolve().parents[2])] + os.environ.get("PYTHONPATH", "").split(os.pathsep)))
    out = {}
    with tempfile.TemporaryDirectory(prefix="stewart-bench-pyloop-") as tmp:
        state = Path(tmp) / "inputs.pickle"
        state.write_bytes(pickle.dumps((params, str(compiled.generated),
                                        str(compiled.library_path))))
        for controller in ("python", "python-reference"):
            counts = []
            for n in samples:
                proc = subprocess.run(["valgrind", "--tool=callgrind",
                                       f"--callgrind-out-file={Path(tmp) / 'cg.out'}",
                                       sys.executable, "-c", PY_LOOP_SCRIPT, str(state), str(n),
                                       controller], capture_output=True, text=True, env=env,
                                      check=True)
                counts.append(int(re.search(r"Collected : (\d+)", proc.stderr).group(1)))
            out[controller] = (counts[1] - counts[0]) / (samples[1] - samples[0])
    return out


def print_python_loop(walls: dict[str, float], duration: float, counts) -> None:
    """The Python loop's fast path against its reference implementation: the
    real-time factors' ratio (one run) and the instructions per sample."""
    fast, before = walls["Python loop, Python controller (sim)"], walls[PY_REFERENCE]
    print(f"  Python loop (sim): {duration / fast:.0f}x real time, "
          f"{before / fast:.2f}x the real-time factor of the reference implementation "
          f"({duration / before:.0f}x; target 4x: {'met' if before / fast >= 4 else 'NOT met'})")
    if counts:
        py, ref = counts["python"], counts["python-reference"]
        print(f"  Python loop, x86-64 instructions per sample (callgrind, whole interpreter, "
              f"500- less 100-sample run of step): {py:,.0f}, reference implementation "
              f"{ref:,.0f} ({ref / py:.2f}x fewer; target 400,000: "
              f"{'met' if py <= 400_000 else 'NOT met'})")


def c_loop_instructions(build_dir: Path) -> dict[str, float] | None:
    """Instructions per sample of stewart_sim_bench on "step" (callgrind, the
    difference of a 3000- and a 1000-sample run), inclusive per function."""
    if shutil.which("valgrind") is None or shutil.which("callgrind_annotate") is None:
        return None
    exe = build_dir / "sim" / "stewart_sim_bench"
    names = ("stewart_sim_run", "stewart_controller_step", "stewart_plant_step")
    per = {}
    with tempfile.TemporaryDirectory(prefix="stewart-bench-loop-") as tmp:
        for n in (1000, 3000):
            out = Path(tmp) / f"cg.{n}"
            subprocess.run(["valgrind", "--tool=callgrind", f"--callgrind-out-file={out}",
                            str(exe), "--samples", str(n)], capture_output=True, check=True)
            text = subprocess.run(["callgrind_annotate", "--inclusive=yes", "--threshold=100",
                                   str(out)], capture_output=True, text=True, check=True).stdout
            for name in names:
                m = re.search(r"^\s*([\d,]+) .*:" + name + r" \[", text, re.M)
                per.setdefault(name, []).append(int(m.group(1).replace(",", "")) if m else 0)
    return {name: (v[1] - v[0]) / 2000 for name, v in per.items()}


def run_benchmark(params, compiled, model, repeats: int = 3) -> int:
    from runtime_py.native.c_build import build

    backend = CompiledBackend(compiled)
    print("plant_step, x86-64 instructions per sample (callgrind, -O3)")
    plant = plant_instructions(params, model)
    for label, count in plant:
        print(f"  {label:64s} " + (f"{count:10,.0f}" if count else "valgrind not found"))
    if plant[0][1] and plant[1][1] and plant[2][1]:
        print(f"  shared forward dynamics: {plant[0][1] / plant[1][1]:.2f}x fewer at 4 sub-steps, "
              f"{plant[0][1] / plant[2][1]:.1f}x fewer with the default sub-steps")

    print()
    print("sub-steps: one sample of RK4 with n sub-steps against the reference's, from 300 "
          "states each of closed-loop runs (C loop, seed 0): largest |error|")
    sigma = (params.leg_length_std, params.euler_angle_std, params.body_rate_std)
    tables = accuracy_tables(params, model, backend)
    for legs, label, ref in (("ideal", "ideal legs (step, dancing, step --paper to its stop)", 64),
                             ("p16", "P16 legs, servo stage (step, dancing)", 80)):
        print(f"  {label}; reference {ref} sub-steps")
        print(f"    {'n':>4s} {'position m':>12s} {'angle rad':>12s} {'velocity m/s':>13s} "
              f"{'rate rad/s':>12s}")
        for n, e in sorted(tables[legs].items()):
            print(f"    {n:4d} " + " ".join(f"{v:12.2e}" for v in e))
    print(f"  sensor noise sigma: leg lengths {sigma[0]:.1e} m, angles {sigma[1]:.1e} rad, "
          f"body rates {sigma[2]:.1e} rad/s; defaults: {params.plant_substeps} sub-step(s), "
          f"P16 legs {params.drive.plant_substeps}")

    print()
    walls = loop_rates(params, backend, repeats)
    duration = scenarios.step(params.sample_time).t.size * params.sample_time
    print(f"closed loop, scenario step ({duration:g} s, seed 0), best wall time of each")
    for label, wall in walls.items():
        print(f"  {label:46s} {wall:8.3f} s {duration / wall:8.0f}x real time")
    py = walls["Python loop, Python controller (sim)"]
    before = walls[PY_REFERENCE]
    c = walls["C loop (--loop c)"]
    rtf = duration / c
    # the 8x target was set against the Python loop of its day, whose
    # controller is the reference implementation; the fast path came later
    print(f"  C loop: {before / c:.1f}x the real-time factor of the Python loop with the "
          f"reference implementation (target 8x: {'met' if before / c >= 8 else 'NOT met'}), "
          f"{py / c:.1f}x that of the fast path, {rtf:.0f}x real time (target 1000x: "
          f"{'met' if rtf >= 1000 else 'NOT met'}); "
          f"{walls['Python loop, C controller (--controller c)'] / c:.1f}x the Python loop "
          f"with the C controller")
    print_python_loop(walls, duration, python_loop_instructions(params, compiled))
    counts = c_loop_instructions(build("host"))
    if counts:
        run = counts["stewart_sim_run"]
        ctrl, plant_n = counts["stewart_controller_step"], counts["stewart_plant_step"]
        print(f"  C loop, x86-64 instructions per sample (callgrind, stewart_sim_bench): "
              f"{run:,.0f}: controller step {ctrl:,.0f}, plant_step {plant_n:,.0f}, the rest "
              f"(the plant's measurement, sensors, faults, records) {run - ctrl - plant_n:,.0f}")
    return 0
