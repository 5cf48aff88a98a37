"""The PC link (docs/link.md): the Python codec and the C codec against the
golden vectors and each other, the CRC and the tag, the decoders on arbitrary
bytes (hypothesis on Python's, a bounded libFuzzer run on C's), and
stewart_board --io sim --link on loopback with runtime_py.pc.link.client.BoardLink: the
handshake, telemetry at the loop rate, a pose command, E-stop, 20 % loss both
ways, and a cut link. The attacks on the link: tests/test_link_attacks.py."""
from __future__ import annotations

import asyncio
import json
import math
import random
import shutil
import socket
import subprocess
import time
from pathlib import Path

import pytest
from hypothesis import given, settings, strategies as st

from runtime_py.pc.link import codec as L
from runtime_py.pc.link.client import BoardLink
from conftest import FUNCTIONAL_S

ROOT = Path(__file__).resolve().parent.parent
VECTORS = ROOT / "runtime_c" / "tests" / "board" / "link" / "link_vectors.json"   # the C codec's ctest reads them


KEY = L.GOLDEN_KEY           # the codec tests' key; the boards below get their own


def _vectors():
    return {v["type"]: bytes.fromhex(v["hex"]) for v in json.loads(VECTORS.read_text())["vectors"]}


def test_crc_check_value():
    assert L.crc16(b"123456789") == 0x6F91


def test_python_codec_matches_the_golden_vectors():
    vec, gold = _vectors(), L.golden_messages()
    assert set(vec) == set(gold) == {"HELLO", "HEARTBEAT", "COMMAND", "ACK", "NACK", "TELEMETRY", "IMU",
                                   "TRAJ_CHUNK", "LOG_REQUEST", "LOG_CHUNK"}
    other = bytes([KEY[0] ^ 1]) + KEY[1:]
    for name, msg in gold.items():
        assert L.encode(msg, KEY) == vec[name], name
        assert L.decode(vec[name], KEY) == msg, name
        with pytest.raises(L.MacError):
            L.decode(vec[name], other)
    doc = json.loads(VECTORS.read_text())
    assert bytes.fromhex(doc["key"]) == KEY
    sess = doc["session"]
    sid = L.session_id(KEY, bytes.fromhex(sess["nonce_pc"]), bytes.fromhex(sess["nonce_board"]))
    assert sid.to_bytes(8, "little").hex() == sess["session_le"]
    assert L.session_id(other, bytes.fromhex(sess["nonce_pc"]), bytes.fromhex(sess["nonce_board"])) != sid


@pytest.mark.slow
def test_a_signed_byte_changed_with_a_good_crc_is_refused_by_the_tag():
    """The CRC made good again after any one byte of header or payload changed:
    the layout may pass, the tag never does (a forger can compute a CRC)."""
    for name, data in _vectors().items():
        signed = len(data) - L.TAG_BYTES - 2
        for i in range(0, signed, 3):
            b = bytearray(data)
            b[i] ^= 0x40
            b[-2:] = L.CRC.pack(L.crc16(bytes(b[:-2])))
            with pytest.raises(L.LinkError):
                L.decode(bytes(b), KEY)


def _ctest_one(build_dir, name):
    proc = subprocess.run(["ctest", "--test-dir", str(build_dir), "-R", f"^{name}$",
                           "--output-on-failure", "-V"], capture_output=True, text=True)
    assert proc.returncode == 0, proc.stdout + proc.stderr
    assert "10 vectors decoded, re-encoded byte for byte" in proc.stdout
    assert "every signed byte's flip refused by the tag" in proc.stdout


@pytest.mark.qemu
def test_c_codec_matches_the_golden_vectors_on_host_and_under_qemu(host_build):
    """runtime_c/tests/board/link/test_link.c: decode, the fields, encode back byte for
    byte; every truncation and single-bit flip refused."""
    from runtime_py.native.c_build import build
    _ctest_one(host_build, "test_link")
    if shutil.which("arm-linux-gnueabi-gcc") is None or shutil.which("qemu-arm") is None:
        pytest.fail("arm-linux-gnueabi-gcc / qemu-arm not found: .ci/system-deps installs them")
    _ctest_one(build("myrio"), "test_link")


@pytest.mark.slow
def test_round_trips_of_random_messages():
    rng = random.Random(12)
    f = lambda n: tuple(rng.uniform(-1e3, 1e3) for _ in range(n))  # noqa: E731
    for _ in range(200):
        msgs = [
            L.Message(L.HELLO, rng.getrandbits(32), rng.getrandbits(64),
                      L.Hello(rng.getrandbits(8), rng.getrandbits(8), 0, rng.randbytes(8), 100.0,
                              rng.getrandbits(16), rng.getrandbits(16), rng.randbytes(16)),
                      session=rng.getrandbits(64)),
            L.Message(L.COMMAND, rng.getrandbits(32), rng.getrandbits(64),
                      L.Command(rng.getrandbits(8), rng.getrandbits(8), 0, f(6))),
            L.Message(L.TELEMETRY, 1, 2, L.Telemetry(rng.random(), rng.getrandbits(62), 3, 0, 1, 3,
                                                     -rng.getrandbits(31), 1, 2, 3, 4, 5, 6, 7, 8, 9,
                                                     f(12), f(12),
                                                     f(18), f(6), f(6))),
            L.Message(L.IMU, 3, 4, L.Imu(rng.getrandbits(64), f(3), f(3))),
            L.Message(L.TRAJ_CHUNK, 5, 6, L.TrajChunk(rng.getrandbits(16), rng.getrandbits(16), 3, 16,
                                                      rng.getrandbits(32),
                                                      tuple(f(7) for _ in range(L.TRAJ_CHUNK_ROWS)))),
            L.Message(L.LOG_REQUEST, 7, 8, L.LogRequest(rng.getrandbits(32), rng.getrandbits(16), 0)),
            L.Message(L.LOG_CHUNK, 9, 10, L.LogChunk(rng.getrandbits(32), rng.getrandbits(32), 1024,
                                                     1, 0, rng.randbytes(L.LOG_CHUNK_BYTES))),
        ]
        for m in msgs:
            assert L.decode(L.encode(m, KEY), KEY) == m


@pytest.mark.slow
@settings(max_examples=3000, deadline=None)
@given(st.binary(max_size=1100))
def test_python_decoder_on_random_bytes_raises_only_link_error(data):
    try:
        L.decode(data, KEY)
    except L.LinkError:
        pass


@pytest.mark.slow
@settings(max_examples=3000, deadline=None)
@given(st.sampled_from(sorted(_vectors().items())), st.integers(0, 1100), st.integers(0, 255),
       st.integers(0, 1100))
def test_python_decoder_on_mutated_vectors(item, pos, value, cut):
    """Byte changes and truncations of valid datagrams: refused (CRC, length), never a crash."""
    _, data = item
    b = bytearray(data)
    b[pos % len(b)] = value
    b = bytes(b[:cut]) if cut < len(b) else bytes(b)
    try:
        m = L.decode(b, KEY)
    except L.LinkError:
        return
    assert L.encode(m, KEY) == b                        # only the unchanged bytes pass


@pytest.mark.slow
def test_c_decoder_under_libfuzzer_short_run(tmp_path):
    """A bounded run of runtime_c/tests/fuzz/fuzz_link.c (make fuzz-link runs >= 1e7)."""
    clang = shutil.which("clang")
    if clang is None:
        pytest.skip("clang not found: .ci/system-deps installs it (apt-get install clang)")
    exe = tmp_path / "fuzz_link"
    link = ROOT / "runtime_c" / "apps" / "board" / "link"
    fuzz = ROOT / "runtime_c" / "tests" / "fuzz"
    sodium = ROOT / "runtime_c" / "third_party" / "libsodium"
    subprocess.run([clang, "-std=c99", "-O1", "-g", "-fsanitize=fuzzer,address,undefined",
                    "-fno-sanitize-recover=undefined", f"-I{link}", f"-I{ROOT / 'generated'}",
                    f"-I{sodium / 'include'}",
                    str(fuzz / "fuzz_link.c"), str(link / "link.c"), str(link / "link_mac.c"),
                    *map(str, sorted((sodium / "src").glob("*.c"))), "-o", str(exe)], check=True)
    corpus = tmp_path / "corpus"
    corpus.mkdir()
    for name, data in _vectors().items():
        (corpus / name).write_bytes(data)
    proc = subprocess.run([str(exe), "-runs=200000", "-max_len=1100", str(corpus)],
                          capture_output=True, text=True, timeout=300)
    assert proc.returncode == 0, proc.stderr[-3000:]
    assert "Done 200000 runs" in proc.stderr


# ---- end to end: stewart_board --io sim --link on loopback ---------------------------

def _free_port():
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


class _Board:
    """stewart_board --io sim --link on a free port, with a key of its own
    (``key``: the bytes, ``key_file``; ``key_file=False``: started without one)."""

    def __init__(self, exe, *args, runner=(), key_file=None):
        import tempfile
        from runtime_py.pc.link import auth as link_auth
        self.port = _free_port()
        self._dir = tempfile.TemporaryDirectory(prefix="stewart-link-test-")
        if key_file is None:
            key_file = link_auth.write_key(Path(self._dir.name) / "link.key")
        self.key_file = key_file
        self.key = link_auth.read_key(key_file) if key_file else None
        key_args = ["--key", str(key_file)] if key_file else \
            ["--key", str(Path(self._dir.name) / "none.key")]
        self.proc = subprocess.Popen([*runner, str(exe), "--io", "sim", "--scenario", "step", "--no-rt",
                                      "--quiet", "--link", f"127.0.0.1:{self.port}", *key_args,
                                      *args],
                                     stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)

    def link(self, **kw):
        """A client holding the board's key."""
        return BoardLink(key=self.key, **kw)

    def stop(self):
        if self.proc.poll() is None:
            self.proc.terminate()
        try:
            out, err = self.proc.communicate(timeout=10)
        except subprocess.TimeoutExpired:
            self.proc.kill()
            out, err = self.proc.communicate()
        self._dir.cleanup()
        return self.proc.returncode, out, err


async def _until(link, pred, timeout):
    t0 = time.monotonic()
    while time.monotonic() - t0 < timeout:
        if link.last is not None and pred(link.last):
            return time.monotonic() - t0
        await asyncio.sleep(0.001)
    raise AssertionError(f"not within {timeout} s: last telemetry {link.last}")


@pytest.fixture
def board_exe(host_build):
    return host_build / "board" / "stewart_board"


def test_link_end_to_end_hello_telemetry_pose_estop(board_exe):
    # 20 periods, not the [board] default 5 (50 ms): a loaded test machine can
    # stall the client's heartbeats that long (the HELLO still reports the option)
    board = _Board(board_exe, "--link-timeout", "20")

    async def run():
        link = board.link()
        hello = await link.connect("127.0.0.1", board.port)
        assert hello.role == 1 and hello.rate_hz == 100.0
        assert hello.timeout_periods == 20 and hello.params_sha == L.params_sha_prefix(L.default_params_sha256())
        await _until(link, lambda t: t.state_name == "RUN", 10)
        t0, n = time.monotonic(), 0
        async for _ in link.telemetry():
            n += 1
            if time.monotonic() - t0 >= 2.0:
                break
        rate = n / (time.monotonic() - t0)
        assert 50 <= rate <= 110, rate      # 100 Hz: a floor a loaded machine meets, none above
        target = (0.01, -0.01, 0.34, 0.02, 0.0, 0.03)
        ack = await link.pose(target)
        assert ack.type == L.ACK
        await asyncio.sleep(3.0)
        est = []
        for _ in range(50):
            est.append(link.last.estimate[:6])
            await asyncio.sleep(0.01)
        mean = [sum(e[i] for e in est) / len(est) for i in range(6)]
        assert max(abs(mean[i] - target[i]) for i in range(3)) < 3e-3, mean
        assert max(abs(mean[i] - target[i]) for i in range(3, 6)) < 0.01, mean
        assert link.last.state_name == "RUN"
        with pytest.raises(L.LinkError, match="argument"):      # outside the legs' limits
            await link.pose((0, 0, 0.9, 0, 0, 0))
        t_estop = time.monotonic()
        await link.estop()
        dt = await _until(link, lambda t: t.state_name == "FAULT", 1.0)
        dt = time.monotonic() - t_estop
        assert dt < FUNCTIONAL_S, dt        # the figure: make link-attack
        assert link.last.fault == 4                         # SV_SRC_ESTOP
        assert all(d == 0 for d in link.last.duty)
        with pytest.raises(L.LinkError, match="state"):
            await link.pose(target)
        stats = link.stats
        await link.close()
        return dt, stats

    try:
        dt, stats = asyncio.run(run())
    finally:
        rc, out, err = board.stop()
    print(f"E-stop -> FAULT in {dt * 1e3:.1f} ms; {stats}")
    assert rc == 3 and "estop" in out, out + err


@pytest.mark.slow
def test_link_survives_20_percent_loss_and_goes_safe_when_cut(board_exe):
    timeout = 100                   # periods, 1 s: a loaded machine's PC can stall 0.2 s
    board = _Board(board_exe, "--link-timeout", str(timeout))

    async def run():
        link = board.link(loss=0.2, seed=3, retries=40)
        await link.connect("127.0.0.1", board.port)
        await _until(link, lambda t: t.state_name == "RUN", 10)
        await link.pose((0.0, 0.0, 0.33, 0.0, 0.0, 0.0))
        t0 = time.monotonic()
        while time.monotonic() - t0 < 6.0:
            assert link.last.state_name == "RUN" and link.last.flags & L.F_OK, link.last
            await asyncio.sleep(0.01)
        stats = link.stats.as_dict()
        link._hb_task.cancel()                           # the PC goes silent
        t_cut = time.monotonic()
        await _until(link, lambda t: t.state_name == "FAULT", timeout / 100 + 5.0)
        dt = time.monotonic() - t_cut
        assert link.last.fault == 11 and not link.last.flags & L.F_OK   # SV_SRC_LINK
        assert all(d == 0 for d in link.last.duty)
        await link.close()
        return stats, dt

    try:
        stats, dt = asyncio.run(run())
    finally:
        rc, out, err = board.stop()
    print(f"20 % loss for 6 s: {stats}; cut -> FAULT in {dt * 1e3:.0f} ms (timeout {timeout} periods)")
    assert stats["dropped_tx"] > 0 and stats["dropped_rx"] > 0
    assert 0.15 < stats["dropped_rx"] / (stats["dropped_rx"] + stats["received"]) < 0.25
    assert dt < timeout / 100 + FUNCTIONAL_S
    assert rc == 3 and "link" in out, out + err


def played_samples(logged, samples, rows_of=None):
    """The indices of ``samples`` (n, 6) that consecutive rows of ``logged``
    (m, 6) equal to 1e-12 while a play runs: from a row at sample 0 followed by
    one at sample 1..3, each next row at the least later sample it equals, up
    to the last sample or the first row that equals none (a loaded machine
    skips periods, and with them samples: the reference is indexed by period).
    ``rows_of``: filled with sample index -> log row."""
    import numpy as np
    match = np.abs(logged[:, None, :] - samples[None, :, :]).max(axis=2) < 1e-12
    starts = [r for r in range(len(logged) - 1) if match[r, 0] and match[r + 1, 1:4].any()]
    assert starts, "no row starts the play"
    r, prev, out = starts[0], 0, [0]
    if rows_of is not None:
        rows_of[0] = r
    while prev < len(samples) - 1 and r + 1 < len(logged):
        r += 1
        later = np.nonzero(match[r, prev + 1:])[0]
        if later.size == 0:
            break
        prev += 1 + int(later[0])
        out.append(prev)
        if rows_of is not None:
            rows_of[prev] = r
    return np.array(out)


@pytest.mark.slow
def test_link_commands_upload_and_log_fetch(board_exe, tmp_path):
    """HOLD/RESUME, a scenario and STOP, not-at-start, a stale COMMAND, E-stop
    and RESET back to RUN; a trajectory uploaded (a row outside the limits
    refused) and played, sample for sample as runtime_py.sim.scenarios resamples
    it; the board's log fetched over the link, byte for byte its file."""
    import numpy as np
    from modelgen.params import load_params
    from runtime_py.sim import scenarios
    log_path = tmp_path / "board.csv"
    board = _Board(board_exe, "--link-timeout", "20", "--miss-budget", "-1", "--log", str(log_path))
    t = np.arange(0.0, 1.5001, 0.05)                       # 31 rows: 2 chunks
    rows = np.zeros((t.size, 7))
    rows[:, 0] = t
    rows[:, 3] = 0.32 + 0.01 * np.sin(2 * t)
    rows[:, 6] = 0.04 * np.sin(t) ** 2
    csv = tmp_path / "wave.csv"
    np.savetxt(csv, rows, delimiter=",")

    async def nack(link, coro, reason):
        with pytest.raises(L.LinkError, match=reason):
            await coro

    async def run():
        link = board.link()
        await link.connect("127.0.0.1", board.port)
        await _until(link, lambda t: t.state_name == "RUN", 15)
        await nack(link, link.resume(), "state")           # RESUME leaves HOLD only
        await nack(link, link.reset(), "state")            # RESET leaves FAULT only
        await link.hold()
        await _until(link, lambda t: t.state_name == "HOLD", 1)
        await nack(link, link.pose((0, 0, 0.33, 0, 0, 0)), "state")
        await link.resume()
        await _until(link, lambda t: t.state_name == "RUN", 1)
        # RESUME rests the reference at the held estimate: back home first
        home = (0.0, 0.0, 0.32, 0.0, 0.0, 0.0)
        await link.pose(home)
        await _until(link, lambda t: max(abs(a - b) for a, b in zip(t.ref[:6], home)) < 1e-4
                     and max(map(abs, t.ref[6:12])) < 1e-4, 5)
        await link.scenario("dancing")                     # at rest at its start: accepted
        await _until(link, lambda t: t.mode == 1, 1)
        await link.stop()
        await _until(link, lambda t: t.mode == 0, 1)
        await nack(link, link.scenario("step"), "not-at-start")   # the reference moved
        # a COMMAND older than the last accepted one (reordered: a seq the
        # board has not seen) is not executed; a replay of one it has seen is
        # not even answered
        skipped = link._seq + 1
        link._seq += 1                                     # this seq is sent later
        await link.pose(home)
        fut = asyncio.get_running_loop().create_future()
        link._waiters[skipped] = fut
        link._send(L.COMMAND, L.Command(L.CMD_HOLD), seq=skipped)
        answer = await asyncio.wait_for(fut, 1)
        assert answer.type == L.NACK and L.REASONS[answer.payload.reason] == "stale"
        await asyncio.sleep(0.05)
        assert link.last.state_name == "RUN"
        await link.estop()
        await _until(link, lambda t: t.state_name == "FAULT", 1)
        await link.reset()
        await _until(link, lambda t: t.state_name == "RUN", 15)
        # the upload: a row outside the legs' limits is refused whole
        bad = rows.copy()
        bad[20, 3] = 0.9
        await nack(link, link.upload_trajectory(bad), "argument")
        await nack(link, link.scenario("uploaded"), "no-trajectory")
        assert await link.upload_trajectory(rows) == 2
        await link.pose(tuple(rows[0, 1:]))
        await asyncio.sleep(1.5)
        await link.scenario("uploaded")
        await asyncio.sleep(2.0)
        data = await link.fetch_log()
        await link.close()
        return data

    try:
        data = asyncio.run(run())
    finally:
        board.stop()
    disk = log_path.read_bytes()
    assert len(data) > 100_000 and disk.startswith(data) and data.endswith(b"\n")
    assert data.startswith(b"# stewart-codegen provenance:")
    from runtime_py.report.timeseries import read_timeseries
    log = read_timeseries(log_path)
    ref = scenarios.load(str(csv), 0.01, params=load_params())
    rows_of = {}
    k = played_samples(log["q_des"], ref.q_des, rows_of)
    assert k.size >= 0.9 * ref.t.size and k[0] == 0 and k[-1] == ref.t.size - 1, k
    i = np.array([rows_of[j] for j in k])
    assert np.abs(log["qd_des"][i] - ref.qd_des[k]).max() < 1e-9   # the spline's, on the board


@pytest.mark.slow
def test_link_imu_from_the_pc_and_params_refusal(board_exe):
    """--link-imu: the IMU channels are the PC's samples, NaN once they stop;
    a PC with other parameters is refused; LOG fetch without --log: NACK."""
    board = _Board(board_exe, "--link-timeout", "20", "--miss-budget", "-1", "--link-imu",
                   "--no-imu")

    async def run():
        with pytest.raises(L.LinkError, match="params"):
            await board.link(params_sha256="0" * 64).connect("127.0.0.1", board.port, timeout=2)
        link = board.link()
        await link.connect("127.0.0.1", board.port)
        euler, rates = (0.001, -0.002, 0.0005), (0.0, 0.01, -0.01)
        t0 = time.monotonic()
        while time.monotonic() - t0 < 1.0:
            link.send_imu(euler, rates)
            await asyncio.sleep(0.005)
        assert tuple(link.last.y[6:9]) == euler and tuple(link.last.y[9:12]) == rates
        await asyncio.sleep(0.2)                           # > IMU_TIMEOUT_PERIODS without one
        y = link.last.y
        with pytest.raises(L.LinkError, match="no-log"):
            await link.fetch_log()
        await link.close()
        return y

    try:
        y = asyncio.run(run())
    finally:
        board.stop()
    assert all(v != v for v in y[6:12]) and all(v == v for v in y[:6])


@pytest.mark.slow
def test_link_imu_age_from_the_pcs_timestamp_and_the_clock_estimate(board_exe, tmp_path):
    """The PC's clock 3 s ahead of the board's (clock_shift_us; both are
    CLOCK_MONOTONIC on this host, so the true offset is the shift): the board's
    minimum-round-trip estimate finds it within its bound (half the round
    trip); IMU samples stamped now are used at once, samples stamped 30 ms
    before they are sent reach the controller 3-4 samples old (the shipped
    horizon 0 refuses them: the late counters), samples stamped 1 s ahead or
    10 s back are refused and counted, never fused; so are samples before the
    board's first round trip (the client does not answer its probes at first)."""
    js = tmp_path / "board.json"
    board = _Board(board_exe, "--link-timeout", "20", "--miss-budget", "-1", "--link-imu",
                   "--no-imu", "--json", js)
    shift = 3_000_000

    async def send_for(link, seconds, euler, rates, stamp):
        t0 = time.monotonic()
        while time.monotonic() - t0 < seconds:
            link.send_imu(euler, rates, taken_us=stamp())
            await asyncio.sleep(0.005)

    async def run():
        link = board.link(clock_shift_us=shift, answer_probes=False)
        await link.connect("127.0.0.1", board.port)
        fresh = ((0.001, -0.002, 0.0005), (0.0, 0.01, -0.01))
        n_unsynced = 0
        for _ in range(20):                                  # no clock estimate: refused
            link.send_imu(*fresh)
            n_unsynced += 1
            await asyncio.sleep(0.01)
        unsynced_y = tuple(link.last.y[6:12])
        link.answer_probes = True
        await asyncio.sleep(0.3)                             # a few of the board's probes
        await send_for(link, 0.5, *fresh, L.now_us)
        used = tuple(link.last.y[6:12])
        await asyncio.sleep(0.05)                            # the late ones newer than those
        await send_for(link, 0.5, (0.002, 0.0, 0.0), (0.0, 0.0, 0.02), lambda: L.now_us() - 30_000)
        n_bad = 20
        for _ in range(n_bad):
            link.send_imu((0.5, 0.5, 0.5), (1.0, 1.0, 1.0), taken_us=L.now_us() + 1_000_000)
            await asyncio.sleep(0.002)
        for _ in range(n_bad):
            link.send_imu((0.5, 0.5, 0.5), (1.0, 1.0, 1.0), taken_us=L.now_us() - 10_000_000)
            await asyncio.sleep(0.002)
        await asyncio.sleep(0.1)
        client_offset = link.stats.clock_offset_us
        await link.close()
        return used, fresh, n_bad, client_offset, n_unsynced, unsynced_y

    try:
        used, fresh, n_bad, client_offset, n_unsynced, unsynced_y = asyncio.run(run())
    finally:
        code, out, err = board.stop()
    assert used == fresh[0] + fresh[1]
    assert all(v != v for v in unsynced_y)                   # NaN: nothing fused before
    b = json.loads(js.read_text())
    lk = b["link"]
    print(f"\nboard's estimate of the PC's clock: {lk['clock_offset_us']} us (true {shift}), "
          f"bound {lk['clock_bound_us']} us, kernel receipt times {lk['kernel_receipt_times']}; "
          f"IMU {lk['imu_received']} received, refused {lk['imu_refused']}; largest age "
          f"{b['measurement_ages']['imu_max']}; the client's offset {client_offset:.0f} us")
    assert lk["probe_answers"] >= 10 and lk["probe_unmatched"] == 0
    assert abs(lk["clock_offset_us"] - shift) <= lk["clock_bound_us"] <= 10_000
    assert lk["imu_refused"]["future"] == n_bad and lk["imu_refused"]["old"] == n_bad
    assert lk["imu_refused"]["reordered"] == 0 and lk["imu_refused"]["unsynced"] == n_unsynced
    # 30 ms, plus up to a period and the send interval; at most horizon (0) + IMU timeout (5)
    assert 3 <= b["measurement_ages"]["imu_max"] <= 5
    assert min(b["measurement_ages"]["late"][6:]) > 0 and max(b["measurement_ages"]["late"][:6]) == 0
    assert abs(client_offset) <= 10_000                      # the client's own estimate, unshifted


def test_link_clock_estimate_under_qemu_arm_without_kernel_receipt_times(myrio_build, tmp_path):
    """The myRIO build under qemu-arm, the PC's clock 3 s ahead: qemu's user
    mode does not pass SO_TIMESTAMPNS on (the JSON says so: kernel receipt
    times false), so receipt times are the moment the board reads the datagram
    (up to a period late, never before it arrived: the poll's start was, for a
    datagram that came during the drain, and once refused a fresh IMU reading as
    "from the future" in a full suite run) and the bound is wider than on the host (measured 3.0-4.2 ms
    against 81-113 us), yet it still contains the true offset (1.9-3.5 ms off), and
    fresh IMU samples are fused, none refused. NI Linux RT's kernel grants
    the option (the host's test above measures that path)."""
    js = tmp_path / "board.json"
    board = _Board(myrio_build / "board" / "stewart_board", "--link-timeout", "50",
                   "--miss-budget", "-1", "--link-imu", "--no-imu", "--json", js,
                   runner=("qemu-arm", "-L", "/usr/arm-linux-gnueabi"))   # dynamic (zig)
    shift = 3_000_000
    fresh = ((0.001, -0.002, 0.0005), (0.0, 0.01, -0.01))

    async def run():
        link = board.link(clock_shift_us=shift)
        await link.connect("127.0.0.1", board.port)
        await asyncio.sleep(0.5)                             # the board's first probes
        t0 = time.monotonic()
        while time.monotonic() - t0 < 2.0:
            link.send_imu(*fresh, taken_us=L.now_us())
            await asyncio.sleep(0.005)
        used = tuple(link.last.y[6:12])
        await link.close()
        return used

    try:
        used = asyncio.run(run())
    finally:
        code, out, err = board.stop()
    b = json.loads(js.read_text())
    lk = b["link"]
    print(f"\nunder qemu-arm: estimate {lk['clock_offset_us']} us (true {shift}), bound "
          f"{lk['clock_bound_us']} us, kernel receipt times {lk['kernel_receipt_times']}, "
          f"{lk['probe_answers']} probe answers, refused {lk['imu_refused']}")
    # (qemu 7 refuses SO_TIMESTAMPNS: kernel receipt times false; either way the bound holds)
    assert lk["probe_answers"] >= 5 and lk["probe_unmatched"] == 0
    assert abs(lk["clock_offset_us"] - shift) <= lk["clock_bound_us"] <= 20_000
    refused = lk["imu_refused"]
    # never "from the future" (the bound holds: receipt times are never before the
    # arrival), never unsynced or reordered; "old" only for a reading the board read
    # more than IMU_MAX_AGE (50 ms) after it was taken, when a loaded machine stalled
    # the emulated board's loop that long (its wake-up latency says so)
    assert refused["future"] == 0 and refused["unsynced"] == 0 and refused["reordered"] == 0
    timing = b["timing"]
    stalled = timing["deadline_misses"] > 0 or (timing["latency_us"] or {}).get("max", 0) > 30_000
    assert refused["old"] == 0 or stalled, (refused, timing)
    assert used == fresh[0] + fresh[1]
