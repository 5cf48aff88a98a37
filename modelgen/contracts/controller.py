"""The controller's contract: its status codes, their severity, and its limits."""
from __future__ import annotations

from dataclasses import dataclass


@dataclass(frozen=True)
class Status:
    """One status code of ``stewart_controller_step`` (C name ``STEWART_<name>``)."""
    name: str
    code: int
    message: str           # stewart_status_message's text
    doc: str               # the header's comment: when, and what the controller does


STATUSES = (
    Status("OK", 0, "ok", ""),
    # ---- errors: the call did nothing, or the step's forces are the fallback forces
    Status("ERR_NULL_POINTER", 1, "a pointer argument is NULL",
           "A pointer argument is NULL. Nothing is changed; the forces, if their "
           "pointer is valid, are the fallback forces."),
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
    Status("ERR_BAD_ARGUMENT", 5,
           "an argument is outside its domain: nothing changed",
           "set_estimate: P not exactly symmetric or not positive definite, or the "
           "pose outside the workspace; set_measurement_ages: a negative age. "
           "Nothing is changed."),
    Status("ERR_NUMERIC", 6,
           "a computed value was not finite: state left unchanged, estimate marked lost",
           "step: a computed value came out non-finite (or a generated function "
           "failed). The estimate, covariance and forces are left as they were "
           "before the call, but the estimate is marked lost, so that the next "
           "usable leg lengths re-initialize it; forces = the fallback forces. "
           "set_estimate: a value NaN or infinite, nothing changed."),
    Status("ERR_FORWARD_KINEMATICS", 7,
           "no usable leg lengths or their forward kinematics did not converge: waiting",
           "step, first call after init or reset: the six leg lengths are not all "
           "usable or their forward kinematics did not converge. The controller "
           "stays uninitialized and waits for the next measurement (only the "
           "channel counters change); forces = the fallback forces."),
    Status("ERR_ILL_CONDITIONED", 8, "leg Jacobian at the estimate is singular or ill-conditioned",
           "step: the leg Jacobian at the estimate is singular or its condition "
           "number exceeds STEWART_MAX_JACOBIAN_CONDITION. The estimator runs "
           "normally; forces = the fallback forces."),
    # ---- warnings: the controller works around a problem; the forces are computed
    Status("WARN_ESTIMATE_LOST", 9,
           "estimate lost: predicting until six usable leg lengths re-initialize it",
           "step: the estimate is lost (no leg length accepted for "
           "STEWART_REINIT_SAMPLES samples, or all six usable and two or more gated "
           "for STEWART_REINIT_CONTRADICTED_SAMPLES, the estimate outside the workspace, "
           "or its covariance not positive definite) and not all six leg lengths are "
           "usable to re-initialize it. The mean is predicted, the covariance held, "
           "and the forces are computed on that prediction; the first step with six "
           "usable leg lengths re-initializes (STEWART_WARN_REINITIALIZED). A "
           "supervisor should stop (the board's FAULTs)."),
    Status("WARN_UNOBSERVABLE", 10,
           "the isolated channels leave the pose unobservable: the estimate cannot be trusted",
           "step: the isolated channels leave the pose unobservable (above): the "
           "estimate cannot be trusted; the filter and the law keep running on the "
           "rest, and a supervisor must stop the platform (the board's FAULTs)."),
    Status("WARN_LEG_WEAK", 11,
           "a leg delivers under half the force it is commanded (its effectiveness "
           "estimate below -0.5)",
           "step: a leg's effectiveness estimate e_hat_i is below "
           "STEWART_LEG_WEAK_EFFECTIVENESS: it delivers under half the force it is "
           "commanded (P16 legs: under half its duty's effect). The law still "
           "compensates (F / (1 + e_hat), e_hat clamped) and the forces are "
           "computed as usual; a supervisor should stop (the board's FAULTs with "
           "zero duty)."),
    Status("WARN_REINITIALIZED", 12,
           "estimate re-initialized from forward kinematics of the leg lengths",
           "step: the estimate was lost and has been re-initialized from forward "
           "kinematics of the leg lengths at rest, with the initial covariance (as "
           "at start-up); forces computed on it."),
    Status("WARN_REFERENCE_REFUSED", 13,
           "reference refused (non-finite, too fast, or outside the leg limits): "
           "the last valid pose held",
           "step: the reference is refused: a value NaN or infinite, |qd_des| or "
           "|qdd_des| above STEWART_MAX_REFERENCE_RATE / _ACCELERATION, or q_des "
           "puts a leg within STEWART_LEG_LENGTH_MARGIN of its length limits (the "
           "tracking needs room before the end stops). The controller holds the last "
           "valid reference pose at rest (before any, the estimate's pose); the "
           "estimator runs normally."),
    Status("WARN_MEASUREMENT_NONFINITE", 14,
           "a measurement channel is NaN or infinite: that channel dropped",
           "step: a measurement channel is NaN or infinite. That channel only is "
           "left out of the update (counted as rejected); the others are used; "
           "forces computed as usual."),
    Status("WARN_MEASUREMENT_RANGE", 15,
           "a measurement channel is outside its plausibility limits: that channel dropped",
           "step: a channel is outside its plausibility limits (above). Same "
           "handling as STEWART_WARN_MEASUREMENT_NONFINITE."),
    Status("WARN_MEASUREMENT_LATE", 16,
           "a sensor group's readings are older than the fusion horizon: refused",
           "step: a sensor group's readings are older than the fusion horizon "
           "(their age, stewart_controller_set_measurement_ages, above "
           "STEWART_FUSION_HORIZON_SAMPLES): that group is refused this sample, "
           "as if dropped (counted per channel, stewart_controller_late_counters); "
           "forces computed as usual."),
    Status("WARN_CHANNEL_ISOLATED", 17,
           "a measurement channel is stuck: isolated, the estimator runs on the rest",
           "step: a channel is isolated by the stuck or the drift test (above): left "
           "out of the EKF and of any re-initialization, every sample until "
           "re-admitted; the pose is still observable without it. Counted per "
           "channel (stewart_controller_isolations)."),
    Status("WARN_GATED", 18,
           "a measurement channel failed the innovation gate: that channel dropped",
           "step: a channel's innovation exceeded STEWART_EKF_GATE_SIGMA standard "
           "deviations of its innovation variance: that channel is left out of the "
           "update (counted as gated); forces computed as usual."),
)

#: most severe first: a step's status is the first of these that happened. The
#: codes are numbered in this order (tests/test_contracts.py checks it), so that
#: the most severe is the lowest nonzero code; every error (ERR_*: no forces
#: computed) comes before every warning (WARN_*: the forces computed).
#: ERR_NOT_INITIALIZED, ERR_MEMORY and ERR_BAD_ARGUMENT end a call before
#: anything happens: no step records them among its conditions.
SEVERITY = ("ERR_NULL_POINTER", "ERR_NOT_INITIALIZED", "ERR_MEMORY", "ERR_BAD_MODE",
            "ERR_BAD_ARGUMENT", "ERR_NUMERIC", "ERR_FORWARD_KINEMATICS", "ERR_ILL_CONDITIONED",
            "WARN_ESTIMATE_LOST", "WARN_UNOBSERVABLE", "WARN_LEG_WEAK", "WARN_REINITIALIZED",
            "WARN_REFERENCE_REFUSED", "WARN_MEASUREMENT_NONFINITE", "WARN_MEASUREMENT_RANGE",
            "WARN_MEASUREMENT_LATE", "WARN_CHANNEL_ISOLATED", "WARN_GATED")

#: the codes with which the controller works around a problem: the forces are
#: freshly computed (the warnings, from WARN_FIRST on)
WORKED_AROUND = tuple(s.name for s in STATUSES if s.name.startswith("WARN_"))

#: the first warning's code: a status below it and above OK is an error (no forces
#: computed: the fallback forces)
WARN_FIRST = min(s.code for s in STATUSES if s.name.startswith("WARN_"))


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
        "STEWART_WARN_UNOBSERVABLE). 40: three legs isolated still pass (their "
        "largest growth is 33, and the loop runs on the rest), four do not.", (
            Constant("OBSERVABLE_STD_GROWTH", 40.0),)),
    ConstantGroup("1-norm condition number of J^T above which feedback linearization is refused.", (
        Constant("MAX_JACOBIAN_CONDITION", 1e6),)),
    ConstantGroup(
        "Leg effectiveness (leg i delivers (1 + e_i) times the force commanded): the "
        "law commands F_des / (1 + e_hat_i) with e_hat_i clamped to [MIN, MAX] (a "
        "wild estimate cannot command a division by 0 or a sign flip), and a leg "
        "with e_hat_i below STEWART_LEG_WEAK_EFFECTIVENESS (under half its force, or "
        "its duty's effect on P16 legs) is declared: STEWART_WARN_LEG_WEAK.", (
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
