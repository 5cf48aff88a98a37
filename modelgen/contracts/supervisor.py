"""The board supervisor's contract: states, events, transitions, fault sources."""
from __future__ import annotations

from dataclasses import dataclass


@dataclass(frozen=True)
class Name:
    """A member of an enumeration: its C name's tail, the text it is printed as, a note."""
    name: str
    text: str
    doc: str = ""


SV_STATES = (
    Name("INIT", "INIT", "zero; the I/O opened, every channel self-tested"),
    Name("IDLE", "IDLE", "off (zero duty); waits for the start"),
    Name("HOMING", "HOMING", "each leg moved to its length at the start pose on its own "
         "reading (homing.h; ideal legs: the controller in its governed stage)"),
    Name("RUN", "RUN", "the controller on the reference (a built-in scenario, a CSV file, or "
         "the link's: board_app.link_reference)"),
    Name("HOLD", "HOLD", "the controller on the pose it had when HOLD began, at rest"),
    Name("FAULT", "FAULT", "zero duty, latched until a reset"),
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
    ("IDLE", "START_RUN", "RUN", "the start (after --idle), every leg within the homing "
     "tolerance of the start pose"),
    ("IDLE", "START_HOMING", "HOMING", "the start, a leg farther than the homing tolerance"),
    ("IDLE", "FAULT", "FAULT", "a fault source"),
    ("HOMING", "HOMED", "RUN", "every leg within the homing tolerance for the settle time"),
    ("HOMING", "STOP", "IDLE", "SIGINT/SIGTERM during homing"),
    ("HOMING", "FAULT", "FAULT", "a fault source, or the homing timed out"),
    ("RUN", "HOLD", "HOLD", "SIGINT/SIGTERM (graceful stop), or the link's hold"),
    ("RUN", "DONE", "IDLE", "the reference ended"),
    ("RUN", "FAULT", "FAULT", "a fault source"),
    ("HOLD", "RESUME", "RUN", "the link's resume"),
    ("HOLD", "STOP", "IDLE", "the hold after a stop request is over (--hold), or a second signal"),
    ("HOLD", "FAULT", "FAULT", "a fault source"),
    ("FAULT", "RESET", "IDLE", "the link's reset (the link alive)"),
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
    Name("ESTIMATOR", "estimator", "the step's status or conditions WARN_ESTIMATE_LOST or ERR_NUMERIC, "
         "no forward kinematics, too many re-initializations, a channel gated too long "
         "(HOMING..HOLD)"),
    Name("CONTROL", "control", "the control step's output non-finite, or a status it should "
         "never give (HOMING..HOLD)"),
    Name("DEADLINE", "deadline", "more than miss_budget periods missed within miss_window "
         "(HOMING..HOLD)"),
    Name("LINK", "link", "the command link used and lost (RUN, HOLD)"),
    Name("HOMING_TIMEOUT", "homing-timeout", "HOMING did not reach the start pose in time"),
    Name("REINIT", "reinit", "the estimate re-initialized in more than reinit_budget periods "
         "in a row (HOMING..HOLD)"),
    Name("UNOBSERVABLE", "unobservable", "the step's status or conditions WARN_UNOBSERVABLE "
         "(HOMING..HOLD)"),
    Name("LEG_WEAK", "leg-weak", "the step's status or conditions WARN_LEG_WEAK (HOMING..HOLD)"),
)
