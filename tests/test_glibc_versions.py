"""The myRIO build runs on NI Linux Real-Time (issue 22): every ARM artifact
needs no glibc symbol version above NI's 2.24 and no libstdc++, carries the
Cortex-A9 / VFPv3 / soft-float-calls attributes, and takes its math from the C
library (not from Zig's compiler_rt); the zig build replays a run
byte-identically to Debian's gcc build (runtime_c/cmake/myrio-toolchain.cmake).
"""
from __future__ import annotations

import re
import shutil
import subprocess
import sys
from pathlib import Path

import pytest

from runtime_py.native.c_build import GCC_ARM, SOURCE, build, build_dir, toolchain_args

pytestmark = pytest.mark.qemu   # the tier: the ARM builds

REPO = Path(__file__).resolve().parent.parent
ARM_SYSROOT = "/usr/arm-linux-gnueabi"
#: NI Linux Real-Time's glibc (docs/guides/board.md "Deployment on the myRIO")
NI_GLIBC = (2, 24)


def _run(cmd, **kw):
    proc = subprocess.run([str(c) for c in cmd], capture_output=True, text=True, **kw)
    assert proc.returncode == 0, f"{cmd}\n{proc.stdout[-3000:]}{proc.stderr[-3000:]}"
    return proc.stdout


def arm_artifacts(folder: Path) -> list[Path]:
    """The linked ARM files (executables and shared libraries) under ``folder``."""
    found = []
    for p in sorted(folder.rglob("*")):
        if p.is_symlink() or not p.is_file() or "CMakeFiles" in p.parts:
            continue
        with open(p, "rb") as fh:
            head = fh.read(20)
        if head[:4] == b"\x7fELF" and head[5] == 1 and head[16] in (2, 3) and head[18] == 40:
            found.append(p)          # little-endian, ET_EXEC/ET_DYN, EM_ARM
    return found


def glibc_versions(path: Path) -> set[str]:
    """The GLIBC_/GLIBCXX_/CXXABI_ versions ``path`` needs (readelf -V)."""
    return set(re.findall(r"Name: ((?:GLIBC|GLIBCXX|CXXABI)_[0-9.]+)", _run(["readelf", "-V", "-W", path])))


def problems(path: Path) -> list[str]:
    """What keeps ``path`` from running on the myRIO's NI Linux RT as built:
    symbol versions above glibc 2.24 or of libstdc++ (readelf -V), another CPU,
    FPU or float calling convention (readelf -A), Zig's compiler_rt linked in."""
    out = []
    for v in sorted(glibc_versions(path)):
        if not v.startswith("GLIBC_"):
            out.append(f"needs {v} (no C++ runtime on the board)")
        elif tuple(int(x) for x in v[6:].split(".")) > NI_GLIBC:
            out.append(f"needs {v} (NI Linux RT has glibc 2.24)")
    attrs = _run(["readelf", "-A", path])
    if not re.search(r"^\s*Tag_CPU_arch: v7$", attrs, re.M):
        out.append("no Tag_CPU_arch: v7")
    if not re.search(r"^\s*Tag_FP_arch: VFPv3$", attrs, re.M):
        out.append("no Tag_FP_arch: VFPv3")
    if "Tag_ABI_VFP_args" in attrs:
        out.append("Tag_ABI_VFP_args: hard-float calls (the board's libraries use softfp)")
    nm = shutil.which("arm-linux-gnueabi-nm") or "nm"
    if "compiler_rt." in _run([nm, "-a", path]):
        out.append("Zig's compiler_rt is linked in (its math, not glibc's)")
    # -mfloat-abi=soft keeps the attributes above but computes with library
    # calls: softfp's code multiplies in the VFP and never calls __aeabi_dmul
    # (libgcc's conversions may sit in the file, unused for arithmetic)
    objdump = shutil.which("arm-linux-gnueabi-objdump")
    assert objdump, "arm-linux-gnueabi-objdump not found: apt-get install binutils-arm-linux-gnueabi"
    if soft_float_callers(path):
        out.append("calls __aeabi_dmul/dadd: soft-float arithmetic (not softfp): "
                   + ", ".join(sorted(soft_float_callers(path))[:5]))
    return out


def _disassembly(path: Path) -> str:
    objdump = shutil.which("arm-linux-gnueabi-objdump")
    assert objdump, "arm-linux-gnueabi-objdump not found: apt-get install binutils-arm-linux-gnueabi"
    return _run([objdump, "-d", "--no-show-raw-insn", path])


def soft_float_callers(path: Path) -> set[str]:
    """The functions (not libgcc's own, which start with __) that call the
    soft-float double arithmetic __aeabi_dmul/dadd/dsub/ddiv."""
    callers, current = set(), ""
    for line in _disassembly(path).splitlines():
        m = re.match(r"^[0-9a-f]+ <(.+)>:$", line)
        if m:
            current = m.group(1)
        elif (re.search(r"\bbl\s+[0-9a-f]+ <__aeabi_d(?:mul|add|sub|div)(?:@plt)?>", line)
              and not current.startswith("__")):
            callers.add(current)
    return callers


def imported(path: Path) -> set[str]:
    """The undefined dynamic symbols of ``path`` (readelf --dyn-syms), without versions."""
    syms = set()
    for line in _run(["readelf", "--dyn-syms", "-W", path]).splitlines():
        f = line.split()
        if len(f) >= 8 and f[6] == "UND":
            syms.add(f[7].split("@")[0])
    return syms


def test_the_check_finds_what_debian_gcc_and_a_hard_float_build_need(tmp_path):
    """The check itself: a program built by Debian's cross gcc against its glibc
    2.36 needs GLIBC_2.34; a hard-float object and a soft-float one are refused."""
    gcc = shutil.which("arm-linux-gnueabi-gcc")
    if gcc is None:
        pytest.fail("arm-linux-gnueabi-gcc not found: apt-get install gcc-arm-linux-gnueabi")
    src = tmp_path / "p.c"
    src.write_text("#include <dlfcn.h>\n#include <math.h>\n#include <pthread.h>\n"
                   "#include <stdio.h>\n#include <sys/stat.h>\n"
                   "static void *f(void *a) { return a; }\n"
                   "int main(int c, char **v) { struct stat st; pthread_t t;\n"
                   "  pthread_create(&t, 0, f, 0); pthread_join(t, 0);\n"
                   "  printf(\"%g %d %p\\n\", log(c + 0.5), stat(v[0], &st), dlopen(\"x\", RTLD_NOW));\n"
                   "  return 0; }\n")
    flags = ["-mcpu=cortex-a9", "-mfpu=vfpv3", "-mfloat-abi=softfp", "-O2"]
    _run([gcc, *flags, src, "-o", tmp_path / "p", "-lm", "-ldl", "-lpthread"])
    assert "GLIBC_2.34" in glibc_versions(tmp_path / "p")
    found = problems(tmp_path / "p")
    assert any("GLIBC_2.34" in p for p in found) and not any("Tag_" in p for p in found), found
    fp = tmp_path / "fp.c"                        # no headers: Debian has no hard-float ones
    fp.write_text("double scaled(double x, double k) { return x * k + 0.5; }\n")
    for abi, tag in (("hard", "Tag_ABI_VFP_args"), ("soft", "no Tag_FP_arch: VFPv3"),
                     ("soft", "soft-float arithmetic")):
        obj = tmp_path / f"{abi}.o"
        _run([gcc, "-mcpu=cortex-a9", "-mfpu=vfpv3", f"-mfloat-abi={abi}", "-c", fp, "-o", obj])
        # an object has no versions: only its attributes are checked
        assert any(tag in p for p in problems(obj)), (abi, problems(obj))


def test_every_arm_artifact_runs_on_ni_linux_rt(myrio_build):
    """The myRIO build of `make run` and the tests: the controller library, the
    board program, the tools, every ARM test program."""
    files = arm_artifacts(myrio_build)
    names = {p.name for p in files}
    for expected in ("libstewart_controller.so.7.0", "stewart_board", "stewart_replay",
                     "test_controller", "test_linalg", "test_link", "test_supervisor",
                     "test_board_io_myrio", "test_sim"):
        assert any(n.startswith(expected) for n in names), (expected, sorted(names))
    bad = {p.relative_to(myrio_build).as_posix(): problems(p) for p in files}
    assert not {k: v for k, v in bad.items() if v}
    lib = myrio_build / "libstewart_controller.so"
    assert "GLIBC_2.4" in glibc_versions(lib)          # the check reads something
    # tuned for the myRIO's CPU (zig's default ARM CPU has the same v7/VFPv3
    # attributes; only the CPU name tells -mcpu=cortex_a9 from it)
    assert 'Tag_CPU_name: "cortex-a9"' in _run(["readelf", "-A", lib])
    # softfp: the controller computes in the VFP
    assert len(re.findall(r"\tv(?:mul|mla|add|sub|div)\.f64\b", _disassembly(lib))) > 1000
    # sin, cos, sqrt are the board's glibc's, not a copy in the library
    assert {"sin", "cos", "sqrt", "floor"} <= imported(lib), imported(lib)


@pytest.mark.slow
def test_the_board_program_on_ni_sources_runs_on_ni_linux_rt(ni_board_arm):
    """stewart_board with NI's C Support (a stand-in that dlopens, as NiFpga.c
    does; conftest.ni_board_arm) links dynamically: it needs nothing above glibc 2.24."""
    exe = ni_board_arm
    assert "dlopen" in imported(exe)
    assert problems(exe) == []


@pytest.mark.slow
def test_the_zig_build_replays_byte_identically_to_debians_gcc_build(myrio_build, tmp_path):
    """The same C code built by zig cc (clang, glibc 2.24 stubs) and by
    Debian's arm-linux-gnueabi-gcc replays the step run to the same bytes under
    qemu-arm."""
    log = tmp_path / "step" / "timeseries.csv"
    _run([sys.executable, "-m", "runtime_py", "sim", "step", "--out", log.parent], cwd=REPO)
    gcc = build("myrio", out=build_dir("myrio-gcc"), targets=["stewart_replay"], extra=GCC_ARM)
    outs = []
    for folder in (myrio_build, gcc):
        with open(log) as fh:
            outs.append(subprocess.run(["qemu-arm", "-L", ARM_SYSROOT, str(folder / "stewart_replay")],
                                       stdin=fh, capture_output=True, text=True).stdout)
    assert outs[0].count("\n") > 6000 and outs[0] == outs[1]
    assert glibc_versions(gcc / "stewart_replay") == set()          # gcc's tools: static
    assert "GLIBC_2.4" in glibc_versions(myrio_build / "stewart_replay")   # zig's: dynamic


@pytest.mark.parametrize("option, error", [
    ("-DMYRIO_ZIG=/nonexistent/zig", "zig not found"),
    ("-DMYRIO_SYSROOT=/nonexistent/sysroot", "MYRIO_SYSROOT=/nonexistent/sysroot has no lib folder"),
    ("-DMYRIO_COMPILER=tcc", "MYRIO_COMPILER=tcc: zig or gcc"),
])
def test_the_toolchain_refuses_bad_settings_in_one_error(option, error, tmp_path):
    proc = subprocess.run(["cmake", "-S", str(SOURCE), "-B", str(tmp_path / "b"),
                           *toolchain_args(), option], capture_output=True, text=True)
    assert proc.returncode != 0
    assert error in " ".join(proc.stderr.split()), proc.stderr
    assert proc.stderr.count("CMake Error at") == 1, proc.stderr   # (then CMake's own follow-ups)
