"""The annotation web app (FastAPI): one sample at a time, prompts segmented on the sphere, saves in the PAP-12K layout.

HTTP API (JSON unless noted; ``{id}`` is an item id from ``/api/items``):

- ``GET /api/info``: dataset, annotator default, review round, tile size.
- ``GET /api/items``: every item with its status, and progress per scene.
- ``GET /api/items/{id}``: the item's state (``ETag: "v<version>"``), panorama size and pyramid levels.
- ``GET /api/items/{id}/tiles/{level}/{tx}_{ty}.jpg``: panorama tiles (:mod:`.tiles`).
- ``POST /api/items/{id}/draft`` ``{"start": "saved" | "empty"}``: a new working mask for this browser
  tab (header ``X-Client``); ``.../draft/prompt`` ``{"point": [x, y], "label": 1|0}`` or ``{"box": [x0, y0, x1, y1]}``
  (ERP image coordinates; ``context_deg`` optional): segment on the sphere; ``.../draft/brush``
  ``{"points", "radius", "erase"}``; ``.../draft/undo``; ``.../draft/clear``. Each returns the draft's revision.
- ``GET /api/items/{id}/draft/{client}/{rev}/{level}/{tx}_{ty}.png``: tiles of the working mask.
- ``POST /api/items/{id}/save`` ``{"questions", "object", "note"}``, ``.../reject`` ``{"reason"}``,
  ``.../review`` ``{"verdict": "approve" | "flag", "note"}``: each needs ``If-Match: "v<version>"``
  (428 without, 409 when the item changed since).

Bound to 127.0.0.1 no token is needed; on any other address every request needs
the token (``?token=`` once, then a cookie; or the ``X-Token`` header).
"""

from __future__ import annotations

import getpass
import ipaddress
import math
import re
import secrets
import threading
from collections import OrderedDict
from pathlib import Path
from typing import Sequence

import numpy as np

from ...backends.base import Prompt
from ...imaging import PanoramaSource
from ..qa import Candidate
from .drafts import Draft
from .sphere import segment_on_sphere
from .store import Conflict, NotFound, Store, read_shape
from .tiles import TILE, ImagePyramid

STATIC = Path(__file__).with_name("static")
_CLIENT = re.compile(r"^[A-Za-z0-9_-]{1,64}$")
_ETAG = re.compile(r'^\s*(?:W/)?"?v(\d+)"?\s*$')


def is_loopback(host: str) -> bool:
    """True for 127.0.0.0/8, ::1 and ``localhost``."""
    if host == "localhost":
        return True
    try:
        return ipaddress.ip_address(host).is_loopback
    except ValueError:
        return False


class _Pyramids:
    """The last few panoramas' tile pyramids (decoding a 12K JPEG is the slow part)."""

    def __init__(self, size: int = 2):
        self.size, self.items, self.lock = size, OrderedDict(), threading.Lock()

    def get(self, path: Path) -> ImagePyramid:
        key = str(path)
        with self.lock:
            if key in self.items:
                self.items.move_to_end(key)
                return self.items[key]
            pyr = self.items[key] = ImagePyramid(PanoramaSource(path))
            while len(self.items) > self.size:
                self.items.popitem(last=False)
            return pyr


def create_app(
    dataset,
    *,
    segmenter,
    candidates: Sequence[Candidate] = (),
    token: str | None = None,
    user: str | None = None,
    review_round: int = 1,
    view_size: int = 1024,
    max_drafts: int = 8,
):
    """The FastAPI application for one dataset folder.

    Args:
      dataset: the dataset folder (created); the page's header shows it as given here (the
        resolved folder on hover).
      segmenter: a SAM-like segmenter (``segment(image, prompts, *, multimask)``).
      candidates: the review queue (:func:`~pap_agent.datatools.qa.read_queue`).
      token: when set, every request must carry it.
      user: annotator recorded when the browser sends no ``X-Annotator`` header.
      review_round: the round review mode records.
      view_size: side of the gaze views the segmenter sees.
      max_drafts: working masks kept in memory (the least recently used is dropped).
    """
    from fastapi import Body, FastAPI, Header, HTTPException, Request, Response
    from fastapi.responses import FileResponse, JSONResponse
    from fastapi.staticfiles import StaticFiles

    store = Store(dataset, candidates, review_round=review_round)
    pyramids = _Pyramids()
    drafts: OrderedDict[tuple[str, str], Draft] = OrderedDict()
    drafts_lock = threading.Lock()
    seg_lock = threading.Lock()  # one model call at a time
    default_user = user or getpass.getuser()
    app = FastAPI(title="pap annotate", docs_url=None, redoc_url=None, openapi_url=None)
    app.state.store = store

    @app.middleware("http")
    async def require_token(request: Request, call_next):
        if token is not None:
            given = request.query_params.get("token") or request.cookies.get("pap_token") or request.headers.get("x-token")
            if not (given and secrets.compare_digest(given, token)):
                return JSONResponse({"detail": "a token is required: open the URL printed by 'pap annotate'"}, status_code=401)
        response = await call_next(request)
        if token is not None and request.query_params.get("token"):
            response.set_cookie("pap_token", token, httponly=True, samesite="strict")
        return response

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
            return d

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
        h, w = read_shape(path)
        pyr = pyramids.get(path)
        body = dict(state=st, status=store.status(st), needs_review=store.needs_review(st), width=w, height=h, tile=TILE, levels=len(pyr.sizes), has_mask=store.object_path(it) is not None)
        return JSONResponse(body, headers=etag(st))

    @app.get("/api/items/{item_id}/tiles/{level}/{tx}_{ty}.jpg")
    def tile(item_id: str, level: int, tx: int, ty: int):
        it = item_or_404(item_id)
        try:
            data = pyramids.get(store.image_path(it)).tile_jpeg(level, tx, ty)
        except ValueError as e:
            raise HTTPException(404, str(e)) from None
        return Response(data, media_type="image/jpeg", headers={"Cache-Control": "private, max-age=3600"})

    # ---------------------------------------------------------------- drafts
    @app.post("/api/items/{item_id}/draft")
    def new_draft(item_id: str, body: dict = Body(default={}), x_client: str | None = Header(None)):
        it = item_or_404(item_id)
        client = client_of(x_client)
        h, w = read_shape(store.image_path(it))
        start = store.saved_mask(item_id) if body.get("start", "saved") == "saved" else None
        if start is not None and start.shape != (h, w):
            start = None  # a mask of another size cannot be edited on this panorama
        d = Draft((h, w), start)
        with drafts_lock:
            drafts[(item_id, client)] = d
            while len(drafts) > max_drafts:
                drafts.popitem(last=False)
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
            pts, labels, box = d.prompts(d.current.ops + (op,))
            if not any(labels) and box is None:
                d.push_segmentation(op, np.zeros(d.shape, bool))
                return draft_reply(d)
            prompt = Prompt(box=box, points=np.asarray(pts, np.float32).reshape(-1, 2), labels=labels)
            with seg_lock:
                res = segment_on_sphere(pyramids.get(store.image_path(it)).source, prompt, segmenter, view_size=view_size, context_deg=min(max(context, 5.0), 120.0))
            d.push_segmentation(op, res.mask, [v["camera"] for v in res.to_dict()["views"]])
            return draft_reply(d)

    @app.post("/api/items/{item_id}/draft/brush")
    def brush(item_id: str, body: dict = Body(...), x_client: str | None = Header(None)):
        item_or_404(item_id)
        d = draft_of(item_id, client_of(x_client))
        try:
            pts = np.asarray(body["points"], np.float64).reshape(-1, 2)
            radius = float(body.get("radius", 8.0))
        except (KeyError, TypeError, ValueError):
            raise HTTPException(422, 'send {"points": [[x, y], ...], "radius": r, "erase": false}') from None
        if not len(pts) or not np.isfinite(pts).all() or not 0 < radius <= 2000:
            raise HTTPException(422, "a stroke needs finite points and 0 < radius <= 2000")
        with d.lock:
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
    """A segmenter from a spec: ``fill`` (model-free stand-in) or anything :func:`~pap_agent.backends.registry.make_segmenter` builds."""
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
    """Run ``pap annotate`` until interrupted (see :func:`~pap_agent.datatools.cli.annotate_parser`)."""
    import uvicorn

    from ..qa import read_queue

    candidates = read_queue(args.queue) if args.queue else []
    if not candidates and not Path(args.dataset).is_dir():
        raise ValueError(f"{args.dataset} does not exist and no --queue was given: nothing to annotate")
    token = args.token
    if token is None and not is_loopback(args.host):
        token = secrets.token_urlsafe(18)
    sock = listen(args.host, args.port)
    try:
        segmenter = make_annotation_segmenter(args.segmenter, args.device, args.dtype)
        app = create_app(args.dataset, segmenter=segmenter, candidates=candidates, token=token, user=args.user, review_round=args.review_round, view_size=args.view_size)
        store: Store = app.state.store
        rows = store.summaries()
        host = f"[{args.host}]" if ":" in args.host else args.host
        url = f"http://{host}:{args.port}/" + (f"?token={token}" if token else "")
        print(f"pap annotate: {len(rows)} sample(s) in {store.root} ({sum(r['status'] == 'todo' for r in rows)} to do); open {url}", flush=True)
        for s in store.skipped:
            print(f"pap annotate: skipped {s}", flush=True)
        uvicorn.Server(uvicorn.Config(app, host=args.host, port=args.port, log_level="warning")).run(sockets=[sock])
    finally:
        sock.close()
    return 0


class BackgroundServer:
    """Serve an app on 127.0.0.1 in a background thread (for tests, scripts and notebooks).

    ``with BackgroundServer(app) as url: ...``; the port is chosen free unless given.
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
