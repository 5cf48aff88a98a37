"""The C runtime (``runtime_c/``) from Python: built with CMake, called through ctypes.

:func:`build` configures and builds the library, its tools and tests for the
host (or, with the myRIO toolchain file, for the target) into ``build/runtime_c/``;
:class:`CController` loads ``libstewart_controller.so`` and runs its EKF and
FL-LQR step by step, on arrays bound once (no copies per call).
"""
from __future__ import annotations

import contextlib
import ctypes
import fcntl
import hashlib
import os
import shutil
import subprocess
import sys
from pathlib import Path

import numpy as np

from modelgen import paths
from modelgen.model import NE

from .compiled import ProvenanceError

SOURCE = paths.runtime_c_source()
TOOLCHAIN = SOURCE / "cmake" / "myrio-toolchain.cmake"

MODES = {"default": 0, "paper": 1}
#: the drive stages of stewart_controller_set_drive (None: ideal legs, no duties);
#: the names of runtime_py.controller.DRIVE_STAGES
DRIVE_STAGES = {None: 0, "static": 1, "feedforward": 2, "governed": 3, "servo": 4}


class BuildError(RuntimeError):
    """CMake or the compiler failed; the message carries their output."""


class ControllerError(RuntimeError):
    """The C controller returned a status other than STEWART_OK where one was required."""

    def __init__(self, status: int, message: str, context: str = ""):
        self.status = status
        super().__init__(f"{context}status {status}: {message}")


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


def _out(target: str, generated: Path, sanitize: bool, out) -> Path:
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


def _build(out: Path, target: str, generated: Path, sanitize: bool, jobs: int,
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
    out = _out(target, generated, sanitize, out)
    key = (str(Path(out).resolve()), target, str(Path(generated).resolve()), sanitize,
           tuple(targets or ()), str(launcher), opt_flags, tuple(extra or ()))
    inputs = _inputs_signature(generated, extra or ())
    if _BUILT.get(key) == (inputs, _configured_at(out)):
        return out                  # built by this process, and nothing it reads changed since
    with locked(out):
        _build(out, target, generated, sanitize, jobs, targets, launcher, opt_flags,
               extra or ())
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


class CController:
    """One C controller (``stewart_controller``) in memory owned by this object.

    ``step(y, q_des, qd_des, qdd_des)`` takes (12,), (6,), (6,), (6,) arrays and
    returns ``(status, forces)``: the status code and the (6,) forces in N (a
    view of a buffer reused by the next call). ``estimate()`` (12,) and
    ``covariance()`` (12, 12) read the state. ``params_sha256`` is the sha256
    of the parameter file the library was generated from; with
    ``expected_sha256`` another one raises :class:`ProvenanceError`.

    ``drive`` (``"static"``, ``"feedforward"``, ``"governed"``; None: ideal
    legs) sets the drive stage (``stewart_controller_set_drive``): ``step``
    then calls ``stewart_controller_step_duty`` and leaves the (6,) duties in
    ``duties`` (a buffer reused by the next call; 0 whenever the forces are the
    fallback ones); ``step_duty`` returns ``(status, forces, duties)``.
    """

    def __init__(self, mode: str = "default", library: str | Path | None = None,
                 feedforward: bool | None = None, expected_sha256: str | None = None,
                 drive: str | None = None):
        if mode not in MODES:
            raise ValueError(f"mode must be one of {sorted(MODES)}, not {mode!r}")
        if drive not in DRIVE_STAGES:
            raise ValueError("drive must be one of "
                             f"{', '.join(map(str, DRIVE_STAGES))}, not {drive!r}")
        if library is None:
            library = build() / "libstewart_controller.so"
        self.library = Path(library)
        lib = ctypes.CDLL(str(self.library))
        dp = ctypes.POINTER(ctypes.c_double)
        i32 = ctypes.c_int32
        for name, args in (("stewart_controller_init", [ctypes.c_void_p, i32, i32]),
                           ("stewart_controller_reset", [ctypes.c_void_p]),
                           ("stewart_controller_set_feedforward", [ctypes.c_void_p, i32]),
                           ("stewart_controller_set_drive", [ctypes.c_void_p, i32]),
                           ("stewart_controller_step", [ctypes.c_void_p, dp, dp, dp, dp, dp]),
                           ("stewart_controller_step_duty",
                            [ctypes.c_void_p, dp, dp, dp, dp, dp, dp]),
                           ("stewart_controller_estimate", [ctypes.c_void_p, dp]),
                           ("stewart_controller_covariance", [ctypes.c_void_p, dp]),
                           ("stewart_controller_estimator_covariance", [ctypes.c_void_p, dp]),
                           ("stewart_controller_disturbance", [ctypes.c_void_p, dp]),
                           ("stewart_controller_gyro_bias", [ctypes.c_void_p, dp]),
                           ("stewart_controller_leg_effectiveness", [ctypes.c_void_p, dp]),
                           ("stewart_controller_counters",
                            [ctypes.c_void_p, ctypes.POINTER(ctypes.c_int32)]),
                           ("stewart_controller_conditions",
                            [ctypes.c_void_p, ctypes.POINTER(ctypes.c_uint32)]),
                           ("stewart_controller_isolations",
                            [ctypes.c_void_p, ctypes.POINTER(ctypes.c_int32)]),
                           ("stewart_controller_set_estimate", [ctypes.c_void_p, dp, dp]),
                           ("stewart_controller_set_measurement_ages", [ctypes.c_void_p, i32, i32]),
                           ("stewart_controller_late_counters",
                            [ctypes.c_void_p, ctypes.POINTER(ctypes.c_int32)]),
                           ("stewart_controller_size", [ctypes.POINTER(i32)] * 2),
                           ("stewart_controller_api_version", [ctypes.POINTER(i32)]),
                           ("stewart_controller_params_sha256", [ctypes.c_char_p, i32])):
            fn = getattr(lib, name)
            fn.argtypes, fn.restype = args, i32
        lib.stewart_status_message.argtypes = [i32]
        lib.stewart_status_message.restype = ctypes.c_char_p
        self._lib = lib
        version, n_bytes, n_doubles = i32(), i32(), i32()
        self._check(lib.stewart_controller_api_version(ctypes.byref(version)), "api_version: ")
        self._check(lib.stewart_controller_size(ctypes.byref(n_bytes), ctypes.byref(n_doubles)),
                    "size: ")
        self.api_version = version.value
        sha = ctypes.create_string_buffer(65)
        self._check(lib.stewart_controller_params_sha256(sha, len(sha)), "params_sha256: ")
        self.params_sha256 = sha.value.decode("ascii")
        if expected_sha256 is not None and expected_sha256.lower() != self.params_sha256:
            raise ProvenanceError(f"{self.library} was generated from parameters sha256 "
                                  f"{self.params_sha256}, not the expected {expected_sha256}: "
                                  "regenerate and rebuild the C runtime")
        # a double array is aligned for double, as the library requires
        self._memory = np.zeros(n_doubles.value)
        self._handle = ctypes.c_void_p(self._memory.ctypes.data)
        self._check(lib.stewart_controller_init(self._handle, n_bytes.value, MODES[mode]),
                    "init: ")
        self.mode = mode
        if feedforward is not None:
            self._check(lib.stewart_controller_set_feedforward(self._handle, int(feedforward)),
                        "set_feedforward: ")
        self.drive = drive
        if drive is not None:
            self._check(lib.stewart_controller_set_drive(self._handle, DRIVE_STAGES[drive]),
                        "set_drive: ")
        self._y, self._q, self._qd, self._qdd = (np.zeros(n) for n in (12, 6, 6, 6))
        self._forces = np.zeros(6)
        self.duties = np.zeros(6)
        self._xi_hat = np.zeros(12)
        self._P = np.zeros(144)
        self._ptr = {name: arr.ctypes.data_as(dp) for name, arr in
                     (("y", self._y), ("q", self._q), ("qd", self._qd), ("qdd", self._qdd),
                      ("F", self._forces), ("duty", self.duties), ("xi", self._xi_hat),
                      ("P", self._P))}
        self._step = lib.stewart_controller_step
        self._step_duty = lib.stewart_controller_step_duty

    def status_message(self, status: int) -> str:
        return self._lib.stewart_status_message(status).decode()

    def _check(self, status, context=""):
        if status != 0:
            raise ControllerError(status, self.status_message(status), context)

    def reset(self) -> None:
        self._check(self._lib.stewart_controller_reset(self._handle), "reset: ")

    def step(self, y, q_des, qd_des, qdd_des):
        self._y[:] = y
        self._q[:] = q_des
        self._qd[:] = qd_des
        self._qdd[:] = qdd_des
        p = self._ptr
        if self.drive is None:
            status = self._step(self._handle, p["y"], p["q"], p["qd"], p["qdd"], p["F"])
        else:
            status = self._step_duty(self._handle, p["y"], p["q"], p["qd"], p["qdd"], p["F"],
                                     p["duty"])
        return status, self._forces

    def step_duty(self, y, q_des, qd_des, qdd_des):
        """One sample with a drive stage: ``(status, forces, duties)``."""
        if self.drive is None:
            raise ValueError("step_duty needs a drive stage (CController(..., drive=...))")
        status, forces = self.step(y, q_des, qd_des, qdd_des)
        return status, forces, self.duties

    def estimate(self) -> np.ndarray:
        self._check(self._lib.stewart_controller_estimate(self._handle, self._ptr["xi"]))
        return self._xi_hat.copy()

    def covariance(self) -> np.ndarray:
        self._check(self._lib.stewart_controller_covariance(self._handle, self._ptr["P"]))
        return self._P.reshape(12, 12, order="F").copy()

    def estimator_covariance(self) -> np.ndarray:
        """(NE, NE) covariance of (xi_hat, d_hat, e_hat, b_hat)."""
        P = np.zeros(NE * NE)
        self._check(self._lib.stewart_controller_estimator_covariance(
            self._handle, P.ctypes.data_as(ctypes.POINTER(ctypes.c_double))))
        return P.reshape(NE, NE, order="F")

    def disturbance(self) -> np.ndarray:
        """(6,) the disturbance estimate d_hat, m/s^2 and rad/s^2."""
        d = np.zeros(6)
        self._check(self._lib.stewart_controller_disturbance(
            self._handle, d.ctypes.data_as(ctypes.POINTER(ctypes.c_double))))
        return d

    def gyro_bias(self) -> np.ndarray:
        """(3,) the gyro bias estimate b_hat, rad/s (0 in the paper's mode)."""
        b = np.zeros(3)
        self._check(self._lib.stewart_controller_gyro_bias(
            self._handle, b.ctypes.data_as(ctypes.POINTER(ctypes.c_double))))
        return b

    def leg_effectiveness(self) -> np.ndarray:
        """(6,) e_hat: leg i delivers (1 + e_hat_i) times the force commanded
        (0 in the paper's mode)."""
        e = np.zeros(6)
        self._check(self._lib.stewart_controller_leg_effectiveness(
            self._handle, e.ctypes.data_as(ctypes.POINTER(ctypes.c_double))))
        return e

    def _counters(self):
        raw = (ctypes.c_int32 * 37)()
        self._check(self._lib.stewart_controller_counters(self._handle, raw))
        return raw

    def counters(self) -> np.ndarray:
        """(3, 12) per channel: samples accepted, rejected, gated."""
        return np.array(self._counters()[:36], dtype=np.int64).reshape(3, 12)

    def isolations(self) -> np.ndarray:
        """(12,): per channel, how often the stuck test isolated it."""
        raw = (ctypes.c_int32 * 12)()
        self._check(self._lib.stewart_controller_isolations(self._handle, raw))
        return np.array(raw[:], dtype=np.int64)

    @property
    def conditions(self) -> int:
        """The last step's conditions: bit ``1 << code`` for every status code
        that happened in it (``stewart_controller_conditions``)."""
        mask = ctypes.c_uint32()
        self._check(self._lib.stewart_controller_conditions(self._handle, ctypes.byref(mask)))
        return int(mask.value)

    @property
    def reinitializations(self) -> int:
        """How often the lost estimate was re-initialized from the legs."""
        return int(self._counters()[36])

    def set_measurement_ages(self, legs: int, imu: int) -> None:
        """The age in samples of the following steps' readings, per group (the
        legs, the IMU); ValueError for a negative or non-integer one (the C
        library refuses a negative one with STEWART_ERR_MEASUREMENT_RANGE)."""
        for age in (legs, imu):
            if not (isinstance(age, (int, np.integer)) and age >= 0):
                raise ValueError(f"a measurement age is a number of samples >= 0, not {age!r}")
        self._check(self._lib.stewart_controller_set_measurement_ages(
            self._handle, int(legs), int(imu)), "set_measurement_ages: ")

    def late_counts(self) -> np.ndarray:
        """(12,) per channel: readings refused as older than the fusion horizon."""
        raw = (ctypes.c_int32 * 12)()
        self._check(self._lib.stewart_controller_late_counters(self._handle, raw))
        return np.array(raw[:], dtype=np.int64)

    def set_estimate(self, xi_hat, P) -> int:
        """Replace the estimate (12,) and its covariance (12, 12); returns the status."""
        xi = np.ascontiguousarray(xi_hat, dtype=float)
        Pm = np.ascontiguousarray(np.asarray(P, dtype=float).reshape(-1, order="F"))
        dp = ctypes.POINTER(ctypes.c_double)
        return int(self._lib.stewart_controller_set_estimate(self._handle, xi.ctypes.data_as(dp),
                                                              Pm.ctypes.data_as(dp)))
