"""The contracts between the runtimes, defined once.

What the C controller, the board program, the C loop library and the Python
side must agree on, as data: the controller's status codes and their severity,
its plausibility limits and fault-tolerance constants, the board supervisor's
states, events, transitions and fault sources, the link's message layouts, and
the sensor model of a potentiometer leg read through the ADC.

:mod:`modelgen.contracts_emit` renders them into C headers (every generated
folder's ``stewart_contracts.h``, ``stewart_board_contracts.h`` and
``stewart_sensors.h``) and into the Python module ``runtime_py/contracts.py``;
nothing else defines them (``tests/test_contracts.py`` greps for copies).
None of it depends on the parameter file: the sensor model's numbers are the
parameters' (``stewart_params.h``), its formula is here.
"""
from __future__ import annotations

import ast
from dataclasses import dataclass, field


# ---- the controller's status codes ------------------------------------------

@dataclass(frozen=True)
class Status:
    """One status code of ``stewart_controller_step`` (C name ``STEWART_<name>``)."""
    name: str
    code: int
    message: str           # stewart_status_message's text
    doc: str               # the header's comment: when, and what the controller does


STATUSES = (
    Status("OK", 0, "ok", ""),
    Status("ERR_NULL_POINTER", 1, "a pointer argument is NULL",
           "A pointer argument is NULL. Nothing is changed; the forces, if their "
           "pointer is valid, are the fallback forces (see below)."),
    Status("ERR_NOT_INITIALIZED", 2, "controller memory not initialized by stewart_controller_init",
           "The controller memory was not set up by stewart_controller_init (or was "
           "overwritten). Nothing is changed; forces = the home holding forces."),
    Status("ERR_MEMORY", 3, "memory too small, or controller memory not aligned for double",
           "init: the memory is smaller than stewart_controller_size gives or not "
           "aligned for double; params_sha256: the buffer holds under 65 chars."),
    Status("ERR_BAD_MODE", 4,
           "unknown controller mode or drive stage, or step_duty without a drive stage",
           "init: unknown mode; set_drive: unknown drive stage; step_duty: no drive "
           "stage set (nothing is changed; fallback forces, zero duties)."),
    Status("ERR_MEASUREMENT_NONFINITE", 5,
           "a measurement channel is NaN or infinite: that channel dropped",
           "step: a measurement channel is NaN or infinite. That channel only is "
           "left out of the update (counted as rejected); the others are used; "
           "forces computed as usual."),
    Status("ERR_MEASUREMENT_RANGE", 6,
           "a measurement channel is outside its plausibility limits: that channel dropped",
           "step: a channel is outside its plausibility limits (above). Same "
           "handling as STEWART_ERR_MEASUREMENT_NONFINITE."),
    Status("ERR_REFERENCE", 7,
           "reference refused (non-finite, too fast, or outside the leg limits): "
           "the last valid pose held",
           "step: the reference is refused: a value NaN or infinite, |qd_des| or "
           "|qdd_des| above STEWART_MAX_REFERENCE_RATE / _ACCELERATION, or q_des "
           "puts a leg within STEWART_LEG_LENGTH_MARGIN of its length limits (the "
           "tracking needs room before the end stops). The controller holds the last "
           "valid reference pose at rest (before any, the estimate's pose); the "
           "estimator runs normally."),
    Status("ERR_FORWARD_KINEMATICS", 8,
           "no usable leg lengths or their forward kinematics did not converge: waiting",
           "step, first call after init or reset: the six leg lengths are not all "
           "usable or their forward kinematics did not converge. The controller "
           "stays uninitialized and waits for the next measurement (only the "
           "channel counters change); forces = the fallback forces."),
    Status("ERR_ILL_CONDITIONED", 9, "leg Jacobian at the estimate is singular or ill-conditioned",
           "step: the leg Jacobian at the estimate is singular or its condition "
           "number exceeds STEWART_MAX_JACOBIAN_CONDITION. The estimator runs "
           "normally; forces = the fallback forces."),
    Status("ERR_ESTIMATOR", 10,
           "estimate lost: predicting until six usable leg lengths re-initialize it",
           "step: the estimate is lost (no leg length accepted for "
           "STEWART_REINIT_SAMPLES samples, or all six usable and two or more gated "
           "for STEWART_REINIT_CONTRADICTED_SAMPLES, the estimate outside the workspace, "
           "or its covariance not positive definite) and not all six leg lengths are "
           "usable to re-initialize it. The mean is predicted, the covariance held, "
           "and the forces are computed on that prediction; the first step with six "
           "usable leg lengths re-initializes (STEWART_WARN_REINITIALIZED)."),
    Status("ERR_NUMERIC", 11,
           "a computed value was not finite: state left unchanged, estimate marked lost",
           "step: a computed value came out non-finite (or a generated function "
           "failed). The estimate, covariance and forces are left as they were "
           "before the call, but the estimate is marked lost, so that the next "
           "usable leg lengths re-initialize it; forces = the fallback forces."),
    Status("WARN_REINITIALIZED", 12,
           "estimate re-initialized from forward kinematics of the leg lengths",
           "step: the estimate was lost and has been re-initialized from forward "
           "kinematics of the leg lengths at rest, with the initial covariance (as "
           "at start-up); forces computed on it."),
    Status("WARN_GATED", 13,
           "a measurement channel failed the innovation gate: that channel dropped",
           "step: a channel's innovation exceeded STEWART_EKF_GATE_SIGMA standard "
           "deviations of its innovation variance: that channel is left out of the "
           "update (counted as gated); forces computed as usual."),
    Status("WARN_CHANNEL_ISOLATED", 14,
           "a measurement channel is stuck: isolated, the estimator runs on the rest",
           "step: a channel is isolated by the stuck test (above): left out of the "
           "EKF and of any re-initialization, every sample until re-admitted; "
           "the pose is still observable without it. Counted per channel "
           "(stewart_controller_isolations)."),
    Status("ERR_UNOBSERVABLE", 15,
           "the isolated channels leave the pose unobservable: the estimate cannot be trusted",
           "step: the isolated channels leave the pose unobservable (above): the "
           "estimate cannot be trusted; the filter and the law keep running on the "
           "rest, and a supervisor must stop the platform (the board's FAULTs)."),
    Status("ERR_LEG_WEAK", 16,
           "a leg delivers under half the force it is commanded (its effectiveness "
           "estimate below -0.5)",
           "step: a leg's effectiveness estimate e_hat_i is below "
           "STEWART_LEG_WEAK_EFFECTIVENESS: it delivers under half the force it is "
           "commanded (P16 legs: under half its duty's effect). The law still "
           "compensates (F / (1 + e_hat), e_hat clamped) and the forces are "
           "computed as usual; a supervisor should stop (the board's FAULTs with "
           "zero duty)."),
    Status("WARN_MEASUREMENT_LATE", 17,
           "a sensor group's readings are older than the fusion horizon: refused",
           "step: a sensor group's readings are older than the fusion horizon "
           "(their age, stewart_controller_set_measurement_ages, above "
           "STEWART_FUSION_HORIZON_SAMPLES): that group is refused this sample, "
           "as if dropped (counted per channel, stewart_controller_late_counters); "
           "forces computed as usual."),
)

#: most severe first: a step's status is the first of these that happened
#: (codes 2 and 3 end a call before anything happens, so they are not ranked)
SEVERITY = ("ERR_NULL_POINTER", "ERR_BAD_MODE", "ERR_NUMERIC", "ERR_FORWARD_KINEMATICS",
            "ERR_ILL_CONDITIONED", "ERR_ESTIMATOR", "ERR_UNOBSERVABLE", "ERR_LEG_WEAK",
            "WARN_REINITIALIZED", "ERR_REFERENCE", "ERR_MEASUREMENT_NONFINITE",
            "ERR_MEASUREMENT_RANGE", "WARN_MEASUREMENT_LATE", "WARN_CHANNEL_ISOLATED",
            "WARN_GATED")

#: the codes with which the controller works around a problem: the forces are freshly computed
WORKED_AROUND = ("ERR_MEASUREMENT_NONFINITE", "ERR_MEASUREMENT_RANGE", "ERR_REFERENCE",
                 "ERR_ESTIMATOR", "WARN_REINITIALIZED", "WARN_GATED", "ERR_LEG_WEAK")


# ---- constants ---------------------------------------------------------------

@dataclass(frozen=True)
class Constant:
    """A named number (C ``STEWART_<name>``, Python ``<name>``)."""
    name: str
    value: float | int
    note: str = ""         # a trailing comment: unit and meaning


@dataclass(frozen=True)
class ConstantGroup:
    doc: str               # the comment above the group
    constants: tuple[Constant, ...]


CONTROLLER_LIMITS = (
    ConstantGroup("Plausibility limits of a measurement channel, beyond which it is dropped.", (
        Constant("LEG_LENGTH_MARGIN", 0.005, "m beyond the leg-length limits"),
        Constant("MAX_TILT_ANGLE", 1.2, "rad, |phi| and |theta| (ZYX chart ends at pi/2)"),
        Constant("MAX_YAW_ANGLE", 3.141592653589793, "rad, |psi| (pi)"),
        Constant("MAX_BODY_RATE", 35.0, "rad/s, about a 2000 deg/s gyro's full scale"))),
    ConstantGroup(
        "Consecutive samples in which all six leg lengths were usable and at least "
        "two failed the gate, after which the estimate counts as lost: six legs "
        "determine the pose (they are the pose's only redundancy-free measurement), "
        "so one faulty encoder fails the gate alone, while several failing together "
        "mean the estimate is wrong (e.g. after a stuck encoder dragged it along).", (
            Constant("REINIT_CONTRADICTED_SAMPLES", 3),)),
    ConstantGroup(
        "The stuck test (runtime_py/channel_health.py has the full story): a "
        "channel whose reading repeats exactly N times in a row is isolated, left "
        "out of the EKF (STEWART_WARN_CHANNEL_ISOLATED). N is the smallest window "
        "with p^N <= STEWART_STUCK_FALSE_ALARM, p = erf(q / (2 sqrt(2) sigma)) the "
        "probability that a still, healthy channel of noise sigma and quantum q "
        "(its value at a bin's centre) repeats, at least STEWART_STUCK_MIN_SAMPLES; "
        "above STEWART_STUCK_MAX_SAMPLES (a quantum large against the noise) the "
        "test is off for that channel. Encoders: sigma = STEWART_LEG_LENGTH_STD, q "
        "from R (sigma^2 + q^2 / 12); with a drive stage the potentiometers: sigma = "
        "STEWART_POT_NOISE_STD / STEWART_POT_GAIN, q = one ADC count / "
        "STEWART_POT_GAIN; angles and rates: sigma from R, q = 0. An isolated "
        "channel is re-admitted after STEWART_READMIT_SAMPLES samples in a row whose "
        "repeat run stayed below half its window. Only a frame that shows noise "
        "counts: some usable channel moved by at least STEWART_STUCK_EVIDENCE of its "
        "noise std since its last reading; otherwise (noise-free inputs, a frame read "
        "again, a platform at rest without noise) the runs hold: nothing says the "
        "channels must vary, and a frame frozen whole is not detected here. The "
        "paper's mode runs no test.", (
            Constant("STUCK_EVIDENCE", 0.1, "of a channel's noise std: a frame that shows noise"),
            Constant("STUCK_FALSE_ALARM", 1e-12, "a still, healthy channel filling its window"),
            Constant("STUCK_MIN_SAMPLES", 10, "the shortest stuck window"),
            Constant("STUCK_MAX_SAMPLES", 80, "the longest: beyond it the test is off"),
            Constant("READMIT_SAMPLES", 50, "in a row below half the window to re-admit"))),
    ConstantGroup(
        "The drift test (runtime_py/channel_health.py has the full story): per "
        "pose channel (legs, Euler angles) a two-sided CUSUM on its parity residual "
        "z: the innovation at the prediction nu0 = y - h(x-) (angles wrapped) less "
        "h_i dq, dq the weighted least-squares pose correction of the accepted pose "
        "channels, over its std sqrt(r_i - h_i Lambda^-1 h_i^T), clipped to "
        "+-STEWART_DRIFT_CLIP: g+ = max(0, g+ + z - K), g- = max(0, g- - z - K) in "
        "each EKF cycle the update accepted the channel (a variance at most "
        "STEWART_DRIFT_MIN_REDUNDANCY r_i: no residual, the sums hold). A sum above "
        "STEWART_DRIFT_H isolates its channel (the largest if several) as the stuck "
        "test does (STEWART_WARN_CHANNEL_ISOLATED from the next sample, counted in "
        "stewart_controller_isolations, the observability check); every parity sum "
        "restarts at 0. One channel is out for drift at a time: an alarm while one "
        "is out re-admits it (the residuals of a leg, its neighbours and the yaw are "
        "nearly collinear: the first pick can be wrong). While isolated for drift, "
        "its screened reading's parity residual outside the fit (over "
        "sqrt(r_i + h_i Lambda^-1 h_i^T)) feeds two re-admission sums of the same "
        "form, each held at most H; it is re-admitted after STEWART_READMIT_SAMPLES "
        "cycles in a row with both at most H / 2, they restart at 0. The body rates "
        "are not tested (no redundancy in a sample; a gyro's drift is its bias's "
        "change, estimated). The paper's mode runs no test.", (
            Constant("DRIFT_K", 1.5, "the CUSUM's allowance, residual stds"),
            Constant("DRIFT_H", 40.0, "its alarm threshold"),
            Constant("DRIFT_CLIP", 3.0, "a residual's clip, stds"),
            Constant("DRIFT_MIN_REDUNDANCY", 0.01, "of r_i: below it no residual"))),
    ConstantGroup(
        "While a channel is isolated, the usable leg and Euler-angle channels must "
        "fix the pose: Lambda = sum h_i^T h_i / R_ii (h_i: J's row, or a unit row) at "
        "the committed estimate positive definite, and each diag(Lambda^-1) at most "
        "STEWART_OBSERVABLE_STD_GROWTH^2 times the one all channels give (else "
        "STEWART_ERR_UNOBSERVABLE). 40: three legs isolated still pass (their "
        "largest growth is 33, and the loop runs on the rest), four do not.", (
            Constant("OBSERVABLE_STD_GROWTH", 40.0),)),
    ConstantGroup("1-norm condition number of J^T above which feedback linearization is refused.", (
        Constant("MAX_JACOBIAN_CONDITION", 1e6),)),
    ConstantGroup(
        "Leg effectiveness (leg i delivers (1 + e_i) times the force commanded): the "
        "law commands F_des / (1 + e_hat_i) with e_hat_i clamped to [MIN, MAX] (a "
        "wild estimate cannot command a division by 0 or a sign flip), and a leg "
        "with e_hat_i below STEWART_LEG_WEAK_EFFECTIVENESS (under half its force, or "
        "its duty's effect on P16 legs) is declared: STEWART_ERR_LEG_WEAK.", (
            Constant("LEG_EFFECTIVENESS_MIN", -0.8),
            Constant("LEG_EFFECTIVENESS_MAX", 1.0),
            Constant("LEG_WEAK_EFFECTIVENESS", -0.5))),
    ConstantGroup(
        "A leg declared in STEWART_REINIT_SAMPLES EKF cycles running while no e_hat "
        "moved by more than STEWART_LEG_EFFECTIVENESS_STILL from the run's first: the "
        "readings no longer tell e (at constant forces each leg's share moves xi as d "
        "does), and the declaration rests on readings that may no longer hold "
        "(garbage fused while the forces varied would leave it declared for good); "
        "e restarts at 0 with its initial variance, uncorrelated, and is learnt again "
        "(a leg still weak is declared again once the forces vary). While e moves, "
        "a declaration stands, and after a restart it stands STEWART_REINIT_SAMPLES "
        "more commits while e is re-learnt (a weak leg is then declared throughout; "
        "garbage clears after them).", (
            Constant("LEG_EFFECTIVENESS_STILL", 0.01),)),
    ConstantGroup(
        "The update's NIS (the sum of nu^2 / s over the accepted channels) summed "
        "over the last STEWART_EFFECTIVENESS_SURPRISE_CYCLES EKF cycles above "
        "STEWART_EFFECTIVENESS_SURPRISE_NIS times as many (twelve channels give 12 a "
        "cycle) and above STEWART_EFFECTIVENESS_SURPRISE_RATIO times the NIS's "
        "running mean (weight STEWART_EFFECTIVENESS_SURPRISE_MEAN_WEIGHT a cycle: "
        "sensors noisier than configured are no surprise; 5x gave 300 a cycle and "
        "restarted e all along): the readings contradict the prediction, as a leg "
        "that lost (or regained) force mid-run makes them. e walks slowly (a leg's "
        "effectiveness belongs to its hardware; a fast walk takes up the model's "
        "other errors), so e's covariance restarts at "
        "STEWART_EFFECTIVENESS_RELEARN_SHARE times its initial one, uncorrelated, "
        "its mean kept, and the change is re-learnt.", (
            Constant("EFFECTIVENESS_SURPRISE_CYCLES", 5),
            Constant("EFFECTIVENESS_SURPRISE_NIS", 40.0),
            Constant("EFFECTIVENESS_SURPRISE_RATIO", 10.0 / 3.0, "10 / 3"),
            Constant("EFFECTIVENESS_SURPRISE_MEAN_WEIGHT", 0.005),
            Constant("EFFECTIVENESS_RELEARN_SHARE", 0.3))),
)


# ---- the board supervisor ----------------------------------------------------

@dataclass(frozen=True)
class Name:
    """A member of an enumeration: its C name's tail, the text it is printed as, a note."""
    name: str
    text: str
    doc: str = ""


SV_STATES = (
    Name("INIT", "INIT", "the I/O is opened and every channel self-tested; outputs at zero"),
    Name("IDLE", "IDLE", "outputs off (zero duty); waits for the start"),
    Name("HOMING", "HOMING", "a slow move of each leg to its length at the start pose, on the "
         "leg readings alone (homing.h)"),
    Name("RUN", "RUN", "the controller tracks the reference (a built-in scenario, a CSV file, "
         "the link's pose or upload)"),
    Name("HOLD", "HOLD", "the controller holds the pose it had when HOLD began"),
    Name("FAULT", "FAULT", "zero duty, latched: only a reset leaves it"),
)

SV_EVENTS = (
    Name("READY", "ready"), Name("START_RUN", "start-run"), Name("START_HOMING", "start-homing"),
    Name("HOMED", "homed"), Name("HOLD", "hold"), Name("RESUME", "resume"), Name("STOP", "stop"),
    Name("DONE", "done"), Name("FAULT", "fault"), Name("RESET", "reset"),
)

#: (from, event, to, when): every transition sv_apply allows; any other pair is refused
SV_TRANSITIONS = (
    ("INIT", "READY", "IDLE", "I/O open and self-test passed"),
    ("INIT", "FAULT", "FAULT", "open or self-test failed"),
    ("IDLE", "START_RUN", "RUN", "start, the legs already at the start pose"),
    ("IDLE", "START_HOMING", "HOMING", "start, a leg farther than the homing tolerance"),
    ("IDLE", "FAULT", "FAULT", "a fault source"),
    ("HOMING", "HOMED", "RUN", "every leg within the tolerance for the settle time"),
    ("HOMING", "STOP", "IDLE", "SIGINT/SIGTERM during homing"),
    ("HOMING", "FAULT", "FAULT", "a fault source, or the homing timed out"),
    ("RUN", "HOLD", "HOLD", "SIGINT/SIGTERM (graceful stop), or the link's hold"),
    ("RUN", "DONE", "IDLE", "the reference ended"),
    ("RUN", "FAULT", "FAULT", "a fault source"),
    ("HOLD", "RESUME", "RUN", "the link's resume"),
    ("HOLD", "STOP", "IDLE", "the hold after a stop request has lasted its time, or a second signal"),
    ("HOLD", "FAULT", "FAULT", "a fault source"),
    ("FAULT", "RESET", "IDLE", "the link's reset"),
)

SV_FAULT_SOURCES = (
    Name("NONE", "none", "no fault"),
    Name("SELF_TEST", "self-test", "open() or self_test() failed (INIT)"),
    Name("IO_READ", "io-read", "read() failed (IDLE..HOLD)"),
    Name("IO_WRITE", "io-write", "write() failed (HOMING..HOLD)"),
    Name("ESTOP", "estop", "the E-stop input is active (IDLE..HOLD)"),
    Name("CHANNEL", "channel", "a channel not ok or non-finite for more than its budget (IDLE..HOLD)"),
    Name("LEG_LIMIT", "leg-limit", "a leg reading within leg_margin of its limits (RUN, HOLD)"),
    Name("SATURATION", "saturation", "a duty (ideal legs: a force) at its limit for more than "
         "sat_budget periods in a row (HOMING..HOLD)"),
    Name("ESTIMATOR", "estimator", "the step's status or conditions ERR_ESTIMATOR or ERR_NUMERIC, "
         "no forward kinematics, too many re-initializations, a channel gated too long "
         "(HOMING..HOLD)"),
    Name("CONTROL", "control", "the control step's output non-finite, or a status it should "
         "never give (HOMING..HOLD)"),
    Name("DEADLINE", "deadline", "more than miss_budget periods missed within miss_window "
         "(HOMING..HOLD)"),
    Name("LINK", "link", "the command link is used and lost (RUN, HOLD)"),
    Name("HOMING_TIMEOUT", "homing-timeout", "HOMING did not reach the start pose in time"),
    Name("REINIT", "reinit", "the estimate re-initialized in more than reinit_budget periods "
         "in a row (HOMING..HOLD)"),
    Name("UNOBSERVABLE", "unobservable", "the step's status or conditions ERR_UNOBSERVABLE "
         "(HOMING..HOLD)"),
    Name("LEG_WEAK", "leg-weak", "the step's status or conditions ERR_LEG_WEAK (HOMING..HOLD)"),
)


# ---- the link (docs/link.md) -------------------------------------------------

LINK_CONSTANTS = (
    Constant("MAGIC", 0x4C53, "the bytes \"SL\""),
    Constant("VERSION", 3, "2: IMU carries the time its reading was taken; "
             "3: authenticated (session, tag)"),
    Constant("KEY_BYTES", 32, "the pre-shared key"),
    Constant("TAG_BYTES", 16, "HMAC-SHA256 truncated to 128 bits (RFC 2104 sec. 5: >= 80)"),
    Constant("OVERHEAD", 44, "header, tag and CRC"),
    Constant("NONCE_BYTES", 16, "a HELLO's fresh random nonce"),
    Constant("MAX_DATAGRAM", 1472, "a 1500-byte Ethernet MTU less the IP and UDP headers"),
    Constant("SHA_PREFIX", 8, "bytes: the first 16 hex digits of the params sha256"),
    Constant("TRAJ_CHUNK_ROWS", 16, "rows (t, q[6]) per TRAJ_CHUNK"),
    Constant("TRAJ_MAX_ROWS", 4096, "rows of one uploaded trajectory (256 chunks)"),
    Constant("LOG_CHUNK_BYTES", 1024, "bytes of the log per LOG_CHUNK"),
    Constant("LOG_MAX_CHUNKS", 64, "LOG_CHUNKs one LOG_REQUEST may ask for"),
)

#: message types: (name, number)
LINK_TYPES = (("HELLO", 1), ("HEARTBEAT", 2), ("COMMAND", 3), ("ACK", 4), ("NACK", 5),
              ("TELEMETRY", 6), ("IMU", 7), ("TRAJ_CHUNK", 8), ("LOG_REQUEST", 9),
              ("LOG_CHUNK", 10))
#: COMMAND codes
LINK_COMMANDS = (("HOLD", 1), ("RESUME", 2), ("POSE", 3), ("SCENARIO", 4), ("STOP", 5),
                 ("RESET", 6), ("ESTOP", 7), ("SHUTDOWN", 8))
#: a SCENARIO command's argument
LINK_SCENARIOS = (("program", 0), ("step", 1), ("dancing", 2), ("uploaded", 3))
#: ACK/NACK reasons: (C name's tail, text, number)
LINK_REASONS = (("OK", "ok", 0), ("VERSION", "version", 1), ("PARAMS", "params", 2),
                ("NO_HELLO", "no-hello", 3), ("STATE", "state", 4), ("ARGUMENT", "argument", 5),
                ("UNKNOWN", "unknown", 6), ("STALE", "stale", 7),
                ("NOT_AT_START", "not-at-start", 8), ("NO_TRAJECTORY", "no-trajectory", 9),
                ("NO_LOG", "no-log", 10))
#: the telemetry's link flags
LINK_FLAGS = (("USED", 1), ("OK", 2), ("TRUTH", 4))


#: a field's wire type: (C type, struct format character, bytes)
WIRE = {"u8": ("uint8_t", "B", 1), "u16": ("uint16_t", "H", 2), "u32": ("uint32_t", "I", 4),
        "u64": ("uint64_t", "Q", 8), "i32": ("int32_t", "i", 4), "i64": ("int64_t", "q", 8),
        "f32": ("float", "f", 4), "f64": ("double", "d", 8), "bytes": ("uint8_t", "s", 1)}


@dataclass(frozen=True)
class Field:
    """A payload field, little-endian on the wire in the order given.

    ``count`` (an int or a LINK constant's name) makes an array: a tuple in
    Python, or ``bytes`` for kind "bytes"; ``rows`` makes it ``[rows][count]``.
    """
    name: str
    kind: str
    doc: str = ""
    count: int | str = 1
    rows: int | str = 1
    default: object = 0


@dataclass(frozen=True)
class Message:
    name: str              # C struct link_<name>, Python class
    python: str
    doc: str
    fields: tuple[Field, ...] = field(default_factory=tuple)


#: every datagram: header, payload (its type's), tag, CRC-16 over header, payload and tag
LINK_HEADER = Message("header", "Header", "A datagram's header", (
    Field("magic", "u16", "LINK_MAGIC", default="MAGIC"),
    Field("version", "u8", "LINK_VERSION", default="VERSION"),
    Field("type", "u8", "link_type"),
    Field("seq", "u32", "the sender's sequence number"),
    Field("t_us", "u64", "the sender's CLOCK_MONOTONIC in us"),
    Field("session", "u64", "0: none (the PC's HELLO)"),
    Field("len", "u16", "payload bytes")))
#: the header's first fields, which every protocol version shares (magic .. t_us)
LINK_SHARED_FIELDS = 5

LINK_MESSAGES = (
    Message("hello", "Hello", "HELLO: each side's first message; its nonce enters the session", (
        Field("role", "u8", "0 the PC, 1 the board"),
        Field("version", "u8", "LINK_VERSION of the sender", default="VERSION"),
        Field("reserved", "u16"),
        Field("params_sha", "bytes", "the params sha256's first LINK_SHA_PREFIX bytes",
              count="SHA_PREFIX"),
        Field("rate_hz", "f32", "board: its loop rate; PC: 0", default=0.0),
        Field("timeout_periods", "u16", "board: the link timeout; PC: 0"),
        Field("decimation", "u16", "board: a telemetry every N periods; PC: 0"),
        Field("nonce", "bytes", "fresh from the sender's CSPRNG: the session is derived from "
              "the PC's and the board's (link_session_id)", count="NONCE_BYTES"))),
    Message("heartbeat", "Heartbeat", "HEARTBEAT: a probe or its answer (the clock estimate)", (
        Field("echo_t_us", "u64", "0: a probe (the peer answers at once); else an answer: "
              "t_us of the probe it answers"),
        Field("echo_seq", "u32", "and its seq"),
        Field("rx_count", "u32", "valid datagrams received from the peer"),
        Field("rx_bad", "u32", "datagrams that failed to decode"))),
    Message("command", "Command", "COMMAND: the PC asks the board to act", (
        Field("cmd", "u8", "link_cmd", default="CMD_HOLD"),
        Field("arg", "u8", "SCENARIO: 0 the program's --scenario, 1 step, 2 dancing, "
              "3 the uploaded trajectory"),
        Field("reserved", "u16"),
        Field("pose", "f64", "POSE: x, y, z (m), phi, theta, psi (rad)", count=6, default=0.0))),
    Message("ack", "Ack", "ACK and NACK: the answer to a HELLO or a COMMAND", (
        Field("seq", "u32", "the seq of the datagram answered"),
        Field("type", "u8", "its type", default="COMMAND"),
        Field("cmd", "u8", "its command code (COMMAND), else 0"),
        Field("reason", "u16", "link_reason (ACK: 0)"))),
    Message("telemetry", "Telemetry", "TELEMETRY: the board's state, every decimation periods", (
        Field("t", "f64", "s, the log's time", default=0.0),
        Field("period", "i64", "k"),
        Field("state", "u8", "sv_state"),
        Field("fault", "u8", "sv_fault_source latched"),
        Field("mode", "u8", "the link's reference mode (0 pose, 1 scenario)"),
        Field("flags", "u8", "LINK_F_*"),
        Field("status", "i32", "the controller's last status (-1: none)", default=-1),
        Field("misses", "u32", "deadline misses so far"),
        Field("latency_us", "u32", "this period's wake-up latency"),
        Field("latency_max_us", "u32"),
        Field("rx_bad", "u32", "datagrams that failed to decode"),
        Field("last_cmd_seq", "u32", "the newest COMMAND seq accepted"),
        Field("rx_bad_mac", "u32", "datagrams whose tag was wrong (forged, another key)"),
        Field("rx_replay", "u32", "authentic, but a seq seen before in the session"),
        Field("rx_unknown", "u32", "of no session the board has (a stranger, an old session)"),
        Field("rx_dropped", "u32", "past the period's budget (a flood)"),
        Field("estimate", "f64", "xi_hat", count=12, default=0.0),
        Field("y", "f64", "the readings", count=12, default=0.0),
        Field("ref", "f64", "q_des, qd_des, qdd_des", count=18, default=0.0),
        Field("force", "f64", "N", count=6, default=0.0),
        Field("duty", "f64", count=6, default=0.0))),
    Message("imu", "Imu", "IMU: a reading the PC took, for the board's estimator", (
        Field("taken_us", "u64", "the PC's monotonic clock (us) when the reading was taken"),
        Field("euler", "f64", "phi, theta, psi (rad)", count=3, default=0.0),
        Field("rates", "f64", "body rates (rad/s)", count=3, default=0.0))),
    Message("traj_chunk", "TrajChunk", "TRAJ_CHUNK: rows index*16 .. of an uploaded trajectory", (
        Field("upload", "u16", "the upload's id (chosen by the PC, new per upload)"),
        Field("index", "u16", "this chunk, 0 .. count-1 (rows index*16 ..)"),
        Field("count", "u16", "chunks of the upload"),
        Field("rows", "u16", "rows in this chunk, 1 .. 16 (the rest is zero)"),
        Field("total_rows", "u32", "rows of the upload, 2 .. LINK_TRAJ_MAX_ROWS"),
        Field("row", "f64", "t (s), x, y, z (m), phi, theta, psi (rad)", count=7,
              rows="TRAJ_CHUNK_ROWS", default=0.0))),
    Message("log_request", "LogRequest", "LOG_REQUEST: the PC asks for chunks of the board's log", (
        Field("offset", "u32", "byte offset into the board's log CSV"),
        Field("chunks", "u16", "LOG_CHUNKs wanted from there, 1 .. LINK_LOG_MAX_CHUNKS", default=1),
        Field("reserved", "u16"))),
    Message("log_chunk", "LogChunk", "LOG_CHUNK: bytes of the board's log", (
        Field("offset", "u32", "of data[0] in the log"),
        Field("size", "u32", "the log's bytes written so far"),
        Field("n", "u16", "valid bytes in data (0: offset >= size)"),
        Field("flags", "u8", "1: the log is complete (the program has stopped logging)"),
        Field("reserved", "u8"),
        Field("data", "bytes", count="LOG_CHUNK_BYTES"))),
)

#: which payload each message type carries
LINK_PAYLOADS = {"HELLO": "hello", "HEARTBEAT": "heartbeat", "COMMAND": "command", "ACK": "ack",
                 "NACK": "ack", "TELEMETRY": "telemetry", "IMU": "imu",
                 "TRAJ_CHUNK": "traj_chunk", "LOG_REQUEST": "log_request",
                 "LOG_CHUNK": "log_chunk"}


def link_constant(name: str) -> int:
    return next(int(c.value) for c in LINK_CONSTANTS if c.name == name)


def field_size(f: Field) -> int:
    """Bytes of a field on the wire."""
    n = f.count if isinstance(f.count, int) else link_constant(f.count)
    rows = f.rows if isinstance(f.rows, int) else link_constant(f.rows)
    return WIRE[f.kind][2] * n * rows


def payload_size(m: Message) -> int:
    return sum(field_size(f) for f in m.fields)


# ---- the sensor model --------------------------------------------------------

@dataclass(frozen=True)
class Formula:
    """A scalar formula, rendered as a C ``static inline`` function (the
    parameters as STEWART_ constants) and as a numpy function (the parameters
    as arguments). Every operation is parenthesized in both, so both evaluate
    in the same order and round alike. Functions: ``round`` (to nearest, ties
    to even: C nearbyint, numpy round), ``clip(x, lo, hi)`` (NaN stays NaN),
    ``pow2(n)`` (2^n as a double)."""
    name: str
    doc: str
    args: tuple[tuple[str, str], ...]        # (name, doc)
    params: tuple[tuple[str, str], ...]      # (name, STEWART_ constant)
    lets: tuple[tuple[str, str], ...]        # (name, expression)
    result: str

    def expressions(self):
        """The parsed lets and result (ast nodes)."""
        return ([(n, ast.parse(e, mode="eval").body) for n, e in self.lets],
                ast.parse(self.result, mode="eval").body)

    def evaluate(self, **values) -> float:
        """The formula at scalar ``values`` (its args and params by name), in
        the order the generated code computes it: for modelgen's own use (the
        runtimes call the generated functions)."""
        names = dict(values)
        lets, result = self.expressions()
        for name, node in lets:
            names[name] = _evaluate(node, names)
        return _evaluate(result, names)


def _evaluate(node, names: dict) -> float:
    if isinstance(node, ast.BinOp):
        a, b = _evaluate(node.left, names), _evaluate(node.right, names)
        op = type(node.op)
        if op is ast.Add:
            return a + b
        if op is ast.Sub:
            return a - b
        if op is ast.Mult:
            return a * b
        if op is ast.Div:
            return a / b
    if isinstance(node, ast.UnaryOp) and isinstance(node.op, ast.USub):
        return -_evaluate(node.operand, names)
    if isinstance(node, ast.Name):
        return names[node.id]
    if isinstance(node, ast.Constant):
        return node.value
    if isinstance(node, ast.Call):
        fn = node.func.id
        args = [_evaluate(a, names) for a in node.args]
        if fn == "round":                           # ties to even, as C's nearbyint
            x = args[0]
            return x if x != x or abs(x) == float("inf") else float(round(x))
        if fn == "clip":
            x, lo, hi = args
            return lo if x < lo else (hi if x > hi else x)
        if fn == "pow2":
            return 2.0 ** args[0]
        other = next(f for f in SENSOR_MODELS if f.name == fn)
        return other.evaluate(**{p: names[p] for p, _ in other.params},
                              **{a: v for (a, _), v in zip(other.args, args)})
    raise ValueError(f"a formula may not hold {ast.dump(node)}")


def sensor_model(name: str) -> Formula:
    return next(f for f in SENSOR_MODELS if f.name == name)


_ADC_PARAMS = (("adc_min", "ADC_MIN"), ("adc_max", "ADC_MAX"), ("adc_bits", "ADC_BITS"))

SENSOR_MODELS = (
    Formula("adc_lsb", "The ADC's step (V per count): adc_bits codes over [adc_min, adc_max).",
            (), _ADC_PARAMS, (), "(adc_max - adc_min) / pow2(adc_bits)"),
    Formula("adc_volts",
            "The ADC's reading (V) of a voltage: adc_bits codes over [adc_min, adc_max), "
            "rounded to the nearest code (ties to even), clipped at the rails.",
            (("volts", "V at the input"),), _ADC_PARAMS,
            (("lsb", "adc_lsb()"),
             ("code", "clip(round((volts - adc_min) / lsb), 0, pow2(adc_bits) - 1)")),
            "adc_min + code * lsb"),
    Formula("potentiometer_length",
            "A leg length (m) as the board reads it: the wiper voltage offset + gain s_true "
            "plus noise_volts, through the ADC (adc_volts), back to metres with the same "
            "calibration.",
            (("s_true", "m, the leg's length"), ("noise_volts", "V, the wiper's noise")),
            (("gain", "POT_GAIN"), ("offset", "POT_OFFSET")) + _ADC_PARAMS,
            (("v", "offset + gain * s_true + noise_volts"),),
            "(adc_volts(v) - offset) / gain"),
)
