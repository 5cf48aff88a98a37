"""Sensor and actuator faults injected into the closed loop on demand.

A fault is written as a name and ``key=value`` pairs, comma-separated, e.g.
``imu-dropout,t=10,d=1`` or ``force-loss,leg=4,value=0.5``. Keys: ``t`` the
start (s, default 0), ``d`` the duration (s; default one sample, or the rest of
the run for ``noise-scale``, ``force-loss`` and ``delay``), ``leg`` (1-6),
``channel`` (a measurement: ``s1``..``s6``, ``phi``, ``theta``, ``psi``,
``wx``, ``wy``, ``wz``), ``rate`` (``drift`` only: the channel's unit per
second), ``group`` (``delay`` only: ``legs`` the six leg
lengths, ``imu`` the Euler angles and body rates; default every channel) and
``value``. The window is the samples k with
round(t/dt) <= k < round(t/dt) + max(1, round(d/dt)), clipped to the run.

:class:`FaultSchedule` is the ``faults`` argument of ``sim.simulate``: per
sample it changes the measurement y (12,) the controller gets
(``sensors(k, y, y_true)``) and the forces F (6,) the plant gets
(``actuators(k, F)``), in place. On P16 legs (``--actuators p16``) the plant
takes duties, not forces, and ``actuators`` gets the duties: ``force-loss``
then scales the leg's duty, i.e. the voltage value d V_s its motor sees (a
weak bridge channel or supply; modelgen.drive), so the motor's force from the
duty is value times at stall and beyond the bridge's dead band; the back-EMF
is the motor's own, so at speed the loss is larger than 1 - value. The duty
recorded is the commanded one. Sensor faults apply in three stages:
``noise-scale`` first (y = y_true + value (y - y_true), on the noisy and, if
the encoders are quantized, quantized y: the quantization error is scaled
too), then the others in the order given (a ``stuck`` reading is frozen at
the value the earlier stages gave at its start), ``delay`` last (it carries
the faulted readings late, as a slow bus would; before the first late
reading has arrived, at k < value, its channels give no reading: NaN, dropped).
"""
from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

CHANNELS = ("s1", "s2", "s3", "s4", "s5", "s6", "phi", "theta", "psi", "wx", "wy", "wz")
KEYS = ("t", "d", "leg", "channel", "group", "value", "rate")
#: the sensor groups of ``delay``'s ``group`` key: their y indices
GROUPS = {"legs": tuple(range(6)), "imu": tuple(range(6, 12))}
#: force-delay's largest value (samples)
MAX_FORCE_DELAY = 1000
EULER = (6, 7, 8)
GYRO = (9, 10, 11)


@dataclass(frozen=True)
class Kind:
    """What a fault name needs: the keys it requires and accepts, whether it
    lasts to the end of the run by default, and where it acts."""

    help: str
    required: tuple[str, ...] = ()
    optional: tuple[str, ...] = ()
    to_end: bool = False
    stage: str = "sensor"     # "scale", "sensor", "delay" or "actuator"


#: every fault; the help says what it does to y (12,) or F (6,)
KINDS = {
    "imu-dropout": Kind("Euler angles and body rates NaN"),
    "gyro-dropout": Kind("body rates NaN"),
    "encoder-dropout": Kind("that leg length NaN", ("leg",)),
    "encoder-spike": Kind("value (m) added to that leg length", ("leg", "value")),
    "encoder-stuck": Kind("that leg length frozen at its reading at t", ("leg",)),
    "gyro-stuck": Kind("body rates frozen at their reading at t"),
    "stuck": Kind("the channel frozen at its reading at t", ("channel",)),
    "imu-bias": Kind("value added to the channel (any channel, its SI unit)",
                     ("channel", "value")),
    "drift": Kind("the channel gains rate (its SI unit per second) times the time since t: "
                  "a slowly growing offset (an encoder's or a gyro's drift)", ("channel", "rate"),
                  to_end=True),
    "set": Kind("the channel set to value (its SI unit)", ("channel", "value")),
    "noise-scale": Kind("the sensor noise times value", ("value",), to_end=True, stage="scale"),
    "delay": Kind("measurements value samples late (group=legs or imu: only that group's; "
                  "default all)", ("value",), ("group",), to_end=True, stage="delay"),
    "force-delay": Kind("the plant gets the forces (P16 legs: the duties) value samples late, "
                        "a fraction f of a sample as (1 - f) F[k - m] + f F[k - m - 1]; the "
                        "controller is not told (an actuator's or a bus's lag): the loop's "
                        "delay margin (analyze) says how much it takes", ("value",),
                        to_end=True, stage="force-delay"),
    "force-loss": Kind("that actuator delivers value times its force (P16 legs: the motor "
                       "gets value times the commanded duty, so its force from the duty, at "
                       "stall, is value times)", ("leg", "value"), to_end=True, stage="actuator"),
}


@dataclass(frozen=True)
class Fault:
    """One parsed fault: ``start`` (s), ``duration`` (s, None = to the end of
    the run), ``leg`` (0-5 or None), ``channels`` the y indices it acts on,
    ``value`` (None if it takes none) and ``spec`` as given."""

    name: str
    spec: str
    start: float
    duration: float | None
    leg: int | None
    channels: tuple[int, ...]
    value: float | None

    @property
    def kind(self) -> Kind:
        return KINDS[self.name]

    def window(self, n_samples: int, dt: float) -> tuple[int, int]:
        """Samples [k0, k1) it is active in (k1 <= n_samples)."""
        k0 = int(round(self.start / dt))
        if self.duration is None:
            return k0, n_samples
        return k0, min(n_samples, k0 + max(1, int(round(self.duration / dt))))


def _number(key: str, text: str, spec: str) -> float:
    try:
        x = float(text)
    except ValueError:
        x = math.nan
    if not math.isfinite(x):
        raise ValueError(f"fault {spec!r}: {key}={text} is not a finite number")
    return x


def _fields(spec: str) -> tuple[str, dict[str, str]]:
    """The name and the key=value pairs of a spec, refusing unknown or repeated keys."""
    name, *pairs = [p.strip() for p in spec.split(",")]
    if name not in KINDS:
        raise ValueError(f"unknown fault {name!r} in {spec!r}: known are {', '.join(KINDS)}")
    fields: dict[str, str] = {}
    for pair in pairs:
        key, eq, text = pair.partition("=")
        key, text = key.strip(), text.strip()
        if not eq or not text:
            raise ValueError(f"fault {spec!r}: {pair!r} is not key=value")
        if key not in KEYS:
            raise ValueError(f"fault {spec!r}: unknown key {key!r} (keys: {', '.join(KEYS)})")
        if key in fields:
            raise ValueError(f"fault {spec!r}: {key} given twice")
        fields[key] = text
    kind = KINDS[name]
    allowed = ("t", "d") + kind.required + kind.optional
    for key in fields:
        if key not in allowed:
            raise ValueError(f"fault {spec!r}: {name} takes no {key} "
                             f"(it takes {', '.join(allowed)})")
    for key in kind.required:
        if key not in fields:
            raise ValueError(f"fault {spec!r}: {name} needs {key}=")
    return name, fields


def _channels(name: str, leg: int | None, fields: dict, spec: str) -> tuple[int, ...]:
    """The y indices a sensor fault acts on."""
    if "channel" in fields:
        if fields["channel"] not in CHANNELS:
            raise ValueError(f"fault {spec!r}: unknown channel {fields['channel']!r} "
                             f"(channels: {', '.join(CHANNELS)})")
        return (CHANNELS.index(fields["channel"]),)
    if name == "delay":
        if "group" in fields and fields["group"] not in GROUPS:
            raise ValueError(f"fault {spec!r}: unknown group {fields['group']!r} "
                             f"(groups: {', '.join(GROUPS)})")
        return GROUPS[fields["group"]] if "group" in fields else tuple(range(12))
    if name == "noise-scale":
        return tuple(range(12))
    if name == "imu-dropout":
        return EULER + GYRO
    if name in ("gyro-dropout", "gyro-stuck"):
        return GYRO
    if leg is not None and KINDS[name].stage != "actuator":
        return (leg,)
    return ()


def _check_value(name: str, value: float, spec: str) -> None:
    if name in ("noise-scale", "force-loss") and value < 0:
        raise ValueError(f"fault {spec!r}: value must be >= 0")
    if name == "delay" and (value < 0 or value != int(value)):
        raise ValueError(f"fault {spec!r}: value is a number of samples, an integer >= 0")
    if name == "force-delay" and not 0 <= value <= MAX_FORCE_DELAY:
        raise ValueError(f"fault {spec!r}: value is a number of samples in "
                         f"[0, {MAX_FORCE_DELAY}]")


def parse_fault(spec: str, dt: float) -> Fault:
    """The fault of ``spec`` (module docstring) for sample time ``dt`` (s).

    Raises ValueError naming the problem: an unknown name (listing the known
    ones), an unknown, repeated, missing or unused key, a bad value, a leg
    outside 1-6, an unknown channel."""
    spec = "".join(spec.split())       # no spaces: the specs go into the provenance line
    name, fields = _fields(spec)
    start = _number("t", fields["t"], spec) if "t" in fields else 0.0
    if start < 0:
        raise ValueError(f"fault {spec!r}: t must be >= 0")
    duration = None if KINDS[name].to_end else dt
    if "d" in fields:
        duration = _number("d", fields["d"], spec)
        if duration <= 0:
            raise ValueError(f"fault {spec!r}: d must be > 0")
    leg = None
    if "leg" in fields:
        if fields["leg"] not in [str(i) for i in range(1, 7)]:
            raise ValueError(f"fault {spec!r}: leg must be 1 to 6, not {fields['leg']}")
        leg = int(fields["leg"]) - 1
    value = _number("value", fields["value"], spec) if "value" in fields else None
    if value is not None:
        _check_value(name, value, spec)
    if "rate" in fields:                 # drift: its rate is the fault's value
        value = _number("rate", fields["rate"], spec)
    return Fault(name, spec, start, duration, leg, _channels(name, leg, fields, spec), value)


class FaultSchedule:
    """Faults over a run of ``n_samples`` samples of ``dt`` s, for ``simulate``.

    ``sensors`` must be called at every sample k = 0, 1, ... in order (the
    stuck and delayed readings remember the earlier ones)."""

    def __init__(self, faults, n_samples: int, dt: float):
        self.faults = list(faults)
        self.n, self.dt = n_samples, dt
        self.windows = []
        for f in self.faults:
            k0, k1 = f.window(n_samples, dt)
            if k0 >= n_samples:
                raise ValueError(f"fault {f.spec!r} starts at t = {f.start:g} s, after the run's "
                                 f"end (t = {(n_samples - 1) * dt:g} s)")
            self.windows.append((k0, k1))
        self._held = [np.zeros(len(f.channels)) for f in self.faults]
        self._history = np.zeros((n_samples, 12))     # y before the delay stage
        self._inputs = np.zeros((n_samples, 6))       # the plant's inputs before force-delay

    @property
    def specs(self) -> list[str]:
        return [f.spec for f in self.faults]

    def _active(self, stage: str, k: int):
        for f, (k0, k1), held in zip(self.faults, self.windows, self._held):
            if f.kind.stage == stage and k0 <= k < k1:
                yield f, k0, held

    def sensors(self, k: int, y: np.ndarray, y_true: np.ndarray) -> None:
        """Change the measurement y (12,) at sample k in place; ``y_true`` (12,)
        is the noise-free measurement (for ``noise-scale``)."""
        for f, _, _ in self._active("scale", k):
            y[:] = y_true + f.value * (y - y_true)
        for f, k0, held in self._active("sensor", k):
            _apply_sensor(f, k - k0, self.dt, y, held)
        self._history[k] = y
        for f, _, _ in self._active("delay", k):
            ch = list(f.channels)
            # the reading taken value samples ago; none yet before the first
            # arrives (NaN: dropped, not the first reading repeated, which
            # would look like a stuck channel)
            src = k - int(f.value)
            y[ch] = self._history[src, ch] if src >= 0 else np.nan

    def ages(self, k: int) -> tuple[int, int]:
        """The true age in samples of the legs' and the IMU's readings that
        ``sensors`` gives at sample k (the controller's
        ``set_measurement_ages``): the active ``delay``'s value (before the
        first late reading arrives its channels are NaN)."""
        ages = [0, 0]
        for f, _, _ in self._active("delay", k):
            age = int(f.value)
            for g, idx in enumerate(GROUPS.values()):
                if set(idx) <= set(f.channels):
                    ages[g] = age
        return ages[0], ages[1]

    def actuators(self, k: int, u: np.ndarray) -> None:
        """Change what the plant gets at sample k in place: the leg forces u (6,)
        N, or on P16 legs the duties u (6,) (module docstring)."""
        for f, _, _ in self._active("actuator", k):
            u[f.leg] *= f.value
        self._inputs[k] = u
        for f, _, _ in self._active("force-delay", k):
            whole = int(math.floor(f.value))
            frac = f.value - whole
            # before the run's first input, its first (the plant was at rest under it)
            u[:] = (1.0 - frac) * self._inputs[max(k - whole, 0)]
            if frac:
                u += frac * self._inputs[max(k - whole - 1, 0)]


def _apply_sensor(f: Fault, since: int, dt: float, y: np.ndarray, held: np.ndarray) -> None:
    """One sensor fault on y (12,) in place, ``since`` samples after its start
    (dt s each); ``held`` keeps a stuck reading."""
    ch = list(f.channels)
    if f.name.endswith("-dropout"):
        y[ch] = np.nan
    elif f.name == "drift":
        y[ch] += (f.value * dt) * since         # the C loop's order: per sample, times k - k0
    elif f.name.endswith("stuck"):
        if since == 0:
            held[:] = y[ch]
        y[ch] = held
    elif f.name == "set":
        y[ch] = f.value
    else:                       # encoder-spike, imu-bias: additive
        y[ch] += f.value


def schedule(specs, n_samples: int, dt: float) -> FaultSchedule | None:
    """The schedule of a list of spec strings (None for none); ValueError as
    :func:`parse_fault` and :class:`FaultSchedule`."""
    if not specs:
        return None
    return FaultSchedule([parse_fault(s, dt) for s in specs], n_samples, dt)


def help_text() -> str:
    """One line per fault name, for ``--help``."""
    return "; ".join(f"{n} ({', '.join(k.required) or 'no key'}): {k.help}"
                     for n, k in KINDS.items())
