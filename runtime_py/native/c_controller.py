"""The C runtime's controller (``runtime_c/``) from Python, through ctypes.

:class:`CController` loads ``libstewart_controller.so`` (of the C runtime's
host build, :func:`runtime_py.native.c_build.build`) and runs its EKF and FL-LQR step
by step, on arrays bound once (no copies per call).
"""
from __future__ import annotations

import ctypes
from pathlib import Path

import numpy as np

from modelgen.model import NE

from runtime_py.native.c_build import build
from runtime_py.native.compiled import ProvenanceError

MODES = {"default": 0, "paper": 1}
#: the drive stages of stewart_controller_set_drive (None: ideal legs, no duties);
#: the names of runtime_py.reference.controller.DRIVE_STAGES
DRIVE_STAGES = {None: 0, "static": 1, "feedforward": 2, "governed": 3, "servo": 4}


def declare(lib: ctypes.CDLL) -> None:
    """The argument and return types of the C controller's functions on ``lib``
    (``libstewart_controller.so``): every one returns its stewart_status (an int32)."""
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


class ControllerError(RuntimeError):
    """The C controller returned a status other than STEWART_OK where one was required."""

    def __init__(self, status: int, message: str, context: str = ""):
        self.status = status
        super().__init__(f"{context}status {status}: {message}")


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
        declare(lib)
        dp, i32 = ctypes.POINTER(ctypes.c_double), ctypes.c_int32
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
        library refuses a negative one with STEWART_ERR_BAD_ARGUMENT)."""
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
