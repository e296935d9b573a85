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
    return "\n".join(lines) + "\n"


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
