"""Monte Carlo studies (runtime_py mc, runtime_py/studies): runs reproducible per
seed whatever runs them (this process, worker processes, a Dask LocalCluster),
an interrupted study resumed without a run done twice, the folder's spec
guarded, the plant perturbed through the one seam, one error line per mistake.
Tiny runs: the first second or so of "step"."""
from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest

from runtime_py.cli.main import main

from test_cli_errors import assert_one_error

REPO = Path(__file__).resolve().parent.parent
FAULT = "encoder-spike,t=0.5,leg=3,value=0.05"
BASE = ["mc", "step", "--duration", "1", "--no-plots", "--fault", FAULT]


def records(folder: Path) -> dict[int, dict]:
    """The runs of a study folder by index, without their wall and CPU times."""
    out = {}
    for line in (folder / "runs.jsonl").read_text().splitlines():
        r = json.loads(line)
        r.pop("wall_s"), r.pop("cpu_s")
        assert r["index"] not in out, f"run {r['index']} written twice"
        out[r["index"]] = r
    return out


@pytest.fixture(scope="module")
def reference(tmp_path_factory):
    """Six runs in this process (--workers 1): the runs every other way must give."""
    out = tmp_path_factory.mktemp("mc") / "ref"
    assert main(BASE + ["--runs", "6", "--workers", "1", "--out", str(out)]) == 0
    return records(out)


@pytest.mark.slow
def test_runs_have_their_own_seeds_and_the_seed_reproduces_a_run(reference, params, compiled):
    from runtime_py.sim import scenarios
    from runtime_py.sim.faults import schedule
    from runtime_py.report.metrics import errors
    from runtime_py.sim.backends import CompiledBackend
    from runtime_py.sim.loop import simulate
    from runtime_py.sim.options import SimOptions
    from runtime_py.studies.tables import truncate

    assert len({r["seed"] for r in reference.values()}) == 6
    assert len({r["e_l_rms"] for r in reference.values()}) == 6       # the noise differs
    assert all(r["loop"] == "c" and r["stopped"] is None for r in reference.values())
    # run 4 again, by hand, from its recorded seed (what `sim --seed` does)
    ref = truncate(scenarios.load("step", params.sample_time), 1.0, params.sample_time)
    res = simulate(ref, params, CompiledBackend(compiled),       # the default: the C loop
                   SimOptions(seed=reference[4]["seed"], controller="c", loop="c"),
                   faults=schedule([FAULT], ref.t.size, params.sample_time))
    e_t, e_l = errors(res)
    assert reference[4]["e_t_rms"] == float(np.sqrt(np.mean(e_t ** 2)))
    assert reference[4]["e_l_final"] == float(e_l[-1])
    assert reference[4]["peak_force"] == float(np.abs(res.F).max())


def test_another_study_seed_gives_other_runs(reference, tmp_path):
    assert main(BASE + ["--runs", "2", "--workers", "1", "--seed", "1",
                        "--out", str(tmp_path / "s1")]) == 0
    other = records(tmp_path / "s1")
    assert {r["seed"] for r in other.values()}.isdisjoint(r["seed"] for r in reference.values())


@pytest.mark.slow
def test_two_worker_processes_give_the_same_runs(reference, tmp_path):
    assert main(BASE + ["--runs", "6", "--workers", "2", "--out", str(tmp_path / "w2")]) == 0
    assert records(tmp_path / "w2") == reference


@pytest.mark.slow
def test_a_dask_local_cluster_gives_the_same_runs(reference, tmp_path):
    from distributed import LocalCluster

    with LocalCluster(n_workers=2, threads_per_worker=1, processes=True,
                      dashboard_address=None) as cluster:
        assert main(BASE + ["--runs", "6", "--dask", cluster.scheduler_address,
                            "--out", str(tmp_path / "dask")]) == 0
    assert records(tmp_path / "dask") == reference


def test_more_runs_extend_a_study_and_its_first_runs_stay(reference, tmp_path, capsys):
    out = tmp_path / "grow"
    assert main(BASE + ["--runs", "2", "--workers", "1", "--out", str(out)]) == 0
    first = (out / "runs.jsonl").read_text()
    capsys.readouterr()
    assert main(BASE + ["--runs", "6", "--workers", "1", "--out", str(out)]) == 0
    assert "(2 done before, 4 to run)" in capsys.readouterr().out
    assert (out / "runs.jsonl").read_text().startswith(first)
    assert records(out) == reference


def _sigint_at_default() -> None:
    signal.signal(signal.SIGINT, signal.SIG_DFL)


@pytest.mark.slow
def test_an_interrupted_study_resumes_without_a_run_done_twice(tmp_path):
    """Ctrl-C (SIGINT) in the middle of a study on two workers, then the same command."""
    out = tmp_path / "int"
    N = 400
    # enough runs of enough samples (about 20 ms a run of 30 s, 4 s in all on two workers)
    # that the C loop is still busy when Ctrl-C comes, a few ms after the third record,
    # also on a loaded machine late in the suite
    cmd = [sys.executable, "-m", "runtime_py", "mc", "step", "--duration", "30", "--runs", str(N),
           "--workers", "2", "--no-plots", "--out", str(out)]
    env = dict(os.environ, PYTHONPATH=str(REPO))
    # Ctrl-C as a terminal's foreground job gets it: SIGINT at its default. A suite
    # started in the background of a non-interactive shell (or under nohup) ignores
    # SIGINT, the study inherits that, rightly takes no notice and runs to the end
    # (exit 0: the failure this once showed on a fresh clone)
    proc = subprocess.Popen(cmd, env=env, stdout=subprocess.PIPE, stderr=subprocess.PIPE,
                            text=True, preexec_fn=_sigint_at_default)
    runs = out / "runs.jsonl"
    deadline = time.monotonic() + 120
    while not (runs.exists() and runs.read_text().count("\n") >= 3):
        assert proc.poll() is None and time.monotonic() < deadline, proc.communicate()
        time.sleep(0.01)
    proc.send_signal(signal.SIGINT)
    stdout, stderr = proc.communicate(timeout=120)
    assert proc.returncode == 130, stderr
    assert "Traceback" not in stderr, stderr
    kept = records(out)
    assert 3 <= len(kept) < N and f"interrupted: {len(kept)} of {N} runs" in stdout
    before = runs.read_text()
    again = subprocess.run(cmd, env=env, capture_output=True, text=True, timeout=300)
    assert again.returncode == 0, again.stderr
    assert f"({len(kept)} done before, {N - len(kept)} to run)" in again.stdout
    assert runs.read_text().startswith(before)            # nothing rewritten
    final = records(out)                                   # each index once
    assert sorted(final) == list(range(N))
    # the same runs as an uninterrupted study of the first of them
    assert main(["mc", "step", "--duration", "30", "--runs", "5", "--workers", "1",
                 "--no-plots", "--out", str(tmp_path / "clean")]) == 0
    clean = records(tmp_path / "clean")
    assert all(final[i] == clean[i] for i in clean)


def test_a_last_line_cut_short_is_done_again(tmp_path):
    from runtime_py.studies.store import StoreError, StudyFolder

    spec = {"study": "runs", "seed": 0}
    folder = StudyFolder(tmp_path / "s", spec)
    assert folder.open() == {}
    folder.append({"index": 0, "x": 1.5})
    folder.append({"index": 2, "x": 2.5})
    with folder.runs_path.open("a") as fh:
        fh.write('{"index": 1, "x"')                       # the crash
    assert sorted(StudyFolder(tmp_path / "s", spec).open()) == [0, 2]
    folder.append({"index": 1, "x": 3.5})
    assert StudyFolder(tmp_path / "s", spec).open()[1] == {"index": 1, "x": 3.5}
    # a damaged line that is not the last is not guessed at
    text = folder.runs_path.read_text().splitlines()
    folder.runs_path.write_text("\n".join([text[0], "garbage", *text[1:]]) + "\n")
    with pytest.raises(StoreError, match="line 2 is not a run record"):
        StudyFolder(tmp_path / "s", spec).open()


def test_a_folder_of_another_spec_is_refused_and_left_as_it_is(tmp_path, capsys):
    out = tmp_path / "study"
    assert main(BASE + ["--runs", "1", "--workers", "1", "--out", str(out)]) == 0
    before = {p.name: p.read_bytes() for p in out.iterdir()}
    capsys.readouterr()
    code = main(BASE + ["--runs", "1", "--workers", "1", "--seed", "7", "--out", str(out)])
    assert_one_error(capsys, code, 2, "holds a study of another spec", "seed = 0 there, 7 here")
    code = main(BASE[:-2] + ["--runs", "1", "--workers", "1", "--out", str(out)])
    assert_one_error(capsys, code, 2, "another spec", "faults")
    assert {p.name: p.read_bytes() for p in out.iterdir()} == before
    (tmp_path / "mine").mkdir()
    (tmp_path / "mine" / "notes.txt").write_text("mine")
    code = main(BASE + ["--runs", "1", "--out", str(tmp_path / "mine")])
    assert_one_error(capsys, code, 2, "no spec.json")
    assert sorted(p.name for p in (tmp_path / "mine").iterdir()) == ["notes.txt"]


@pytest.mark.parametrize("args,fragment", [
    (["--vary", "platform.mas=0.1"], "has no mas in [platform] (numbers there: mass"),
    (["--vary", "platform.mass"], "expected KEY=SPREAD"),
    (["--vary", "platform.mass=1.5"], "0 < SPREAD < 1"),
    (["--vary", "platform.mass=x"], "is not a number"),
    (["--vary", "sensors.leg_length_std=0.1"], "[sensors] is not a table of the plant"),
    (["--vary", "legs.energy=0.1"], "is not a number"),
    (["--vary", "legs.min_length=0.5"], "at 1.5 x nominal the parameters are invalid"),
    (["--vary", "platform.mass=0.1", "--vary", "platform.mass=0.2"], "given twice"),
    (["--fault", "imu-dropout,t=99"], "--fault: "),
    (["--duration", "-1"], "--duration must be > 0"),
    (["--controller", "c", "--runs", "2"], None),
])
def test_a_bad_option_is_one_error_line_and_nothing_is_written(args, fragment, tmp_path, capsys):
    scenario = "consistency" if fragment is None else "step"
    code = main(["mc", scenario, "--out", str(tmp_path / "o")] + args)
    assert_one_error(capsys, code, 2, fragment or "only the Python controller")
    assert not (tmp_path / "o").exists()


@pytest.mark.slow
def test_an_unreachable_dask_scheduler_is_one_error_line(tmp_path, capsys, monkeypatch):
    monkeypatch.setattr("runtime_py.studies.mc.DASK_CONNECT_TIMEOUT_S", 1.0)
    code = main(BASE + ["--runs", "1", "--dask", "tcp://127.0.0.1:9", "--out",
                        str(tmp_path / "o")])
    assert_one_error(capsys, code, 2, "--dask tcp://127.0.0.1:9: cannot connect")


def test_variants_are_uniform_within_the_spread(params):
    from runtime_py.studies.mc import run_seeds
    from runtime_py.studies.variants import Vary, draw_variant

    varies = [Vary("platform.mass", 0.1), Vary("platform.inertia", 0.2)]
    draws = [draw_variant(varies, params, run_seeds(3, i)[1]) for i in range(4000)]
    mass = np.array([d[0][1] for d in draws]) / params.raw["platform"]["mass"] - 1
    assert mass.min() >= -0.1 and mass.max() <= 0.1
    assert abs(mass.mean()) < 0.005
    assert abs(mass.std() / (0.1 / np.sqrt(3)) - 1) < 0.05        # uniform: spread / sqrt(3)
    inertia = np.array([d[1][1] for d in draws])                    # scaled as a whole
    ratio = inertia / np.array(params.raw["platform"]["inertia"])
    assert np.allclose(ratio, ratio[:, :1, :1])
    assert abs(np.corrcoef(mass, ratio[:, 0, 0])[0, 1]) < 0.05     # independent draws
    assert draws[17] == draw_variant(varies, params, run_seeds(3, 17)[1])


@pytest.mark.slow
def test_a_varied_plant_is_the_variants_physics(params, compiled):
    """plant_for (the seam): a platform 50 % heavier sinks under the nominal
    holding forces that keep the nominal plant at rest, and a run on it differs."""
    from runtime_py.sim.plants import GeneratedPlant
    from runtime_py.studies import mc
    from runtime_py.studies.variants import plant_for

    heavy = (("platform.mass", params.raw["platform"]["mass"] * 1.5),)   # study mismatch's
    xi0 = np.concatenate([params.home_pose, np.zeros(6)])
    hold = compiled.constants["STEWART_HOME_HOLDING_FORCES"]
    z = {}
    for name, plant in (("nominal", GeneratedPlant(compiled, xi0)),
                        ("heavy", plant_for(heavy, params, xi0))):
        for _ in range(20):
            plant.step(hold)
        z[name] = plant.state[2] - xi0[2]
    assert abs(z["nominal"]) < 1e-9
    # free fall of the extra third of the weight, 0.2 s: about -g/3 t^2/2 = -0.065 m
    assert z["heavy"] < -0.03
    # with the compiled model: the parametric plant (nothing compiled), the same physics
    fast = plant_for(heavy, params, xi0, compiled)
    assert type(fast).__name__ == "ParametricPlant"
    for _ in range(20):
        fast.step(hold)
    assert abs(fast.state[2] - xi0[2] - z["heavy"]) < 1e-12
    assert plant_for((), params, xi0) is None
    base = mc.RunSpec(0, 5, (), (), "step", 0.5, "python", False,
                      (REPO / "modelgen" / "default_params.toml").read_text(),
                      "default_params.toml", str(REPO / "generated"))
    nominal = mc.run_one(base)
    varied = mc.run_one(mc.RunSpec(**{**base.__dict__, "variant": heavy}))
    assert varied["variant"] == {"platform.mass": heavy[0][1]} and nominal["variant"] == {}
    assert varied["e_t_final"] != nominal["e_t_final"]


@pytest.mark.slow
def test_the_consistency_study_writes_its_report(tmp_path, capsys):
    out = tmp_path / "c"
    code = main(["mc", "consistency", "--runs", "3", "--duration", "1", "--workers", "1",
                 "--out", str(out)])
    text = capsys.readouterr().out
    assert code in (0, 1)
    line = [x for x in text.splitlines() if x.startswith("consistency: ")]
    assert len(line) == 1 and line[0].split()[1] == ("PASS:" if code == 0 else "FAIL:")
    figures = json.loads((out / "consistency.json").read_text())
    assert figures["runs"] == 3 and figures["samples"] == 101 and figures["n_state"] == 12
    assert len(figures["nees_mean_k"]) == 101
    assert {p.name for p in out.iterdir()} >= {"consistency.png", "histograms.png",
                                                "summary.txt", "spec.json", "runs.jsonl"}


def test_each_run_gets_its_own_variant_and_the_spec_records_the_spreads(params, tmp_path):
    from runtime_py.studies import mc
    from runtime_py.studies.variants import Vary

    study = mc.Study("step", 3, params, None, REPO / "generated", tmp_path / "v",
                     varies=[Vary("platform.mass", 0.2), Vary("legs.top_mass", 0.1)])
    specs = mc.run_specs(study, [0, 1, 2])
    mass = [dict(s.variant)["platform.mass"] / params.raw["platform"]["mass"] for s in specs]
    top = [dict(s.variant)["legs.top_mass"] / params.raw["legs"]["top_mass"] for s in specs]
    assert len(set(mass)) == 3 and all(0.8 <= m <= 1.2 for m in mass)
    assert len(set(top)) == 3 and all(0.9 <= m <= 1.1 for m in top)
    assert mc.run_specs(study, [1])[0] == specs[1]              # by index, not by order
    spec = mc.study_spec(study)
    assert spec["vary"] == [["platform.mass", 0.2], ["legs.top_mass", 0.1]]
    assert spec["distribution"] == "uniform" and spec["params_sha256"] == params.sha256


@pytest.mark.slow
def test_a_csv_scenario_is_named_by_its_contents(tmp_path, capsys):
    path = tmp_path / "hover.csv"
    rows = [f"{t:.2f},0,0,0.34,0,0,0" for t in np.arange(0, 0.5 + 1e-9, 0.01)]
    path.write_text("t,x,y,z,phi,theta,psi\n" + "\n".join(rows) + "\n")
    out = tmp_path / "csv"
    assert main(["mc", str(path), "--runs", "2", "--workers", "1", "--no-plots",
                 "--out", str(out)]) == 0
    spec = json.loads((out / "spec.json").read_text())
    assert spec["scenario"] == "hover.csv"
    assert spec["scenario_sha256"] == __import__("hashlib").sha256(path.read_bytes()).hexdigest()
    assert all(r["n_samples"] == 51 for r in records(out).values())
    path.write_text(path.read_text().replace(",0.34,", ",0.35,"))     # another trajectory
    capsys.readouterr()
    code = main(["mc", str(path), "--runs", "2", "--workers", "1", "--out", str(out)])
    assert_one_error(capsys, code, 2, "another spec", "scenario_sha256")
