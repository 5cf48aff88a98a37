"""The C runtime as an installed library: `cmake --install` into a temporary
prefix, a consumer built against it with find_package and with pkg-config
(host, and the myRIO toolchain with the consumer run under qemu-arm); the
public headers free of CasADi; the shared library exporting exactly the API
of its header and holding only the generated functions the controller calls;
and the build commands of runtime_c/README.md, run as written.
"""
from __future__ import annotations

import os
import re
import shutil
import subprocess
import sys
from pathlib import Path

import pytest

pytestmark = pytest.mark.package   # the tier: the installed C library and its consumers

from modelgen.codegen import CONTROLLER_FUNCTIONS
from modelgen.physics import PREFIX
from runtime_py.native.c_build import SOURCE, build, toolchain_args

REPO = Path(__file__).resolve().parent.parent
ARM_SYSROOT = "/usr/arm-linux-gnueabi"
ARM_FLAGS = ["-mcpu=cortex-a9", "-mfpu=vfpv3", "-mfloat-abi=softfp"]
STRICT = ["-std=c99", "-Wall", "-Wextra", "-Wpedantic", "-Wshadow", "-Werror"]
TARGETS = {"host": {"cc": "gcc", "prefix": "", "run": []},
           "myrio": {"cc": "arm-linux-gnueabi-gcc", "prefix": "arm-linux-gnueabi-",
                     "run": ["qemu-arm", "-L", ARM_SYSROOT]}}

#: the API version of the public header: a consumer asks for exactly that major version
API_VERSION = int(re.search(r"#define STEWART_CONTROLLER_API_VERSION (\d+)",
                            (REPO / "runtime_c/include/stewart/stewart_controller.h")
                            .read_text()).group(1))

CONSUMER_CMAKE = """\
cmake_minimum_required(VERSION 3.16)
project(stewart_consumer LANGUAGES C)
set(CMAKE_C_STANDARD 99)
add_compile_options(-Wall -Wextra -Wpedantic -Wshadow -Werror)
find_package(stewart_controller {api} REQUIRED)
add_executable(hover_shared hover.c)
target_link_libraries(hover_shared PRIVATE stewart::controller m)
add_executable(hover_static hover.c)
target_link_libraries(hover_static PRIVATE stewart::controller_static)
"""


def _need(*tools):
    for tool in tools:
        if shutil.which(tool) is None:
            pytest.fail(f"{tool} not found: the README's set-up installs it "
                        "(apt-get install cmake pkg-config gcc-arm-linux-gnueabi qemu-user)")


def _run(cmd, **kw):
    proc = subprocess.run([str(c) for c in cmd], capture_output=True, text=True, **kw)
    assert proc.returncode == 0, f"{' '.join(map(str, cmd))}:\n{proc.stdout}{proc.stderr}"
    return proc


@pytest.fixture(scope="session")
def builds():
    _need("cmake")
    return {"host": build("host")}


def _build(target, builds):
    if target not in builds:
        _need("arm-linux-gnueabi-gcc", "qemu-arm")
        builds[target] = build(target)
    return builds[target]


@pytest.fixture(scope="session")
def installed(builds, tmp_path_factory):
    """target -> the prefix `cmake --install` filled."""
    prefixes = {}

    def install(target):
        if target not in prefixes:
            prefix = tmp_path_factory.mktemp(f"prefix-{target}")
            _run(["cmake", "--install", _build(target, builds), "--prefix", prefix])
            prefixes[target] = prefix
        return prefixes[target]
    return install


def _strip_comments(header: Path) -> str:
    """The header's text without comments (the preprocessor's own tokenizer)."""
    return _run(["gcc", "-fpreprocessed", "-dD", "-E", "-P", "-x", "c", header]).stdout


def _declared_functions(header: Path) -> tuple[set, set]:
    """Every function the header declares, and those marked STEWART_API."""
    text = _strip_comments(header)
    decl = re.compile(r"^\s*(STEWART_API\s+)?(?:const\s+)?\w+\s*\*?\s*(stewart_\w+)\s*\(",
                      re.M)
    found = decl.findall(text)
    return {name for _, name in found}, {name for api, name in found if api}


def _hover_reference(target, builds):
    """The in-tree example's output (built from the same hover.c)."""
    exe = _build(target, builds) / "stewart_hover_example"
    return _run([*TARGETS[target]["run"], exe]).stdout


# ---- the installed package -------------------------------------------------------

@pytest.mark.parametrize("target", ["host", "myrio"])
def test_install_layout_keeps_headers_in_a_project_folder(target, installed):
    prefix = installed(target)
    headers = sorted(p.relative_to(prefix).as_posix() for p in (prefix / "include").rglob("*"))
    assert headers == ["include/stewart", "include/stewart/stewart_contracts.h",
                       "include/stewart/stewart_controller.h", "include/stewart/stewart_params.h"]
    lib = prefix / "lib"
    for name in ("libstewart_controller.so", "libstewart_controller.a",
                 "pkgconfig/stewart_controller.pc",
                 "cmake/stewart_controller/stewart_controllerConfig.cmake",
                 "cmake/stewart_controller/stewart_controllerConfigVersion.cmake",
                 "cmake/stewart_controller/stewart_controllerTargets.cmake"):
        assert (lib / name).exists(), name
    for header in ("stewart.h", "stewart_ctrl_model.h", "stewart_fast.h"):   # CasADi's: private
        assert not list(prefix.rglob(header)), header


@pytest.mark.parametrize("target", ["host", "myrio"])
def test_installed_headers_define_no_casadi_identifier(target, installed, tmp_path):
    prefix = installed(target)
    for header in (prefix / "include" / "stewart").iterdir():
        text = _strip_comments(header)
        assert not re.search("casadi", text, re.I), f"{header.name}: " + ", ".join(
            sorted(set(re.findall(r"\w*casadi\w*", text, re.I))))
    # and none reaches a consumer through the includes: every macro it sees
    src = tmp_path / "uses_header.c"
    src.write_text("#include <stewart/stewart_controller.h>\nint main(void) { return 0; }\n")
    cc = TARGETS[target]["cc"]
    macros = _run([cc, *STRICT, "-E", "-dM", "-I", prefix / "include", src]).stdout
    assert "STEWART_CTRL_WORK_W" in macros and "STEWART_PARAMS_SHA256" in macros
    assert not re.search("casadi", macros, re.I)
    _run([cc, *STRICT, "-c", "-o", tmp_path / "uses_header.o", "-I", prefix / "include", src])


@pytest.mark.parametrize("target", ["host", "myrio"])
def test_consumer_builds_with_find_package_and_runs(target, installed, builds, params, tmp_path):
    """The example program, built by a CMake project of its own against the
    installed package (shared and static imported targets), gives the same
    output as the in-tree build."""
    prefix = installed(target)
    project = tmp_path / "consumer"
    project.mkdir()
    shutil.copy(SOURCE / "examples" / "hover.c", project)
    (project / "CMakeLists.txt").write_text(CONSUMER_CMAKE.replace("{api}", str(API_VERSION)))
    cmd = ["cmake", "-S", project, "-B", project / "build", f"-DCMAKE_PREFIX_PATH={prefix}"]
    if target == "myrio":
        cmd += toolchain_args()
    _run(cmd)
    _run(["cmake", "--build", project / "build"])
    expected = _hover_reference(target, builds)
    assert f"parameters sha256 {params.sha256}" in expected
    for exe in ("hover_shared", "hover_static"):
        out = _run([*TARGETS[target]["run"], project / "build" / exe]).stdout
        assert out == expected, exe
    # the shared one really loads the installed library
    readelf = shutil.which(TARGETS[target]["prefix"] + "readelf") or "readelf"
    dyn = _run([readelf, "-d", project / "build" / "hover_shared"]).stdout
    api = re.search(r"#define STEWART_CONTROLLER_API_VERSION (\d+)",
                    (REPO / "runtime_c" / "include" / "stewart" / "stewart_controller.h")
                    .read_text()).group(1)
    assert f"libstewart_controller.so.{api}" in dyn       # the soname's major is the API's


@pytest.mark.parametrize("target", ["host", "myrio"])
def test_consumer_builds_with_pkg_config_and_runs(target, installed, builds, tmp_path):
    _need("pkg-config")
    prefix = installed(target)
    env = dict(os.environ, PKG_CONFIG_LIBDIR=str(prefix / "lib" / "pkgconfig"))
    env.pop("PKG_CONFIG_PATH", None)
    flags = _run(["pkg-config", "--cflags", "--libs", "stewart_controller"], env=env).stdout.split()
    libdir = _run(["pkg-config", "--variable=libdir", "stewart_controller"], env=env).stdout.strip()
    assert Path(libdir).resolve() == (prefix / "lib").resolve()     # relocatable .pc
    t = TARGETS[target]
    exe = tmp_path / "hover"
    _run([t["cc"], *(ARM_FLAGS if target == "myrio" else []), *STRICT, "-o", exe,
          SOURCE / "examples" / "hover.c", *flags, "-lm", f"-Wl,-rpath,{libdir}"])
    assert _run([*t["run"], exe]).stdout == _hover_reference(target, builds)


# ---- what the shared library exports and holds -------------------------------------

def _public_api():
    declared, marked = _declared_functions(SOURCE / "include" / "stewart" / "stewart_controller.h")
    assert declared == marked, f"declared without STEWART_API: {sorted(declared - marked)}"
    assert "stewart_controller_step" in declared and "stewart_controller_params_sha256" in declared
    return declared


@pytest.mark.parametrize("target", ["host", "myrio"])
def test_shared_library_exports_exactly_the_public_api(target, builds):
    lib = _build(target, builds) / "libstewart_controller.so"
    nm = TARGETS[target]["prefix"] + "nm"
    out = _run([nm, "-D", "--defined-only", lib]).stdout
    exported = {ln.split()[-1].split("@")[0] for ln in out.splitlines() if ln.strip()}
    assert exported == _public_api(), (sorted(exported - _public_api()),
                                       sorted(_public_api() - exported))


@pytest.mark.parametrize("target", ["host", "myrio"])
def test_shared_library_holds_only_the_generated_functions_it_calls(target, builds):
    """The shared library holds the generated functions the controller calls
    and no other: the controller libraries compile stewart_ctrl_model.c alone
    (tests/test_builds.py checks the static library), and --gc-sections drops
    what of it the controller never calls."""
    import json
    manifest = json.loads((REPO / "generated" / "manifest.json").read_text())
    generated = {f["c_name"] for f in manifest["functions"]}
    nm = TARGETS[target]["prefix"] + "nm"
    out = _run([nm, "--defined-only", _build(target, builds) / "libstewart_controller.so"]).stdout
    present = {ln.split()[-1] for ln in out.splitlines() if ln.strip()} & generated
    assert present == {PREFIX + name for name in CONTROLLER_FUNCTIONS}


# ---- the documented build commands ------------------------------------------------

def _documented_build_commands() -> str:
    readme = (SOURCE / "README.md").read_text()
    m = re.search(r"<!-- build-commands: tests/test_runtime_c_install\.py runs this block -->\n"
                  r"```sh\n(.*?)```", readme, re.S)
    assert m, "runtime_c/README.md: the marked sh block of the build commands is missing"
    return m.group(1)


def test_readme_build_commands_run_as_written(build_tmp):
    """The host and myRIO commands of runtime_c/README.md, from the root of a
    copy of the repository (runtime_c/ and generated/), exactly as written."""
    _need("cmake", "arm-linux-gnueabi-gcc", "qemu-arm")
    commands = _documented_build_commands()
    assert "host" in commands and "myrio" in commands and "ctest" in commands
    # the copy sits in this clone's build folder (removed after): its build folders
    # then have the paths of build/runtime_c/* relative to their sources, and the
    # suite's compiler cache (tests/conftest.py) reuses the compiles those made
    copy = build_tmp("readme-commands-")
    root = copy / "repo"
    for folder in ("runtime_c", "generated"):
        shutil.copytree(REPO / folder, root / folder)
    # as after `. .venv/bin/activate`: python3 is the one with ziglang (the myRIO's zig)
    env = {**os.environ, "PATH": f"{Path(sys.executable).parent}{os.pathsep}{os.environ['PATH']}"}
    proc = subprocess.run(["bash", "-euo", "pipefail", "-c", commands], cwd=root,
                          capture_output=True, text=True, env=env)
    assert proc.returncode == 0, proc.stdout[-3000:] + proc.stderr[-3000:]
    for target in ("host", "myrio"):
        assert (root / "build" / "runtime_c" / target / "libstewart_controller.so").exists()
    assert proc.stdout.count("100% tests passed") == 2
    readelf = shutil.which("arm-linux-gnueabi-readelf") or "readelf"
    attrs = _run([readelf, "-h", root / "build/runtime_c/myrio/libstewart_controller.so"]).stdout
    assert "Machine:                           ARM" in attrs
