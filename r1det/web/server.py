"""The annotation page's web server: aiohttp on an asyncio loop of its own thread, inside the module process.

Routes (every one behind the token, see :class:`ServerConfig`):

* ``GET /`` the page (``static/index.html``), ``GET /static/<file>`` its script and style;
* ``GET /ws`` a websocket that pushes JSON events: ``state`` (on connect: the open requests, the class list,
  recent speech, the latest robot status), ``request`` (a new one), ``withdrawn`` (answered elsewhere, timed
  out or dropped: ``id``, ``why``), ``classes``, ``speak``, ``command`` (a spoken annotation command:
  ``command``, ``label``), ``status`` (the robot's state and the selector's and tracker's counts, see
  :mod:`r1det.web.peers`; pushed only when it changed);
* ``GET /api/requests/<id>/image`` the request's image (PNG, lossless, so the person sees the asked pixels);
* ``POST /api/answer`` an answer (JSON, see :mod:`r1det.web.queue`), handed to the module's ``on_answer``
  (run on an executor thread, so the module may take its lock); the reply is ``{"ok": true}`` or
  ``{"error": <reason>}`` with a 4xx status;
* ``GET /api/frame?after=<index>`` the newest camera frame (JPEG) once one newer than the ``index``-th received
  exists (204 after ``frame_wait`` s); headers ``X-Frame`` (its index), ``X-Seq``, ``X-Width``, ``X-Height``
  and ``X-Detections`` (the newest detections, JSON). The page asks for the next
  frame when it has drawn one, so frames go at the rate the browser takes them and never queue up.

Thread rule: the module calls :meth:`AnnotatorServer.add_request`, :meth:`withdraw`, :meth:`set_frame`,
:meth:`set_detections`, :meth:`speak`, :meth:`command` and :meth:`set_status` from its own threads; each hands
its data to the loop with ``call_soon_threadsafe``, and only the loop touches the server's state.
"""
from __future__ import annotations

import asyncio
import hmac
import io
import json
import logging
import secrets
import ssl
import threading
from collections import Counter, deque
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path
from typing import Any
from urllib.parse import urlsplit

import numpy as np
from aiohttp import WSMsgType, web

from r1det.bus.messages import AnnotationRequest, Detections, Image

log = logging.getLogger(__name__)

STATIC = Path(__file__).resolve().parent / "static"
COOKIE = "r1det_annotator"
#: an answer handler: the decoded JSON body in, (HTTP status, JSON reply) out
AnswerHandler = Callable[[Any], tuple[int, dict[str, Any]]]


@dataclass(frozen=True)
class ServerConfig:
    """Settings of the web server.

    Attributes:
        host: address to bind (``127.0.0.1``: this machine only; ``0.0.0.0``: the LAN).
        port: TCP port (0: a free one, printed at start-up and shown in ``status``).
        tls_cert, tls_key: PEM files; both given: HTTPS (and WSS) instead of HTTP.

    Access (every route): the token in the query (``?token=``), an ``X-Token`` header or the cookie the page
    sets; none: 401, a wrong one: 403. A request whose ``Origin`` is another site is refused too (403), so a
    page elsewhere cannot use the cookie of a browser that opened ours.
        max_body: bytes an answer's body may have (more: 413).
        frame_wait: seconds ``/api/frame`` waits for a newer frame before answering 204.
        jpeg_quality: quality (1-100) of the viewer's JPEG frames.
    """

    host: str = "127.0.0.1"
    port: int = 0
    tls_cert: str = ""
    tls_key: str = ""
    max_body: int = 64 * 1024
    frame_wait: float = 5.0
    jpeg_quality: int = 80

    def __post_init__(self) -> None:
        if not 0 <= self.port <= 65535:
            raise ValueError(f"port must be 0-65535, got {self.port}")
        if bool(self.tls_cert) != bool(self.tls_key):
            raise ValueError("tls_cert and tls_key go together (both PEM files, or neither)")
        if self.max_body < 1024 or not self.frame_wait > 0 or not 1 <= self.jpeg_quality <= 100:
            raise ValueError("max_body must be >= 1024 bytes, frame_wait > 0 s, jpeg_quality 1-100")


def request_view(req: AnnotationRequest) -> dict[str, Any]:
    """What a page gets of a request: id, image size (pixels) and URL, proposed boxes (xyxy pixels)."""
    return {"id": req.request_id, "width": req.image.width, "height": req.image.height,
            "image": f"/api/requests/{req.request_id}/image", "boxes": req.boxes.tolist(),
            "labels": list(req.labels), "scores": req.scores.tolist(), "reason": req.reason}


def encode_image(img: Image, fmt: str, quality: int = 90) -> bytes:
    """``img`` (rgb8, or jpeg passed through when ``fmt`` is JPEG) as PNG or JPEG bytes (Pillow)."""
    from PIL import Image as PILImage

    if img.encoding == "jpeg" and fmt == "JPEG":
        return np.asarray(img.data, np.uint8).tobytes()
    buf = io.BytesIO()
    PILImage.fromarray(img.to_array()).save(buf, fmt, **({"quality": quality} if fmt == "JPEG" else {}))
    return buf.getvalue()


class AnnotatorServer:
    """The web server (module doc). ``start()`` returns the URL to open (with the token).

    Args:
        config: settings.
        on_answer: called (off the loop) with each answer's decoded body.
        token: the access token (default: a new random one).
    """

    def __init__(self, config: ServerConfig, on_answer: AnswerHandler, token: str | None = None) -> None:
        self.config = config
        self.on_answer = on_answer
        self.token = token or secrets.token_urlsafe(24)
        self.refused: Counter[str] = Counter()  # by the server, before the queue: auth, body, json
        self.served: Counter[str] = Counter()
        self.url = ""
        self.port = 0
        self._requests: dict[str, dict[str, Any]] = {}  # id -> {"request", "view", "png"}
        self._classes: list[str] = []
        self._speech: deque[str] = deque(maxlen=20)
        self._frame: Image | None = None
        self._frame_index = -1  # frames received; the page asks for one newer than the last it drew
        self._frame_jpeg: tuple[int, bytes] | None = None
        self._dets: dict[str, Any] | None = None
        self._status: dict[str, Any] | None = None  # the robot's, as last polled (None: never)
        self._sockets: set[web.WebSocketResponse] = set()
        self._loop = asyncio.new_event_loop()
        self._thread = threading.Thread(target=self._loop.run_forever, name="annotator-web", daemon=True)
        self._runner: web.AppRunner | None = None
        self._new_frame: asyncio.Condition | None = None
        self._closing = False  # set by stop(): the viewer's waiting frame requests answer 204 at once

    # ---------------------------------------------------------------- life
    def start(self) -> str:
        """Bind and serve; returns the URL with the token (``http(s)://host:port/?token=...``)."""
        self._thread.start()
        asyncio.run_coroutine_threadsafe(self._start(), self._loop).result(timeout=30)
        return self.url

    async def _start(self) -> None:
        self._new_frame = asyncio.Condition()
        app = web.Application(middlewares=[self._auth], client_max_size=self.config.max_body)
        app.add_routes([web.get("/", self._index), web.get("/ws", self._ws),
                        web.get("/api/requests/{rid}/image", self._image), web.post("/api/answer", self._answer),
                        web.get("/api/frame", self._frame_handler), web.static("/static", STATIC)])
        app.on_shutdown.append(self._close_sockets)
        # at shutdown, a request still running gets 1 s (the viewer's long polls are woken by stop() first)
        self._runner = web.AppRunner(app, access_log=None, shutdown_timeout=1.0)
        await self._runner.setup()
        tls = None
        if self.config.tls_cert:
            tls = ssl.create_default_context(ssl.Purpose.CLIENT_AUTH)
            tls.load_cert_chain(self.config.tls_cert, self.config.tls_key)
        site = web.TCPSite(self._runner, self.config.host, self.config.port, ssl_context=tls)
        await site.start()
        server = site._server
        assert server is not None and server.sockets  # type: ignore[attr-defined]
        self.port = server.sockets[0].getsockname()[1]  # type: ignore[attr-defined]
        shown = "127.0.0.1" if self.config.host in ("", "0.0.0.0", "::") else self.config.host
        self.url = f"{'https' if tls else 'http'}://{shown}:{self.port}/?token={self.token}"

    def stop(self) -> None:
        """Close the sockets and the server, end the loop thread (within about 1 s)."""
        if self._runner is not None and self._thread.is_alive():
            self._closing = True
            asyncio.run_coroutine_threadsafe(self._notify_frame(), self._loop).result(timeout=5)
            try:
                asyncio.run_coroutine_threadsafe(self._runner.cleanup(), self._loop).result(timeout=5)
            except (TimeoutError, RuntimeError) as e:
                log.warning("annotator web server: %s at shutdown", e)
        if self._thread.is_alive():
            self._loop.call_soon_threadsafe(self._loop.stop)
            self._thread.join(timeout=5)

    async def _close_sockets(self, app: web.Application) -> None:
        for ws in list(self._sockets):
            await ws.close()

    # ---------------------------------------------------------------- from the module (any thread)
    def add_request(self, request: AnnotationRequest) -> None:
        """Show ``request`` on every page."""
        self._call(self._add_request, request)

    def withdraw(self, request_id: str, why: str) -> None:
        """Take a request off every page (answered, timed out, dropped), telling why."""
        self._call(self._withdraw, request_id, why)

    def set_frame(self, image: Image) -> None:
        """The viewer's newest camera frame (latest only)."""
        self._call(self._set_frame, image)

    def set_detections(self, dets: Detections) -> None:
        """The newest detections (drawn on the viewer) and the detector's class list (offered as labels)."""
        self._call(self._set_dets, dets)

    def speak(self, text: str) -> None:
        """What the robot says, shown on every page."""
        self._call(self._speak, text)

    def command(self, command: dict[str, str]) -> None:
        """A spoken annotation command (``{"command": "add"}``, ...) for every page to act on."""
        self._call(self._broadcast, {"type": "command", **command})

    def set_status(self, status: dict[str, Any]) -> None:
        """The robot's status summary (:mod:`r1det.web.peers`): pushed to every page if it changed."""
        self._call(self._set_status, status)

    def _call(self, fn: Callable[..., Any], *args: Any) -> None:
        if self._thread.is_alive() and not self._loop.is_closed():
            self._loop.call_soon_threadsafe(fn, *args)

    # ---------------------------------------------------------------- state (loop thread only)
    def _add_request(self, request: AnnotationRequest) -> None:
        view = request_view(request)
        self._requests[request.request_id] = {"request": request, "view": view, "png": None}
        self._broadcast({"type": "request", "request": view})

    def _withdraw(self, request_id: str, why: str) -> None:
        if self._requests.pop(request_id, None) is not None:
            self._broadcast({"type": "withdrawn", "id": request_id, "why": why})

    def _set_frame(self, image: Image) -> None:
        self._frame = image
        self._frame_index += 1
        asyncio.ensure_future(self._notify_frame(), loop=self._loop)

    async def _notify_frame(self) -> None:
        assert self._new_frame is not None
        async with self._new_frame:
            self._new_frame.notify_all()

    def _set_dets(self, dets: Detections) -> None:
        self._dets = {"image_seq": dets.image_seq, "boxes": np.round(dets.boxes, 1).tolist(),
                      "labels": list(dets.labels), "scores": np.round(dets.scores, 3).tolist()}
        if dets.classes and list(dets.classes) != self._classes:
            self._classes = list(dets.classes)
            self._broadcast({"type": "classes", "classes": self._classes})

    def _speak(self, text: str) -> None:
        self._speech.append(text)
        self._broadcast({"type": "speak", "text": text})

    def _set_status(self, status: dict[str, Any]) -> None:
        if status != self._status:
            self._status = status
            self.served["status_changes"] += 1
            self._broadcast({"type": "status", "status": status})

    def _broadcast(self, event: dict[str, Any]) -> None:
        data = json.dumps(event)
        for ws in list(self._sockets):
            if not ws.closed:
                asyncio.ensure_future(ws.send_str(data), loop=self._loop)

    # ---------------------------------------------------------------- HTTP
    @web.middleware
    async def _auth(self, request: web.Request, handler: Callable[[web.Request], Any]) -> web.StreamResponse:
        given = request.query.get("token") or request.headers.get("X-Token") or request.cookies.get(COOKIE)
        if not given:
            self.refused["no_token"] += 1
            return web.Response(status=401, text="401: a token is required\n")
        if not hmac.compare_digest(given.encode(), self.token.encode()):
            self.refused["wrong_token"] += 1
            return web.Response(status=403, text="403: wrong token\n")
        origin = request.headers.get("Origin")
        if origin is not None and urlsplit(origin).netloc != request.host:  # another site's page, with our cookie
            self.refused["other_origin"] += 1
            return web.Response(status=403, text="403: another origin\n")
        response = await handler(request)
        response.headers.setdefault("Cache-Control", "no-store")
        response.headers.setdefault("Referrer-Policy", "no-referrer")
        return response

    async def _index(self, request: web.Request) -> web.StreamResponse:
        response = web.FileResponse(STATIC / "index.html")
        response.headers["Content-Security-Policy"] = (
            "default-src 'self'; img-src 'self' blob: data:; connect-src 'self'; style-src 'self'")
        response.set_cookie(COOKIE, self.token, httponly=True, samesite="Strict",
                            secure=bool(self.config.tls_cert))
        self.served["page"] += 1
        return response

    async def _image(self, request: web.Request) -> web.StreamResponse:
        entry = self._requests.get(request.match_info["rid"])
        if entry is None:
            return web.json_response({"error": "no such open request"}, status=404)
        if entry["png"] is None:
            entry["png"] = await self._loop.run_in_executor(None, encode_image, entry["request"].image, "PNG")
        return web.Response(body=entry["png"], content_type="image/png")

    async def _answer(self, request: web.Request) -> web.StreamResponse:
        try:
            raw = await request.read()
        except web.HTTPRequestEntityTooLarge:
            self.refused["body_too_large"] += 1
            return web.json_response({"error": f"the answer is larger than {self.config.max_body} bytes"},
                                     status=413)
        try:
            body = json.loads(raw)
        except (ValueError, UnicodeDecodeError) as e:
            self.refused["not_json"] += 1
            return web.json_response({"error": f"the answer is not JSON: {e}"}, status=400)
        status, reply = await self._loop.run_in_executor(None, self.on_answer, body)
        return web.json_response(reply, status=status)

    async def _frame_handler(self, request: web.Request) -> web.StreamResponse:
        try:
            after = int(request.query.get("after", "-1"))
        except ValueError:
            return web.json_response({"error": "after must be an integer (a frame index)"}, status=400)
        assert self._new_frame is not None
        async with self._new_frame:
            try:
                news = self._new_frame.wait_for(lambda: self._closing or self._frame_index > after)
                await asyncio.wait_for(news, self.config.frame_wait)
            except TimeoutError:
                return web.Response(status=204)
            if self._closing:
                return web.Response(status=204)
        frame, index = self._frame, self._frame_index
        assert frame is not None
        if self._frame_jpeg is None or self._frame_jpeg[0] != index:
            data = await self._loop.run_in_executor(None, encode_image, frame, "JPEG", self.config.jpeg_quality)
            self._frame_jpeg = (index, data)
        self.served["frames"] += 1
        headers = {"X-Frame": str(index), "X-Seq": str(frame.seq), "X-Width": str(frame.width),
                   "X-Height": str(frame.height), "X-Detections": json.dumps(self._dets)}
        return web.Response(body=self._frame_jpeg[1], content_type="image/jpeg", headers=headers)

    async def _ws(self, request: web.Request) -> web.StreamResponse:
        ws = web.WebSocketResponse(heartbeat=20)
        await ws.prepare(request)
        self._sockets.add(ws)
        self.served["websockets"] += 1
        await ws.send_json({"type": "state", "requests": [e["view"] for e in self._requests.values()],
                            "classes": self._classes, "speech": list(self._speech), "status": self._status})
        try:
            async for msg in ws:  # the page sends nothing; reading keeps the socket alive until it closes
                if msg.type == WSMsgType.ERROR:
                    break
        finally:
            self._sockets.discard(ws)
        return ws

    def stats(self) -> dict[str, Any]:
        """Pages, websockets, frames and status changes served; refusals before the queue (token, body size, JSON)."""
        return {"served": dict(self.served), "refused": dict(self.refused), "connected": len(self._sockets)}
