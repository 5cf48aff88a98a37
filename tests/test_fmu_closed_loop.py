"""``modelgen fmu --closed-loop``: the plant and the C controller as one FMI 2.0
co-simulation FMU, checked with FMPy (``validate_fmu``, ``simulate_fmu``,
``FMU2Slave``) against the C loop (``libstewart_sim``, another compile of the
same C) run noise-free: the same operations in the same order, so the same
numbers, bit for bit.
"""
from __future__ import annotations

import dataclasses
import shutil
import subprocess
import sys
import zipfile
from pathlib import Path

import numpy as np
import pytest

fmpy = pytest.importorskip("fmpy")
from fmpy import read_model_description, simulate_fmu  # noqa: E402
from fmpy.fmi2 import FMICallException, FMU2Slave  # noqa: E402
from fmpy.validation import validate_fmu  # noqa: E402

from modelgen import fmu_closed_loop  # noqa: E402

REPO = Path(__file__).resolve().parents[1]
POSE = ("x", "y", "z", "phi", "theta", "psi")
REFERENCE = ([f"q_des.{n}" for n in POSE] + [f"qd_des.{n}" for n in POSE]
             + [f"qdd_des.{n}" for n in POSE])
STATE = [f"q.{n}" for n in POSE] + [f"qd.{n}" for n in POSE]
ESTIMATE = [f"q_hat.{n}" for n in POSE] + [f"qd_hat.{n}" for n in POSE]
FORCES = [f"F[{i + 1}]" for i in range(6)]
SECONDS = 10.0


@pytest.fixture(scope="module")
def closed_loop_fmu(params, tmp_path_factory) -> Path:
    out = tmp_path_factory.mktemp("fmu") / "stewart_closed_loop.fmu"
    return fmu_closed_loop.build_closed_loop_fmu(params, REPO / "generated", out)


def c_loop(params, reference):
    """The C loop on ``reference``, noise-free (``sim --loop c --controller c --noise-scale 0``)."""
    from runtime_py.sim.loop import simulate
    from runtime_py.sim.options import SimOptions
    return simulate(reference, params, None,
                    SimOptions(loop="c", controller="c", noise_scale=0.0))


def run_fmu(fmu: Path, reference, samples: int, dt: float, every: int = 1) -> dict:
    """FMPy's simulate_fmu of ``samples`` samples, a communication step of
    ``every`` samples, the reference's rows at the communication points as its
    inputs and its xi0 as the initial state: the outputs (rows: t = 0, step, ...)."""
    rows = np.arange(0, samples + 1, every)
    signals = np.zeros(rows.size, dtype=[("time", float)] + [(n, float) for n in REFERENCE])
    signals["time"] = rows * dt
    data = np.hstack([reference.q_des, reference.qd_des, reference.qdd_des])
    for i, name in enumerate(REFERENCE):
        signals[name] = data[np.minimum(rows, len(data) - 1), i]
    start = {f"q0.{a}": reference.xi0[i] for i, a in enumerate(POSE)}
    start.update({f"qd0.{a}": reference.xi0[6 + i] for i, a in enumerate(POSE)})
    res = simulate_fmu(str(fmu), start_time=0.0, stop_time=samples * dt, step_size=every * dt,
                       output_interval=every * dt, input=signals, start_values=start,
                       output=STATE + ESTIMATE + FORCES + ["status"])
    return {"xi": np.column_stack([res[n] for n in STATE]),
            "xi_hat": np.column_stack([res[n] for n in ESTIMATE]),
            "F": np.column_stack([res[n] for n in FORCES]), "status": res["status"]}


def test_the_fmu_is_valid_fmi_2_co_simulation(closed_loop_fmu, params):
    assert validate_fmu(str(closed_loop_fmu)) == []
    md = read_model_description(str(closed_loop_fmu))
    assert md.fmiVersion == "2.0" and md.coSimulation is not None and md.modelExchange is None
    assert md.coSimulation.modelIdentifier == "stewart_closed_loop"
    assert md.defaultExperiment.stepSize == params.sample_time
    by_name = {v.name: v for v in md.modelVariables}
    assert {by_name[n].causality for n in REFERENCE} == {"input"}
    assert {by_name[n].causality for n in STATE + ESTIMATE + FORCES + ["status"]} == {"output"}
    assert by_name["status"].type == "Integer"
    assert [float(by_name[f"q_des.{n}"].start) for n in POSE] == \
        [float(by_name[f"q0.{n}"].start) for n in POSE] == [float(x) for x in params.home_pose]
    names = set(zipfile.ZipFile(closed_loop_fmu).namelist())
    assert "binaries/linux64/stewart_closed_loop.so" in names
    assert {"sources/closed_loop_fmu.c", "sources/api.c", "sources/ekf.c", "sources/law.c",
            "sources/stewart_ctrl_model.c", "sources/stewart.c",
            "sources/stewart/stewart_controller.h"} <= names


def test_the_binary_exports_the_fmi_functions_only(closed_loop_fmu, tmp_path):
    """The controller's API and CasADi's functions stay inside the binary: no
    clash with another copy of them in the importing process."""
    zipfile.ZipFile(closed_loop_fmu).extract("binaries/linux64/stewart_closed_loop.so", tmp_path)
    nm = shutil.which("nm")
    if nm is None:
        pytest.skip("no nm")
    out = subprocess.run([nm, "-D", "--defined-only",
                          str(tmp_path / "binaries/linux64/stewart_closed_loop.so")],
                         capture_output=True, text=True, check=True).stdout
    symbols = {line.split()[-1] for line in out.splitlines() if line.strip()}
    assert "fmi2DoStep" in symbols
    assert not [s for s in symbols if s.startswith(("stewart", "casadi"))]


@pytest.fixture(scope="module")
def step_runs(closed_loop_fmu, params):
    """10 s of "step": the C loop and the FMU on the same reference and start."""
    from runtime_py.sim.scenarios import step
    n = int(round(SECONDS / params.sample_time))
    reference = step(params.sample_time).head(n)
    return reference, c_loop(params, reference), run_fmu(closed_loop_fmu, reference, n,
                                                         params.sample_time)


def test_the_fmu_runs_the_c_loop_over_10_s(step_runs):
    """Row k of the FMU is the state at t_k, and the estimate, forces and status
    of sample k - 1; the C loop records row k at sample k: equal, bit for bit."""
    reference, res, fmu = step_runs
    n = reference.t.size
    assert fmu["xi"].shape == (n + 1, 12)
    assert np.abs(fmu["xi"][:n] - res.xi).max() <= 1e-9
    assert np.abs(fmu["xi_hat"][1:] - res.xi_hat).max() <= 1e-9
    assert np.abs(fmu["F"][1:] - res.F).max() <= 1e-9
    np.testing.assert_array_equal(fmu["status"][1:], res.status)
    np.testing.assert_array_equal(fmu["xi"][:n], res.xi)          # in fact: the same bits
    assert np.ptp(res.xi[:, 2]) > 0.05                            # the step: the platform moved


def test_the_fmu_gives_the_c_loop_metrics(step_runs, params):
    from runtime_py.report.metrics import metrics
    reference, res, fmu = step_runs
    ours = metrics(dataclasses.replace(res, xi=fmu["xi"][:-1], xi_hat=fmu["xi_hat"][1:],
                                       F=fmu["F"][1:]), params)
    theirs = metrics(res, params)
    for key in ("e_t_final", "e_t_rms", "e_l_rms"):
        assert ours[key] == pytest.approx(theirs[key], rel=1e-9, abs=1e-12), key
    assert theirs["e_t_final"] < 0.01                           # tracked: the loop works


def test_a_step_of_several_samples_holds_the_reference(closed_loop_fmu, params, tmp_path):
    """A communication step of 5 samples: the C loop on the reference held
    over each 5 samples. (The inputs set by FMU2Slave, exactly: simulate_fmu
    interpolates its input table at its own clock, 1e-16 off a moving reference.)"""
    from runtime_py.sim.scenarios import dancing
    n, every, dt = 200, 5, params.sample_time
    ref = dancing(dt).head(n)
    held = np.repeat(np.arange(0, n, every), every)
    held_ref = dataclasses.replace(ref, q_des=ref.q_des[held], qd_des=ref.qd_des[held],
                                   qdd_des=ref.qdd_des[held])
    res = c_loop(params, held_ref)
    fmu, vr = slave(closed_loop_fmu, tmp_path)
    fmu.setupExperiment(startTime=0.0)
    fmu.setReal([vr[n] for n in [f"q0.{a}" for a in POSE] + [f"qd0.{a}" for a in POSE]],
                list(ref.xi0))
    fmu.enterInitializationMode()
    fmu.exitInitializationMode()
    data = np.hstack([held_ref.q_des, held_ref.qd_des, held_ref.qdd_des])
    xi, forces = [], []
    for k in range(0, n, every):
        xi.append(fmu.getReal([vr[name] for name in STATE]))
        fmu.setReal([vr[name] for name in REFERENCE], list(data[k]))
        fmu.doStep(k * dt, every * dt)
        forces.append(fmu.getReal([vr[name] for name in FORCES]))
    fmu.terminate()
    fmu.freeInstance()
    np.testing.assert_array_equal(np.array(xi), res.xi[::every])
    np.testing.assert_array_equal(np.array(forces), res.F[every - 1::every])


def slave(fmu_path, tmp_path):
    md = read_model_description(str(fmu_path))
    folder = tmp_path / "unzipped"
    shutil.rmtree(folder, ignore_errors=True)
    zipfile.ZipFile(fmu_path).extractall(folder)
    fmu = FMU2Slave(guid=md.guid, unzipDirectory=str(folder),
                    modelIdentifier=md.coSimulation.modelIdentifier, instanceName="loop")
    vr = {v.name: v.valueReference for v in md.modelVariables}
    fmu.instantiate(loggingOn=False)
    return fmu, vr


def test_bad_steps_and_inputs_are_refused(closed_loop_fmu, params, tmp_path):
    fmu, vr = slave(closed_loop_fmu, tmp_path)
    dt = params.sample_time
    fmu.setupExperiment(startTime=0.0)
    fmu.enterInitializationMode()
    fmu.exitInitializationMode()
    fmu.doStep(0.0, 2 * dt)                                  # two samples: fine
    z = fmu.getReal([vr["q.z"]])
    with pytest.raises(FMICallException):
        fmu.doStep(2 * dt, 0.5 * dt)                         # not whole samples
    with pytest.raises(FMICallException):
        fmu.doStep(2 * dt, 2.5 * dt)
    with pytest.raises(FMICallException):                    # a NaN reference
        fmu.setReal([vr["q_des.z"]], [float("nan")])
    with pytest.raises(FMICallException):                    # an output
        fmu.setReal([vr["F[1]"]], [1.0])
    with pytest.raises(FMICallException):                    # the status
        fmu.setInteger([vr["status"]], [0])
    assert fmu.getReal([vr["q.z"]]) == z                     # nothing stepped
    fmu.doStep(2 * dt, dt)
    assert fmu.getInteger([vr["status"]]) == [0]
    fmu.terminate()
    fmu.freeInstance()


def test_a_leg_outside_its_limits_stops_the_loop(closed_loop_fmu, params, tmp_path):
    """A start 5 cm below the legs' shortest: fmi2Error, and no step after it."""
    fmu, vr = slave(closed_loop_fmu, tmp_path)
    fmu.setupExperiment(startTime=0.0)
    fmu.setReal([vr["q0.z"]], [float(params.home_pose[2]) - 0.3])
    fmu.enterInitializationMode()
    fmu.exitInitializationMode()
    for _ in range(2):
        with pytest.raises(FMICallException):
            fmu.doStep(0.0, params.sample_time)
    fmu.freeInstance()


def test_two_builds_are_the_same_file(closed_loop_fmu, tmp_path):
    """The command after the fixture's build (objects cached): the same bytes."""
    out = tmp_path / "loop.fmu"
    proc = subprocess.run([sys.executable, "-m", "modelgen", "fmu", "--closed-loop",
                           "--out", str(out)], capture_output=True, text=True, cwd=REPO)
    assert proc.returncode == 0, proc.stderr
    assert "wrote" in proc.stdout and out.read_bytes() == closed_loop_fmu.read_bytes()
