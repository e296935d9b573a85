"""The annotation web app (FastAPI): one sample at a time, prompts segmented on the sphere, saves in the PAP-12K layout.

HTTP API (JSON unless noted; ``{id}`` is an item id from ``/api/items``):

- ``GET /api/info``: dataset, annotator default, review round, tile size.
- ``GET /api/items``: every item with its status, and progress per scene.
- ``GET /api/items/{id}``: the item's state (``ETag: "v<version>"``), panorama size and pyramid levels.
- ``GET /api/items/{id}/tiles/{level}/{tx}_{ty}.jpg``: panorama tiles (`tiles`).
- ``POST /api/items/{id}/draft`` ``{"start": "saved" | "empty"}``: a new working mask for this browser
  tab (header ``X-Client``); ``.../draft/prompt`` ``{"point": [x, y], "label": 1|0}`` or ``{"box": [x0, y0, x1, y1]}``
  (ERP image coordinates; ``context_deg`` optional): segment on the sphere; ``.../draft/brush``
  ``{"points", "radius", "erase"}``; ``.../draft/undo``; ``.../draft/clear``. Each returns the draft's revision.
- ``GET /api/items/{id}/draft/{client}/{rev}/{level}/{tx}_{ty}.png``: tiles of the working mask.
- ``POST /api/items/{id}/save`` ``{"questions", "object", "note"}``, ``.../reject`` ``{"reason"}``,
  ``.../review`` ``{"verdict": "approve" | "flag", "note"}``: each needs ``If-Match: "v<version>"``
  (428 without, 409 when the item changed since).

Every request needs the token, on 127.0.0.1 too (``?token=`` once, then a cookie
named after the port; or the ``X-Token`` header), and a ``Host`` header naming a
loopback address or the ``--host`` given (`guard`). Bodies are capped
(`MAX_BODY_BYTES`, 413), strokes and drafts are bounded (`drafts`,
422), each browser tab has its own budget of working masks, and every answer is
JSON with a reason, never a bare 500.
"""

from __future__ import annotations

import getpass
import logging
import math
import os
import re
import secrets
import threading
from collections import Counter, OrderedDict
from pathlib import Path
from typing import Sequence
from urllib.parse import quote

import cv2
import numpy as np

from ...backends.base import Prompt
from ...imaging import PanoramaSource
from ..qa import Candidate
from . import drafts as _drafts
from .drafts import Draft
from .guard import BodyLimit, HostAllowList, SecurityHeaders, TokenGate, allowed_hosts
from .sphere import segment_on_sphere
from .store import Conflict, Malformed, NotFound, Store, TooLarge, read_shape
from .tiles import TILE, ByteCache, ImagePyramid, memory_budget

STATIC = Path(__file__).with_name("static")
_CLIENT = re.compile(r"^[A-Za-z0-9_-]{1,64}$")
_ETAG = re.compile(r'^\s*(?:W/)?"?v(\d+)"?\s*$')
MAX_BODY_BYTES = 1 << 20  # a request body (a stroke of 4096 points is about 80 KB)
TOKEN_ENV = "PAP_ANNOTATE_TOKEN"
DECODED_DRAFTS = 8  # working masks kept decoded (with their tiles); the others keep their packed bits only
_log = logging.getLogger("pap_agent.annotate")


class _Pyramids:
    """Every panorama's tile pyramid, over one cache of decoded levels and one of JPEG tiles, sized in bytes.

    A pyramid itself holds no pixels (the caches do), so one is kept per panorama;
    the segmenter's readers (which keep their own decodes) are the last ``sources`` panoramas'.
    """

    def __init__(self, level_bytes: int, tile_bytes: int, sources: int = 2):
        self.levels, self.tiles = ByteCache(level_bytes), ByteCache(tile_bytes)
        self.items: dict[str, ImagePyramid] = {}
        self.sources: OrderedDict[str, PanoramaSource] = OrderedDict()
        self.n_sources, self.lock = sources, threading.Lock()

    def get(self, path: Path) -> ImagePyramid:
        key = str(path)
        with self.lock:
            if key in self.items:
                return self.items[key]
        pyr = ImagePyramid(PanoramaSource(path), levels=self.levels, tiles=self.tiles)  # reads the header only
        with self.lock:
            return self.items.setdefault(key, pyr)

    def source(self, path: Path) -> PanoramaSource:
        """A reader for the segmenter (its decodes kept for the next prompt on this panorama)."""
        key = str(path)
        with self.lock:
            if key in self.sources:
                self.sources.move_to_end(key)
                return self.sources[key]
        src = PanoramaSource(path)
        with self.lock:
            src = self.sources.setdefault(key, src)
            while len(self.sources) > self.n_sources:
                self.sources.popitem(last=False)
            return src


def create_app(
    dataset,
    *,
    segmenter,
    candidates: Sequence[Candidate] = (),
    token: str | None = None,
    hosts: Sequence[str] = (),
    user: str | None = None,
    review_round: int = 1,
    view_size: int = 1024,
    drafts_per_client: int = 4,
    max_drafts: int = 64,
    max_body_bytes: int = MAX_BODY_BYTES,
    cache_bytes: int | None = None,
):
    """The FastAPI application for one dataset folder.

    Args:
      dataset: the dataset folder (created); the page's header shows it as given here (the
        resolved folder on hover).
      segmenter: a SAM-like segmenter (``segment(image, prompts, *, multimask)``).
      candidates: the review queue (`read_queue`).
      token: every request must carry it; None: a random one (``app.state.token``).
      hosts: ``Host`` names answered besides 127.0.0.1, localhost and [::1] (anything else: 403).
      user: annotator recorded when the browser sends no ``X-Annotator`` header.
      review_round: the round review mode records.
      view_size: side of the gaze views the segmenter sees.
      drafts_per_client: working masks one browser tab keeps (its least recently used is dropped).
      max_drafts: working masks in all; past it a new one is refused (503) unless a tab holding
        several gives up its oldest: no tab loses its only working mask to another.
      max_body_bytes: the request body cap (413 over it).
      cache_bytes: decoded panorama levels kept for the tiles (default: an eighth of the memory,
        256 MiB to 4 GiB).
    """
    from fastapi import Body, FastAPI, Header, HTTPException, Request, Response
    from fastapi.responses import FileResponse, JSONResponse
    from fastapi.staticfiles import StaticFiles

    if drafts_per_client < 1 or max_drafts < 1:
        raise ValueError(f"drafts_per_client and max_drafts must be >= 1, got {drafts_per_client}, {max_drafts}")
    token = token if token is not None else secrets.token_urlsafe(24)
    store = Store(dataset, candidates, review_round=review_round)
    level_bytes = memory_budget() if cache_bytes is None else int(cache_bytes)
    pyramids = _Pyramids(level_bytes, max(16 << 20, level_bytes // 8))
    drafts: OrderedDict[tuple[str, str], Draft] = OrderedDict()
    drafts_lock = threading.Lock()
    seg_lock = threading.Lock()  # one model call at a time
    default_user = user or getpass.getuser()
    app = FastAPI(title="pap annotate", docs_url=None, redoc_url=None, openapi_url=None)
    app.state.store, app.state.token, app.state.pyramids = store, token, pyramids
    # add_middleware wraps: the last added runs first. Order of a request: headers, Host, token, body cap.
    app.add_middleware(BodyLimit, max_bytes=max_body_bytes)
    app.add_middleware(TokenGate, token=token)
    app.add_middleware(HostAllowList, hosts=allowed_hosts("127.0.0.1", hosts))
    app.add_middleware(SecurityHeaders)

    @app.exception_handler(Malformed)
    async def malformed(request: Request, e: Malformed):
        item_id = request.path_params.get("item_id")
        if item_id:
            store.skip(item_id, str(e))
        return JSONResponse({"detail": f"this sample cannot be opened: {e} (it is now listed as skipped)"}, status_code=422)

    @app.exception_handler(TooLarge)
    async def too_large(request: Request, e: TooLarge):
        return JSONResponse({"detail": str(e)}, status_code=413)

    @app.exception_handler(Exception)
    async def internal(request: Request, e: Exception):
        _log.exception("pap annotate: %s %s failed", request.method, request.url.path)
        return JSONResponse({"detail": f"internal error ({type(e).__name__}: {str(e)[:200]}); the server's console has the traceback"}, status_code=500)

    def unreadable(item_id: str, e: Exception):
        why = f"unreadable panorama ({type(e).__name__}: {str(e)[:160]})"
        store.skip(item_id, why)
        return HTTPException(422, f"this sample cannot be opened: {why} (it is now listed as skipped)")

    def item_or_404(item_id: str):
        try:
            return store.get(item_id)
        except NotFound:
            raise HTTPException(404, f"no sample {item_id!r}") from None

    def who(x_annotator: str | None) -> str:
        name = " ".join((x_annotator or "").split())[:64]
        return name or default_user

    def version_of(if_match: str | None) -> int:
        if not if_match:
            raise HTTPException(428, 'send If-Match: "v<version>" (the version you edited)')
        m = _ETAG.match(if_match)
        if not m:
            raise HTTPException(400, f"If-Match must look like \"v3\", got {if_match!r}")
        return int(m.group(1))

    def etag(state: dict) -> dict:
        return {"ETag": f'"v{state["version"]}"'}

    def conflict(e: Conflict) -> JSONResponse:
        return JSONResponse({"detail": str(e), "state": e.state, "status": store.status(e.state)}, status_code=409, headers=etag(e.state))

    def client_of(x_client: str | None) -> str:
        if not x_client or not _CLIENT.match(x_client):
            raise HTTPException(400, "send an X-Client header (letters, digits, _ and -)")
        return x_client

    def draft_of(item_id: str, client: str) -> Draft:
        with drafts_lock:
            d = drafts.get((item_id, client))
            if d is None:
                raise HTTPException(404, "no working mask for this sample in this tab: POST .../draft first")
            drafts.move_to_end((item_id, client))
            for old in list(drafts.values())[:-DECODED_DRAFTS]:
                old.release()
            return d

    def keep_draft(key: tuple[str, str], d: Draft) -> None:
        """Hold ``d`` within the budgets: the tab's own oldest goes first; another tab's only working mask never does."""
        client = key[1]
        with drafts_lock:
            drafts.pop(key, None)
            mine = [k for k in drafts if k[1] == client]
            while len(mine) >= drafts_per_client:
                del drafts[mine.pop(0)]
            if len(drafts) >= max_drafts:
                counts = Counter(k[1] for k in drafts)
                victim = next((k for k in drafts if counts[k[1]] > 1), None)  # oldest first
                if victim is None:
                    raise HTTPException(503, f"{len(drafts)} browser tabs hold a working mask, the server's limit (max drafts {max_drafts}): save and close a tab, then retry")
                del drafts[victim]
            drafts[key] = d

    def too_many(d: Draft, new_points: int = 0) -> None:
        if len(d.current.ops) >= _drafts.MAX_OPS:
            raise HTTPException(422, f"this working mask has {len(d.current.ops)} prompts and strokes, the limit (operations per mask {_drafts.MAX_OPS}): save, or undo some")
        total = d.stroke_points() + new_points
        if total > _drafts.MAX_DRAFT_POINTS:
            raise HTTPException(422, f"this working mask would hold {total} stroke points, over the limit of {_drafts.MAX_DRAFT_POINTS} (stroke points per mask): save, or undo some")

    def draft_reply(d: Draft) -> dict:
        pts, labels, box = d.prompts()
        return dict(rev=d.rev, mask_pixels=d.current.pixels, mask_fraction=d.current.pixels / float(d.shape[0] * d.shape[1]), points=pts, labels=labels, box=box, can_undo=len(d.states) > 1, views=list(d.current.views))

    # ---------------------------------------------------------------- pages
    @app.get("/", include_in_schema=False)
    def index():
        return FileResponse(STATIC / "index.html", headers={"Cache-Control": "no-store"})

    app.mount("/static", StaticFiles(directory=STATIC), name="static")

    @app.get("/api/info")
    def info():
        return dict(dataset=str(store.root), shown_as=str(dataset), user=default_user, review_round=store.review_round, tile=TILE, skipped=store.skipped)

    @app.get("/api/items")
    def items():
        rows = store.summaries()
        return dict(items=rows, progress=store.progress(rows), review_round=store.review_round)

    @app.get("/api/items/{item_id}")
    def item(item_id: str):
        it = item_or_404(item_id)
        st = store.state(item_id)
        path = store.image_path(it)
        if not path.is_file():
            raise HTTPException(404, f"panorama not found: {path}")
        try:
            h, w = read_shape(path)
            pyr = pyramids.get(path)
        except (OSError, ValueError) as e:
            raise unreadable(item_id, e) from None
        body = dict(state=st, status=store.status(st), needs_review=store.needs_review(st), width=w, height=h, tile=TILE, levels=len(pyr.sizes), has_mask=store.object_path(it) is not None)
        return JSONResponse(body, headers=etag(st))

    @app.get("/api/items/{item_id}/tiles/{level}/{tx}_{ty}.jpg")
    def tile(item_id: str, level: int, tx: int, ty: int):
        it = item_or_404(item_id)
        try:
            pyr = pyramids.get(store.image_path(it))
        except (OSError, ValueError) as e:
            raise unreadable(item_id, e) from None
        if not 0 <= level < len(pyr.sizes):
            raise HTTPException(404, f"level must be in 0..{len(pyr.sizes) - 1}, got {level}")
        w, h = pyr.sizes[level]
        if not (0 <= tx < math.ceil(w / pyr.tile) and 0 <= ty < math.ceil(h / pyr.tile)):
            raise HTTPException(404, f"no tile {tx},{ty} at level {level}")
        try:
            data = pyr.tile_jpeg(level, tx, ty)
        except (OSError, ValueError, cv2.error) as e:
            raise unreadable(item_id, e) from None
        return Response(data, media_type="image/jpeg", headers={"Cache-Control": "private, max-age=3600"})

    # ---------------------------------------------------------------- drafts
    @app.post("/api/items/{item_id}/draft")
    def new_draft(item_id: str, body: dict = Body(default={}), x_client: str | None = Header(None)):
        it = item_or_404(item_id)
        client = client_of(x_client)
        try:
            h, w = read_shape(store.image_path(it))
        except (OSError, ValueError) as e:
            raise unreadable(item_id, e) from None
        start = store.saved_mask(item_id) if body.get("start", "saved") == "saved" else None
        if start is not None and start.shape != (h, w):
            start = None  # a mask of another size cannot be edited on this panorama
        d = Draft((h, w), start)
        keep_draft((item_id, client), d)
        return draft_reply(d)

    @app.post("/api/items/{item_id}/draft/prompt")
    def add_prompt(item_id: str, body: dict = Body(...), x_client: str | None = Header(None)):
        it = item_or_404(item_id)
        d = draft_of(item_id, client_of(x_client))
        try:
            if "box" in body:
                x0, y0, x1, y1 = (float(v) for v in body["box"])
                op = dict(type="box", box=[min(x0, x1), min(y0, y1), max(x0, x1), max(y0, y1)])
            else:
                x, y = (float(v) for v in body["point"])
                op = dict(type="point", x=x, y=y, label=1 if int(body.get("label", 1)) else 0)
            context = float(body.get("context_deg", 60.0))
        except (KeyError, TypeError, ValueError):
            raise HTTPException(422, 'send {"point": [x, y], "label": 1 or 0} or {"box": [x0, y0, x1, y1]}') from None
        if not all(math.isfinite(v) for v in (op.get("box") or [op.get("x"), op.get("y")])):
            raise HTTPException(422, "coordinates must be finite numbers")
        h, w = d.shape
        op = _clamp(op, w, h)
        with d.lock:
            too_many(d)
            pts, labels, box = d.prompts(d.current.ops + (op,))
            if not any(labels) and box is None:
                d.push_segmentation(op, np.zeros(d.shape, bool))
                return draft_reply(d)
            prompt = Prompt(box=box, points=np.asarray(pts, np.float32).reshape(-1, 2), labels=labels)
            with seg_lock:
                res = segment_on_sphere(pyramids.source(store.image_path(it)), prompt, segmenter, view_size=view_size, context_deg=min(max(context, 5.0), 120.0))
            d.push_segmentation(op, res.mask, [v["camera"] for v in res.to_dict()["views"]])
            return draft_reply(d)

    @app.post("/api/items/{item_id}/draft/brush")
    def brush(item_id: str, body: dict = Body(...), x_client: str | None = Header(None)):
        item_or_404(item_id)
        d = draft_of(item_id, client_of(x_client))
        n = len(body["points"]) if isinstance(body.get("points"), list) else 0
        if n > _drafts.MAX_STROKE_POINTS:
            raise HTTPException(422, f"a stroke of {n} points, over the limit of {_drafts.MAX_STROKE_POINTS} (points per stroke)")
        try:
            pts = np.asarray(body["points"], np.float64).reshape(-1, 2)
            radius = float(body.get("radius", 8.0))
        except (KeyError, TypeError, ValueError):
            raise HTTPException(422, 'send {"points": [[x, y], ...], "radius": r, "erase": false}') from None
        if not len(pts) or not np.isfinite(pts).all():
            raise HTTPException(422, "a stroke needs finite points")
        if not 0 < radius <= _drafts.MAX_RADIUS:
            raise HTTPException(422, f"radius {radius:g} is outside 0 < radius <= {_drafts.MAX_RADIUS:g} (brush radius limit)")
        with d.lock:
            too_many(d, len(pts))
            d.push_stroke(dict(points=pts.round(2).tolist(), radius=radius, erase=bool(body.get("erase", False))))
            return draft_reply(d)

    @app.post("/api/items/{item_id}/draft/{action}")
    def undo_or_clear(item_id: str, action: str, x_client: str | None = Header(None)):
        item_or_404(item_id)
        if action not in ("undo", "clear"):
            raise HTTPException(404, f"no draft action {action!r} (prompt, brush, undo, clear)")
        d = draft_of(item_id, client_of(x_client))
        with d.lock:
            d.undo() if action == "undo" else d.clear()
            return draft_reply(d)

    @app.get("/api/items/{item_id}/draft/{client}/{rev}/{level}/{tx}_{ty}.png")
    def mask_tile(item_id: str, client: str, rev: int, level: int, tx: int, ty: int):
        item_or_404(item_id)
        d = draft_of(item_id, client_of(client))
        if rev != d.rev:
            raise HTTPException(404, f"revision {rev} is gone (now {d.rev})")
        try:
            data = d.pyramid().tile_png(level, tx, ty)
        except ValueError as e:
            raise HTTPException(404, str(e)) from None
        return Response(data, media_type="image/png", headers={"Cache-Control": "private, max-age=3600"})

    # ---------------------------------------------------------------- writes
    @app.post("/api/items/{item_id}/save")
    def save(item_id: str, body: dict = Body(...), if_match: str | None = Header(None), x_client: str | None = Header(None), x_annotator: str | None = Header(None)):
        item_or_404(item_id)
        version = version_of(if_match)
        d = draft_of(item_id, client_of(x_client))
        prompts = list(d.current.ops)
        try:
            with d.lock:
                st = store.save(item_id, version=version, mask=d.mask(), questions=body.get("questions", []), object=body.get("object"), who=who(x_annotator), prompts=prompts, views=list(d.current.views), note=str(body.get("note", "")))
        except Conflict as e:
            return conflict(e)
        except (TooLarge, Malformed):
            raise
        except ValueError as e:
            raise HTTPException(422, str(e)) from None
        return JSONResponse(dict(state=st, status=store.status(st)), headers=etag(st))

    @app.post("/api/items/{item_id}/reject")
    def reject(item_id: str, body: dict = Body(default={}), if_match: str | None = Header(None), x_annotator: str | None = Header(None)):
        item_or_404(item_id)
        try:
            st = store.reject(item_id, version=version_of(if_match), who=who(x_annotator), reason=str(body.get("reason", "")))
        except Conflict as e:
            return conflict(e)
        except ValueError as e:
            raise HTTPException(422, str(e)) from None
        return JSONResponse(dict(state=st, status=store.status(st)), headers=etag(st))

    @app.post("/api/items/{item_id}/review")
    def review(item_id: str, body: dict = Body(...), if_match: str | None = Header(None), x_annotator: str | None = Header(None)):
        item_or_404(item_id)
        try:
            st = store.review(item_id, version=version_of(if_match), verdict=str(body.get("verdict", "")), who=who(x_annotator), note=str(body.get("note", "")))
        except Conflict as e:
            return conflict(e)
        except ValueError as e:
            raise HTTPException(422, str(e)) from None
        return JSONResponse(dict(state=st, status=store.status(st)), headers=etag(st))

    return app


def _clamp(op: dict, w: int, h: int) -> dict:
    """Rows into the panorama; columns wrapped into ``[0, W)`` (a box keeps its width across the seam)."""
    if op["type"] == "point":
        return dict(op, x=op["x"] % w, y=min(max(op["y"], 0.0), float(h)))
    x0, y0, x1, y1 = op["box"]
    width = min(x1 - x0, float(w))
    x0 = x0 % w
    return dict(op, box=[x0, min(max(y0, 0.0), float(h)), x0 + width, min(max(y1, 0.0), float(h))])


def make_annotation_segmenter(spec: str, device: str | None = None, dtype: str | None = None):
    """A segmenter from a spec: ``fill`` (model-free stand-in) or anything `make_segmenter` builds."""
    if spec.strip().lower() == "fill":
        from .fill import FillSegmenter

        return FillSegmenter()
    from ...backends.registry import make_segmenter

    return make_segmenter(spec, device, dtype)


def listen(host: str, port: int):
    """A socket bound to ``host:port`` and listening (handed to uvicorn), or ValueError in one line.

    Bound before any model loads, so a port in use is refused before anything
    starts and before the address is printed.
    """
    import errno
    import socket

    try:
        return socket.create_server((host, port), family=socket.AF_INET6 if ":" in host else socket.AF_INET)
    except OSError as e:
        if e.errno == errno.EADDRINUSE:
            raise ValueError(f"--port {port}: address already in use on {host} (another server listens there; choose another --port)") from None
        raise ValueError(f"--host {host} --port {port}: cannot listen there ({e.strerror or e})") from None


def serve(args) -> int:
    """Run ``pap annotate`` until interrupted (see `annotate_parser`)."""
    import uvicorn

    from ..qa import read_queue

    from .lock import DatasetBusy, DatasetLock
    from .store import state_dir_of

    candidates = read_queue(args.queue) if args.queue else []
    if not candidates and not Path(args.dataset).is_dir():
        raise ValueError(f"{args.dataset} does not exist and no --queue was given: nothing to annotate")
    # The environment, not the command line: every local user can read a command line (ps, /proc).
    token = getattr(args, "token", None) or os.environ.get(TOKEN_ENV) or secrets.token_urlsafe(24)
    sock = listen(args.host, args.port)
    host = f"[{args.host}]" if ":" in args.host else args.host
    base = f"http://{host}:{args.port}/"
    lock = None
    try:
        Path(args.dataset).mkdir(parents=True, exist_ok=True)
        lock = DatasetLock(state_dir_of(args.dataset), url=base)
        try:
            lock.acquire()
        except DatasetBusy as e:
            raise ValueError(str(e)) from None
        segmenter = make_annotation_segmenter(args.segmenter, args.device, args.dtype)
        extra = list(getattr(args, "allow_host", None) or [])
        app = create_app(args.dataset, segmenter=segmenter, candidates=candidates, token=token, hosts=[args.host, *extra], user=args.user, review_round=args.review_round, view_size=args.view_size)
        store: Store = app.state.store
        rows = store.summaries()
        print(f"pap annotate: {len(rows)} sample(s) in {store.root} ({sum(r['status'] == 'todo' for r in rows)} to do); open {base}?token={quote(token, safe='')}", flush=True)
        for s in store.skipped:
            print(f"pap annotate: skipped {s}", flush=True)
        uvicorn.Server(uvicorn.Config(app, host=args.host, port=args.port, log_level="warning")).run(sockets=[sock])
    finally:
        sock.close()
        if lock is not None:
            lock.release()
    return 0


class BackgroundServer:
    """Serve an app on 127.0.0.1 in a background thread (for tests, scripts and notebooks).

    ``with BackgroundServer(app) as url: ...``; the port is chosen free unless given. Requests need
    the app's token (``app.state.token``): open ``f"{url}/?token={app.state.token}"`` or send ``X-Token``.
    """

    def __init__(self, app, port: int = 0):
        import socket

        import uvicorn

        if not port:
            with socket.socket() as s:
                s.bind(("127.0.0.1", 0))
                port = s.getsockname()[1]
        self.url = f"http://127.0.0.1:{port}"
        self.server = uvicorn.Server(uvicorn.Config(app, host="127.0.0.1", port=port, log_level="warning"))
        self.thread = threading.Thread(target=self.server.run, daemon=True)

    def __enter__(self) -> str:
        import time

        self.thread.start()
        for _ in range(200):
            if self.server.started:
                return self.url
            time.sleep(0.05)
        raise RuntimeError("the annotation server did not start")

    def __exit__(self, *exc) -> None:
        self.server.should_exit = True
        self.thread.join(timeout=10)
