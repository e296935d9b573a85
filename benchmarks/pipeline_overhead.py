"""The pipeline's own cost per query on a 11904x5952 JPEG, model calls excluded.

Measures decode, downsample, grid drawing, the cell crop of a second round,
gaze and back-projection (scripted VLM, constant detector and segmenter) over
a sequence of distinct queries in one fresh process (``benchmarks/_queries.py``):
the first query is cold (every compile it needs included), the others warm
but each different (other cells, other view sizes). Next to it the authors'
geometry path (rotate the whole panorama, cut the view, remap the mask back
over the whole panorama) implemented with numpy + OpenCV. Writes a section of
benchmarks/RESULTS.md.
"""

from __future__ import annotations

import argparse
import json
import math
import resource
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))
sys.path.insert(0, str(ROOT / "benchmarks"))
MARKER = "<!-- pipeline -->"


def run_ours(path: str, n: int, seed: int) -> dict:
    """``n`` distinct queries in this process; per-query seconds, stages, views, and the peak RSS."""
    from _queries import random_answers, run_query

    rows = [run_query(path, a) for a in random_answers(np.random.default_rng(seed), n)]
    return dict(rows=rows, peak_mb=resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024)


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


def _median_stages(rows) -> dict:
    keys = sorted({k for r in rows for k in r["stages"]}, key=lambda k: list(rows[0]["stages"]).index(k) if k in rows[0]["stages"] else 99)
    return {k: statistics.median(r["stages"].get(k, 0.0) for r in rows) for k in keys}


def main(argv=None) -> None:
    ap = argparse.ArgumentParser(description=__doc__)
    ap.add_argument("--queries", type=int, default=12, help="distinct queries in the sequence (the first one is cold)")
    ap.add_argument("--seed", type=int, default=1)
    ap.add_argument("--child", choices=["ours", "authors"])
    ap.add_argument("--jpeg", type=Path, default=Path(tempfile.gettempdir()) / "panogeo_bench_12k.jpg")
    ap.add_argument("--no-authors", action="store_true", help="skip the (slow) authors' path")
    ap.add_argument("--json", type=Path, help="also write the raw rows here")
    ap.add_argument("--no-write", action="store_true")
    ap.add_argument("--out", type=Path, default=ROOT / "benchmarks" / "RESULTS.md")
    args = ap.parse_args(argv)
    if args.child:
        res = run_authors(str(args.jpeg)) if args.child == "authors" else run_ours(str(args.jpeg), args.queries, args.seed)
        print(json.dumps(res))
        return
    if not args.jpeg.is_file():
        from _queries import make_jpeg

        make_jpeg(args.jpeg)
    results = {}
    for child in ("ours",) + (() if args.no_authors else ("authors",)):
        # A fresh process each: the first query pays its compiles, and peak memory is the run's own.
        cmd = [sys.executable, __file__, "--child", child, "--jpeg", str(args.jpeg), "--queries", str(args.queries), "--seed", str(args.seed)]
        out = subprocess.run(cmd, capture_output=True, text=True, check=True)
        results[child] = json.loads(out.stdout.strip().splitlines()[-1])
    if args.json:
        args.json.write_text(json.dumps(results, indent=1))
    rows = results["ours"]["rows"]
    warm = rows[1:]
    lines = [MARKER, f"## Pipeline overhead per query on a 11904x5952 JPEG (models excluded), {len(rows)} distinct queries", "",
             "Generated by `benchmarks/pipeline_overhead.py`: one fresh process runs a seeded sequence of distinct queries "
             "(`benchmarks/_queries.py`: one cell, two or three connected cells, or a small target zoomed into sub-cells). "
             "Cold: the first query, every compile included. Warm: the median over the other queries, each different "
             "from the ones before (other cells, other view sizes), so compiles a new query triggers are included.", "",
             "| path | cold: first query s (views) | warm: median s | warm: max s | peak RSS (MB) | warm stage medians (s) |", "|---|---:|---:|---:|---:|---|"]
    st = ", ".join(f"{a} {b:.3f}" for a, b in _median_stages(warm).items())
    lines.append(f"| pap_agent | {rows[0]['seconds']:.3f} ({rows[0]['views']}) | {statistics.median(r['seconds'] for r in warm):.3f} | "
                 f"{max(r['seconds'] for r in warm):.3f} | {results['ours']['peak_mb']:.0f} | {st} |")
    if "authors" in results:
        r = results["authors"]
        st = ", ".join(f"{a} {b:.3f}" for a, b in r["stages"].items())
        lines.append(f"| authors' geometry path (numpy + OpenCV re-implementation), one query | {r['total']:.3f} (1) | - | - | {r['peak_mb']:.0f} | {st} |")
    lines += ["", "| query kind | queries | views per query | warm median s |", "|---|---:|---:|---:|"]
    for kind in ("one cell", "connected cells", "small target"):
        ks = [r for r in warm if r["kind"] == kind]
        if ks:
            lines.append(f"| {kind} | {len(ks)} | {statistics.mean(r['views'] for r in ks):.1f} | {statistics.median(r['seconds'] for r in ks):.3f} |")
    lines += ["", "Peak RSS includes the Python, JAX and OpenCV runtimes (about 300-400 MB before any image).", ""]
    section = "\n".join(lines)
    if not args.no_write:
        from _results import replace_section

        replace_section(args.out, MARKER, section)
    print(section)


if __name__ == "__main__":
    main()
