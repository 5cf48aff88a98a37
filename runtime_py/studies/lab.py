"""``runtime_py study lab``: the faults every real platform has on its first day.

A gyro with a bias, measurements that arrive late, an encoder that sticks, a leg
weaker or stronger than its datasheet, a leg-length calibration offset, a
platform that is not the controller's model: one seeded closed-loop run per
case of :data:`CASES`, each against the figure the project sets for it
(issue 20's "Numbers to reach"), on the generated plant, on a plant with other
physical parameters (the parametric plant, run in the C loop) or on MuJoCo.

A case's verdict:

- ``e_t <= B``: the run completes without a leg leaving its limits and its
  final tracking error e_t (``output.errors``) is at most B;
- ``declared``: either that with B = 0.02, or the controller's status is not
  0 on every sample from 0.5 s after the fault's start until the run's end or
  stop (the supervisor can then fault the board before a leg leaves its limits);
- ``-``: a row the table shows for reference, with no figure to reach.

After the cases, :data:`SWEEPS`: every leg at every gain of :data:`SWEEP_GAINS`
(``force-loss`` from the start) on each scenario with ideal and P16 legs, one
row each with the first run that stopped or the largest final e_t.

A case with ``latency`` runs a controller generated for it: the parameters
with those ``[sensors]`` latencies (the fusion horizon their larger), as
``modelgen generate --params F --out G`` writes it, into a folder of the build
cache named by the variant's hash (generated once; the C loop is built for
that folder once, then reused); the others the shipped parameters,
whose horizon is 0 (a late group is refused, WARN_MEASUREMENT_LATE).

Fault specs are ``runtime_py.sim.faults``' (``{rest}``: to the run's end); a run
shortened by ``--duration`` moves late starts into the run as ``study faults``
does (``study.fit_spec``).
"""
from __future__ import annotations

import copy
import hashlib
import json
import tempfile
import warnings
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from modelgen import paths
from modelgen.codegen import generate
from modelgen.params import load_params
from runtime_py.native.compiled import read_constants
from runtime_py.report.metrics import errors
from runtime_py.sim import scenarios
from runtime_py.sim.faults import schedule
from runtime_py.sim.options import SimOptions
from runtime_py.sim.plants import ParametricPlant
from runtime_py.studies.tables import (
    Run, joint_errors, stable_text, status_counts_text, dump_toml, fit_spec, run, truncate,
)

#: how long after a fault's start a run may still show status 0 (s)
DECLARE_WITHIN_S = 0.5
#: e_t bound of a "declared" case that keeps running instead
DECLARED_RUNNING_E_T = 0.02


@dataclass(frozen=True)
class Case:
    """One row: ``faults`` the specs (templates of ``study.fit_spec``),
    ``plant`` "model" (the controller's own), "mismatch" (:func:`combined_mismatch`)
    or "mujoco", ``actuators`` "ideal" or "p16", ``target`` "e_t<=B",
    "declared" or "-"; ``latency`` (legs, IMU) s the controller is generated
    with (None: the shipped parameters)."""

    label: str
    scenario: str
    faults: tuple[str, ...]
    target: str
    plant: str = "model"
    actuators: str = "ideal"
    latency: tuple[float, float] | None = None


def _bias(channels: str, value: float) -> tuple[str, ...]:
    return tuple(f"imu-bias,channel={c},value={value},d={{rest}}" for c in channels.split())


#: the study's cases, in the order of issue 20's table
CASES = (
    Case("no fault", "step", (), "e_t<=0.01"),
    Case("no fault", "dancing", (), "e_t<=0.01"),
    Case("gyro bias 0.05 rad/s on wz, whole run", "step", _bias("wz", 0.05), "e_t<=0.01"),
    Case("gyro bias 0.05 rad/s on wz, whole run", "dancing", _bias("wz", 0.05), "e_t<=0.01"),
    Case("gyro bias 0.05 rad/s on wx, wy, wz", "step", _bias("wx wy wz", 0.05), "e_t<=0.01"),
    Case("gyro bias 0.01 rad/s on wx, wy, wz", "step", _bias("wx wy wz", 0.01), "e_t<=0.01"),
    Case("gyro bias 0.05 rad/s on wz, whole run", "step", _bias("wz", 0.05), "e_t<=0.01",
         plant="mujoco"),
    Case("IMU 5 samples late", "step", ("delay,value=5,group=imu",), "e_t<=0.01",
         latency=(0.0, 0.05)),
    Case("IMU 5 samples late", "dancing", ("delay,value=5,group=imu",), "e_t<=0.01",
         latency=(0.0, 0.05)),
    Case("IMU 10 samples late", "step", ("delay,value=10,group=imu",), "e_t<=0.02",
         latency=(0.0, 0.10)),
    Case("IMU 10 samples late", "dancing", ("delay,value=10,group=imu",), "e_t<=0.02",
         latency=(0.0, 0.10)),
    Case("measurements 5 samples late", "step", ("delay,value=5",), "e_t<=0.02",
         latency=(0.05, 0.05)),
    Case("measurements 5 samples late", "dancing", ("delay,value=5",), "e_t<=0.02",
         latency=(0.05, 0.05)),
    Case("IMU 5 samples late, latency not configured (refused: 17)", "step",
         ("delay,value=5,group=imu",), "-"),
    Case("encoder 2 stuck for 40 s", "step", ("encoder-stuck,leg=2,t=10,d=40",), "e_t<=0.02"),
    Case("encoder 2 stuck from 5 s", "dancing", ("encoder-stuck,leg=2,t=5,d={rest}",),
         "e_t<=0.02"),
    Case("encoder 2 stuck for 40 s", "step", ("encoder-stuck,leg=2,t=10,d=40",), "e_t<=0.02",
         actuators="p16"),
    Case("encoders 2 and 5 stuck from 12 s", "step",
         ("encoder-stuck,leg=2,t=12,d={rest}", "encoder-stuck,leg=5,t=12,d={rest}"),
         "declared"),
    Case("encoders 2 and 5 stuck, IMU out, from 12 s", "step",
         ("encoder-stuck,leg=2,t=12,d={rest}", "encoder-stuck,leg=5,t=12,d={rest}",
          "imu-dropout,t=12,d={rest}"), "declared"),
    Case("gyro stuck from 10 s", "step", ("gyro-stuck,t=10,d={rest}",), "e_t<=0.02"),
    Case("leg 4 at 0.9x its force", "step", ("force-loss,leg=4,value=0.9",), "e_t<=0.02"),
    Case("leg 4 at 1.2x its force", "step", ("force-loss,leg=4,value=1.2",), "e_t<=0.02"),
    Case("leg 4 at 0.7x its force", "step", ("force-loss,leg=4,value=0.7",), "e_t<=0.02"),
    Case("leg 4 at 1.3x its force", "step", ("force-loss,leg=4,value=1.3",), "e_t<=0.02"),
    Case("leg 1 at 0.7x its force", "dancing", ("force-loss,leg=1,value=0.7",), "e_t<=0.02"),
    Case("leg 4 at 1.3x its force", "dancing", ("force-loss,leg=4,value=1.3",), "e_t<=0.02"),
    Case("leg 4 at 0.9x its force", "step", ("force-loss,leg=4,value=0.9",), "e_t<=0.02",
         plant="mujoco"),
    Case("leg 4 at 0.3x its force from 5 s", "step", ("force-loss,leg=4,value=0.3,t=5",),
         "declared"),
    Case("leg 1 reads 3 mm long (calibration offset)", "step",
         ("imu-bias,channel=s1,value=0.003,d={rest}",), "-"),
    Case("mass +30 %, COM 1 cm, inertia x1.5, leg masses +20 %, joints 1 mm", "dancing", (),
         "e_t<=0.02", plant="mismatch"),
)


#: the leg-force sweep: every leg at each of these gains, on each (scenario, actuators)
SWEEP_GAINS = (0.7, 0.8, 0.9, 1.1, 1.2, 1.3)
SWEEPS = (("step", "ideal"), ("dancing", "ideal"), ("step", "p16"), ("dancing", "p16"))
SWEEP_BOUND = 0.02


def combined_mismatch(params) -> dict:
    """The parameter document of the combined mismatch: platform mass x1.3, its
    COM 1 cm off in x, its inertia x1.5, the legs' masses and transverse
    inertias x1.2 (the same legs, heavier), every joint 1 mm off in a fixed
    pseudo-random direction."""
    doc = joint_errors(params.raw, params, size=0.001)
    doc = json.loads(json.dumps(doc))
    plat, legs = doc["platform"], doc["legs"]
    plat["mass"] = plat["mass"] * 1.3
    plat["com_offset"] = [0.01, 0.0, 0.0]
    plat["inertia"] = [[1.5 * v for v in row] for row in plat["inertia"]]
    for key in ("bottom_mass", "top_mass", "bottom_inertia_transverse", "top_inertia_transverse"):
        legs[key] = legs[key] * 1.2
    return doc


def verdict(case: Case, r: Run, fault_start_k: int, dt: float) -> str:
    """"meets", "misses" or "-" (see the module docstring)."""
    if case.target == "-":
        return "-"
    res = r.result
    if res is None or res.t.size == 0:
        return "misses"
    e_final = float(errors(res)[0][-1])
    if case.target == "declared":
        if r.stopped is None and e_final <= DECLARED_RUNNING_E_T:
            return "meets"
        k = fault_start_k + int(round(DECLARE_WITHIN_S / dt))
        status = res.status
        if status is None or k >= status.size:
            return "misses"
        return "meets" if bool(np.all(status[k:] != 0)) else "misses"
    bound = float(case.target.split("<=")[1])
    return "meets" if r.stopped is None and e_final <= bound else "misses"


def _plant(case: Case, params, backend, ref, mismatch_params):

    if case.plant == "mujoco":
        from runtime_py.sim.plant_mujoco import MujocoPlant
        return MujocoPlant(params, ref.xi0)
    if case.plant == "mismatch":
        return ParametricPlant.from_params(backend.model, mismatch_params, ref.xi0, params,
                                           "combined mismatch", driven=case.actuators == "p16")
    return None


#: the files of a generated folder whose bytes name a latency folder
GENERATED_FILES = ("stewart_ctrl_model.c", "stewart_ctrl_model.h", "stewart_fast.c",
                   "stewart_fast.h", "stewart.c", "stewart.h", "stewart_params.h",
                   "manifest.json")


def latency_folder(variant, base: Path) -> Path:
    """The build cache's folder of the latency variant ``variant`` (Params) of
    the code in ``base`` (a generated folder): ``lab-variants/latency-<hash>``,
    the hash that of the variant's parameter file and of ``base``'s files, so
    that a folder made by another generator (another ``base``) is never reused."""

    key = hashlib.sha256(variant.sha256.encode())
    for name in GENERATED_FILES:
        key.update((Path(base) / name).read_bytes())
    return paths.build_root() / "lab-variants" / f"latency-{key.hexdigest()[:16]}"


def latency_variant(params, backend, latency: tuple[float, float], folder: Path | None = None):
    """(params, backend) of the controller generated with the ``[sensors]``
    latencies ``latency`` = (legs, IMU) s, the horizon their larger: the
    parameters with those keys, generated into ``folder`` (what ``modelgen
    generate --params F --out G`` writes; default the build cache's
    ``lab-variants/latency-<hash>``, generated only if missing, the hash that of
    the variant's parameters and of the code ``backend`` was generated from, so
    that a folder made by another generator is never reused); the backend the
    compiled functions of ``backend`` with the variant's constants and folder
    (the model functions do not depend on the latency; the C loop is built
    from the folder)."""



    legs, imu = latency
    variant = params.replace(legs_latency=legs, imu_latency=imu, latency_limit=max(legs, imu))
    if folder is None:                          # generate() replaces a folder atomically
        folder = latency_folder(variant, backend.generated)
        if not (folder / "stewart_params.h").exists():
            generate(variant, folder)
    else:
        generate(variant, folder)
    be = copy.copy(backend)
    be.constants, be.generated, be.params_sha256 = read_constants(folder), folder, variant.sha256
    return variant, be


def study_lab(params, backend, seed: int = 0, duration: float | None = None,
              cases=CASES) -> list[dict]:
    """One row per case: its figures and verdict. ``backend`` a
    ``sim.CompiledBackend`` of ``params``; runs in the C loop, MuJoCo cases in
    the Python loop with the C controller."""


    dt = params.sample_time
    rows = []
    with tempfile.TemporaryDirectory(prefix="stewart-lab-") as tmp:
        path = Path(tmp, "mismatch.toml")
        path.write_text(dump_toml(combined_mismatch(params)))
        with warnings.catch_warnings():        # the controller's inertia, warned already
            warnings.simplefilter("ignore")
            mismatch_params = load_params(path)
        variants = {}
        for case in cases:
            p, be = params, backend
            if case.latency is not None:
                if case.latency not in variants:
                    variants[case.latency] = latency_variant(params, backend, case.latency)
                p, be = variants[case.latency]
            ref = truncate(scenarios.load(case.scenario, dt, params=p), duration, dt)
            span = float(ref.t[-1] - ref.t[0])
            specs = [fit_spec(s, span) for s in case.faults]
            faults = schedule(specs, ref.t.size, dt) if specs else None
            loop = "python" if case.plant == "mujoco" else "c"
            opts = SimOptions(seed=seed, controller="c", loop=loop, actuators=case.actuators)
            plant = _plant(case, params, backend, ref, mismatch_params)
            r = run(ref, p, be, opts, plant=plant, faults=faults)
            k0 = min(faults.windows[i][0] for i in range(len(specs))) if faults else 0
            horizon = int(be.constants.get("STEWART_FUSION_HORIZON_SAMPLES", 0))
            row = {"case": case.label, "scenario": case.scenario,
                   "plant": {"model": "model", "mismatch": "mismatch",
                             "mujoco": "MuJoCo"}[case.plant]
                   + (", P16" if case.actuators == "p16" else "")
                   + (f", horizon {horizon}" if case.latency is not None else ""),
                   "stable": stable_text(r), "target": case.target.replace("<=", " <= "),
                   "verdict": verdict(case, r, k0, dt)}
            if r.result is not None and r.result.t.size:
                e_t = errors(r.result)[0]
                row.update({"final_e_t": float(e_t[-1]), "peak_e_t": float(e_t[k0:].max()),
                            "status": status_counts_text(r.result)
                            if r.result.status is not None else ""})
            rows.append(row)
    return rows


def sweep_row(scenario: str, actuators: str, runs: list[tuple[int, float, Run]]) -> dict:
    """One row for the runs (leg 1-6, gain, run) of a leg-force sweep: the
    first run that stopped, else the largest final e_t and whose it is."""
    n = len(runs)
    row = {"case": f"any one leg at {SWEEP_GAINS[0]:g}..{SWEEP_GAINS[-1]:g}x its force "
                   f"({n} runs)",
           "scenario": scenario, "plant": "model" + (", P16" if actuators == "p16" else ""),
           "target": f"e_t <= {SWEEP_BOUND:g}"}
    stopped = [(leg, g, r) for leg, g, r in runs if r.stopped is not None]
    if stopped:
        leg, g, r = stopped[0]
        row.update({"stable": f"{n - len(stopped)} of {n}; leg {leg} at {g:g}x "
                              f"{stable_text(r)[4:-1]}", "verdict": "misses"})
        return row
    finals = [(float(errors(r.result)[0][-1]), leg, g) for leg, g, r in runs]
    worst, leg, g = max(finals)
    row.update({"stable": f"{n} of {n}", "final_e_t": worst,
                "peak_e_t": f"largest: leg {leg} at {g:g}x",
                "verdict": "meets" if worst <= SWEEP_BOUND else "misses"})
    return row


def study_sweeps(params, backend, seed: int = 0, duration: float | None = None,
                 sweeps=SWEEPS, gains=SWEEP_GAINS) -> list[dict]:
    """One :func:`sweep_row` per (scenario, actuators) of ``sweeps``: every leg
    at every gain of ``gains`` (``force-loss`` from the start), C loop."""

    dt = params.sample_time
    rows = []
    for scenario, actuators in sweeps:
        ref = truncate(scenarios.load(scenario, dt, params=params), duration, dt)
        opts = SimOptions(seed=seed, controller="c", loop="c", actuators=actuators)
        runs = []
        for leg in range(1, 7):
            for g in gains:
                faults = schedule([f"force-loss,leg={leg},value={g:g}"], ref.t.size, dt)
                runs.append((leg, g, run(ref, params, backend, opts, faults=faults)))
        rows.append(sweep_row(scenario, actuators, runs))
    return rows


LAB_COLUMNS = (("case", "case"), ("scenario", "scenario"), ("plant", "plant"),
               ("stable", "stable"), ("final_e_t", "final e_t"),
               ("peak_e_t", "peak e_t after the fault"), ("status", "status:count"),
               ("target", "target"), ("verdict", "verdict"))


def summary(rows: list[dict]) -> str:
    """One line: how many cases meet their figure."""
    judged = [r for r in rows if r["verdict"] != "-"]
    met = sum(r["verdict"] == "meets" for r in judged)
    return f"{met} of {len(judged)} cases meet their figure"
