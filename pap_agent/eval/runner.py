"""The resumable, shardable evaluation runner.

A run folder holds ``run.json`` (what produced the run: `provenance`),
``results.jsonl`` (one line per evaluated sample, flushed and fsynced) and
``masks/<sample_id>.png``.

Each line is one of two outcomes:

- a **result**: the pipeline ran to the end. Its mask may be empty, with
  ``failed`` set and the typed ``failure`` (no usable answer, nothing
  detected, ...): a failure of the method, scored by the failure policy.
- **errored**: an infrastructure or input error (a backend unreachable,
  timing out, answering 5xx or crashing; an unreadable panorama or GT mask).
  Not a result: never scored, and the next run into the folder redoes it.

A sample's mask is written (atomically) before its line, so after any kill,
SIGKILL included, a rerun skips exactly the samples with a result line and
loses nothing; a torn last line is ignored and redone; the last line of a
sample wins.
"""

from __future__ import annotations

import dataclasses
import json
import os
import socket
import threading
import time
from collections import Counter
from pathlib import Path
from typing import Callable

import numpy as np
import panogeo as pg
from panogeo.io import image_info, read_image

from ..config import PapConfig
from ..executors import ExecutorSpec
from ..failures import Failure, FailureKind
from ..files import read_jsonl
from ..imaging import PanoramaSource, mask_png
from ..pipeline import predict
from ..runlog import latest_records, run_logged, todo_of
from . import provenance
from .dataset import Sample
from .metrics import SampleScore, score_mask

BackendFactory = Callable[[Sample, np.ndarray, PapConfig], tuple]
"""``(sample, gt_mask, config) -> (vlm, detector, segmenter)``; oracles use the GT and the grid options, real models ignore both."""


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


def is_run_dir(path) -> bool:
    """True for a folder written by `run_eval` or `merge_runs` (it holds ``run.json``)."""
    return (Path(path) / "run.json").is_file()


def read_run_info(run_dir) -> dict:
    """The ``run.json`` of a run folder; ValueError when the folder is not a run."""
    path = Path(run_dir) / "run.json"
    if not path.is_file():
        raise ValueError(f"{run_dir} is not a run folder (no run.json)")
    try:
        return json.loads(path.read_text(encoding="utf-8"))
    except json.JSONDecodeError as e:
        raise ValueError(f"{path} is not valid JSON ({e.msg})") from None


def read_results(run_dir: Path) -> list[dict]:
    """The result lines of a run (a torn or garbled line is skipped)."""
    return [r for r in read_jsonl(Path(run_dir) / "results.jsonl") if "sample_id" in r]


def unique_results(run_dir) -> list[dict]:
    """The run's records, one per sample (the last line wins), sorted by sample id."""
    return sorted({r["sample_id"]: r for r in read_results(run_dir)}.values(), key=lambda r: r["sample_id"])


def record_score(rec: dict) -> SampleScore | None:
    """The counts of a result line; None for an errored sample (not a result)."""
    if rec.get("errored") or rec.get("gt_pixels") is None:
        return None
    return SampleScore(rec["sample_id"], rec["intersection"], rec["union"], rec["gt_pixels"], rec["pred_pixels"], rec["failed"], rec["scene_type"], rec["hard"])


def failure_text(value) -> str:
    """A record's failure (a `Failure.to_dict` dict, or the free text of older runs) for people."""
    if not value:
        return ""
    if isinstance(value, dict):
        return str(Failure.from_dict(value))
    return str(value)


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


def check_inputs(samples: list[Sample]) -> dict[str, Failure]:
    """The samples whose files are unusable, from the files' headers alone (no decoding): ``{sample_id: failure}``.

    Checks that the panorama and the GT mask exist and are images, that the
    panorama is 2:1 and that the mask has the panorama's size. Truncated
    files are found later, when they are decoded.
    """
    headers: dict[Path, object] = {}

    def header(p: Path):
        if p not in headers:
            try:
                headers[p] = image_info(p) if p.is_file() else ValueError(f"file not found: {p}")
            except ValueError as e:
                headers[p] = e
        return headers[p]

    bad: dict[str, Failure] = {}
    for s in samples:
        img, gt = header(Path(s.image)), header(Path(s.mask))
        if isinstance(img, ValueError):
            bad[s.sample_id] = Failure(FailureKind.IMAGE_UNUSABLE, "load", f"panorama: {img}")
        elif img.width != 2 * img.height:
            bad[s.sample_id] = Failure(FailureKind.IMAGE_UNUSABLE, "load", f"panorama {s.image} is {img.width}x{img.height}, not 2:1")
        elif isinstance(gt, ValueError):
            bad[s.sample_id] = Failure(FailureKind.IMAGE_UNUSABLE, "gt", f"GT mask: {gt}")
        elif (gt.width, gt.height) != (img.width, img.height):
            bad[s.sample_id] = Failure(FailureKind.IMAGE_UNUSABLE, "gt", f"GT mask {s.mask} is {gt.width}x{gt.height} but the panorama is {img.width}x{img.height}")
    return bad


def _base_record(sample: Sample, key: str) -> dict:
    return dict(
        sample.to_dict(), identity=key, errored=False, failed=False, failure=None, errors=[], intersection=0, union=0,
        gt_pixels=None, pred_pixels=0, hard=False, iou=0.0, mask_file=None, object_name="", cells=[],
    )


def errored_record(sample: Sample, key: str, failure: Failure, seconds: float = 0.0) -> dict:
    """The line of a sample that produced no result (an infrastructure or input error)."""
    errors = [failure.to_dict()] if failure.is_error else []
    return dict(_base_record(sample, key), errored=True, failure=failure.to_dict(), errors=errors, seconds=round(seconds, 3))


def _read_gt(sample: Sample, erp_hw: tuple[int, int]) -> np.ndarray:
    raw = read_image(sample.mask, "L")
    if raw.shape != tuple(erp_hw):
        raise ValueError(f"GT mask {sample.mask} is {raw.shape[1]}x{raw.shape[0]} but the panorama is {erp_hw[1]}x{erp_hw[0]}")
    gt = pg.binarize(raw)
    if raw.any() and not gt.any():
        raise ValueError(f"GT mask {sample.mask} has values only up to {int(raw.max())}; the protocol binarises at > 127 (expected 0/255)")
    return gt


def _evaluate_one(sample: Sample, config: PapConfig, factory: BackendFactory, sources: _SourceCache, key: str, method=None) -> tuple[dict, bytes | None]:
    """``(record, mask PNG bytes or None)`` of one sample; nothing is written (`pap_agent.runlog` does)."""
    t0 = time.perf_counter()
    try:
        src = sources.get(sample.image)
        src.check()
    except ValueError as e:
        return errored_record(sample, key, Failure(FailureKind.IMAGE_UNUSABLE, "load", str(e)), time.perf_counter() - t0), None
    try:
        gt = _read_gt(sample, src.shape)
    except ValueError as e:
        return errored_record(sample, key, Failure(FailureKind.IMAGE_UNUSABLE, "gt", str(e)), time.perf_counter() - t0), None
    try:
        vlm, detector, segmenter = factory(sample, gt, config)
        if method is None:
            pred = predict(src, sample.question, config, vlm=vlm, detector=detector, segmenter=segmenter)
        else:
            pred = method.predict(src, sample.question, config, vlm=vlm, detector=detector, segmenter=segmenter)
    except Exception as e:  # noqa: BLE001 - a crash outside the stages (factory, a bug): not a result
        return errored_record(sample, key, Failure(FailureKind.BACKEND_ERROR, "pipeline", f"{type(e).__name__}: {e}"), time.perf_counter() - t0), None
    crit = pg.hard_criteria(gt)
    rec = _base_record(sample, key)
    rec.update(hard=crit.hard, object_name=pred.object_name, cells=list(pred.cells), errors=[f.to_dict() for f in pred.errors], views=pred.view_count, follow_rounds=max(0, len(pred.follow) - 1))
    if pred.errored:  # a backend error, even with a non-empty mask (it may be incomplete): not a result
        first = pred.failure if pred.failure is not None and pred.failure.is_error else pred.errors[0]
        return dict(rec, errored=True, failure=first.to_dict(), gt_pixels=int(gt.sum()), pred_pixels=int(pred.mask.sum()), seconds=round(time.perf_counter() - t0, 3)), None
    mask_rel = Path("masks") / f"{sample.sample_id}.png"
    s = score_mask(pred.mask, gt, sample.sample_id, sample.scene_type, crit.hard)
    # The pipeline sets a failure only when the mask is empty: such a sample is "failed" (the authors'
    # script has no mask file for it); under the "zero" policy that scores the same as the empty mask.
    rec.update(
        failed=pred.failure is not None, failure=None if pred.failure is None else pred.failure.to_dict(), intersection=s.intersection, union=s.union,
        gt_pixels=s.gt_pixels, pred_pixels=s.pred_pixels, iou=round(s.iou(), 6), mask_file=str(mask_rel), seconds=round(time.perf_counter() - t0, 3),
    )
    return rec, mask_png(pred.mask)


class EvalCompute:
    """``sample -> (record, mask PNG)`` for an executor: picklable (a Ray actor gets a copy and its own decode cache).

    The factory travels with it: for Ray it must build its backends where it
    runs (`PerWorker`), not carry loaded ones.
    """

    def __init__(self, config: PapConfig, factory: BackendFactory, key: str, cache_size: int = 2, method=None):
        self.config, self.factory, self.key, self.cache_size, self.method = config, factory, key, cache_size, method
        self.sources = _SourceCache(cache_size)

    def __getstate__(self) -> dict:
        return dict(config=self.config, factory=self.factory, key=self.key, cache_size=self.cache_size, method=self.method)

    def __setstate__(self, state: dict) -> None:
        self.__init__(**state)

    def __call__(self, sample: Sample) -> tuple[dict, bytes | None]:
        return _evaluate_one(sample, self.config, self.factory, self.sources, self.key, self.method)


def default_identity(config: PapConfig, samples: list[Sample], backends: dict | None = None, oracle: dict | None = None, dataset: dict | None = None, method: dict | None = None) -> dict:
    """The identity of a run (`provenance`): method, config, backends, oracle, dataset, package versions, git commit."""
    return dict(
        method=method or {"name": "pap"},
        config=config.to_dict(),
        backends=backends or {"vlm": {"kind": "unrecorded (library call)"}, "detector": {"kind": "unrecorded"}, "segmenter": {"kind": "unrecorded"}},
        oracle=oracle or {"mode": "none"},
        dataset=dataset or provenance.dataset_fingerprint(samples, "/"),
        versions=provenance.package_versions(),
        git=dict(commit=provenance.git_state()["commit"]),
    )


def prepare_run_dir(run_dir, identity: dict, invocation: dict | None = None, allow_mismatch: bool = False, dry_run: bool = False) -> str:
    """Create ``run.json``, or check that the folder's results come from this identity; returns the identity key.

    A folder without results takes the new identity. With ``dry_run`` nothing
    is written (the CLI checks before loading any model).

    Raises:
      RunMismatch: the folder holds results made with another identity (each
        difference named) and ``allow_mismatch`` is False.
    """
    run_dir = Path(run_dir)
    key = provenance.identity_key(identity)
    meta = run_dir / "run.json"
    entry = dict(invocation or {}, started=time.strftime("%Y-%m-%dT%H:%M:%S%z"), host=socket.gethostname(), identity=key)
    if not meta.is_file() or not read_results(run_dir):
        info = dict(run_format=provenance.RUN_FORMAT, identity=identity, identity_key=key, identities={key: identity}, invocations=[entry])
    else:
        info = read_run_info(run_dir)
        old = info.get("identity")
        if old is None:
            raise provenance.RunMismatch(f"{run_dir} holds a run from an older version: its provenance", ["identity: <absent> (run)"], "use a new --out folder")
        diffs = provenance.identity_differences(old, identity)
        if diffs and not allow_mismatch:
            raise provenance.RunMismatch(f"{run_dir} holds results whose provenance", diffs, "use a new --out folder, or --allow-mismatch to continue it anyway, recorded in run.json")
        if diffs:
            entry["mismatch_allowed"] = diffs
        info.setdefault("identities", {})[key] = identity
        info.setdefault("invocations", []).append(entry)
    if dry_run:
        return key
    run_dir.mkdir(parents=True, exist_ok=True)
    tmp = meta.with_suffix(".json.tmp")
    tmp.write_text(json.dumps(info, indent=2, sort_keys=True), encoding="utf-8")
    os.replace(tmp, meta)
    return key


@dataclasses.dataclass
class RunOutcome:
    """What `run_eval` did: the selected samples' latest records and how many errored."""

    records: list[dict]
    evaluated: int  # samples evaluated by this call
    stopped: str | None  # why the run stopped before the end (too many backend errors in a row), else None

    @property
    def errored(self) -> list[dict]:
        """The selected samples whose latest record is errored (redone by the next run)."""
        return [r for r in self.records if r.get("errored")]

    def error_counts(self) -> dict[str, int]:
        """``{failure kind: count}`` over the errored records."""
        return dict(Counter((r.get("failure") or {}).get("kind", "unknown") for r in self.errored))


def run_eval(
    samples: list[Sample],
    run_dir,
    config: PapConfig,
    factory: BackendFactory,
    *,
    identity: dict | None = None,
    invocation: dict | None = None,
    allow_mismatch: bool = False,
    invalid: dict[str, Failure] | None = None,
    workers: int = 1,
    max_errors: int = 0,
    progress: bool = True,
    executor: ExecutorSpec | None = None,
    method=None,
) -> RunOutcome:
    """Evaluate ``samples`` into ``run_dir``, skipping those that already have a result there.

    Args:
      samples: the (sharded, filtered) samples.
      run_dir: the run folder (created).
      config: pipeline configuration.
      factory: builds the backends for a sample (`BackendFactory`).
      identity: what produced the run (`provenance`; default: the
        config, versions and commit, backends unrecorded).
      invocation: recorded in run.json beside the identity (selection, workers, device...).
      allow_mismatch: continue a run folder whose identity differs (recorded).
      invalid: samples already known to be unusable (`check_inputs`):
        recorded as errored without running.
      workers: samples in flight (threads); >1 only pays off with HTTP backends.
      max_errors: stop after this many backend errors in a row (0: never).
      progress: show a progress bar with ETA and the running gIoU.
      executor: where the samples run (default: ``workers`` local threads);
        a Ray executor pickles ``factory`` and ``method`` to every actor.
      method: a `Method` (default: the PAP pipeline).

    Returns:
      A `RunOutcome` over ``samples``.

    Raises:
      RunMismatch: the folder holds a run with another identity.
      KeyboardInterrupt: after the writer is closed; every finished sample is on disk.
    """
    run_dir = Path(run_dir)
    executor = executor or ExecutorSpec("local", workers)
    identity = identity or default_identity(config, samples)
    key = prepare_run_dir(run_dir, identity, invocation, allow_mismatch)
    latest = latest_records(run_dir)
    todo = todo_of(samples, lambda s: s.sample_id, latest)
    invalid = invalid or {}
    bar = None
    if progress:
        from tqdm import tqdm

        bar = tqdm(total=len(samples), initial=len(samples) - len(todo), desc="pap eval", unit="sample", dynamic_ncols=True)
    ious = [r["iou"] for sid, r in latest.items() if not r.get("errored")]
    counts = Counter(failed=sum(bool(r.get("failed")) for r in latest.values() if not r.get("errored")))

    def on_record(rec: dict) -> None:
        if rec["errored"]:
            counts["errored"] += 1
        else:
            ious.append(rec["iou"])
            counts["failed"] += bool(rec["failed"])
        if bar is not None:
            bar.update(1)
            bar.set_postfix(gIoU=f"{100 * float(np.mean(ious)) if ious else float('nan'):.2f}", failed=counts["failed"], errored=counts["errored"])

    compute = EvalCompute(config, factory, key, cache_size=max(2, executor.workers if executor.kind == "local" else 2), method=method)
    known_bad = [s for s in todo if s.sample_id in invalid]
    try:
        done = run_logged(known_bad, run_dir, lambda: (lambda s: (errored_record(s, key, invalid[s.sample_id]), None)), ExecutorSpec("local"), on_record=on_record)
        done = run_logged([s for s in todo if s.sample_id not in invalid], run_dir, lambda: compute, executor, max_errors=max_errors, on_record=on_record, describe_failure=failure_text)
    finally:
        if bar is not None:
            bar.close()
    latest = latest_records(run_dir)
    return RunOutcome([latest[s.sample_id] for s in samples if s.sample_id in latest], done.written + len(known_bad), done.stopped)


def scores_of(run_dir) -> tuple[list[SampleScore], list[dict]]:
    """Scores of a run's results (sorted by id) and the errored records (not results, not scored)."""
    scores, errored = [], []
    for r in unique_results(run_dir):
        s = record_score(r)
        (scores.append(s) if s is not None else errored.append(r))
    return scores, errored


def rescore(run_dir, gt_lookup: Callable[[dict], np.ndarray] | None = None) -> list[SampleScore]:
    """Recount every result from its saved mask and the GT (paths from the records); no model runs.

    A sample keeps the ``failed`` flag of its record; errored samples stay unscored.
    """
    run_dir = Path(run_dir)
    out = []
    for r in unique_results(run_dir):
        if record_score(r) is None:
            continue
        try:
            gt = gt_lookup(r) if gt_lookup else read_image(r["mask"], "L")
        except (ValueError, OSError):
            continue
        pred = read_image(run_dir / r["mask_file"], "L") if r.get("mask_file") else None
        out.append(dataclasses.replace(score_mask(pred, gt, r["sample_id"], r["scene_type"], r["hard"]), failed=bool(r["failed"]) or pred is None))
    return out


_OUTCOME = ("errored", "failed", "failure", "intersection", "union", "gt_pixels", "pred_pixels", "iou", "hard", "object_name", "cells")
"""The fields of a record that two shards must agree on (not timings, paths or the identity key)."""


def _outcome(rec: dict) -> dict:
    return {k: rec.get(k) for k in _OUTCOME}


def merge_runs(run_dirs: list[Path], out_dir, allow_mismatch: bool = False) -> int:
    """Join shard folders into a new run folder; returns the sample count.

    A sample in several shards must have the same result in each (an errored
    record gives way to a result). The new folder is written beside
    ``out_dir`` and renamed into place, so a refused merge leaves nothing.

    Raises:
      ValueError: ``out_dir`` exists, a shard is not a run folder, or shards
        hold different results for a sample (the samples are named).
      RunMismatch: the shards' identities differ and ``allow_mismatch`` is False.
    """
    import shutil
    import tempfile

    out_dir = Path(out_dir)
    if out_dir.exists():
        raise ValueError(f"--out {out_dir} already exists; merge writes a new run folder")
    run_dirs = [Path(d) for d in run_dirs]
    infos = [read_run_info(d) for d in run_dirs]
    first = infos[0].get("identity")
    if first is None:
        raise ValueError(f"{run_dirs[0]} is a run from an older version (no identity in run.json)")
    mismatches = []
    for d, info in zip(run_dirs[1:], infos[1:], strict=True):
        diffs = provenance.identity_differences(first, info.get("identity") or {})
        if diffs and not allow_mismatch:
            raise provenance.RunMismatch(f"the provenance of {d} and {run_dirs[0]}", diffs, "--allow-mismatch merges them anyway, recorded in run.json")
        mismatches += [f"{d}: {x}" for x in diffs]
    chosen: dict[str, tuple[dict, Path]] = {}
    conflicts = []
    for d in run_dirs:
        for r in unique_results(d):
            sid = r["sample_id"]
            if sid not in chosen or (chosen[sid][0].get("errored") and not r.get("errored")):
                chosen[sid] = (r, d)
            elif not r.get("errored") and _outcome(r) != _outcome(chosen[sid][0]):
                a = chosen[sid][0]
                conflicts.append(f"{sid} (IoU {a.get('iou')} in {chosen[sid][1]}, {r.get('iou')} in {d})")
    if conflicts:
        raise ValueError(f"{len(conflicts)} sample(s) have different results in different shards: " + "; ".join(conflicts[:5]) + (" ..." if len(conflicts) > 5 else ""))
    out_dir.parent.mkdir(parents=True, exist_ok=True)
    tmp = Path(tempfile.mkdtemp(prefix=f".{out_dir.name}.", dir=out_dir.parent))
    try:
        (tmp / "masks").mkdir()
        for sid, (r, d) in chosen.items():
            if r.get("mask_file") and not r.get("errored"):
                shutil.copy2(d / r["mask_file"], tmp / r["mask_file"])
        info = dict(infos[0])
        info["identities"] = {k: v for i in infos for k, v in i.get("identities", {}).items()}
        info["invocations"] = [dict(e, shard_folder=str(d)) for d, i in zip(run_dirs, infos, strict=True) for e in i.get("invocations", [])]
        info["merged_from"] = [str(d) for d in run_dirs]
        if mismatches:
            info["merge_mismatch_allowed"] = mismatches
        (tmp / "run.json").write_text(json.dumps(info, indent=2, sort_keys=True), encoding="utf-8")
        with open(tmp / "results.jsonl", "w", encoding="utf-8") as f:
            for sid in sorted(chosen):
                f.write(json.dumps(chosen[sid][0], sort_keys=True) + "\n")
        os.replace(tmp, out_dir)
    except BaseException:
        shutil.rmtree(tmp, ignore_errors=True)
        raise
    return len(chosen)
