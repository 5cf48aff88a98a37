"""The closed loop in C (runtime_c/src/sim/, runtime_py.sim.c_loop, `sim --loop c`): the
same results as the Python loop with the C controller, faults, P16 legs, the
parametric plant and stops included; its options; its library."""
from __future__ import annotations

import concurrent.futures
import dataclasses
import json
import multiprocessing
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from modelgen import plant as mp
from runtime_py.sim import scenarios
from runtime_py.contracts import WARN_GATED, WARN_MEASUREMENT_NONFINITE
from runtime_py.sim.faults import schedule
from runtime_py.sim.plants import ParametricPlant
from runtime_py.sim.backends import CompiledBackend
from runtime_py.sim.loop import simulate
from runtime_py.sim.options import SimOptions, SimulationError
from runtime_py.studies.tables import truncate

REPO = Path(__file__).resolve().parent.parent
FIELDS = ("xi", "xi_hat", "y", "F")


def _reference(params, name, seconds):
    return truncate(scenarios.load(name, params.sample_time, params=params), seconds,
                    params.sample_time)


def _run(ref, params, backend, opt, specs=(), plant=None):
    """The result, or the result up to a stop and its message."""
    faults = schedule(list(specs), ref.t.size, params.sample_time)
    try:
        return simulate(ref, params, backend, opt, plant=plant(ref) if plant else None,
                        faults=faults), None
    except SimulationError as exc:
        return exc.result, str(exc)


def assert_same_run(a, b):
    """Every series within 1e-12 of each column's largest value (NaN where NaN),
    the statuses and duties too."""
    for name in FIELDS + (("duty",) if a.duty is not None else ()):
        x, y = getattr(a, name), getattr(b, name)
        assert x.shape == y.shape, name
        assert np.array_equal(np.isnan(x), np.isnan(y)), name
        scale = np.maximum(np.nanmax(np.abs(x), axis=0), 1e-300)
        assert np.nanmax(np.abs(x - y) / scale) <= 1e-12, name
    assert np.array_equal(a.status, b.status)
    assert a.conditions.dtype == b.conditions.dtype == np.uint32
    assert np.array_equal(a.conditions, b.conditions)


def _heavier(compiled, params, driven=False):
    """A plant of the parametric model: 50 % heavier platform, joints moved."""
    def make(ref):
        theta = mp.plant_parameters(params)
        theta[mp.index("platform.mass")] *= 1.5
        theta[mp.index("geometry.platform_joints_2x")] += 0.002
        theta[mp.index("geometry.base_joints_5z")] -= 0.001
        return ParametricPlant(compiled, theta, ref.xi0, "heavier", driven=driven)
    return make


CASES = {
    # name: scenario, seconds, options, fault specs, plant
    "step, faults": ("step", 12.0, dict(), (
        "imu-dropout,t=2,d=1", "encoder-stuck,t=3,d=0.5,leg=2", "noise-scale,value=2,t=5",
        "delay,value=1,t=6", "set,channel=wx,value=5,t=7,d=0.2",
        "encoder-spike,t=8,leg=3,value=0.05", "force-loss,leg=4,value=0.9,t=9",
        "delay,value=5,group=imu,t=9.5", "delay,value=2,group=legs,t=10.5,d=1"), None),
    "dancing, P16 servo, fault": ("dancing", 3.0, dict(actuators="p16", drive="servo"),
                                  ("gyro-dropout,t=1,d=0.3", "imu-bias,channel=psi,value=0.01",
                                   "force-loss,leg=2,value=0.7,t=1.5"),
                                  None),
    "step, P16 governed, parametric": ("step", 2.0, dict(actuators="p16", drive="governed"), (),
                                       "driven"),
    # the potentiometers' noise scaled (the sensor model's noise input)
    "step, P16 servo, half noise": ("step", 1.0, dict(actuators="p16", drive="servo",
                                                       noise_scale=0.5), (), None),
    "step, paper mode, stops": ("step", 4.0, dict(paper=True), (), None),
    "dancing, parametric, zero velocity reference": (
        "dancing", 4.0, dict(velocity_reference="zero", noise_scale=0.5), (), "ideal"),
    "step, force noise, quantized encoders": ("step", 3.0, dict(), ("noise-scale,value=3",),
                                              "noisy"),
    # before the first late reading arrives the group reads NaN in both loops
    "step, IMU late from the start": ("step", 1.0, dict(), ("delay,value=3,group=imu",), None),
}


@pytest.mark.parametrize("case", CASES)
def test_c_loop_equals_the_python_loop(case, params, compiled):
    name, seconds, options, specs, plant = CASES[case]
    if plant == "noisy":    # settings of the loop, not of the generated code: the same hash
        params, plant = params.replace(actuator_force_noise_std=0.05, leg_length_quantum=1e-5,
                                       sha256=params.sha256), None
    ref = _reference(params, name, seconds)
    backend = CompiledBackend(compiled)
    make = None if plant is None else _heavier(compiled, params, driven=plant == "driven")
    opt = SimOptions(controller="c", **options)
    py, py_stop = _run(ref, params, backend, opt, specs, make)
    c, c_stop = _run(ref, params, backend, dataclasses.replace(opt, loop="c"), specs, make)
    assert py_stop == c_stop
    assert_same_run(py, c)
    assert c.backend.endswith("C loop") and c.faults == py.faults
    assert c.plant == py.plant and c.plant_params_sha256 == py.plant_params_sha256
    if case == "step, paper mode, stops":
        assert c_stop.startswith("leg 6 is 0.47") and c.t.size == 286
    if plant is not None:      # the heavier plant is another truth than the model
        nominal, _ = _run(ref, params, backend, dataclasses.replace(opt, loop="c"), specs)
        assert np.abs(nominal.xi - c.xi).max() > 1e-6


def _worker(seconds):
    """In a fresh process: the C loop loads its library there."""
    import warnings
    import modelgen
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        params = modelgen.load_params()
    ref = _reference(params, "dancing", seconds)
    res = simulate(ref, params, CompiledBackend(), SimOptions(controller="c", loop="c", seed=3))
    return res.xi, res.F


@pytest.mark.slow
def test_every_condition_is_recorded_and_counted(params, compiled):
    """A leg dropped for 3 s and, inside it, another leg spiking by 1 cm (50
    sigma) for 0.5 s: the status shows only the drop (WARN_MEASUREMENT_NONFINITE),
    the conditions the gating (WARN_GATED) in every spiked sample too; the Python controller, the C
    controller in the Python loop and the C loop record the same conditions."""
    from runtime_py.reference.controller import most_severe
    from runtime_py.report.metrics import metrics
    specs = ("encoder-dropout,leg=2,t=2,d=3", "encoder-spike,leg=4,value=0.01,t=3,d=0.5")
    ref = _reference(params, "step", 6.0)
    backend = CompiledBackend(compiled)
    runs = [_run(ref, params, backend, opt, specs)[0] for opt in
            (SimOptions(), SimOptions(controller="c"), SimOptions(controller="c", loop="c"))]
    for r in runs[1:]:
        assert np.array_equal(r.status, runs[0].status)
        assert np.array_equal(r.conditions, runs[0].conditions)
    c = runs[2]
    assert [most_severe(int(m)) for m in c.conditions] == list(c.status)
    spiked = slice(300, 350)
    drop, gated = WARN_MEASUREMENT_NONFINITE, WARN_GATED
    assert np.all(c.status[spiked] == drop)
    assert np.all(c.conditions[spiked] == (1 << drop) | (1 << gated))
    m = metrics(c, params)
    assert m["status_counts"] == {"0": ref.t.size - 300, str(drop): 300}     # gated hidden
    assert m["condition_counts"] == {str(drop): 300, str(gated): 50}         # gated seen


@pytest.mark.slow
def test_c_loop_runs_in_a_worker_process(params, compiled):
    ctx = multiprocessing.get_context("spawn")
    with concurrent.futures.ProcessPoolExecutor(1, mp_context=ctx) as pool:
        xi, F = pool.submit(_worker, 1.0).result(timeout=120)
    here = simulate(_reference(params, "dancing", 1.0), params, CompiledBackend(compiled),
                    SimOptions(controller="c", loop="c", seed=3))
    assert np.array_equal(xi, here.xi) and np.array_equal(F, here.F)


def test_c_loop_refuses_what_it_cannot_run(params, compiled):
    ref = _reference(params, "step", 0.1)
    backend = CompiledBackend(compiled)
    with pytest.raises(ValueError, match="needs controller='c'"):
        simulate(ref, params, backend, SimOptions(loop="c"))
    from runtime_py.sim.plants import GeneratedPlant
    with pytest.raises(ValueError, match="generated plant or a sim.ParametricPlant"):
        simulate(ref, params, backend, SimOptions(controller="c", loop="c"),
                 plant=GeneratedPlant(compiled, ref.xi0, "another"))
    plant = ParametricPlant(compiled, mp.plant_parameters(params), ref.xi0)
    with pytest.raises(ValueError, match="for ideal legs, the run for p16"):
        simulate(ref, params, backend, SimOptions(controller="c", loop="c", actuators="p16"),
                 plant=plant)
    with pytest.raises(ValueError, match="theta must be"):
        ParametricPlant(compiled, np.zeros(5), ref.xi0)


def _sim(*args, cwd):
    return subprocess.run([sys.executable, "-m", "runtime_py", "sim", *args], cwd=cwd,
                          capture_output=True, text=True)


@pytest.mark.slow
@pytest.mark.parametrize("option, message", [
    (["--controller", "python"], "--controller python is for --loop python"),
    (["--backend", "casadi"], "--backend casadi is for --loop python"),
    (["--plant", "mujoco"], "--plant mujoco is for --loop python"),
    (["--fl-at-true-state"], "--fl-at-true-state is for --loop python"),
    (["--plant-params", "SUBSTEPS"], "simulation.plant_substeps = 2, the generated parametric "
                                     "plant's is 1 (--loop c perturbs the physical parameters "
                                     "only)"),
])
def test_sim_loop_c_refuses_options_in_one_line(option, message, tmp_path):
    if option[-1] == "SUBSTEPS":
        text = (REPO / "modelgen" / "default_params.toml").read_text()
        path = tmp_path / "substeps.toml"
        path.write_text(text.replace("plant_substeps = 1\n", "plant_substeps = 2\n"))
        option = [option[0], str(path)]
    proc = _sim("step", "--loop", "c", "--no-plots", "--out", str(tmp_path / "o"), *option,
                cwd=tmp_path)
    assert proc.returncode == 2
    lines = [ln for ln in proc.stderr.splitlines() if not ln.startswith("warning:")]
    assert len(lines) == 1 and lines[0].startswith("error: ") and message in lines[0], lines
    assert not (tmp_path / "o").exists()


@pytest.mark.slow
def test_sim_loop_c_writes_the_python_loops_metrics(tmp_path, compiled):
    """The command end to end, with a plant file and a fault: the metrics and
    time series of the Python loop with the C controller on that file's
    parametric plant (which is the plant generated from the file:
    tests/test_plant.py), but for the wall time and the loop's name."""
    import warnings
    import modelgen
    from runtime_py.report.metrics import metrics
    text = (REPO / "modelgen" / "default_params.toml").read_text()
    plant = tmp_path / "heavy.toml"
    plant.write_text(text.replace("mass = 0.528\n", "mass = 0.7\n"))
    out = tmp_path / "c"
    proc = _sim("dancing", "--loop", "c", "--no-plots", "--plant-params", str(plant), "--fault",
                "imu-dropout,t=5,d=1", "--out", str(out), "--json", str(out / "m.json"),
                cwd=tmp_path)
    assert proc.returncode == 0, proc.stderr
    c = json.loads((out / "m.json").read_text())
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        params, heavy = modelgen.load_params(), modelgen.load_params(plant)
    ref = scenarios.load("dancing", params.sample_time, params=params)
    res = simulate(ref, params, CompiledBackend(compiled), SimOptions(controller="c"),
                   plant=ParametricPlant.from_params(compiled, heavy, ref.xi0, params, str(plant)),
                   faults=schedule(["imu-dropout,t=5,d=1"], ref.t.size, params.sample_time))
    py = json.loads(json.dumps(metrics(res, params)))
    assert c["backend"].endswith("C loop") and c["plant"] == py["plant"]
    assert c["plant_params_sha256"] == heavy.sha256 and c["faults"] == ["imu-dropout,t=5,d=1"]
    for key in ("sim_wall_s", "realtime_factor", "backend"):
        c.pop(key), py.pop(key)
    assert _close(c, py), (c, py)
    a = np.loadtxt(out / "timeseries.csv", delimiter=",", skiprows=2)
    b = np.column_stack([res.t, res.xi, res.xi_hat, res.y, res.q_des, res.qd_des, res.qdd_des,
                         res.F])
    assert a.shape == b.shape and np.array_equal(np.isnan(a), np.isnan(b))
    assert np.nanmax(np.abs(a - b) / np.maximum(np.nanmax(np.abs(b), axis=0), 1e-300)) <= 1e-12


def _close(a, b) -> bool:
    """Equal JSON values, numbers within 1e-12 relative."""
    if isinstance(a, dict):
        return isinstance(b, dict) and a.keys() == b.keys() and all(_close(a[k], b[k]) for k in a)
    if isinstance(a, list):
        return isinstance(b, list) and len(a) == len(b) and all(map(_close, a, b))
    if isinstance(a, float) and isinstance(b, (int, float)) and not isinstance(b, bool):
        return abs(a - b) <= 1e-12 * max(abs(a), abs(b)) or a == b
    return a == b


def _undefined_and_writable(lib: str, prefix: str):
    undefined = subprocess.run([f"{prefix}nm", "-D", "--undefined-only", lib],
                               capture_output=True, text=True, check=True).stdout
    names = {ln.split()[-1].split("@")[0] for ln in undefined.splitlines() if ln.strip()}
    table = subprocess.run([f"{prefix}objdump", "-t", lib], capture_output=True, text=True,
                           check=True).stdout
    writable = {f[-1] for f in (ln.split() for ln in table.splitlines())
                if len(f) >= 5 and "O" in f[1:3] and f[-3] in (".data", ".bss")}
    return names, writable


@pytest.mark.parametrize("which", ["host", "myrio"])
def test_sim_library_allocates_nothing_and_has_no_mutable_globals(which, request):
    build_dir = request.getfixturevalue(f"{which}_build")
    names, writable = _undefined_and_writable(
        str(build_dir / "sim" / "libstewart_sim.so"), "arm-linux-gnueabi-" if which == "myrio" else "")
    assert not names & {"malloc", "calloc", "realloc", "free", "aligned_alloc",
                        "posix_memalign", "alloca"}, sorted(names)
    assert writable <= {"completed.0", "__dso_handle", "__TMC_END__"}, sorted(writable)
