"""The C runtime's (``runtime_c/``) CMake build, for the host or the myRIO.

:func:`build` configures (the first time) and builds the library, its tools
and tests for the host (or, with the myRIO toolchain file, for the target)
into ``build/runtime_c/``; every native part of the Python side (the generated
code's library, the C controller, the C loop, the board program) is a target
of one such folder. Two processes building one folder take turns
(:func:`locked`); a compiler cache is used when there is one
(:func:`compiler_cache`).
"""
from __future__ import annotations

import contextlib
import fcntl
import hashlib
import os
import shutil
import subprocess
import sys
from pathlib import Path

from modelgen import paths
from modelgen.cli_common import progress_line

SOURCE = paths.runtime_c_source()
TOOLCHAIN = SOURCE / "cmake" / "myrio-toolchain.cmake"


class BuildError(RuntimeError):
    """CMake or the compiler failed; the message carries their output."""


def build_dir(target: str = "host", generated: str | Path | None = None) -> Path:
    """``<build root>/runtime_c/<target>`` (see :mod:`modelgen.paths`); another
    generated folder than the shipped one gets its own build."""
    root = paths.build_root() / "runtime_c"
    generated = Path(generated if generated is not None else paths.default_generated()).resolve()
    if generated == paths.shipped_generated().resolve():
        return root / target
    tag = hashlib.sha256(str(generated).encode()).hexdigest()[:10]
    return root / f"{target}-{tag}"


#: CMake options of a myRIO build with Debian's arm-linux-gnueabi-gcc instead of
#: zig: its tools link statically (the benchmark's ARM instruction counts split
#: by symbol and run under qemu-arm without a sysroot); not for NI Linux RT
GCC_ARM = ["-DMYRIO_COMPILER=gcc"]


def toolchain_args() -> list[str]:
    """CMake's options of a myRIO build: the toolchain file, zig from this
    Python's ``ziglang`` package, Zig's cache under the build root."""
    return [f"-DCMAKE_TOOLCHAIN_FILE={TOOLCHAIN}", f"-DMYRIO_PYTHON={sys.executable}",
            f"-DMYRIO_ZIG_CACHE_DIR={paths.build_root() / 'zig-cache'}"]


def compiler_cache() -> tuple[str | None, dict]:
    """The compiler launcher a new build folder gets and the environment its
    compiles run in: ccache when it is on PATH, its cache in the build root
    (``<build root>/ccache``, safe to delete), paths under the checkout
    rewritten relative (CCACHE_BASEDIR), so the folders of ``make run``, the
    studies and the test suite share one cache, and a copy of the checkout
    elsewhere hits it too. ``CMAKE_C_COMPILER_LAUNCHER`` in the environment
    (empty: none) wins: CMake reads it, and the launcher is then None here;
    ``CCACHE_DIR`` and ``CCACHE_BASEDIR`` already set are kept."""
    env = dict(os.environ)
    ccache = shutil.which("ccache")
    if "CMAKE_C_COMPILER_LAUNCHER" in env:
        launcher = None
    else:
        launcher = ccache
    if ccache is not None:
        env.setdefault("CCACHE_DIR", str(paths.build_root() / "ccache"))
        if paths.CHECKOUT is not None:
            env.setdefault("CCACHE_BASEDIR", str(paths.CHECKOUT))
    return launcher, env


def _run(cmd, what, env=None):
    proc = subprocess.run([str(c) for c in cmd], capture_output=True, text=True, env=env)
    if proc.returncode != 0:
        raise BuildError(f"{what} failed ({' '.join(str(c) for c in cmd)}):\n"
                         f"{proc.stdout[-4000:]}{proc.stderr[-4000:]}")
    return proc


def build_folder(target: str, generated: Path, sanitize: bool, out=None) -> Path:
    """The build folder of ``target`` ("host" or "myrio") for ``generated``:
    ``out`` if given, else :func:`build_dir`'s (a sanitized build in a folder of
    its own); ValueError for another target."""
    if target not in ("host", "myrio"):
        raise ValueError(f"target must be 'host' or 'myrio', not {target!r}")
    return Path(out) if out is not None else build_dir(target + ("-asan" if sanitize else ""),
                                                       generated)


@contextlib.contextmanager
def locked(out: Path):
    """Hold the build folder ``out``'s lock (``out/.build.lock``, flock): two
    processes never configure or build one folder at the same time."""
    out.mkdir(parents=True, exist_ok=True)
    with open(out / ".build.lock", "a") as fh:
        fcntl.flock(fh, fcntl.LOCK_EX)
        try:
            yield out
        finally:
            fcntl.flock(fh, fcntl.LOCK_UN)


def configure_and_build(out: Path, target: str, generated: Path, sanitize: bool, jobs: int,
                        targets, launcher, opt_flags=None, extra=()) -> None:
    """Configure (first time) and build ``out``; the caller holds its lock."""
    cmake = shutil.which("cmake")
    if cmake is None:
        raise BuildError("cmake not found: install it (apt-get install cmake)")
    cache = out / "CMakeCache.txt"
    if target == "myrio" and cache.exists() and "MYRIO_COMPILER:" not in cache.read_text():
        # configured by the toolchain file before it had a choice of compiler
        # (gcc then, zig now): CMake cannot change a folder's compiler in place
        cache.unlink()
        shutil.rmtree(out / "CMakeFiles", ignore_errors=True)
    configured = cache.exists()
    default_launcher, env = compiler_cache()
    if launcher is None:
        launcher = default_launcher
    elif launcher is False:
        launcher = ""            # none, whatever the environment says
    if not configured:
        cmd = [cmake, "-S", SOURCE, "-B", out, "-DCMAKE_BUILD_TYPE=Release",
               f"-DSTEWART_GENERATED_DIR={Path(generated).resolve()}"]
        if target == "myrio":
            if not Path("/usr/arm-linux-gnueabi/lib").is_dir():
                raise BuildError("/usr/arm-linux-gnueabi (the ARM libraries qemu-arm runs "
                                 "with) not found: apt-get install gcc-arm-linux-gnueabi qemu-user")
            # zig cc targeting NI Linux RT's glibc 2.24 (cmake/myrio-toolchain.cmake),
            # from this Python's ziglang package; Zig's cache under the build root
            cmd += toolchain_args()
        if sanitize:   # -O1 keeps the instrumented build quick to compile
            cmd += ["-DSTEWART_SANITIZE=ON", "-DSTEWART_OPT_FLAGS=-O1"]
        if launcher is not None:
            cmd.append(f"-DCMAKE_C_COMPILER_LAUNCHER={launcher}")
        if opt_flags is not None:
            cmd.append(f"-DSTEWART_OPT_FLAGS={opt_flags}")
        cmd += list(extra)
        _run(cmd, "CMake configuration", env)
    build = [cmake, "--build", out, "-j", str(jobs), *(["--target", *targets] if targets else [])]
    stamp = out / ".stewart-built"
    newest = max((p.stat().st_mtime for p in Path(generated).glob("*.c")), default=0.0)
    if not configured or not stamp.exists() or stamp.stat().st_mtime < newest:
        # a wait of up to minutes (the generated code, 40,000 lines): say what it is
        progress_line(f"compiling the generated code ({target}"
                      f"{', sanitizers' if sanitize else ''}, {Path(out).name}/; a first build "
                      "takes a minute or two) ...")
    try:
        _run(build, "CMake build", env)
    except BuildError:
        if not (configured and targets):
            raise
        # a folder configured by an older CMakeLists.txt does not know a target
        # added since (the generated Makefile refuses it before it regenerates):
        # configure it again with its cached options, then build once more
        _run([cmake, "-S", SOURCE, "-B", out], "CMake configuration", env)
        _run(build, "CMake build", env)
    stamp.touch()


def build(target: str = "host", generated: str | Path | None = None,
          sanitize: bool = False, jobs: int = 2, out: str | Path | None = None,
          targets: list[str] | None = None, launcher: str | Path | bool | None = None,
          opt_flags: str | None = None, extra: list[str] | None = None) -> Path:
    """Configure (first time) and build the C runtime; returns the build folder.

    ``target`` is ``"host"`` or ``"myrio"`` (the cross toolchain of
    ``runtime_c/cmake/myrio-toolchain.cmake``: zig cc for glibc 2.24, Zig from
    this Python's ``ziglang`` package). ``sanitize`` builds with
    AddressSanitizer and UBSan into a folder of its own. ``out`` overrides the
    build folder (default :func:`build_dir`); ``targets`` builds only those
    CMake targets (default: all); ``launcher``, given when the folder is
    first configured, prefixes every compile command (CMAKE_C_COMPILER_LAUNCHER:
    a counter, say; None: :func:`compiler_cache`'s ccache; False: none), and
    ``opt_flags`` replaces the Release build's ``-O3`` (STEWART_OPT_FLAGS;
    ``-O3 -g`` for a profile of the same code); ``extra`` adds CMake options to
    the first configuration (``-DMYRIO_COMPILER=gcc``). CMake rebuilds only
    what changed, so a second call
    costs a fraction of a second; the generated code is compiled once per
    folder, into the objects every target links. Two processes building one
    folder take turns (:func:`locked`).
    """
    generated = Path(generated) if generated is not None else paths.default_generated()
    out = build_folder(target, generated, sanitize, out)
    key = (str(Path(out).resolve()), target, str(Path(generated).resolve()), sanitize,
           tuple(targets or ()), str(launcher), opt_flags, tuple(extra or ()))
    inputs = _inputs_signature(generated, extra or ())
    if _BUILT.get(key) == (inputs, _configured_at(out)):
        return out                  # built by this process, and nothing it reads changed since
    with locked(out):
        configure_and_build(out, target, generated, sanitize, jobs, targets, launcher,
                            opt_flags, extra or ())
    _BUILT[key] = (inputs, _configured_at(out))
    return out


#: what this process has built: {build's arguments: (its inputs' signature, its
#: CMakeCache.txt's mtime)}. A second call with nothing changed returns at once:
#: CMake's own check of an up-to-date folder costs about 0.5 s, and the board's
#: and the studies' commands call build() before every run.
_BUILT: dict = {}


def _inputs_signature(generated: Path, extra) -> tuple:
    """(count, newest mtime in ns) of the files a build reads: runtime_c's
    sources, the generated folder, and folders named by ``-DNAME=DIR`` options
    (NI's sources)."""
    roots = [SOURCE, Path(generated)]
    roots += [Path(e.split("=", 1)[1]) for e in extra
              if e.startswith("-D") and "=" in e and Path(e.split("=", 1)[1]).is_dir()]
    count, newest = 0, 0
    for root in roots:
        for folder, _, files in os.walk(root):
            for name in files:
                try:
                    st = os.stat(os.path.join(folder, name))
                except FileNotFoundError:      # replaced while we walk: count it as changed
                    return (-1, -1)
                count, newest = count + 1, max(newest, st.st_mtime_ns)
    return (count, newest)


def _configured_at(out: Path):
    """The build folder's CMakeCache.txt mtime (None: not configured, or removed)."""
    try:
        return (Path(out) / "CMakeCache.txt").stat().st_mtime_ns
    except FileNotFoundError:
        return None
