"""``perturb-robot serve``: the study station's web server (Starlette on uvicorn, websockets).

- ``/`` — the experimenter's dashboard; needs the station token (printed at start, as Jupyter
  does): open ``/?token=…`` once and a cookie keeps it. The JSON API under ``/api`` and the
  dashboard's websocket need the same token (cookie, ``?token=`` or ``Authorization: token …``).
- ``/p/SECRET`` — one participant's page (its own unguessable link); its websocket
  ``/ws/p/SECRET`` carries snapshots to the page and answers back (:mod:`.channel`).
- Websockets check that their ``Origin`` is this server. The server binds to 127.0.0.1 unless
  told otherwise. Static assets are plain files in ``web/static`` — no build step.
"""

from __future__ import annotations

import asyncio
import contextlib
import hmac
import json
import secrets
import tempfile
from pathlib import Path
from typing import Any

from starlette.applications import Starlette
from starlette.requests import Request
from starlette.responses import FileResponse, HTMLResponse, JSONResponse, Response
from starlette.routing import Mount, Route, WebSocketRoute
from starlette.staticfiles import StaticFiles
from starlette.websockets import WebSocket, WebSocketDisconnect

from perturb_robot.errors import InvalidParameterError, PerturbRobotError
from perturb_robot.team.colearning import CONDITIONS
from perturb_robot.web.channel import Channel
from perturb_robot.web.station import Station

STATIC = Path(__file__).resolve().parent / "static"
COOKIE = "perturb_robot_token"
MIN_TOKEN = 8


def _page(name: str, **values: str) -> HTMLResponse:
    html = (STATIC / name).read_text()
    for key, value in values.items():
        html = html.replace("{{" + key + "}}", json.dumps(value)[1:-1])
    return HTMLResponse(html, headers={"Cache-Control": "no-store"})


class StationApp:
    """The routes of one station (see module docstring)."""

    def __init__(self, station: Station, token: str | None = None) -> None:
        self.station = station
        self.token = token or secrets.token_urlsafe(24)
        self._analysis_dir = Path(tempfile.mkdtemp(prefix="perturb-robot-analysis-"))
        self.app = Starlette(
            routes=[
                Route("/", self.dashboard),
                Route("/p/{secret}", self.participant_page),
                Route("/api/status", self.api_status),
                Route("/api/participants", self.api_create, methods=["POST"]),
                Route("/api/participants/{pid}/start", self.api_start, methods=["POST"]),
                Route("/api/participants/{pid}/stop", self.api_stop, methods=["POST"]),
                Route("/api/participants/{pid}/log", self.api_log),
                Route("/api/analyze", self.api_analyze, methods=["POST"]),
                Route("/api/analysis.png", self.api_analysis_png),
                WebSocketRoute("/ws/p/{secret}", self.ws_participant),
                WebSocketRoute("/ws/dashboard", self.ws_dashboard),
                WebSocketRoute("/ws/live/{secret}", self.ws_live),
                WebSocketRoute("/ws/mic/{secret}", self.ws_mic),
                Mount("/static", StaticFiles(directory=STATIC), name="static"),
            ],
            lifespan=self._lifespan,
        )

    @contextlib.asynccontextmanager
    async def _lifespan(self, app: Starlette):
        try:
            yield
        finally:
            await asyncio.to_thread(self.station.shutdown)

    # -- auth ----------------------------------------------------------------------------------
    def _authorized(self, conn: Request | WebSocket) -> bool:
        given = conn.query_params.get("token") or conn.cookies.get(COOKIE) or ""
        auth = conn.headers.get("authorization", "")
        if auth.lower().startswith("token "):
            given = auth[6:].strip()
        return hmac.compare_digest(given.encode(), self.token.encode())

    @staticmethod
    def _same_origin(ws: WebSocket) -> bool:
        origin = ws.headers.get("origin")
        host = ws.headers.get("host")
        return (
            origin is not None
            and host is not None
            and origin
            in (
                f"http://{host}",
                f"https://{host}",
            )
        )

    def _refuse(self) -> Response:
        return JSONResponse(
            {"error": "missing or wrong station token: open the link printed when serve started"},
            status_code=401,
        )

    # -- pages ---------------------------------------------------------------------------------
    async def dashboard(self, request: Request) -> Response:
        if not self._authorized(request):
            return HTMLResponse(
                "<!doctype html><title>perturb-robot</title><h1>Station token needed</h1>"
                "<p>Open the link that <code>perturb-robot serve</code> printed.</p>",
                status_code=401,
            )
        resp = _page("dashboard.html", conditions=",".join(CONDITIONS))
        if request.query_params.get("token"):
            resp.set_cookie(COOKIE, self.token, httponly=True, samesite="strict")
        return resp

    async def participant_page(self, request: Request) -> Response:
        entry = self.station.by_secret(request.path_params["secret"])
        if entry is None:
            return HTMLResponse("<!doctype html><h1>Unknown link</h1>", status_code=404)
        return _page("participant.html")

    # -- API -----------------------------------------------------------------------------------
    async def api_status(self, request: Request) -> Response:
        if not self._authorized(request):
            return self._refuse()
        return JSONResponse({"participants": self.station.status()})

    async def _json_body(self, request: Request) -> dict[str, Any]:
        try:
            body = await request.json()
        except ValueError:
            body = None
        return body if isinstance(body, dict) else {}

    def _error(self, exc: Exception) -> Response:
        return JSONResponse({"error": str(exc)}, status_code=400)

    async def api_create(self, request: Request) -> Response:
        if not self._authorized(request):
            return self._refuse()
        body = await self._json_body(request)
        if "participant" not in body:
            return JSONResponse(
                {"error": 'expected a JSON object {"participant": ID, "condition": "auto"|...}'},
                status_code=400,
            )
        try:
            entry = self.station.create(
                body.get("participant"), body.get("condition"), speech=body.get("speech") is True
            )
        except PerturbRobotError as exc:
            return self._error(exc)
        return JSONResponse(
            {
                "participant": entry.participant,
                "condition": entry.condition,
                "assignment": entry.assignment,
                "link": f"/p/{entry.secret}",
            }
        )

    async def api_start(self, request: Request) -> Response:
        if not self._authorized(request):
            return self._refuse()
        try:
            entry = self.station.start(request.path_params["pid"])
        except PerturbRobotError as exc:
            return self._error(exc)
        return JSONResponse({"participant": entry.participant, "state": entry.state})

    async def api_stop(self, request: Request) -> Response:
        if not self._authorized(request):
            return self._refuse()
        try:
            entry = await asyncio.to_thread(self.station.stop, request.path_params["pid"])
        except PerturbRobotError as exc:
            return self._error(exc)
        return JSONResponse({"participant": entry.participant, "state": entry.state})

    async def api_log(self, request: Request) -> Response:
        if not self._authorized(request):
            return self._refuse()
        try:
            self.station.get(request.path_params["pid"])
            path = self.station.log_path(request.path_params["pid"])
        except PerturbRobotError as exc:
            return self._error(exc)
        if not path.exists():
            return JSONResponse({"error": "no log yet"}, status_code=404)
        return FileResponse(path, media_type="application/x-ndjson", filename=path.name)

    async def api_analyze(self, request: Request) -> Response:
        if not self._authorized(request):
            return self._refuse()
        try:
            doc = await asyncio.to_thread(self._analyze)
        except PerturbRobotError as exc:
            return self._error(exc)
        return JSONResponse(doc)

    def _analyze(self) -> dict:
        from perturb_robot.experiments.analysis import analyze, format_analysis, plot_analysis

        paths = (self.station.log_path(pid) for pid in self.station.entries)
        logs = [p for p in paths if p.exists()]
        if not logs:
            return {"logs": 0, "text": "no logs yet", "plot": None}
        result = analyze([str(p) for p in logs])
        png = self._analysis_dir / "analysis.png"
        plot_analysis(result, png)
        return {
            "logs": len(logs),
            "text": format_analysis(result),
            "result": json.loads(json.dumps(result, default=float)),
            "plot": "/api/analysis.png",
        }

    async def api_analysis_png(self, request: Request) -> Response:
        if not self._authorized(request):
            return self._refuse()
        png = self._analysis_dir / "analysis.png"
        if not png.exists():
            return JSONResponse({"error": "run the analysis first"}, status_code=404)
        return FileResponse(png, media_type="image/png")

    # -- websockets ------------------------------------------------------------------------------
    async def _stream(self, ws: WebSocket, channels: list[Channel], make, on_message) -> None:
        """Send ``make()`` whenever a channel changes; hand incoming JSON to ``on_message``."""
        loop = asyncio.get_running_loop()
        changed = asyncio.Event()

        def wake() -> None:
            loop.call_soon_threadsafe(changed.set)

        unsubs = [c.subscribe(wake) for c in channels]

        async def sender() -> None:
            while True:
                changed.clear()
                await ws.send_json(make())
                with contextlib.suppress(TimeoutError):
                    await asyncio.wait_for(changed.wait(), 1.0)  # refresh countdowns too

        task = asyncio.create_task(sender())
        try:
            while True:
                text = await ws.receive_text()
                try:
                    msg = json.loads(text)
                except ValueError:
                    msg = None
                reply = await on_message(msg) if isinstance(msg, dict) else "expected a JSON object"
                if reply:
                    await ws.send_json({"error": reply})
        except WebSocketDisconnect:
            pass
        finally:
            task.cancel()
            with contextlib.suppress(asyncio.CancelledError, Exception):
                await task
            for u in unsubs:
                u()

    async def ws_participant(self, ws: WebSocket) -> None:
        entry = self.station.by_secret(ws.path_params["secret"])
        if entry is None or not self._same_origin(ws):
            await ws.close(code=4403)
            return
        await ws.accept()
        channel = entry.channel
        channel.connect()

        def make() -> dict:
            snap = entry.channel.snapshot()
            return {"type": "snapshot", "state": entry.state, "condition_hidden": True, **snap}

        async def on_message(msg: dict) -> str | None:
            if msg.get("type") != "answer":
                return f"unknown message type {msg.get('type')!r}: expected 'answer'"
            return entry.channel.answer(msg.get("prompt"), msg.get("value") or {})

        try:
            await self._stream(ws, [channel], make, on_message)
        finally:
            channel.disconnect()

    async def ws_live(self, ws: WebSocket) -> None:
        """The live table view: each new JPEG frame as one binary message (newest only)."""
        entry = self.station.by_secret(ws.path_params["secret"])
        if entry is None or not self._same_origin(ws):
            await ws.close(code=4403)
            return
        await ws.accept()
        loop = asyncio.get_running_loop()
        fresh = asyncio.Event()

        def wake() -> None:
            loop.call_soon_threadsafe(fresh.set)

        closed = asyncio.create_task(ws.receive())  # the page sends nothing: this ends on close
        unsub = None
        sent = 0
        try:
            while not closed.done():
                fresh.clear()
                live = entry.live
                if live is not None and unsub is None:
                    unsub = live.subscribe(wake)
                if live is not None:
                    count, jpeg = live.latest()
                    if jpeg is not None and count != sent:
                        sent = count
                        await ws.send_bytes(jpeg)
                        continue
                waiter = asyncio.create_task(fresh.wait())
                await asyncio.wait({waiter, closed}, timeout=1.0, return_when="FIRST_COMPLETED")
                waiter.cancel()
        except (WebSocketDisconnect, RuntimeError):
            pass
        finally:
            closed.cancel()
            if unsub is not None:
                unsub()

    async def ws_mic(self, ws: WebSocket) -> None:
        """The page's microphone: binary messages of int16 PCM at 16 kHz, recognized here."""
        entry = self.station.by_secret(ws.path_params["secret"])
        if entry is None or not entry.speech or not self._same_origin(ws):
            await ws.close(code=4403)
            return
        await ws.accept()
        from perturb_robot.web.speech import PageListener

        listener = await asyncio.to_thread(PageListener, entry.channel)  # its own decoder
        try:
            while True:
                msg = await ws.receive()
                if msg["type"] == "websocket.disconnect":
                    break
                if msg.get("bytes"):
                    listener.push(msg["bytes"])
        finally:
            await asyncio.to_thread(listener.close)

    async def ws_dashboard(self, ws: WebSocket) -> None:
        if not self._authorized(ws) or not self._same_origin(ws):
            await ws.close(code=4401)
            return
        await ws.accept()

        def make() -> dict:
            return {"type": "status", "participants": self.station.status()}

        async def on_message(msg: dict) -> str | None:
            return "the dashboard socket only listens"

        channels = [e.channel for e in self.station.entries.values()]
        await self._stream(ws, channels, make, on_message)


def serve(
    *,
    host: str = "127.0.0.1",
    port: int = 8000,
    log_dir: str = "logs",
    token: str | None = None,
    cfg: dict[str, Any] | None = None,
    practice: bool = True,
    embodiment: str = "none",
    board: str | None = None,
    voice: bool = False,
    announce=print,
) -> None:
    """Run the station until interrupted; prints the dashboard's link with its token once the
    port is bound (a port in use or a bad host is one line, before anything else)."""
    import socket

    import uvicorn

    if token is not None and len(token) < MIN_TOKEN:
        raise InvalidParameterError(
            f"--token of {len(token)} characters: expected at least {MIN_TOKEN} (or none: a "
            "random one is made and printed)"
        )
    try:
        family = socket.AF_INET6 if ":" in host else socket.AF_INET
        sock = socket.create_server((host, port), family=family)
    except (OSError, OverflowError) as exc:
        reason = getattr(exc, "strerror", None) or exc
        raise InvalidParameterError(f"cannot listen on {host}:{port}: {reason}") from None
    try:
        station = Station(
            log_dir, cfg=cfg, practice=practice, embodiment=embodiment, board=board, voice=voice
        )
        if embodiment == "hardware":
            station.check_board()
    except BaseException:
        sock.close()
        raise
    web = StationApp(station, token)
    shown = "127.0.0.1" if host in ("0.0.0.0", "::") else host
    announce(f"study station on http://{shown}:{port}/  (logs in {station.log_dir})")
    announce(f"experimenter dashboard: http://{shown}:{port}/?token={web.token}")
    resumed = station.resume_unfinished()
    if resumed:
        announce(f"resumed from their logs: {', '.join(resumed)}")
    server = uvicorn.Server(uvicorn.Config(web.app, log_level="warning"))
    server.run(sockets=[sock])
