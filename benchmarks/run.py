"""panogeo vs peer panorama libraries, measured side by side in one process.

Writes benchmarks/RESULTS.md with medians (ms) and ratios against the fastest
peer of each case. Run: ``make bench`` (or ``python benchmarks/run.py``).
The machine is noisy: compare ratios from one run, not numbers across runs.
"""

from __future__ import annotations

import argparse
import itertools
import math
import platform
import resource
import statistics
import sys
import time
from pathlib import Path

import jax
import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))
sys.path.insert(0, str(Path(__file__).resolve().parent))
import panogeo as pg  # noqa: E402
from _floor import FLOOR, remap_floor  # noqa: E402
from _fresh import fresh_cameras  # noqa: E402
from _results import replace_section  # noqa: E402

ROOT = Path(__file__).resolve().parent


def median_ms(fn, repeat: int, warmup: int = 3) -> tuple[float, float, int]:
    """``(cold, warm, faults)``: the first call's ms (compiles included), the median ms of ``repeat`` calls after ``warmup`` and their median page faults."""
    return measure({"x": fn}, repeat, warmup)["x"]


def measure(fns: dict, repeat: int, warmup: int = 3) -> dict:
    """``{name: (cold, warm, faults)}`` for each function (ms, ms, median minor page faults of a timed call), the timed calls interleaved round-robin.

    Interleaving puts every library through the same moments of a noisy machine, so the ratios of
    one run are comparable even when the absolute times drift; the order is shuffled every round
    (in one fixed order, panogeo's first row of 16 float32 views ran 1.6x slower than its second, on
    the same code path, issue 19). A function faster than
    :data:`SETTLE_S` gets one untimed call of its own before each timed call: on this shared
    2-core machine a call right after another library's single-threaded work (or an idle moment)
    runs up to 1.5x slower, whichever library it is (issue 19), and the settling call gives every
    library the same warm start.
    """
    cold, times, faults = {}, {k: [] for k in fns}, {k: [] for k in fns}
    for k, fn in fns.items():
        t = time.perf_counter()
        jax.block_until_ready(fn())
        cold[k] = time.perf_counter() - t
        for _ in range(warmup - 1):
            jax.block_until_ready(fn())
    order = list(fns)
    rng = np.random.default_rng(0)
    for _ in range(repeat):
        rng.shuffle(order)  # a new order every round: no library always runs after the same one
        for k in order:
            fn = fns[k]
            if cold[k] < SETTLE_S or (times[k] and times[k][-1] < SETTLE_S):
                jax.block_until_ready(fn())
            f, t = _minor_faults(), time.perf_counter()
            jax.block_until_ready(fn())
            times[k].append(time.perf_counter() - t)
            faults[k].append(_minor_faults() - f)
    return {k: (cold[k] * 1e3, statistics.median(times[k]) * 1e3, int(statistics.median(faults[k]))) for k in fns}


def _minor_faults() -> int:
    """The process's minor page faults so far (memory mapped anew and touched: zeroed pages the call waits for)."""
    return resource.getrusage(resource.RUSAGE_SELF).ru_minflt


SETTLE_S = 0.1
"""Functions faster than this (s) get a settling call before each timed call (see :func:`measure`)."""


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


EAGER = "panogeo gaze, a new camera each call"
JIT = "jax.jit(panogeo.gaze), a new camera each call"
"""The one path, called eagerly and inside a caller's jit: the map and the sampling of every call."""


def bench_views(P, repeat, before=None):
    rows = []
    rng = np.random.default_rng(0)
    erp8 = rng.integers(0, 255, (1000, 2000, 3)).astype(np.uint8)
    erpf = erp8.astype(np.float32) / 255
    jitted = jax.jit(pg.gaze)
    for n_views in (1, 16):
        yaws = np.linspace(-180, 180, n_views, endpoint=False) + 7.0
        cams = pg.Camera.from_degrees(yaws, 10.0, 0.0, 90.0, width=1024, height=1024)
        for dtype, erp in (("float32", erpf), ("uint8", erp8)):
            case = f"e2p 2000x1000 -> {n_views} x 1024x1024 ({dtype})"
            fns = {}
            e_j = jax.device_put(erp)
            fresh, fresh_j = fresh_cameras(yaws), fresh_cameras(yaws)
            fns[EAGER] = lambda e_j=e_j, fresh=fresh: pg.gaze(e_j, next(fresh))
            fns[JIT] = lambda e_j=e_j, fresh=fresh_j: jitted(e_j, next(fresh))
            sampler = pg.ViewSampler(cams, erp.shape[:2])
            fns["panogeo ViewSampler (its taps kept by the caller)"] = lambda e_j=e_j, sampler=sampler: sampler(e_j)
            if before is not None:
                cams_b = before.Camera.from_degrees(yaws, 10.0, 0.0, 90.0, width=1024, height=1024)
                fns["panogeo before (same camera each call)"] = lambda e_j=e_j, cams_b=cams_b: before.gaze(e_j, cams_b)
            map_u, map_v = pg.gaze_coordinates(cams, erp.shape[:2])  # the map stays on the device
            fns["panogeo remap (precomputed map)"] = lambda e_j=e_j, map_u=map_u, map_v=map_v: pg.remap(e_j, map_u, map_v)
            if "py360convert" in P:
                m = P["py360convert"]
                fns["py360convert (cached map)"] = lambda m=m, erp=erp, yaws=yaws: [m.e2p(erp, 90, y, 10, (1024, 1024)) for y in yaws]
                if n_views == 1:
                    offsets = itertools.count(1)
                    fns["py360convert, a new camera each call"] = lambda m=m, erp=erp, yaws=yaws, o=offsets: [
                        m.e2p(erp, 90, y + 1e-3 * next(o), 10, (1024, 1024)) for y in yaws]
            if "pytorch360convert" in P and dtype == "float32":
                torch, m = P["pytorch360convert"]
                t = torch.from_numpy(erp)
                fns["pytorch360convert"] = lambda m=m, t=t, yaws=yaws: [m.e2p(t, 90, float(y), 10, (1024, 1024), channels_first=False) for y in yaws]
            if "equilib" in P and n_views == 1:  # seconds per view: one view only
                m = P["equilib"]
                chw = np.ascontiguousarray(erp.transpose(2, 0, 1))
                rots = [dict(roll=0.0, pitch=-math.radians(10), yaw=math.radians(y)) for y in yaws]
                fns["equilib (numpy)"] = lambda m=m, chw=chw, rots=rots: [m.equi2pers(chw, r, 1024, 1024, 90.0) for r in rots]
            if "cv2" in P:
                mu, mv = cv2_map_for(cams, erp.shape[:2])
                mu, mv = mu.reshape(-1, 1024, 1024), mv.reshape(-1, 1024, 1024)
                fns[FLOOR] = remap_floor(erp, mu, mv)
            rows.append((case, measure(fns, repeat)))
    return rows


def bench_cubemap(P, repeat, before=None):
    rng = np.random.default_rng(1)
    erp8 = rng.integers(0, 255, (1000, 2000, 3)).astype(np.uint8)
    rows = []
    faces = pg.face_cameras(512)
    for dtype, erp in (("uint8", erp8), ("float32", erp8.astype(np.float32) / 255)):
        sampler = pg.ViewSampler(faces, erp.shape[:2])
        fns = {"panogeo e2c": lambda erp=erp: pg.e2c(erp, 512, cube_format="horizon"),
               "panogeo e2c with kept face taps (ViewSampler)": lambda erp=erp, s=sampler: pg.faces_to_format(s(erp), cube_format="horizon")}
        if before is not None:
            fns["panogeo before"] = lambda erp=erp: before.e2c(erp, 512, cube_format="horizon")
        if "py360convert" in P:
            fns["py360convert (cached map)"] = lambda erp=erp: P["py360convert"].e2c(erp, 512, cube_format="horizon")
        if "pytorch360convert" in P and dtype == "float32":
            torch, m = P["pytorch360convert"]
            t = torch.from_numpy(erp)
            fns["pytorch360convert"] = lambda m=m, t=t: m.e2c(t, 512, cube_format="horizon", channels_first=False)
        if "cv2" in P:
            mu, mv = cv2_map_for(faces, erp.shape[:2])
            fns[FLOOR] = remap_floor(erp, mu, mv)
        rows.append((f"e2c 2000x1000 -> 6 faces of 512 ({dtype})", measure(fns, repeat)))
    for dtype, erp in (("uint8", erp8), ("float32", erp8.astype(np.float32) / 255)):
        dice = np.asarray(pg.e2c(erp, 512, cube_format="dice"))
        sampler = pg.CubemapSampler(512, (1000, 2000))
        fns = {"panogeo c2e": lambda dice=dice: pg.c2e(dice, (1000, 2000)),
               "panogeo CubemapSampler (its map kept by the caller)": lambda dice=dice, s=sampler: s(dice)}
        if before is not None:
            fns["panogeo before"] = lambda dice=dice: before.c2e(dice, (1000, 2000))
        if "py360convert" in P:
            fns["py360convert (cached map)"] = lambda dice=dice: P["py360convert"].c2e(dice, 1000, 2000, cube_format="dice")
        if "pytorch360convert" in P and dtype == "float32":
            torch, m = P["pytorch360convert"]
            t = torch.from_numpy(dice)
            fns["pytorch360convert"] = lambda m=m, t=t: m.c2e(t, 1000, 2000, cube_format="dice", channels_first=False)
        rows.append((f"c2e 6 faces of 512 -> 2000x1000 ({dtype})", measure(fns, max(3, repeat // 2))))
    return rows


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


def bench_backprojection(P, repeat, before=None):
    erp_hw = (5952, 11904)
    yy, xx = np.mgrid[0:1200, 0:1200]
    mask = (xx - 600) ** 2 / 400**2 + (yy - 650) ** 2 / 300**2 < 1
    rows = []
    for where, yaw in (("away from the seam", 35.0), ("across the seam", 180.0)):
        cam = pg.Camera.from_degrees(yaw, 15.0, 0.0, 90.0, width=1200, height=1200)
        fns = {
            "panogeo backproject_window (compact)": lambda cam=cam: pg.backproject_window(mask, cam, erp_hw).valid,
            "panogeo compact + numpy paste": lambda cam=cam: compact_to_full(pg.backproject_window(mask, cam, erp_hw)),
            "panogeo backproject (full-size values and validity)": lambda cam=cam: pg.backproject(mask, cam, erp_hw),
        }
        if before is not None:
            cam_b = before.Camera.from_degrees(yaw, 15.0, 0.0, 90.0, width=1200, height=1200)
            fns["panogeo before backproject_window (compact)"] = lambda cam_b=cam_b: before.backproject_window(mask, cam_b, erp_hw).valid
        res = measure(fns, repeat)
        if "cv2" in P:
            res["authors-style whole-ERP map + cv2.remap"] = median_ms(lambda cam=cam: authors_backproject(mask, cam, erp_hw, P["cv2"]), max(2, repeat // 2))
        rows.append((f"backproject 1200x1200 mask -> 11904x5952, {where}", res))
    return rows


def ratios(res: dict) -> tuple[float, float]:
    """The fastest peer's and the floor's warm ms in one case (NaN where absent)."""
    peer = [t for k, (_, t, _) in res.items() if not k.startswith("panogeo") and k != FLOOR]
    return (min(peer) if peer else float("nan")), (res[FLOOR][1] if FLOOR in res else float("nan"))


def to_markdown(sections, before_label: str | None = None) -> str:
    lines = [
        "<!-- peers -->",
        "## Geometry against peer libraries",
        "",
        f"Machine: {platform.machine()}, {jax.device_count()} JAX device(s) ({jax.devices()[0].platform}), "
        f"Python {platform.python_version()}, jax {jax.__version__}. Cold: the case's first call in the process "
        "(compiles included where the case is the first to need a kernel shape); warm: the median of the timed calls "
        "after 3, in ms, every library's calls interleaved round-robin in a new order every round, each call under 0.1 s preceded by an untimed "
        "settling call of its own (a call right after another library's single-threaded work runs up to 1.5x slower, "
        "whichever library it is). py360convert's `(cached map)` rows repeat one camera and reuse its kept "
        "samplers; panogeo keeps nothing between calls: its `a new camera each call` rows (eager, and inside a caller's "
        "`jax.jit`) compute the map and sample every call, and the `ViewSampler` / `CubemapSampler` rows are the "
        "explicit reuse, an object the caller holds. Ratios = warm / the fastest peer library's warm "
        f"(`vs peer`), and warm / `{FLOOR}`'s warm (`vs floor`: OpenCV sampling with the same map computed beforehand, into outputs allocated once, "
        "the cost of sampling alone); < 1 means faster. Page faults: the median minor page faults of a timed call (memory "
        "mapped anew and zeroed as it is first written; what varies most with the process's history). "
        + (f"`panogeo before`: {before_label}, imported in the same process. " if before_label else "")
        + "Generated by `benchmarks/run.py`.",
        "",
    ]
    for title, rows in sections:
        lines += [f"### {title}", "", "| case | library | cold ms | warm median ms | vs peer | vs floor | page faults |",
                  "|---|---|---:|---:|---:|---:|---:|"]
        for case, res in rows:
            peer, floor = ratios(res)
            for lib, (cold, t, faults) in sorted(res.items(), key=lambda kv: kv[1][1]):
                lines.append(f"| {case} | {lib} | {cold:.1f} | {t:.1f} | {t / peer:.2f} | {t / floor:.2f} | {faults} |")
        lines.append("")
    return "\n".join(lines)


def import_before(folder: Path):
    """A copy of another version of panogeo (the package folder renamed ``panogeo_before``) in ``folder``."""
    import importlib

    sys.path.insert(0, str(folder))
    return importlib.import_module("panogeo_before")


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__)
    ap.add_argument("--repeat", type=int, default=7)
    ap.add_argument("--out", type=Path, default=ROOT / "RESULTS.md")
    ap.add_argument("--only", choices=["views", "cubemap", "backprojection"], action="append", help="run only these sections")
    ap.add_argument("--before", type=Path, help="a folder holding another panogeo as package 'panogeo_before' (e.g. main's): adds its rows")
    ap.add_argument("--before-label", default="main's panogeo", help="how the table names --before")
    args = ap.parse_args(argv)
    P = peers()
    before = import_before(args.before) if args.before else None
    benches = {"views": ("Perspective views (e2p)", bench_views), "cubemap": ("Cubemaps (e2c, c2e)", bench_cubemap),
               "backprojection": ("Mask back-projection", bench_backprojection)}
    sections = [(title, fn(P, args.repeat, before)) for key, (title, fn) in benches.items() if not args.only or key in args.only]
    md = to_markdown(sections, args.before_label if before else None)
    replace_section(args.out, "<!-- peers -->", md)
    print(md)


if __name__ == "__main__":
    main()
