"""Make docs/img/annotate.png and annotate_fit.png: the annotation app in headless Chromium, one click on a seam-split object.

A PAP-Synth panorama (4096x2048), its QA queue from a scripted proposer, the
model-free colour-fill segmenter (no weights needed; with SAM-2 the app looks
the same). The view is panned so the seam runs through the middle, zoomed in,
the object split by it is clicked once, and the page is captured
(annotate.png); then **Fit** shows the whole panorama with the mask at both of
its edges (annotate_fit.png). Run from the repo root:

    python docs/make_annotate_screenshot.py [--out docs/img/annotate.png] [--fit-out docs/img/annotate_fit.png]
"""

from __future__ import annotations

import argparse
import json
import os
import shutil
import tempfile
import time
from pathlib import Path

import httpx
import numpy as np
from panogeo.io import read_image
from playwright.sync_api import sync_playwright

from pap_agent.datatools.annotate.fill import FillSegmenter
from pap_agent.datatools.annotate.server import BackgroundServer, create_app
from pap_agent.datatools.qa import find_panoramas, read_queue, run_qa
from pap_agent.eval.synth import generate

QUESTIONS = ("Where can I find the {o}?", "Which object here is {c}?", "I need the {o}; where is it?")


class Proposer:
    """Proposes every object of the scene with the questions above (a stand-in for the QA agent's VLM)."""

    def __init__(self, info):
        self.info = info

    def chat_many(self, images, prompt, *, system=None):
        lines = []
        for r in self.info:
            o = r["object"].replace("_", " ")
            lines += [json.dumps({"object": o, "affordance_question": q.format(o=o, c=o.split()[0])}) for q in QUESTIONS[: 2 + (len(o) % 2)]]
        return "\n".join(lines)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--out", type=Path, default=Path("docs/img/annotate.png"), help="the zoomed view, seam in the middle")
    ap.add_argument("--fit-out", type=Path, default=Path("docs/img/annotate_fit.png"), help="the whole panorama (Fit)")
    args = ap.parse_args()
    args.out, args.fit_out = args.out.resolve(), args.fit_out.resolve()  # before the chdir below
    work = Path(tempfile.mkdtemp(prefix="pap_annotate_shot_"))
    synth = generate(work / "synth", n_scenes=6, objects_per_scene=4, erp_hw=(2048, 4096), seed=7)
    info = [json.loads(x) for x in (synth / "synth_info.jsonl").read_text().splitlines()]
    seam = next(r for r in info if r["kind"] == "seam")
    scene = [r for r in info if r["scene_id"] == seam["scene_id"]]
    run_qa([p for p in find_panoramas(synth) if p.scene_id == seam["scene_id"]], {"gpt-5": Proposer(scene), "gemini-3-pro": Proposer(scene[::-1])}, work / "qa", erp_width=256, face_size=32, progress=False)
    queue = read_queue(work / "qa")
    item = next(c for c in queue if c.object == seam["object"].replace("_", " "))
    gt = read_image(synth / seam["scene_type"] / seam["scene_id"] / seam["object"] / "mask.png", "L") > 127
    rows, cols = np.nonzero(gt[:, -60:])  # a point of the object's part right of the seam
    k = len(rows) // 2
    cx, cy = gt.shape[1] - 60 + cols[k] + 0.5, rows[k] + 0.5
    os.chdir(work)  # the header shows the folder as given: "my_dataset", not this temporary path
    app = create_app(Path("my_dataset"), segmenter=FillSegmenter(), candidates=queue, user="annotator", view_size=768)
    with BackgroundServer(app) as url, sync_playwright() as p:
        done = next(c for c in queue if c.id != item.id)  # one sample annotated already, through the same API the page uses
        name = next(r["object"] for r in scene if r["object"].replace("_", " ") == done.object)
        other = read_image(synth / seam["scene_type"] / seam["scene_id"] / name / "mask.png", "L") > 127
        oy, ox = (int(np.median(a)) for a in np.nonzero(other))
        hdr = {"X-Client": "script", "X-Annotator": "annotator 2", "X-Token": app.state.token}
        httpx.post(f"{url}/api/items/{done.id}/draft", json={}, headers=hdr)
        httpx.post(f"{url}/api/items/{done.id}/draft/prompt", json={"point": [ox + 0.5, oy + 0.5], "label": 1}, headers=hdr, timeout=60)
        qs = [dict(q, decision="accepted") for q in httpx.get(f"{url}/api/items/{done.id}", headers=hdr).json()["state"]["questions"]]
        httpx.post(f"{url}/api/items/{done.id}/save", json={"questions": qs}, headers=dict(hdr, **{"If-Match": '"v0"'})).raise_for_status()
        browser = p.chromium.launch(executable_path=shutil.which("chromium"), args=["--no-sandbox"])
        page = browser.new_page(viewport={"width": 1440, "height": 820})
        page.goto(f"{url}/?token={app.state.token}")
        page.fill("#annotator", "annotator 1")
        page.click(f"#items li[data-id='{item.id}']")
        page.wait_for_function("window.app && window.app.ready()", timeout=60000)
        box = page.locator("#viewer").bounding_box()
        mid = box["y"] + box["height"] / 2
        page.mouse.move(box["x"] + box["width"] * 0.95, mid)
        page.mouse.down()
        page.mouse.move(box["x"] + box["width"] * 0.45, mid, steps=10)  # drag the seam to the middle
        page.mouse.up()
        time.sleep(0.8)
        seam_xy = page.evaluate(f"window.app.imageToPage({gt.shape[1]}, {cy})")
        page.mouse.move(seam_xy["x"], seam_xy["y"])
        for _ in range(4):
            page.mouse.wheel(0, -120)
            time.sleep(0.15)
        time.sleep(1.0)
        page.wait_for_function("window.app.ready()", timeout=60000)
        xy = page.evaluate(f"window.app.imageToPage({cx}, {cy})")
        page.mouse.click(xy["x"], xy["y"])
        page.wait_for_function("Number(document.querySelector('#maskinfo').dataset.pixels || 0) > 0", timeout=60000)
        page.wait_for_function("window.app.ready()", timeout=60000)
        page.click("#questions li:nth-child(1) button[data-d=accepted]")
        page.fill("#questions li:nth-child(2) textarea", "Which object here is red and shows pictures?")
        time.sleep(1.5)
        args.out.parent.mkdir(parents=True, exist_ok=True)
        page.screenshot(path=str(args.out))
        page.click("#home")  # Fit: the whole panorama, the mask at its left and right edges
        time.sleep(1.0)
        page.wait_for_function("window.app.ready()", timeout=60000)
        time.sleep(0.5)
        args.fit_out.parent.mkdir(parents=True, exist_ok=True)
        page.screenshot(path=str(args.fit_out))
        browser.close()
    shutil.rmtree(work, ignore_errors=True)
    print(f"wrote {args.out} and {args.fit_out}")


if __name__ == "__main__":
    main()
