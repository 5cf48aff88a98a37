"""The link's contract (docs/link.md): constants, codes and payload layouts."""
from __future__ import annotations

from dataclasses import dataclass, field

from .controller import Constant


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
