"""The board program's wiring and rates: the optional ``[board]`` section.

The myRIO-1900's default FPGA personality (NI's "C Support for myRIO") has
three connectors: MXP A and B (34 pins each) and MSP C (20 pins). A name in
the parameter file is ``<connector>/<function><number>``: ``A/PWM0``,
``B/DIO3``, ``C/AI1``. Some names share one physical pin (``A/PWM0`` is
``A/DIO8``, header pin 27); the checks work on physical pins, so a pin is never
used twice under two names.

Sources of the pin facts (public, checked; nothing of NI's code is copied):

- MXP A/B header pins: the pin table of the PneuSoRD driver board's README
  (github.com/PrecisionMechatronicsLab/PneuSoRD), which agrees with NI's
  myRIO-1900 user guide as far as it was recalled;
- SYSSELECT bits of the PWM outputs (A/B: PWM0..2 bits 2, 3, 4; C: PWM0 bit 1,
  PWM1 bit 3) and the DIO banks (DIO 0-7 and 8-15 of A/B, 0-7 of C): public
  projects built on NI's C Support (e.g. "robot.cpp" of a myRIO robot library
  and a "PwmMyRio" class, found by searching for SYSSELECTA), and NI's PWM.c /
  DIO.c / AIO.c as copied in public course repositories;
- the MSP C header pin numbers are from memory of NI's user guide and are NOT
  verified (the default wiring uses MXP A and B only).

PWM: f = 40 MHz / divider / (max + 1), divider one of 1, 2, 4, ..., 64 (NI's
``Pwm_ClockDivider`` values 1..7), duty = compare / (max + 1); the output is
high from the counter's wrap until it equals the compare value, so compare =
max + 1 (never reached) is 100 %. The generator picks the smallest divider
whose max + 1 fits in 16 bits (compare = max + 1 must fit too): the finest
duty resolution for the frequency.
"""
from __future__ import annotations

import math
from dataclasses import dataclass

#: the FPGA's base clock of the default personality, Hz
PWM_CLOCK_HZ = 40_000_000
#: clock dividers of NI's Pwm_ClockDivider (Pwm_1x = 1 ... Pwm_64x = 7)
PWM_DIVIDERS = (1, 2, 4, 8, 16, 32, 64)
#: largest counter steps per period: compare = steps (100 %) must fit in uint16
PWM_MAX_STEPS = 65535
#: the L298N switches up to about 25 kHz (datasheet figure as users quote it)
L298N_MAX_PWM_HZ = 25_000.0
#: fewest duty steps the drive accepts (a coarser duty is a poor servo)
PWM_MIN_STEPS = 100
IMU_SOURCES = ("link", "i2c", "uart")
#: I2c_Counter values of NI's I2C.c for the two bus speeds (hardware.md)
I2C_COUNTERS = {100_000: 187, 400_000: 51}
ESTOP_LEVELS = ("high", "low")
CONNECTOR_LABEL = {"A": "MXP A", "B": "MXP B", "C": "MSP C"}

# header pin numbers; MXP A and B are identical
_MXP_DIO_PINS = (11, 13, 15, 17, 19, 21, 23, 25, 27, 29, 31, 18, 22, 26, 32, 34)
_MXP_DIO_ALSO = {5: "SPI.CLK", 6: "SPI.MISO", 7: "SPI.MOSI", 8: "PWM0", 9: "PWM1", 10: "PWM2",
                 11: "ENC.A", 12: "ENC.B", 14: "I2C.SCL", 15: "I2C.SDA"}
_MXP_AI_PINS = (3, 5, 7, 9)
_MXP_PWM_DIO = (8, 9, 10)                 # PWMk is DIO(8+k)
_MXP_PWM_SYSSELECT_BIT = (2, 3, 4)
# MSP C (unverified pin numbers, see the module docstring)
_MSP_DIO_PINS = (11, 12, 13, 14, 15, 16, 17, 18)
_MSP_DIO_ALSO = {0: "ENC0.A", 2: "ENC0.B", 3: "PWM0", 4: "ENC1.A", 6: "ENC1.B", 7: "PWM1"}
_MSP_AI_PINS = ((7, 8), (9, 10))          # differential AI0+/-, AI1+/-
_MSP_PWM_DIO = (3, 7)
_MSP_PWM_SYSSELECT_BIT = (1, 3)

#: input range (V) of the analog inputs: MXP 0-5 V (unsigned), MSP C +-10 V (signed)
AI_RANGE = {"A": (0.0, 5.0), "B": (0.0, 5.0), "C": (-10.0, 10.0)}


@dataclass(frozen=True)
class Pin:
    """One nameable channel of the default personality."""

    name: str            # "A/DIO3"
    connector: str       # "A", "B", "C"
    kind: str            # "DIO", "PWM", "AI"
    index: int           # the channel number within its kind on the connector
    header: tuple        # header pin number(s)
    also: str = ""       # the pin's other function, if any

    @property
    def connector_index(self) -> int:
        return "ABC".index(self.connector)

    @property
    def physical(self) -> tuple:
        return tuple((self.connector, h) for h in self.header)

    def describe(self) -> str:
        pins = "/".join(str(h) for h in self.header)
        return f"{CONNECTOR_LABEL[self.connector]} pin{'s' if len(self.header) > 1 else ''} {pins}"


def _pin_table() -> dict[str, Pin]:
    pins = {}
    for c in "AB":
        for i, h in enumerate(_MXP_DIO_PINS):
            pins[f"{c}/DIO{i}"] = Pin(f"{c}/DIO{i}", c, "DIO", i, (h,), _MXP_DIO_ALSO.get(i, ""))
        for i, d in enumerate(_MXP_PWM_DIO):
            pins[f"{c}/PWM{i}"] = Pin(f"{c}/PWM{i}", c, "PWM", i, (_MXP_DIO_PINS[d],), f"DIO{d}")
        for i, h in enumerate(_MXP_AI_PINS):
            pins[f"{c}/AI{i}"] = Pin(f"{c}/AI{i}", c, "AI", i, (h,))
    for i, h in enumerate(_MSP_DIO_PINS):
        pins[f"C/DIO{i}"] = Pin(f"C/DIO{i}", "C", "DIO", i, (h,), _MSP_DIO_ALSO.get(i, ""))
    for i, d in enumerate(_MSP_PWM_DIO):
        pins[f"C/PWM{i}"] = Pin(f"C/PWM{i}", "C", "PWM", i, (_MSP_DIO_PINS[d],), f"DIO{d}")
    for i, h in enumerate(_MSP_AI_PINS):
        pins[f"C/AI{i}"] = Pin(f"C/AI{i}", "C", "AI", i, h)
    return pins


PINS = _pin_table()


def sysselect_bit(pin: Pin) -> int:
    """The bit of SYSSELECT<connector> that routes a PWM output to its pin."""
    assert pin.kind == "PWM"
    return (_MSP_PWM_SYSSELECT_BIT if pin.connector == "C" else _MXP_PWM_SYSSELECT_BIT)[pin.index]


def i2c_pins(bus: str) -> tuple[Pin, Pin]:
    """SCL and SDA of the MXP I2C bus of connector ``bus`` (DIO14, DIO15)."""
    return PINS[f"{bus}/DIO14"], PINS[f"{bus}/DIO15"]


@dataclass(frozen=True)
class PwmSettings:
    """The PWM registers for a requested frequency, and what they achieve."""

    requested_hz: float
    divider: int          # 1, 2, ..., 64
    clock_select: int     # NI's Pwm_ClockDivider value (1 for Pwm_1x ... 7 for Pwm_64x)
    counter_max: int      # Pwm_CounterMaximum
    steps: int            # counter_max + 1: compare values 0..steps give 0..100 %

    @property
    def achieved_hz(self) -> float:
        return PWM_CLOCK_HZ / (self.divider * self.steps)

    @property
    def resolution(self) -> float:
        """Duty per compare step."""
        return 1.0 / self.steps

    @property
    def bits(self) -> float:
        return math.log2(self.steps)


def pwm_settings(frequency_hz: float) -> PwmSettings | None:
    """The smallest divider whose counter fits (finest duty), or None if the
    frequency is below what the 16-bit counter reaches with the largest divider."""
    for k, div in enumerate(PWM_DIVIDERS):
        steps = int(round(PWM_CLOCK_HZ / (div * frequency_hz)))
        if steps <= PWM_MAX_STEPS:
            return PwmSettings(frequency_hz, div, k + 1, steps - 1, steps) if steps >= 1 else None
    return None


MIN_PWM_HZ = PWM_CLOCK_HZ / (PWM_DIVIDERS[-1] * PWM_MAX_STEPS)


@dataclass(frozen=True)
class BoardParams:
    """The ``[board]`` section, resolved (defaults filled in). Legs in the order of [geometry]."""

    pwm: tuple = ("A/PWM0", "A/PWM1", "A/PWM2", "B/PWM0", "B/PWM1", "B/PWM2")
    in1: tuple = ("A/DIO0", "A/DIO2", "A/DIO4", "B/DIO0", "B/DIO2", "B/DIO4")
    in2: tuple = ("A/DIO1", "A/DIO3", "A/DIO5", "B/DIO1", "B/DIO3", "B/DIO5")
    pot: tuple = ("A/AI0", "A/AI1", "A/AI2", "B/AI0", "B/AI1", "B/AI2")
    pot_gain: tuple = (22.5,) * 6            # V/m
    pot_offset: tuple = (-5.825,) * 6        # V
    pwm_frequency: float = 20_000.0          # Hz, requested
    imu_source: str = "link"
    imu_bus: str = "A"
    imu_i2c_address: int = 0x28
    imu_i2c_speed: int = 400_000
    imu_uart_baud: int = 115_200
    imu_timeout_periods: int = 5
    estop_pin: str = "A/DIO13"               # "" = none
    estop_active: str = "high"
    loop_rate: float = 100.0                 # Hz
    rt_priority: int = 70
    deadline_miss_budget: int = 10           # misses tolerated per window
    saturation_budget_s: float = 0.5         # s at |duty| = 1 tolerated
    reinit_budget_s: float = 0.5             # s re-initialized in a row tolerated
    leg_margin: float = 0.005                # m inside the leg limits
    link_timeout_periods: int = 5

    @property
    def pwm_setting(self) -> PwmSettings:
        return pwm_settings(self.pwm_frequency)

    @property
    def loop_period_ns(self) -> int:
        return int(round(1e9 / self.loop_rate))

    @property
    def deadline_miss_window(self) -> int:
        """Periods of the window the deadline-miss budget counts in: one second."""
        return max(1, int(round(self.loop_rate)))

    @property
    def saturation_budget_periods(self) -> int:
        return max(1, int(math.ceil(self.saturation_budget_s * self.loop_rate - 1e-9)))

    @property
    def reinit_budget_periods(self) -> int:
        return max(1, int(math.ceil(self.reinit_budget_s * self.loop_rate - 1e-9)))

    def pins(self, role: str) -> list[Pin]:
        return [PINS[n] for n in getattr(self, role)]

    def wiring_rows(self) -> list[tuple]:
        """(leg, role, name, header pin text) for the wiring table of docs/guides/board.md."""
        rows = []
        for i in range(6):
            for role in ("pwm", "in1", "in2", "pot"):
                p = PINS[getattr(self, role)[i]]
                rows.append((i + 1, role, p.name, p.describe()))
        return rows


_KEYS = ("pwm", "in1", "in2", "pot", "pot_gain", "pot_offset", "pwm_frequency", "imu_source",
         "imu_bus", "imu_i2c_address", "imu_i2c_speed", "imu_uart_baud", "imu_timeout_periods",
         "estop_pin", "estop_active", "loop_rate", "rt_priority", "deadline_miss_budget",
         "saturation_budget_s", "reinit_budget_s", "leg_margin", "link_timeout_periods")
KEYS = frozenset(_KEYS)
_KIND_OF_ROLE = {"pwm": "PWM", "in1": "DIO", "in2": "DIO", "pot": "AI"}
_ROLE_TEXT = {"pwm": "PWM (L298N EN)", "in1": "IN1", "in2": "IN2", "pot": "potentiometer",
              "estop": "E-stop", "i2c": "IMU I2C"}


def resolve(ck, table: dict, *, pot_gain: float, pot_offset: float, sample_time: float,
            min_length: float, max_length: float, home_legs=None, warn=None) -> BoardParams:
    """Validate ``[board]`` (every key optional) into :class:`BoardParams`.

    ``ck`` is the parameter checker (:class:`modelgen.param_rules.Checker`: problems are
    collected there, one line each); ``pot_gain``/``pot_offset`` are the
    ``[actuators]`` values the calibration defaults to, ``sample_time`` the
    loop rate's default, ``home_legs`` the home pose's leg lengths (the leg
    margin must leave them inside) when known.
    """
    v = {}
    warn = warn if warn is not None else (lambda message: None)
    pin_ok = _pin_lists(ck, table, v)
    _pot_calibration(ck, table, v, pot_gain, pot_offset)
    _pwm_frequency(ck, table, v)
    _imu(ck, table, v)
    pin_ok = _estop(ck, table, v) and pin_ok
    _rates_and_budgets(ck, table, v, sample_time, min_length, max_length)
    b = BoardParams(**v)

    def problem_or_warning(explicit: bool, name, value, rule):
        # an explicit [board] value is checked as a rule; a default (the user
        # did not write it, e.g. a simulation-only platform) only warns
        if explicit:
            ck.fail(name, value, rule)
        else:
            warn(f"{name} = {value} (default): {rule}; the board program would refuse it")

    finding = _home_outside_margin(table, v, b, home_legs, min_length, max_length)
    if finding is not None:
        problem_or_warning(*finding)
    # physical pins: no pin twice (under any of its names)
    if pin_ok:
        _check_pins(ck, b)
    for finding in _pots_outside_range(table, v, b, min_length, max_length):
        problem_or_warning(*finding)
    return b


def _number(ck, table: dict, key: str, *, positive=False, nonneg=False):
    """``board.<key>`` as a number, or None if absent or bad (the problem recorded)."""
    if key in table:
        x = ck.number("board", key, positive=positive, nonneg=nonneg)
        return x if math.isfinite(x) else None
    return None


def _integer(ck, table: dict, key: str, minimum: int, maximum: int | None = None):
    """``board.<key>`` as an integer in [minimum, maximum], or None if absent or bad."""
    if key not in table:
        return None
    x = table[key]
    if isinstance(x, bool) or not isinstance(x, int):
        ck.fail(f"board.{key}", x, "must be an integer")
        return None
    if x < minimum or (maximum is not None and x > maximum):
        rule = (f"must be in [{minimum}, {maximum}]" if maximum is not None
                else f"must be >= {minimum}")
        ck.fail(f"board.{key}", x, rule)
        return None
    return x


def _choice(ck, table: dict, key: str, options):
    """``board.<key>`` as one of the strings ``options``, or None if absent or bad."""
    if key not in table:
        return None
    x = table[key]
    if not isinstance(x, str) or x not in options:
        ck.fail(f"board.{key}", x, "must be one of " + ", ".join(f'"{o}"' for o in options))
        return None
    return x


def _pin_lists(ck, table: dict, v: dict) -> bool:
    """The legs' pins (pwm, in1, in2, pot: six names each, every one a channel
    of its kind) into ``v``; False if any list is bad (the pins are then not
    checked against each other)."""
    base = BoardParams()
    pin_ok = True
    for role in ("pwm", "in1", "in2", "pot"):
        names = table.get(role, getattr(base, role))
        kind = _KIND_OF_ROLE[role]
        if (not isinstance(names, list) and not isinstance(names, tuple)) or len(names) != 6 \
                or not all(isinstance(n, str) for n in names):
            ck.fail(f"board.{role}", names, "must be a list of 6 pin names (one per leg), "
                    f'e.g. "A/{kind}0"')
            pin_ok = False
            continue
        bad = False
        for i, n in enumerate(names):
            p = PINS.get(n)
            if p is None:
                known = sorted(k for k, q in PINS.items() if q.kind == kind)
                ck.fail(f"board.{role}", list(names), f'leg {i + 1}\'s "{n}" is not a {kind} channel '
                        f"of the myRIO-1900's default personality (known: {', '.join(known)})")
                bad = True
            elif p.kind != kind:
                ck.fail(f"board.{role}", list(names), f'leg {i + 1}\'s "{n}" is not a {kind} '
                        f"channel (it is {p.kind})")
                bad = True
        if bad:
            pin_ok = False
        else:
            v[role] = tuple(names)
    return pin_ok


def _pot_calibration(ck, table: dict, v: dict, pot_gain: float, pot_offset: float) -> None:
    """The potentiometers' gain (V/m, not 0) and offset (V) into ``v``: a number
    (all legs) or 6 numbers; default [actuators]'."""
    for key, default in (("pot_gain", pot_gain), ("pot_offset", pot_offset)):
        x = table.get(key, default)
        if isinstance(x, (int, float)) and not isinstance(x, bool):
            vals = [float(x)] * 6
        elif isinstance(x, list) and len(x) == 6 and all(
                isinstance(e, (int, float)) and not isinstance(e, bool) for e in x):
            vals = [float(e) for e in x]
        else:
            ck.fail(f"board.{key}", x, "must be a number (every leg) or a list of 6 numbers")
            continue
        if not all(math.isfinite(e) for e in vals):
            ck.fail(f"board.{key}", x, "must be finite")
            continue
        if key == "pot_gain" and any(e == 0 for e in vals):
            ck.fail(f"board.{key}", x, "must not be 0")
            continue
        v[key] = tuple(vals)


def _pwm_frequency(ck, table: dict, v: dict) -> None:
    """The PWM frequency into ``v``: at most what the L298N switches, at least
    what the 16-bit counter reaches, with PWM_MIN_STEPS duty steps or more."""
    f = _number(ck, table, "pwm_frequency", positive=True)
    if f is not None:
        s = pwm_settings(f)
        if f > L298N_MAX_PWM_HZ:
            ck.fail("board.pwm_frequency", f, f"must be <= {L298N_MAX_PWM_HZ:g} Hz (the L298N "
                    "switches up to about 25 kHz)")
        elif s is None:
            ck.fail("board.pwm_frequency", f, f"must be >= {MIN_PWM_HZ:.4g} Hz (40 MHz / 64 / "
                    "65535: the slowest the 16-bit counter reaches)")
        elif s.steps < PWM_MIN_STEPS:
            ck.fail("board.pwm_frequency", f, f"gives only {s.steps} duty steps (at least "
                    f"{PWM_MIN_STEPS})")
        else:
            v["pwm_frequency"] = f


def _imu(ck, table: dict, v: dict) -> None:
    """The IMU's source, bus, I2C address and speed, UART baud rate and the
    IMU's and the link's timeouts (periods) into ``v``."""
    x = _choice(ck, table, "imu_source", IMU_SOURCES)
    if x is not None:
        v["imu_source"] = x
    x = _choice(ck, table, "imu_bus", ("A", "B"))
    if x is not None:
        v["imu_bus"] = x
    x = _integer(ck, table, "imu_i2c_address", 0x08, 0x77)
    if x is not None:
        v["imu_i2c_address"] = x
    if "imu_i2c_speed" in table:
        x = table["imu_i2c_speed"]
        if isinstance(x, bool) or x not in I2C_COUNTERS:
            ck.fail("board.imu_i2c_speed", x, "must be 100000 or 400000 (bit/s: the MXP I2C's "
                    "two speeds)")
        else:
            v["imu_i2c_speed"] = int(x)
    x = _integer(ck, table, "imu_uart_baud", 300, 230_400)
    if x is not None:
        v["imu_uart_baud"] = x
    for key in ("imu_timeout_periods", "link_timeout_periods"):
        x = _integer(ck, table, key, 1)
        if x is not None:
            v[key] = x


def _estop(ck, table: dict, v: dict) -> bool:
    """The E-stop's input (a DIO channel or none) and active level into ``v``;
    False if the pin is bad (the pins are then not checked against each other)."""
    pin_ok = True
    if "estop_pin" in table:
        x = table["estop_pin"]
        if not isinstance(x, str) or (x != "" and (x not in PINS or PINS[x].kind != "DIO")):
            ck.fail("board.estop_pin", x, 'must be a DIO channel (e.g. "A/DIO13") or "" (none)')
            pin_ok = False
        else:
            v["estop_pin"] = x
    x = _choice(ck, table, "estop_active", ESTOP_LEVELS)
    if x is not None:
        v["estop_active"] = x
    return pin_ok


def _rates_and_budgets(ck, table: dict, v: dict, sample_time: float, min_length: float,
                       max_length: float) -> None:
    """The loop rate (default 1 / sample time), the real-time priority, the
    supervisor's budgets (deadline misses, saturation, re-initialization) and
    the leg margin (leaving some stroke) into ``v``."""
    rate = _number(ck, table, "loop_rate", positive=True)
    if rate is not None:
        if rate > 10_000:
            ck.fail("board.loop_rate", rate, "must be <= 10000 Hz")
        else:
            v["loop_rate"] = rate
    elif "loop_rate" not in table and math.isfinite(sample_time) and sample_time > 0:
        v["loop_rate"] = 1.0 / sample_time
    x = _integer(ck, table, "rt_priority", 1, 98)
    if x is not None:
        v["rt_priority"] = x
    x = _integer(ck, table, "deadline_miss_budget", 0)
    if x is not None:
        v["deadline_miss_budget"] = x
    x = _number(ck, table, "saturation_budget_s", positive=True)
    if x is not None:
        v["saturation_budget_s"] = x
    x = _number(ck, table, "reinit_budget_s", positive=True)
    if x is not None:
        v["reinit_budget_s"] = x
    x = _number(ck, table, "leg_margin", nonneg=True)
    if x is not None:
        if math.isfinite(min_length) and math.isfinite(max_length) \
                and not 2 * x < max_length - min_length:
            ck.fail("board.leg_margin", x, "must leave some stroke: 2 x margin < legs.max_length - "
                    f"legs.min_length = {max_length - min_length:.6g} m")
        else:
            v["leg_margin"] = x


def _home_outside_margin(table: dict, v: dict, b: BoardParams, home_legs, min_length: float,
                         max_length: float):
    """The home pose must lie inside the margin (or the board could not even
    home): the first leg outside as (explicit, field, value, rule), or None.
    A home pose outside the leg limits themselves is the home pose's problem."""
    if home_legs is not None and ("leg_margin" in v or "leg_margin" not in table) \
            and math.isfinite(min_length) and math.isfinite(max_length) \
            and all(min_length <= s <= max_length for s in home_legs):
        lo, hi = min_length + b.leg_margin, max_length - b.leg_margin
        for i, s in enumerate(home_legs):
            if not lo <= s <= hi:
                return ("leg_margin" in table, "board.leg_margin", b.leg_margin,
                        f"puts the home pose's leg {i + 1} ({s:.6g} m) outside "
                        f"[{lo:.6g}, {hi:.6g}] m")
    return None


def _pots_outside_range(table: dict, v: dict, b: BoardParams, min_length: float,
                        max_length: float):
    """The calibration against the inputs' ranges (the whole stroke must be
    readable): each leg whose potentiometer leaves its input's range, as
    (explicit, field, value, rule)."""
    if "pot" in v and "pot_gain" in v and "pot_offset" in v and math.isfinite(min_length) \
            and math.isfinite(max_length):
        for i in range(6):
            p = PINS[b.pot[i]]
            lo_v, hi_v = AI_RANGE[p.connector]
            ends = sorted(b.pot_offset[i] + b.pot_gain[i] * s for s in (min_length, max_length))
            if ends[0] < lo_v - 1e-6 or ends[1] > hi_v + 1e-6:
                key = "pot_offset" if "pot_offset" in table and "pot_gain" not in table \
                    else "pot_gain"
                yield ("pot_gain" in table or "pot_offset" in table, f"board.{key}",
                       list(getattr(b, key)),
                       f"leg {i + 1}'s potentiometer spans [{ends[0]:.4g}, "
                       f"{ends[1]:.4g}] V over [legs.min_length, legs.max_length] = "
                       f"[{min_length}, {max_length}] m, outside {p.name}'s input "
                       f"range [{lo_v:g}, {hi_v:g}] V")


def _check_pins(ck, b: BoardParams) -> None:
    used = {}   # (connector, header pin) -> (field, description)

    def take(field_name, names, pin: Pin, what: str):
        for phys in pin.physical:
            if phys in used:
                other_field, other_what = used[phys]
                ck.fail(field_name, names, f"{what} {pin.name} ({pin.describe()}) is already "
                        f"{other_what} ({other_field})")
                return
        for phys in pin.physical:
            used[phys] = (field_name, f"{what} {pin.name}")

    for role in ("pwm", "in1", "in2", "pot"):
        names = list(getattr(b, role))
        for i, n in enumerate(names):
            take(f"board.{role}", names, PINS[n], f"leg {i + 1}'s {_ROLE_TEXT[role]}")
    if b.estop_pin:
        take("board.estop_pin", b.estop_pin, PINS[b.estop_pin], "the E-stop input")
    if b.imu_source == "i2c":
        for p in i2c_pins(b.imu_bus):
            take("board.imu_bus", b.imu_bus, p, f"the IMU's I2C {p.also}")
