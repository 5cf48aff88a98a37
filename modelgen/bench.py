"""``python -m modelgen bench``: generation and compile times, code size,
operation counts and host time per call of each generated function.

Times per call are measured in C (a harness rendered from ``bench.c.j2`` and
linked with the generated code), best of several batches of at least 20 ms.
"""
from __future__ import annotations

import subprocess
import tempfile
import time
from pathlib import Path

import numpy as np

from .cc import CFLAGS, compiler
from .codegen import render, render_template, operation_count, operation_count_exact
from .control_design import lqr_gain, physical_ekf_tuning
from .model import NE, build_model
from .params import Params
from .physics import NX
from .plant import plant_parameters


def sample_inputs(model, params: Params) -> dict[str, list[np.ndarray]]:
    """Plausible inputs of every generated function, by its short name (the
    arrays in the order of its inputs): a tilted pose off home with some
    velocity, the forces and duties it needs, the state's measurement."""
    q = params.home_pose + np.array([0.01, -0.02, 0.04, 0.05, -0.04, 0.1])
    qd = np.array([0.1, -0.2, 0.15, 0.5, -0.3, 0.7])
    u = np.array([0.3, 0.1, -0.2, 1.0, 0.5, -0.4])
    F = np.array(model.fl_forces(q, qd, u)).ravel()
    s = np.array(model.leg_lengths(q)).ravel()
    xi = np.concatenate([q, qd])
    y = np.array(model.measurement(xi)).ravel() + 1e-3
    xi_des = np.concatenate([params.home_pose, np.zeros(6)])
    tuning = physical_ekf_tuning(params, model)
    ekf = [np.concatenate([xi, np.zeros(NE - NX)]), tuning.initial_covariance, u, y, np.ones(12),
           tuning.process_noise, np.diag(tuning.measurement_noise), tuning.mean_transition,
           tuning.input_matrix, tuning.transition, tuning.gate_sigma]
    jac = np.array(model.measurement_jacobian(xi))[:9, :6]
    r = np.diag(tuning.measurement_noise)[:9]
    return {"leg_lengths": [q], "leg_jacobian": [q], "mass_matrix": [q],
            "bias_forces": [q, qd], "gravity_forces": [q], "inverse_dynamics": [q, qd, u],
            "forward_dynamics": [q, qd, F], "fl_forces": [q, qd, u], "dynamics_terms": [q, qd],
            "measurement": [xi],
            "measurement_jacobian": [xi],
            "measurement_and_jacobian": [np.concatenate([xi, np.zeros(NE - NX)])],
            "control_terms": [q, qd, u], "fk_newton": [s, params.home_pose],
            "plant_step": [xi, F],
            "ekf_step": ekf, "ekf_step_sparse": ekf,
            "drift_parity": [np.full(9, 1e-4), jac, r, np.ones(9), np.zeros(9), 0.05],
            "fl_lqr_control": [xi, xi_des, u, lqr_gain(params),
                               np.array([params.min_force, params.max_force])],
            "leg_accel_bias": [q, qd],
            "driven_dynamics": [np.concatenate([q, 0.05 * qd]), np.full(6, 0.4)],
            "plant_step_driven": [np.concatenate([q, 0.05 * qd]), np.full(6, 0.4)],
            "pot_voltage": [s],
            "duty_for_force": [F, np.full(6, 0.01), np.full(6, 0.2)],
            "plant_step_param": [xi, F, plant_parameters(params)],
            "plant_step_driven_param": [np.concatenate([q, 0.05 * qd]), np.full(6, 0.4),
                                        plant_parameters(params)],
            "measurement_param": [xi, plant_parameters(params)],
            # the fast sample (modelgen/fast_sample.py): a clean one at xi
            "fast_predict": [ekf[0], u, np.zeros((12, 12))],
            "fast_update": [ekf[0], y - 1e-3,
                            np.hstack([np.array(model.measurement_jacobian(xi)),
                                       np.zeros((12, NE - NX))]),
                            tuning.initial_covariance, tuning.transition,
                            np.zeros((6, 12)), F, tuning.process_noise, y,
                            np.diag(tuning.measurement_noise), tuning.gate_sigma,
                            np.column_stack([y - 1.0, y + 1.0]),
                            np.column_stack([y, np.ones(12), np.zeros(12), np.full(12, 20.0),
                                             np.full(12, 1e-3)]),
                            np.zeros((9, 2)), [-0.5, 0.1, 1.5, 5.0, 12.0, 0.01, 1.0, NE, 0.0]],
            "fast_law": [ekf[0], np.column_stack([q, qd, u, np.full(6, 10.0), np.full(6, 100.0)]),
                         lqr_gain(params),
                         [params.min_force, params.max_force, 0.0, 0.0, 10.0, 0.0, 10.0, 1.0,
                          1e6, 1.0, 0.0, -0.9, 1.0]]}


#: the generated C files: the controller's functions, the fast estimator's, the others
C_SOURCES = ("stewart_ctrl_model.c", "stewart_fast.c", "stewart.c")


def run_benchmark(params: Params, repeats: int = 5) -> int:
    t0 = time.perf_counter()
    model = build_model(params)
    t1 = time.perf_counter()
    files = render(params, model)
    t2 = time.perf_counter()
    inputs = sample_inputs(model, params)
    funcs = []
    for name, f in zip(model.GENERATED, model.generated_functions()):
        vals = np.concatenate([np.ravel(v, order="F") for v in inputs[name]])
        in_sizes = [f.nnz_in(i) for i in range(f.n_in())]
        out_sizes = [f.nnz_out(i) for i in range(f.n_out())]
        funcs.append(dict(name=name, c_name=f.name(), n_in_total=int(sum(in_sizes)),
                          n_out_total=int(sum(out_sizes)),
                          in_values=", ".join(repr(float(v)) for v in vals),
                          in_offsets=np.cumsum([0] + in_sizes[:-1]).tolist(),
                          out_offsets=np.cumsum([0] + out_sizes[:-1]).tolist()))
    harness = render_template("bench.c.j2", functions=funcs, repeats=repeats)
    cc = compiler()
    with tempfile.TemporaryDirectory(prefix="modelgen-bench-") as tmp:
        tmp = Path(tmp)
        for n, data in files.items():
            (tmp / n).write_bytes(data)
        (tmp / "bench.c").write_text(harness)
        t3 = time.perf_counter()
        sources = [str(tmp / n) for n in C_SOURCES]
        subprocess.run([cc, *CFLAGS, "-o", str(tmp / "libstewart.so"), *sources, "-lm"],
                       check=True)
        t4 = time.perf_counter()
        objects = []
        for n in C_SOURCES:
            objects.append(str(tmp / (n[:-2] + ".o")))
            subprocess.run([cc, "-O2", "-std=c99", "-c", "-o", objects[-1], str(tmp / n)],
                           check=True)
        subprocess.run([cc, "-O2", "-std=c99", "-o", str(tmp / "bench"), str(tmp / "bench.c"),
                        *objects, "-lm"], check=True)
        out = subprocess.run([str(tmp / "bench")], check=True, capture_output=True,
                             text=True).stdout
    per_call = {line.split()[0]: float(line.split()[1]) for line in out.splitlines()}
    c_bytes = sum(len(files[n]) for n in C_SOURCES)
    c_lines = sum(files[n].count(b"\n") for n in C_SOURCES)
    gen_total = t2 - t0
    print(f"parameters: {params.source_name} (sha256 {params.sha256[:12]})")
    print(f"build symbolic model:     {t1 - t0:8.3f} s")
    print(f"generate C (render):      {t2 - t1:8.3f} s")
    print(f"compile {' '.join(CFLAGS)}: {t4 - t3:8.3f} s")
    print(f"regenerate + compile:     {gen_total + (t4 - t3):8.3f} s   (target < 10 s)")
    print(f"generated C (2 files):    {c_bytes / 1024:8.1f} KiB, {c_lines} lines")
    print()
    print(f"{'function':22s} {'operations':>10s} {'host time/call':>15s}")
    for name, f in zip(model.GENERATED, model.generated_functions()):
        t = per_call[name]
        ops = ("" if operation_count_exact(f) else "~") + str(operation_count(f))
        print(f"{name:22s} {ops:>10s} {t * 1e6:12.3f} us")
    print()
    print("fl_forces target < 1 us on the host: "
          f"{'met' if per_call['fl_forces'] < 1e-6 else 'NOT met'} ({per_call['fl_forces'] * 1e6:.3f} us)")
    return 0
