"""One compile of the generated code per target (issue 13, section 4), and the
controller libraries on the controller's generated functions alone (issue 24).

The host consumers of the generated C files (``stewart_ctrl_model.c``,
the controller's functions, and ``stewart.c``, the others: the Python
runtime's library, the C controller library, the C loop's library, the board
program) link the objects of one CMake host build; every compile of one is
counted by the compiler launcher of ``runtime_py.bench.edit``
(CMAKE_C_COMPILER_LAUNCHER).
The builds here are -O0 (the quickest compile; the sharing does not depend on
the flags), in the build folder ``build_library`` and ``build`` use for a copy
of the shipped generated folder, removed at the end.
"""
from __future__ import annotations

import json
import os
import re
import shutil
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from runtime_py.bench.edit import compile_logger, compiles
from runtime_py.native.c_build import SOURCE, build, build_dir
from runtime_py.native.compiled import MODEL_LIBRARY, CompiledModel, build_library

REPO = Path(__file__).resolve().parent.parent
#: the CMake targets of the other host consumers
CONSUMERS = ["stewart_controller", "stewart_sim", "stewart_board"]
#: the object libraries of the generated C files (the controller's, the others)
GENERATED_TARGETS = ("stewart_controller_generated_objects", "stewart_generated_objects")
#: the generated C files, the controller's first
GENERATED_SOURCES = ("stewart_ctrl_model.c", "stewart.c")


@pytest.fixture
def fresh(tmp_path):
    """(generated copy, its host build folder configured -O0 with the counting
    launcher, the launcher's log)."""
    gen = tmp_path / "generated"
    shutil.copytree(REPO / "generated", gen)
    out = build_dir("host", gen)
    shutil.rmtree(out, ignore_errors=True)
    launcher, log = compile_logger(tmp_path)
    _configure(out, gen, "-O0", launcher)
    yield gen, out, log
    shutil.rmtree(out, ignore_errors=True)


def _configure(out: Path, gen: Path, opt: str, launcher=None):
    cmd = ["cmake", "-S", str(SOURCE), "-B", str(out), "-DCMAKE_BUILD_TYPE=Release",
           f"-DSTEWART_GENERATED_DIR={gen.resolve()}", f"-DSTEWART_OPT_FLAGS={opt}",
           f"-DSTEWART_GENERATED_OPT_FLAGS={opt.split()[0]}"]
    if launcher is not None:
        cmd.append(f"-DCMAKE_C_COMPILER_LAUNCHER={launcher}")
    proc = subprocess.run(cmd, capture_output=True, text=True)
    assert proc.returncode == 0, proc.stderr[-3000:]


def _fl_forces(lib: Path, gen: Path, compiled, params):
    """fl_forces at the home pose from ``lib`` and from the shipped library."""
    args = (params.home_pose, np.zeros(6), np.zeros(6))
    return CompiledModel(gen, library=lib).fl_forces(*args), compiled.fl_forces(*args)


def _two_at_once(gen: Path, libs: Path) -> Path:
    """The Python library of ``gen`` asked for by two processes at the same
    time: the build folder's lock makes them take turns; one library."""
    code = ("import sys; from runtime_py.native.compiled import build_library; "
            "print(build_library(sys.argv[1], sys.argv[2]))")
    procs = [subprocess.Popen([sys.executable, "-c", code, str(gen), str(libs)],
                              stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
                              cwd=REPO) for _ in range(2)]
    results = [p.communicate() + (p.returncode,) for p in procs]
    assert all(rc == 0 for _, _, rc in results), results
    paths = {stdout.strip() for stdout, _, _ in results}
    assert len(paths) == 1
    lib = Path(paths.pop())
    assert lib.is_file() and [p.name for p in libs.iterdir()] == [lib.name]
    return lib


@pytest.mark.slow
def test_every_host_consumer_links_the_one_compile(fresh, tmp_path, compiled, params):
    gen, out, log = fresh
    libs = tmp_path / "py"
    lib = _two_at_once(gen, libs)                      # the Python runtime's library
    assert compiles(log) == 2                          # each generated file once
    mine, shipped = _fl_forces(lib, gen, compiled, params)
    assert np.array_equal(mine, shipped)               # the same code, every function there
    build("host", gen, targets=CONSUMERS)              # controller, C loop, board program
    assert compiles(log) == 2
    for f in (MODEL_LIBRARY, "libstewart_controller.so", "sim/libstewart_sim.so",
              "board/stewart_board"):
        assert (out / f).is_file(), f
    # unchanged: nothing recompiles, the same library
    assert build_library(gen, libs) == lib
    build("host", gen, targets=CONSUMERS)
    assert compiles(log) == 2

    # a changed source recompiles once, for every consumer, and renames the library
    with open(gen / "stewart.c", "a") as fh:
        fh.write("int stewart_edited_marker(void) { return 7; }\n")
    edited = build_library(gen, libs)
    assert compiles(log) == 3 and edited != lib
    build("host", gen, targets=CONSUMERS)
    assert compiles(log) == 3
    assert build_library(gen, libs) == edited and compiles(log) == 3

    # a changed flag recompiles each file once, and renames the library
    _configure(out, gen, "-O0 -fstack-protector-all")
    flagged = build_library(gen, libs)
    assert compiles(log) == 5 and flagged not in (lib, edited)
    build("host", gen, targets=CONSUMERS)
    assert compiles(log) == 5
    mine, shipped = _fl_forces(flagged, gen, compiled, params)
    assert np.array_equal(mine, shipped)
    assert sorted(p.name for p in libs.iterdir()) == sorted({lib.name, edited.name,
                                                             flagged.name})


def _exported(lib: Path) -> set[str]:
    out = subprocess.run(["nm", "-D", "--defined-only", str(lib)], capture_output=True,
                         text=True, check=True).stdout
    return {ln.split()[-1].split("@")[0] for ln in out.splitlines() if ln.strip()}


def test_model_library_exports_the_generated_functions_and_the_others_do_not(host_build,
                                                                            compiled):
    """The generated objects' CasADi entry points are visible (for the Python
    runtime's libraries: the fast estimator's in its own) and the controller's
    export map keeps them out of libstewart_controller.so and libstewart_sim.so."""
    manifest = json.loads((REPO / "generated" / "manifest.json").read_text())
    fast = {f["c_name"] for f in manifest["functions"]
            if f["c_file"] == manifest["c_fast_source"]}
    names = {f["c_name"] for f in manifest["functions"]} - fast
    assert fast == {"stewart_fast_update"}
    model = _exported(compiled.library_path)
    assert names <= model and not fast & model
    assert fast <= _exported(compiled.fast_library_path)
    for lib in ("libstewart_controller.so", "sim/libstewart_sim.so"):
        exported = _exported(host_build / lib)
        assert not {n for n in exported if not n.startswith(("stewart_controller_",
                                                              "stewart_sim_",
                                                              "stewart_status_message"))}, lib
        assert not {n for n in exported if "casadi" in n}, lib   # a generated file's own
        assert "stewart_controller_step" in exported
    assert {"stewart_sim_run", "stewart_sim_work_size"} <= _exported(host_build / "sim" /
                                                                    "libstewart_sim.so")


@pytest.mark.slow
def test_a_folder_configured_before_its_target_existed_still_builds_it(fresh):
    """A host build folder configured by an older CMakeLists.txt (one without
    the stewart_model target: an existing checkout after a pull) builds the
    Python runtime's library all the same: the Makefile refuses the unknown
    target, and ``build`` configures the folder again and retries."""
    gen, out, _ = fresh
    makefile = out / "Makefile"
    text = makefile.read_text()
    assert "stewart_model" in text
    makefile.write_text("".join(line for line in text.splitlines(True)
                                if "stewart_model" not in line))
    refused = subprocess.run(["cmake", "--build", str(out), "--target", "stewart_model"],
                             capture_output=True, text=True)
    assert refused.returncode != 0                      # the situation is reproduced
    build("host", gen, targets=["stewart_model"])
    assert (out / MODEL_LIBRARY).exists()


def test_a_second_build_call_returns_at_once_unless_an_input_changed(tmp_path, monkeypatch):
    """build() runs CMake once for a folder this process built, and again when
    a file of the generated folder or of a -DNAME=DIR folder changes, when the
    folder's configuration is gone, or for other targets."""
    import os

    from runtime_py.native import c_build

    calls = []

    def fake_build(out, *args):
        calls.append(args[4])                                   # the targets
        if not (out / "CMakeCache.txt").exists():               # configured the first time
            (out / "CMakeCache.txt").write_text("configured")

    monkeypatch.setattr(c_build, "configure_and_build", fake_build)
    monkeypatch.setattr(c_build, "_BUILT", {})
    gen, ni, out = tmp_path / "gen", tmp_path / "ni", tmp_path / "out"
    gen.mkdir()
    ni.mkdir()
    (gen / "stewart.c").write_text("/* v1 */")
    (ni / "MyRio.c").write_text("/* v1 */")
    args = dict(generated=gen, out=out, extra=[f"-DMYRIO_C_SUPPORT={ni}"])

    def touch(path):
        st = path.stat()
        os.utime(path, ns=(st.st_atime_ns, st.st_mtime_ns + 1_000_000))

    build("host", **args)
    build("host", **args)
    assert len(calls) == 1
    touch(gen / "stewart.c")
    build("host", **args)
    assert len(calls) == 2
    touch(ni / "MyRio.c")
    build("host", **args)
    assert len(calls) == 3
    (gen / "new.h").write_text("")                              # a file more
    build("host", **args)
    assert len(calls) == 4
    (out / "CMakeCache.txt").unlink()                           # the folder removed
    build("host", **args)
    assert len(calls) == 5
    build("host", targets=["stewart_board"], **args)            # other targets
    assert len(calls) == 6
    build("host", **args)
    assert len(calls) == 6


def _ccache_counts(env) -> dict[str, int]:
    out = subprocess.run(["ccache", "--print-stats"], capture_output=True, text=True,
                         env=env, check=True).stdout
    return {k: int(v) for k, v in (line.split("\t") for line in out.splitlines()
                                   if line.count("\t") == 1 and line.split("\t")[1].isdigit())}


@pytest.mark.slow
def test_ccache_compiles_the_generated_code_once_for_folders_that_differ_in_comments(tmp_path,
                                                                                   build_tmp):
    """With a launcher, runtime_c/CMakeLists.txt compiles a copy of each
    generated C file (stewart_ctrl_model.c, stewart.c) at the same path
    relative to every build folder: a second folder of the generated code with
    another provenance comment is a cache hit, one with another function is
    not. Without a launcher, or for the myRIO's zig, the files are compiled
    where they are (no copy). -O0, a cache of the test's own."""
    from runtime_py.native.c_build import toolchain_args

    if shutil.which("ccache") is None:
        pytest.fail("ccache not found: .ci/system-deps installs it (apt-get install ccache)")
    root = build_tmp("ccache-", "runtime_c")          # beside build/runtime_c/*, under the base
    env = {**os.environ, "CCACHE_DIR": str(tmp_path / "ccache"), "CCACHE_BASEDIR": str(REPO)}
    env.pop("CMAKE_C_COMPILER_LAUNCHER", None)

    def generated(name, edit):
        gen = tmp_path / name
        shutil.copytree(REPO / "generated", gen)
        for source in GENERATED_SOURCES:
            (gen / source).write_text(edit((gen / source).read_text()))
        return gen

    def configure(out, gen, *extra):
        cmd = ["cmake", "-S", str(SOURCE), "-B", str(out), "-DCMAKE_BUILD_TYPE=Release",
               f"-DSTEWART_GENERATED_DIR={gen.resolve()}", "-DSTEWART_OPT_FLAGS=-O0", *extra]
        proc = subprocess.run(cmd, capture_output=True, text=True, env=env)
        assert proc.returncode == 0, proc.stderr[-3000:]

    def compile_model(name, gen):
        out = root / name
        configure(out, gen, "-DCMAKE_C_COMPILER_LAUNCHER=ccache")
        for source in GENERATED_SOURCES:
            assert (out / "generated" / source).read_bytes() == (gen / source).read_bytes()
        proc = subprocess.run(["cmake", "--build", str(out), "--target", *GENERATED_TARGETS],
                              capture_output=True, text=True, env=env)
        assert proc.returncode == 0, proc.stdout[-3000:] + proc.stderr[-3000:]
        return _ccache_counts(env)

    sha = re.compile(r"sha256 [0-9a-f]{64}")
    first = compile_model("a", generated("a", lambda t: t))
    assert first.get("cache_miss", 0) >= 2
    other_comment = generated("b", lambda t: sha.sub("sha256 " + "0" * 64, t, count=1))
    second = compile_model("b", other_comment)
    hits = lambda c: c.get("direct_cache_hit", 0) + c.get("preprocessed_cache_hit", 0)
    assert hits(second) == hits(first) + 2 and second["cache_miss"] == first["cache_miss"]
    other_code = generated("c", lambda t: t + "\nint stewart_other_marker(void) { return 7; }\n")
    third = compile_model("c", other_code)
    assert hits(third) == hits(second) and third["cache_miss"] == second["cache_miss"] + 2
    # without a launcher, and for zig with one, no copy: the file where it is
    configure(root / "plain", REPO / "generated")
    assert not (root / "plain" / "generated").exists()
    configure(root / "zig", REPO / "generated", "-DCMAKE_C_COMPILER_LAUNCHER=ccache",
              *toolchain_args())
    assert not (root / "zig" / "generated").exists()


def test_the_sanitized_build_drops_only_the_generated_codes_pointer_checks(sanitized_build):
    """The generated code: AddressSanitizer and UBSan without its four pointer
    checks (runtime_c/CMakeLists.txt says why); the code written by hand: every
    check."""
    def flags(target):
        text = (sanitized_build / "CMakeFiles" / f"{target}.dir" / "flags.make").read_text()
        return next(line for line in text.splitlines() if line.startswith("C_FLAGS"))
    by_hand = flags("stewart_objects")
    assert "-fsanitize=address,undefined" in by_hand, by_hand
    assert "-fno-sanitize=" not in by_hand, by_hand
    for target in GENERATED_TARGETS:
        generated = flags(target)
        assert "-fsanitize=address,undefined" in generated, generated
        assert "-fno-sanitize=alignment,null,pointer-overflow,object-size" in generated


def test_builds_compile_through_ccache_in_the_build_root(monkeypatch, build_tmp):
    """Without a launcher in the environment, a build folder the runtime
    configures (``make run``'s, a study's) compiles through ccache, its cache
    in the build root and paths under the checkout relative: the suite's
    builds after ``make run`` then reuse its compiles. Settings already in the
    environment are kept; ``launcher=False`` is none at all."""
    from modelgen import paths
    from runtime_py.native.c_build import compiler_cache

    ccache = shutil.which("ccache")
    if ccache is None:
        pytest.fail("ccache not found: .ci/system-deps installs it (apt-get install ccache)")
    monkeypatch.delenv("CMAKE_C_COMPILER_LAUNCHER", raising=False)
    monkeypatch.delenv("CCACHE_DIR", raising=False)
    monkeypatch.delenv("CCACHE_BASEDIR", raising=False)
    launcher, env = compiler_cache()
    assert launcher == ccache
    assert env["CCACHE_DIR"] == str(paths.build_root() / "ccache")
    assert env["CCACHE_BASEDIR"] == str(REPO)
    monkeypatch.setenv("CCACHE_DIR", "/elsewhere")
    assert compiler_cache()[1]["CCACHE_DIR"] == "/elsewhere"
    monkeypatch.setenv("CMAKE_C_COMPILER_LAUNCHER", "")   # CMake reads it: none here
    assert compiler_cache()[0] is None

    root = build_tmp("launcher-", "runtime_c")
    monkeypatch.delenv("CMAKE_C_COMPILER_LAUNCHER")
    monkeypatch.setenv("CCACHE_DIR", str(root / "ccache"))
    out = build("host", out=root / "cached", targets=["stewart_objects"], opt_flags="-O0")
    cache = (out / "CMakeCache.txt").read_text()
    assert f"CMAKE_C_COMPILER_LAUNCHER:UNINITIALIZED={ccache}" in cache \
        or f"CMAKE_C_COMPILER_LAUNCHER:STRING={ccache}" in cache, cache[:2000]
    assert _ccache_counts({**os.environ})["cache_miss"] >= 1
    monkeypatch.setenv("CMAKE_C_COMPILER_LAUNCHER", ccache)
    out = build("host", out=root / "plain", targets=["stewart_objects"], opt_flags="-O0",
                launcher=False)
    assert re.search(r"^CMAKE_C_COMPILER_LAUNCHER:\w+=$", (out / "CMakeCache.txt").read_text(),
                     re.M)


def _c_flags(folder: Path, target: str) -> list[str]:
    text = (folder / "CMakeFiles" / f"{target}.dir" / "flags.make").read_text()
    return next(line for line in text.splitlines() if line.startswith("C_FLAGS")).split()


def test_the_hosts_generated_code_compiles_at_O1_and_the_code_by_hand_at_the_release_flags(
        host_build):
    """runtime_c/CMakeLists.txt says why (the step's instructions at each level,
    the compile times); the last -O of a GCC command line is the one it uses."""
    by_hand = _c_flags(host_build, "stewart_objects")
    assert [f for f in by_hand if f.startswith("-O")] == ["-O3"], by_hand
    for target in GENERATED_TARGETS:
        generated = _c_flags(host_build, target)
        assert [f for f in generated if f.startswith("-O")][-1] == "-O1", (target, generated)


def test_the_myrios_generated_code_keeps_the_release_flags(myrio_build):
    """The board's build (zig) and Debian gcc's ARM build compile the generated
    code as the code by hand: the board's step is the one -O3 gives."""
    from modelgen import paths
    from runtime_py.bench import c_step as bench_c
    for folder in (myrio_build, bench_c.arm_release_build(paths.default_generated(),
                                                          targets=["stewart_bench"])):
        for target in GENERATED_TARGETS:
            generated = _c_flags(folder, target)
            assert [f for f in generated if f.startswith("-O")] == ["-O3"], (folder.name, target,
                                                                             generated)


def _defined(nm: str, archive: Path) -> set[str]:
    out = subprocess.run([nm, "--defined-only", str(archive)], capture_output=True, text=True,
                         check=True).stdout
    return {parts[2] for parts in (ln.split() for ln in out.splitlines()) if len(parts) == 3}


def _generated_entry_points(manifest: dict) -> dict[str, str]:
    """{CasADi entry point: its file} of every generated function."""
    return {f["c_name"]: f["c_file"] for f in manifest["functions"]}


def test_the_loop_and_the_board_reach_the_model_through_its_api():
    """The C loop (src/sim/) and the board program (apps/board/) include the
    model API (src/model/stewart_model.h), never CasADi's generated headers:
    stewart_model.c alone includes stewart.h."""
    including = sorted(str(p.relative_to(SOURCE)) for p in SOURCE.rglob("*.[ch]")
                       if re.search(r'#include\s+"stewart(_ctrl_model)?\.h"', p.read_text())
                       and p.parts[len(SOURCE.parts)] in ("src", "apps"))
    assert including == ["src/controller/internal.h", "src/model/stewart_model.c"], including


@pytest.mark.parametrize("target", ["host", "myrio"])
def test_the_controller_library_holds_only_the_controllers_generated_functions(target,
                                                                               request):
    """libstewart_controller.a (what the myRIO's programs and an installed
    package's users link) compiles and links stewart_ctrl_model.c alone:
    every function the controller calls (modelgen.codegen.CONTROLLER_FUNCTIONS),
    no other generated function (no stewart_plant_step, no stewart_measurement);
    stewart_model_static adds the others for the C loop, the board and tests
    (but the Python fast estimator's, stewart_fast.c, in no C build's library)."""
    from modelgen.codegen import CONTROLLER_FUNCTIONS
    folder = request.getfixturevalue("host_build" if target == "host" else "myrio_build")
    nm = (shutil.which("arm-linux-gnueabi-nm") or "nm") if target == "myrio" else "nm"
    manifest = json.loads((REPO / "generated" / "manifest.json").read_text())
    entries = _generated_entry_points(manifest)
    controller = {"stewart_" + n for n in CONTROLLER_FUNCTIONS}
    assert {c for c, f in entries.items() if f == "stewart_ctrl_model.c"} == controller
    held = _defined(nm, folder / "libstewart_controller.a")
    assert controller <= held
    others = set(entries) - controller
    assert "stewart_plant_step" in others and "stewart_measurement" in others
    assert not others & held, sorted(others & held)
    # nor any other function stewart.h declares for them (_work, _n_in, ...)
    gen = REPO / "generated"
    declared = set(re.findall(r"\b(stewart_\w+)\(", (gen / "stewart.h").read_text()
                              + (gen / "stewart_fast.h").read_text()))
    assert others <= declared and not declared & held, sorted(declared & held)
    fast = {c for c, f in entries.items() if f == manifest["c_fast_source"]}
    assert fast == {"stewart_fast_update"}
    static = _defined(nm, folder / "libstewart_model_static.a")
    assert others - fast <= static and not fast & static
