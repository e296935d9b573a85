"""What the head node of a Ray run of `pap dataset pseudo` / `pap eval` receives and writes per question, measured here.

Every result reaches the command on the head node as its record and its mask *PNG bytes* (the actors encode
the mask; `PseudoCompute` / `EvalCompute` return `(record, mask_png(mask))`, never the array), and the head
writes it: the mask atomically (temporary file, fsync, rename), then one fsynced log line
(`pap_agent.runlog.run_logged`). This measures both sides on masks at PAP-12K's resolution (11904x5952):

- bytes per result: the mask PNG of an object covering 0.5 %, 2 % and 8 % of the panorama (one blob, or
  the same area in eight pieces) and a typical record (a `pap dataset pseudo` line with six views);
- the head's time per result (write the mask + append the fsynced line) on this machine's disk, over
  `--n` results, which bounds the results per second one head can take.

    python benchmarks/head_node_load.py            # prints a JSON summary (benchmarks/RESULTS.md quotes it)
"""

from __future__ import annotations

import argparse
import json
import statistics
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

H, W = 5952, 11904


def blob_mask(fraction: float, pieces: int, rng) -> np.ndarray:
    """``pieces`` random ellipses covering about ``fraction`` of an H x W panorama."""
    m = np.zeros((H, W), bool)
    area = fraction * H * W / pieces
    yy, xx = np.ogrid[:H, :W]
    for _ in range(pieces):
        a = np.sqrt(area / np.pi) * rng.uniform(0.7, 1.4)
        b = area / (np.pi * a)
        cy, cx = rng.uniform(0.2 * H, 0.8 * H), rng.uniform(0.1 * W, 0.9 * W)
        m |= ((yy - cy) / b) ** 2 + ((xx - cx) / a) ** 2 <= 1.0
    return m


def main() -> None:
    from pap_agent.files import JsonlWriter, atomic_write
    from pap_agent.imaging import mask_png

    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--n", type=int, default=200, help="results written in the timing (default 200)")
    args = ap.parse_args()
    rng = np.random.default_rng(0)
    sizes = {}
    for frac in (0.005, 0.02, 0.08):
        for pieces in (1, 8):
            m = blob_mask(frac, pieces, rng)
            t0 = time.perf_counter()
            png = mask_png(m)
            sizes[f"{frac:g}x{pieces}"] = dict(png_bytes=len(png), array_bytes=m.size, encode_s=round(time.perf_counter() - t0, 3))
    views = [dict(yaw=1.0, pitch=0.1, roll=0.0, fov=1.57, width=1024, height=1024)] * 6
    record = dict(sample_id="x" * 40, scene_type="livingroom", scene_id="s" * 16, panorama="/data/panos/livingroom/" + "s" * 16 + ".jpg", object="sofa", question="Where can I sit down to read a book?",
                  candidate="c" * 24, models=["Qwen/Qwen3-VL-32B-Instruct"], object_dir="sofa-12345678", identity="k" * 16, errored=False, failed=False, failure=None, errors=[], object_name="sofa",
                  cells=[5, 6, 7], views=views, quality=dict(detector_score=0.8, segmenter_score=0.9, view_agreement=0.7, border_free=1, mask_fraction=0.02), mask_file="masks/" + "x" * 40 + ".png", pred_pixels=1417000, seconds=12.3)
    record_bytes = len(json.dumps(record, ensure_ascii=False, sort_keys=True)) + 1
    png = mask_png(blob_mask(0.02, 1, rng))
    with tempfile.TemporaryDirectory(dir=ROOT) as d:  # the disk a run folder would be on
        run = Path(d)
        writer = JsonlWriter(run / "results.jsonl")
        per = []
        for i in range(args.n):
            t0 = time.perf_counter()
            atomic_write(run / "masks" / f"{i:06d}.png", png)
            writer.write(dict(record, sample_id=f"{i:06d}"))
            per.append(time.perf_counter() - t0)
        writer.close()
    out = dict(mask_png=sizes, record_bytes=record_bytes, head_write_s_median=round(statistics.median(per), 5), head_write_s_p90=round(sorted(per)[int(0.9 * len(per))], 5), n=args.n,
               head_results_per_s=round(1.0 / statistics.median(per), 1))
    print(json.dumps(out, indent=1))


if __name__ == "__main__":
    main()
