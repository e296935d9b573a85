"""The data engine: pseudo-labels for every question of every panorama, in the PAP-12K layout, resumable.

``pap dataset pseudo`` runs the pipeline on each (panorama, question) of a
``pap dataset qa`` queue and writes what it finds as a dataset that ``pap
eval`` and ``pap annotate`` open::

    <dataset>/<scene_type>/<scene_id>/<scene_id>.jpg              (linked or copied)
    <dataset>/<scene_type>/<scene_id>/<object>-<hash>/mask.png    (0/255)
    .../affordance_question.txt                                    (the question)
    .../annotation.json   (the annotation store's format: one save by "pap dataset pseudo",
                           so it waits in review mode, plus "pseudo_label": provenance and quality)
    <dataset>/.pap_pseudo/run.json       (the run's identity: pap eval's provenance)
    <dataset>/.pap_pseudo/results.jsonl  (one fsynced line per (panorama, question))
    <dataset>/.pap_pseudo/masks/<sample_id>.png
    <dataset>/.pap_pseudo/dropped.jsonl  (what --min-quality or an empty mask kept out, with the reason)

One question is one object folder (its own mask): the pipeline answers each
question on its own. The log is written exactly as ``pap eval``'s
(`pap_agent.runlog`): a rerun redoes only the missing and errored lines,
and a folder made with another preset, other backends or other code is
refused (`pap_agent.eval.runner.prepare_run_dir`). The layout is
rebuilt from the log at the end of every run (`materialize`), so a
killed run's labels appear with the next run, and a label people saved,
reviewed or rejected in ``pap annotate`` is never overwritten or removed.
"""

from __future__ import annotations

import dataclasses
import datetime
import hashlib
import json
import shutil
import threading
import time
from collections import Counter
from pathlib import Path
from typing import Callable, Sequence

from ..config import PapConfig
from ..eval.dataset import slug
from ..eval.runner import _SourceCache, failure_text, prepare_run_dir, read_run_info
from ..executors import ExecutorSpec
from ..failures import Failure, FailureKind
from ..files import atomic_write, read_jsonl, write_json
from ..imaging import mask_png
from ..pipeline import predict
from ..runlog import latest_records, run_logged, todo_of
from .annotate.store import STATE_DIR, Store, place_panorama
from .qa import Candidate, Panorama, is_safe_name, question_key
from .quality import quality_failure, quality_signals

PSEUDO_DIR = ".pap_pseudo"
PSEUDO_WHO = "pap dataset pseudo"
PSEUDO_DATASET = dict(kind="pap dataset pseudo", questions="the queue of pap dataset qa; new panoramas and questions add to the run")
"""The ``dataset`` part of a pseudo run's identity: the work list may grow between runs (only what is new is run)."""

BackendsMaker = Callable[[], tuple]
"""``() -> (vlm, detector, segmenter)``; called once per worker process."""


@dataclasses.dataclass(frozen=True)
class PseudoTask:
    """One question about one queued object of one panorama: one pseudo-label."""

    scene_type: str
    scene_id: str
    panorama: str
    object: str
    question: str
    candidate: str  # the queue's candidate id
    models: tuple[str, ...] = ()  # the QA models that proposed the question

    @property
    def _digest(self) -> str:
        return hashlib.sha1(f"{self.candidate}\x1f{question_key(self.question)}".encode("utf-8")).hexdigest()[:8]

    @property
    def sample_id(self) -> str:
        """Stable, file-name-safe id: the candidate id and a hash of the normalised question."""
        return f"{self.candidate}-{self._digest}"

    @property
    def object_dir(self) -> str:
        """The object folder of this label in its scene."""
        return f"{slug(self.object, 40)}-{self._digest}"

    def to_dict(self) -> dict:
        return dict(dataclasses.asdict(self), models=list(self.models), sample_id=self.sample_id, object_dir=self.object_dir)


def tasks_of(candidates: Sequence[Candidate], panoramas: Sequence[Panorama]) -> tuple[list[PseudoTask], int]:
    """The work list: every question of every candidate whose scene is one of ``panoramas``, in a stable order.

    Returns:
      ``(tasks, candidates skipped)``: a candidate whose scene is not among the
      panoramas (or is not a safe folder name) is skipped; the panorama's path
      comes from ``panoramas``.
    """
    where = {p.key: p for p in panoramas}
    tasks: dict[str, PseudoTask] = {}
    skipped = 0
    for c in sorted(candidates, key=lambda c: (c.scene_type, c.scene_id, c.id)):
        pano = where.get(f"{c.scene_type}/{c.scene_id}")
        if pano is None or not (is_safe_name(c.scene_type) and is_safe_name(c.scene_id)):
            skipped += 1
            continue
        for q in c.questions:
            t = PseudoTask(c.scene_type, c.scene_id, str(pano.path), c.object, q["text"], c.id, tuple(q.get("models", [])))
            tasks.setdefault(t.sample_id, t)
    return list(tasks.values()), skipped


def _record(task: PseudoTask, key: str, **fields) -> dict:
    base = dict(task.to_dict(), identity=key, errored=False, failed=False, failure=None, errors=[], object_name="", cells=[], views=[], quality=None, mask_file=None, pred_pixels=0)
    return dict(base, **fields)


class PseudoCompute:
    """``task -> (record, mask PNG or None)``: the pipeline on one question. Picklable; each process builds its backends once."""

    def __init__(self, config: PapConfig, make_backends: BackendsMaker, key: str, method=None):
        self.config, self.make_backends, self.key, self.method = config, make_backends, key, method
        self._backends: tuple | None = None
        self._lock = threading.Lock()
        self.sources = _SourceCache(4)

    def __getstate__(self) -> dict:
        return dict(config=self.config, make_backends=self.make_backends, key=self.key, method=self.method)

    def __setstate__(self, state: dict) -> None:
        self.__init__(**state)

    def backends(self) -> tuple:
        with self._lock:
            if self._backends is None:
                self._backends = self.make_backends()
            return self._backends

    def __call__(self, task: PseudoTask) -> tuple[dict, bytes | None]:
        t0 = time.perf_counter()

        def errored(failure: Failure) -> tuple[dict, None]:
            return _record(task, self.key, errored=True, failure=failure.to_dict(), errors=[failure.to_dict()] if failure.is_error else [], seconds=round(time.perf_counter() - t0, 3)), None

        try:
            src = self.sources.get(Path(task.panorama))
            src.check()
        except ValueError as e:
            return errored(Failure(FailureKind.IMAGE_UNUSABLE, "load", str(e)))
        try:
            vlm, detector, segmenter = self.backends()
            run = predict if self.method is None else self.method.predict
            pred = run(src, task.question, self.config, vlm=vlm, detector=detector, segmenter=segmenter)
        except Exception as e:  # noqa: BLE001 - a crash outside the stages (backends, a bug): not a label
            return errored(Failure(FailureKind.BACKEND_ERROR, "pipeline", f"{type(e).__name__}: {e}"))
        fields = dict(object_name=pred.object_name, cells=list(pred.cells), errors=[f.to_dict() for f in pred.errors], views=[v.camera.to_dict() for v in getattr(pred, "views", ()) if v.camera is not None])
        if pred.errored:  # a backend error, even beside a mask (it may be incomplete): never a label
            first = pred.failure if pred.failure is not None and pred.failure.is_error else pred.errors[0]
            return _record(task, self.key, errored=True, failure=first.to_dict(), seconds=round(time.perf_counter() - t0, 3), **fields), None
        if pred.failure is not None:
            return _record(task, self.key, failed=True, failure=pred.failure.to_dict(), seconds=round(time.perf_counter() - t0, 3), **fields), None
        rec = _record(task, self.key, quality=quality_signals(pred), mask_file=f"masks/{task.sample_id}.png", pred_pixels=int(pred.mask.sum()), seconds=round(time.perf_counter() - t0, 3), **fields)
        return rec, mask_png(pred.mask)


@dataclasses.dataclass
class PseudoOutcome:
    """What `run_pseudo` did: the tasks' latest records and the layout it left."""

    records: list[dict]
    evaluated: int
    stopped: str | None
    layout: dict  # `materialize`'s summary

    @property
    def errored(self) -> list[dict]:
        """Records that are not labels because of an infrastructure or input error (the next run redoes them)."""
        return [r for r in self.records if r.get("errored")]


def run_dir_of(dataset_dir) -> Path:
    """Where a dataset's pseudo-label run lives (run.json, the log, the masks)."""
    return Path(dataset_dir) / PSEUDO_DIR


def run_pseudo(
    tasks: Sequence[PseudoTask],
    dataset_dir,
    config: PapConfig,
    make_backends: BackendsMaker,
    *,
    identity: dict,
    invocation: dict | None = None,
    executor: ExecutorSpec | None = None,
    rules: dict[str, float] | None = None,
    method=None,
    allow_mismatch: bool = False,
    max_errors: int = 0,
    progress: bool = True,
) -> PseudoOutcome:
    """Pseudo-label ``tasks`` into ``dataset_dir`` (skipping what the log already holds), then lay the labels out.

    Args:
      tasks: from `tasks_of`.
      dataset_dir: the dataset folder (created).
      config: the pipeline options.
      make_backends: builds ``(vlm, detector, segmenter)``; once here for the
        local executor (threads share them), once per actor for Ray.
      identity: what produces the labels (``pap eval``'s provenance; a folder
        holding labels of another identity is refused).
      invocation: recorded in run.json (executor, thresholds, selection).
      executor: where the pipeline runs (default: one local thread).
      rules: ``--min-quality`` (`parse_min_quality`).
      method: a `Method` (default: the PAP pipeline).
      allow_mismatch: continue a folder of another identity (recorded).
      max_errors: stop after this many backend errors in a row (0: never).
      progress: a progress bar.

    Raises:
      RunMismatch: the folder holds labels of another identity.
      KeyboardInterrupt: after the log is closed (the next run resumes).
    """
    run_dir = run_dir_of(dataset_dir)
    executor = executor or ExecutorSpec()
    key = prepare_run_dir(run_dir, identity, invocation, allow_mismatch)
    todo = todo_of(tasks, lambda t: t.sample_id, latest_records(run_dir))
    bar = None
    if progress:
        from tqdm import tqdm

        bar = tqdm(total=len(tasks), initial=len(tasks) - len(todo), desc="pap dataset pseudo", unit="question", dynamic_ncols=True)
    counts: Counter = Counter()

    def on_record(rec: dict) -> None:
        counts["errored" if rec["errored"] else "failed" if rec["failed"] else "masks"] += 1
        if bar is not None:
            bar.update(1)
            bar.set_postfix(counts)

    compute = PseudoCompute(config, make_backends, key, method)
    try:
        done = run_logged(todo, run_dir, lambda: compute, executor, max_errors=max_errors, on_record=on_record, describe_failure=failure_text)
    finally:
        if bar is not None:
            bar.close()
    latest = latest_records(run_dir)
    records = [latest[t.sample_id] for t in tasks if t.sample_id in latest]
    return PseudoOutcome(records, done.written, done.stopped, materialize(dataset_dir, records, rules or {}))


def _now() -> str:
    return datetime.datetime.now(datetime.timezone.utc).isoformat(timespec="seconds")


def touched_by_people(state: dict) -> bool:
    """True when anyone but the data engine saved or reviewed the label (it is theirs now)."""
    return bool(state.get("reviews")) or any(h.get("who") != PSEUDO_WHO for h in state.get("history", []))


def drop_reason(rec: dict, rules: dict[str, float]) -> str | None:
    """Why a finished record is not a label: no mask (the method's failure), or the failing ``--min-quality`` rules."""
    if rec.get("failed") or not rec.get("mask_file"):
        return f"no mask: {failure_text(rec.get('failure')) or 'empty'}"
    failing = quality_failure(rec.get("quality") or {}, rules)
    return None if failing is None else f"below --min-quality: {failing}"


def _annotation(rec: dict, provenance: dict, version: int) -> dict:
    """The label's ``annotation.json``: the annotation store's format (one save, so review mode lists it) plus ``pseudo_label``."""
    q = dict(text=rec["question"], original=rec["question"], decision="accepted", models=list(rec.get("models", [])))
    quality = rec.get("quality") or {}
    return dict(
        item_id=rec["sample_id"], version=version, scene_type=rec["scene_type"], scene_id=rec["scene_id"], object=rec["object"], object_dir=rec["object_dir"],
        questions=[q], models=list(rec.get("models", [])), reviews=[], rejected=False, source=dict(panorama=rec["panorama"], candidate=rec["candidate"]),
        mask=dict(file="mask.png", pixels=int(rec["pred_pixels"]), fraction=quality.get("mask_fraction")),
        history=[dict(action="save", who=PSEUDO_WHO, when=_now(), version=version, prompts=[], views=rec.get("views", []), note="pseudo-label: review it (approve, or flag and fix)")],
        pseudo_label=dict(sample_id=rec["sample_id"], identity_key=rec["identity"], provenance=provenance, quality=quality, object_name=rec.get("object_name", ""), cells=rec.get("cells", [])),
    )


def materialize(dataset_dir, records: Sequence[dict], rules: dict[str, float]) -> dict:
    """Lay out the labels of ``records`` in the PAP-12K layout; returns ``{"written", "unchanged", "removed", "people", "rejected", "dropped", "errored"}`` counts.

    A finished record with a mask that passes ``rules`` becomes (or stays) an
    object folder; one that does not is listed with its reason in
    ``.pap_pseudo/dropped.jsonl`` (rewritten) and its folder, if an earlier
    run wrote one, is removed. Folders people saved or reviewed in ``pap
    annotate`` are left as they are, and labels they rejected never come back.
    Errored records are not labels (the next run redoes them).
    """
    root = Path(dataset_dir)
    run_dir = run_dir_of(root)
    info = read_run_info(run_dir)
    counts = Counter(written=0, unchanged=0, removed=0, people=0, rejected=0, dropped=0, errored=0)
    dropped = []
    for rec in records:
        if rec.get("errored"):
            counts["errored"] += 1
            continue
        folder = root / rec["scene_type"] / rec["scene_id"] / rec["object_dir"]
        if (root / STATE_DIR / "rejected" / f"{rec['sample_id']}.json").is_file():
            counts["rejected"] += 1
            continue
        state = Store._read_json(folder / "annotation.json")
        if state and touched_by_people(state):  # people decided: the filter no longer applies
            counts["people"] += 1
            continue
        reason = drop_reason(rec, rules)
        if reason is not None:
            counts["dropped"] += 1
            dropped.append(dict(sample_id=rec["sample_id"], scene=f"{rec['scene_type']}/{rec['scene_id']}", object=rec["object"], question=rec["question"], reason=reason))
            if folder.is_dir() and state.get("pseudo_label"):
                shutil.rmtree(folder)
                counts["removed"] += 1
            continue
        png = (run_dir / rec["mask_file"]).read_bytes()
        old = state.get("pseudo_label") or {}
        if (folder / "mask.png").is_file() and (folder / "mask.png").read_bytes() == png and old.get("identity_key") == rec["identity"] and old.get("quality") == rec.get("quality"):
            counts["unchanged"] += 1
            continue
        place_panorama(Path(rec["panorama"]), folder.parent, rec["scene_id"])
        atomic_write(folder / "mask.png", png)
        atomic_write(folder / "affordance_question.txt", " ".join(rec["question"].split()) + "\n")
        write_json(folder / "annotation.json", _annotation(rec, info.get("identities", {}).get(rec["identity"], {}), int(state.get("version", 0)) + 1))
        counts["written"] += 1
    atomic_write(run_dir / "dropped.jsonl", "".join(json.dumps(d, ensure_ascii=False, sort_keys=True) + "\n" for d in dropped))
    return dict(counts)


def read_dropped(dataset_dir) -> list[dict]:
    """The dropped list of the last run (``.pap_pseudo/dropped.jsonl``)."""
    return read_jsonl(run_dir_of(dataset_dir) / "dropped.jsonl")
