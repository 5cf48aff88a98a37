"""``runtime_py study lab``: the first-day faults of a real platform, each against
its figure. The verdict rule and the combined mismatch are checked against
independent constructions; the command against its own output's shape."""
from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from runtime_py.cli.main import main as runtime_main
from runtime_py.contracts import WARN_ESTIMATE_LOST, WARN_GATED, WARN_MEASUREMENT_LATE
from runtime_py.studies import lab
from runtime_py.studies.tables import Run

from test_cli_errors import assert_one_error

REPO = Path(__file__).resolve().parent.parent


class _Result:
    """The parts of a SimResult the verdict reads: t, xi, xi_hat, q_des, qd_des, status."""

    def __init__(self, n, status, final_error=0.0):
        self.t = np.arange(n) * 0.01
        self.xi = np.zeros((n, 12))
        self.xi_hat = np.zeros((n, 12))
        self.xi[-1, 0] = final_error
        self.q_des = np.zeros((n, 6))
        self.qd_des = np.zeros((n, 6))
        self.status = np.asarray(status)


def _case(target):
    return lab.Case("x", "step", (), target)


def test_an_e_t_target_needs_a_completed_run_under_its_bound():
    ok = Run(_Result(100, np.zeros(100), final_error=0.009), None)
    high = Run(_Result(100, np.zeros(100), final_error=0.011), None)
    stopped = Run(_Result(100, np.zeros(100), final_error=0.001), "leg 1 left its limits")
    assert lab.verdict(_case("e_t<=0.01"), ok, 0, 0.01) == "meets"
    assert lab.verdict(_case("e_t<=0.01"), high, 0, 0.01) == "misses"
    assert lab.verdict(_case("e_t<=0.01"), stopped, 0, 0.01) == "misses"
    assert lab.verdict(_case("-"), stopped, 0, 0.01) == "-"


def test_declared_means_no_status_0_from_half_a_second_after_the_fault():
    n, k0 = 300, 100                    # fault at sample 100, 0.01 s samples
    late = int(round(lab.DECLARE_WITHIN_S / 0.01))
    status = np.zeros(n, dtype=int)
    status[k0 + late:] = WARN_ESTIMATE_LOST   # declared exactly 0.5 s after the fault
    stopped = "leg 2 left its limits"
    assert lab.verdict(_case("declared"), Run(_Result(n, status, 1.0), stopped), k0, 0.01) \
        == "meets"
    status[k0 + late] = 0               # one sample of status 0 inside the window
    assert lab.verdict(_case("declared"), Run(_Result(n, status, 1.0), stopped), k0, 0.01) \
        == "misses"
    status[:] = 0
    status[k0 + late: n - 1] = WARN_GATED     # status 0 again at the stop: not declared
    assert lab.verdict(_case("declared"), Run(_Result(n, status, 1.0), stopped), k0, 0.01) \
        == "misses"
    # a run that keeps running within the bound needs no declaration
    assert lab.verdict(_case("declared"), Run(_Result(n, np.zeros(n), 0.015), None), k0,
                       0.01) == "meets"
    assert lab.verdict(_case("declared"), Run(_Result(n, np.zeros(n), 0.025), None), k0,
                       0.01) == "misses"


def test_a_sweep_row_names_the_first_stop_or_the_worst_run():
    def r(final, stopped=None):
        return Run(_Result(10, np.zeros(10), final), stopped)
    runs = [(1, 0.7, r(0.004)), (2, 1.3, r(0.019)), (3, 0.9, r(0.002))]
    row = lab.sweep_row("step", "ideal", runs)
    assert (row["verdict"], row["final_e_t"], row["peak_e_t"]) == \
        ("meets", 0.019, "largest: leg 2 at 1.3x")
    runs[2] = (3, 0.9, r(0.021))
    assert lab.sweep_row("step", "ideal", runs)["verdict"] == "misses"
    runs[0] = (1, 0.7, r(0.001, "leg 1 is 0.47 m long"))
    row = lab.sweep_row("dancing", "p16", runs)
    assert row["verdict"] == "misses" and row["stable"].startswith("2 of 3; leg 1 at 0.7x stops")
    assert row["plant"] == "model, P16"


def test_the_combined_mismatch_is_the_one_named(params):
    doc = lab.combined_mismatch(params)
    raw = params.raw
    assert doc["platform"]["mass"] == pytest.approx(1.3 * raw["platform"]["mass"])
    assert doc["platform"]["com_offset"] == [0.01, 0.0, 0.0]
    assert np.allclose(doc["platform"]["inertia"], 1.5 * np.asarray(raw["platform"]["inertia"]))
    for key in ("bottom_mass", "top_mass", "bottom_inertia_transverse", "top_inertia_transverse"):
        assert doc["legs"][key] == pytest.approx(1.2 * raw["legs"][key])
    for key, joints in (("base_joints", params.base_joints),
                        ("platform_joints", params.platform_joints)):
        moved = np.linalg.norm(np.asarray(doc["geometry"][key]) - joints, axis=1)
        assert np.allclose(moved, 0.001, rtol=1e-12), key
    assert raw["platform"]["com_offset"] != [0.01, 0.0, 0.0]   # the controller's is untouched


def test_lab_refuses_options_that_do_not_apply(capsys):
    assert_one_error(capsys, runtime_main(["study", "lab", "--scenario", "step"]), 2,
                     "--scenario does not apply")
    assert_one_error(capsys, runtime_main(["study", "lab", "--controller", "c"]), 2,
                     "--controller does not apply")
    assert_one_error(capsys, runtime_main(["study", "lab", "--seed", "-1"]), 2, "--seed")
    assert_one_error(capsys, runtime_main(["study", "lab", "--duration", "0"]), 2, "--duration")


@pytest.mark.slow
def test_lab_prints_every_case_with_a_verdict(capsys):
    """Two seconds of each case: every row, a verdict each, and the summary count."""
    assert runtime_main(["study", "lab", "--markdown", "--duration", "2"]) == 0
    out = capsys.readouterr().out.splitlines()
    rows = [line for line in out if line.startswith("| ") and not line.startswith("| case")]
    assert len(rows) == len(lab.CASES) + len(lab.SWEEPS)
    verdicts = [line.rstrip(" |").rsplit("| ", 1)[1] for line in rows]
    assert set(verdicts) <= {"meets", "misses", "-"}
    judged = [v for v in verdicts if v != "-"]
    assert out[-1] == f"{judged.count('meets')} of {len(judged)} cases meet their figure"


def test_each_case_runs_on_the_plant_it_names(params, compiled, tmp_path):
    from types import SimpleNamespace

    from modelgen import plant as mp
    from modelgen.params import load_params
    from runtime_py.sim import scenarios
    from runtime_py.sim.plant_mujoco import MujocoPlant
    from runtime_py.studies.tables import dump_toml

    assert {c.plant for c in lab.CASES} == {"model", "mismatch", "mujoco"}
    ref = scenarios.load("step", params.sample_time, params=params)
    path = tmp_path / "mismatch.toml"
    path.write_text(dump_toml(lab.combined_mismatch(params)))
    other = load_params(path)
    backend = SimpleNamespace(model=compiled)
    assert isinstance(lab._plant(lab.Case("x", "step", (), "-", plant="mujoco"), params,
                                 backend, ref, other), MujocoPlant)
    assert lab._plant(lab.Case("x", "step", (), "-"), params, backend, ref, other) is None
    plant = lab._plant(lab.Case("x", "step", (), "-", plant="mismatch"), params, backend, ref,
                       other)
    mass = mp.index("platform.mass")
    assert plant.theta[mass] == pytest.approx(1.3 * params.platform_mass)
    assert plant.params_sha256 == other.sha256


@pytest.mark.slow
def test_a_latency_case_runs_the_controller_generated_for_its_latency(params, compiled):
    """A case with ``latency`` runs a controller generated with it (the horizon
    the larger latency): its late IMU is fused (no WARN_MEASUREMENT_LATE), while
    the same fault on the shipped parameters (horizon 0) is refused on every
    sample (WARN_MEASUREMENT_LATE);
    the study stays seeded (the same rows twice)."""
    from runtime_py.sim.backends import CompiledBackend

    cases = [c for c in lab.CASES if c.label == "IMU 10 samples late" and c.scenario == "step"]
    cases += [c for c in lab.CASES if c.label.startswith("IMU 5 samples late, latency not")]
    assert len(cases) == 2 and cases[0].latency == (0.0, 0.10) and cases[1].latency is None
    backend = CompiledBackend(compiled)
    rows = lab.study_lab(params, backend, seed=0, duration=3.0, cases=cases)
    configured, shipped = rows
    print(f"\n{configured}\n{shipped}")
    assert configured["plant"] == "model, horizon 10" and shipped["plant"] == "model"
    late = str(WARN_MEASUREMENT_LATE)
    assert f"{late}:" not in configured["status"] and configured["stable"] == "yes"
    counts = dict(item.split(":") for item in shipped["status"].split())
    assert int(counts[late]) >= 300 - 5            # every sample from the IMU's first arrival
    assert lab.study_lab(params, backend, seed=0, duration=3.0, cases=cases[:1]) == rows[:1]


def test_a_latency_folder_is_named_by_the_code_it_is_made_from(params, tmp_path):
    """The same variant of other generated code (another generator's, a
    regenerated stewart_params.h) gets another folder; the same code, the same
    folder; another latency, another folder."""
    import shutil

    from modelgen import paths

    base = tmp_path / "base"
    shutil.copytree(REPO / "generated", base)
    variant = params.replace(legs_latency=0.0, imu_latency=0.05, latency_limit=0.05)
    folder = lab.latency_folder(variant, base)
    assert folder.parent == paths.build_root() / "lab-variants"
    assert lab.latency_folder(variant, REPO / "generated") == folder
    for name in lab.GENERATED_FILES:
        other = tmp_path / f"other-{name}"
        shutil.copytree(base, other)
        with open(other / name, "a") as fh:
            fh.write("\n")
        assert lab.latency_folder(variant, other) != folder, name
    later = params.replace(legs_latency=0.0, imu_latency=0.10, latency_limit=0.10)
    assert lab.latency_folder(later, base) != folder
