"""Where a view's time goes, eagerly and inside a caller's ``jax.jit``: the same kernels, the same rows.

For 1 and 16 views of 1024x1024 at 90 degrees from a 2000x1000 panorama (a jax array already),
uint8 and float32, a new camera every call, it times in one process, interleaved:

- ``gaze`` eagerly and ``jax.jit(gaze)``;
- the pieces of the kernel, each jitted alone: padding the panorama, the map
  (``gaze_coordinates``), the sampling at a precomputed map (``remap``), and a
  :class:`panogeo.ViewSampler`'s blend of kept taps;
- ``cv2.remap`` with the map precomputed, into outputs allocated once (the floor).

Writes the ``<!-- one-path -->`` section of benchmarks/RESULTS.md (``--no-write`` prints only).
"""

from __future__ import annotations

import argparse
import itertools
import os
import sys
from pathlib import Path

import jax
import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))
sys.path.insert(0, str(Path(__file__).resolve().parent))
import panogeo as pg  # noqa: E402
from _floor import remap_floor  # noqa: E402
from _results import replace_section  # noqa: E402
from panogeo import sampling  # noqa: E402
from run import measure  # noqa: E402

MARKER = "<!-- one-path -->"


def cameras(yaws, k):
    return pg.Camera.from_degrees(yaws + 1e-3 * k, 10.0, 0.0, 90.0, width=1024, height=1024)


def case(n_views: int, dtype: str, repeat: int) -> dict:
    rng = np.random.default_rng(0)
    erp = rng.integers(0, 255, (1000, 2000, 3)).astype(np.uint8)
    erp = erp if dtype == "uint8" else erp.astype(np.float32) / 255
    e = jax.device_put(erp)
    yaws = np.linspace(-180, 180, n_views, endpoint=False) + 7.0
    count = itertools.count(1)
    jitted = jax.jit(pg.gaze)
    pad = jax.jit(sampling.pad_for_sampling)
    coords = jax.jit(pg.gaze_coordinates, static_argnums=1)
    cam = cameras(yaws, 0)
    u, v = pg.gaze_coordinates(cam, erp.shape[:2])
    sampler = pg.ViewSampler(cam, erp.shape[:2])
    kept = {"result": sampler(e)}

    def into():
        kept["result"] = sampler(e, out=kept["result"])
        return kept["result"]

    mu = (np.asarray(u) % 2000).astype(np.float32).reshape(-1, 1024, 1024)
    mv = np.asarray(v).astype(np.float32).reshape(-1, 1024, 1024)
    fns = {
        "gaze (eager)": lambda: pg.gaze(e, cameras(yaws, next(count))),
        "jax.jit(gaze)": lambda: jitted(e, cameras(yaws, next(count))),
        "pad alone": lambda: pad(e),
        "map alone (gaze_coordinates, eager)": lambda: pg.gaze_coordinates(cameras(yaws, next(count)), erp.shape[:2]),
        "map alone (jax.jit(gaze_coordinates))": lambda: coords(cameras(yaws, next(count)), erp.shape[:2]),
        "sampling alone (remap at a precomputed map)": lambda: pg.remap(e, u, v),
        "ViewSampler (kept taps: pad + blend)": lambda: sampler(e),
        "ViewSampler, out= (writes into the previous result)": lambda: into(),
        "cv2.remap floor": remap_floor(erp, mu, mv),
    }
    return measure(fns, repeat)


def to_markdown(results: dict) -> str:
    load = os.getloadavg()[0]
    lines = [MARKER, "## One path: eager and jitted views, and where their time goes (`benchmarks/one_path.py`)", "",
             f"1024x1024 views at 90 degrees from a 2000x1000 jax panorama, a new camera every call; warm medians in ms, "
             f"every row of a case interleaved in one process (load average {load:.1f} at the end of the run). "
             "`vs floor`: against `cv2.remap` with the map precomputed into outputs allocated once.", "",
             "| case | row | warm ms | vs floor | vs eager | page faults |", "|---|---|---:|---:|---:|---:|"]
    for name, res in results.items():
        floor, eager = res["cv2.remap floor"][1], res["gaze (eager)"][1]
        for row, (_, t, faults) in res.items():
            lines.append(f"| {name} | {row} | {t:.1f} | {t / floor:.2f} | {t / eager:.2f} | {faults:.0f} |")
    return "\n".join(lines + [""] + WHERE_THE_TIME_GOES) + "\n"


WHERE_THE_TIME_GOES = [
    "**Where the time goes** (XLA's own per-kernel times from `jax.profiler`, eager `gaze`, 2026-12-25, medians of 10",
    "calls in one process; ms per call). The kernel is one jitted function: pad the panorama, then a loop over calls of 8",
    "runs of 16384 pixels whose step computes its map and samples it inside a conditional (`panogeo/_loops.py`).",
    "",
    "| case | map (all steps) | sampling (all steps) | padding | result's first touch | other |",
    "|---|---:|---:|---:|---:|---:|",
    "| 1 view uint8 | 2.1 | 2.6 (1.9 word gathers, 0.7 blend) | 2.3 (words, then padded) | under 0.5 | |",
    "| 1 view float32 | 2.7 | 4.1 | 9.1 (most of it page faults) | 0.7 | step copies 1.0 |",
    "| 16 views uint8 | 33 | 37 (26 word gathers, 11 blend) | under 2 | 17 (50 MB) | step copies 4.5, freeing the previous result 6 |",
    "| 16 views float32 | 36 | 48 | under 10 | 68 (201 MB) | step copies 18, freeing the previous result 17 |",
    "",
    "- **The map** costs about 2-2.5 ms per million pixels (two atan2 and a square root per pixel, from the view's 9 ray",
    "  coefficients; a run's pixels take them from its first view or the next by selects, 2x faster than a gather per pixel).",
    "- **Sampling** runs as when called alone: 3-4 ms per million float32 RGB pixels, 2.5 ms for uint8 (read as 32-bit",
    "  words, one 8-byte read per tap row). Until 2026-12-25 the blend was fused into the loop's in-place update of the",
    "  stacked result, which XLA's CPU backend runs on one thread and slowly (7.5 ms per million float32 pixels; 2.5 ms for",
    "  a step of 131072 pixels that takes 0.6 ms alone); a conditional whose two branches are the sampling keeps it a",
    "  computation of its own (`map_then_sample`), at the price of copying each step's result into the stack.",
    "- **The padding** of a float32 panorama (24 MB) takes 2.3 ms when its buffer is reused and 7-13 ms when glibc hands",
    "  out fresh pages: a freed buffer of the same size is mmapped anew (its dynamic mmap threshold equals the last freed",
    "  size, and a request of that size is mmapped again), so whether it faults depends on the process's history. uint8",
    "  words are 8 MB and stay in the heap.",
    "- **A fresh result** is first touched when XLA zero-fills the stacked output: 68 ms for 16 float32 views (201 MB,",
    "  49k page faults) and 17 ms for 16 uint8 views, and freeing it costs another 17 ms (`del` of a 201 MB result, timed",
    "  alone). The cv2.remap floor writes into outputs allocated once, so it never pays this; a plain",
    "  `jax.jit(lambda x: x + 1)` with a fresh 201 MB result costs 86 ms here against 10 ms donated. This is why 16 float32",
    "  views stay at about 3-4x the floor (`ViewSampler(..., out=)` writing into the previous result: 1.4-1.7x).",
    "- **jit against eager**: the same kernel. Under a caller's jit the loop's output is the result itself (whole rows);",
    "  eagerly the result is a zero-copy prefix of it.",
]


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__)
    ap.add_argument("--repeat", type=int, default=7)
    ap.add_argument("--views", type=int, nargs="*", default=[1, 16])
    ap.add_argument("--no-write", action="store_true")
    args = ap.parse_args(argv)
    results = {f"{n} view{'s' if n > 1 else ''} {dt}": case(n, dt, args.repeat) for n in args.views for dt in ("uint8", "float32")}
    md = to_markdown(results)
    print(md)
    if not args.no_write:
        replace_section(Path(__file__).resolve().parent / "RESULTS.md", MARKER, md)


if __name__ == "__main__":
    main()
