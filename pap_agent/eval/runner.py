"""The resumable, shardable evaluation runner.

A run folder holds ``run.json`` (what was run), ``results.jsonl`` (one line
per finished sample, flushed and fsynced) and ``masks/<sample_id>.png``. A
sample's mask is written (atomically) before its result line, so after any
kill, SIGKILL included, a rerun skips exactly the samples with a line and
loses nothing; a torn last line is ignored and redone.
"""

from __future__ import annotations

import dataclasses
import json
import os
import threading
import time
from concurrent.futures import ThreadPoolExecutor
from pathlib import Path
from typing import Callable

import numpy as np
import panogeo as pg
from panogeo.io import read_image, write_image

from ..config import PapConfig
from ..imaging import PanoramaSource
from ..pipeline import predict
from .dataset import Sample
from .metrics import SampleScore, score_mask

BackendFactory = Callable[[Sample, np.ndarray], tuple]
"""``(sample, gt_mask) -> (vlm, detector, segmenter)``; oracles use the GT, real models ignore it."""


def parse_shard(text: str) -> tuple[int, int]:
    """``"i/n"`` with ``0 <= i < n``."""
    try:
        i, n = (int(x) for x in text.split("/"))
    except ValueError:
        raise ValueError(f"shard must look like i/n (e.g. 0/4), got {text!r}") from None
    if not (n >= 1 and 0 <= i < n):
        raise ValueError(f"shard needs 0 <= i < n, got {text!r}")
    return i, n


def shard_samples(samples: list[Sample], shard: tuple[int, int]) -> list[Sample]:
    """Every n-th sample starting at i: shards interleave, so each gets every scene type."""
    i, n = shard
    return samples[i::n]


def read_results(run_dir: Path) -> list[dict]:
    """The result lines of a run (a torn or garbled line is skipped)."""
    path = Path(run_dir) / "results.jsonl"
    if not path.is_file():
        return []
    out = []
    for line in path.read_text(encoding="utf-8").splitlines():
        try:
            rec = json.loads(line)
        except json.JSONDecodeError:
            continue
        if isinstance(rec, dict) and "sample_id" in rec:
            out.append(rec)
    return out


def unique_results(run_dir) -> list[dict]:
    """The run's records, one per sample (the last line wins), sorted by sample id."""
    return sorted({r["sample_id"]: r for r in read_results(run_dir)}.values(), key=lambda r: r["sample_id"])


def record_score(rec: dict) -> SampleScore | None:
    """The counts of a result line (None for a sample whose GT could not be read)."""
    if rec.get("gt_pixels") is None:
        return None
    return SampleScore(rec["sample_id"], rec["intersection"], rec["union"], rec["gt_pixels"], rec["pred_pixels"], rec["failed"], rec["scene_type"], rec["hard"])


class _Writer:
    def __init__(self, path: Path):
        path.parent.mkdir(parents=True, exist_ok=True)
        # A torn last line (kill mid-write) would glue onto the next record: start on a fresh line.
        if path.is_file() and path.stat().st_size and not path.read_bytes().endswith(b"\n"):
            with open(path, "ab") as f:
                f.write(b"\n")
        self.f = open(path, "a", encoding="utf-8")
        self.lock = threading.Lock()

    def write(self, rec: dict) -> None:
        line = json.dumps(rec, sort_keys=True) + "\n"
        with self.lock:
            self.f.write(line)
            self.f.flush()
            os.fsync(self.f.fileno())

    def close(self) -> None:
        self.f.close()


class _SourceCache:
    """The last few decoded panoramas: the questions of one scene share one decode."""

    def __init__(self, size: int = 2):
        self.size = size
        self.items: dict[str, PanoramaSource] = {}
        self.lock = threading.Lock()

    def get(self, path: Path) -> PanoramaSource:
        key = str(path)
        with self.lock:
            if key in self.items:
                self.items[key] = self.items.pop(key)  # most recent last
                return self.items[key]
        src = PanoramaSource(path)  # decoding happens lazily, outside the lock
        with self.lock:
            self.items[key] = src
            while len(self.items) > self.size:
                self.items.pop(next(iter(self.items)))
        return src


def _evaluate_one(sample: Sample, run_dir: Path, config: PapConfig, factory: BackendFactory, sources: _SourceCache) -> dict:
    t0 = time.perf_counter()
    base = dict(sample.to_dict(), failed=True, failure=None, intersection=0, union=0, gt_pixels=None, pred_pixels=0, hard=False, iou=0.0, mask_file=None, object_name="", cells=[])
    try:
        gt = pg.binarize(read_image(sample.mask, "L"))
    except (ValueError, OSError) as e:
        return dict(base, failure=f"unreadable GT mask: {e}", seconds=round(time.perf_counter() - t0, 3))
    crit = pg.hard_criteria(gt)
    base.update(hard=crit.hard, gt_pixels=int(gt.sum()), union=int(gt.sum()))
    pred_mask, failure = None, None
    try:
        vlm, detector, segmenter = factory(sample, gt)
        pred = predict(sources.get(sample.image), sample.question, config, vlm=vlm, detector=detector, segmenter=segmenter)
        pred_mask, failure = pred.mask, (None if pred.failure is None else str(pred.failure))
        base.update(object_name=pred.object_name, cells=list(pred.routing.cells))
    except ValueError as e:  # unreadable or malformed image
        failure = f"unusable image: {e}"
    except Exception as e:  # a backend blew up: recorded, the run goes on
        failure = f"{type(e).__name__}: {e}"
    if pred_mask is not None:
        mask_rel = Path("masks") / f"{sample.sample_id}.png"
        tmp = run_dir / mask_rel.with_suffix(".tmp.png")
        write_image(tmp, pred_mask)
        os.replace(tmp, run_dir / mask_rel)
        s = score_mask(pred_mask, gt, sample.sample_id, sample.scene_type, crit.hard)
        # A pipeline failure that left an empty mask is a failed sample (the authors' script has no mask file
        # for it); under the "zero" policy that scores the same as the empty mask itself.
        failed = failure is not None and s.pred_pixels == 0
        base.update(failed=failed, intersection=s.intersection, union=s.union, pred_pixels=s.pred_pixels, iou=round(s.iou(), 6), mask_file=str(mask_rel))
    base.update(failure=failure, seconds=round(time.perf_counter() - t0, 3))
    return base


def run_eval(samples: list[Sample], run_dir, config: PapConfig, factory: BackendFactory, *, workers: int = 1, run_info: dict | None = None, progress: bool = True) -> list[dict]:
    """Evaluate ``samples`` into ``run_dir``, skipping those already finished there.

    Args:
      samples: the (sharded, filtered) samples.
      run_dir: the run folder (created).
      config: pipeline configuration (written to run.json; a rerun must use the same).
      factory: builds the backends for a sample.
      workers: samples in flight (threads); >1 only pays off with HTTP backends.
      run_info: extra description stored in run.json (dataset, shard, backends).
      progress: show a progress bar with ETA and the running gIoU.

    Returns:
      All result records of the run (old and new).

    Raises:
      ValueError: the folder holds a run with another configuration.
    """
    run_dir = Path(run_dir)
    run_dir.mkdir(parents=True, exist_ok=True)
    info = dict(config=config.to_dict(), **(run_info or {}))
    meta = run_dir / "run.json"
    if meta.is_file():
        old = json.loads(meta.read_text())
        if old.get("config") != info["config"]:
            raise ValueError(f"{run_dir} holds a run with another configuration; use a new --out folder")
    else:
        meta.write_text(json.dumps(info, indent=2, sort_keys=True))
    done = {r["sample_id"] for r in read_results(run_dir)}
    todo = [s for s in samples if s.sample_id not in done]
    writer = _Writer(run_dir / "results.jsonl")
    bar = None
    if progress:
        from tqdm import tqdm

        bar = tqdm(total=len(samples), initial=len(samples) - len(todo), desc="pap eval", unit="sample", dynamic_ncols=True)
    previous = read_results(run_dir)
    ious: list[float] = [r["iou"] for r in previous]
    failed = [sum(bool(r["failed"]) for r in previous)]
    lock = threading.Lock()
    sources = _SourceCache(size=max(2, workers))

    def work(sample: Sample) -> None:
        rec = _evaluate_one(sample, run_dir, config, factory, sources)
        writer.write(rec)
        with lock:
            ious.append(rec["iou"])
            failed[0] += bool(rec["failed"])
            if bar is not None:
                bar.update(1)
                bar.set_postfix(gIoU=f"{100 * float(np.mean(ious)):.2f}", failed=failed[0])

    try:
        if workers <= 1:
            for s in todo:
                work(s)
        else:
            with ThreadPoolExecutor(max_workers=workers) as pool:
                list(pool.map(work, todo))
    finally:
        writer.close()
        if bar is not None:
            bar.close()
    return read_results(run_dir)


def scores_of(run_dir) -> tuple[list[SampleScore], list[dict]]:
    """Scores of a run's samples (sorted by id) and the records that could not be scored."""
    recs = unique_results(run_dir)
    scores, invalid = [], []
    for r in recs:
        s = record_score(r)
        (scores.append(s) if s is not None else invalid.append(r))
    return scores, invalid


def rescore(run_dir, gt_lookup: Callable[[dict], np.ndarray] | None = None) -> list[SampleScore]:
    """Recount every sample from its saved mask and the GT (paths from the records); no model runs.

    A sample keeps the ``failed`` flag of its record.
    """
    run_dir = Path(run_dir)
    out = []
    for r in unique_results(run_dir):
        try:
            gt = gt_lookup(r) if gt_lookup else read_image(r["mask"], "L")
        except (ValueError, OSError):
            continue
        pred = read_image(run_dir / r["mask_file"], "L") if r.get("mask_file") else None
        out.append(dataclasses.replace(score_mask(pred, gt, r["sample_id"], r["scene_type"], r["hard"]), failed=bool(r["failed"]) or pred is None))
    return out


def merge_runs(run_dirs: list[Path], out_dir) -> int:
    """Join shard folders into one run folder (masks copied, duplicates dropped); returns the sample count."""
    import shutil

    out_dir = Path(out_dir)
    (out_dir / "masks").mkdir(parents=True, exist_ok=True)
    configs = set()
    seen: dict[str, dict] = {}
    for d in run_dirs:
        d = Path(d)
        if not (d / "run.json").is_file():
            raise ValueError(f"{d} is not a run folder (no run.json)")
        configs.add(json.dumps(json.loads((d / "run.json").read_text())["config"], sort_keys=True))
        for r in read_results(d):
            if r["sample_id"] in seen:
                continue
            seen[r["sample_id"]] = r
            if r.get("mask_file"):
                shutil.copy2(d / r["mask_file"], out_dir / r["mask_file"])
    if len(configs) > 1:
        raise ValueError("the shards were run with different configurations")
    info = json.loads((Path(run_dirs[0]) / "run.json").read_text())
    info["merged_from"] = [str(d) for d in run_dirs]
    info.pop("shard", None)
    (out_dir / "run.json").write_text(json.dumps(info, indent=2, sort_keys=True))
    with open(out_dir / "results.jsonl", "w", encoding="utf-8") as f:
        for sid in sorted(seen):
            f.write(json.dumps(seen[sid], sort_keys=True) + "\n")
    return len(seen)

