"""The pipeline's own cost for one query on a 11904x5952 JPEG, model calls excluded.

Measures decode, downsample, grid drawing, the cell crop of a second round,
gaze and back-projection (scripted VLM, constant detector and segmenter), next
to the authors' geometry path (rotate the whole panorama, cut the view, remap
the mask back over the whole panorama) implemented with numpy + OpenCV.
Appends a section to benchmarks/RESULTS.md.
"""

from __future__ import annotations

import argparse
import json
import math
import resource
import statistics
import subprocess
import sys
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))
sys.path.insert(0, str(ROOT / "benchmarks"))
MARKER = "<!-- pipeline -->"


def make_jpeg(path: Path) -> Path:
    import cv2

    fixture = ROOT.parent / "shared" / "fixtures" / "street_6656x3328.jpg"
    if fixture.is_file():
        img = cv2.resize(cv2.imread(str(fixture)), (11904, 5952), interpolation=cv2.INTER_LINEAR)
    else:
        rng = np.random.default_rng(0)
        img = cv2.resize(rng.integers(0, 255, (372, 744, 3)).astype(np.uint8), (11904, 5952), interpolation=cv2.INTER_CUBIC)
    cv2.imwrite(str(path), img, [cv2.IMWRITE_JPEG_QUALITY, 90])
    return path


def run_ours(path: str, cells: list[int], small: bool) -> dict:
    """One query in this process; returns seconds per stage and peak RSS."""
    from pap_agent import get_preset, predict
    from pap_agent.backends import ScriptedVLM
    from pap_agent.backends.base import Detections

    class Det:
        def detect(self, image, query):
            h, w = image.shape[:2]
            return Detections(boxes=[[w * 0.3, h * 0.3, w * 0.7, h * 0.7]], scores=[1.0], query=query)

    class Seg:
        def segment(self, image, boxes, points):
            h, w = image.shape[:2]
            m = np.zeros((1, h, w), bool)
            m[0, h // 3 : 2 * h // 3, w // 3 : 2 * w // 3] = True
            return m

    answers = [json.dumps(dict(grid_boxes=cells, object_name="thing", object_part="thing", small=small))]
    if small:
        answers.append(json.dumps(dict(grid_boxes=[6, 7], object_name="thing", object_part="thing", small=False)))
    t = time.perf_counter()
    pred = predict(path, "find the thing", get_preset("paper"), vlm=ScriptedVLM(answers), detector=Det(), segmenter=Seg())
    total = time.perf_counter() - t
    vlm_s = sum(r.seconds for r in pred.routing.rounds)
    return dict(total=total - vlm_s, stages=pred.timings, views=len(pred.views), mask=int(pred.mask.sum()), peak_mb=resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024)


def run_authors(path: str) -> dict:
    """The authors' path: full decode, whole-panorama rotation, view, whole-panorama restore."""
    import cv2

    t0 = time.perf_counter()
    erp = cv2.cvtColor(cv2.imread(path), cv2.COLOR_BGR2RGB)
    h, w = erp.shape[:2]
    t1 = time.perf_counter()
    yaw = math.radians(-45.0)  # the view looks at lon -45, on the horizon
    lon = ((np.arange(w, dtype=np.float32) + 0.5) / w * 2 - 1) * np.pi
    lat = (0.5 - (np.arange(h, dtype=np.float32) + 0.5) / h) * np.pi
    cl, sl = np.cos(lat)[:, None], np.sin(lat)[:, None]
    d = [cl * np.sin(lon)[None], np.broadcast_to(sl, (h, w)), cl * np.cos(lon)[None]]
    cy_, sy_ = math.cos(yaw), math.sin(yaw)
    x2 = cy_ * d[0] + sy_ * d[2]
    z2 = -sy_ * d[0] + cy_ * d[2]
    u = ((np.arctan2(x2, z2) / np.pi + 1) / 2 * w - 0.5).astype(np.float32)
    v = ((0.5 - np.arcsin(np.clip(d[1], -1, 1)) / np.pi) * h - 0.5).astype(np.float32)
    rotated = cv2.remap(erp, u, v, cv2.INTER_LINEAR, borderMode=cv2.BORDER_WRAP)
    t2 = time.perf_counter()
    n = 1200
    f = n / 2 / math.tan(math.radians(45))
    xs = (np.arange(n, dtype=np.float32) - (n - 1) / 2) / f
    lon_v = np.arctan2(xs[None, :], np.ones((n, 1), np.float32))
    lat_v = np.arctan2(-xs[:, None], np.sqrt(1 + xs[None, :] ** 2))
    view = cv2.remap(rotated, ((lon_v / np.pi + 1) / 2 * w - 0.5).astype(np.float32), ((0.5 - lat_v / np.pi) * h - 0.5).astype(np.float32), cv2.INTER_LINEAR)
    t3 = time.perf_counter()
    mask = np.zeros((n, n), np.uint8)
    mask[n // 3 : 2 * n // 3, n // 3 : 2 * n // 3] = 255
    zc = np.where(np.cos(lat)[:, None] * np.cos(lon)[None] > 0, np.cos(lat)[:, None] * np.cos(lon)[None], np.nan)
    mx = ((np.cos(lat)[:, None] * np.sin(lon)[None] / zc) * f + (n - 1) / 2).astype(np.float32)
    my = ((-np.broadcast_to(np.sin(lat)[:, None], (h, w)) / zc) * f + (n - 1) / 2).astype(np.float32)
    restored = cv2.remap(mask, mx, my, cv2.INTER_NEAREST, borderMode=cv2.BORDER_CONSTANT)
    t4 = time.perf_counter()
    back = cv2.remap(restored, ((((np.arctan2(cy_ * d[0] - sy_ * d[2], sy_ * d[0] + cy_ * d[2]) / np.pi) + 1) / 2 * w) - 0.5).astype(np.float32), v, cv2.INTER_NEAREST, borderMode=cv2.BORDER_WRAP)
    t5 = time.perf_counter()
    del view, back
    return dict(total=t5 - t0, stages=dict(decode=t1 - t0, rotate=t2 - t1, view=t3 - t2, restore_view=t4 - t3, unrotate=t5 - t4), peak_mb=resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024)


def main(argv=None) -> None:
    ap = argparse.ArgumentParser(description=__doc__)
    ap.add_argument("--repeat", type=int, default=3)
    ap.add_argument("--child", choices=["ours-wide", "ours-small", "authors"])
    ap.add_argument("--jpeg", type=Path, default=Path("/tmp/panogeo_bench_12k.jpg"))
    ap.add_argument("--out", type=Path, default=ROOT / "benchmarks" / "RESULTS.md")
    args = ap.parse_args(argv)
    if args.child:
        if args.child == "authors":
            res = run_authors(str(args.jpeg))
        else:
            small = args.child == "ours-small"
            run_ours(str(args.jpeg), [6] if small else [6, 7], small)  # warm-up: jit compilation is once per process
            runs = [run_ours(str(args.jpeg), [6] if small else [6, 7], small) for _ in range(args.repeat)]
            res = min(runs, key=lambda r: r["total"])
            res["median_total"] = statistics.median(r["total"] for r in runs)
        print(json.dumps(res))
        return
    if not args.jpeg.is_file():
        make_jpeg(args.jpeg)
    results = {}
    for child in ("ours-wide", "ours-small", "authors"):
        # A fresh process each, so peak memory is the query's own.
        out = subprocess.run([sys.executable, __file__, "--child", child, "--jpeg", str(args.jpeg), "--repeat", str(args.repeat)], capture_output=True, text=True, check=True)
        results[child] = json.loads(out.stdout.strip().splitlines()[-1])
    lines = [MARKER, "## Pipeline overhead, one query on a 11904x5952 JPEG (models excluded)", "",
             "| path | seconds | peak RSS (MB) | stages (s) |", "|---|---:|---:|---|"]
    names = {"ours-wide": "pap_agent, target in cells 6+7 ({views} views)", "ours-small": "pap_agent, small target: zoom into cell 6, then sub-cells 6+7 ({views} view(s))", "authors": "authors' geometry path (numpy + OpenCV re-implementation)"}
    for k, r in results.items():
        names[k] = names[k].format(views=r.get("views", "?"))
        st = ", ".join(f"{a} {b:.3f}" for a, b in r["stages"].items())
        lines.append(f"| {names[k]} | {r.get('median_total', r['total']):.3f} | {r['peak_mb']:.0f} | {st} |")
    lines += ["", "Peak RSS includes the Python, JAX and OpenCV runtimes (about 300-400 MB before any image).", ""]
    section = "\n".join(lines)
    from _results import replace_section

    replace_section(args.out, MARKER, section)
    print(section)


if __name__ == "__main__":
    main()
