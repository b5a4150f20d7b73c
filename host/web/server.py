"""The live view's server: aiohttp in a thread of its own with an event loop of its own, so
that nothing it does runs in the haptic loop's event loop. It reads only what the device
publishes (``HapticDevice.snapshot()``, sampled ``PUBLISH_HZ`` times a second while a page is
connected, encoded once and sent to every page over a websocket) and applies an edited scene
only through ``HapticDevice.set_scene`` (the checks of a scene file and the stability guard).

Endpoints (JSON unless said otherwise):

- ``GET /``: the page; ``GET /static/...``: its scripts and styles (three.js vendored);
- ``GET /ws``: a websocket of ``{"kind": "snapshot", ...}`` messages (``model.encode_snapshot``);
- ``GET /api/info``: the device (``model.device_info``), the effect types, the scene;
- ``GET /api/snapshot``: one snapshot;
- ``GET /api/scene``: the running scene as a doc, its TOML and its pixel grids' effect maps;
- ``POST /api/apply`` ``{"doc": ...}`` or ``{"toml": "..."}``: apply to the running loop;
- ``POST /api/validate`` ``{"doc": ..., "point_m": [...]}``: the parameters at a point;
- ``POST /api/export`` ``{"doc": ...}``: the doc as TOML; ``POST /api/import`` ``{"toml"}``.

A refused request answers 400 with ``{"ok": false, "error": "<one line>"}``. Writes need
``Content-Type: application/json`` and, when the browser sends one, an ``Origin`` of this
server: another web site cannot change the scene through a page the user has open.
"""

from __future__ import annotations

import asyncio
import contextlib
import copy
import json
import threading
from pathlib import Path
from typing import Any

from aiohttp import WSMsgType, web

from host.rendering.registry import available_effect_types
from host.web import model as wm
from protocol.errors import ConfigurationError, HapticError

STATIC_DIR = Path(__file__).resolve().parent / "static"
#: snapshots a second sent to each page (the page draws once per snapshot: enough for the eye,
#: and what a browser without a GPU spends drawing in software scales with it)
PUBLISH_HZ = 25.0
#: how long ``start`` waits for the server to listen
START_TIMEOUT_S = 10.0


def _dumps(obj: Any) -> str:
    return json.dumps(obj, separators=(",", ":"), allow_nan=False)


class WebView:
    """The live view of one ``HapticDevice``, served at ``url`` from its own thread."""

    def __init__(self, dev, host: str = "127.0.0.1", port: int = 0) -> None:
        self.dev = dev
        self.host = host
        self.port = port
        #: the view's own copy of the device model (drawing never touches the loop's)
        self.model = copy.deepcopy(dev.model)
        self.dim = self.model.scene_dim
        self.info = wm.device_info(
            self.model,
            name=dev.device_name,
            dim=self.dim,
            joint_units=dev.joint_units,
            publish_hz=PUBLISH_HZ,
        )
        self._thread: threading.Thread | None = None
        self._loop: asyncio.AbstractEventLoop | None = None
        self._stopping: asyncio.Event | None = None
        self._ready = threading.Event()
        self._error: BaseException | None = None
        self._clients: set[web.WebSocketResponse] = set()
        # the scene as the view knows it: (run, version) it was read at, doc, effect maps
        self._scene_key: tuple[int, int] | None = None
        self._doc: dict[str, Any] | None = None
        self._maps: list[dict[str, Any]] = []
        #: docs of the scenes this view applied, by the id of the scene object
        self._applied: dict[int, dict[str, Any]] = {}
        self.published = 0

    @property
    def url(self) -> str:
        host = f"[{self.host}]" if ":" in self.host else self.host
        return f"http://{host}:{self.port}/"

    # ---- the thread ---------------------------------------------------------------------------

    def start(self) -> WebView:
        """Serve from a new thread; returns once listening (ConfigurationError if it
        cannot bind, e.g. the port is taken)."""
        self._thread = threading.Thread(target=self._main, name="hapticnet-web", daemon=True)
        self._thread.start()
        if not self._ready.wait(START_TIMEOUT_S):
            raise HapticError(f"the live view did not start within {START_TIMEOUT_S:g} s")
        if self._error is not None:
            exc = self._error
            why = (exc.strerror if isinstance(exc, OSError) else None) or str(exc)
            raise ConfigurationError(
                f"cannot serve the live view on {self.host}:{self.port}: {why}"
            ) from None
        return self

    def stop(self) -> None:
        """Close every page's websocket and the server; idempotent."""
        loop, stopping = self._loop, self._stopping
        if loop is not None and stopping is not None and not loop.is_closed():
            with contextlib.suppress(RuntimeError):
                loop.call_soon_threadsafe(stopping.set)
        if self._thread is not None:
            self._thread.join(5.0)
            self._thread = None

    def _main(self) -> None:
        loop = asyncio.new_event_loop()
        self._loop = loop
        try:
            loop.run_until_complete(self._serve())
        except BaseException as exc:  # reported to start()
            self._error = exc
        finally:
            self._ready.set()
            loop.close()

    async def _serve(self) -> None:
        self._stopping = asyncio.Event()
        app = self.make_app()
        runner = web.AppRunner(app, access_log=None, handle_signals=False)
        await runner.setup()
        try:
            site = web.TCPSite(runner, self.host, self.port)
            await site.start()
            addresses = runner.addresses
            if addresses:
                self.port = int(addresses[0][1])
            self._ready.set()
            publisher = asyncio.create_task(self._publish())
            await self._stopping.wait()
            publisher.cancel()
            with contextlib.suppress(asyncio.CancelledError):
                await publisher
            for ws in list(self._clients):
                with contextlib.suppress(Exception):
                    await ws.close()
        finally:
            await runner.cleanup()

    # ---- what is published ----------------------------------------------------------------------

    def _refresh_scene(self, snapshot) -> None:
        """Read the running scene again when a run started or a scene was applied."""
        run = self.dev.current_run or self.dev.last_run
        scene = run.scene if run is not None else None
        key = (id(run), snapshot.scene_version)
        if scene is None or key == self._scene_key:
            return
        self._scene_key = key
        doc = self._applied.get(id(scene))
        if doc is None:
            doc = wm.scene_doc(scene)
        self._doc = doc
        try:  # the view's own copy, for the effect maps
            own = wm.scene_from_doc(doc, self.dim) if doc.get("effects") else None
        except HapticError:
            own = None
        self._maps = wm.effect_maps(own) if own is not None else []

    def snapshot_message(self) -> dict[str, Any]:
        snap = self.dev.snapshot()
        self._refresh_scene(snap)
        msg = wm.encode_snapshot(snap, self.model, self._doc)
        msg["kind"] = "snapshot"
        return msg

    async def _publish(self) -> None:
        period = 1.0 / PUBLISH_HZ
        loop = asyncio.get_running_loop()
        next_t = loop.time()
        while True:
            next_t += period
            delay = next_t - loop.time()
            if delay > 0:
                await asyncio.sleep(delay)
            else:
                next_t = loop.time()
            if not self._clients:
                continue
            text = _dumps(self.snapshot_message())
            self.published += 1
            clients = list(self._clients)
            results = await asyncio.gather(
                *(ws.send_str(text) for ws in clients), return_exceptions=True
            )
            for ws, r in zip(clients, results, strict=True):
                if isinstance(r, BaseException):
                    self._clients.discard(ws)

    # ---- the application -----------------------------------------------------------------------

    def make_app(self) -> web.Application:
        app = web.Application(client_max_size=4 * 1024 * 1024)
        app.router.add_get("/", self._index)
        app.router.add_get("/ws", self._ws)
        app.router.add_get("/api/info", self._info)
        app.router.add_get("/api/snapshot", self._snapshot)
        app.router.add_get("/api/scene", self._scene)
        app.router.add_post("/api/apply", self._apply)
        app.router.add_post("/api/validate", self._validate)
        app.router.add_post("/api/export", self._export)
        app.router.add_post("/api/import", self._import)
        app.router.add_static("/static", STATIC_DIR, show_index=False)
        return app

    async def _index(self, request: web.Request) -> web.StreamResponse:
        return web.FileResponse(STATIC_DIR / "index.html")

    async def _ws(self, request: web.Request) -> web.StreamResponse:
        ws = web.WebSocketResponse(heartbeat=10.0)
        await ws.prepare(request)
        self._clients.add(ws)
        try:
            async for msg in ws:  # the page sends nothing we need; read until it closes
                if msg.type == WSMsgType.ERROR:
                    break
        finally:
            self._clients.discard(ws)
        return ws

    def _scene_payload(self) -> dict[str, Any]:
        doc = self._doc
        text = None
        if doc is not None:
            try:
                text = wm.doc_to_toml(doc)
            except HapticError:
                text = None
        return {
            "doc": doc,
            "toml": text,
            "maps": self._maps,
            "version": None if self._scene_key is None else self._scene_key[1],
        }

    async def _info(self, request: web.Request) -> web.Response:
        self.snapshot_message()  # reads the scene too
        body = dict(self.info)
        body["effect_types"] = list(available_effect_types())
        body["scene"] = self._scene_payload()
        return _json(body)

    async def _snapshot(self, request: web.Request) -> web.Response:
        return _json(self.snapshot_message())

    async def _scene(self, request: web.Request) -> web.Response:
        self.snapshot_message()
        return _json(self._scene_payload())

    async def _body(self, request: web.Request) -> dict[str, Any]:
        origin = request.headers.get("Origin")
        if origin is not None and origin.split("://", 1)[-1] != request.host:
            raise web.HTTPForbidden(text="writes only from the live view's own page")
        if request.content_type != "application/json":
            raise ConfigurationError("send JSON (Content-Type: application/json)")
        try:
            body = await request.json()
        except ValueError as exc:
            raise ConfigurationError(f"the request is not valid JSON: {exc}") from None
        if not isinstance(body, dict):
            raise ConfigurationError("the request must be a JSON object")
        return body

    def _doc_of(self, body: dict[str, Any]) -> dict[str, Any]:
        if "toml" in body:
            return wm.doc_from_toml(body["toml"], self.dim)
        doc = body.get("doc")
        if not isinstance(doc, dict):
            raise ConfigurationError("give the scene as 'doc' (a scene table) or 'toml' (text)")
        doc = dict(doc)
        doc["dim"] = self.dim
        return doc

    async def _apply(self, request: web.Request) -> web.Response:
        try:
            doc = self._doc_of(await self._body(request))
            if not doc.get("effects"):
                doc = {**doc, "effects": []}
                scene = _empty_scene(doc, self.dim)
            else:
                scene = wm.scene_from_doc(doc, self.dim)
            self._applied[id(scene)] = doc
            name = self.dev.set_scene(scene)
        except HapticError as exc:
            return _refused(exc)
        return _json({"ok": True, "scene": name})

    async def _validate(self, request: web.Request) -> web.Response:
        try:
            body = await self._body(request)
            doc = self._doc_of(body)
            point = body.get("point_m")
            if not isinstance(point, list):
                raise ConfigurationError("give the point as 'point_m': a list of metres")
            if not doc.get("effects"):
                result = {"point_m": point, "effects": [], "force_n": [0.0] * self.dim}
            else:
                result = wm.inspect_at(doc, point, self.dim)
        except HapticError as exc:
            return _refused(exc)
        return _json({"ok": True, **result})

    async def _export(self, request: web.Request) -> web.Response:
        try:
            doc = self._doc_of(await self._body(request))
            text = wm.doc_to_toml(doc)
            if doc.get("effects"):
                wm.scene_from_doc(doc, self.dim)  # export only what would load
        except HapticError as exc:
            return _refused(exc)
        return _json({"ok": True, "toml": text})

    async def _import(self, request: web.Request) -> web.Response:
        try:
            body = await self._body(request)
            doc = wm.doc_from_toml(body.get("toml"), self.dim)
        except HapticError as exc:
            return _refused(exc)
        return _json({"ok": True, "doc": doc})


def _empty_scene(doc: dict[str, Any], dim: int):
    """Free space: what "Reset" and then "Apply" give (a scene file needs one effect)."""
    from host.rendering.scene import Scene

    return Scene(str(doc.get("name") or "free space"), dim, [])


def _json(body: Any, status: int = 200) -> web.Response:
    return web.Response(text=_dumps(body), status=status, content_type="application/json")


def _refused(exc: BaseException) -> web.Response:
    text = " ".join(str(exc).split())  # one line
    return _json({"ok": False, "error": text}, status=400)
