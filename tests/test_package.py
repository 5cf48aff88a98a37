"""The installed package works outside the repository and writes nothing into
site-packages: built with `python -m build`, installed from the wheel into a
fresh virtual environment, run from a temporary folder."""
from __future__ import annotations

import json
import os
import subprocess
import sys
import sysconfig
import venv
import zipfile
from pathlib import Path

import pytest

pytestmark = pytest.mark.package   # the tier: the wheel, built and installed

REPO = Path(__file__).resolve().parent.parent


def _run(cmd, **kw):
    proc = subprocess.run([str(c) for c in cmd], capture_output=True, text=True, **kw)
    assert proc.returncode == 0, f"{cmd}:\n{proc.stdout[-3000:]}\n{proc.stderr[-3000:]}"
    return proc


@pytest.fixture(scope="module")
def dist(tmp_path_factory):
    out = tmp_path_factory.mktemp("dist")
    # no isolation: the set-up's own setuptools and build, no download
    _run([sys.executable, "-m", "build", "--no-isolation", "--outdir", out, REPO], cwd=out)
    wheel = next(out.glob("*.whl"))
    sdist = next(out.glob("*.tar.gz"))
    return wheel, sdist


def test_wheel_and_sdist_carry_what_the_commands_need(dist):
    import tarfile

    wheel, sdist = dist
    names = set(zipfile.ZipFile(wheel).namelist())
    for need in ("modelgen/default_params.toml", "modelgen/templates/stewart_params.h.j2",
                 "modelgen/shipped/generated/stewart.c",
                 "modelgen/shipped/generated/stewart_ctrl_model.c",
                 "modelgen/shipped/generated/stewart_ctrl_model.h",
                 "modelgen/shipped/generated/manifest.json",
                 "modelgen/shipped/generated/stewart_params.h",
                 "modelgen/shipped/runtime_c/CMakeLists.txt",
                 "modelgen/shipped/runtime_c/src/controller/api.c",
                 "modelgen/shipped/runtime_c/cmake/myrio-toolchain.cmake",
                 "modelgen/shipped/runtime_c/cmake/stewart_controller.map",
                 "modelgen/shipped/runtime_c/tools/stewart_replay.c"):
        assert need in names, need
    # the shipped code is the committed code, byte for byte
    with zipfile.ZipFile(wheel) as z:
        for name in ("stewart.c", "stewart_ctrl_model.c"):
            assert z.read(f"modelgen/shipped/generated/{name}") == (REPO / "generated" /
                                                                    name).read_bytes()
    members = {m.split("/", 1)[1] for m in tarfile.open(sdist).getnames() if "/" in m}
    for need in ("generated/stewart.c", "generated/stewart_ctrl_model.c",
                 "runtime_c/CMakeLists.txt", "modelgen/exact.py",
                 "tests/test_package.py", "pyproject.toml"):
        assert need in members, need


@pytest.fixture(scope="module")
def installed(dist, tmp_path_factory):
    """A fresh venv with the wheel; its dependencies come from the test's own
    environment through a path entry (no download), the package from the wheel."""
    wheel, _ = dist
    env_dir = tmp_path_factory.mktemp("venv")
    venv.create(env_dir, with_pip=False)
    py = env_dir / "bin" / "python"
    site = Path(_run([py, "-c", "import sysconfig; print(sysconfig.get_path('purelib'))"])
                .stdout.strip())
    # a plain path line: the editable install's finder (a .pth there) is not run
    (site / "zz_dependencies.pth").write_text(sysconfig.get_path("purelib") + "\n")
    _run([sys.executable, "-m", "pip", "--python", py, "install", "--no-deps", "--quiet", wheel])
    return env_dir, site


def _tree(folder: Path) -> dict[str, int]:
    return {str(p.relative_to(folder)): p.stat().st_mtime_ns
            for p in folder.rglob("*") if p.is_file() and "__pycache__" not in p.parts}


def test_installed_package_runs_outside_the_repository(installed, tmp_path, build_tmp):
    env_dir, site = installed
    bin_dir = env_dir / "bin"
    work = tmp_path / "work"
    work.mkdir()
    # the user's cache (the C builds), in this clone's build folder (removed after):
    # the suite's compiler cache (tests/conftest.py, paths relative to the clone)
    # then serves the generated code's compiles the suite's own builds made
    cache = build_tmp("package-user-cache-")
    env = dict(os.environ, XDG_CACHE_HOME=str(cache))
    env.pop("PYTHONPATH", None)
    where = _run([bin_dir / "python", "-c", "import modelgen, runtime_py; "
                  "print(modelgen.__file__); print(runtime_py.__file__)"], cwd=work, env=env)
    for line in where.stdout.split():
        assert Path(line).is_relative_to(site), line        # the wheel's code, not the repo's
    before = _tree(site)

    params = work / "heavier.toml"
    params.write_text((REPO / "modelgen" / "default_params.toml").read_text()
                      .replace("mass = 0.528", "mass = 0.6"))
    _run([bin_dir / "modelgen", "generate", "--params", params, "--out", "gen"], cwd=work, env=env)
    man = json.loads((work / "gen" / "manifest.json").read_text())
    assert man["params_sha256"] != json.loads(
        (REPO / "generated" / "manifest.json").read_text())["params_sha256"]
    sim = _run([bin_dir / "runtime-py", "sim", "dancing", "--params", params, "--generated", "gen",
                "--no-plots", "--json", "m.json"], cwd=work, env=env)
    assert (work / "out" / "dancing" / "timeseries.csv").is_file(), sim.stdout
    assert json.loads((work / "m.json").read_text())["e_t_final"] < 0.02
    # the C controller's loop: CMake builds the shipped sources into the user cache
    c = _run([bin_dir / "runtime-py", "sim", "dancing", "--params", params, "--generated", "gen",
              "--no-plots", "--controller", "c", "--out", "c-run"], cwd=work, env=env)
    assert (work / "c-run" / "timeseries.csv").is_file(), c.stdout
    assert list(cache.rglob("libstewart_controller.so"))
    # the log replayed through the C controller built from the shipped sources
    rep = _run([bin_dir / "runtime-py", "replay", "out/dancing/timeseries.csv", "--params", params,
                "--generated", "gen"], cwd=work, env=env)
    assert "replay: PASS" in rep.stdout, rep.stdout
    _run([bin_dir / "modelgen", "check", "--params", params, "--out", "gen"], cwd=work, env=env)
    # the default platform from the shipped copy, with no generated/ here
    empty = tmp_path / "empty"
    empty.mkdir()
    _run([bin_dir / "runtime-py", "sim", "dancing", "--no-plots", "--out", "o"], cwd=empty, env=env)
    assert _tree(site) == before, "a command wrote into site-packages"
