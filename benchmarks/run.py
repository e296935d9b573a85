"""panogeo vs peer panorama libraries, measured side by side in one process.

Writes benchmarks/RESULTS.md with medians (ms) and ratios against the fastest
peer of each case. Run: ``make bench`` (or ``python benchmarks/run.py``).
The machine is noisy: compare ratios from one run, not numbers across runs.
"""

from __future__ import annotations

import argparse
import math
import platform
import statistics
import sys
import time
from pathlib import Path

import jax
import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))
sys.path.insert(0, str(Path(__file__).resolve().parent))
import panogeo as pg  # noqa: E402
from _results import replace_section  # noqa: E402

ROOT = Path(__file__).resolve().parent


def median_ms(fn, repeat: int, warmup: int = 3) -> tuple[float, float]:
    """``(cold, warm)`` ms: the first call (compiles included) and the median of ``repeat`` calls after ``warmup``."""
    t = time.perf_counter()
    jax.block_until_ready(fn())
    cold = time.perf_counter() - t
    for _ in range(warmup - 1):
        jax.block_until_ready(fn())
    times = []
    for _ in range(repeat):
        t = time.perf_counter()
        jax.block_until_ready(fn())
        times.append(time.perf_counter() - t)
    return cold * 1e3, statistics.median(times) * 1e3


def peers():
    out = {}
    try:
        import py360convert

        out["py360convert"] = py360convert
    except ImportError:
        pass
    try:
        import torch
        import pytorch360convert

        torch.set_num_threads(2)
        out["pytorch360convert"] = (torch, pytorch360convert)
    except ImportError:
        pass
    try:
        import equilib

        out["equilib"] = equilib
    except ImportError:
        pass
    try:
        import cv2

        out["cv2"] = cv2
    except ImportError:
        pass
    return out


def cv2_map_for(cams: pg.Camera, erp_hw):
    """A cv2.remap map (float32) from panogeo's own coordinates, columns wrapped."""
    u, v = pg.gaze_coordinates(cams, erp_hw)
    u = np.asarray(u) % erp_hw[1]
    return u.astype(np.float32), np.asarray(v).astype(np.float32)


def bench_views(P, repeat):
    rows = []
    rng = np.random.default_rng(0)
    erp8 = rng.integers(0, 255, (1000, 2000, 3)).astype(np.uint8)
    erpf = erp8.astype(np.float32) / 255
    for n_views in (1, 16):
        yaws = np.linspace(-180, 180, n_views, endpoint=False) + 7.0
        cams = pg.Camera.from_degrees(yaws, 10.0, 0.0, 90.0, width=1024, height=1024)
        for dtype, erp in (("float32", erpf), ("uint8", erp8)):
            case = f"e2p 2000x1000 -> {n_views} x 1024x1024 ({dtype})"
            res = {}
            e_j = jax.device_put(erp)
            res["panogeo"] = median_ms(lambda: pg.gaze(e_j, cams), repeat)
            map_u, map_v = (jax.device_put(m) for m in pg.gaze_coordinates(cams, erp.shape[:2]))  # the map stays on the device
            res["panogeo (precomputed map)"] = median_ms(lambda: pg.remap(e_j, map_u, map_v), repeat)
            if "py360convert" in P:
                m = P["py360convert"]
                res["py360convert (cached map)"] = median_ms(lambda: [m.e2p(erp, 90, y, 10, (1024, 1024)) for y in yaws], repeat)
            if "pytorch360convert" in P and dtype == "float32":
                torch, m = P["pytorch360convert"]
                t = torch.from_numpy(erp)
                res["pytorch360convert"] = median_ms(
                    lambda: [m.e2p(t, 90, float(y), 10, (1024, 1024), channels_first=False) for y in yaws], repeat
                )
            if "equilib" in P:
                m = P["equilib"]
                chw = np.ascontiguousarray(erp.transpose(2, 0, 1))
                rots = [dict(roll=0.0, pitch=-math.radians(10), yaw=math.radians(y)) for y in yaws]
                res["equilib (numpy)"] = median_ms(
                    lambda: [m.equi2pers(chw, r, 1024, 1024, 90.0) for r in rots], max(2, repeat // 3)
                )
            if "cv2" in P:
                cv2 = P["cv2"]
                mu, mv = cv2_map_for(cams, erp.shape[:2])
                mu, mv = mu.reshape(-1, 1024, 1024), mv.reshape(-1, 1024, 1024)
                res["cv2.remap (precomputed map)"] = median_ms(
                    lambda: [cv2.remap(erp, mu[i], mv[i], cv2.INTER_LINEAR, borderMode=cv2.BORDER_WRAP) for i in range(n_views)],
                    repeat,
                )
            rows.append((case, res))
    return rows


def bench_cubemap(P, repeat):
    rng = np.random.default_rng(1)
    erp = rng.integers(0, 255, (1000, 2000, 3)).astype(np.uint8)
    res = {"panogeo": median_ms(lambda: pg.e2c(erp, 512, cube_format="horizon"), repeat)}
    if "py360convert" in P:
        res["py360convert (cached map)"] = median_ms(lambda: P["py360convert"].e2c(erp, 512, cube_format="horizon"), repeat)
    if "pytorch360convert" in P:
        torch, m = P["pytorch360convert"]
        t = torch.from_numpy(erp.astype(np.float32))
        res["pytorch360convert (float32)"] = median_ms(lambda: m.e2c(t, 512, cube_format="horizon", channels_first=False), repeat)
    if "cv2" in P:
        cv2 = P["cv2"]
        mu, mv = cv2_map_for(pg.face_cameras(512), erp.shape[:2])
        res["cv2.remap (precomputed map)"] = median_ms(
            lambda: [cv2.remap(erp, mu[i], mv[i], cv2.INTER_LINEAR, borderMode=cv2.BORDER_WRAP) for i in range(6)], repeat
        )
    return [("e2c 2000x1000 -> 6 faces of 512 (uint8)", res)]


def authors_backproject(mask, cam: pg.Camera, erp_hw, cv2):
    """Whole-panorama remap, as the authors' code does: a map for every ERP pixel."""
    h, w = erp_hw
    lon = (np.arange(w, dtype=np.float32) + 0.5) * (2 * np.pi / w) - np.pi
    lat = np.pi / 2 - (np.arange(h, dtype=np.float32) + 0.5) * (np.pi / h)
    r = np.asarray(cam.rotation(), np.float32)
    cl, sl = np.cos(lat)[:, None], np.sin(lat)[:, None]
    so, co = np.sin(lon)[None, :], np.cos(lon)[None, :]
    c = [cl * (r[0, k] * so + r[2, k] * co) + r[1, k] * sl for k in range(3)]
    z = np.where(c[2] > 0, c[2], np.nan)
    x = (cam.cx + float(cam.fx) * c[0] / z).astype(np.float32)
    y = (cam.cy - float(cam.fy) * c[1] / z).astype(np.float32)
    return cv2.remap(mask.astype(np.uint8) * 255, x, y, cv2.INTER_NEAREST, borderMode=cv2.BORDER_CONSTANT)


def compact_to_full(res: pg.WindowedValues) -> np.ndarray:
    """The full ERP mask from the compact form (one back-projection, one paste)."""
    return res.window.paste(res.values)


def bench_backprojection(P, repeat):
    erp_hw = (5952, 11904)
    yy, xx = np.mgrid[0:1200, 0:1200]
    mask = (xx - 600) ** 2 / 400**2 + (yy - 650) ** 2 / 300**2 < 1
    rows = []
    for where, yaw in (("away from the seam", 35.0), ("across the seam", 180.0)):
        cam = pg.Camera.from_degrees(yaw, 15.0, 0.0, 90.0, width=1200, height=1200)
        res = {
            "panogeo backproject_window (compact)": median_ms(lambda cam=cam: pg.backproject_window(mask, cam, erp_hw).valid, repeat),
            "panogeo compact + numpy paste": median_ms(lambda cam=cam: compact_to_full(pg.backproject_window(mask, cam, erp_hw)), repeat),
            "panogeo backproject (full-size values and validity)": median_ms(lambda cam=cam: pg.backproject(mask, cam, erp_hw), repeat),
        }
        if "cv2" in P:
            res["authors-style whole-ERP map + cv2.remap"] = median_ms(lambda cam=cam: authors_backproject(mask, cam, erp_hw, P["cv2"]), max(2, repeat // 2))
        rows.append((f"backproject 1200x1200 mask -> 11904x5952, {where}", res))
    return rows


def to_markdown(sections) -> str:
    lines = [
        "<!-- peers -->",
        "## Geometry against peer libraries",
        "",
        f"Machine: {platform.machine()}, {jax.device_count()} JAX device(s) ({jax.devices()[0].platform}), "
        f"Python {platform.python_version()}, jax {jax.__version__}. Cold: the case's first call in the process "
        "(compiles included where the case is the first to need a kernel shape); warm: the median after 3 calls, in ms. "
        "Ratio = warm / fastest peer's warm (< 1 means panogeo is faster). Generated by `benchmarks/run.py`.",
        "",
    ]
    for title, rows in sections:
        lines += [f"### {title}", "", "| case | library | cold ms | warm median ms | ratio vs fastest peer |", "|---|---|---:|---:|---:|"]
        for case, res in rows:
            peer_times = [t for k, (_, t) in res.items() if not k.startswith("panogeo")]
            best = min(peer_times) if peer_times else float("nan")
            for lib, (cold, t) in sorted(res.items(), key=lambda kv: kv[1][1]):
                lines.append(f"| {case} | {lib} | {cold:.1f} | {t:.1f} | {t / best:.2f} |")
        lines.append("")
    return "\n".join(lines)


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__)
    ap.add_argument("--repeat", type=int, default=7)
    ap.add_argument("--out", type=Path, default=ROOT / "RESULTS.md")
    ap.add_argument("--only", choices=["views", "cubemap", "backprojection"], action="append", help="run only these sections")
    args = ap.parse_args(argv)
    P = peers()
    benches = {"views": ("Perspective views (e2p)", bench_views), "cubemap": ("Cubemap (e2c)", bench_cubemap),
               "backprojection": ("Mask back-projection", bench_backprojection)}
    sections = [(title, fn(P, args.repeat)) for key, (title, fn) in benches.items() if not args.only or key in args.only]
    md = to_markdown(sections)
    replace_section(args.out, "<!-- peers -->", md)
    print(md)


if __name__ == "__main__":
    main()
