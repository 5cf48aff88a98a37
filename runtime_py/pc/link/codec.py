"""The board link's codec (docs/link.md), the PC's side: the protocol's constants
and payloads, and every datagram encoded and decoded::

    data = encode(Message(TELEMETRY, seq, t_us, Telemetry(...)))
    msg = decode(data)           # LinkError (and nothing else) on any bad bytes
"""
from __future__ import annotations

import re
import struct
import time
from dataclasses import dataclass

from modelgen import paths
from runtime_py import contracts
from runtime_py.pc.link import auth as link_auth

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


#: the golden vectors' key and session (runtime_c/tests/board/link/link_vectors.json;
#: never a real key)
GOLDEN_KEY = bytes(range(0x40, 0x60))
GOLDEN_SESSION = 0x0123456789ABCDEF
GOLDEN_NONCES = (bytes(range(16)), bytes(range(0xF0, 0x100)))     # the PC's, the board's


def golden_messages() -> dict[str, Message]:
    """One message of each type with fixed contents
    (runtime_c/tests/board/link/link_vectors.json),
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
    text = (paths.default_generated() / "stewart_board_config.h").read_text()
    return re.search(r'STEWART_BOARD_PARAMS_SHA256 "([0-9a-f]{64})"', text).group(1)


def now_us() -> int:
    return time.monotonic_ns() // 1000
