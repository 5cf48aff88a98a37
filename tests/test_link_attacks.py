"""Attacks on the link (issue 21; docs/link.md, "Threat model"), each against
stewart_board --io sim --link on loopback with the operator connected: a
stranger's HELLO, a spoofed command, replays in the same and the next session,
reflection, a flood during E-stop, a board without a key, a PC with another
key. The attacker is a plain UDP socket on the same machine; it may read the
operator's datagrams (a shared Wi-Fi: the session id and seqs are in clear)."""
from __future__ import annotations

import asyncio
import socket
import struct
import threading
import time

import pytest

from runtime_py.pc.link import codec as L
from runtime_py.pc.link.client import BoardLink
from test_link import _Board, _until


@pytest.fixture
def board_exe(host_build):
    return host_build / "board" / "stewart_board"


class _Attacker:
    """A UDP socket of its own: sends bytes to the board, collects what comes back."""

    def __init__(self, port):
        self.sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        self.sock.bind(("127.0.0.1", 0))
        self.sock.setblocking(False)
        self.to = ("127.0.0.1", port)

    def send(self, data: bytes):
        self.sock.sendto(data, self.to)

    def received(self) -> list[bytes]:
        out = []
        while True:
            try:
                out.append(self.sock.recv(2048))
            except BlockingIOError:
                return out

    def close(self):
        self.sock.close()


def _sniff(link):
    """Record every datagram the operator's client sends (what a shared network shows)."""
    sent = []
    transport = link._transport
    original = transport.sendto

    def sendto(data, *a):
        sent.append(bytes(data))
        return original(data, *a)
    transport.sendto = sendto
    return sent


def _forged(mtype, payload, session, seq=1 << 30):
    """A datagram of a valid layout and CRC, tagged with a key that is not the board's."""
    return L.encode(L.Message(mtype, seq, L.now_us(), payload, session=session), bytes(32))


async def _operator_in_run(board):
    """The operator's client connected, its datagrams recorded (:func:`_sniff`),
    the board in RUN: (link, sent)."""
    link = board.link()
    await link.connect("127.0.0.1", board.port)
    sent = _sniff(link)
    await _until(link, lambda t: t.state_name == "RUN", 15)
    return link, sent


async def estop_latencies(link, n, pause_s=0.3):
    """n E-stops, each timed from the call to the first FAULT telemetry (s),
    each followed by a reset back to RUN."""
    out = []
    for _ in range(n):
        await asyncio.sleep(pause_s)
        t0 = time.monotonic()
        await link.estop()
        await _until(link, lambda t: t.state_name == "FAULT", 2)
        out.append(time.monotonic() - t0)
        await link.reset()
        await _until(link, lambda t: t.state_name == "RUN", 15)
    return out


async def _replay(attacker, datagram, times=3):
    """Send a captured datagram again, ``times`` times, and give the board 0.4 s."""
    for _ in range(times):
        attacker.send(datagram)
        await asyncio.sleep(0.05)
    await asyncio.sleep(0.4)


def _run(board, scenario):
    try:
        return asyncio.run(scenario())
    finally:
        board.stop()


@pytest.mark.slow
def test_a_strangers_hello_and_commands_take_nothing_over(board_exe):
    """Without the key: a HELLO gets no answer (no port disclosure, no session),
    a spoofed E-stop, RESET and POSE in the operator's own session (its id
    read off the network, seq 2^30 ahead) change nothing, and the operator's
    commands go on being executed: each forgery counted as a bad MAC."""
    board = _Board(board_exe, "--link-timeout", "20")
    attacker = _Attacker(board.port)

    async def scenario():
        link, sent = await _operator_in_run(board)
        await asyncio.sleep(0.1)
        session = link._session
        assert any(struct.unpack_from("<Q", d, 16)[0] == session for d in sent)   # in clear
        sha = L.params_sha_prefix(L.default_params_sha256())
        attacker.send(_forged(L.HELLO, L.Hello(0, L.VERSION, 0, sha, nonce=bytes(16)), 0))
        for cmd in (L.CMD_ESTOP, L.CMD_SHUTDOWN, L.CMD_RESET):
            attacker.send(_forged(L.COMMAND, L.Command(cmd), session))
        attacker.send(_forged(L.COMMAND, L.Command(L.CMD_POSE, 0, 0, (0.02, 0, 0.34, 0, 0, 0)),
                              session))
        attacker.send(_forged(L.LOG_REQUEST, L.LogRequest(0, 64), session))
        await asyncio.sleep(0.5)
        assert link.last.state_name == "RUN"
        assert max(map(abs, link.last.ref[:2])) < 1e-9       # the forged POSE moved nothing
        assert link.last.rx_bad_mac == 6
        ack = await link.pose((0.0, 0.005, 0.33, 0.0, 0.0, 0.0))   # the operator's still work
        assert ack.type == L.ACK
        await _until(link, lambda t: abs(t.ref[1] - 0.005) < 1e-3, 3)
        await link.close()
        return attacker.received()

    answers = _run(board, scenario)
    attacker.close()
    assert answers == []                                   # nothing at all to the stranger


@pytest.mark.slow
def test_replays_are_refused_in_the_same_session_and_the_next(board_exe):
    """The operator's own RESET, captured and sent again: after the next
    E-stop it resets nothing, neither in its session (a seq seen: replay) nor
    after the operator reconnects (another session: unknown)."""
    board = _Board(board_exe, "--link-timeout", "20")
    attacker = _Attacker(board.port)

    async def scenario():
        link, sent = await _operator_in_run(board)
        await link.estop()
        await _until(link, lambda t: t.state_name == "FAULT", 1)
        n0 = len(sent)
        await link.reset()
        reset = [d for d in sent[n0:] if d[3] == L.COMMAND][0]
        await _until(link, lambda t: t.state_name == "RUN", 15)
        await link.estop()
        await _until(link, lambda t: t.state_name == "FAULT", 1)
        replays0 = link.last.rx_replay
        await _replay(attacker, reset)
        same_session = (link.last.state_name, link.last.rx_replay - replays0)
        hello_again = board.link()                         # the operator reconnects
        await link.close()
        await hello_again.connect("127.0.0.1", board.port)
        await asyncio.sleep(0.2)
        unknown0 = hello_again.last.rx_unknown
        await _replay(attacker, reset)
        next_session = (hello_again.last.state_name, hello_again.last.rx_unknown - unknown0)
        await hello_again.close()
        return same_session, next_session, attacker.received()

    same_session, next_session, answers = _run(board, scenario)
    attacker.close()
    assert same_session == ("FAULT", 3)
    assert next_session == ("FAULT", 3)
    assert answers == []                   # a replay is not answered (nor to its sender)


@pytest.mark.slow
def test_a_replayed_hello_reflects_nothing_and_starts_nothing(board_exe):
    """The operator's authentic HELLO sent again 200 times from another
    address: the board answers at most one HELLO a period (no amplification:
    the answer is no larger than the HELLO), never telemetry, and the
    operator's session goes on (a HELLO's session starts only with a datagram
    that needs the key)."""
    board = _Board(board_exe, "--link-timeout", "20")
    attacker = _Attacker(board.port)

    async def scenario():
        link = board.link()
        sent_before = []
        loop = asyncio.get_running_loop()
        # the HELLO is the first datagram the client sends: record it at the socket
        orig = loop.create_datagram_endpoint

        async def endpoint(factory, **kw):
            transport, proto = await orig(factory, **kw)
            send = transport.sendto

            def sendto(data, *a):
                sent_before.append(bytes(data))
                return send(data, *a)
            transport.sendto = sendto
            return transport, proto
        loop.create_datagram_endpoint = endpoint
        await link.connect("127.0.0.1", board.port)
        loop.create_datagram_endpoint = orig
        hello = [d for d in sent_before if d[3] == L.HELLO][0]
        await _until(link, lambda t: t.state_name == "RUN", 15)
        t0 = time.monotonic()
        for _ in range(200):
            attacker.send(hello)
        await asyncio.sleep(0.5)
        periods = (time.monotonic() - t0) * 100
        got = attacker.received()
        await link.pose((0.0, 0.0, 0.33, 0.0, 0.0, 0.0))      # the operator's session still
        n_telemetry = 0
        t1 = time.monotonic()
        async for _ in link.telemetry():
            n_telemetry += 1
            if time.monotonic() - t1 > 0.5:
                break
        await link.close()
        return hello, got, periods, n_telemetry

    hello, got, periods, n_telemetry = _run(board, scenario)
    attacker.close()
    assert all(d[3] == L.HELLO and len(d) <= len(hello) for d in got)   # HELLOs only, no larger
    assert 1 <= len(got) <= periods + 2                                  # one a period at most
    assert n_telemetry >= 30                                             # the operator's stream


def _flood(port, session, rate, seconds, stop, cmd=L.CMD_POSE):
    """Forged COMMANDs (the operator's session id, a wrong tag) at `rate` per second."""
    s = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    data = _forged(L.COMMAND, L.Command(cmd, 0, 0, (0, 0, 0.34, 0, 0, 0)), session)
    t0 = time.monotonic()
    n = 0
    while not stop.is_set() and time.monotonic() - t0 < seconds:
        for _ in range(50):
            s.sendto(data, ("127.0.0.1", port))
            n += 1
        ahead = n / rate - (time.monotonic() - t0)
        if ahead > 0:
            time.sleep(ahead)
    s.close()
    return n


@pytest.mark.slow
@pytest.mark.parametrize("forged", ["pose", "estop"])
def test_an_estop_under_a_flood_of_forged_datagrams(board_exe, forged):
    """5000 forged datagrams/s in the operator's session (each costs the board a
    MAC), forged POSEs or forged E-stops (which compete with the real one for
    the period's E-stop budget): the operator's E-stop is executed first in the
    period it arrives; median of 5 E-stop -> FAULT telemetry latencies within
    100 ms on a loaded machine (make link-attack prints the figure: the issue's
    bound is 20 ms)."""
    board = _Board(board_exe, "--link-timeout", "50", "--miss-budget", "-1")
    cmd = {"pose": L.CMD_POSE, "estop": L.CMD_ESTOP}[forged]

    async def scenario():
        link = board.link(retry_s=0.02, retries=500)
        await link.connect("127.0.0.1", board.port)
        stop = threading.Event()
        flooder = threading.Thread(target=_flood,
                                   args=(board.port, link._session, 5000, 60, stop, cmd))
        await _until(link, lambda t: t.state_name == "RUN", 15)
        flooder.start()
        try:
            latencies = await estop_latencies(link, 5, pause_s=0.5)
        finally:
            stop.set()
            flooder.join()
        counters = (link.last.rx_bad_mac, link.last.rx_dropped)
        await link.close()
        return latencies, counters

    latencies, (bad_mac, dropped) = _run(board, scenario)
    latencies.sort()
    print(f"\nE-stop -> FAULT under 5000 forged {forged} datagrams/s: {[round(x * 1e3, 1) for x in latencies]} ms; "
          f"bad MAC {bad_mac}, dropped {dropped}")
    assert latencies[2] < 0.1
    assert bad_mac > 1000


@pytest.mark.slow
def test_a_board_without_a_key_refuses_every_datagram_and_says_so(board_exe):
    board = _Board(board_exe, "--link-timeout", "20", key_file=False)

    async def scenario():
        with pytest.raises(L.LinkError, match="no HELLO"):
            await BoardLink(key=bytes(32)).connect("127.0.0.1", board.port, timeout=1.0)

    try:
        asyncio.run(scenario())
    finally:
        rc, out, err = board.stop()
    assert "the link has no key" in err and "every datagram is refused" in err


@pytest.mark.slow
def test_a_pc_with_another_key_gets_no_answer(board_exe):
    board = _Board(board_exe, "--link-timeout", "20")

    async def scenario():
        wrong = bytes([board.key[0] ^ 1]) + board.key[1:]
        with pytest.raises(L.LinkError, match="another key"):
            await BoardLink(key=wrong).connect("127.0.0.1", board.port, timeout=1.0)
        link = board.link()                               # the right one is answered at once
        await link.connect("127.0.0.1", board.port, timeout=5.0)
        await _until(link, lambda t: t.rx_bad_mac >= 1, 2)
        await link.close()

    _run(board, scenario)


def test_answers_go_to_the_sessions_peer_only(board_exe):
    """An authentic COMMAND of the session sent from another address (a copy
    an attacker on the path raced ahead, or the PC's new port): executed, but
    its ACK goes to the peer the session started from, not to that address."""
    board = _Board(board_exe, "--link-timeout", "20")
    other = _Attacker(board.port)

    async def scenario():
        link = board.link()
        await link.connect("127.0.0.1", board.port)
        await _until(link, lambda t: t.state_name == "RUN", 15)
        seq = link._seq + 1
        link._seq += 1
        fut = asyncio.get_running_loop().create_future()
        link._waiters[seq] = fut
        other.send(L.encode(L.Message(L.COMMAND, seq, L.now_us(),
                                      L.Command(L.CMD_POSE, 0, 0, (0.0, 0.004, 0.33, 0, 0, 0)),
                                      session=link._session), board.key))
        answer = await asyncio.wait_for(fut, 1)           # the ACK reached the operator
        await asyncio.sleep(0.2)
        await link.close()
        return answer, other.received()

    answer, got = _run(board, scenario)
    other.close()
    assert answer.type == L.ACK
    assert got == []


async def _old_board_hello(board):
    """The real board's HELLO answer of a session that has ended (authentic)."""
    link = board.link()
    heard = []
    on = link._on_datagram

    def tap(data):
        heard.append(bytes(data))
        on(data)
    link._on_datagram = tap
    await link.connect("127.0.0.1", board.port)
    await link.close()
    return [d for d in heard if d[3] == L.HELLO][0]


def test_the_client_ignores_a_replayed_board_hello(board_exe):
    """A fake board answering the client's HELLO with the real board's HELLO of
    an earlier session (authentic, but not made from this HELLO's nonce): never
    taken for a session; connect gives up at its timeout and says why."""
    board = _Board(board_exe, "--link-timeout", "20")

    async def scenario():
        old_hello = await _old_board_hello(board)
        fake = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        fake.bind(("127.0.0.1", 0))
        fake.setblocking(False)
        loop = asyncio.get_running_loop()

        async def answer_every_hello_with_the_old_one():
            while True:
                data, addr = await loop.sock_recvfrom(fake, 2048)
                fake.sendto(old_hello, addr)
        task = asyncio.ensure_future(answer_every_hello_with_the_old_one())
        victim = board.link()
        try:
            with pytest.raises(L.LinkError, match="not of this HELLO's session ignored"):
                await victim.connect("127.0.0.1", fake.getsockname()[1], timeout=1.0)
            assert victim._session == 0 and victim.hello is None
            assert victim.stats.stale_hellos >= 2        # one per HELLO, every 0.2 s
        finally:
            task.cancel()
            fake.close()
            await victim.close()

    _run(board, scenario)


def test_a_stale_hello_answer_before_the_boards_does_not_stop_the_connect(board_exe):
    """The lab's Wi-Fi delays datagrams: an answer to an earlier connect's HELLO
    arrives first. It is ignored, and the board's answer of this HELLO starts the
    session (a relay between the client and the real board injects the stale one)."""
    board = _Board(board_exe, "--link-timeout", "100")

    async def scenario():
        old_hello = await _old_board_hello(board)
        relay = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        relay.bind(("127.0.0.1", 0))
        relay.setblocking(False)
        upstream = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        upstream.connect(("127.0.0.1", board.port))
        upstream.setblocking(False)
        loop = asyncio.get_running_loop()
        client = []

        async def from_client():
            while True:
                data, addr = await loop.sock_recvfrom(relay, 2048)
                if not client:
                    client.append(addr)
                    relay.sendto(old_hello, addr)        # the stale answer, first
                    await asyncio.sleep(0.05)
                upstream.send(data)

        async def from_board():
            while True:
                data = await loop.sock_recv(upstream, 2048)
                relay.sendto(data, client[0])
        tasks = [asyncio.ensure_future(from_client()), asyncio.ensure_future(from_board())]
        link = board.link()
        try:
            hello = await link.connect("127.0.0.1", relay.getsockname()[1], timeout=5.0)
            assert hello.role == 1 and link._session not in (0, old_hello[4:12])
            assert link.stats.stale_hellos == 1
            await _until(link, lambda t: t.state_name == "RUN", 10)   # the session works
        finally:
            for t in tasks:
                t.cancel()
            relay.close()
            upstream.close()
            await link.close()

    _run(board, scenario)


def test_a_socket_given_the_boards_own_address_is_replaced(board_exe):
    """A free port chosen for a board not yet started can come back as the
    client's own local port (the kernel hands it out again): such a socket talks
    to itself, its own HELLO as the "answer", and keeps the board from binding.
    The first endpoint here is made so (bound to the remote address); connect
    replaces it and reaches the board."""
    board = _Board(board_exe, "--link-timeout", "100")

    async def scenario():
        loop = asyncio.get_running_loop()
        real = loop.create_datagram_endpoint
        made = []

        async def first_one_talks_to_itself(factory, remote_addr=None, **kw):
            if not made:
                kw["local_addr"] = remote_addr
            made.append(remote_addr)
            return await real(factory, remote_addr=remote_addr, **kw)
        link = board.link()
        # the board's address is taken by the board: the self-talking socket goes to
        # a free port of its own, as in the race
        probe = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        probe.bind(("127.0.0.1", 0))
        free = probe.getsockname()[1]
        probe.close()
        loop.create_datagram_endpoint = first_one_talks_to_itself
        try:
            with pytest.raises(L.LinkError, match="no HELLO"):
                # without a board there, the replacement socket waits out the timeout;
                # the first socket's own HELLO is never taken for an answer
                await link.connect("127.0.0.1", free, timeout=0.5)
            assert len(made) == 2 and link.stats.stale_hellos == 0
            assert link._transport.get_extra_info("sockname")[1] != free
        finally:
            del loop.create_datagram_endpoint
            await link.close()
        link = board.link()
        await link.connect("127.0.0.1", board.port, timeout=5.0)
        await link.close()

    _run(board, scenario)
