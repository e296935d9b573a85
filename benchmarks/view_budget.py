"""Where one 1024x1024 view's time goes: panogeo's kernels one by one, beside py360convert and cv2.remap, interleaved.

One view at 90 degrees from a 2000x1000 panorama already on the device (as in `run.py`), uint8 and
float32. Rows: py360convert with its kept sampler; `cv2.remap` with the sampling map computed
beforehand (the floor); panogeo's map kernel alone (`views._uv_chunks`, ERP coordinates of every
pixel); its sampling kernel from that map (`sampling.sample_packed_jit`), and the blend from kept
taps (`sampling.blend_padded_jit`); the two kernels dispatched back to back (each kernel's outputs
given back to the pool once done, as the library does); and `gaze` itself,
with a kept camera and with a new camera every call. Every case runs once untimed before each timed
call, in a new order every round; medians over the rounds. The sum of the map and the sampling is
what a new camera costs at the least, so it says how close a fresh view can come to a target.

`--views 16` times a job of 16 views (16.7M pixels: one kernel call for float32, one per view for uint8) against
16 `cv2.remap` calls, with the page faults of each call: `gaze`, with its results' memory recycled
(`tiles.KEPT_RESULT_BYTES`) and without, with its calls writing into dead outputs of earlier calls
(`tiles.KEPT_DEAD_OUTPUT_BYTES`) and without; its
kernels alone, one call per view, outputs given back to the pool and nothing copied; the kernels as one call
of the whole job (what float32 `gaze` runs; uint8 does not, for its temporaries); and the kernels writing in
place into one donated job buffer, reused once the result is dropped (no copy into the result: an
experiment kept here, not a library path).

    python benchmarks/view_budget.py [--repeat 15] [--views 16]    # prints the table and writes its RESULTS.md section
"""

from __future__ import annotations

import argparse
import resource
import sys
import time
import weakref
from functools import partial
from pathlib import Path

import jax
import numpy as np
from jax import lax

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

import panogeo as pg  # noqa: E402
from panogeo import sampling, tiles, views  # noqa: E402
from panogeo._donated import DEAD  # noqa: E402
from panogeo.camera import tile_params  # noqa: E402

from _floor import FLOOR, remap_floor  # noqa: E402
from _fresh import fresh_cameras  # noqa: E402
from _results import replace_section  # noqa: E402

PEER = "py360convert (cached map)"
IN_PLACE = "panogeo kernels in place into one reused job buffer (experiment)"
NOT_RECYCLED = "panogeo gaze, new cameras each call, results not recycled (`KEPT_RESULT_BYTES = 0`)"
NOT_DONATED = "panogeo gaze, new cameras each call, no dead outputs donated (`KEPT_DEAD_OUTPUT_BYTES = 0`)"
FRESH_16 = "panogeo gaze, new cameras each call"
PER_VIEW = "panogeo kernels alone, one call per view, nothing copied"
ONE_CALL = "panogeo kernels alone, one call of the whole job (`tiles.ONE_CALL_CHUNKS`)"


def as_library(fn):
    """``fn`` run as the library runs its kernels: a new job, and each output given back to the pool once done.

    The next call of an output's shape then writes into it (`panogeo._donated`), as in `gaze`; an output
    dropped instead is freed, and XLA's next one of that size is sometimes mapped anew and faulted in
    (12.6 MB, 3,073 page faults per call in some runs of this script and none in others).
    """
    def run():
        DEAD.new_job()
        outs = fn()
        outs = outs if isinstance(outs, tuple) else (outs,)
        DEAD.give(*(o.block_until_ready() for o in outs))
        return outs[-1]

    return run


def cases(erp: np.ndarray) -> dict:
    """The timed functions for one panorama (its dtype decides py360convert's and panogeo's paths)."""
    import py360convert

    e_j = jax.device_put(erp)
    padded, channels = sampling.padded_erp(e_j), sampling.image_channels(e_j)
    hw = erp.shape[:2]
    cam = pg.Camera.from_degrees(7.0, 10.0, 0.0, 90.0, width=1024, height=1024)
    plan = tiles.plan_chunks(1, (1024, 1024))
    params, origins = jax.device_put(tile_params(cam)[plan.item]), jax.device_put(plan.origin)

    def map_kernel():
        return views._uv_chunks(params, origins, erp_hw=hw, chunk=tiles.CHUNK, convention=cam.convention)

    uv = map_kernel()
    taps = sampling.packed_taps_jit(uv, hw, "bilinear", sampling.compute_dtype(padded.dtype))
    u, v = pg.gaze_coordinates(cam, hw)
    mu, mv = (np.asarray(u) % hw[1]).astype(np.float32), np.asarray(v).astype(np.float32)
    fresh = fresh_cameras(7.0)
    return {
        PEER: lambda: py360convert.e2p(erp, 90, 7.0, 10, (1024, 1024)),
        FLOOR: remap_floor(erp, mu[None], mv[None]),
        "panogeo map kernel alone": as_library(map_kernel),
        "panogeo sampling kernel, from the map": as_library(lambda: sampling.sample_packed_jit(padded, uv, mode="bilinear", channels=channels)),
        "panogeo blend, from kept taps": as_library(lambda: sampling.blend_padded_jit(padded, *taps, channels=channels)),
        "panogeo map + sampling kernels, back to back": as_library(lambda: (m := map_kernel(), sampling.sample_packed_jit(padded, m, mode="bilinear", channels=channels))),
        "panogeo gaze, kept camera": lambda: pg.gaze(e_j, cam),
        "panogeo gaze, a new camera each call": lambda: pg.gaze(e_j, next(fresh)),
    }


def cases_16(erp: np.ndarray) -> dict:
    """The timed functions of a 16-view job (one 1024x1024 view per kernel call), against 16 ``cv2.remap`` calls."""
    e_j = jax.device_put(erp)
    padded, channels = sampling.padded_erp(e_j), sampling.image_channels(e_j)
    hw = erp.shape[:2]
    yaws = np.linspace(-180, 180, 16, endpoint=False) + 7.0
    cams = pg.Camera.from_degrees(yaws, 10.0, 0.0, 90.0, width=1024, height=1024)
    plan = tiles.plan_chunks(16, (1024, 1024))
    params, origins = tile_params(cams)[plan.item], plan.origin
    calls = plan.calls()
    u, v = pg.gaze_coordinates(cams, hw)
    mu = (np.asarray(u) % hw[1]).astype(np.float32).reshape(16, 1024, 1024)
    mv = np.asarray(v).astype(np.float32).reshape(16, 1024, 1024)
    fresh = fresh_cameras(yaws)

    def uv(idx):
        return views._uv_chunks(params[idx], origins[idx], erp_hw=hw, chunk=tiles.CHUNK, convention=cams.convention)

    def call(idx):
        return sampling.sample_packed_jit(padded, uv(idx), mode="bilinear", channels=channels)

    (whole, _), = tiles.plan_chunks(16, (1024, 1024), one_call=True).calls()

    def kernels_only():
        DEAD.new_job()  # as run_chunks: maps given once their sampling is dispatched, outputs once done
        last = None
        for idx, _ in calls:
            m = uv(idx)
            out = sampling.sample_packed_jit(padded, m, mode="bilinear", channels=channels)
            DEAD.give(m)
            if last is not None:
                DEAD.give(last.block_until_ready())
            last = out
        DEAD.give(last.block_until_ready())
        return last

    @jax.jit
    def write(buf, out, start):
        return lax.dynamic_update_slice(buf, out, (start,) + (0,) * (out.ndim - 1))

    @partial(jax.jit, donate_argnums=0)
    def sample_into(buf, start, uv):
        return write(buf, sampling.sample_packed(padded, uv, "bilinear", channels), start)

    spare: list = []

    def in_place():
        buf = spare.pop() if spare else jax.numpy.zeros((plan.size, tiles.CHUNK) + erp.shape[2:], erp.dtype)
        for idx, _ in calls:
            buf = sample_into(buf, np.int32(idx[0]), uv(idx))
        out = np.from_dlpack(buf)  # read-only, no copy; the buffer is reused once this array is dropped
        weakref.finalize(out, spare.append, buf)
        return out.reshape((16, 1024, 1024) + erp.shape[2:])

    def without(budget_name: str):
        def gaze_without():
            budget = getattr(tiles, budget_name)
            setattr(tiles, budget_name, 0)
            try:
                return pg.gaze(e_j, next(fresh))
            finally:
                setattr(tiles, budget_name, budget)

        return gaze_without

    return {
        FLOOR: remap_floor(erp, mu, mv),
        PER_VIEW: kernels_only,
        ONE_CALL: as_library(lambda: (m := uv(whole), sampling.sample_packed_jit(padded, m, mode="bilinear", channels=channels))),
        IN_PLACE: in_place,
        "panogeo gaze, kept cameras (above the kept budget: computed)": lambda: pg.gaze(e_j, cams),
        FRESH_16: lambda: pg.gaze(e_j, next(fresh)),
        NOT_RECYCLED: without("KEPT_RESULT_BYTES"),
        NOT_DONATED: without("KEPT_DEAD_OUTPUT_BYTES"),
    }


def measure(fns: dict, repeat: int, faults: dict | None = None) -> dict[str, float]:
    """Median ms of each function: a settling call before each timed call, a new order every round.

    ``faults``, when given, receives each function's median count of minor page faults per timed call.
    """
    for fn in fns.values():
        for _ in range(3):
            jax.block_until_ready(fn())
    times: dict[str, list[float]] = {k: [] for k in fns}
    counts: dict[str, list[int]] = {k: [] for k in fns}
    keys = list(fns)
    for r in range(repeat):
        for i in np.random.default_rng(r).permutation(len(keys)):
            fn = fns[keys[i]]
            jax.block_until_ready(fn())
            f, t = resource.getrusage(resource.RUSAGE_SELF).ru_minflt, time.perf_counter()
            jax.block_until_ready(fn())
            times[keys[i]].append(time.perf_counter() - t)
            counts[keys[i]].append(resource.getrusage(resource.RUSAGE_SELF).ru_minflt - f)
    if faults is not None:
        faults.update({k: int(np.median(v)) for k, v in counts.items()})
    return {k: 1e3 * float(np.median(v)) for k, v in times.items()}


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--repeat", type=int, default=15, help="rounds")
    ap.add_argument("--views", type=int, choices=(1, 16), default=1, help="one view (beside py360convert) or a job of 16")
    args = ap.parse_args()
    rng = np.random.default_rng(0)
    erp8 = rng.integers(0, 255, (1000, 2000, 3)).astype(np.uint8)
    if args.views == 16:
        return main_16(erp8, args.repeat)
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
    replace_section(Path(__file__).with_name("RESULTS.md"), "<!-- budget -->", "\n".join(lines) + "\n")
    print("\n".join(lines))


def main_16(erp8: np.ndarray, repeat: int) -> None:
    """The 16-view table and its RESULTS.md section."""
    lines = [
        "<!-- budget-16 -->",
        "## A 16-view job's budget (`benchmarks/view_budget.py --views 16`)",
        "",
        "16 views of 1024x1024 from 2000x1000 (float32 `gaze`: one kernel call of the job, `tiles.ONE_CALL_CHUNKS`; uint8: one",
        "call per view), every row interleaved in one process (a settling call",
        f"before each timed call, a new order each of {repeat} rounds), ms and ratio to 16 `cv2.remap` calls with precomputed maps",
        "(`benchmarks/_floor.py`).",
        "",
        "| dtype | case | warm median ms | vs floor | page faults per call |",
        "|---|---|---:|---:|---:|",
    ]
    rows = {}
    for dtype, erp in (("uint8", erp8), ("float32", erp8.astype(np.float32) / 255)):
        faults: dict[str, int] = {}
        rows[dtype] = ms = measure(cases_16(erp), repeat, faults)
        lines += [f"| {dtype} | {k} | {m:.1f} | {m / ms[FLOOR]:.2f} | {faults[k]} |" for k, m in ms.items()]

    def ratios(a: str, b: str) -> str:
        return " and ".join(f"{rows[d][a] / rows[d][b]:.2f}x ({d})" for d in rows)

    lines += [
        "",
        "The floor writes into outputs allocated once, so it pays no page faults; the kernels alone write into dead buffers of",
        "earlier calls, as the library does, and copy nothing (one call per view: the same few buffers, which stay in the L3",
        "cache). A job that returns 16 views writes 50-201 MB of new results. The kernels as one call of the whole job run at",
        f"{ratios(ONE_CALL, PER_VIEW)} the time of the calls per view:",
        "float32 `gaze` runs that call and returns its output, nothing copied; the uint8 kernel keeps its gathered words in XLA",
        "temporaries (16 bytes a pixel, 268 MB for the whole job), faulted in anew every call (the fault column), so uint8",
        "jobs run a call per view and copy. Recycling the dropped results' memory (`tiles.KEPT_RESULT_BYTES`) runs at",
        f"{ratios(FRESH_16, NOT_RECYCLED)} the time of fresh memory in this table, and writing each call into a dead",
        f"output of an earlier call (`tiles.KEPT_DEAD_OUTPUT_BYTES`) at {ratios(FRESH_16, NOT_DONATED)} the time of XLA's",
        "own new buffers (a row without it empties the pool, so the next call of the other rows refills it: their settling",
        f"call). Writing the kernels' outputs in place into one donated job buffer runs at {ratios(IN_PLACE, FRESH_16)}",
        "`gaze`'s time (XLA runs an in-place update on one thread).",
    ]
    replace_section(Path(__file__).with_name("RESULTS.md"), "<!-- budget-16 -->", "\n".join(lines) + "\n")
    print("\n".join(lines))


if __name__ == "__main__":
    main()
