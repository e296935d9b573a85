"""Distinct pipeline queries for the benchmarks: seeded routing answers and constant model stand-ins."""

from __future__ import annotations

import json
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]


def make_jpeg(path: Path) -> Path:
    """A 11904x5952 JPEG: the street fixture upscaled when present, else smooth noise."""
    import cv2

    fixture = ROOT.parent / "shared" / "fixtures" / "street_6656x3328.jpg"
    if fixture.is_file():
        img = cv2.resize(cv2.imread(str(fixture)), (11904, 5952), interpolation=cv2.INTER_LINEAR)
    else:
        rng = np.random.default_rng(0)
        img = cv2.resize(rng.integers(0, 255, (372, 744, 3)).astype(np.uint8), (11904, 5952), interpolation=cv2.INTER_CUBIC)
    cv2.imwrite(str(path), img, [cv2.IMWRITE_JPEG_QUALITY, 90])
    return path


def random_answers(rng: np.random.Generator, n: int) -> list[list[dict]]:
    """Routing answers (one dict per round) of ``n`` distinct queries.

    Kinds: one cell (30%); two or three connected cells (40%); a small
    target in one cell, then one or two neighbouring sub-cells (30%).
    """
    import panogeo as pg

    grid = pg.Grid()
    seen, out = set(), []
    while len(out) < n:
        kind = rng.choice(["one", "connected", "small"], p=[0.3, 0.4, 0.3])
        cell = int(rng.integers(1, 13))
        if kind == "one":
            rounds = [dict(grid_boxes=[cell], small=False)]
        elif kind == "connected":
            cells = {cell}
            for _ in range(int(rng.integers(1, 3))):
                cells.add(int(rng.choice(grid.neighbours(int(rng.choice(sorted(cells)))))))
            rounds = [dict(grid_boxes=sorted(cells), small=False)]
        else:
            sub = int(rng.integers(1, 13))
            subs = [sub] if rng.random() < 0.5 else sorted([sub, int(rng.choice(grid.neighbours(sub)))])
            rounds = [dict(grid_boxes=[cell], small=True), dict(grid_boxes=subs, small=False)]
        key = json.dumps(rounds)
        if key not in seen:
            seen.add(key)
            out.append(rounds)
    return out


def kind_of(rounds: list[dict]) -> str:
    """"one cell", "connected cells" or "small target" for an answer of :func:`random_answers`."""
    if len(rounds) > 1:
        return "small target"
    return "one cell" if len(rounds[0]["grid_boxes"]) == 1 else "connected cells"


class BoxDetector:
    """One box over the middle of every image."""

    def detect(self, image, query):
        from pap_agent.backends.base import Detections

        h, w = image.shape[:2]
        return Detections(boxes=[[w * 0.3, h * 0.3, w * 0.7, h * 0.7]], scores=[1.0], query=query)


class SquareSegmenter:
    """The middle ninth of every image."""

    def segment(self, image, prompts, *, multimask="auto"):
        h, w = image.shape[:2]
        m = np.zeros((len(prompts), h, w), bool)
        m[:, h // 3 : 2 * h // 3, w // 3 : 2 * w // 3] = True
        return m


def run_query(jpeg: str, rounds: list[dict]) -> dict:
    """One ``pap_agent.predict`` call; seconds without the (scripted) VLM, stage timings, views, mask size."""
    from pap_agent import get_preset, predict
    from pap_agent.backends import ScriptedVLM

    texts = [json.dumps(dict(r, object_name="thing", object_part="thing")) for r in rounds]
    t = time.perf_counter()
    pred = predict(jpeg, "find the thing", get_preset("paper"), vlm=ScriptedVLM(texts), detector=BoxDetector(), segmenter=SquareSegmenter())
    total = time.perf_counter() - t
    vlm_s = sum(r.seconds for r in pred.routing.rounds)
    return dict(seconds=total - vlm_s, views=len(pred.views), mask=int(pred.mask.sum()), kind=kind_of(rounds),
                stages={k: round(v, 4) for k, v in pred.timings.items()})
