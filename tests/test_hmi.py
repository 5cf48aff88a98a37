"""The HMI without a browser: the simulation source's supervisor and commands,
the server's routes and WebSocket (Starlette's test client), the vendored files."""
from __future__ import annotations

import asyncio
import hashlib
import json
import re
from pathlib import Path

import numpy as np
import pytest

from runtime_py.hmi.source import SimSource, pose_problem, workspace_limits

STATIC = Path(__file__).resolve().parent.parent / "runtime_py" / "hmi" / "static"


@pytest.fixture
def source(params):
    s = SimSource(params, realtime=False)
    s.state = "IDLE"
    return s


def run(source, seconds):
    for _ in range(int(round(seconds / source.dt))):
        msg = source.step()
    return msg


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


def test_pose_command_is_tracked(source):
    target = [0.02, -0.01, 0.36, 0.03, 0.0, -0.05]
    assert source.command({"type": "pose", "q": target})["ok"]
    assert source.state == "RUN"
    msg = run(source, 3.0)
    np.testing.assert_allclose(msg["q"], target, atol=3e-3)
    np.testing.assert_allclose(msg["q_hat"], target, atol=3e-3)
    assert msg["q_des"] == pytest.approx(target)


def test_estop_faults_at_once_and_reset_needs_fault(source):
    assert not source.command({"type": "reset"})["ok"]
    source.command({"type": "home"})
    run(source, 0.2)
    assert source.command({"type": "estop"})["ok"]
    assert source.state == "FAULT" and "estop" in source.fault
    frozen = source.plant.state.copy()
    msg = run(source, 0.1)
    assert msg["state"] == "FAULT"
    np.testing.assert_array_equal(source.plant.state, frozen)      # outputs off, plant frozen
    refused = source.command({"type": "pose", "q": list(source.home)})
    assert not refused["ok"] and "reset" in refused["reason"]
    assert source.command({"type": "reset"})["ok"] and source.state == "IDLE"


def test_stop_holds_then_idles(source):
    source.command({"type": "scenario", "name": "dancing"})
    run(source, 1.0)
    assert source.command({"type": "stop"})["ok"] and source.state == "HOLD"
    run(source, 0.6)
    assert source.state == "IDLE"


def test_upload_and_run_a_trajectory(source):
    rows = ["t,x,y,z,phi,theta,psi"] + [f"{t:.2f},0,0,{0.32 + 0.02 * t:.4f},0,0,0"
                                        for t in np.arange(0, 1.01, 0.1)]
    reply = source.command({"type": "upload", "name": "ramp.csv", "csv": "\n".join(rows)})
    assert reply["ok"], reply
    assert source.command({"type": "scenario", "name": "uploaded"})["ok"]
    run(source, 1.5)
    assert source.state == "IDLE"                       # the reference ended: RUN -> IDLE
    assert source.transitions[-1][3] == "done"
    bad = source.command({"type": "upload", "name": "x.csv", "csv": "t,x\n0,zero\n"})
    assert not bad["ok"]


def test_log_csv_reads_back(source, tmp_path):
    from runtime_py.output import read_timeseries
    source.command({"type": "home"})
    run(source, 0.3)
    path = tmp_path / "log.csv"
    path.write_text(source.log_csv())
    log = read_timeseries(path)
    assert log["t"].size == 30 and log["provenance"]["source"] == "hmi-sim"


def test_server_routes_and_websocket(params):
    pytest.importorskip("httpx")
    from starlette.testclient import TestClient
    from runtime_py.hmi.server import build_app

    src = SimSource(params, realtime=True)
    with TestClient(build_app(src)) as client:
        assert "three.bundle.min.js" in client.get("/").text
        assert client.get("/static/vendor/uPlot.iife.min.js").status_code == 200
        assert client.get("/api/info").json()["type"] == "info"
        with client.websocket_connect("/ws") as ws:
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
        assert client.get("/log.csv").text.startswith("# stewart-codegen provenance:")


def test_board_option_needs_host_and_port(capsys):
    from runtime_py.cli import main
    assert main(["hmi", "--board", "192.168.1.20", "--no-browser"]) == 2
    assert "HOST:PORT" in capsys.readouterr().err


def test_link_source_without_a_board_fails_to_start(params):
    from runtime_py.hmi.source import LinkSource, _free_udp_port
    from runtime_py.link import LinkError
    src = LinkSource(params, "127.0.0.1", _free_udp_port(), connect_timeout=0.5, key=bytes(32))
    with pytest.raises(LinkError, match="no HELLO"):
        asyncio.run(src.start())
    assert "no HELLO" in src.start_error


def test_link_source_without_a_key_file_says_so(params, tmp_path, monkeypatch):
    from runtime_py.hmi.source import link_source
    monkeypatch.setenv("XDG_CONFIG_HOME", str(tmp_path))
    with pytest.raises(RuntimeError, match="needs the board's link key: key file .*link.key"):
        link_source(params, "127.0.0.1:5600")


def test_link_source_on_the_sil_board(params, host_build):
    """stewart_board --io sim --link on loopback through LinkSource: telemetry
    as the page's dicts, a pose reached by the estimate within 3 mm, E-stop to
    FAULT within 100 ms, the log, the SIL board ended on close."""
    from runtime_py.hmi.source import LinkSource
    from runtime_py.output import read_timeseries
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
            assert dt < 0.1, dt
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
            "from runtime_py.hmi.source import sil_board_source\n"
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
