"""Where one 1024x1024 view's time goes: panogeo's kernels one by one, beside py360convert and cv2.remap, interleaved.

One view at 90 degrees from a 2000x1000 panorama already on the device (as in `run.py`), uint8 and
float32. Rows: py360convert with its kept sampler; `cv2.remap` with the sampling map computed
beforehand (the floor); panogeo's map kernel alone (`views._uv_chunks`, ERP coordinates of every
pixel); its sampling kernel from that map (`sampling.sample_packed_jit`), and the blend from kept
taps (`sampling.blend_padded_jit`); the two kernels dispatched back to back; and `gaze` itself,
with a kept camera and with a new camera every call. Every case runs once untimed before each timed
call, in a new order every round; medians over the rounds. The sum of the map and the sampling is
what a new camera costs at the least, so it says how close a fresh view can come to a target.

    python benchmarks/view_budget.py [--repeat 15]    # prints the table and writes its RESULTS.md section
"""

from __future__ import annotations

import argparse
import itertools
import sys
import time
from pathlib import Path

import jax
import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

import panogeo as pg  # noqa: E402
from panogeo import sampling, tiles, views  # noqa: E402
from panogeo.camera import tile_params  # noqa: E402

PEER, FLOOR = "py360convert (cached map)", "cv2.remap (precomputed map)"


def cases(erp: np.ndarray) -> dict:
    """The timed functions for one panorama (its dtype decides py360convert's and panogeo's paths)."""
    import cv2
    import py360convert

    e_j = jax.device_put(erp)
    padded, channels = sampling.padded_erp(e_j), sampling.image_channels(e_j)
    hw = erp.shape[:2]
    cam = pg.Camera.from_degrees(7.0, 10.0, 0.0, 90.0, width=1024, height=1024)
    plan = tiles.plan_chunks(1, (1024, 1024))
    params, origins = jax.device_put(tile_params(cam)[plan.item]), jax.device_put(plan.origin)

    def map_kernel():
        return views._uv_chunks(params, origins, hw, tiles.CHUNK, cam.convention)

    uv = map_kernel()
    taps = sampling.packed_taps_jit(uv, hw, "bilinear", sampling.compute_dtype(padded.dtype))
    u, v = pg.gaze_coordinates(cam, hw)
    mu, mv = (np.asarray(u) % hw[1]).astype(np.float32), np.asarray(v).astype(np.float32)
    fresh = itertools.cycle([pg.Camera.from_degrees(7.0 + 1e-3 * k, 10.0, 0.0, 90.0, width=1024, height=1024) for k in range(1, 101)])
    return {
        PEER: lambda: py360convert.e2p(erp, 90, 7.0, 10, (1024, 1024)),
        FLOOR: lambda: cv2.remap(erp, mu, mv, cv2.INTER_LINEAR, borderMode=cv2.BORDER_WRAP),
        "panogeo map kernel alone": map_kernel,
        "panogeo sampling kernel, from the map": lambda: sampling.sample_packed_jit(padded, uv, mode="bilinear", channels=channels),
        "panogeo blend, from kept taps": lambda: sampling.blend_padded_jit(padded, *taps, channels=channels),
        "panogeo map + sampling kernels, back to back": lambda: sampling.sample_packed_jit(padded, map_kernel(), mode="bilinear", channels=channels),
        "panogeo gaze, kept camera": lambda: pg.gaze(e_j, cam),
        "panogeo gaze, a new camera each call": lambda: pg.gaze(e_j, next(fresh)),
    }


def measure(fns: dict, repeat: int) -> dict[str, float]:
    """Median ms of each function: a settling call before each timed call, a new order every round."""
    for fn in fns.values():
        for _ in range(3):
            jax.block_until_ready(fn())
    times: dict[str, list[float]] = {k: [] for k in fns}
    keys = list(fns)
    for r in range(repeat):
        for i in np.random.default_rng(r).permutation(len(keys)):
            fn = fns[keys[i]]
            jax.block_until_ready(fn())
            t = time.perf_counter()
            jax.block_until_ready(fn())
            times[keys[i]].append(time.perf_counter() - t)
    return {k: 1e3 * float(np.median(v)) for k, v in times.items()}


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--repeat", type=int, default=15, help="rounds")
    args = ap.parse_args()
    rng = np.random.default_rng(0)
    erp8 = rng.integers(0, 255, (1000, 2000, 3)).astype(np.uint8)
    lines = [
        "<!-- budget -->",
        "## One view's budget (`benchmarks/view_budget.py`)",
        "",
        "One 1024x1024 view from 2000x1000, every row interleaved in one process (a settling call before each timed call, a new",
        f"order each of {args.repeat} rounds), ms and ratios to py360convert's kept sampler and to `cv2.remap` with a precomputed map.",
        "The map and the sampling kernels are what `gaze` runs for a new camera; their sum is the least a new camera costs.",
        "",
        "| dtype | case | warm median ms | vs py360convert | vs floor |",
        "|---|---|---:|---:|---:|",
    ]
    for dtype, erp in (("uint8", erp8), ("float32", erp8.astype(np.float32) / 255)):
        ms = measure(cases(erp), args.repeat)
        for k, m in ms.items():
            lines.append(f"| {dtype} | {k} | {m:.2f} | {m / ms[PEER]:.2f} | {m / ms[FLOOR]:.2f} |")
    lines += [
        "",
        "`gaze` with a new camera costs the two kernels plus the host work around them (camera parameters, the chunk plan, the",
        "transfers and the result array): the gap between its row and the back-to-back row. A kept camera only blends. The",
        "peers' own times move between runs and scripts (py360convert's uint8 view took 12.5-14.4 ms in `run.py`'s six runs and",
        "16-20 ms alone in this session), so compare ratios within one table.",
    ]
    from _results import replace_section

    replace_section(Path(__file__).with_name("RESULTS.md"), "<!-- budget -->", "\n".join(lines) + "\n")
    print("\n".join(lines))


if __name__ == "__main__":
    main()
