"""The annotation server's API: clicks to mask files in the PAP-12K layout, versions, review, safety."""

import json
from pathlib import Path

import cv2
import numpy as np
import panogeo as pg
import pytest

pytest.importorskip("fastapi")
from fastapi.testclient import TestClient  # noqa: E402

from pap_agent.datatools.annotate.fill import FillSegmenter  # noqa: E402
from pap_agent.datatools.annotate.server import create_app  # noqa: E402
from pap_agent.datatools.annotate.sphere import segment_on_sphere  # noqa: E402
from pap_agent.datatools.qa import find_panoramas, read_queue, run_qa  # noqa: E402
from pap_agent.eval.dataset import load_dataset  # noqa: E402
from pap_agent.eval.synth import generate  # noqa: E402
from pap_agent.imaging import PanoramaSource  # noqa: E402
from panogeo.io import read_image  # noqa: E402


class Proposer:
    """A multi-image VLM that proposes the synth objects of each scene (names read from the GT folders)."""

    def __init__(self, names_by_size):
        self.names = names_by_size

    def chat_many(self, images, prompt, *, system=None):
        names = self.names[images[0].shape] if isinstance(self.names, dict) else self.names.pop(0)
        return "\n".join(json.dumps({"object": n.replace("_", " "), "affordance_question": f"Where is the {n.replace('_', ' ')}?"}) for n in names)


@pytest.fixture(scope="module")
def world(tmp_path_factory):
    """PAP-Synth panoramas (the 'folder of panoramas'), their GT masks, and a QA queue proposing every object."""
    base = tmp_path_factory.mktemp("annot")
    synth = generate(base / "synth", n_scenes=2, objects_per_scene=3, erp_hw=(256, 512), seed=11)
    info = [json.loads(x) for x in (synth / "synth_info.jsonl").read_text().splitlines()]
    panos = find_panoramas(synth)
    per_scene = [[r["object"] for r in info if r["scene_id"] == p.scene_id] + ["../../evil thing"] for p in panos]
    run_qa(panos, {"scripted": Proposer(per_scene)}, base / "qa", erp_width=128, face_size=16, progress=False)
    gt = {(r["scene_id"], r["object"].replace("_", " ")): read_image(synth / r["scene_type"] / r["scene_id"] / r["object"] / "mask.png", "L") > 127 for r in info}
    return base, read_queue(base / "qa"), gt, info


LOCAL = "http://127.0.0.1:8765"  # the Host allow-list answers loopback names only (TestClient's default is "testserver")


def _authed(app) -> TestClient:
    """A client of ``app`` on a loopback Host that sends the app's token."""
    return TestClient(app, base_url=LOCAL, headers={"X-Token": app.state.token})


def _client(tmp_path, world, **kw):
    _, queue, _, _ = world
    app = create_app(tmp_path / "dataset", segmenter=kw.pop("segmenter", FillSegmenter()), candidates=queue, user="tester", view_size=256, **kw)
    return _authed(app), app


def _interior(mask):
    dist = cv2.distanceTransform(np.pad(mask, 1).astype(np.uint8), cv2.DIST_L2, 3)[1:-1, 1:-1]
    j, i = np.unravel_index(int(dist.argmax()), dist.shape)
    return [i + 0.5, j + 0.5]


def _find(rows, scene_id, obj):
    return next(r for r in rows if r["scene_id"] == scene_id and r["object"] == obj)


H = {"X-Client": "tab1", "X-Annotator": "ann"}


def _accept_all(state):
    return [dict(q, decision="accepted") for q in state["questions"]]


def test_click_segments_on_the_sphere_and_save_writes_the_released_layout(tmp_path, world):
    _, _, gt, info = world
    c, _ = _client(tmp_path, world)
    seam = next((r for r in info if r["kind"] in ("seam", "pole", "distorted")), info[0])
    obj = seam["object"].replace("_", " ")
    row = _find(c.get("/api/items").json()["items"], seam["scene_id"], obj)
    assert row["status"] == "todo"
    got = c.get(f"/api/items/{row['id']}")
    assert got.headers["etag"] == '"v0"' and got.json()["width"] == 512
    assert c.post(f"/api/items/{row['id']}/draft", json={}, headers=H).json()["mask_pixels"] == 0
    g = gt[(seam["scene_id"], obj)]
    first = c.post(f"/api/items/{row['id']}/draft", json={}, headers=H).json()
    r = c.post(f"/api/items/{row['id']}/draft/prompt", json={"point": _interior(g), "label": 1, "context_deg": 40}, headers=H).json()
    assert r["rev"] != first["rev"] and r["mask_pixels"] > 0
    mask_tile = c.get(f"/api/items/{row['id']}/draft/tab1/{r['rev']}/0/0_0.png")
    assert mask_tile.status_code == 200 and mask_tile.headers["content-type"] == "image/png"
    assert c.get(f"/api/items/{row['id']}/draft/tab1/{first['rev']}/0/0_0.png").status_code == 404  # an old revision is gone
    state = got.json()["state"]
    saved = c.post(f"/api/items/{row['id']}/save", json={"questions": _accept_all(state) + [{"text": "An extra\nquestion?", "decision": "accepted"}], "object": obj}, headers=dict(H, **{"If-Match": '"v0"'}))
    assert saved.status_code == 200, saved.text
    assert saved.headers["etag"] == '"v1"'
    folder = tmp_path / "dataset" / seam["scene_type"] / seam["scene_id"] / seam["object"]
    mask = read_image(folder / "mask.png", "L")
    assert set(np.unique(mask)) <= {0, 255}
    iou = ((mask > 127) & g).sum() / ((mask > 127) | g).sum()
    assert iou > 0.9, (seam["kind"], iou)
    assert (folder / "affordance_question.txt").read_text().splitlines() == [f"Where is the {obj}?", "An extra question?"]
    log = json.loads((folder / "annotation.json").read_text())
    assert log["version"] == 1 and log["history"][-1]["who"] == "ann" and log["history"][-1]["prompts"][0]["type"] == "point"
    assert log["questions"][1]["decision"] == "accepted" and log["questions"][1]["original"] is None
    # The saved folder is a PAP-12K dataset: the loader finds the sample and the copied panorama.
    samples = load_dataset(tmp_path / "dataset")
    assert {s.question for s in samples} == {f"Where is the {obj}?", "An extra question?"} and samples[0].image.is_file()
    # Reopened, the saved mask comes back as the starting draft.
    again = c.post(f"/api/items/{row['id']}/draft", json={"start": "saved"}, headers={"X-Client": "tab2"}).json()
    assert again["mask_pixels"] == int((mask > 127).sum())


def test_real_tiny_sam2_click_path_to_mask_file(tmp_path, world):
    torch = pytest.importorskip("torch")
    from pap_agent.backends.hf_sam import Sam2Segmenter
    from tests.tiny_models import tiny_sam2

    torch.manual_seed(0)
    seg = Sam2Segmenter(str(tiny_sam2(tmp_path / "sam2")))
    c, app = _client(tmp_path, world, segmenter=seg)
    row = c.get("/api/items").json()["items"][0]
    c.post(f"/api/items/{row['id']}/draft", json={}, headers=H)
    click = [100.5, 120.5]
    r = c.post(f"/api/items/{row['id']}/draft/prompt", json={"point": click, "label": 1, "context_deg": 50}, headers=H).json()
    st = c.get(f"/api/items/{row['id']}").json()["state"]
    res = c.post(f"/api/items/{row['id']}/save", json={"questions": _accept_all(st)}, headers=dict(H, **{"If-Match": '"v0"'}))
    assert r["mask_pixels"] > 0 and res.status_code == 200, res.text
    st = res.json()["state"]
    on_disk = read_image(tmp_path / "dataset" / row["scene_type"] / row["scene_id"] / st["object_dir"] / "mask.png", "L") > 127
    # The same prompt through segment_on_sphere directly: the server adds nothing and loses nothing.
    from pap_agent.backends.base import Prompt

    store = app.state.store
    direct = segment_on_sphere(PanoramaSource(store.image_path(store.get(row["id"]))), Prompt(points=[click]), seg, view_size=256, context_deg=50)
    assert np.array_equal(on_disk, direct.mask) and on_disk.sum() == r["mask_pixels"]
    # Everything lies inside the view's footprint on the ERP: the mask was made in the gaze view and back-projected.
    (cam,) = direct.cameras
    win = pg.backproject_window(np.ones((256, 256), bool), cam, on_disk.shape)
    seen = win.window.paste(np.asarray(win.valid))
    assert not (on_disk & ~seen).any() and seen.mean() < 0.5
    assert st["history"][-1]["views"][0]["width"] == 256


def test_box_across_the_seam_is_one_object(tmp_path, world):
    c, app = _client(tmp_path, world)
    row = c.get("/api/items").json()["items"][0]
    c.post(f"/api/items/{row['id']}/draft", json={}, headers=H)
    # A box dragged from 20 px left of the seam to 20 px right of it, around the wall (fill takes the wall in the box).
    r = c.post(f"/api/items/{row['id']}/draft/prompt", json={"box": [492, 118, 532, 138]}, headers=H).json()
    store = app.state.store
    assert r["box"][0] == 492 and r["box"][2] == 532
    st = c.get(f"/api/items/{row['id']}").json()["state"]
    res = c.post(f"/api/items/{row['id']}/save", json={"questions": _accept_all(st)}, headers=dict(H, **{"If-Match": '"v0"'})).json()["state"]
    m = read_image(store.root / row["scene_type"] / row["scene_id"] / res["object_dir"] / "mask.png", "L") > 127
    assert pg.touches_both_borders(m)
    cols = np.flatnonzero(m.any(0))
    assert set(cols) <= set(range(488, 512)) | set(range(0, 24))  # only inside the box's columns (plus the view's edge pixels)


def test_brush_undo_clear(tmp_path, world):
    c, _ = _client(tmp_path, world)
    row = c.get("/api/items").json()["items"][1]
    url = f"/api/items/{row['id']}/draft"
    c.post(url, json={}, headers=H)
    a = c.post(url + "/brush", json={"points": [[100, 100], [140, 100]], "radius": 5}, headers=H).json()
    assert 40 * 10 <= a["mask_pixels"] <= 52 * 11 and a["can_undo"]
    b = c.post(url + "/brush", json={"points": [[120, 100]], "radius": 3, "erase": True}, headers=H).json()
    assert b["mask_pixels"] < a["mask_pixels"]
    assert c.post(url + "/undo", headers=H).json()["mask_pixels"] == a["mask_pixels"]
    assert c.post(url + "/clear", headers=H).json()["mask_pixels"] == 0
    assert c.post(url + "/undo", headers=H).json()["mask_pixels"] == a["mask_pixels"]
    # A stroke across the seam paints both sides.
    s = c.post(url + "/brush", json={"points": [[511, 50]], "radius": 4}, headers=H).json()
    assert s["mask_pixels"] > a["mask_pixels"]
    assert c.post(url + "/brush", json={"points": [], "radius": 4}, headers=H).status_code == 422
    assert c.post(url + "/brush", json={"points": [[1, 1]]}, headers={}).status_code == 400  # no X-Client


def test_two_browsers_never_overwrite_each_other(tmp_path, world):
    c, _ = _client(tmp_path, world)
    row = c.get("/api/items").json()["items"][2]
    st = c.get(f"/api/items/{row['id']}").json()["state"]
    for tab in ("a", "b"):
        c.post(f"/api/items/{row['id']}/draft", json={}, headers={"X-Client": tab})
        c.post(f"/api/items/{row['id']}/draft/brush", json={"points": [[50, 50]], "radius": 6 if tab == "a" else 9}, headers={"X-Client": tab})
    body = {"questions": _accept_all(st)}
    assert c.post(f"/api/items/{row['id']}/save", json=body, headers={"X-Client": "a", "X-Annotator": "alice"}).status_code == 428
    ok = c.post(f"/api/items/{row['id']}/save", json=body, headers={"X-Client": "a", "If-Match": '"v0"', "X-Annotator": "alice"})
    assert ok.status_code == 200
    late = c.post(f"/api/items/{row['id']}/save", json=body, headers={"X-Client": "b", "If-Match": '"v0"', "X-Annotator": "bob"})
    assert late.status_code == 409 and "alice" in late.json()["detail"] and late.json()["state"]["version"] == 1
    folder = Path(c.get("/api/info").json()["dataset"]) / row["scene_type"] / row["scene_id"] / ok.json()["state"]["object_dir"]
    assert json.loads((folder / "annotation.json").read_text())["history"][-1]["who"] == "alice"
    pix_a = int((read_image(folder / "mask.png", "L") > 127).sum())
    again = c.post(f"/api/items/{row['id']}/save", json=body, headers={"X-Client": "b", "If-Match": '"v1"', "X-Annotator": "bob"})
    assert again.status_code == 200 and int((read_image(folder / "mask.png", "L") > 127).sum()) > pix_a


def test_pending_questions_empty_masks_and_rejection(tmp_path, world):
    c, app = _client(tmp_path, world)
    rows = c.get("/api/items").json()["items"]
    row = rows[3]
    st = c.get(f"/api/items/{row['id']}").json()["state"]
    c.post(f"/api/items/{row['id']}/draft", json={}, headers=H)
    hdr = dict(H, **{"If-Match": '"v0"'})
    assert "decide every question" in c.post(f"/api/items/{row['id']}/save", json={"questions": st["questions"]}, headers=hdr).json()["detail"]
    assert "mask is empty" in c.post(f"/api/items/{row['id']}/save", json={"questions": _accept_all(st)}, headers=hdr).json()["detail"]
    rej = [dict(q, decision="rejected") for q in st["questions"]]
    assert "at least one question" in c.post(f"/api/items/{row['id']}/save", json={"questions": rej}, headers=hdr).json()["detail"]
    r = c.post(f"/api/items/{row['id']}/reject", json={"reason": "not in the picture"}, headers=hdr)
    assert r.status_code == 200 and r.json()["status"] == "rejected"
    after = _find(c.get("/api/items").json()["items"], row["scene_id"], row["object"])
    assert after["status"] == "rejected" and after["version"] == 1
    assert not (app.state.store.root / row["scene_type"] / row["scene_id"]).exists()  # nothing in the layout


def test_review_mode_approve_and_flag_and_progress(tmp_path, world):
    c, app = _client(tmp_path, world)
    rows = c.get("/api/items").json()["items"]
    ids = [rows[0]["id"], rows[1]["id"]]
    for i in ids:
        st = c.get(f"/api/items/{i}").json()["state"]
        c.post(f"/api/items/{i}/draft", json={}, headers=H)
        c.post(f"/api/items/{i}/draft/brush", json={"points": [[60, 60]], "radius": 5}, headers=H)
        assert c.post(f"/api/items/{i}/save", json={"questions": _accept_all(st)}, headers=dict(H, **{"If-Match": '"v0"'})).status_code == 200
    listing = c.get("/api/items").json()
    assert sum(r["needs_review"] for r in listing["items"]) == 2
    assert c.post(f"/api/items/{ids[0]}/review", json={"verdict": "approve"}, headers={"If-Match": '"v1"', "X-Annotator": "rev1"}).json()["status"] == "approved"
    assert c.post(f"/api/items/{ids[1]}/review", json={"verdict": "flag"}, headers={"If-Match": '"v1"'}).status_code == 422  # a flag needs a note
    f = c.post(f"/api/items/{ids[1]}/review", json={"verdict": "flag", "note": "mask misses the handle"}, headers={"If-Match": '"v1"'})
    assert f.json()["status"] == "flagged"
    listing = c.get("/api/items").json()
    by = {r["id"]: r for r in listing["items"]}
    assert not by[ids[0]]["needs_review"] and by[ids[1]]["flag_note"] == "mask misses the handle"
    scene = by[ids[0]]["scene"]
    p = listing["progress"][scene]
    assert p["approved"] + p["flagged"] + p["annotated"] == sum(r["status"] in ("approved", "flagged", "annotated") for r in listing["items"] if r["scene"] == scene)
    assert p["left"] == p["todo"] + p["flagged"] and p["done"] + p["left"] == p["total"]
    # The fix: a new save puts the flagged sample back into review; round 2 sees the approved one again.
    c.post(f"/api/items/{ids[1]}/draft/brush", json={"points": [[200, 60]], "radius": 5}, headers=H)
    st = c.get(f"/api/items/{ids[1]}").json()["state"]
    assert c.post(f"/api/items/{ids[1]}/save", json={"questions": st["questions"]}, headers=dict(H, **{"If-Match": '"v2"'})).status_code == 200
    assert {r["id"]: r for r in c.get("/api/items").json()["items"]}[ids[1]]["needs_review"]
    c2 = _authed(create_app(app.state.store.root, segmenter=FillSegmenter(), candidates=world[1], review_round=2))
    assert {r["id"]: r for r in c2.get("/api/items").json()["items"]}[ids[0]]["needs_review"]


def test_ids_and_names_never_leave_the_dataset_folder(tmp_path, world):
    c, app = _client(tmp_path, world)
    for bad in ("..%2F..%2Fetc%2Fpasswd", "%2E%2E", "nope"):
        assert c.get(f"/api/items/{bad}").status_code == 404
        assert c.get(f"/api/items/{bad}/tiles/0/0_0.jpg").status_code == 404
    assert c.get("/static/..%2F..%2Fserver.py").status_code == 404
    evil = next(r for r in c.get("/api/items").json()["items"] if "evil" in r["object"])
    st = c.get(f"/api/items/{evil['id']}").json()["state"]
    c.post(f"/api/items/{evil['id']}/draft", json={}, headers=H)
    c.post(f"/api/items/{evil['id']}/draft/brush", json={"points": [[30, 30]], "radius": 3}, headers=H)
    saved = c.post(f"/api/items/{evil['id']}/save", json={"questions": _accept_all(st)}, headers=dict(H, **{"If-Match": '"v0"'})).json()["state"]
    root = app.state.store.root
    written = [p for p in tmp_path.rglob("*") if p.is_file() and not p.is_relative_to(root)]
    assert written == [] and saved["object_dir"] == "evil_thing"
    assert (root / evil["scene_type"] / evil["scene_id"] / "evil_thing" / "mask.png").is_file()
    # A hand-edited queue with a scene id that climbs out is skipped, not followed.
    from pap_agent.datatools.qa import Candidate
    from pap_agent.datatools.annotate.store import Store

    bad = Candidate("x", "office", "../../out", "/nope.jpg", "chair", [{"text": "q"}], [])
    assert Store(tmp_path / "d2", [bad]).items == {}


def test_token_on_loopback_too(tmp_path, world):
    _, app = _client(tmp_path, world, token="s3cret")
    c = TestClient(app, base_url=LOCAL)
    assert c.get("/api/items").status_code == 401 and c.get("/").status_code == 401
    first = c.get("/?token=s3cret")
    assert first.status_code == 200 and "pap_annotate_8765" in first.headers["set-cookie"] and "s3cret" not in first.headers["set-cookie"]
    assert c.get("/api/items").status_code == 200  # the cookie set by the first visit
    other_port = TestClient(app, base_url="http://127.0.0.1:8766")
    other_port.cookies.set("pap_annotate_8765", c.cookies["pap_annotate_8765"])
    assert other_port.get("/api/items").status_code == 401  # the cookie is this port's server's only
    fresh = TestClient(app, base_url=LOCAL)
    assert fresh.get("/api/items", headers={"X-Token": "s3cret"}).status_code == 200
    assert fresh.get("/api/items", headers={"X-Token": "wrong"}).status_code == 401
    assert fresh.get("/api/items", cookies={"pap_annotate_8765": "forged"}).status_code == 401
    # Non-ASCII guesses (query, header, cookie) are a plain 401, not a 500 from compare_digest.
    assert fresh.get("/api/items?token=%C3%A9t%C3%A9").status_code == 401
    assert fresh.get("/api/items", headers={"X-Token": "été".encode()}).status_code == 401
    assert fresh.get("/api/items", headers={"Cookie": "pap_annotate_8765=\u00e9t\u00e9".encode()}).status_code == 401
    # A non-ASCII token works from the URL (UTF-8, percent-encoded), and wrong ones still get 401.
    accented = TestClient(create_app(tmp_path / "d2", segmenter=FillSegmenter(), token="clé-été"), base_url=LOCAL)
    assert accented.get("/api/info?token=cl%C3%A9-%C3%A9t%C3%A9").status_code == 200
    assert TestClient(accented.app, base_url=LOCAL).get("/api/info?token=cle-ete").status_code == 401


def test_a_foreign_host_gets_403(tmp_path, world):
    """DNS rebinding: a page whose name resolves to 127.0.0.1 sends its own name as Host; it gets nothing, token or not."""
    c, app = _client(tmp_path, world)
    row = c.get("/api/items").json()["items"][0]
    for host in ("evil.example:8765", "evil.example", "127.0.0.1.evil.example", "localhost.evil", "[::2]:8765"):
        for method, path in (("GET", "/api/info"), ("GET", f"/api/items/{row['id']}/tiles/0/0_0.jpg"), ("POST", f"/api/items/{row['id']}/draft"), ("GET", "/")):
            r = c.request(method, path, headers={"Host": host}, json={} if method == "POST" else None)
            assert r.status_code == 403, (host, path, r.status_code)
            assert "not one this server answers" in r.json()["detail"]
    for host in ("127.0.0.1:8765", "localhost:8765", "[::1]:8765", "LOCALHOST"):
        assert c.get("/api/info", headers={"Host": host}).status_code == 200, host
    extra = TestClient(create_app(tmp_path / "d3", segmenter=FillSegmenter(), hosts=["annot.lab.internal"], token="t"), headers={"X-Token": "t"})
    assert extra.get("/api/info", headers={"Host": "annot.lab.internal:8765"}).status_code == 200
    assert extra.get("/api/info", headers={"Host": "other.lab.internal:8765"}).status_code == 403


def test_every_page_has_the_content_security_policy(tmp_path, world):
    c, _ = _client(tmp_path, world)
    for path in ("/", "/static/app.js", "/api/info", "/api/items/nope"):
        r = c.get(path)
        csp = r.headers.get("content-security-policy", "")
        assert "script-src 'self'" in csp and "unsafe-inline" not in csp and "frame-ancestors 'none'" in csp, (path, csp)
        assert r.headers["x-content-type-options"] == "nosniff" and r.headers["referrer-policy"] == "no-referrer"
    refused = TestClient(c.app, base_url=LOCAL).get("/api/info")
    assert refused.status_code == 401 and "script-src 'self'" in refused.headers["content-security-policy"]


def test_tiles_are_the_panorama_at_every_level(tmp_path, world):
    c, app = _client(tmp_path, world)
    row = c.get("/api/items").json()["items"][0]
    info = c.get(f"/api/items/{row['id']}").json()
    assert (info["width"], info["height"], info["levels"]) == (512, 256, 1)  # 512 px wide: one 512 px tile is the whole pyramid
    store = app.state.store
    pano = read_image(store.image_path(store.get(row["id"])))

    def tile(k, tx, ty):
        r = c.get(f"/api/items/{row['id']}/tiles/{k}/{tx}_{ty}.jpg")
        assert r.status_code == 200 and r.headers["content-type"] == "image/jpeg"
        return cv2.imdecode(np.frombuffer(r.content, np.uint8), cv2.IMREAD_COLOR)[..., ::-1].astype(int)

    full = tile(0, 0, 0)
    assert full.shape == (256, 512, 3) and np.abs(full - pano).mean() < 3  # level 0: the full-resolution pixels
    assert c.get(f"/api/items/{row['id']}/tiles/0/1_0.jpg").status_code == 404
    assert c.get(f"/api/items/{row['id']}/tiles/1/0_0.jpg").status_code == 404
    # With 128 px tiles: levels 512, 256, 128 px wide; a tile of level 1 is the panorama halved.
    from pap_agent.datatools.annotate.tiles import ImagePyramid

    pyr = ImagePyramid(PanoramaSource(store.image_path(store.get(row["id"]))), tile=128)
    assert pyr.sizes == [(512, 256), (256, 128), (128, 64)]
    t = cv2.imdecode(np.frombuffer(pyr.tile_jpeg(1, 1, 0), np.uint8), cv2.IMREAD_COLOR)[..., ::-1].astype(int)
    half = cv2.resize(pano, (256, 128), interpolation=cv2.INTER_AREA)
    assert t.shape == (128, 128, 3) and np.abs(t - half[:, 128:]).mean() < 3


def test_two_objects_with_the_same_name_get_two_folders(tmp_path, world):
    from pap_agent.datatools.annotate.store import Store
    from pap_agent.datatools.qa import Candidate

    _, queue, _, _ = world
    pano = queue[0].panorama
    long = "office chair with a high back standing next to the tall window"  # slugs are cut at 48 characters
    a = Candidate("a", "office", "s1", pano, long + " on the left", [{"text": "Where can I sit?"}], [])
    b = Candidate("b", "office", "s1", pano, long + " on the right", [{"text": "What can I stand on?"}], [])
    store = Store(tmp_path / "d", [Candidate.from_dict(a.to_dict()), Candidate.from_dict(b.to_dict())])
    ids = sorted(store.items)
    h, w = read_image(pano).shape[:2]
    mask = np.zeros((h, w), bool)
    mask[10:20, 10:20] = True
    dirs = [store.save(i, version=0, mask=mask, questions=[dict(q, decision="accepted") for q in store.state(i)["questions"]], who="t")["object_dir"] for i in ids]
    assert len(store.items) == 2 and dirs[0] != dirs[1] and dirs[1] == dirs[0] + "_2"
    assert len(load_dataset(tmp_path / "d")) == 2


def test_mask_outline_is_the_whole_masks_cut_into_tiles():
    """Tiles outline the whole mask (neighbours' pixels, wrapping at the seam), not each its own piece of it."""
    from pap_agent.datatools.annotate.tiles import MaskPyramid

    def rgba(pyr, tx, ty):
        return cv2.imdecode(np.frombuffer(pyr.tile_png(0, tx, ty), np.uint8), cv2.IMREAD_UNCHANGED)

    m = np.zeros((256, 512), bool)
    m[40:200, 100:300] = True  # crosses the tile edges at x 128, 256 and y 128 (tiles of 128)
    m[:, 0:10] = True  # touches the seam: its outline continues on the panorama's last column
    pyr = MaskPyramid(m, tile=128)
    whole = np.concatenate([np.concatenate([rgba(pyr, tx, ty) for tx in range(4)], 1) for ty in range(2)], 0)
    inside = m.astype(np.uint8)
    k = np.ones((3, 3), np.uint8)
    # The expected outline, computed on the whole mask at once (columns wrapped, rows repeated).
    padded = np.pad(inside, ((1, 1), (0, 0)), mode="edge")
    padded = np.concatenate([padded[:, -1:], padded, padded[:, :1]], 1)
    eroded, dilated = cv2.erode(padded, k)[1:-1, 1:-1], cv2.dilate(padded, k)[1:-1, 1:-1]
    white = (inside > 0) & (eroded == 0)
    black = (inside == 0) & (dilated > 0)
    assert np.array_equal((whole == [255, 255, 255, 255]).all(-1), white)
    assert np.array_equal((whole == [0, 0, 0, 200]).all(-1), black)
    assert black[:, 511].all() and not white[100, 120:140].any()  # the seam's outline; none along the tile edge at x 128
    # A tile with no mask pixel of its own draws the outline of its neighbour's mask that ends on their edge.
    edge = np.zeros((256, 512), bool)
    edge[:, :128] = True
    e = rgba(MaskPyramid(edge, tile=128), 1, 0)
    assert (e[:, 0] == [0, 0, 0, 200]).all() and (e[:, 1:, 3] == 0).all()
