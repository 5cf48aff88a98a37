"""The HMI's web server (Starlette on uvicorn): the page and its assets from
``runtime_py/hmi/static/`` (no CDN: the JavaScript libraries are vendored,
see ``static/vendor/VENDOR.md``), a WebSocket ``/ws`` that streams the
source's telemetry and takes the page's commands, and ``/log.csv``.

WebSocket messages, JSON. Server to page: one ``{"type": "info", ...}``
(:func:`runtime_py.hmi.source.platform_info`) on connect, then every
telemetry dict of the source, and ``{"type": "reply", "id": ..., "ok": bool,
"reason": str}`` for each command. Page to server: the commands of
:mod:`runtime_py.hmi.source`, each with an ``id`` the reply echoes.
"""
from __future__ import annotations

import asyncio
import contextlib
import inspect
import json
import sys
import threading
import webbrowser
from pathlib import Path

STATIC = Path(__file__).resolve().parent / "static"


def build_app(source):
    """The Starlette application around a started or startable source."""
    from starlette.applications import Starlette
    from starlette.responses import FileResponse, JSONResponse, Response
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
        reply = await source.send_command(await request.json())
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
                    reply = await source.send_command(cmd)
                except (ValueError, AttributeError, TypeError) as exc:
                    cmd, reply = {}, {"ok": False, "reason": f"bad command: {exc}"}
                await websocket.send_text(json.dumps({"type": "reply", "id": cmd.get("id"),
                                                      "command": cmd.get("type"), **reply}))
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
                     lifespan=lifespan)


class ServerThread:
    """uvicorn serving an app on 127.0.0.1 in a background thread (tests,
    screenshots); ``url`` once started."""

    def __init__(self, app, port: int = 0):
        import uvicorn
        self.config = uvicorn.Config(app, host="127.0.0.1", port=port, log_level="warning",
                                     ws="websockets-sansio", lifespan="on")
        self.server = uvicorn.Server(self.config)
        self.thread = threading.Thread(target=self.server.run, daemon=True)
        self.url = None

    def __enter__(self):
        import time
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

    def __exit__(self, *exc):
        self.server.should_exit = True
        self.thread.join(timeout=10)


def make_source(args, params):
    from .source import SimSource, link_source, sil_board_source
    if args.board:
        return link_source(params, args.board, getattr(args, "key", None))
    if getattr(args, "sim", False):
        return SimSource(params, args.generated)
    return sil_board_source(params, args.generated)


def main(args) -> int:
    """``runtime_py hmi``: see the README, "The operator HMI"."""
    try:
        import uvicorn
    except ImportError:
        print("error: the HMI needs starlette and uvicorn: pip install -e '.[hmi]'",
              file=sys.stderr)
        return 2
    from runtime_py.cli import UsageError, _params
    params = _params(args.params)
    try:
        source = make_source(args, params)
    except RuntimeError as exc:
        raise UsageError(str(exc)) from None
    app = build_app(source)
    config = uvicorn.Config(app, host="127.0.0.1", port=args.port, log_level="warning",
                            ws="websockets-sansio")
    server = uvicorn.Server(config)
    url = f"http://127.0.0.1:{args.port}/"
    print(f"HMI on {url} ({source.info['source']}); Ctrl-C stops it", flush=True)
    if not args.no_browser:
        threading.Timer(1.0, lambda: webbrowser.open(url)).start()
    try:
        server.run()
    except SystemExit:            # uvicorn's exit on a failed startup
        pass
    if not server.started:        # the source's start failed (no board, refused HELLO)
        print(f"error: the HMI did not start ({source.info['source']}): "
              f"{getattr(source, 'start_error', None) or 'see above'}", file=sys.stderr)
        return 1
    return 0
