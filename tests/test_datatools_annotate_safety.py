"""The annotation server as an attacker or a careless second user would try it: limits, budgets, malformed files, two writers.

(The Host allow-list, the token and the Content-Security-Policy are in
test_datatools_annotate_api.py; the stored-script probe runs in Chromium in
test_datatools_annotate_browser.py; a second server process in test_datatools_cli.py.)
"""

import json
import os
import stat
import threading

import cv2
import numpy as np
import pytest

pytest.importorskip("fastapi")
from fastapi.testclient import TestClient  # noqa: E402

from pap_agent.datatools.annotate import store as store_mod  # noqa: E402
from pap_agent.datatools.annotate.fill import FillSegmenter  # noqa: E402
from pap_agent.datatools.annotate.server import create_app  # noqa: E402
from pap_agent.datatools.annotate.store import Conflict, Store, TooLarge  # noqa: E402
from pap_agent.datatools.annotate.tiles import ByteCache, ImagePyramid  # noqa: E402
from pap_agent.datatools.qa import Candidate  # noqa: E402
from pap_agent.imaging import PanoramaSource  # noqa: E402

LOCAL = "http://127.0.0.1:8765"


def _pano(path, w=512, h=256, seed=0):
    rng = np.random.default_rng(seed)
    img = cv2.resize(rng.integers(0, 255, (h // 16, w // 16, 3), dtype=np.uint8), (w, h), interpolation=cv2.INTER_NEAREST)
    path.parent.mkdir(parents=True, exist_ok=True)
    cv2.imwrite(str(path), img)
    return path


def _queue(tmp_path, n=3):
    pano = _pano(tmp_path / "panos" / "room.jpg")
    return [Candidate(f"c{i}", "office", "room", str(pano), f"thing {i}", [{"text": f"Where is thing {i}?"}], []) for i in range(n)]


def _client(tmp_path, queue=(), **kw):
    app = create_app(tmp_path / "dataset", segmenter=FillSegmenter(), candidates=queue, user="t", view_size=128, **kw)
    return TestClient(app, base_url=LOCAL, headers={"X-Token": app.state.token}), app


def _save(c, item_id, client="tab", version=0, **body):
    c.post(f"/api/items/{item_id}/draft", json={}, headers={"X-Client": client})
    c.post(f"/api/items/{item_id}/draft/brush", json={"points": [[40, 40]], "radius": 6}, headers={"X-Client": client})
    st = c.get(f"/api/items/{item_id}").json()["state"]
    qs = [dict(q, decision="accepted") for q in st["questions"]]
    return c.post(f"/api/items/{item_id}/save", json=dict(dict(questions=qs), **body), headers={"X-Client": client, "If-Match": f'"v{version}"'})


def test_a_50mb_body_gets_413_and_the_files_stay_unchanged(tmp_path):
    c, app = _client(tmp_path, _queue(tmp_path))
    assert _save(c, "c0").status_code == 200
    log = app.state.store.object_path(app.state.store.get("c0")) / "annotation.json"
    before = log.read_bytes()
    st = c.get("/api/items/c0").json()["state"]
    qs = [dict(q, decision="accepted") for q in st["questions"]]
    r = c.post("/api/items/c0/save", content=json.dumps({"questions": qs, "note": "x" * (50 << 20)}), headers={"X-Client": "tab", "If-Match": '"v1"', "Content-Type": "application/json"})
    assert r.status_code == 413 and "1048576 byte limit (max body size)" in r.json()["detail"]
    # Without a Content-Length (chunked), the body is counted as it arrives and refused just the same.
    chunks = (b"x" * (256 << 10) for _ in range(8))
    r = c.post("/api/items/c0/save", content=chunks, headers={"X-Client": "tab", "If-Match": '"v1"', "Content-Type": "application/json"})
    assert r.status_code == 413 and "max body size" in r.json()["detail"]
    assert log.read_bytes() == before
    # A long note under the body cap is refused by the text limit, named.
    r = c.post("/api/items/c0/save", json={"questions": qs, "note": "y" * 5000}, headers={"X-Client": "tab", "If-Match": '"v1"'})
    assert r.status_code == 422 and "(text length)" in r.json()["detail"]
    assert log.read_bytes() == before


def test_stroke_and_history_limits_are_named(tmp_path, monkeypatch):
    c, app = _client(tmp_path, _queue(tmp_path))
    hdr = {"X-Client": "tab"}
    c.post("/api/items/c0/draft", json={}, headers=hdr)
    r = c.post("/api/items/c0/draft/brush", json={"points": [[1, 1]] * 4097, "radius": 3}, headers=hdr)
    assert r.status_code == 422 and "(points per stroke)" in r.json()["detail"]
    r = c.post("/api/items/c0/draft/brush", json={"points": [[1, 1]], "radius": 2000}, headers=hdr)
    assert r.status_code == 422 and "(brush radius limit)" in r.json()["detail"]
    for _ in range(4):
        assert c.post("/api/items/c0/draft/brush", json={"points": [[10.0 + i % 50, 20.0] for i in range(4096)], "radius": 2}, headers=hdr).status_code == 200
    r = c.post("/api/items/c0/draft/brush", json={"points": [[1, 1]], "radius": 2}, headers=hdr)
    assert r.status_code == 422 and "(stroke points per mask)" in r.json()["detail"]
    # The history entry of a save (its prompts and strokes) is capped too: 413, nothing written.
    monkeypatch.setattr(store_mod, "MAX_HISTORY_ENTRY_BYTES", 1000)
    st = c.get("/api/items/c0").json()["state"]
    r = c.post("/api/items/c0/save", json={"questions": [dict(q, decision="accepted") for q in st["questions"]]}, headers=dict(hdr, **{"If-Match": '"v0"'}))
    assert r.status_code == 413 and "(history entry size)" in r.json()["detail"]
    assert app.state.store.get("c0").object_dir is None and not (tmp_path / "dataset" / "office").exists()
    with pytest.raises(TooLarge):
        app.state.store.save("c0", version=0, mask=np.ones((256, 512), bool), questions=[{"text": "q", "decision": "accepted"}], who="t", prompts=[{"type": "brush", "points": [[1, 2]] * 500}])


def test_a_big_brush_costs_its_area_not_points_times_radius(tmp_path):
    # 4096 points at radius 1024 on a 2048x1024 panorama: it paints everything, in one distance transform.
    from pap_agent.datatools.annotate.drafts import apply_stroke

    pts = np.random.default_rng(0).random((4096, 2)) * [2048, 1024]
    m = apply_stroke(np.zeros((1024, 2048), bool), {"points": pts.tolist(), "radius": 1024})
    assert m.all()
    one = apply_stroke(np.zeros((64, 128), bool), {"points": [[10.5, 10.5]], "radius": 3})
    assert one.sum() == 29 and one[10, 10]  # a disc of radius 3 around the pixel
    seam = apply_stroke(np.zeros((64, 128), bool), {"points": [[127.5, 30.5]], "radius": 4})
    assert seam[:, :5].any() and seam[:, -5:].any()


def test_nine_tabs_keep_their_drafts(tmp_path):
    c, app = _client(tmp_path, _queue(tmp_path, n=6))
    tabs = [f"tab{i}" for i in range(9)]
    for t in tabs:
        assert c.post("/api/items/c0/draft", json={}, headers={"X-Client": t}).status_code == 200
        c.post("/api/items/c0/draft/brush", json={"points": [[30, 30]], "radius": 4}, headers={"X-Client": t})
    for t in tabs:  # every tab's unsaved work is still there
        assert c.post("/api/items/c0/draft/undo", headers={"X-Client": t}).status_code == 200, t
    # One tab opening many samples gives up its own oldest working masks only (4 per tab).
    for i in range(1, 6):
        assert c.post(f"/api/items/c{i}/draft", json={}, headers={"X-Client": "tab0"}).status_code == 200
    assert c.post("/api/items/c0/draft/undo", headers={"X-Client": "tab0"}).status_code == 404
    assert c.post("/api/items/c5/draft/undo", headers={"X-Client": "tab0"}).status_code == 200
    for t in tabs[1:]:
        assert c.post("/api/items/c0/draft/undo", headers={"X-Client": t}).status_code == 200, t
    # At the server's limit a tab holding several working masks gives up its oldest; else a new one is refused, no one evicted.
    c2, _ = _client(tmp_path / "small", _queue(tmp_path / "small"), max_drafts=3)
    for t in ("a", "b"):
        c2.post("/api/items/c0/draft", json={}, headers={"X-Client": t})
    c2.post("/api/items/c1/draft", json={}, headers={"X-Client": "a"})
    assert c2.post("/api/items/c0/draft", json={}, headers={"X-Client": "c"}).status_code == 200  # a's oldest went
    assert c2.post("/api/items/c0/draft/undo", headers={"X-Client": "a"}).status_code == 404
    r = c2.post("/api/items/c0/draft", json={}, headers={"X-Client": "d"})
    assert r.status_code == 503 and "max drafts 3" in r.json()["detail"]
    for t, item in (("a", "c1"), ("b", "c0"), ("c", "c0")):
        assert c2.post(f"/api/items/{item}/draft/undo", headers={"X-Client": t}).status_code == 200


def _object(root, scene, name, *, annotation=None, mask=None, pano_shape=(256, 512)):
    folder = root / "office" / scene
    if not (folder / f"{scene}.jpg").exists():
        _pano(folder / f"{scene}.jpg", pano_shape[1], pano_shape[0])
    obj = folder / name
    obj.mkdir(parents=True)
    (obj / "affordance_question.txt").write_text(f"Where is the {name}?\n")
    m = np.zeros(pano_shape, np.uint8)
    m[10:30, 10:30] = 255
    if mask is None:
        cv2.imwrite(str(obj / "mask.png"), m)
    else:
        (obj / "mask.png").write_bytes(mask)
    if annotation is not None:
        (obj / "annotation.json").write_text(annotation if isinstance(annotation, str) else json.dumps(annotation))
    return obj


def test_malformed_items_are_skipped_with_their_reason_and_the_others_open(tmp_path, capsys):
    root = tmp_path / "dataset"
    good = _object(root, "room", "chair")
    _object(root, "room", "no_version", annotation={"history": [], "questions": []})
    _object(root, "room", "history_x", annotation={"version": 1, "history": "x"})
    _object(root, "room", "questions_5", annotation={"version": 1, "questions": 5})
    _object(root, "room", "not_json", annotation="{nope")
    _object(root, "room", "garbage_mask", mask=b"\x89PNG\r\n\x1a\n garbage")
    _object(root, "wide", "lamp", pano_shape=(256, 384))  # 3:2, not 2:1
    trunc = _object(root, "cut", "desk")
    jpg = trunc.parent / "cut.jpg"
    jpg.write_bytes(jpg.read_bytes()[: jpg.stat().st_size // 2])
    missing = Candidate("q1", "office", "gone", str(tmp_path / "nowhere.jpg"), "ghost", [{"text": "Where?"}], [])
    c, app = _client(tmp_path, [missing])
    skipped = c.get("/api/info").json()["skipped"]
    text = "\n".join(skipped)
    for name, why in (("no_version", "'version' must be an integer"), ("history_x", "'history' must be a list"), ("questions_5", "'questions' must be a list"),
                      ("not_json", "not JSON"), ("garbage_mask", "unreadable image mask.png"), ("wide/lamp", "is 384x256, not 2:1"),
                      ("cut/desk", "truncated image cut.jpg"), ("gone/ghost", "panorama not found")):
        assert any(name in s and why in s for s in skipped), (name, why, text)
    assert len(skipped) == 8, text
    rows = c.get("/api/items").json()["items"]
    assert [r["object"] for r in rows] == ["chair"]
    item = rows[0]["id"]
    assert c.get(f"/api/items/{item}").status_code == 200 and c.get(f"/api/items/{item}/tiles/0/0_0.jpg").status_code == 200
    assert c.post(f"/api/items/{item}/draft", json={}, headers={"X-Client": "t"}).json()["mask_pixels"] == 400
    # Broken after the start: a clear 422 naming the reason (never a bare 500), and the sample joins the skipped list.
    (good / "annotation.json").write_text('{"version": "three"}')
    r = c.get(f"/api/items/{item}")
    assert r.status_code == 422 and "'version' must be an integer" in r.json()["detail"]
    assert any("chair" in s for s in c.get("/api/info").json()["skipped"]) and c.get("/api/items").json()["items"] == []
    # An unexpected failure is JSON with the error named too.
    app.state.store.summaries = lambda: 1 / 0
    r = TestClient(app, base_url=LOCAL, headers={"X-Token": app.state.token}, raise_server_exceptions=False).get("/api/items")
    assert r.status_code == 500 and "ZeroDivisionError" in r.json()["detail"]


def test_a_panorama_broken_after_the_start_is_a_422(tmp_path):
    c, app = _client(tmp_path, _queue(tmp_path, n=1))
    pano = tmp_path / "panos" / "room.jpg"
    pano.write_bytes(b"\xff\xd8\xff garbage")
    r = c.get("/api/items/c0/tiles/0/0_0.jpg")
    assert r.status_code == 422 and "unreadable panorama" in r.json()["detail"]
    assert c.get("/api/items/c0/tiles/9/0_0.jpg").status_code == 404  # a tile that does not exist stays a 404


def test_two_writers_on_one_dataset_one_wins_each_round_and_files_never_mix(tmp_path):
    queue = _queue(tmp_path, n=1)
    a, b = Store(tmp_path / "d", queue), Store(tmp_path / "d", queue)  # as two processes would (their own memory)
    masks = {}
    for who, col in (("alice", 10), ("bob", 300)):
        m = np.zeros((256, 512), bool)
        m[50:80, col : col + 30] = True
        masks[who] = m
    wins = []
    for k in range(30):
        barrier, results = threading.Barrier(2), {}

        def write(store, who, k=k, barrier=barrier, results=results):
            barrier.wait()
            try:
                store.save("c0", version=k, mask=masks[who], questions=[{"text": f"{who} asks {k}?", "decision": "accepted"}], who=who)
                results[who] = "ok"
            except Conflict:
                results[who] = "conflict"

        ts = [threading.Thread(target=write, args=(s, w)) for s, w in ((a, "alice"), (b, "bob"))]
        [t.start() for t in ts]
        [t.join() for t in ts]
        assert sorted(results.values()) == ["conflict", "ok"], (k, results)
        winner = next(w for w, r in results.items() if r == "ok")
        wins.append(winner)
        folder = next((tmp_path / "d" / "office" / "room").glob("*/annotation.json")).parent
        log = json.loads((folder / "annotation.json").read_text())
        mask = cv2.imread(str(folder / "mask.png"), cv2.IMREAD_GRAYSCALE) > 127
        assert log["version"] == k + 1 and log["history"][-1]["who"] == winner
        assert np.array_equal(mask, masks[winner]) and (folder / "affordance_question.txt").read_text() == f"{winner} asks {k}?\n"
    assert len(list((tmp_path / "d" / "office" / "room").iterdir())) == 2  # the panorama and one object folder


def test_saves_keep_the_files_mode(tmp_path):
    old = os.umask(0o022)
    try:
        c, app = _client(tmp_path, _queue(tmp_path, n=1))
        assert _save(c, "c0").status_code == 200
        obj = app.state.store.object_path(app.state.store.get("c0"))
        names = ("mask.png", "affordance_question.txt", "annotation.json")
        assert {stat.S_IMODE((obj / n).stat().st_mode) for n in names} == {0o644}  # the umask's, not mkstemp's 0600
        for n in names:
            (obj / n).chmod(0o664)  # a group-shared dataset
        assert _save(c, "c0", version=1).status_code == 200
        assert {stat.S_IMODE((obj / n).stat().st_mode) for n in names} == {0o664}
    finally:
        os.umask(old)


def test_state_folder_linked_out_of_the_dataset_is_refused(tmp_path):
    root, outside = tmp_path / "dataset", tmp_path / "elsewhere"
    root.mkdir()
    outside.mkdir()
    (root / ".pap_annotate").symlink_to(outside, target_is_directory=True)
    with pytest.raises(ValueError, match="outside the dataset folder"):
        Store(root, _queue(tmp_path, n=1))
    with pytest.raises(ValueError, match="outside the dataset folder"):
        create_app(root, segmenter=FillSegmenter())
    assert list(outside.iterdir()) == []


def test_tiles_one_decode_per_level_under_concurrent_misses_and_a_cache_sized_in_bytes(tmp_path, monkeypatch):
    panos = [_pano(tmp_path / f"p{i}.jpg", 1024, 512, seed=i) for i in range(3)]
    decodes = []
    real = PanoramaSource.at_width
    monkeypatch.setattr(PanoramaSource, "at_width", lambda self, w: (decodes.append((self.path.name, w)), real(self, w))[1])
    levels, tiles = ByteCache(64 << 20), ByteCache(8 << 20)
    pyrs = [ImagePyramid(PanoramaSource(p), tile=256, levels=levels, tiles=tiles) for p in panos]
    barrier = threading.Barrier(12)

    def client(i):
        barrier.wait()
        for pyr in pyrs:
            pyr.tile_jpeg(0, i % 4, (i // 4) % 2)

    ts = [threading.Thread(target=client, args=(i,)) for i in range(12)]
    [t.start() for t in ts]
    [t.join() for t in ts]
    assert sorted(decodes) == sorted((p.name, 1024) for p in panos)  # 12 clients, 3 panoramas: one decode each
    assert tiles.makes == 3 * 8 and levels.bytes == 3 * 1024 * 512 * 3
    for pyr in pyrs:  # all three stay in the cache: a second round decodes nothing
        pyr.tile_jpeg(0, 1, 1)
    assert len(decodes) == 3
    small = ByteCache(2 * 1024 * 512 * 3)  # room for two panoramas' level 0 only
    for p in panos:
        ImagePyramid(PanoramaSource(p), tile=256, levels=small).level(0)
    assert small.bytes <= small.max_bytes and len(small.items) == 2
    with pytest.raises(ValueError):
        pyrs[0].level(7)
