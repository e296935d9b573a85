"""The annotation app in a real browser: headless Chromium (Debian's package) driven by Playwright.

Open a sample, click on the object, see the mask appear on the panorama, save,
and find the mask file on disk with the right pixels. The segmenter is the
deterministic colour fill (a tiny random SAM-2 would give random masks; the
API tests run the real SAM-2 path).
"""

import json
import shutil
import time
from pathlib import Path

import cv2
import numpy as np
import pytest

pytest.importorskip("fastapi")
playwright = pytest.importorskip("playwright.sync_api")
CHROMIUM = shutil.which("chromium") or shutil.which("chromium-browser")
if CHROMIUM is None:
    pytest.skip("no chromium on PATH (.ci/run installs Debian's package)", allow_module_level=True)

from pap_agent.datatools.annotate.fill import FillSegmenter  # noqa: E402
from pap_agent.datatools.annotate.server import BackgroundServer, create_app  # noqa: E402
from pap_agent.datatools.qa import find_panoramas, read_queue, run_qa  # noqa: E402
from pap_agent.eval.dataset import load_dataset  # noqa: E402
from pap_agent.eval.synth import generate  # noqa: E402
from panogeo.io import read_image  # noqa: E402


class Proposer:
    def __init__(self, objects):
        self.objects = objects

    def chat_many(self, images, prompt, *, system=None):
        return "\n".join(json.dumps({"object": o.replace("_", " "), "affordance_question": f"Which object is the {o.replace('_', ' ')}?"}) for o in self.objects)


def _region_mean(png: bytes, x: float, y: float, r: int = 3) -> np.ndarray:
    img = cv2.imdecode(np.frombuffer(png, np.uint8), cv2.IMREAD_COLOR)[..., ::-1]
    xi, yi = int(round(x)), int(round(y))
    return img[yi - r : yi + r + 1, xi - r : xi + r + 1].reshape(-1, 3).mean(0)


def _interior(mask, cols=None):
    """Image coordinates of the pixel deepest inside ``mask`` (optionally within those columns only)."""
    m = mask if cols is None else np.where(np.isin(np.arange(mask.shape[1]), cols)[None], mask, False)
    dist = cv2.distanceTransform(np.pad(m, 1).astype(np.uint8), cv2.DIST_L2, 3)[1:-1, 1:-1]
    j, i = np.unravel_index(int(dist.argmax()), dist.shape)
    return i + 0.5, j + 0.5


def test_click_see_mask_save_find_file(tmp_path, monkeypatch):
    synth = generate(tmp_path / "synth", n_scenes=1, objects_per_scene=3, erp_hw=(1024, 2048), seed=29)  # a seam-split object and two others
    info = [json.loads(x) for x in (synth / "synth_info.jsonl").read_text().splitlines()]
    target = max((r for r in info if not r["hard"]), key=lambda r: r["pixel_fraction"])
    seam = next(r for r in info if r["kind"] == "seam")
    seam_gt = read_image(synth / seam["scene_type"] / seam["scene_id"] / seam["object"] / "mask.png", "L") > 127
    gt = read_image(synth / target["scene_type"] / target["scene_id"] / target["object"] / "mask.png", "L") > 127
    run_qa(find_panoramas(synth), {"scripted": Proposer([r["object"] for r in info])}, tmp_path / "qa", erp_width=128, face_size=16, progress=False)
    queue = read_queue(tmp_path / "qa")
    item = next(c for c in queue if c.object == target["object"].replace("_", " "))
    x, y = _interior(gt)
    monkeypatch.chdir(tmp_path)
    app = create_app(Path("dataset"), segmenter=FillSegmenter(), candidates=queue, user="browser", view_size=384)

    with BackgroundServer(app) as url, playwright.sync_playwright() as p:
        browser = p.chromium.launch(executable_path=CHROMIUM, args=["--no-sandbox"])
        page = browser.new_page(viewport={"width": 1400, "height": 820})
        errors, requested = [], []
        page.on("pageerror", lambda e: errors.append(str(e)))
        page.on("request", lambda r: requested.append(r.url))
        page.add_init_script("document.addEventListener('securitypolicyviolation', (e) => (window.__csp = window.__csp || []).push(e.violatedDirective + ' ' + e.blockedURI))")
        page.goto(f"{url}/?token={app.state.token}")
        page.wait_for_function("() => document.querySelector('#dataset').textContent.length > 0", timeout=60000)
        assert page.evaluate("location.href") == url + "/"  # the token left the address bar (its cookie stays)
        # The header names the folder as the command was given it; the resolved folder is on hover.
        assert page.text_content("#dataset") == "dataset"
        assert page.get_attribute("#dataset", "title") == str((tmp_path / "dataset").resolve())
        page.fill("#annotator", "Ada")
        page.dispatch_event("#annotator", "change")
        page.click(f"#items li[data-id='{item.id}']")
        page.wait_for_function("() => window.app && window.app.ready()", timeout=60000)
        assert page.inner_text("#sample-title").startswith(item.object)
        assert page.locator("#questions li").count() == 1
        xy = page.evaluate(f"window.app.imageToPage({x}, {y})")
        before = _region_mean(page.screenshot(), xy["x"], xy["y"])
        page.mouse.click(xy["x"], xy["y"])  # a real click on the panorama
        page.wait_for_function("() => Number(document.querySelector('#maskinfo').dataset.pixels || 0) > 0", timeout=60000)
        page.wait_for_function("() => window.app.ready()", timeout=60000)
        time.sleep(0.3)  # the last blend frame
        shot = page.screenshot(path=str(tmp_path / "after_click.png"))
        after = _region_mean(shot, xy["x"], xy["y"])
        # The overlay (amber, alpha 0.45) shows where the click was: the pixels there changed colour.
        assert np.abs(after - before).max() > 25, (before, after)
        page.click("#accept-all")
        page.click("#save")
        page.wait_for_selector("#message.ok", timeout=30000)
        assert "saved (version 1)" in page.inner_text("#message")
        assert "1/3" in page.inner_text("#scenes")
        assert not any("/tiles/0/" in u for u in requested)  # the whole panorama on screen needs no full-resolution tile

        # The seam-split object: pan the seam to the middle, click its part left of the seam, and the
        # mask shows on both sides (the part right of the seam is drawn from the panorama's first columns).
        seam_item = next(c for c in queue if c.object == seam["object"].replace("_", " "))
        page.click(f"#items li[data-id='{seam_item.id}']")
        page.wait_for_function(f"() => window.app.ready() && window.app.S.id === '{seam_item.id}'", timeout=60000)
        W = seam_gt.shape[1]
        left_x, left_y = _interior(seam_gt, np.arange(W - W // 8, W))
        right_x, right_y = _interior(seam_gt, np.arange(0, W // 8))
        # Frame both parts with the seam in the middle (viewport units: the panorama is 1 wide).
        x0, x1 = left_x / W - 0.05, (right_x + W) / W + 0.05

        def inside(q, box):
            return box["x"] < q["x"] < box["x"] + box["width"] and box["y"] < q["y"] < box["y"] + box["height"]

        for _ in range(5):  # the panel may still change the viewer's size just after an item loads: fit again then
            page.evaluate(f"window.app.S.viewer.viewport.fitBounds(new OpenSeadragon.Rect({x0}, {min(left_y, right_y) / W - 0.05}, {x1 - x0}, 0.1), true)")
            page.wait_for_timeout(300)
            page.wait_for_function("() => window.app.ready()", timeout=60000)
            pl = page.evaluate(f"window.app.imageToPage({left_x}, {left_y})")
            pr = page.evaluate(f"window.app.imageToPage({right_x + W}, {right_y})")  # the wrapped copy, right of the seam
            box = page.locator("#viewer").bounding_box()
            if inside(pl, box) and inside(pr, box):
                break
        for q in (pl, pr):
            assert inside(q, box), (q, box)
        shot0 = page.screenshot()
        page.mouse.click(pl["x"], pl["y"])
        page.wait_for_function("() => Number(document.querySelector('#maskinfo').dataset.pixels || 0) > 0", timeout=60000)
        page.wait_for_function("() => window.app.ready()", timeout=60000)
        time.sleep(0.3)
        shot1 = page.screenshot(path=str(tmp_path / "seam_click.png"))
        for q in (pl, pr):
            assert np.abs(_region_mean(shot1, q["x"], q["y"]) - _region_mean(shot0, q["x"], q["y"])).max() > 25, q
        # The third object by Shift+drag of a box, then a brush stroke beside it, then undo (the Z key).
        third = next(r for r in info if r["object"] not in (target["object"], seam["object"]))
        third_gt = read_image(synth / third["scene_type"] / third["scene_id"] / third["object"] / "mask.png", "L") > 127
        third_item = next(c for c in queue if c.object == third["object"].replace("_", " "))
        dialogs = []
        page.once("dialog", lambda d: (dialogs.append(d.message), d.accept()))
        page.click(f"#items li[data-id='{third_item.id}']")  # the seam mask is unsaved: the page asks first
        page.wait_for_function(f"() => window.app.ready() && window.app.S.id === '{third_item.id}'", timeout=60000)
        assert dialogs and "without saving" in dialogs[0]
        ys, xs = np.nonzero(third_gt)
        if xs.max() - xs.min() < W // 2:  # not split by the seam: one drag on the primary copy
            bx0, by0, bx1, by1 = xs.min() - 4, ys.min() - 4, xs.max() + 5, ys.max() + 5
            bw, bh = bx1 - bx0, by1 - by0
            page.evaluate(f"window.app.S.viewer.viewport.fitBounds(new OpenSeadragon.Rect({(bx0 - bw) / W}, {(by0 - bh) / W}, {3 * bw / W}, {3 * bh / W}), true)")
            page.wait_for_timeout(300)
            page.wait_for_function("() => window.app.ready()", timeout=60000)
            a = page.evaluate(f"window.app.imageToPage({bx0}, {by0})")
            b = page.evaluate(f"window.app.imageToPage({bx1}, {by1})")
            page.keyboard.down("Shift")
            page.mouse.move(a["x"], a["y"])
            page.mouse.down()
            page.mouse.move(b["x"], b["y"], steps=8)
            page.mouse.up()
            page.keyboard.up("Shift")
            page.wait_for_function("() => Number(document.querySelector('#maskinfo').dataset.pixels || 0) > 0", timeout=60000)
            page.wait_for_function("() => window.app.ready()", timeout=60000)
            box = page.evaluate("window.app.S.draft.box")
            assert np.allclose(box, [bx0, by0, bx1, by1], atol=3), box
            boxed = page.evaluate("window.app.S.draft.mask_pixels")
            assert 0.8 * third_gt.sum() < boxed < 1.2 * third_gt.sum()
            page.click("#tools button[data-tool=brush]")
            m = page.evaluate(f"window.app.imageToPage({bx1 + 20}, {(by0 + by1) / 2})")
            page.mouse.move(m["x"], m["y"])
            page.mouse.down()
            page.mouse.move(m["x"] + 40, m["y"], steps=5)
            page.mouse.up()
            page.wait_for_function(f"() => window.app.ready() && window.app.S.draft.mask_pixels > {boxed}", timeout=60000)
            page.keyboard.press("z")
            page.wait_for_function(f"() => window.app.ready() && window.app.S.draft.mask_pixels === {boxed}", timeout=60000)
            page.click("#tools button[data-tool=pos]")

        # Zoomed all the way in, the viewer shows the full-resolution tiles (level 0).
        page.evaluate("window.app.S.viewer.viewport.zoomTo(window.app.S.viewer.viewport.getMaxZoom(), null, true)")
        page.wait_for_function("() => window.app.ready()", timeout=60000)
        assert any("/tiles/0/" in u for u in requested)
        assert page.evaluate("window.__csp || []") == []  # the app runs whole under its Content-Security-Policy
        page.reload()  # the cookie, not the URL, carries the token now
        page.wait_for_function("() => document.querySelectorAll('#items li').length === 3", timeout=60000)
        browser.close()
    assert errors == []

    folder = tmp_path / "dataset" / target["scene_type"] / target["scene_id"] / target["object"]
    mask = read_image(folder / "mask.png", "L") > 127
    iou = (mask & gt).sum() / (mask | gt).sum()
    assert iou > 0.9, iou
    log = json.loads((folder / "annotation.json").read_text())
    assert log["history"][-1]["who"] == "Ada" and log["history"][-1]["prompts"][0]["label"] == 1
    px, py = log["history"][-1]["prompts"][0]["x"], log["history"][-1]["prompts"][0]["y"]
    assert abs(px - x) < 2 and abs(py - y) < 2  # the page turned the click into the right ERP point
    assert [s.question for s in load_dataset(tmp_path / "dataset")] == [f"Which object is the {item.object}?"]


def test_stored_script_in_a_dataset_file_does_not_run(tmp_path):
    """annotation.json's ``questions[].decision`` and ``history[].prompts.length`` once reached innerHTML unescaped."""
    root = tmp_path / "dataset"
    folder = root / "office" / "room"
    (folder / "chair").mkdir(parents=True)
    img = np.zeros((256, 512, 3), np.uint8)
    img[:, :256] = (40, 90, 200)
    cv2.imwrite(str(folder / "room.jpg"), img)
    mask = np.zeros((256, 512), np.uint8)
    mask[100:150, 100:200] = 255
    cv2.imwrite(str(folder / "chair" / "mask.png"), mask)
    (folder / "chair" / "affordance_question.txt").write_text("Where can I sit?\n")
    payload = '<img src=x onerror="window.__pwned=(window.__pwned||[]).concat(%d)">'
    state = {
        "item_id": "chair1", "version": 2, "scene_type": "office", "scene_id": "room", "object": "chair " + payload % 3, "object_dir": "chair",
        "questions": [{"text": "Where can I sit?", "original": "Where can I sit?", "decision": payload % 1, "models": [payload % 4]}],
        "history": [{"action": "save", "who": payload % 5, "when": "2026-01-01", "version": 1, "prompts": {"length": payload % 2}, "note": payload % 6}],
        "reviews": [], "models": [payload % 7],
    }
    (folder / "chair" / "annotation.json").write_text(json.dumps(state))
    app = create_app(root, segmenter=FillSegmenter(), user="browser")
    with BackgroundServer(app) as url, playwright.sync_playwright() as p:
        browser = p.chromium.launch(executable_path=CHROMIUM, args=["--no-sandbox"])
        page = browser.new_page(viewport={"width": 1400, "height": 820})
        errors = []
        page.on("pageerror", lambda e: errors.append(str(e)))
        response = page.goto(f"{url}/?token={app.state.token}")
        assert "script-src 'self'" in response.headers["content-security-policy"]
        page.click("#items li[data-id='chair1']")
        page.wait_for_function("() => window.app && window.app.ready()", timeout=60000)
        page.click("#history-box summary")
        time.sleep(0.5)
        page.screenshot(path=str(tmp_path / "stored_script.png"))
        assert page.evaluate("() => window.__pwned") is None
        # Shown as text: the payload's characters are on the page, and no element was made of them.
        assert page.evaluate("() => document.querySelectorAll('img').length") == 0
        assert "<img src=x" in page.inner_text("#questions") and "<img src=x" in page.inner_text("#history")
        assert "<img src=x" in page.inner_text("#sample-title") and "<img src=x" in page.inner_text("#items")
        browser.close()
    assert errors == []
