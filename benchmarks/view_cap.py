"""What a cap on the views per region costs and saves: the measurement behind ``framing.DEFAULT_MAX_VIEWS``.

Part 1 (geometry, fast): every connected union of 1-4 cells of the paper's
4x3 grid, the full sphere, and the 4x3 sub-cells of every cell (a small
target after one zoom) and their neighbour pairs, framed by
``region_cameras`` with each cap: how many views (each one detector and one
segmenter call in the pipeline), their widest FoV and the angular
resolution at the view centre.

Part 2 (``--synth``): the geometry ceiling of the ``paper`` preset on
PAP-Synth (oracle VLM with the paper's error model, GT-as-seen grounding)
with each cap, as in ``benchmarks/synth_ceilings.py``.
"""

from __future__ import annotations

import argparse
import functools
import itertools
import math
import statistics
import sys
import tempfile
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))
sys.path.insert(0, str(ROOT / "benchmarks"))
MARKER = "<!-- viewcap -->"
CAPS = (None, 12, 9, 8, 6, 4)
SYNTH_CAPS = (None, 6, 4)


def connected_unions(grid, max_cells: int) -> list[tuple[int, ...]]:
    out = []
    for k in range(1, max_cells + 1):
        for cells in itertools.combinations(range(1, grid.num_cells + 1), k):
            s, seen, todo = set(cells), set(), [cells[0]]
            while todo:
                c = todo.pop()
                if c not in seen:
                    seen.add(c)
                    todo += [n for n in grid.neighbours(c) if n in s]
            if seen == s:
                out.append(cells)
    return out


def regions():
    import panogeo as pg

    g = pg.Grid()
    unions = connected_unions(g, 4)
    out = {f"{k} connected cells": [g.union(list(c)) for c in unions if len(c) == k] for k in (1, 2, 3, 4)}
    out["all 12 cells"] = [pg.SphericalRegion.full_sphere()]
    subs = []
    for cell in range(1, 13):
        sub = pg.Grid(g.cell(cell))
        subs += [sub.cell(i) for i in range(1, 13)] + [sub.union([i, j]) for i in range(1, 13) for j in sub.neighbours(i) if j > i]
    out["sub-cell unions"] = subs
    return out


def whole_object_size(cams, region, n: int = 32) -> float:
    """Degrees: the widest object lying anywhere inside the region that some view is sure to see whole.

    At a point ``p`` of the region, ``best(p)`` is the largest half-size a
    view leaves around ``p`` (along the view's axes in its tangent plane),
    ``edge(p)`` the distance to the region's border (an object inside the
    region and centred at ``p`` is at most that large). Objects of size
    ``s`` are all seen whole unless some ``p`` has ``best(p) < s / 2 <= edge(p)``:
    the answer is ``2 min best(p)`` over the points where ``best < edge``
    (inf when there are none, as for a single view).
    """
    from panogeo.conventions import axis_center, lonlat_to_vec, unproject, world_to_camera

    lon, lat = np.meshgrid(np.linspace(region.lon_min, region.lon_max, n), np.linspace(region.lat_min, region.lat_max, n))
    lon, lat = lon.ravel(), lat.ravel()
    d = lonlat_to_vec(lon, lat)
    best = np.zeros(len(d))
    for i in range(cams.batch_shape[0]):
        c = cams[i]
        cam = world_to_camera(np.asarray(c.rotation()), d)
        z = np.where(cam[:, 2] > 1e-9, cam[:, 2], np.nan)
        ax, ay = np.arctan(cam[:, 0] / z), np.arctan(cam[:, 1] / z)
        ex, ey = unproject(np.array([-0.5, c.width - 0.5]), np.array([-0.5, c.height - 0.5]), float(c.fx), float(c.fy),
                           axis_center(c.width), axis_center(c.height))
        gx = np.minimum(ax - np.arctan(ex.min()), np.arctan(ex.max()) - ax)
        gy = np.minimum(ay - np.arctan(ey.min()), np.arctan(ey.max()) - ay)
        best = np.fmax(best, np.minimum(gx, gy))
    edge = np.minimum(lat - region.lat_min, region.lat_max - lat)
    if not region.full_turn:
        rel = (lon - region.lon_min) % (2 * math.pi)
        edge = np.minimum(edge, np.minimum(rel, region.lon_width - rel) * np.cos(lat))
    short = best < edge
    return 2 * math.degrees(float(best[short].min())) if short.any() else math.inf


def _deg(x: float) -> str:
    return "whole region" if math.isinf(x) else f"{x:.0f}"


def geometry_rows() -> list[str]:
    import panogeo as pg

    rows = []
    for family, regs in regions().items():
        for cap in CAPS:
            n, fov, ppd, whole = [], [], [], []
            for r in regs:
                cams = pg.region_cameras(r, max_views=cap)
                n.append(cams.batch_shape[0])
                fov.append(math.degrees(float(np.max(cams.fov_x))))
                ppd.append(float(np.max(cams.fx)) * math.pi / 180)
                whole.append(whole_object_size(cams, r))
            multi = [w for k, w in zip(n, whole, strict=True) if k > 1]
            cut = sum(w <= 20 for w in multi)
            rows.append(f"| {family} ({len(regs)}) | {cap or 'none'} | {statistics.mean(n):.2f} | {max(n)} | {sum(n)} | "
                        f"{max(fov):.0f} | {min(ppd):.1f} | {len(multi)} | {_deg(statistics.median(multi)) if multi else '-'} | {cut} |")
    return rows


def synth_rows(args) -> list[str]:
    import panogeo as pg
    from pap_agent import get_preset
    from pap_agent.eval.commands import oracle_factory
    from pap_agent.eval.dataset import load_dataset
    from pap_agent.eval.metrics import breakdown
    from pap_agent.eval.runner import run_eval, scores_of
    from pap_agent.eval.synth import generate

    data = args.work / f"synth_{args.scenes}_{args.height}"
    if not (data / "synth_info.jsonl").is_file():
        generate(data, n_scenes=args.scenes, objects_per_scene=3, erp_hw=(args.height, 2 * args.height), seed=0)
    samples = load_dataset(data)
    original = pg.region_cameras
    rows = []
    try:
        for cap in SYNTH_CAPS:
            # The pipeline calls pg.region_cameras with the default cap: measure each cap by replacing that default.
            pg.region_cameras = functools.partial(original, max_views=cap)
            run = args.work / f"viewcap_{args.height}_{cap}"
            run_eval(samples, run, get_preset("paper"), oracle_factory("all", args.error), progress=False)
            b = breakdown(scores_of(run)[0])
            rows.append(f"| {cap or 'none'} | {b['all'].giou:.2f} | {b['normal'].giou:.2f} | {b['hard'].giou:.2f} | {b['all'].ciou:.2f} |")
            print(rows[-1], flush=True)
    finally:
        pg.region_cameras = original
    return rows


def main(argv=None) -> None:
    ap = argparse.ArgumentParser(description=__doc__)
    ap.add_argument("--synth", action="store_true", help="also run the PAP-Synth ceilings per cap (minutes)")
    ap.add_argument("--scenes", type=int, default=8)
    ap.add_argument("--height", type=int, default=1488)
    ap.add_argument("--error", default="0.15,0.5")
    ap.add_argument("--work", type=Path, default=Path(tempfile.gettempdir()) / "pap_view_cap")
    ap.add_argument("--no-write", action="store_true")
    ap.add_argument("--out", type=Path, default=ROOT / "benchmarks" / "RESULTS.md")
    args = ap.parse_args(argv)
    lines = [MARKER, "## Views per region under a cap (`region_cameras(max_views=...)`)", "",
             "Generated by `benchmarks/view_cap.py`: 10 degree margin, 120 degree max FoV, 1200 px views. Each view is one "
             "detector and one segmenter call. px/deg: angular resolution at the centre of the widest view. Whole object: "
             "for regions framed by several views, the widest object (degrees) lying anywhere in the region that some view "
             "is sure to see whole (median over those regions, and how many get 20 degrees or less: about the 10 degree margin's overlap).", "",
             "| regions | cap | mean views | max views | total views | widest FoV (deg) | lowest px/deg | regions with several views | whole object, median (deg) | regions with whole object <= 20 deg |",
             "|---|---|---:|---:|---:|---:|---:|---:|---:|---:|"]
    lines += geometry_rows()
    print("\n".join(lines), flush=True)
    if args.synth:
        lines += ["", f"Geometry ceiling of `paper` on PAP-Synth ({args.scenes} scenes, ERP {2 * args.height}x{args.height}, "
                  f"oracle VLM with error model {args.error}, GT-as-seen grounding) per cap:", "",
                  "| cap | gIoU all | gIoU Normal | gIoU Hard | cIoU all |", "|---|---:|---:|---:|---:|"]
        lines += synth_rows(args)
    section = "\n".join(lines) + "\n"
    if not args.no_write:
        from _results import replace_section

        replace_section(args.out, MARKER, section)
    print(section)


if __name__ == "__main__":
    main()
