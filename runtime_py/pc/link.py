"""The PC side of the board link (docs/link.md): the codec and an asyncio client.

Codec::

    data = encode(Message(TELEMETRY, seq, t_us, Telemetry(...)))
    msg = decode(data)           # LinkError (and nothing else) on any bad bytes

Client (one board; heartbeats in the background)::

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
import struct
import time
from dataclasses import dataclass, field, fields

from runtime_py import contracts
from runtime_py.pc import link_auth

# the protocol's constants, codes and payload layouts: the generated contract
# (modelgen/contracts/, as the board's stewart_board_contracts.h), under the
# names this module has always given them
MAGIC, VERSION = contracts.LINK_MAGIC, contracts.LINK_VERSION
HEADER = contracts.Header.FMT               # magic, version, type, seq, t_us, session, len
SHARED = contracts.LINK_SHARED              # magic .. t_us: what every version shares
CRC = struct.Struct("<H")
TAG_BYTES = contracts.LINK_TAG_BYTES        # HMAC-SHA256 over header and payload, truncated
NONCE_BYTES = contracts.LINK_NONCE_BYTES
SESSION_LABEL = b"stewart-link-session"

HELLO, HEARTBEAT, COMMAND, ACK, NACK = (contracts.LINK_HELLO, contracts.LINK_HEARTBEAT,
                                         contracts.LINK_COMMAND, contracts.LINK_ACK,
                                         contracts.LINK_NACK)
TELEMETRY, IMU, TRAJ_CHUNK, LOG_REQUEST, LOG_CHUNK = (
    contracts.LINK_TELEMETRY, contracts.LINK_IMU, contracts.LINK_TRAJ_CHUNK,
    contracts.LINK_LOG_REQUEST, contracts.LINK_LOG_CHUNK)
TYPE_NAMES = contracts.LINK_TYPE_NAMES
MAX_DATAGRAM = contracts.LINK_MAX_DATAGRAM
TRAJ_CHUNK_ROWS = contracts.LINK_TRAJ_CHUNK_ROWS
TRAJ_MAX_ROWS = contracts.LINK_TRAJ_MAX_ROWS
LOG_CHUNK_BYTES = contracts.LINK_LOG_CHUNK_BYTES
LOG_MAX_CHUNKS = contracts.LINK_LOG_MAX_CHUNKS
CMD_HOLD, CMD_RESUME, CMD_POSE, CMD_SCENARIO = (contracts.LINK_CMD_HOLD, contracts.LINK_CMD_RESUME,
                                                contracts.LINK_CMD_POSE,
                                                contracts.LINK_CMD_SCENARIO)
CMD_STOP, CMD_RESET, CMD_ESTOP, CMD_SHUTDOWN = (contracts.LINK_CMD_STOP, contracts.LINK_CMD_RESET,
                                                contracts.LINK_CMD_ESTOP,
                                                contracts.LINK_CMD_SHUTDOWN)
SCENARIOS = contracts.LINK_SCENARIOS
REASONS = contracts.LINK_REASONS
STATES = contracts.SV_STATES
F_USED, F_OK, F_TRUTH = contracts.LINK_F_USED, contracts.LINK_F_OK, contracts.LINK_F_TRUTH


class LinkError(Exception):
    """Any datagram that is not a valid message; a refused HELLO or COMMAND."""


def crc16(data: bytes, crc: int = 0xFFFF) -> int:
    """CRC-16/MCRF4XX (reflected 0x1021, init 0xFFFF, no final xor)."""
    for b in data:
        crc ^= b
        for _ in range(8):
            crc = (crc >> 1) ^ 0x8408 if crc & 1 else crc >> 1
    return crc


Hello, Heartbeat, Command, Ack = (contracts.Hello, contracts.Heartbeat, contracts.Command,
                                 contracts.Ack)
Imu, TrajChunk, LogRequest, LogChunk = (contracts.Imu, contracts.TrajChunk,
                                        contracts.LogRequest, contracts.LogChunk)


@dataclass
class Telemetry(contracts.Telemetry):
    """TELEMETRY (:class:`runtime_py.contracts.Telemetry`) with its state's name."""

    @property
    def state_name(self):
        return STATES[self.state] if self.state < len(STATES) else "?"


PAYLOADS = {**contracts.LINK_PAYLOADS, TELEMETRY: Telemetry}


@dataclass
class Message:
    type: int
    seq: int
    t_us: int
    payload: object = None
    version: int = VERSION
    session: int = 0                    # 0: none (the PC's HELLO)


class MacError(LinkError):
    """A datagram whose tag is not its own under the key: forged, or another key."""


def encode(msg: Message, key: bytes) -> bytes:
    """The datagram of ``msg``, tagged with ``key`` (32 bytes)."""
    if msg.type not in PAYLOADS:
        raise LinkError(f"unknown message type {msg.type}")
    try:
        body = msg.payload.pack()
        head = HEADER.pack(MAGIC, VERSION, msg.type, msg.seq, msg.t_us, msg.session, len(body))
    except (struct.error, AttributeError, TypeError) as e:
        raise LinkError(f"cannot encode {TYPE_NAMES[msg.type]}: {e}") from None
    data = head + body
    data += link_auth.tag(key, data)
    return data + CRC.pack(crc16(data))


def decode(data: bytes, key: bytes | None) -> Message:
    """A datagram into a Message, its tag checked with ``key`` (None: not
    checked, for tools that only read); LinkError for anything else (MacError
    for a wrong tag; never another exception)."""
    if not isinstance(data, (bytes, bytearray, memoryview)):
        raise LinkError("not bytes")
    data = bytes(data)
    if len(data) < SHARED.size:
        raise LinkError("short datagram")
    magic, version, mtype, seq, t_us = SHARED.unpack_from(data)
    if magic != MAGIC:
        raise LinkError("bad magic")
    if version != VERSION:
        raise LinkError(f"protocol version {version}, not {VERSION}")
    if len(data) < HEADER.size + TAG_BYTES + CRC.size:
        raise LinkError("short datagram")
    *_, session, n = HEADER.unpack_from(data)
    if len(data) != HEADER.size + n + TAG_BYTES + CRC.size:
        raise LinkError("length does not match the datagram")
    signed = HEADER.size + n
    if CRC.unpack_from(data, signed + TAG_BYTES)[0] != crc16(data[:signed + TAG_BYTES]):
        raise LinkError("bad CRC")
    cls = PAYLOADS.get(mtype)
    if cls is None:
        raise LinkError(f"unknown message type {mtype}")
    if n != cls.FMT.size:
        raise LinkError(f"{TYPE_NAMES[mtype]} payload of {n} bytes, not {cls.FMT.size}")
    if key is not None and not link_auth.verify(key, data[:signed], data[signed:signed + TAG_BYTES]):
        raise MacError("bad MAC")
    return Message(mtype, seq, t_us, cls.unpack(data[HEADER.size:signed]), version, session)


def session_id(key: bytes, nonce_pc: bytes, nonce_board: bytes) -> int:
    """The session both ends derive from the HELLOs' nonces (docs/link.md): the
    first 8 bytes, little-endian, of HMAC-SHA256(key, label || nonce_pc || nonce_board)."""
    return int.from_bytes(link_auth.tag(key, SESSION_LABEL + nonce_pc + nonce_board)[:8], "little")


#: the golden vectors' key and session (runtime_c/board/link_vectors.json; never a real key)
GOLDEN_KEY = bytes(range(0x40, 0x60))
GOLDEN_SESSION = 0x0123456789ABCDEF
GOLDEN_NONCES = (bytes(range(16)), bytes(range(0xF0, 0x100)))     # the PC's, the board's


def golden_messages() -> dict[str, Message]:
    """One message of each type with fixed contents (runtime_c/board/link_vectors.json),
    in the session GOLDEN_SESSION, to be encoded with GOLDEN_KEY."""
    seq = lambda n, a, b: tuple(a + b * i for i in range(n))  # noqa: E731
    msgs = {
        "HELLO": Message(HELLO, 1, 1000001, Hello(1, VERSION, 0, bytes.fromhex("f72da045d5dd4f2a"),
                                                  100.0, 5, 1, GOLDEN_NONCES[1])),
        "HEARTBEAT": Message(HEARTBEAT, 2, 2000002, Heartbeat(123456789012, 41, 40, 3)),
        "COMMAND": Message(COMMAND, 3, 3000003, Command(CMD_POSE, 0, 0, (0.01, -0.02, 0.34, 0.05, -0.06, 0.07))),
        "ACK": Message(ACK, 4, 4000004, Ack(3, COMMAND, CMD_POSE, 0)),
        "NACK": Message(NACK, 5, 5000005, Ack(9, COMMAND, CMD_SCENARIO, 8)),
        "TELEMETRY": Message(TELEMETRY, 6, 6000006, Telemetry(
            1.25, 125, 3, 0, 1, F_USED | F_OK, 0, 2, 57, 812, 1, 3, 5, 6, 7, 8, seq(12, 0.5, 0.125),
            seq(12, -1.0, 0.25), seq(18, 0.0, -0.0625), seq(6, 10.0, 1.5), seq(6, -0.5, 0.2))),
        "IMU": Message(IMU, 7, 7000007, Imu(6999500, (0.01, -0.02, 0.03), (0.1, -0.2, 0.3))),
        "TRAJ_CHUNK": Message(TRAJ_CHUNK, 8, 8000008, TrajChunk(
            77, 1, 3, 2, 34, ((0.16, 0.0, 0.0, 0.32, 0.0, 0.0, 0.01),
                              (0.17, 0.001, -0.002, 0.325, 0.01, -0.02, 0.03))
            + ((0.0,) * 7,) * (TRAJ_CHUNK_ROWS - 2))),
        "LOG_REQUEST": Message(LOG_REQUEST, 9, 9000009, LogRequest(4096, 64, 0)),
        "LOG_CHUNK": Message(LOG_CHUNK, 10, 10000010, LogChunk(
            1024, 1030, 6, 1, 0, b"0.01,1" + bytes(LOG_CHUNK_BYTES - 6))),
    }
    for m in msgs.values():
        m.session = GOLDEN_SESSION
    return msgs


def params_sha_prefix(sha256_hex: str) -> bytes:
    return bytes.fromhex(sha256_hex[:16])


def default_params_sha256() -> str:
    """The sha256 of the parameters the shipped generated code comes from."""
    import re
    from modelgen import paths
    text = (paths.default_generated() / "stewart_board_config.h").read_text()
    return re.search(r'STEWART_BOARD_PARAMS_SHA256 "([0-9a-f]{64})"', text).group(1)


def now_us() -> int:
    return time.monotonic_ns() // 1000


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
        """HELLO until the board answers (its HELLO), then heartbeats in the background."""
        loop = asyncio.get_running_loop()
        self._queue = asyncio.Queue(self.queue_size)
        self._transport, _ = await loop.create_datagram_endpoint(
            lambda: _Protocol(self), remote_addr=(host, port))
        if self.key is None:
            try:
                self.key = link_auth.read_key(link_auth.default_key_path())
            except link_auth.KeyError_ as exc:
                raise LinkError(f"no link key: {exc}") from None
        sha = self.params_sha256 or default_params_sha256()
        deadline = loop.time() + timeout
        self._session = 0
        self._nonce = secrets.token_bytes(NONCE_BYTES)   # fresh per connect: a new session
        while True:
            self._hello_fut = loop.create_future()
            self._send(HELLO, Hello(0, VERSION, 0, params_sha_prefix(sha), nonce=self._nonce))
            try:
                msg = await asyncio.wait_for(asyncio.shield(self._hello_fut), 0.2)
                break
            except asyncio.TimeoutError:
                if loop.time() > deadline:
                    raise LinkError(f"no HELLO from {host}:{port} within {timeout} s (a board "
                                    "with another key, or none, answers nothing)") from None
        if msg.type == NACK:
            raise LinkError(f"the board refused the HELLO: {REASONS.get(msg.payload.reason, '?')}")
        if msg.session != session_id(self.key, self._nonce, msg.payload.nonce):
            raise LinkError("the board's HELLO is not of this HELLO's session (a replay?)")
        if msg.payload.params_sha != params_sha_prefix(sha):
            raise LinkError(f"the board runs parameters {msg.payload.params_sha.hex()}..., "
                            f"not {sha[:16]}...")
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
        return msg.payload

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
