"""An asyncio client of one board over the link (docs/link.md; the datagrams:
:mod:`runtime_py.pc.link.codec`)::

    link = BoardLink(params_sha256=sha)          # None: the shipped parameters'
    hello = await link.connect("127.0.0.1", 5600)  # the board's HELLO; LinkError if refused
    await link.pose([0, 0, 0.34, 0, 0, 0])        # ACK, or LinkError(NACK reason)
    async for tm in link.telemetry():            # Telemetry records, newest first-come
        ...
    await link.upload_trajectory(rows)           # (n, 7): t, q[6]; then scenario("uploaded")
    csv_bytes = await link.fetch_log()           # the board's own log (stewart_board --log)
    await link.estop(); link.stats; await link.close()

The client estimates the board's clock against its own from the heartbeats'
round trips (the sample of least round trip of the last 64): ``to_local_us``
turns a board timestamp (a datagram's t_us, e.g. ``Telemetry.board_t_us``)
into the client's ``time.monotonic`` microseconds.

``send_command`` retries a COMMAND with the same seq until its ACK/NACK (the
board answers a duplicate with the same answer without executing it twice).
``loss`` (probability, both directions) and ``cut`` drop datagrams in the
client's own send/receive path, for tests.
"""
from __future__ import annotations

import asyncio
import collections
import random
import secrets
from dataclasses import dataclass, field, fields

from runtime_py.pc.link import auth as link_auth
from runtime_py.pc.link.codec import (
    ACK, CMD_ESTOP, CMD_HOLD, CMD_POSE, CMD_RESET, CMD_RESUME, CMD_SCENARIO, CMD_SHUTDOWN,
    CMD_STOP, COMMAND, Command, HEARTBEAT, HELLO, Heartbeat, Hello, IMU, Imu, LOG_CHUNK,
    LOG_CHUNK_BYTES, LOG_MAX_CHUNKS, LOG_REQUEST, LinkError, LogChunk, LogRequest, MacError,
    Message, NACK, NONCE_BYTES, REASONS, SCENARIOS, TELEMETRY, TRAJ_CHUNK, TRAJ_CHUNK_ROWS,
    TRAJ_MAX_ROWS, Telemetry, TrajChunk, VERSION, decode, default_params_sha256, encode, now_us,
    params_sha_prefix, session_id,
)


@dataclass
class LinkStats:
    """Datagram counts of the client. lost: gaps in the board's seq not filled
    later; reordered: a seq older than the newest seen arriving late;
    duplicates: a seq seen before. rtt_ms: the last heartbeat round trip (it
    includes up to a period of the board's polling)."""
    sent: int = 0
    received: int = 0
    bad: int = 0
    bad_mac: int = 0                   # a wrong tag: forged, or another key
    unknown: int = 0                   # authentic but of another session
    stale_hellos: int = 0              # HELLO answers not of this connect's session
    lost: int = 0
    duplicates: int = 0
    reordered: int = 0
    dropped_tx: int = 0               # by the client's loss injection
    dropped_rx: int = 0
    rtt_ms: float = float("nan")
    rtt_ms_max: float = 0.0
    clock_offset_us: float = float("nan")   # board clock - client clock (least-rtt estimate)

    def as_dict(self):
        return {f.name: getattr(self, f.name) for f in fields(self)}


class _Protocol(asyncio.DatagramProtocol):
    def __init__(self, owner):
        self.owner = owner

    def datagram_received(self, data, addr):
        self.owner._on_datagram(data)

    def error_received(self, exc):       # ICMP port unreachable: the board is not there (yet)
        pass


@dataclass
class BoardLink:
    """An asyncio client of one board. See the module's docstring."""
    params_sha256: str | None = None
    heartbeat_s: float | None = None    # None: the board's timeout / 10 (5 ms to 100 ms)
    retry_s: float = 0.05               # COMMAND retransmission interval
    retries: int = 10
    loss: float = 0.0                   # drop probability, each direction (tests)
    seed: int = 0
    queue_size: int = 1000
    stats: LinkStats = field(default_factory=LinkStats)
    cut: bool = False                   # drop everything, both directions (tests)
    clock_shift_us: int = 0             # added to every timestamp the client sends (tests:
                                        # a PC clock far from the board's)
    answer_probes: bool = True          # answer the board's clock probes (tests: False)
    key: bytes | None = None            # the link key (None: link_auth.default_key_path()'s)

    def __post_init__(self):
        self._seq = 0
        self._transport = None
        self._rng = random.Random(self.seed)
        self._queue: asyncio.Queue | None = None
        self._waiters: dict[int, asyncio.Future] = {}
        self._hello_fut = None
        self._hb_task = None
        self._highest = None
        self._seen = collections.deque(maxlen=4096)
        self._seen_set: set[int] = set()
        self._missing: set[int] = set()
        self._echo = (0, 0)
        self._clock = collections.deque(maxlen=64)     # (rtt us, offset us)
        self._log_sink: asyncio.Queue | None = None
        self._upload_id = random.SystemRandom().randrange(1, 65536)
        self.hello: Hello | None = None
        self.last: Telemetry | None = None
        self._session = 0                  # none until the board's HELLO (connect)
        self._nonce = bytes(NONCE_BYTES)
        if self.key is not None and len(self.key) != link_auth.KEY_BYTES:
            raise LinkError(f"a link key is {link_auth.KEY_BYTES} bytes, not {len(self.key)}")

    # ---- sending and receiving -------------------------------------------------
    def _send(self, mtype, payload, seq=None):
        if seq is None:
            self._seq = (self._seq + 1) & 0xFFFFFFFF
            seq = self._seq
        data = encode(Message(mtype, seq, now_us() + self.clock_shift_us, payload,
                              session=self._session), self.key)
        if self.cut or (self.loss and self._rng.random() < self.loss):
            self.stats.dropped_tx += 1
        else:
            self._transport.sendto(data)
            self.stats.sent += 1
        return seq

    def _track(self, seq):
        s = self.stats
        if seq in self._seen_set:
            s.duplicates += 1
            return False
        if len(self._seen) == self._seen.maxlen:
            self._seen_set.discard(self._seen[0])
        self._seen.append(seq)
        self._seen_set.add(seq)
        if self._highest is None or seq > self._highest:
            if self._highest is not None and seq > self._highest + 1:
                gap = seq - self._highest - 1
                s.lost += gap
                if gap < 4096:
                    self._missing.update(range(self._highest + 1, seq))
            self._highest = seq
        else:
            s.reordered += 1
            if seq in self._missing:
                self._missing.discard(seq)
                s.lost -= 1
        return True

    def _on_datagram(self, data):
        if self.cut or (self.loss and self._rng.random() < self.loss):
            self.stats.dropped_rx += 1
            return
        try:
            msg = decode(data, self.key)
        except MacError:
            self.stats.bad_mac += 1               # forged, or another key: never acted on
            return
        except LinkError:
            self.stats.bad += 1
            return
        if msg.type == HELLO or (msg.type == NACK and msg.payload.type == HELLO):
            # the board's answer to our HELLO: its session is checked by connect()
            if self._hello_fut and not self._hello_fut.done():
                self._hello_fut.set_result(msg)
            return
        if not self._session or msg.session != self._session:
            self.stats.unknown += 1               # authentic, but of another session (a replay)
            return
        self.stats.received += 1
        if msg.type in (ACK, NACK):
            fut = self._waiters.get(msg.payload.seq)
            if fut and not fut.done():
                fut.set_result(msg)
        if not self._track(msg.seq):
            return
        if msg.type == HEARTBEAT:
            hb = msg.payload
            if not hb.echo_t_us:            # the board's probe of the clocks: answered at once
                if self.answer_probes:
                        self._send(HEARTBEAT, Heartbeat(msg.t_us, msg.seq, self.stats.received,
                                                    self.stats.bad))
            else:
                now = now_us() + self.clock_shift_us
                rtt = (now - hb.echo_t_us) / 1000.0
                self.stats.rtt_ms = rtt
                self.stats.rtt_ms_max = max(self.stats.rtt_ms_max, rtt)
                self._clock.append((now - hb.echo_t_us, msg.t_us - 0.5 * (hb.echo_t_us + now)))
                self.stats.clock_offset_us = min(self._clock)[1] + self.clock_shift_us
        elif msg.type == LOG_CHUNK:
            if self._log_sink is not None and not self._log_sink.full():
                self._log_sink.put_nowait(msg.payload)
        elif msg.type == TELEMETRY:
            msg.payload.board_t_us = msg.t_us           # when the board sent it (its clock)
            self.last = msg.payload
            if self._queue.full():
                self._queue.get_nowait()
            self._queue.put_nowait(msg.payload)

    # ---- the session -----------------------------------------------------------
    async def connect(self, host: str = "127.0.0.1", port: int = 5600, timeout: float = 5.0) -> Hello:
        """HELLO until the board answers (its HELLO), then heartbeats in the background.

        An answer that is not of this HELLO's session (a replay, an answer to an
        earlier connect's HELLO arriving late, our own HELLO) is ignored and
        counted in ``stats.stale_hellos``; the wait goes on to ``timeout`` s."""
        loop = asyncio.get_running_loop()
        self._queue = asyncio.Queue(self.queue_size)
        await self._open(loop, host, port)
        if self.key is None:
            try:
                self.key = link_auth.read_key(link_auth.default_key_path())
            except link_auth.KeyError_ as exc:
                raise LinkError(f"no link key: {exc}") from None
        sha = self.params_sha256 or default_params_sha256()
        self._session = 0
        self._nonce = secrets.token_bytes(NONCE_BYTES)   # fresh per connect: a new session
        msg = await self._hello_answer(loop, host, port, timeout, sha)
        if msg.type == NACK:
            raise LinkError(f"the board refused the HELLO: {REASONS.get(msg.payload.reason, '?')}")
        if msg.payload.params_sha != params_sha_prefix(sha):
            raise LinkError(f"the board runs parameters {msg.payload.params_sha.hex()}..., "
                            f"not {sha[:16]}...")
        self._start_session(msg)
        return msg.payload

    async def _open(self, loop, host: str, port: int, tries: int = 8) -> None:
        """The UDP endpoint to the board. A socket the kernel gave the board's own
        address (a free port chosen for a board not yet started: 1 in ~20,000 on
        Linux) would talk to itself and keep the board from binding: another one."""
        for _ in range(tries):
            self._transport, _ = await loop.create_datagram_endpoint(
                lambda: _Protocol(self), remote_addr=(host, port))
            if self._transport.get_extra_info("sockname")[:2] != (host, port):
                return
            self._transport.close()
        raise LinkError(f"no local UDP port other than {host}:{port} in {tries} tries")

    def _is_this_hellos_answer(self, msg: Message) -> bool:
        if msg.type == NACK:
            return True                   # a NACK carries no session (UINT64_MAX)
        return (msg.payload.role == 1
                and msg.session == session_id(self.key, self._nonce, msg.payload.nonce))

    async def _hello_answer(self, loop, host: str, port: int, timeout: float, sha: str) -> Message:
        """Our HELLO, every 0.2 s, until the board's answer of this session."""
        deadline = loop.time() + timeout
        hello = Hello(0, VERSION, 0, params_sha_prefix(sha), nonce=self._nonce)
        next_send = loop.time()
        while True:
            if loop.time() >= next_send:
                self._send(HELLO, hello)
                next_send = loop.time() + 0.2
            self._hello_fut = loop.create_future()
            wait = max(0.0, min(next_send, deadline) - loop.time())
            try:
                msg = await asyncio.wait_for(asyncio.shield(self._hello_fut), wait)
            except asyncio.TimeoutError:
                msg = None
            if msg is not None:
                if self._is_this_hellos_answer(msg):
                    return msg
                self.stats.stale_hellos += 1
            if loop.time() >= deadline:
                stale = (f"; {self.stats.stale_hellos} answer(s) not of this HELLO's session "
                         "ignored (a replay?)" if self.stats.stale_hellos else "")
                raise LinkError(f"no HELLO from {host}:{port} within {timeout} s (a board "
                                f"with another key, or none, answers nothing){stale}")

    def _start_session(self, msg: Message) -> None:
        self.hello = msg.payload
        self._session = msg.session
        self._highest = None                        # the board's seq, tracked per session
        self._seen.clear()
        self._seen_set.clear()
        self._missing.clear()
        self._send(HEARTBEAT, Heartbeat(0, 0, self.stats.received, self.stats.bad))  # starts it
        if self.heartbeat_s is None:
            timeout_s = msg.payload.timeout_periods / max(msg.payload.rate_hz, 1e-9)
            self.heartbeat_s = min(0.1, max(0.005, timeout_s / 10))
        self._hb_task = asyncio.ensure_future(self._heartbeats())

    async def _heartbeats(self):
        while True:
            self._send(HEARTBEAT, Heartbeat(0, 0, self.stats.received, self.stats.bad))
            await asyncio.sleep(self.heartbeat_s)

    def to_local_us(self, board_t_us: int) -> float:
        """A board timestamp as the client's monotonic us (nan before the first echo)."""
        return board_t_us - self.stats.clock_offset_us

    async def _request(self, mtype: int, payload, what: str) -> Message:
        """A datagram retransmitted (same seq) until its ACK; LinkError on a NACK or no answer."""
        loop = asyncio.get_running_loop()
        seq = None
        fut = loop.create_future()
        try:
            for _ in range(self.retries + 1):
                seq = self._send(mtype, payload, seq)
                self._waiters[seq] = fut
                try:
                    msg = await asyncio.wait_for(asyncio.shield(fut), self.retry_s)
                    break
                except asyncio.TimeoutError:
                    continue
            else:
                raise LinkError(f"no answer to {what} after {self.retries + 1} tries")
        finally:
            self._waiters.pop(seq, None)
        if msg.type == NACK:
            raise LinkError(f"{what} refused: {REASONS.get(msg.payload.reason, '?')}")
        return msg

    async def send_command(self, cmd: int, arg: int = 0, pose=(0.0,) * 6) -> Message:
        """A COMMAND, retransmitted (same seq) until its ACK; LinkError on a NACK or no answer."""
        payload = Command(cmd, arg, 0, tuple(float(v) for v in pose))
        return await self._request(COMMAND, payload, f"COMMAND {cmd}")

    async def upload_trajectory(self, rows, window: int = 16) -> int:
        """Upload a trajectory, rows (n, 7) of t (s), x y z (m), phi theta psi (rad),
        2 <= n <= TRAJ_MAX_ROWS, as TRAJ_CHUNKs (chunk 0 first: it starts the
        upload; the rest ``window`` at a time), each until its ACK. The board
        checks each row (finite, inside the legs' limits) and, once all are
        in, the times; ``scenario("uploaded")`` plays it. Returns the chunks
        sent; LinkError on a NACK (argument: a row outside the limits or bad
        times; state: the uploaded trajectory is playing)."""
        data = [tuple(float(v) for v in r) for r in rows]
        n = len(data)
        if not 2 <= n <= TRAJ_MAX_ROWS or any(len(r) != 7 for r in data):
            raise LinkError(f"a trajectory upload is 2..{TRAJ_MAX_ROWS} rows of t and six pose "
                            f"values, not {n} rows")
        self._upload_id = self._upload_id % 65535 + 1
        count = -(-n // TRAJ_CHUNK_ROWS)

        def chunk(i):
            part = data[i * TRAJ_CHUNK_ROWS:(i + 1) * TRAJ_CHUNK_ROWS]
            pad = ((0.0,) * 7,) * (TRAJ_CHUNK_ROWS - len(part))
            return TrajChunk(self._upload_id, i, count, len(part), n, tuple(part) + pad)

        async def send(i):
            try:
                await self._request(TRAJ_CHUNK, chunk(i), f"TRAJ_CHUNK {i}")
            except LinkError as exc:
                first = i * TRAJ_CHUNK_ROWS
                raise LinkError(f"{exc} (rows {first + 1}..{min(first + TRAJ_CHUNK_ROWS, n)}, or "
                                f"the times of the whole trajectory if it was the last chunk)") from None

        await send(0)
        for start in range(1, count, window):
            await asyncio.gather(*(send(i) for i in range(start, min(start + window, count))))
        return count

    async def fetch_log(self, timeout: float = 0.5, progress=None) -> bytes:
        """The board's log CSV as it is on file now (up to its last complete
        line), LOG_CHUNK by LOG_CHUNK (LOG_MAX_CHUNKS per request; lost chunks
        asked again). ``progress(done, total)`` after each request. LinkError if
        the board keeps no log or stops answering."""
        loop = asyncio.get_running_loop()
        self._log_sink = asyncio.Queue(4 * LOG_MAX_CHUNKS)
        out = bytearray()
        size = None
        tries = 0
        try:
            while size is None or len(out) < size:
                fut = loop.create_future()
                seq = self._send(LOG_REQUEST, LogRequest(len(out), LOG_MAX_CHUNKS))
                self._waiters[seq] = fut
                got: dict[int, LogChunk] = {}
                deadline = loop.time() + timeout
                try:
                    while True:
                        wait = deadline - loop.time()
                        if wait <= 0 or fut.done():
                            break
                        try:
                            c = await asyncio.wait_for(self._log_sink.get(), wait)
                        except asyncio.TimeoutError:
                            break
                        got[c.offset] = c
                        deadline = loop.time() + min(timeout, 0.05)   # the burst's end
                        if c.n < LOG_CHUNK_BYTES or len(got) == LOG_MAX_CHUNKS:
                            break
                finally:
                    self._waiters.pop(seq, None)
                if fut.done() and fut.result().type == NACK:
                    raise LinkError(f"LOG_REQUEST refused: {REASONS.get(fut.result().payload.reason, '?')}")
                before = len(out)
                while len(out) in got:
                    c = got.pop(len(out))
                    if size is None:
                        size = c.size
                    out += c.data[:c.n]
                    if c.n < LOG_CHUNK_BYTES:
                        break
                if size is not None and len(out) >= size:
                    break
                if len(out) == before:
                    tries += 1
                    if tries > self.retries:
                        raise LinkError(f"the log stopped coming at byte {len(out)}")
                else:
                    tries = 0
                if progress:
                    progress(len(out), size)
        finally:
            self._log_sink = None
        data = bytes(out[:size])
        return data[:data.rfind(b"\n") + 1]

    async def pose(self, pose):
        return await self.send_command(CMD_POSE, pose=pose)

    async def scenario(self, name: str = "program"):
        return await self.send_command(CMD_SCENARIO, SCENARIOS[name])

    async def hold(self):
        return await self.send_command(CMD_HOLD)

    async def resume(self):
        return await self.send_command(CMD_RESUME)

    async def stop(self):
        return await self.send_command(CMD_STOP)

    async def reset(self):
        return await self.send_command(CMD_RESET)

    async def estop(self):
        return await self.send_command(CMD_ESTOP)

    async def shutdown(self):
        return await self.send_command(CMD_SHUTDOWN)

    def send_imu(self, euler, rates, taken_us: int | None = None):
        """One IMU sample (fire and forget), stamped with the time it was taken on
        the client's monotonic clock in us (default: now). The board turns it into
        the reading's age with its estimate of the clocks' offset (docs/link.md)."""
        taken = now_us() if taken_us is None else int(taken_us)
        self._send(IMU, Imu(taken + self.clock_shift_us, tuple(map(float, euler)),
                            tuple(map(float, rates))))

    async def telemetry(self):
        """Telemetry records as they arrive (a bounded queue: the oldest are dropped)."""
        while True:
            yield await self._queue.get()

    async def close(self):
        if self._hb_task:
            self._hb_task.cancel()
            try:
                await self._hb_task
            except asyncio.CancelledError:
                pass
        if self._transport:
            self._transport.close()
