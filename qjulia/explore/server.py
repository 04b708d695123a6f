"""The explorer's web server: a Starlette application (:func:`create_app`) run by uvicorn
(:func:`serve`).

Routes: ``/`` the page and ``/static/NAME`` its files (package data, a fixed list);
``/api/state`` the scene to start from; ``/api/cmap.png`` the (Re c, |Im c|) map's plane;
``/api/kind`` connected or dust; ``POST /api/save`` the scene as TOML into the output
folder; ``POST /api/export`` an export job, ``/api/jobs/ID`` its progress and result,
``POST /api/jobs/ID/cancel``; ``/files/NAME`` a file of the output folder; ``/api/stats``
the server's frame counters; ``/ws`` the frames (WebSocket).

Frames: the page sends ``{"type": "view", "gen": N, "scene": {...}, "orbit": [az, el]}``
(the scene in :meth:`Scene.to_dict` form) whenever the view changes; N grows with every
request. For each client one frame renders at a time, in a worker thread: the newest
request gets a coarse frame (:func:`qjulia.explore.state.coarse_scene`) at once, then,
when no newer request has come for REST_S seconds, the full frame, which is abandoned as
soon as a newer request arrives (:class:`qjulia.explore.frames.Stale`). Requests
superseded before they were drawn and abandoned frames are counted as dropped. Each frame
is a text message ``{"type": "frame", "gen", "level": "coarse"|"full", ...}`` followed by
a binary message with the PNG; a refused request gets ``{"type": "error", "gen",
"message"}``.

Security: every request's Host must be the server's own address (a DNS-rebinding page
sends its own name) and a request's Origin, when there is one (browsers send it on
WebSockets and POSTs), the server's own origin; POSTs take application/json only (a
cross-site form cannot send it without a preflight, which is refused). Files are read and
written only inside the output folder, by plain names. Every size a request can ask for is
bounded by :class:`qjulia.explore.state.Limits`.
"""
from __future__ import annotations

import asyncio
import contextlib
import json
import logging
import math
import threading
import time
from concurrent.futures import ThreadPoolExecutor
from dataclasses import dataclass, field
from importlib import resources
from pathlib import Path

from ..march.camera import PinholeCamera
from ..scene import MATERIALS, Scene
from .frames import FrameCache, Stale, render_frame
from .jobs import ExportJob
from .state import (Limits, RequestError, coarse_scene, inside, print_scene, safe_name, scene_state, scene_toml,
                    view_scene)

__all__ = ["create_app", "serve", "Config", "REST_S", "STATIC_FILES"]

log = logging.getLogger(__name__)

#: seconds without a newer request after which the full frame is drawn
REST_S = 0.12
#: the page's files (package data in qjulia/explore/static) and their types
STATIC_FILES = {"index.html": "text/html; charset=utf-8", "explore.js": "text/javascript; charset=utf-8",
                "explore.css": "text/css; charset=utf-8"}
#: the map's plane image: the largest side, and the critical-orbit iterations
CMAP_MAX_SIDE = 1024
CMAP_ITERATIONS = 256
#: the quality names a view may ask for (qjulia render --quality)
QUALITIES = ("draft", "good", "high", "best")


@dataclass
class Config:
    """scene: the scene to start from; out: the output folder (created); host, port: the
    address the server answers as (port 0: the one uvicorn binds, set once it listens);
    limits; workers: render threads shared by the clients; validate: run the quick
    validation after an export; engine: when given (``--workers`` / ``--scheduler``), exports
    are meshed in bricks on it (:func:`qjulia.distributed.meshjob.mesh_bricked`), as
    ``qjulia mesh`` does."""
    scene: Scene
    out: Path
    host: str = "127.0.0.1"
    port: int = 8765
    limits: Limits = field(default_factory=Limits)
    workers: int = 2
    validate: bool = True
    engine: object | None = None   # a qjulia.distributed engine: exports are meshed in bricks on it
    source: str | None = None   # the scene file it was loaded from (shown on the page)


def _loopback(host: str) -> bool:
    return host in ("127.0.0.1", "localhost", "::1", "[::1]") or host.startswith("127.")


def allowed_hosts(cfg: Config) -> set[str]:
    """The Host names the server answers to: its bind address, and for a loopback or
    wildcard bind the loopback names (lower case, IPv6 in brackets)."""
    h = cfg.host.lower()
    names = {f"[{h}]" if ":" in h and not h.startswith("[") else h}
    if _loopback(h) or h in ("0.0.0.0", "::"):
        names |= {"127.0.0.1", "localhost", "[::1]"}
    if h in ("0.0.0.0", "::"):   # every interface: also this machine's own name and addresses
        names |= _own_names()
    names -= {"0.0.0.0", "[::]"}
    return names


def _own_names() -> set[str]:
    import socket
    names = {socket.gethostname().lower(), socket.getfqdn().lower()}
    try:
        for *_, addr in socket.getaddrinfo(socket.gethostname(), None):
            ip = addr[0].lower()
            names.add(f"[{ip}]" if ":" in ip else ip)
    except OSError:
        pass
    return {n for n in names if n}


def _split_host(value: str) -> tuple[str, int | None]:
    value = value.strip().lower()
    if value.startswith("["):
        end = value.find("]")
        if end < 0:
            return value, None
        name, rest = value[:end + 1], value[end + 1:]
    else:
        name, _, port = value.partition(":")
        rest = ":" + port if port else ""
    if not rest:
        return name, None
    if not rest.startswith(":") or not rest[1:].isdigit():
        return name, -1
    return name, int(rest[1:])


def host_ok(cfg: Config, host: str | None) -> bool:
    """Whether a Host header names this server (its name and, when given, its port)."""
    if not host:
        return False
    name, port = _split_host(host)
    return name in allowed_hosts(cfg) and (port is None or port == cfg.port)


def origin_ok(cfg: Config, origin: str) -> bool:
    """Whether an Origin header is this server's own origin (http://HOST:PORT)."""
    o = origin.strip().lower()
    if not o.startswith("http://"):
        return False
    rest = o[len("http://"):]
    if "/" in rest:
        return False
    name, port = _split_host(rest)
    return name in allowed_hosts(cfg) and port == cfg.port


def security_headers(host: str) -> dict[str, str]:
    """The headers of every HTTP response, for a page served as host (an allowed Host): a
    Content-Security-Policy that lets the page load only its own scripts, styles and images
    (frames arrive as blob: URLs) and connect only back to this server, and refuses framing."""
    return {"content-security-policy": f"default-src 'self'; img-src 'self' blob: data:; "
                                       f"connect-src 'self' ws://{host}; frame-ancestors 'none'; base-uri 'none'; "
                                       "form-action 'none'",
            "x-frame-options": "DENY", "x-content-type-options": "nosniff", "referrer-policy": "no-referrer"}


class GuardMiddleware:
    """Refuses (403, or a WebSocket closed before it opens) every request whose Host is not
    the server's or whose Origin, when present, is not the server's own origin."""

    def __init__(self, app, cfg: Config):
        self.app, self.cfg = app, cfg

    async def __call__(self, scope, receive, send):
        if scope["type"] not in ("http", "websocket"):
            return await self.app(scope, receive, send)
        headers = {k.decode("latin-1").lower(): v.decode("latin-1") for k, v in scope.get("headers", [])}
        ok = host_ok(self.cfg, headers.get("host"))
        origin = headers.get("origin")
        if ok and origin is not None:
            ok = origin_ok(self.cfg, origin)
        if ok and scope["type"] == "websocket" and origin is None:
            ok = False   # browsers always send it on a WebSocket; a page of another site cannot forge it
        if ok and scope["type"] == "websocket":
            return await self.app(scope, receive, send)
        if ok:   # every response: no framing by other pages, no type sniffing, the page's own sources
            extra = [(k.encode(), v.encode()) for k, v in security_headers(headers["host"]).items()]

            async def send_with_headers(message):
                if message["type"] == "http.response.start":
                    message = {**message, "headers": [*message.get("headers", []), *extra]}
                await send(message)
            return await self.app(scope, receive, send_with_headers)
        if scope["type"] == "websocket":
            await send({"type": "websocket.close", "code": 1008})
            return
        body = b"forbidden: this explorer answers only to its own address\n"
        await send({"type": "http.response.start", "status": 403,
                    "headers": [(b"content-type", b"text/plain; charset=utf-8"),
                                (b"content-length", str(len(body)).encode())]})
        await send({"type": "http.response.body", "body": body})


@dataclass
class Counters:
    """The server's frame counters (``/api/stats``)."""
    coarse: int = 0
    full: int = 0
    dropped: int = 0
    errors: int = 0
    clients: int = 0
    peak_clients: int = 0


class _Client:
    """One WebSocket client's newest request and its generation."""

    def __init__(self):
        self.gen = -1
        self.pending: dict | None = None
        self.wake = asyncio.Event()
        self.closed = False

    def stale_for(self, gen: int):
        return lambda: self.closed or self.gen != gen


def create_app(cfg: Config):
    """The Starlette application of the explorer for cfg (see the module's docstring)."""
    from starlette.applications import Starlette
    from starlette.requests import Request
    from starlette.responses import FileResponse, JSONResponse, Response
    from starlette.routing import Route, WebSocketRoute
    from starlette.websockets import WebSocket, WebSocketDisconnect

    limits = cfg.limits
    cfg.out = Path(cfg.out)
    cfg.out.mkdir(parents=True, exist_ok=True)
    root = cfg.out.resolve()
    cache = FrameCache()
    pool = ThreadPoolExecutor(max_workers=max(1, cfg.workers), thread_name_prefix="qjulia-frame")
    counters = Counters()
    jobs: dict[str, ExportJob] = {}
    lock = threading.Lock()
    static = resources.files(__package__) / "static"

    def error(status: int, message: str):
        return JSONResponse({"error": message}, status_code=status)

    async def body_json(request: Request):
        if request.headers.get("content-type", "").split(";")[0].strip().lower() != "application/json":
            raise _HTTPError(415, "expected Content-Type: application/json")
        n = request.headers.get("content-length")
        if n is not None and (not n.isdigit() or int(n) > limits.max_message):
            raise _HTTPError(413, f"request body over {limits.max_message} bytes")
        data = bytearray()
        async for chunk in request.stream():
            data += chunk
            if len(data) > limits.max_message:
                raise _HTTPError(413, f"request body over {limits.max_message} bytes")
        try:
            return json.loads(data)
        except (ValueError, RecursionError):
            raise _HTTPError(400, "malformed JSON") from None

    def guarded(fn):
        async def handler(request: Request):
            try:
                return await fn(request)
            except _HTTPError as e:
                return error(e.status, e.message)
            except RequestError as e:
                return error(400, str(e))
        return handler

    async def page(request: Request):
        return Response((static / "index.html").read_bytes(), media_type=STATIC_FILES["index.html"],
                        headers={"cache-control": "no-store"})

    async def static_file(request: Request):
        name = request.path_params["name"]
        if name not in STATIC_FILES:
            return error(404, "not found")
        return Response((static / name).read_bytes(), media_type=STATIC_FILES[name],
                        headers={"cache-control": "no-store"})

    async def state(request: Request):
        st = scene_state(cfg.scene)
        from ..rendering.cmap import CMAP_IM, CMAP_RE
        st.update({"materials": list(MATERIALS), "qualities": list(QUALITIES), "source": cfg.source,
                   "cmap": {"re": list(CMAP_RE), "im": list(CMAP_IM)},
                   "escape_radius": cfg.scene.julia.escape_radius,
                   "limits": {"max_side": limits.max_side, "coarse_side": limits.coarse_side,
                              "max_resolution": limits.max_resolution, "max_fps": limits.max_fps}})
        return JSONResponse(st)

    def _int_param(request, key, default, lo, hi):
        v = request.query_params.get(key)
        if v is None:
            return default
        if not v.isdigit() or not lo <= int(v) <= hi:
            raise _HTTPError(400, f"{key}: expected an integer in [{lo}, {hi}]")
        return int(v)

    async def cmap_png(request: Request):
        w = _int_param(request, "w", 540, 16, CMAP_MAX_SIDE)
        h = _int_param(request, "h", 260, 16, CMAP_MAX_SIDE)

        def make():
            import numpy as np

            from ..fractal.classify import critical_escape
            from ..rendering.cmap import CMAP_IM, CMAP_RE, plane_colors
            from ..rendering.image import encode_png
            (r0, r1), (i0, i1) = CMAP_RE, CMAP_IM
            re = r0 + (np.arange(w) + 0.5) / w * (r1 - r0)
            im = i1 - (np.arange(h) + 0.5) / h * (i1 - i0)
            return encode_png(plane_colors(critical_escape(re[None, :], im[:, None], CMAP_ITERATIONS),
                                           CMAP_ITERATIONS))
        png = await asyncio.get_running_loop().run_in_executor(pool, make)
        return Response(png, media_type="image/png", headers={"cache-control": "max-age=3600"})

    def _float_param(request, key):
        v = request.query_params.get(key)
        try:
            x = float(v)
        except (TypeError, ValueError):
            raise _HTTPError(400, f"{key}: expected a number") from None
        if not math.isfinite(x) or abs(x) > 1000:
            raise _HTTPError(400, f"{key}: expected a number within +-1000")
        return x

    async def kind(request: Request):
        from ..fractal.classify import escape_radius, is_dust
        re, im = _float_param(request, "re"), abs(_float_param(request, "im"))
        c = (re, im, 0.0, 0.0)
        return JSONResponse({"re": re, "im": im, "dust": is_dust(c), "escape_radius": escape_radius(c)})

    async def save(request: Request):
        msg = await body_json(request)
        if not isinstance(msg, dict):
            raise RequestError("expected an object")
        name = safe_name(msg.get("name", "scene"), ".toml")
        scene = view_scene(msg, limits)
        text = scene_toml(scene)
        from ..io.files import write_atomic
        path = inside(root, name)
        await asyncio.get_running_loop().run_in_executor(pool, write_atomic, path, text.encode())
        return JSONResponse({"file": name, "url": f"/files/{name}", "toml": text})

    async def export(request: Request):
        msg = await body_json(request)
        if not isinstance(msg, dict):
            raise RequestError("expected an object")
        name = safe_name(msg.get("name", "print"))
        scene = print_scene(view_scene(msg, limits), msg, limits)
        with lock:
            running = sum(j.state == "running" for j in jobs.values())
            if running >= limits.max_jobs:
                raise _HTTPError(429, f"{running} export job{'s' if running != 1 else ''} running already; "
                                      "wait for it or cancel it")
            job = ExportJob(scene, root / "exports", name, validate=cfg.validate, engine=cfg.engine)
            jobs[job.id] = job
            while len(jobs) > 32:   # the oldest finished ones go
                old = next((k for k, j in jobs.items() if j.state != "running"), None)
                if old is None:
                    break
                del jobs[old]
        job.folder = inside(root, f"exports/{job.id}")
        job.start()
        return JSONResponse({"id": job.id, "status": f"/api/jobs/{job.id}"})

    def _job(request) -> ExportJob:
        job = jobs.get(request.path_params["id"])
        if job is None:
            raise _HTTPError(404, "no such job")
        return job

    async def job_status(request: Request):
        job = _job(request)
        st = job.status()
        if st["result"]:
            base = f"/files/exports/{job.id}/"
            r = dict(st["result"])
            r["urls"] = {k: base + v for k, v in r["files"].items()}
            for k in ("preview", "overlay"):
                if r.get(k):
                    r[k + "_url"] = base + r[k]
            st["result"] = r
        return JSONResponse(json.loads(json.dumps(st, default=_plain)))

    async def job_cancel(request: Request):
        job = _job(request)
        job.cancel()
        return JSONResponse({"id": job.id, "state": job.state})

    async def files(request: Request):
        path = inside(root, request.path_params["path"])
        if not path.is_file():
            return error(404, "not found")
        download = path.suffix.lower() in (".stl", ".3mf", ".glb", ".toml", ".json")
        return FileResponse(path, filename=path.name if download else None,
                            content_disposition_type="attachment" if download else "inline",
                            headers={"cache-control": "no-store"})

    async def stats(request: Request):
        return JSONResponse(vars(counters))

    async def frames(ws: WebSocket):
        if counters.clients >= limits.max_clients:
            await ws.close(code=1013)
            return
        await ws.accept()
        counters.clients += 1
        counters.peak_clients = max(counters.peak_clients, counters.clients)
        client = _Client()
        loop = asyncio.get_running_loop()

        async def send_frame(gen, level, fr):
            cam = fr.scene.camera
            pin = PinholeCamera.from_spec(cam, fr.width, fr.height)
            meta = {"type": "frame", "gen": gen, "level": level, "width": fr.width, "height": fr.height,
                    "ms": fr.ms, "iterations": fr.iterations, "hit_fraction": fr.hit_fraction,
                    "camera": {"position": list(cam.position), "look_at": list(cam.look_at), "up": list(cam.up),
                               "distance": cam.distance, "fov": cam.fov, "view_fov": cam.view_fov,
                               "zoom": cam.zoom, "right": [float(x) for x in pin.right],
                               "up_vector": [float(x) for x in pin.up]}}
            if fr.warnings:
                meta["warnings"] = fr.warnings
            if fr.quality is not None:
                meta["quality"] = {k: fr.quality[k] for k in ("ssaa", "pixel_eps", "iterations", "predicted_psnr_db")}
            await ws.send_text(json.dumps(meta))
            await ws.send_bytes(fr.png)

        async def draw(gen, scene, quality, cancel):
            """The frame, in a worker thread; with cancel, abandoned (None) once a newer request
            came (coarse frames are not: while the view moves each one is the newest drawn)."""
            stale = client.stale_for(gen) if cancel else (lambda: client.closed)
            try:
                return await loop.run_in_executor(pool, lambda: render_frame(scene, cache, stale=stale,
                                                                             quality=quality, fast=not cancel))
            except Stale:
                counters.dropped += 1
                return None

        async def worker():
            last = 0.0
            while True:
                await client.wake.wait()
                wait = last + 1.0 / limits.max_fps - time.perf_counter()   # the frame rate bound:
                if wait > 0:                                              # newer requests coalesce
                    await asyncio.sleep(wait)
                client.wake.clear()
                msg, client.pending = client.pending, None
                if msg is None:
                    continue
                gen = msg["gen"]
                try:
                    scene = view_scene(msg, limits)
                    quality = msg.get("quality")
                    if quality is not None and quality not in QUALITIES:
                        raise RequestError(f"quality: one of {', '.join(QUALITIES)} or null, got {quality!r}"[:200])
                except RequestError as e:
                    counters.errors += 1
                    await ws.send_text(json.dumps({"type": "error", "gen": gen, "message": str(e)}))
                    continue
                last = time.perf_counter()
                if not msg.get("full_only"):
                    fr = await draw(gen, coarse_scene(scene, limits.coarse_side), None, False)
                    if fr is None:
                        continue
                    counters.coarse += 1
                    await send_frame(gen, "coarse", fr)
                    try:   # the view rests: no newer request for REST_S
                        await asyncio.wait_for(client.wake.wait(), REST_S)
                        continue
                    except asyncio.TimeoutError:
                        pass
                if client.gen != gen:
                    continue
                fr = await draw(gen, scene, quality, True)
                if fr is not None:
                    counters.full += 1
                    await send_frame(gen, "full", fr)

        async def receiver():
            while True:
                text = await ws.receive_text()
                if len(text) > limits.max_message:
                    await ws.close(code=1009)
                    return
                try:
                    msg = json.loads(text)
                except (ValueError, RecursionError):
                    msg = None
                gen = msg.get("gen") if isinstance(msg, dict) else None
                if (not isinstance(msg, dict) or msg.get("type") != "view" or isinstance(gen, bool)
                        or not isinstance(gen, int) or gen <= client.gen):
                    counters.errors += 1
                    await ws.send_text(json.dumps({"type": "error", "gen": gen if isinstance(gen, int) else None,
                                                   "message": "expected {\"type\": \"view\", \"gen\": N} with N "
                                                              "growing"}))
                    continue
                if client.pending is not None:
                    counters.dropped += 1   # superseded before it was drawn
                client.gen, client.pending = gen, msg
                client.wake.set()

        tasks = [asyncio.ensure_future(receiver()), asyncio.ensure_future(worker())]
        try:
            done, _ = await asyncio.wait(tasks, return_when=asyncio.FIRST_COMPLETED)
            for t in done:   # a client that vanished ends here; anything else is logged
                e = t.exception()
                if e is not None and not isinstance(e, (WebSocketDisconnect, RuntimeError, ConnectionError)):
                    log.warning("explore: a client's connection failed: %s: %s", type(e).__name__, e)
            if not tasks[0].done():   # the worker failed, the client is still there
                with contextlib.suppress(Exception):
                    await ws.close(code=1011)
        finally:   # no await here: the server may be cancelling this handler
            client.closed = True   # a frame of this client still rendering stops at its next chunk
            for t in tasks:
                t.cancel()
            counters.clients -= 1

    routes = [
        Route("/", page),
        Route("/static/{name}", static_file),
        Route("/api/state", state),
        Route("/api/cmap.png", guarded(cmap_png)),
        Route("/api/kind", guarded(kind)),
        Route("/api/save", guarded(save), methods=["POST"]),
        Route("/api/export", guarded(export), methods=["POST"]),
        Route("/api/jobs/{id}", guarded(job_status)),
        Route("/api/jobs/{id}/cancel", guarded(job_cancel), methods=["POST"]),
        Route("/api/stats", stats),
        Route("/files/{path:path}", guarded(files)),
        WebSocketRoute("/ws", frames),
    ]
    @contextlib.asynccontextmanager
    async def lifespan(app):
        try:
            yield
        finally:   # the jobs are daemon threads; the renders still queued are dropped
            pool.shutdown(wait=False, cancel_futures=True)

    app = Starlette(routes=routes, lifespan=lifespan)
    app.state.config, app.state.counters, app.state.jobs = cfg, counters, jobs
    return GuardMiddleware(app, cfg)


class _HTTPError(Exception):
    def __init__(self, status: int, message: str):
        super().__init__(message)
        self.status, self.message = status, message


def _plain(x):
    import numpy as np
    if isinstance(x, np.generic):
        return x.item()
    if isinstance(x, np.ndarray):
        return x.tolist()
    return str(x)


def _server_class():
    import signal

    import uvicorn

    class Server(uvicorn.Server):
        """uvicorn's server, for which Ctrl-C is the way to stop: the SIGINT it handled (a
        graceful shutdown) is not raised again once it has stopped."""

        def handle_exit(self, sig, frame):
            super().handle_exit(sig, frame)
            caught = getattr(self, "_captured_signals", None)   # (uvicorn >= 0.29 re-raises them)
            if sig == signal.SIGINT and caught and caught[-1] == sig:
                caught.pop()
    return Server


def serve(cfg: Config, *, open_browser: bool = False, ready=None) -> None:
    """Run the explorer until Ctrl-C (or SIGTERM) stops it, then return (uvicorn on
    cfg.host:cfg.port; port 0 picks a free one). ready(url), when given, is called once it
    listens (the CLI prints the URL there)."""
    import socket

    import uvicorn
    family = socket.AF_INET6 if ":" in cfg.host else socket.AF_INET
    sock = socket.socket(family, socket.SOCK_STREAM)
    sock.setsockopt(socket.SOL_SOCKET, socket.SO_REUSEADDR, 1)
    sock.bind((cfg.host, cfg.port))
    sock.listen(128)   # connections wait in the backlog until uvicorn takes the socket over
    cfg.port = sock.getsockname()[1]
    host = f"[{cfg.host}]" if ":" in cfg.host else cfg.host
    url = f"http://{'127.0.0.1' if cfg.host in ('0.0.0.0', '::') else host}:{cfg.port}/"
    app = create_app(cfg)
    config = uvicorn.Config(app, log_level="warning", ws_max_size=cfg.limits.max_message, lifespan="on",
                            ws_ping_interval=20.0, ws_ping_timeout=20.0, timeout_graceful_shutdown=2)
    server = _server_class()(config)
    if ready is not None:
        ready(url)
    if open_browser:
        import webbrowser
        threading.Timer(0.5, webbrowser.open, args=(url,)).start()
    with _stage_warnings_to_the_page():
        server.run(sockets=[sock])


#: the loggers of the stages whose warnings the page shows with the frame or the export
#: (RenderResult.warnings, MeshResult.warnings): kept from the command's deferred warnings,
#: which would otherwise grow with every frame for as long as the server runs
STAGE_LOGGERS = ("qjulia.rendering", "qjulia.meshing", "qjulia.march", "qjulia.validate", "qjulia.distributed")


@contextlib.contextmanager
def _stage_warnings_to_the_page():
    """While serving: the stages' warnings go to the page only, and the explorer's own
    (qjulia.explore: a client's failure, an export's crash) to stderr at once."""
    import sys
    old = {n: logging.getLogger(n).propagate for n in STAGE_LOGGERS}
    for n in STAGE_LOGGERS:
        logging.getLogger(n).propagate = False
    own = logging.getLogger("qjulia.explore")
    handler = logging.StreamHandler(sys.stderr)
    handler.setFormatter(logging.Formatter("qjulia: warning: %(message)s"))
    handler.setLevel(logging.WARNING)
    own_old = own.propagate
    own.addHandler(handler)
    own.propagate = False
    try:
        yield
    finally:
        for n, v in old.items():
            logging.getLogger(n).propagate = v
        own.removeHandler(handler)
        own.propagate = own_old
