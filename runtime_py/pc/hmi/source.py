"""Where the HMI's telemetry comes from and where its commands go.

:class:`TelemetrySource` is the adapter the web server talks to. One implements
it: :class:`LinkSource`, the board program over the UDP link
(``runtime_py.pc.link``, docs/link.md), for ``--board HOST:PORT`` and ``--sil``
(the default: it starts the host build of ``stewart_board --io sim``, so the
page runs on the board program's own supervisor and C controller).

Telemetry: one dict per sample, JSON-ready::

    {"type": "telemetry", "seq": int, "t": s (the source's clock; the board's
           stops in FAULT and restarts at 0 on RESET),
     "period": the source's period count (advances every sample, in every state:
           the page's staleness check),
     "ts": ms since the epoch when the sample was sent (time.time() * 1e3; over
           the link the board's send time, through the link's clock estimate),
     "state": "INIT|IDLE|HOMING|RUN|HOLD|FAULT", "fault": str|None,
     "status": controller status code, "q": (6,) true pose or null,
     "q_hat": (6,) estimate, "q_des": (6,) reference, "F": (6,) N,
     "duty": (6,)|null, "e_t": float|null, "e_l": float|null,
     "misses": deadline misses so far, "work_ms": the step's compute time,
     "link": {"kind": str, "quality": 0..1, "loss": 0..1, "rtt_ms": float|null}}

Commands (``send_command``; the reply is ``{"ok": bool, "reason": str}``)::

    {"type": "estop"} | {"type": "reset"} | {"type": "home"} | {"type": "stop"}
    {"type": "pose", "q": [x, y, z, phi, theta, psi]}
    {"type": "scenario", "name": "step"|"dancing"|"uploaded"}
    {"type": "upload", "name": str, "csv": text of a trajectory CSV}
"""
from __future__ import annotations

import asyncio
import collections
import ctypes
import signal
import socket
import subprocess
import tempfile
import time
from pathlib import Path
from typing import AsyncIterator, Protocol

import numpy as np

from modelgen import __version__
from modelgen.params import Params, leg_lengths_np

from runtime_py.contracts import LEG_LENGTH_MARGIN, SV_FAULT_SOURCES, SV_STATES
from runtime_py.native.c_build import BuildError, build
from runtime_py.pc.link import auth as link_auth
from runtime_py.pc.link.client import BoardLink
from runtime_py.pc.link.codec import LinkError, TRAJ_MAX_ROWS, SCENARIOS, F_OK
from runtime_py.report.timeseries import COLUMNS, format_provenance
from runtime_py.sim import scenarios

LOG_ROWS = 60_000            # the last 10 minutes at 100 Hz


class TelemetrySource(Protocol):
    """What the HMI server needs of a platform (the SIL board or a board)."""

    #: geometry and limits for the page (see :func:`platform_info`)
    info: dict

    async def start(self) -> None: ...

    async def close(self) -> None: ...

    def telemetry(self) -> AsyncIterator[dict]:
        """Every telemetry dict from now on (one iterator per subscriber; a slow
        subscriber loses the oldest samples, never delays the source)."""
        ...

    async def send_command(self, command: dict) -> dict:
        """Apply or refuse a command: ``{"ok": bool, "reason": str}``."""
        ...

    def log_csv(self) -> str:
        """The recorded samples as a ``timeseries.csv`` (runtime_py.report.timeseries format);
        a source may return an awaitable of it (the board's log comes over the link)."""
        ...


def workspace_limits(params: Params, margin: float = LEG_LENGTH_MARGIN) -> list[list[float]]:
    """Per axis (6) the [lo, hi] the axis reaches from the home pose, the others
    at home, with every leg ``margin`` inside its limits (bisection; at most
    0.5 m or 1.2 rad from home)."""
    home = np.asarray(params.home_pose, dtype=float)

    def ok(q):
        s = leg_lengths_np(params.base_joints, params.platform_joints, q)
        return bool(np.all(s >= params.min_length + margin) and np.all(s <= params.max_length - margin))

    out = []
    for axis in range(6):
        span = 0.5 if axis < 3 else 1.2
        pair = []
        for sign in (-1.0, 1.0):
            good, bad = 0.0, span
            q = home.copy()
            q[axis] = home[axis] + sign * bad
            if ok(q):
                pair.append(float(home[axis] + sign * bad))
                continue
            for _ in range(40):
                mid = 0.5 * (good + bad)
                q[axis] = home[axis] + sign * mid
                good, bad = (mid, bad) if ok(q) else (good, mid)
            pair.append(float(home[axis] + sign * good))
        out.append(pair)
    return out


def pose_problem(params: Params, q, margin: float = LEG_LENGTH_MARGIN) -> str | None:
    """None if pose q is a valid setpoint, else why not."""
    q = np.asarray(q, dtype=float)
    if q.shape != (6,) or not np.all(np.isfinite(q)):
        return "a pose is six finite numbers (x, y, z m; phi, theta, psi rad)"
    s = leg_lengths_np(params.base_joints, params.platform_joints, q)
    for i, si in enumerate(s):
        if not params.min_length + margin <= si <= params.max_length - margin:
            return (f"leg {i + 1} would be {si * 1e3:.1f} mm long, outside "
                    f"[{(params.min_length + margin) * 1e3:.0f}, "
                    f"{(params.max_length - margin) * 1e3:.0f}] mm")
    return None


def pose_target(params: Params, home: np.ndarray, command: dict):
    """The target (6,) of a ``pose`` or ``home`` command and None, or None and
    the refusal's reply."""
    target = home if command.get("type") == "home" else command.get("q")
    try:
        target = np.asarray(target, dtype=float)
    except (TypeError, ValueError):
        return None, {"ok": False, "reason": "pose: q must be six numbers"}
    bad = pose_problem(params, target)
    if bad:
        return None, {"ok": False, "reason": f"pose outside the workspace: {bad}"}
    return target, None


#: an uploaded trajectory CSV's limits, checked before its spline and resampling:
#: its text (bytes), its data rows (the board's trajectory buffer, docs/link.md)
#: and its time span (s; resampled at the sample time: 12,000 samples)
UPLOAD_MAX_BYTES = 2 << 20
UPLOAD_MAX_ROWS = 4096
UPLOAD_MAX_SPAN_S = 120.0


def upload_problem(text: str, rows: np.ndarray | None = None) -> str | None:
    """None if an upload's text (and, once parsed, its rows) is inside the
    UPLOAD_MAX_* limits, else why not. Without ``rows`` only what is cheap to
    see: the size and the count of non-empty lines (one may be the header)."""
    if rows is None:
        size = len(text.encode("utf-8", "replace"))
        if size > UPLOAD_MAX_BYTES:
            return f"{size} bytes; an upload has at most {UPLOAD_MAX_BYTES}"
        lines = sum(1 for line in text.splitlines() if line.strip())
        if lines > UPLOAD_MAX_ROWS + 1:
            return f"{lines} lines; an upload has at most {UPLOAD_MAX_ROWS} data rows"
        return None
    if len(rows) > UPLOAD_MAX_ROWS:
        return f"{len(rows)} rows; an upload has at most {UPLOAD_MAX_ROWS}"
    span = float(rows[-1, 0] - rows[0, 0])
    if span > UPLOAD_MAX_SPAN_S:
        return f"its times span {span:g} s; an upload spans at most {UPLOAD_MAX_SPAN_S:g} s"
    return None


def load_upload(params: Params, dt: float, name: str, text: str):
    """An uploaded trajectory CSV checked as ``sim`` checks one: its data rows
    (runtime_py.sim.scenarios), the UPLOAD_MAX_* limits (before the spline, whose cost
    grows with the span), then its Reference; TrajectoryError or ValueError.
    Seconds of work on a long CSV: the server runs it in a thread
    (:func:`load_upload_async`)."""
    text = str(text)
    too_big = upload_problem(text)
    if too_big:
        raise ValueError(too_big)
    with tempfile.TemporaryDirectory() as tmp:
        path = Path(tmp) / (Path(str(name)).name or "upload.csv")
        path.write_text(text)
        rows = scenarios.read_rows(path, params)
        too_big = upload_problem(text, rows)
        if too_big:
            raise ValueError(too_big)
        return scenarios.load(str(path), dt, params=params), rows


async def load_upload_async(params: Params, dt: float, name: str, text: str):
    """:func:`load_upload` in a worker thread: the event loop (telemetry, the
    link's heartbeats, other requests) goes on while a CSV is checked."""
    return await asyncio.to_thread(load_upload, params, dt, name, text)


def platform_info(params: Params, source: str) -> dict:
    """What the page draws and limits with (JSON-ready)."""
    return {"type": "info", "source": source,
            "base_joints": params.base_joints.tolist(),
            "platform_joints": params.platform_joints.tolist(),
            "home": np.asarray(params.home_pose, dtype=float).tolist(),
            "workspace": workspace_limits(params),
            "min_length": params.min_length, "max_length": params.max_length,
            "min_force": params.min_force, "max_force": params.max_force,
            "sample_time": params.sample_time, "states": list(SV_STATES),
            "scenarios": ["step", "dancing"],
            "upload_limits": {"bytes": UPLOAD_MAX_BYTES, "rows": UPLOAD_MAX_ROWS,
                              "span_s": UPLOAD_MAX_SPAN_S}}


class _Broadcast:
    """Telemetry to every subscriber: each gets a bounded queue, and a slow one
    loses its oldest samples rather than holding the others up."""

    _subscribers: set

    async def telemetry(self) -> AsyncIterator[dict]:
        q: asyncio.Queue = asyncio.Queue(maxsize=256)
        self._subscribers.add(q)
        try:
            while True:
                yield await q.get()
        finally:
            self._subscribers.discard(q)

    def _publish(self, msg: dict) -> None:
        for q in list(self._subscribers):
            if q.full():
                try:
                    q.get_nowait()
                except asyncio.QueueEmpty:
                    pass
            q.put_nowait(msg)


#: the window (s) over which the link field's loss and quality are measured
LINK_WINDOW = 1.0


def parse_address(address: str, default_host: str = "127.0.0.1") -> tuple[str, int]:
    """``HOST:PORT`` or ``PORT`` into (host, port); ValueError if not one."""
    host, _, port = str(address).rpartition(":")
    try:
        n = int(port)
    except ValueError:
        raise ValueError(f"--board {address}: not HOST:PORT") from None
    if not 0 < n < 65536:
        raise ValueError(f"--board {address}: port {n} outside 1..65535")
    return host or default_host, n


def _die_with_parent() -> None:
    """In the SIL board's child process (Linux): SIGTERM when the HMI process
    ends, however it ends (with the link, FAULT does not end the board program)."""
    try:
        ctypes.CDLL(None, use_errno=True).prctl(1, signal.SIGTERM)     # PR_SET_PDEATHSIG
    except (OSError, AttributeError):
        pass


def _free_udp_port() -> int:
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


class LinkSource(_Broadcast):
    """The board program over the UDP link (``runtime_py.pc.link.client.BoardLink``,
    docs/link.md): HELLO on :meth:`start`, each TELEMETRY as the module's
    telemetry dict (no true pose: ``q`` and ``e_l`` are null, ``e_t`` is the
    estimate's distance to the reference), the page's commands as COMMANDs (the
    reply from the ACK/NACK; ``upload`` as TRAJ_CHUNKs, checked here first as
    ``sim`` checks a CSV). The log download is the board's own log, fetched over
    the link (LOG_REQUEST), or the telemetry received if the board keeps none.
    ``board_cmd``: a board program to start first (the SIL board, :meth:`sil`)
    and to terminate on :meth:`close`; ``workdir``: a folder removed then."""

    def __init__(self, params: Params, host: str, port: int, board_cmd: list[str] | None = None,
                 connect_timeout: float = 10.0, label: str | None = None,
                 key: bytes | None = None):
        self.params = params
        self.key = key                     # the link key (None: the user's key file's)
        self.host, self.port = host, port
        self.board_cmd = board_cmd
        self.connect_timeout = connect_timeout
        self.dt = float(params.sample_time)
        self.home = np.asarray(params.home_pose, float)
        self.info = platform_info(params, label or f"board over the link at {host}:{port}")
        self.proc = None
        self.link = None
        self.hello = None
        self.start_error = None
        self.workdir: tempfile.TemporaryDirectory | None = None
        self.uploaded = None               # the uploaded trajectory's Reference
        self.seq = 0
        self._subscribers: set[asyncio.Queue] = set()
        self._task: asyncio.Task | None = None
        self._scenario_task: asyncio.Task | None = None
        self._log = collections.deque(maxlen=LOG_ROWS)
        self._window = collections.deque()     # (monotonic s, received, lost)

    @classmethod
    def sil(cls, params: Params, exe: Path | str, timeout_periods: int = 20) -> "LinkSource":
        """The SIL board: ``exe --io sim --link 127.0.0.1:PORT --link-timeout N`` on a
        free port, logging to a temporary folder. Without real-time priority on a
        desktop (``--no-rt``) and with the deadline-miss fault off (``--miss-budget
        -1``): a busy PC delays periods, which the status shows as misses."""
        port = _free_udp_port()
        workdir = tempfile.TemporaryDirectory(prefix="stewart-sil-")
        # an ephemeral key, this launch's only: another process on this machine is a
        # stranger to the SIL board too (the folder and the file are the user's, 0700/0600)
        key = link_auth.new_key()
        key_file = link_auth.write_key(Path(workdir.name) / "link.key", key)
        cmd = [str(exe), "--io", "sim", "--scenario", "step", "--no-rt", "--quiet", "--miss-budget", "-1",
               "--link", f"127.0.0.1:{port}", "--link-timeout", str(timeout_periods),
               "--key", str(key_file), "--log", str(Path(workdir.name) / "timeseries.csv")]
        src = cls(params, "127.0.0.1", port, board_cmd=cmd,
                  label=f"SIL board (stewart_board --io sim) over the link at 127.0.0.1:{port}",
                  key=key)
        src.workdir = workdir
        return src

    # ---- the adapter's interface ---------------------------------------------

    async def start(self) -> None:
        if self.board_cmd is not None:
            self.proc = subprocess.Popen(self.board_cmd, stdout=subprocess.DEVNULL,
                                         stderr=subprocess.PIPE, text=True,
                                         preexec_fn=_die_with_parent)
        self.link = BoardLink(params_sha256=self.params.sha256, key=self.key)
        try:
            self.hello = await self.link.connect(self.host, self.port, timeout=self.connect_timeout)
        except BaseException as exc:
            self.start_error = str(exc)
            await self.close()
            raise
        self._task = asyncio.get_running_loop().create_task(self._run())

    async def close(self) -> None:
        for task in (self._scenario_task, self._task):
            if task is not None:
                task.cancel()
                try:
                    await task
                except (asyncio.CancelledError, Exception):
                    pass
        self._task = self._scenario_task = None
        if self.link is not None:
            await self.link.close()
            self.link = None
        if self.proc is not None:
            if self.proc.poll() is None:
                self.proc.terminate()
            try:
                self.proc.communicate(timeout=10)
            except subprocess.TimeoutExpired:
                self.proc.kill()
                self.proc.communicate()
            self.proc = None
        if self.workdir is not None:
            self.workdir.cleanup()
            self.workdir = None



    async def send_command(self, command: dict) -> dict:
        kind = command.get("type")
        link = self.link
        if link is None:
            return {"ok": False, "reason": "not connected to the board"}
        try:
            if kind == "estop":
                await link.estop()
            elif kind == "reset":
                await link.reset()
            elif kind == "stop":
                self._cancel_scenario()
                await link.stop()
            elif kind in ("pose", "home"):
                target, refused = pose_target(self.params, self.home, command)
                if refused:
                    return refused
                self._cancel_scenario()
                await link.pose(target.tolist())
            elif kind == "scenario":
                return await self._scenario(command.get("name"))
            elif kind == "upload":
                return await self._upload(command.get("name", "upload.csv"), command.get("csv", ""))
            else:
                return {"ok": False, "reason": f"unknown command {kind!r}"}
        except LinkError as exc:
            return {"ok": False, "reason": self._why(exc)}
        return {"ok": True, "reason": ""}

    def _why(self, exc) -> str:
        last = self.link.last if self.link is not None else None
        if last is not None and "state" in str(exc):
            fault = (SV_FAULT_SOURCES[last.fault] if last.fault < len(SV_FAULT_SOURCES)
                     else str(last.fault))
            extra = f"; in FAULT ({fault}): reset first" if last.state_name == "FAULT" else ""
            return f"{exc} (the board is in {last.state_name}{extra})"
        return str(exc)

    async def _upload(self, name: str, text: str) -> dict:
        """A trajectory CSV checked as ``sim`` checks it, then its rows (t, q) over
        the link; the board differentiates q as for a 7-column CSV."""
        try:
            ref, rows = await load_upload_async(self.params, self.dt, name, text)
        except (scenarios.TrajectoryError, ValueError) as exc:
            return {"ok": False, "reason": f"upload: {exc}"}
        if len(rows) > TRAJ_MAX_ROWS:
            return {"ok": False, "reason": f"upload: {len(rows)} rows; the link carries at most "
                                           f"{TRAJ_MAX_ROWS} (resample the trajectory coarser)"}
        self._cancel_scenario()
        try:
            chunks = await self.link.upload_trajectory(rows[:, :7])
        except LinkError as exc:
            return {"ok": False, "reason": f"upload: {self._why(exc)}"}
        self.uploaded = ref
        note = ("; its qd/qdd columns stay here: the board differentiates q"
                if rows.shape[1] > 7 else "")
        return {"ok": True, "reason": f"{ref.name}: {ref.t[-1]:.2f} s, {len(rows)} rows in "
                                      f"{chunks} chunks{note}"}

    def _cancel_scenario(self):
        if self._scenario_task is not None:
            self._scenario_task.cancel()
            self._scenario_task = None

    async def _scenario(self, name) -> dict:
        """SCENARIO; if the reference is not at the scenario's start, a POSE
        there first and the SCENARIO once the reference rests there."""
        if name == "uploaded" and self.uploaded is None:
            return {"ok": False, "reason": "no trajectory uploaded"}
        if name not in SCENARIOS or name == "program":
            return {"ok": False, "reason": f"unknown scenario {name!r}"}
        self._cancel_scenario()
        try:
            await self.link.scenario(name)
            return {"ok": True, "reason": ""}
        except LinkError as exc:
            if "not-at-start" not in str(exc):
                return {"ok": False, "reason": self._why(exc)}
        # where the board's check looks: the start state (at rest at home for the
        # paper's scenarios, which begin with a jump; a CSV's first pose)
        start = (self.uploaded if name == "uploaded"
                 else scenarios.load(name, self.dt, params=self.params)).xi0[:6]
        try:
            await self.link.pose(np.asarray(start, float).tolist())
        except LinkError as exc:
            return {"ok": False, "reason": self._why(exc)}

        async def later():
            loop = asyncio.get_running_loop()
            deadline = loop.time() + 20.0
            while loop.time() < deadline:
                await asyncio.sleep(0.2)
                try:
                    await self.link.scenario(name)
                    return
                except LinkError as exc:
                    if "not-at-start" not in str(exc):
                        return
        self._scenario_task = asyncio.get_running_loop().create_task(later())
        return {"ok": True, "reason": f"moving to the start of {name!r} first"}

    # ---- telemetry -----------------------------------------------------------

    def link_quality(self) -> dict:
        """The ``link`` field: loss over the last LINK_WINDOW s (gaps in the board's
        seq), quality 1 - loss (0 while the board reports the link not ok)."""
        s = self.link.stats
        now = time.monotonic()
        self._window.append((now, s.received, s.lost))
        while len(self._window) > 2 and now - self._window[0][0] > LINK_WINDOW:
            self._window.popleft()
        _, r0, l0 = self._window[0]
        dr, dl = s.received - r0, s.lost - l0
        loss = float(dl / (dr + dl)) if dr + dl > 0 else 0.0
        loss = min(max(loss, 0.0), 1.0)
        ok = self.link.last is not None and bool(self.link.last.flags & F_OK)
        rtt = s.rtt_ms
        return {"kind": f"udp {self.host}:{self.port}", "quality": (1.0 - loss) if ok else 0.0,
                "loss": loss, "rtt_ms": None if rtt != rtt else float(rtt)}

    def to_dict(self, tm) -> dict:
        """One TELEMETRY record as the module's telemetry dict."""
        est = np.asarray(tm.estimate, float)
        ref = np.asarray(tm.ref, float)
        duty = [float(v) for v in tm.duty]
        fault = None
        if tm.fault:
            fault = (SV_FAULT_SOURCES[tm.fault] if tm.fault < len(SV_FAULT_SOURCES)
                     else f"fault {tm.fault}")
        return {"type": "telemetry", "seq": self.seq, "t": float(tm.t), "period": int(tm.period),
                "state": tm.state_name,
                "fault": fault, "status": int(tm.status), "q": None,
                "q_hat": est[:6].tolist(), "q_des": ref[:6].tolist(),
                "F": [float(v) for v in tm.force],
                "duty": duty if any(duty) else None,
                "e_t": float(np.linalg.norm(est - ref[:12])), "e_l": None,
                "misses": int(tm.misses), "work_ms": tm.latency_us / 1e3,
                "link": self.link_quality(), "ts": self.sent_ms(tm)}

    def sent_ms(self, tm) -> float:
        """When the board sent ``tm``, in ms since the epoch on this machine's clock
        (the link's clock estimate; the arrival time until it has one)."""
        local_us = self.link.to_local_us(getattr(tm, "board_t_us", 0))
        if local_us != local_us:
            return time.time() * 1e3
        return (local_us / 1e6 - time.monotonic() + time.time()) * 1e3

    async def _run(self) -> None:
        nan12 = np.full(12, np.nan)
        async for tm in self.link.telemetry():
            msg = self.to_dict(tm)
            self.seq += 1
            self._log.append(np.r_[tm.t, nan12, tm.estimate, tm.y, tm.ref, tm.force])
            self._publish(msg)

    async def log_csv(self) -> str:
        """The board's log (``stewart_board --log``) over the link; without one,
        the telemetry received (:meth:`telemetry_csv`)."""
        if self.link is not None:
            try:
                return (await self.link.fetch_log()).decode("utf-8", "replace")
            except LinkError as exc:
                if "no-log" not in str(exc):
                    raise
        return self.telemetry_csv()

    def telemetry_csv(self) -> str:
        """The telemetry received so far as a ``timeseries.csv`` (``xi_*`` nan:
        the link carries no true state)."""

        prov = {"version": __version__, "params_sha256": self.params.sha256, "mode": "default",
                "source": "hmi-link", "controller": "board"}
        lines = [format_provenance(prov), ",".join(COLUMNS)]
        lines += [",".join(f"{v:.17g}" for v in row) for row in self._log]
        return "\n".join(lines) + "\n"


def link_source(params: Params, address: str, key_file: Path | None = None) -> LinkSource:
    """The source for ``--board HOST:PORT [--key FILE]`` (default: the user's key
    file, runtime_py.pc.link.auth.default_key_path); RuntimeError for a bad address
    or a key file that cannot be used."""
    try:
        host, port = parse_address(address)
    except ValueError as exc:
        raise RuntimeError(str(exc)) from None
    try:
        key = link_auth.read_key(key_file or link_auth.default_key_path())
    except link_auth.KeyError_ as exc:
        raise RuntimeError(f"--board needs the board's link key: {exc}") from None
    return LinkSource(params, host, port, key=key)


def sil_board_source(params: Params, generated: Path | None = None,
                     timeout_periods: int = 20) -> LinkSource:
    """The source for ``--sil``: the host build of stewart_board (built if
    needed) started with the sim backend, over the link; ``timeout_periods``
    the board's link timeout (``--link-timeout``, samples: 20 is the board's
    0.2 s)."""
    try:
        folder = build("host", generated, targets=["stewart_board"])
    except BuildError as exc:
        raise RuntimeError(f"--sil: cannot build stewart_board: {exc}") from None
    return LinkSource.sil(params, folder / "board" / "stewart_board", timeout_periods)
