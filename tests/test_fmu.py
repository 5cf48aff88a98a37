"""``modelgen fmu``: the plant as an FMI 2.0 co-simulation FMU, checked with an
independent FMI importer (FMPy: its ``validate_fmu`` and ``simulate_fmu``, and
its ``FMU2Slave`` for the refusals) against the compiled ``plant_step`` of the
Python runtime's library (another compile of the same generated C).
"""
from __future__ import annotations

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

from modelgen import fmu_export  # noqa: E402

REPO = Path(__file__).resolve().parents[1]
POSE = ("x", "y", "z", "phi", "theta", "psi")
STATE = [f"q.{n}" for n in POSE] + [f"qd.{n}" for n in POSE]
FORCES = [f"F[{i + 1}]" for i in range(6)]
SENSORS = ([f"s[{i + 1}]" for i in range(6)] + [f"r.{n}" for n in POSE[3:]]
           + [f"omega.{n}" for n in "xyz"])


@pytest.fixture(scope="module")
def plant_fmu(params, tmp_path_factory) -> Path:
    out = tmp_path_factory.mktemp("fmu") / "stewart_plant.fmu"
    return fmu_export.build_plant_fmu(params, REPO / "generated", out)


@pytest.fixture(scope="module")
def loop_forces(params, compiled):
    """The leg forces of the closed loop on "step" (10 s; the C loop, seed 0):
    what the plant sees in use, not a diverging open loop."""
    from runtime_py.sim.backends import CompiledBackend
    from runtime_py.sim.loop import simulate
    from runtime_py.sim.options import SimOptions
    from runtime_py.sim.scenarios import step
    res = simulate(step(), params, CompiledBackend(compiled),
                   SimOptions(seed=0, controller="c", loop="c"))
    n = int(round(10.0 / params.sample_time))
    return res.xi[0], res.F[:n]


def plant_steps(compiled, xi0, forces) -> np.ndarray:
    """xi_0 .. xi_n by the compiled plant_step under each row of ``forces``."""
    xi = [np.asarray(xi0, dtype=float)]
    for f in forces:
        xi.append(np.asarray(compiled.plant_step(xi[-1], f)).ravel())
    return np.array(xi)


def test_the_fmu_is_valid_fmi_2_co_simulation(plant_fmu, params):
    assert validate_fmu(str(plant_fmu)) == []
    md = read_model_description(str(plant_fmu))
    assert md.fmiVersion == "2.0" and md.coSimulation is not None and md.modelExchange is None
    assert md.coSimulation.modelIdentifier == "stewart_plant"
    assert md.defaultExperiment.stepSize == params.sample_time
    by_name = {v.name: v for v in md.modelVariables}
    assert [by_name[n].causality for n in FORCES] == ["input"] * 6
    assert {by_name[n].causality for n in STATE + SENSORS} == {"output"}
    assert [by_name[n].unit for n in ("F[1]", "q.z", "q.psi", "qd.x", "omega.z")] == \
        ["N", "m", "rad", "m/s", "rad/s"]
    home = [float(by_name[f"q0.{n}"].start) for n in POSE]
    assert home == [float(x) for x in params.home_pose]
    names = zipfile.ZipFile(plant_fmu).namelist()
    assert "binaries/linux64/stewart_plant.so" in names
    assert {"sources/plant_fmu.c", "sources/stewart.c", "sources/fmi2Functions.h"} <= set(names)


def test_the_fmu_steps_as_plant_step_over_10_s(plant_fmu, params, compiled, loop_forces):
    """FMPy's simulate_fmu, the loop's forces as its input: every state output
    within 1e-9 of plant_step's (the same C, compiled apart: in fact equal)."""
    xi0, forces = loop_forces
    n, dt = len(forces), params.sample_time
    t = np.arange(n) * dt
    signals = np.zeros(n, dtype=[("time", float)] + [(name, float) for name in FORCES])
    signals["time"] = t
    for i, name in enumerate(FORCES):
        signals[name] = forces[:, i]
    start = {f"q0.{a}": xi0[i] for i, a in enumerate(POSE)}
    start.update({f"qd0.{a}": xi0[6 + i] for i, a in enumerate(POSE)})
    res = simulate_fmu(str(plant_fmu), start_time=0.0, stop_time=n * dt, step_size=dt,
                       output_interval=dt, input=signals, start_values=start,
                       output=STATE + SENSORS)
    ref = plant_steps(compiled, xi0, forces)
    got = np.column_stack([res[name] for name in STATE])
    assert got.shape == ref.shape == (n + 1, 12)
    assert np.abs(got - ref).max() <= 1e-9
    assert np.ptp(ref[:, 2]) > 0.05                       # the step: the platform moved
    y = np.column_stack([res[name] for name in SENSORS])
    y_ref = np.array([np.asarray(compiled.measurement(x)).ravel() for x in ref[::50]])
    np.testing.assert_allclose(y[::50], y_ref, rtol=0, atol=1e-12)


def slave(plant_fmu, tmp_path, guid=None):
    """The FMU unzipped and instantiated by FMPy's FMU2Slave, with its log."""
    md = read_model_description(str(plant_fmu))
    folder = tmp_path / "unzipped"
    shutil.rmtree(folder, ignore_errors=True)
    zipfile.ZipFile(plant_fmu).extractall(folder)
    log = []
    fmu = FMU2Slave(guid=guid or md.guid, unzipDirectory=str(folder),
                    modelIdentifier=md.coSimulation.modelIdentifier, instanceName="plant")
    vr = {v.name: v.valueReference for v in md.modelVariables}
    return fmu, vr, log


def logger(log):
    from fmpy.fmi2 import fmi2CallbackLoggerTYPE

    def record(env, name, status, category, message):
        log.append(message.decode())
    return fmi2CallbackLoggerTYPE(record)


def test_a_step_that_is_not_whole_samples_is_refused(plant_fmu, params, tmp_path):
    fmu, vr, log = slave(plant_fmu, tmp_path)
    fmu.instantiate(callbacks=None, loggingOn=False)
    fmu.setupExperiment(startTime=0.0)
    fmu.enterInitializationMode()
    fmu.exitInitializationMode()
    q_before = fmu.getReal([vr["q.z"]])
    fmu.doStep(0.0, 3 * params.sample_time)                # three samples: fine
    with pytest.raises(FMICallException):
        fmu.doStep(3 * params.sample_time, 1.5 * params.sample_time)
    with pytest.raises(FMICallException):                  # not the FMU's time
        fmu.doStep(0.5, params.sample_time)
    with pytest.raises(FMICallException):                  # an output cannot be set
        fmu.setReal([vr["q.z"]], [0.3])
    with pytest.raises(FMICallException):                  # nor a force be NaN
        fmu.setReal([vr["F[1]"]], [float("nan")])
    with pytest.raises(FMICallException):                  # nor the initial state after init
        fmu.setReal([vr["q0.z"]], [0.3])
    q_after = fmu.getReal([vr["q.z"]])
    assert q_after != q_before                             # the three samples were stepped
    fmu.terminate()
    fmu.freeInstance()


def test_the_initial_state_parameters_start_the_run(plant_fmu, params, compiled, tmp_path):
    """q0, qd0 away from the home pose at rest: the outputs in initialization
    mode and after one step are those of that state (plant_step, measurement)."""
    fmu, vr, _ = slave(plant_fmu, tmp_path)
    xi0 = np.concatenate([np.asarray(params.home_pose, dtype=float), np.zeros(6)])
    xi0 += [0.004, -0.003, 0.01, 0.02, -0.01, 0.03, 0.01, 0.0, -0.02, 0.05, 0.0, -0.04]
    force = np.linspace(1.0, 2.0, 6)
    fmu.instantiate(loggingOn=False)
    fmu.setupExperiment(startTime=0.0)
    fmu.setReal([vr[n.replace("q", "q0", 1) if n.startswith("q.") else n.replace("qd", "qd0", 1)]
                 for n in STATE], list(xi0))
    fmu.enterInitializationMode()
    at_start = fmu.getReal([vr[n] for n in STATE + SENSORS])
    fmu.setReal([vr[n] for n in FORCES], list(force))
    fmu.exitInitializationMode()
    fmu.doStep(0.0, params.sample_time)
    after = fmu.getReal([vr[n] for n in STATE])
    fmu.terminate()
    fmu.freeInstance()
    np.testing.assert_array_equal(at_start[:12], xi0)
    np.testing.assert_allclose(at_start[12:], np.asarray(compiled.measurement(xi0)).ravel(),
                               rtol=0, atol=1e-12)
    np.testing.assert_allclose(after, np.asarray(compiled.plant_step(xi0, force)).ravel(),
                               rtol=0, atol=1e-9)


def test_another_guid_is_refused(plant_fmu, tmp_path):
    fmu, _, _ = slave(plant_fmu, tmp_path, guid="{00000000-0000-0000-0000-000000000000}")
    with pytest.raises(Exception, match="(?i)instantiate"):
        fmu.instantiate(loggingOn=False)


def test_the_guid_names_the_code(params, tmp_path):
    """Another generated file gives another GUID; the same files the same bytes."""
    a = fmu_export.fmu_files(params, REPO / "generated")
    assert a == fmu_export.fmu_files(params, REPO / "generated")
    copy = tmp_path / "generated"
    shutil.copytree(REPO / "generated", copy)
    with open(copy / "stewart.c", "a") as f:
        f.write("/* another build */\n")
    b = fmu_export.fmu_files(params, copy)
    guid = lambda files: read_guid(files["modelDescription.xml"])  # noqa: E731
    assert guid(a) != guid(b)
    assert guid(a).encode() in a["sources/fmu_config.h"]


def read_guid(xml: bytes) -> str:
    import xml.etree.ElementTree as ET
    return ET.fromstring(xml).attrib["guid"]


def run_cli(*args, cwd=REPO):
    return subprocess.run([sys.executable, "-m", "modelgen", "fmu", *map(str, args)],
                          capture_output=True, text=True, cwd=cwd)


@pytest.mark.parametrize("case", ["folder", "suffix", "not generated", "other params"])
def test_bad_input_is_one_line_and_exit_2(case, tmp_path):
    other = tmp_path / "other.toml"
    text = (REPO / "modelgen" / "default_params.toml").read_text()
    other.write_text(text.replace("\nmass = 0.528", "\nmass = 0.6", 1))
    args, expected = {
        "folder": (["--out", tmp_path], "is a folder"),
        "suffix": (["--out", tmp_path / "plant.zip"], "ends in .fmu"),
        "not generated": (["--generated", tmp_path, "--out", tmp_path / "p.fmu"],
                          "no generated code"),
        "other params": (["--params", other, "--out", tmp_path / "p.fmu"],
                         "another parameter file"),
    }[case]
    if case == "other params":
        assert "\nmass = 0.6\n" in other.read_text()
    proc = run_cli(*args)
    errors = [line for line in proc.stderr.splitlines() if line.startswith("error:")]
    assert proc.returncode == 2 and len(errors) == 1 and expected in errors[0], proc.stderr
    assert "Traceback" not in proc.stderr
    assert not list(tmp_path.glob("*.fmu")) and not list(tmp_path.glob(".*.part"))


def test_the_command_writes_the_fmu(plant_fmu, tmp_path):
    """After the fixture's build (the objects cached): the command's FMU is the same file."""
    out = tmp_path / "plant.fmu"
    proc = run_cli("--out", out)
    assert proc.returncode == 0, proc.stderr
    assert "wrote" in proc.stdout and out.read_bytes() == plant_fmu.read_bytes()
