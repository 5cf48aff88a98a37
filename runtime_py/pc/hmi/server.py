"""The HMI's web server (Starlette on uvicorn): the page and its assets from
``runtime_py/pc/hmi/static/`` (no CDN: the JavaScript libraries are vendored,
see ``static/vendor/VENDOR.md``), a WebSocket ``/ws`` that streams the
source's telemetry and takes the page's commands, and ``/log.csv``.

WebSocket messages, JSON. Server to page: one ``{"type": "info", ...}``
(:func:`runtime_py.pc.hmi.source.platform_info`) on connect, then every
telemetry dict of the source, and ``{"type": "reply", "id": ..., "ok": bool,
"reason": str}`` for each command. Page to server: the commands of
:mod:`runtime_py.pc.hmi.source`, each with an ``id`` the reply echoes.

Only the operator's page commands (:class:`Guard`, docs/hmi.md): every
request and the WebSocket need the launch's token (``?token=`` once, then
its cookie), a Host the server is bound to and, from a browser, the server's
own Origin; a POST is JSON of at most JSON_MAX_BYTES.
"""
from __future__ import annotations

import asyncio
import contextlib
import inspect
import ipaddress
import json
import secrets
import socket
import sys
import threading
import time
import webbrowser
from pathlib import Path
from urllib.parse import parse_qs

from modelgen.cli_common import load_command_params

from runtime_py.cli_common import UsageError
from runtime_py.pc.hmi.source import UPLOAD_MAX_BYTES, link_source, sil_board_source

STATIC = Path(__file__).resolve().parent / "static"
#: the largest POST body (bytes): a longer one is refused (413) before it is read
JSON_MAX_BYTES = 1 << 20
#: the largest WebSocket message (bytes): an upload's CSV text, JSON-escaped
WS_MAX_BYTES = UPLOAD_MAX_BYTES + (64 << 10)
#: the names a loopback server answers to (with its port), besides --bind's
LOOPBACK_NAMES = ("127.0.0.1", "localhost", "[::1]")


def new_token() -> str:
    """A launch's token (as Jupyter's: 32 random bytes, URL-safe)."""
    return secrets.token_urlsafe(32)


def host_name(address: str) -> str:
    """An address as the Host header names it: an IPv6 literal in brackets."""
    return f"[{address}]" if ":" in address and not address.startswith("[") else address


def is_loopback(address: str) -> bool:
    if address == "localhost":
        return True
    try:
        return ipaddress.ip_address(address.strip("[]")).is_loopback
    except ValueError:
        return False


def split_host(host: str) -> tuple[str, str]:
    """A Host header's (name, port); port "80" if it names none."""
    if host.endswith("]") or ":" not in host:
        return host, "80"
    name, _, port = host.rpartition(":")
    return name, port


def _headers(scope) -> dict[str, str]:
    return {k.decode("latin-1").lower(): v.decode("latin-1") for k, v in scope.get("headers", ())}


def _cookies(header: str) -> dict[str, str]:
    out = {}
    for part in header.split(";"):
        name, sep, value = part.strip().partition("=")
        if sep:
            out[name] = value
    return out


async def _refuse(scope, send, status: int, reason: str) -> None:
    """A refusal with its one-line reason, on HTTP or before a WebSocket's accept
    (the denial response; a close with 1008, policy violation, if the server has
    none)."""
    body = (reason + "\n").encode()
    headers = [(b"content-type", b"text/plain; charset=utf-8"),
               (b"content-length", str(len(body)).encode())]
    if scope["type"] == "http":
        await send({"type": "http.response.start", "status": status, "headers": headers})
        await send({"type": "http.response.body", "body": body})
    elif "websocket.http.response" in scope.get("extensions", {}):
        await send({"type": "websocket.http.response.start", "status": status, "headers": headers})
        await send({"type": "websocket.http.response.body", "body": body})
    else:
        await send({"type": "websocket.close", "code": 1008, "reason": reason[:120]})


class Guard:
    """ASGI middleware: only the operator's page reaches the app. Every HTTP
    request and WebSocket upgrade needs

    - a Host header naming the server as it is bound (LOOPBACK_NAMES or
      ``bind``, with the port it listens on): 421 otherwise (DNS rebinding);
    - the token: ``?token=`` (then a cookie, HttpOnly, SameSite=Strict, named
      with the port: cookies do not tell ports apart) or the cookie: 403;
    - an Origin, if the client sends one (browsers do on a WebSocket and on
      every POST), that is the server's own: 403 (another page on this host,
      another port included: the cookie is sent to it, being same-site);
    - for a POST, ``Content-Type: application/json`` (415: a cross-site
      "simple" text/plain POST changes nothing) and a Content-Length of at most
      JSON_MAX_BYTES (413, before the body is read; the route reads no more).

    The page with a right ``?token=`` (the launch URL) is answered by a
    redirect to ``/`` that sets the cookie (the token leaves the address bar);
    elsewhere ``?token=`` is accepted as the cookie is (a script's download)."""

    def __init__(self, app, token: str, bind: str = "127.0.0.1"):
        self.app, self.token, self.bind = app, token, bind
        self.names = {host_name(bind)} | (set(LOOPBACK_NAMES) if is_loopback(bind) else set())

    def cookie_name(self, port: int) -> str:
        return f"stewart_hmi_token_{port}"

    async def __call__(self, scope, receive, send):
        if scope["type"] not in ("http", "websocket"):
            return await self.app(scope, receive, send)
        port = (scope.get("server") or ("", 80))[1]
        headers = _headers(scope)
        problem = self.problem(scope, headers, port)
        if problem:
            return await _refuse(scope, send, *problem)
        query = parse_qs(scope.get("query_string", b"").decode("latin-1"))
        if scope["type"] == "http" and scope.get("path") == "/" \
                and self._right(query.get("token", [""])[-1]):
            return await self._set_cookie(scope, send, port)
        return await self.app(scope, receive, send)

    def _right(self, token: str) -> bool:
        return bool(token) and secrets.compare_digest(token.encode(), self.token.encode())

    def problem(self, scope, headers: dict, port: int) -> tuple[int, str] | None:
        """(status, reason) of a refusal, or None."""
        host = headers.get("host", "")
        name, host_port = split_host(host)
        if name not in self.names or host_port != str(port):
            return 421, (f"Host {host!r} is not this server (it answers to "
                         f"{', '.join(sorted(self.names))} on port {port}): refused")
        query = parse_qs(scope.get("query_string", b"").decode("latin-1"))
        cookie = _cookies(headers.get("cookie", "")).get(self.cookie_name(port), "")
        if not (self._right(query.get("token", [""])[-1]) or self._right(cookie)):
            return 403, ("no valid token: open the URL with ?token= that runtime_py hmi "
                         "printed at launch")
        origin = headers.get("origin")
        if origin is not None and origin != f"http://{host}":
            return 403, f"Origin {origin!r} is not this server's (http://{host}): refused"
        if scope["type"] == "http" and scope["method"] == "POST":
            kind = headers.get("content-type", "").split(";")[0].strip().lower()
            if kind != "application/json":
                return 415, f"a POST is application/json, not {kind or 'untyped'!r}"
            try:
                length = int(headers.get("content-length", "0"))
            except ValueError:
                return 400, "Content-Length is not a number"
            if length > JSON_MAX_BYTES:
                return 413, f"a POST body has at most {JSON_MAX_BYTES} bytes, not {length}"
        return None

    async def _set_cookie(self, scope, send, port: int) -> None:
        cookie = (f"{self.cookie_name(port)}={self.token}; Path=/; HttpOnly; "
                  f"SameSite=Strict").encode()
        await send({"type": "http.response.start", "status": 303,
                    "headers": [(b"location", b"/"), (b"set-cookie", cookie),
                                (b"cache-control", b"no-store"), (b"content-length", b"0")]})
        await send({"type": "http.response.body", "body": b""})


async def read_json_body(request, limit: int = JSON_MAX_BYTES):
    """A request's JSON body, read as it streams and given up past ``limit``
    bytes (a chunked body has no Content-Length for the Guard to check):
    (value, None) or (None, (status, reason))."""
    data = bytearray()
    async for chunk in request.stream():
        data += chunk
        if len(data) > limit:
            return None, (413, f"a POST body has at most {limit} bytes")
    try:
        return json.loads(data), None
    except (ValueError, UnicodeDecodeError) as exc:
        return None, (400, f"the body is not JSON: {exc}")


async def apply_command(source, cmd) -> dict:
    """A command's reply; a malformed one refused, never raised."""
    if not isinstance(cmd, dict):
        return {"ok": False, "reason": "bad command: a command is a JSON object"}
    try:
        return await source.send_command(cmd)
    except (ValueError, AttributeError, TypeError) as exc:
        return {"ok": False, "reason": f"bad command: {exc}"}


def build_app(source, token: str, bind: str = "127.0.0.1"):
    """The Starlette application around a started or startable source, behind
    the :class:`Guard` of ``token`` (for a server bound to ``bind``)."""
    from starlette.applications import Starlette
    from starlette.middleware import Middleware
    from starlette.responses import FileResponse, JSONResponse, PlainTextResponse, Response
    from starlette.routing import Mount, Route, WebSocketRoute
    from starlette.staticfiles import StaticFiles
    from starlette.websockets import WebSocket, WebSocketDisconnect

    async def index(request):
        return FileResponse(STATIC / "index.html", headers={"Cache-Control": "no-cache"})

    async def info(request):
        return JSONResponse(source.info)

    async def log(request):
        text = source.log_csv()
        if inspect.isawaitable(text):
            try:
                text = await text
            except Exception as exc:          # the link lost mid-fetch: say so, keep serving
                return Response(f"the log could not be fetched: {exc}\n", status_code=502,
                                media_type="text/plain")
        return Response(text, media_type="text/csv", headers={
            "Content-Disposition": 'attachment; filename="timeseries.csv"'})

    async def command(request):
        cmd, refused = await read_json_body(request)
        if refused:
            return PlainTextResponse(refused[1] + "\n", status_code=refused[0])
        reply = await apply_command(source, cmd)
        return JSONResponse(reply, status_code=200 if reply["ok"] else 409)

    async def ws(websocket: WebSocket):
        await websocket.accept()
        await websocket.send_text(json.dumps(source.info))

        async def forward():
            async for msg in source.telemetry():
                await websocket.send_text(json.dumps(msg))

        sender = asyncio.create_task(forward())
        try:
            while True:
                text = await websocket.receive_text()
                try:
                    cmd = json.loads(text)
                except ValueError as exc:
                    cmd, reply = None, {"ok": False, "reason": f"bad command: {exc}"}
                else:
                    reply = await apply_command(source, cmd)
                said = cmd if isinstance(cmd, dict) else {}
                await websocket.send_text(json.dumps({"type": "reply", "id": said.get("id"),
                                                      "command": said.get("type"), **reply}))
        except WebSocketDisconnect:
            pass
        finally:
            sender.cancel()
            with contextlib.suppress(asyncio.CancelledError, Exception):
                await sender

    @contextlib.asynccontextmanager
    async def lifespan(app):
        await source.start()
        try:
            yield
        finally:
            await source.close()

    return Starlette(routes=[Route("/", index), Route("/api/info", info),
                             Route("/api/command", command, methods=["POST"]),
                             Route("/log.csv", log), WebSocketRoute("/ws", ws),
                             Mount("/static", StaticFiles(directory=STATIC), name="static")],
                     middleware=[Middleware(Guard, token=token, bind=bind)],
                     lifespan=lifespan)


class ServerThread:
    """uvicorn serving the app of ``source`` on 127.0.0.1 in a background thread
    (tests, screenshots); ``url`` (without the token) and ``token`` once started,
    ``url_with_token(path)`` for a client without the cookie."""

    def __init__(self, source, port: int = 0, token: str | None = None):
        import uvicorn
        self.token = token or new_token()
        self.config = uvicorn.Config(build_app(source, self.token), host="127.0.0.1", port=port,
                                     log_level="warning", ws="websockets-sansio",
                                     ws_max_size=WS_MAX_BYTES, lifespan="on")
        self.server = uvicorn.Server(self.config)
        self.thread = threading.Thread(target=self.server.run, daemon=True)
        self.url = None

    def __enter__(self):
        self.thread.start()
        for _ in range(500):
            if self.server.started:
                break
            time.sleep(0.01)
        else:
            raise RuntimeError("the HMI server did not start")
        port = self.server.servers[0].sockets[0].getsockname()[1]
        self.url = f"http://127.0.0.1:{port}"
        return self

    def url_with_token(self, path: str = "/") -> str:
        return f"{self.url}{path}{'&' if '?' in path else '?'}token={self.token}"

    def __exit__(self, *exc):
        self.server.should_exit = True
        self.thread.join(timeout=10)


def make_source(args, params):
    if args.board:
        return link_source(params, args.board, getattr(args, "key", None))
    return sil_board_source(params, args.generated)


def listen(bind: str, port: int) -> socket.socket:
    """The server's listening socket on ``bind``:``port`` (port 0: any free one),
    so that the URL printed names the port it is; OSError if it cannot be had."""
    infos = socket.getaddrinfo(bind.strip("[]"), port, type=socket.SOCK_STREAM,
                               flags=socket.AI_PASSIVE)
    family, kind, proto, _, address = infos[0]
    sock = socket.socket(family, kind, proto)
    sock.setsockopt(socket.SOL_SOCKET, socket.SO_REUSEADDR, 1)
    try:
        sock.bind(address)
        sock.listen(64)
    except OSError:
        sock.close()
        raise
    sock.set_inheritable(True)
    return sock


def bind_problem(bind: str) -> str | None:
    """None if ``--bind`` names one address the Host check can admit, else why not."""
    try:
        if ipaddress.ip_address(bind.strip("[]")).is_unspecified:
            return (f"--bind {bind}: every interface has no one name for the Host check; "
                    "give one interface's address or name")
    except ValueError:
        pass
    if not bind or any(c in bind for c in "/ ?#@"):
        return f"--bind {bind!r}: not a host name or address"
    return None


def main(args) -> int:
    """``runtime_py hmi``: see docs/guides/hmi.md and docs/hmi.md.
    Exit codes: 0 stopped (Ctrl-C), 1 the server or its source did not start,
    2 a usage error (one line)."""
    try:
        import uvicorn
    except ImportError:
        print("error: the HMI needs starlette and uvicorn: pip install -e '.[hmi]'",
              file=sys.stderr)
        return 2
    bind = args.bind
    bad = bind_problem(bind)
    if bad:
        raise UsageError(bad)
    params = load_command_params(args.params)
    try:
        source = make_source(args, params)
    except RuntimeError as exc:
        raise UsageError(str(exc)) from None
    if not is_loopback(bind):
        print(f"warning: --bind {bind}: the HMI is reachable from the network, unencrypted; "
              "anyone who has the URL's token commands the platform", file=sys.stderr)
    try:
        sock = listen(bind, args.port)
    except OSError as exc:
        print(f"error: the HMI cannot listen on {host_name(bind)}:{args.port}: {exc}",
              file=sys.stderr)
        return 1
    port = sock.getsockname()[1]
    token = new_token()
    config = uvicorn.Config(build_app(source, token, bind), log_level="warning",
                            ws="websockets-sansio", ws_max_size=WS_MAX_BYTES)
    server = uvicorn.Server(config)
    url = f"http://{host_name(bind)}:{port}/?token={token}"
    print(f"HMI on {url} ({source.info['source']}); Ctrl-C stops it", flush=True)
    if not args.no_browser:
        threading.Timer(1.0, lambda: webbrowser.open(url)).start()
    try:
        server.run(sockets=[sock])
    except SystemExit:            # uvicorn's exit on a failed startup
        pass
    except KeyboardInterrupt:     # Ctrl-C, the way to stop it (uvicorn re-raises it once shut down)
        pass
    finally:
        sock.close()
    if not server.started:        # the source's start failed (no board, refused HELLO)
        print(f"error: the HMI did not start ({source.info['source']}): "
              f"{getattr(source, 'start_error', None) or 'see above'}", file=sys.stderr)
        return 1
    return 0
