"""The HMI without a browser: the SIL board's source (the host build of
stewart_board --io sim over the link, as ``runtime_py hmi --sil`` runs it) and
its commands, the server's routes and WebSocket (Starlette's test client), the
vendored files."""
from __future__ import annotations

import asyncio
import hashlib
import json
import re
from pathlib import Path

import numpy as np
import pytest

from runtime_py.pc.hmi.source import pose_problem, sil_board_source, workspace_limits
from conftest import FUNCTIONAL_S

STATIC = Path(__file__).resolve().parent.parent / "runtime_py" / "pc" / "hmi" / "static"


def _sil(params):
    """The source of ``runtime_py hmi --sil``, its board's link timeout the
    functional bound (FUNCTIONAL_S) rather than the board's 0.2 s: a loaded
    machine's stalled heartbeat is not what these tests check
    (test_link_source_on_the_sil_board runs the board's own timeout)."""
    return sil_board_source(params, timeout_periods=round(FUNCTIONAL_S / params.sample_time))


def on_the_sil_board(params, body):
    """``await body(src, it)`` on a SIL board started for it (``it``: its
    telemetry from then on), the board ended after; body's result."""
    src = _sil(params)

    async def run():
        await src.start()
        try:
            it = src.telemetry().__aiter__()
            await next_until(it, lambda m: m["state"] == "RUN", 15)    # homed, then RUN
            return await body(src, it)
        finally:
            await src.close()
    return asyncio.run(run())


async def next_until(it, pred, timeout):
    """The first telemetry dict that ``pred`` accepts within ``timeout`` s, and its delay."""
    loop = asyncio.get_running_loop()
    t0 = loop.time()
    while True:
        msg = await asyncio.wait_for(it.__anext__(), max(0.01, t0 + timeout - loop.time()))
        if pred(msg):
            return msg, loop.time() - t0


async def periods(it, n: int) -> list[dict]:
    """The telemetry of the board's next ``n`` periods (by its period count: a
    loaded machine's slower periods take longer, never fewer)."""
    first = await asyncio.wait_for(it.__anext__(), FUNCTIONAL_S)
    out = [first]
    while out[-1]["period"] < first["period"] + n:
        out.append(await asyncio.wait_for(it.__anext__(), FUNCTIONAL_S))
    return out


async def until_mode(src, it, mode: int, timeout: float) -> None:
    """Telemetry read until the board's reference mode (0 setpoint, 1 scenario)
    is ``mode``, within ``timeout`` s."""
    await next_until(it, lambda m: src.link.last.mode == mode, timeout)


def read_log(text: str, tmp_path: Path) -> dict:
    from runtime_py.report.timeseries import read_timeseries
    path = tmp_path / "log.csv"
    path.write_text(text)
    return read_timeseries(path)


def test_vendored_files_match_vendor_md():
    text = (STATIC / "vendor" / "VENDOR.md").read_text()
    rows = re.findall(r"^\| `([^`]+)` \|.*\| ([0-9a-f]{64}) \|$", text, re.M)
    assert {name for name, _ in rows} == {p.name for p in (STATIC / "vendor").iterdir()
                                         if p.name != "VENDOR.md"}
    for name, digest in rows:
        assert hashlib.sha256((STATIC / "vendor" / name).read_bytes()).hexdigest() == digest, name
    html = (STATIC / "index.html").read_text()
    assert "http://" not in html and "https://" not in html      # nothing from a CDN


def test_workspace_limits_contain_home_and_are_reachable(params):
    lim = workspace_limits(params)
    for axis, (lo, hi) in enumerate(lim):
        assert lo < params.home_pose[axis] < hi
        for v in (lo, hi):
            q = np.array(params.home_pose, float)
            q[axis] = v
            assert pose_problem(params, q) is None
            if abs(v - params.home_pose[axis]) < (0.5 if axis < 3 else 1.2) - 1e-9:
                q[axis] = v + (0.002 if v == hi else -0.002)     # a leg limit, not the cap
                assert pose_problem(params, q) is not None


def test_pose_command_is_tracked(params, host_build, tmp_path):
    """A pose: the reference goes there, the estimate and the SIL plant's true
    pose (the board's log, over the link) reach it within 3 mm and 0.01 rad:
    their mean over 4 s, 3 s after the command. Held still, the platform sways
    by up to ~3 mm over seconds (the sensor noise through the EKF), so the mean
    depends on where the command lands in the noise: over 2 s, 3.4 mm off for
    a command at period 2 of RUN (a loaded machine's), 1.7 mm at period 21 (an
    idle one's); over 4 s, 1.7 and 0.6 mm."""
    target = [0.02, -0.01, 0.36, 0.03, 0.0, -0.05]

    async def body(src, it):
        assert await src.send_command({"type": "pose", "q": target}) == {"ok": True, "reason": ""}
        msgs = await periods(it, 700)                     # 7 s of the board's periods
        return msgs, await src.log_csv()
    msgs, text = on_the_sil_board(params, body)
    assert all(m["state"] == "RUN" for m in msgs)
    assert msgs[-1]["q_des"] == pytest.approx(target, abs=1e-6)
    estimate = np.mean([m["q_hat"] for m in msgs[-400:]], axis=0)      # the last 4 s
    truth = read_log(text, tmp_path)["xi"][-400:, :6].mean(axis=0)
    for q in (estimate, truth):
        assert np.abs(q[:3] - target[:3]).max() < 3e-3, q
        assert np.abs(q[3:] - target[3:]).max() < 0.01, q


def test_estop_faults_at_once_and_reset_needs_fault(params, host_build):
    """Reset is refused outside FAULT; E-stop: FAULT within the functional
    bound, the outputs zero from that sample on, a pose refused until a reset,
    which leaves FAULT (IDLE, then homing)."""
    async def body(src, it):
        refused = await src.send_command({"type": "reset"})
        assert not refused["ok"] and "RUN" in refused["reason"], refused
        assert (await src.send_command({"type": "home"}))["ok"]
        await periods(it, 20)
        assert (await src.send_command({"type": "estop"}))["ok"]
        first, _ = await next_until(it, lambda m: m["state"] == "FAULT", FUNCTIONAL_S)
        faulted = [first] + await periods(it, 10)
        refused = await src.send_command({"type": "pose", "q": list(src.home)})
        reset = await src.send_command({"type": "reset"})
        after, _ = await next_until(it, lambda m: m["state"] != "FAULT", FUNCTIONAL_S)
        return faulted, refused, reset, after
    faulted, refused, reset, after = on_the_sil_board(params, body)
    assert faulted[0]["fault"] == "estop"
    for msg in faulted:                                  # latched, the outputs off
        assert msg["state"] == "FAULT" and msg["fault"] == "estop"
        assert not any(msg["F"]) and msg["duty"] is None
    assert not refused["ok"] and "reset" in refused["reason"], refused
    assert reset == {"ok": True, "reason": ""}
    assert after["state"] in ("IDLE", "HOMING") and after["fault"] is None, after


def test_stop_brings_the_reference_to_rest(params, host_build):
    """Stop during a scenario: the board stays in RUN, the scenario ends (the
    setpoint mode) and the reference comes to rest where it was (docs/link.md)."""
    async def body(src, it):
        assert (await src.send_command({"type": "scenario", "name": "dancing"}))["ok"]
        await until_mode(src, it, 1, 10)
        playing = await periods(it, 100)
        assert (await src.send_command({"type": "stop"}))["ok"]
        await until_mode(src, it, 0, FUNCTIONAL_S)
        await periods(it, 250)                           # the reference's filter settles
        return playing, await periods(it, 50)
    playing, stopped = on_the_sil_board(params, body)
    moving = np.ptp([m["q_des"] for m in playing], axis=0)
    assert moving.max() > 0.01, moving                   # "dancing" moved the reference
    assert all(m["state"] == "RUN" for m in stopped)
    at_rest = np.ptp([m["q_des"] for m in stopped], axis=0)
    assert at_rest.max() < 1e-4, at_rest


def test_upload_and_run_a_trajectory(params, host_build):
    """A CSV uploaded and played (after a move to its start): the reference
    ends at rest at its last pose, still in RUN; a bad CSV is refused."""
    rows = ["t,x,y,z,phi,theta,psi"] + [f"{t:.2f},0,0,{0.32 + 0.02 * t:.4f},0,0,0"
                                        for t in np.arange(0, 1.01, 0.1)]

    async def body(src, it):
        reply = await src.send_command({"type": "upload", "name": "ramp.csv", "csv": "\n".join(rows)})
        assert reply["ok"], reply
        assert (await src.send_command({"type": "scenario", "name": "uploaded"}))["ok"]
        await until_mode(src, it, 1, 20)                 # playing
        await until_mode(src, it, 0, 10)                 # played
        after = await periods(it, 20)
        bad = await src.send_command({"type": "upload", "name": "x.csv", "csv": "t,x\n0,zero\n"})
        return after, bad
    after, bad = on_the_sil_board(params, body)
    for msg in after:
        assert msg["state"] == "RUN"
        assert msg["q_des"] == pytest.approx([0, 0, 0.34, 0, 0, 0], abs=1e-9)
    assert not bad["ok"] and bad["reason"].startswith("upload: "), bad


def test_log_csv_reads_back(params, host_build, tmp_path):
    """The log download (the board's own log, over the link) and the telemetry
    received both read back as timeseries.csv (what animate and replay read)."""
    async def body(src, it):
        await src.send_command({"type": "home"})
        await periods(it, 30)
        return await src.log_csv(), src.telemetry_csv()
    text, received_text = on_the_sil_board(params, body)
    log = read_log(text, tmp_path)
    assert log["provenance"]["program"] == "stewart_board" and log["t"].size >= 30
    assert np.all(np.diff(log["t"]) > 0) and np.isfinite(log["xi"]).all()
    received = read_log(received_text, tmp_path)
    assert received["provenance"]["source"] == "hmi-link" and received["t"].size >= 30


BASE = "http://127.0.0.1:8712"         # the TestClient's server (its Host and port)
TOKEN = "the-launch-token"
COOKIE = "stewart_hmi_token_8712"
#: every route that reveals or changes state, and the assets
ROUTES = ["/", "/api/info", "/log.csv", "/static/app.js", "/static/vendor/uPlot.iife.min.js"]


class RecordingSource:
    """A source that records the commands reaching it (the server's guard is
    judged by what arrives here) and streams a telemetry dict every 10 ms."""

    def __init__(self):
        self.info = {"type": "info", "source": "recording"}
        self.commands = []

    async def start(self):
        pass

    async def close(self):
        pass

    async def telemetry(self):
        while True:
            await asyncio.sleep(0.01)
            yield {"type": "telemetry", "t": 0.0}

    async def send_command(self, command):
        self.commands.append(command)
        return {"ok": True, "reason": ""}

    def log_csv(self):
        return "t\n0\n"


def _client(source, token=TOKEN):
    """A TestClient of the app (launch token TOKEN) at BASE, holding ``token``'s cookie."""
    pytest.importorskip("httpx")
    from starlette.testclient import TestClient
    from runtime_py.pc.hmi.server import build_app
    client = TestClient(build_app(source, TOKEN), base_url=BASE)
    if token is not None:
        client.cookies.set(COOKIE, token)
    return client


def _ws_refusal(client, headers=None) -> tuple[int, str]:
    """(status, reason) of a refused WebSocket upgrade at /ws; fails if accepted."""
    from starlette.testclient import WebSocketDenialResponse
    try:
        with client.websocket_connect(BASE.replace("http", "ws") + "/ws", headers=headers or {}):
            pass
    except WebSocketDenialResponse as exc:
        return exc.status_code, exc.content.decode()
    pytest.fail("the WebSocket was accepted")


def _post(client, body=b'{"type": "estop"}', content_type="application/json", **headers):
    return client.post("/api/command", content=body,
                       headers={"content-type": content_type, **headers})


def test_the_launch_url_sets_an_http_only_strict_cookie():
    """The launch URL's token becomes a cookie (HttpOnly: no script reads it;
    SameSite=Strict; named with the port) and the page is the redirect's target."""
    with _client(RecordingSource(), token=None) as client:
        first = client.get(f"/?token={TOKEN}", follow_redirects=False)
        assert first.status_code == 303 and first.headers["location"] == "/"
        cookie = [p.strip() for p in first.headers["set-cookie"].split(";")]
        assert cookie[0] == f"{COOKIE}={TOKEN}" and "HttpOnly" in cookie \
            and "SameSite=Strict" in cookie and "Path=/" in cookie
        page = client.get(f"/?token={TOKEN}")                     # followed, with the cookie
        assert page.status_code == 200 and "three.bundle.min.js" in page.text


def test_server_routes_and_websocket(params, host_build):
    """On the SIL board, with the cookie: every route, the WebSocket (info,
    telemetry, a command's reply), the board's log and a same-origin JSON POST
    (an E-stop: the board in FAULT) work."""
    import time
    src = _sil(params)
    with _client(src) as client:
        assert "three.bundle.min.js" in client.get("/").text
        assert client.get("/static/vendor/uPlot.iife.min.js").status_code == 200
        assert client.get("/api/info").json()["type"] == "info"
        with client.websocket_connect(BASE.replace("http", "ws") + "/ws",
                                      headers={"origin": BASE}) as ws:
            assert json.loads(ws.receive_text())["type"] == "info"
            ws.send_text(json.dumps({"type": "home", "id": 7}))
            seen = set()
            for _ in range(200):
                msg = json.loads(ws.receive_text())
                seen.add(msg["type"])
                if msg["type"] == "reply":
                    assert msg["id"] == 7 and msg["ok"]
                if {"reply", "telemetry"} <= seen:
                    break
            assert {"reply", "telemetry"} <= seen
            ws.send_text("[1, 2]")                     # not a command: refused, still serving
            while (msg := json.loads(ws.receive_text()))["type"] != "reply":
                pass
            assert not msg["ok"] and "JSON object" in msg["reason"]
        assert client.get("/log.csv").text.startswith("# stewart-codegen provenance:")
        reply = _post(client, b'{"type": "estop"}', origin=BASE)
        assert reply.status_code == 200 and reply.json()["ok"], reply.text
        deadline = time.monotonic() + FUNCTIONAL_S
        while src.link.last.state_name != "FAULT" and time.monotonic() < deadline:
            time.sleep(0.01)
        assert src.link.last.state_name == "FAULT"
    assert src.proc is None                                   # the SIL board ended with the server


def test_a_missing_or_wrong_token_is_refused_everywhere():
    src = RecordingSource()
    for token in (None, "the-launch-tokeN", ""):
        with _client(src, token=token) as client:
            for path in ROUTES:
                r = client.get(path)
                assert r.status_code == 403 and "token" in r.text, (token, path)
                assert r.text.count("\n") == 1
                assert client.get(f"{path}?token=wrong").status_code == 403
            assert _post(client).status_code == 403
            status, reason = _ws_refusal(client)
            assert status == 403 and "token" in reason
    assert src.commands == []
    with _client(src) as client:                         # the right one: every route answers
        assert all(client.get(path).status_code == 200 for path in ROUTES)


def test_a_rebinding_host_is_refused_on_every_route_and_the_websocket():
    """A page of rebind.attacker.example whose name now resolves to 127.0.0.1:
    its requests carry that Host (and, had it the token, the cookie)."""
    src = RecordingSource()
    hosts = ["rebind.attacker.example", "rebind.attacker.example:8712", "127.0.0.1:9999",
             "127.0.0.1.nip.io:8712", "localhost", ""]
    with _client(src) as client:
        for host in hosts:
            for path in ROUTES:
                r = client.get(path, headers={"host": host})
                assert r.status_code == 421 and "Host" in r.text, (host, path)
            assert _post(client, host=host).status_code == 421
            status, reason = _ws_refusal(client, headers={"host": host})
            assert status == 421 and "Host" in reason
        for host in ("127.0.0.1:8712", "localhost:8712", "[::1]:8712"):      # its own names
            assert client.get("/api/info", headers={"host": host}).status_code == 200
    assert src.commands == []


def test_cross_origin_websocket_and_post_are_refused():
    """A page of another port on this host (same site: the cookie goes with it),
    another site and a sandboxed frame ("null"): no command reaches the source."""
    src = RecordingSource()
    with _client(src) as client:
        for origin in ("http://127.0.0.1:9999", "http://localhost:8712", "https://127.0.0.1:8712",
                       "http://attacker.example", "null"):
            status, reason = _ws_refusal(client, headers={"origin": origin})
            assert status == 403 and "Origin" in reason, origin
            for body in (b'{"type": "estop"}', b'{"type": "reset"}'):
                r = _post(client, body, origin=origin)
                assert r.status_code == 403 and "Origin" in r.text
        assert src.commands == []
        assert _post(client, origin=BASE).status_code == 200        # its own origin
        with client.websocket_connect(BASE.replace("http", "ws") + "/ws",
                                      headers={"origin": BASE}) as ws:
            assert json.loads(ws.receive_text())["source"] == "recording"
    assert src.commands == [{"type": "estop"}]


def test_a_simple_cross_site_post_changes_nothing():
    """The no-cors "simple" requests a page may send anywhere (text/plain, a
    form) are refused before the body is parsed, even with the cookie."""
    src = RecordingSource()
    with _client(src) as client:
        for kind in ("text/plain", "text/plain;charset=UTF-8", "application/x-www-form-urlencoded",
                     "multipart/form-data; boundary=x", ""):
            for body in (b'{"type": "estop"}', b'{"type": "reset"}'):
                r = _post(client, body, content_type=kind)
                assert r.status_code == 415 and "application/json" in r.text, kind
        r = _post(client, b"{not json", origin=BASE)
        assert r.status_code == 400 and "JSON" in r.text
    assert src.commands == []


def _raw_post(url: str, headers: str, body: bytes, wait_s: float) -> tuple[bytes, float]:
    """A POST over a plain socket: the headers and the first ``body`` bytes only
    (the rest never sent); the response's first bytes and their delay (s)."""
    import socket
    import time
    host, port = url.removeprefix("http://").split(":")
    with socket.create_connection((host, int(port)), timeout=wait_s) as sock:
        t0 = time.monotonic()
        sock.sendall(f"POST /api/command HTTP/1.1\r\nHost: {host}:{port}\r\n{headers}\r\n".encode()
                     + body)
        reply = b""
        try:
            while b"\r\n\r\n" not in reply:
                reply += sock.recv(4096)
            dt = time.monotonic() - t0
            head, _, rest = reply.partition(b"\r\n\r\n")
            length = int(re.search(rb"content-length: (\d+)", head, re.I).group(1))
            while len(rest) < length:
                rest += sock.recv(4096)
            return head + b"\r\n\r\n" + rest, dt
        except socket.timeout:
            return reply, time.monotonic() - t0


def test_an_oversized_body_is_refused_without_reading_it():
    """64 MiB announced, 1 KiB sent: 413 at once (the server waits for no more);
    a chunked body past 1 MiB: 413; neither reaches the source."""
    from runtime_py.pc.hmi.server import JSON_MAX_BYTES, ServerThread
    src = RecordingSource()
    with ServerThread(src) as server:
        cookie = f"Cookie: stewart_hmi_token_{server.url.rsplit(':', 1)[1]}={server.token}\r\n"
        kind = "Content-Type: application/json\r\n"
        for length in (64 << 20, JSON_MAX_BYTES + 1):
            reply, dt = _raw_post(server.url, f"{cookie}{kind}Content-Length: {length}\r\n",
                                  b'{"type": "estop", "pad": "' + b"x" * 1024, wait_s=5.0)
            assert reply.startswith(b"HTTP/1.1 413"), (length, reply[:80], dt)
            assert b"at most" in reply
        reply, _ = _raw_post(server.url, f"{cookie}{kind}Content-Length: 20\r\n",
                             b'{"type": "estop"}   ', wait_s=5.0)       # the limit's control
        assert reply.startswith(b"HTTP/1.1 200"), reply[:80]
        chunk = b"x" * (256 << 10)
        chunked = b"".join(b"%x\r\n%s\r\n" % (len(chunk), chunk) for _ in range(5)) + b"0\r\n\r\n"
        reply, _ = _raw_post(server.url, f"{cookie}{kind}Transfer-Encoding: chunked\r\n",
                             chunked, wait_s=5.0)
        assert reply.startswith(b"HTTP/1.1 413"), reply[:80]
    assert src.commands == [{"type": "estop"}]


def _trajectory_csv(span_s: float, rows: int) -> str:
    t = np.linspace(0.0, span_s, rows)
    return "t,x,y,z,phi,theta,psi\n" + "\n".join(f"{v:.6f},0,0,0.33,0,0,0" for v in t) + "\n"


def test_an_oversized_websocket_message_is_refused():
    """A WebSocket message past WS_MAX_BYTES (an upload's CSV and its JSON): the
    connection is closed (1009, too big) without a command; the server serves on."""
    pytest.importorskip("websockets")
    from websockets.exceptions import ConnectionClosed
    from websockets.sync.client import connect
    from runtime_py.pc.hmi.server import WS_MAX_BYTES, ServerThread
    src = RecordingSource()
    with ServerThread(src) as server:
        cookie = f"stewart_hmi_token_{server.url.rsplit(':', 1)[1]}={server.token}"
        url = server.url.replace("http", "ws") + "/ws"
        with connect(url, origin=server.url, additional_headers={"Cookie": cookie},
                     max_size=None) as ws:
            json.loads(ws.recv(timeout=10))
            ws.send(json.dumps({"type": "upload", "csv": "x" * WS_MAX_BYTES}))
            with pytest.raises(ConnectionClosed) as closed:
                for _ in range(300):                       # 3 s of telemetry at most
                    ws.recv(timeout=10)
        assert closed.value.rcvd is not None and closed.value.rcvd.code == 1009
        with connect(url, origin=server.url, additional_headers={"Cookie": cookie}) as ws:
            assert json.loads(ws.recv(timeout=10))["source"] == "recording"
            ws.send(json.dumps({"type": "home", "id": 2}))
            while json.loads(ws.recv(timeout=10))["type"] != "reply":
                pass
    assert src.commands == [{"type": "home", "id": 2}]


def test_upload_limits_are_checked_before_the_spline(params, monkeypatch):
    """Too many rows, too long a span, too many bytes: refused with the limit
    named, and the spline and resampling (scenarios.load) never run; at the
    limits the CSV loads."""
    from runtime_py.sim import scenarios
    from runtime_py.pc.hmi import source as hmi_source
    real_load, loaded = scenarios.load, []

    def load(*a, **k):
        loaded.append(a[0])
        return real_load(*a, **k)
    monkeypatch.setattr(scenarios, "load", load)
    too_big = {"rows": _trajectory_csv(10.0, hmi_source.UPLOAD_MAX_ROWS + 1),
               "span": _trajectory_csv(hmi_source.UPLOAD_MAX_SPAN_S + 0.01, 2),
               "300 s span": _trajectory_csv(300.0, 2),
               "rows, no header": _trajectory_csv(10.0, hmi_source.UPLOAD_MAX_ROWS + 1)
               .split("\n", 1)[1],
               "bytes": _trajectory_csv(1.0, 2) + " " * hmi_source.UPLOAD_MAX_BYTES}
    for what, text in too_big.items():
        with pytest.raises(ValueError, match="at most") as exc:
            hmi_source.load_upload(params, 0.01, "big.csv", text)
        assert "\n" not in str(exc.value), what
    assert loaded == []
    for text in (_trajectory_csv(10.0, hmi_source.UPLOAD_MAX_ROWS),
                 _trajectory_csv(hmi_source.UPLOAD_MAX_SPAN_S, 2)):
        ref, rows = hmi_source.load_upload(params, 0.01, "ok.csv", text)
        assert ref.t[-1] == pytest.approx(rows[-1, 0])
    assert len(loaded) == 2


@pytest.mark.slow
def test_the_csv_check_leaves_the_event_loop_responsive(params, host_build, monkeypatch):
    """On the SIL board, an upload whose check takes twice the functional bound
    (a blocking spline, slowed here): while it runs, /api/info answers within
    the bound and the board's telemetry keeps coming; then the upload's reply
    (the board took it). (On the event loop /api/info waited the whole check.)
    A 300 s span and 5000 rows: refused within the bound (before the spline)."""
    import threading
    import time
    import urllib.request
    pytest.importorskip("websockets")
    from websockets.sync.client import connect
    from runtime_py.sim import scenarios
    from runtime_py.pc.hmi.server import ServerThread
    real_load, started = scenarios.load, threading.Event()

    def slow_load(*a, **k):
        started.set()
        time.sleep(2 * FUNCTIONAL_S)                      # holds its thread, as the spline does
        return real_load(*a, **k)
    monkeypatch.setattr(scenarios, "load", slow_load)
    src = _sil(params)
    with ServerThread(src) as server:
        port = server.url.rsplit(":", 1)[1]
        cookie = f"stewart_hmi_token_{port}={server.token}"
        with connect(server.url.replace("http", "ws") + "/ws", origin=server.url,
                     additional_headers={"Cookie": cookie}) as ws:
            json.loads(ws.recv(timeout=10))
            ws.send(json.dumps({"type": "upload", "name": "slow.csv", "id": 1,
                                "csv": _trajectory_csv(2.0, 21)}))
            assert started.wait(10)
            t0 = time.monotonic()
            req = urllib.request.Request(server.url + "/api/info", headers={"Cookie": cookie})
            with urllib.request.urlopen(req, timeout=10) as r:
                assert json.load(r)["type"] == "info"
            answered = time.monotonic() - t0
            seqs, reply = [], None
            while reply is None:
                msg = json.loads(ws.recv(timeout=10))
                if msg["type"] == "telemetry":
                    seqs.append(msg["seq"])
                elif msg["type"] == "reply":
                    reply = msg
            waited = time.monotonic() - t0
            for n, csv in enumerate((_trajectory_csv(300.0, 2), _trajectory_csv(10.0, 5000)), 10):
                t1 = time.monotonic()                    # refused before the spline: at once
                ws.send(json.dumps({"type": "upload", "name": "big.csv", "id": n, "csv": csv}))
                while (msg := json.loads(ws.recv(timeout=10)))["type"] != "reply":
                    pass
                assert msg["id"] == n and not msg["ok"] and "at most" in msg["reason"], msg
                assert time.monotonic() - t1 < FUNCTIONAL_S
    print(f"/api/info answered in {answered * 1e3:.0f} ms during a {waited:.2f} s CSV check")
    assert answered < FUNCTIONAL_S, answered
    assert reply["ok"] and reply["id"] == 1 and "chunks" in reply["reason"], reply
    assert waited > FUNCTIONAL_S and len(seqs) > 0.5 * waited / params.sample_time, \
        (waited, len(seqs))


def test_upload_over_the_link_source_is_checked_in_a_thread(params, monkeypatch):
    """LinkSource's upload check runs in a worker thread too (the board's link
    heartbeats go on): load_upload is called off the event loop's thread."""
    import threading
    from runtime_py.pc.hmi import source as hmi_source
    threads = []

    def check(*a, **k):
        threads.append(threading.get_ident())
        raise ValueError("checked")
    monkeypatch.setattr(hmi_source, "load_upload", check)
    src = hmi_source.LinkSource(params, "127.0.0.1", 9)
    src.link = object()                                # connected, as far as send_command sees

    async def run():
        reply = await src.send_command({"type": "upload", "csv": "t\n"})
        return reply, threading.get_ident()
    reply, loop_thread = asyncio.run(run())
    assert reply == {"ok": False, "reason": "upload: checked"}
    assert threads and threads[0] != loop_thread


def test_hmi_bind_every_interface_is_refused(capsys):
    from runtime_py.cli.main import main
    assert main(["hmi", "--bind", "0.0.0.0", "--no-browser"]) == 2        # before any board
    err = capsys.readouterr().err.strip()
    assert err.count("\n") == 0 and "--bind 0.0.0.0" in err


def test_hmi_bind_elsewhere_warns_and_a_foreign_host_is_refused(capsys, host_build):
    """--bind to an address not of this machine: the warning line, then exit 1
    with one line (nothing to listen on: the SIL board is never started); and a
    server bound to another address answers only to that name."""
    from runtime_py.cli.main import main
    assert main(["hmi", "--bind", "192.0.2.10", "--port", "0", "--no-browser"]) == 1
    err = [ln for ln in capsys.readouterr().err.splitlines() if "ParameterWarning" not in ln
           and "platform.inertia" not in ln]
    assert len(err) == 2 and err[0].startswith("warning: --bind 192.0.2.10") \
        and "token" in err[0] and err[1].startswith("error: the HMI cannot listen on 192.0.2.10")
    from starlette.testclient import TestClient
    from runtime_py.pc.hmi.server import build_app
    src = RecordingSource()
    with TestClient(build_app(src, TOKEN, bind="192.0.2.10"), base_url="http://192.0.2.10:8712") \
            as client:
        client.cookies.set(COOKIE, TOKEN)
        assert client.get("/api/info").status_code == 200
        assert client.get("/api/info", headers={"host": "127.0.0.1:8712"}).status_code == 421


@pytest.mark.slow
def test_hmi_prints_the_token_url_that_opens_the_page(tmp_path, host_build):
    """``runtime_py hmi --port 0`` (the SIL board): the printed URL (its port,
    its token) opens the page; the same URL without the token is refused;
    Ctrl-C ends it with exit code 0."""
    import http.cookiejar
    import os
    import re
    import signal
    import subprocess
    import sys
    import urllib.error
    import urllib.request
    env = {**os.environ, "PYTHONWARNINGS": "ignore"}
    proc = subprocess.Popen([sys.executable, "-m", "runtime_py", "hmi", "--port", "0",
                             "--no-browser"], stdout=subprocess.PIPE, stderr=subprocess.PIPE,
                            text=True, env=env)
    try:
        line = proc.stdout.readline()
        m = re.match(r"HMI on (http://127\.0\.0\.1:(\d+)/)\?token=([\w-]{40,}) ", line)
        assert m, line
        base, token = m.group(1), m.group(3)
        opener = urllib.request.build_opener(
            urllib.request.HTTPCookieProcessor(http.cookiejar.CookieJar()))
        for _ in range(100):
            try:
                with opener.open(f"{base}?token={token}", timeout=5) as r:
                    assert r.url == base and b"three.bundle.min.js" in r.read()
                break
            except ConnectionError:
                import time
                time.sleep(0.1)
        with opener.open(base + "api/info", timeout=5) as r:          # the cookie alone
            info = json.load(r)
            assert info["type"] == "info" and info["source"].startswith("SIL board"), info
        with pytest.raises(urllib.error.HTTPError) as exc:
            urllib.request.urlopen(base + "api/info", timeout=5)
        assert exc.value.code == 403
    finally:
        proc.send_signal(signal.SIGINT)
        out, err = proc.communicate(timeout=20)
    assert proc.returncode == 0, err


def test_board_option_needs_host_and_port(capsys):
    from runtime_py.cli.main import main
    assert main(["hmi", "--board", "192.168.1.20", "--no-browser"]) == 2
    assert "HOST:PORT" in capsys.readouterr().err


def test_link_source_without_a_board_fails_to_start(params):
    from runtime_py.pc.hmi.source import LinkSource, _free_udp_port
    from runtime_py.pc.link.codec import LinkError
    src = LinkSource(params, "127.0.0.1", _free_udp_port(), connect_timeout=0.5, key=bytes(32))
    with pytest.raises(LinkError, match="no HELLO"):
        asyncio.run(src.start())
    assert "no HELLO" in src.start_error


def test_link_source_without_a_key_file_says_so(params, tmp_path, monkeypatch):
    from runtime_py.pc.hmi.source import link_source
    monkeypatch.setenv("XDG_CONFIG_HOME", str(tmp_path))
    with pytest.raises(RuntimeError, match="needs the board's link key: key file .*link.key"):
        link_source(params, "127.0.0.1:5600")


def test_link_source_on_the_sil_board(params, host_build):
    """stewart_board --io sim --link on loopback through LinkSource: telemetry
    as the page's dicts, a pose reached by the estimate within 3 mm, E-stop to
    FAULT within 100 ms, the log, the SIL board ended on close."""
    from runtime_py.pc.hmi.source import LinkSource
    from runtime_py.report.timeseries import read_timeseries
    src = LinkSource.sil(params, host_build / "board" / "stewart_board")

    async def next_until(it, pred, timeout):
        loop = asyncio.get_running_loop()
        t0 = loop.time()
        while True:
            msg = await asyncio.wait_for(it.__anext__(), max(0.01, t0 + timeout - loop.time()))
            if pred(msg):
                return msg, loop.time() - t0

    async def run():
        await src.start()
        try:
            assert src.hello.role == 1 and src.hello.timeout_periods == 20
            it = src.telemetry().__aiter__()
            msg, _ = await next_until(it, lambda m: m["state"] == "RUN", 15)
            assert msg["type"] == "telemetry" and msg["q"] is None and len(msg["q_hat"]) == 6
            assert msg["link"]["kind"].startswith("udp") and 0 <= msg["link"]["loss"] <= 1
            json.dumps(msg)
            bad = await src.send_command({"type": "pose", "q": [0, 0, 0.9, 0, 0, 0]})
            assert not bad["ok"] and "workspace" in bad["reason"]
            assert not (await src.send_command({"type": "upload", "csv": ""}))["ok"]
            target = [0.01, -0.01, 0.34, 0.02, 0.0, 0.03]
            reply = await src.send_command({"type": "pose", "q": target})
            assert reply == {"ok": True, "reason": ""}
            t_pose = asyncio.get_running_loop().time()
            while asyncio.get_running_loop().time() - t_pose < 3.0:
                msg = await asyncio.wait_for(it.__anext__(), 1.0)
            est = []
            for _ in range(50):
                est.append((await asyncio.wait_for(it.__anext__(), 1.0))["q_hat"])
            mean = np.mean(est, axis=0)
            assert np.max(np.abs(mean[:3] - target[:3])) < 3e-3, mean
            assert np.max(np.abs(mean[3:] - target[3:])) < 0.01, mean
            assert msg["q_des"] == pytest.approx(target, abs=1e-3)
            assert msg["link"]["quality"] > 0.5 and msg["link"]["rtt_ms"] is not None
            loop = asyncio.get_running_loop()
            t0 = loop.time()
            assert (await src.send_command({"type": "estop"}))["ok"]
            msg, _ = await next_until(it, lambda m: m["state"] == "FAULT", 1.0)
            dt = loop.time() - t0
            assert dt < FUNCTIONAL_S, dt     # the figure: make hmi-latency
            assert msg["fault"] == "estop" and msg["duty"] is None
            refused = await src.send_command({"type": "pose", "q": target})
            assert not refused["ok"] and "reset" in refused["reason"]
            board_log = await src.log_csv()             # the board's own, over the link
            return dt, board_log, src.telemetry_csv()
        finally:
            await src.close()

    dt, text, telemetry_text = asyncio.run(run())
    print(f"LinkSource: E-stop -> FAULT telemetry in {dt * 1e3:.1f} ms")
    assert src.proc is None                                   # the SIL board was ended
    import tempfile
    with tempfile.TemporaryDirectory() as tmp:
        path = Path(tmp) / "log.csv"
        path.write_text(text)
        log = read_timeseries(path)
        path.write_text(telemetry_text)
        received = read_timeseries(path)
    assert log["provenance"]["program"] == "stewart_board" and log["t"].size > 300
    assert np.isfinite(log["xi"]).all()                       # the SIL plant's truth
    assert received["provenance"]["source"] == "hmi-link" and received["t"].size > 300
    # the telemetry's estimates are the board's logged ones
    common = np.intersect1d(log["t"], received["t"])
    assert common.size > 100
    a = log["xi_hat"][np.searchsorted(log["t"], common)]
    b = received["xi_hat"][np.searchsorted(received["t"], common)]
    assert np.array_equal(a, b)


@pytest.mark.slow
def test_sil_board_ends_with_a_crashed_hmi(host_build):
    """The HMI process dies without closing its source: its SIL board (which
    FAULT does not end, with the link) gets SIGTERM from the kernel."""
    import os
    import subprocess
    import sys
    import time
    code = ("import asyncio, os, warnings\n"
            "warnings.simplefilter('ignore')\n"
            "from modelgen.params import load_params\n"
            "from runtime_py.pc.hmi.source import sil_board_source\n"
            "src = sil_board_source(load_params())\n"
            "async def main():\n"
            "    await src.start()\n"
            "    print(src.proc.pid, flush=True)\n"
            "    os._exit(1)\n"
            "asyncio.run(main())\n")
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=60)
    pid = int(out.stdout.split()[0])
    deadline = time.monotonic() + 5
    while time.monotonic() < deadline:
        try:
            os.kill(pid, 0)
        except ProcessLookupError:
            break
        time.sleep(0.05)
    else:
        os.kill(pid, 9)
        pytest.fail(f"the SIL board {pid} outlived the HMI process")
