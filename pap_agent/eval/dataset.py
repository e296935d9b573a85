"""PAP-12K in its released folder layout or its ``metadata.jsonl`` layout.

Released layout::

    <root>/<scene_type>/<scene_id>/<scene_id>.jpg
    <root>/<scene_type>/<scene_id>/<object>/mask.png          (or mask_refined.png, preferred)
    <root>/<scene_type>/<scene_id>/<object>/affordance_question.txt   (one question per line)

Hub mirror: ``<root>/metadata.jsonl`` with ``scene, scene_id, object_category,
image, mask, affordance_question`` (questions joined by newlines); paths are
relative to ``root``.

Every question is one sample. Object names and questions are user text: the
sample id is built from a slug plus a hash, so it is always a safe file name.
"""

from __future__ import annotations

import dataclasses
import hashlib
import json
import random
import re
from pathlib import Path
from typing import Iterable

IMAGE_SUFFIXES = (".jpg", ".jpeg", ".png", ".JPG", ".JPEG", ".PNG")


@dataclasses.dataclass(frozen=True)
class Sample:
    """One question about one object in one panorama."""

    scene_type: str
    scene_id: str
    object: str
    question: str
    question_index: int
    image: Path
    mask: Path

    @property
    def sample_id(self) -> str:
        """Stable, file-name-safe id: readable slug plus a hash of the full identity."""
        key = "\x1f".join([self.scene_type, self.scene_id, self.object, str(self.question_index), self.question])
        digest = hashlib.sha1(key.encode("utf-8")).hexdigest()[:10]
        readable = "-".join(slug(x, 24) for x in (self.scene_type, self.scene_id, self.object))
        return f"{readable}-q{self.question_index}-{digest}"

    def to_dict(self) -> dict:
        d = dataclasses.asdict(self)
        d.update(image=str(self.image), mask=str(self.mask), sample_id=self.sample_id)
        return d


def slug(text: str, n: int) -> str:
    """A file-name-safe lower-case form of ``text``: runs of other characters become ``_``, at most ``n`` long (``x`` when empty)."""
    s = re.sub(r"[^A-Za-z0-9]+", "_", text).strip("_").lower()
    return (s or "x")[:n]


def _questions(text: str) -> list[str]:
    return [q.strip() for q in text.splitlines() if q.strip()]


def _released(root: Path) -> list[Sample]:
    samples: list[Sample] = []
    for scene_dir in sorted(p for p in root.glob("*/*") if p.is_dir() and not (p.name.startswith(".") or p.parent.name.startswith("."))):  # not the tools' state (.pap_annotate, .pap_pseudo)
        scene_type, scene_id = scene_dir.parent.name, scene_dir.name
        images = [scene_dir / f"{scene_id}{s}" for s in IMAGE_SUFFIXES if (scene_dir / f"{scene_id}{s}").is_file()]
        image = images[0] if images else scene_dir / f"{scene_id}.jpg"  # a missing image is reported by the runner
        for obj_dir in sorted(p for p in scene_dir.iterdir() if p.is_dir()):
            qfile = obj_dir / "affordance_question.txt"
            if not qfile.is_file():
                continue
            mask = obj_dir / "mask_refined.png"
            if not mask.is_file():
                mask = obj_dir / "mask.png"
            for i, q in enumerate(_questions(qfile.read_text(encoding="utf-8", errors="replace"))):
                samples.append(Sample(scene_type, scene_id, obj_dir.name, q, i, image, mask))
    return samples


def _metadata(root: Path, meta: Path) -> list[Sample]:
    samples: list[Sample] = []
    required = ("scene", "scene_id", "object_category", "image", "mask", "affordance_question")
    for n, line in enumerate(meta.read_text(encoding="utf-8").splitlines(), 1):
        if not line.strip():
            continue
        try:
            rec = json.loads(line)
        except json.JSONDecodeError as e:
            raise ValueError(f"{meta}:{n}: not valid JSON ({e.msg})") from None
        missing = [k for k in required if k not in rec]
        if missing:
            raise ValueError(f"{meta}:{n}: missing field(s) {missing}")
        qs = rec["affordance_question"]
        qs = _questions(qs) if isinstance(qs, str) else [str(q) for q in qs]
        for i, q in enumerate(qs):
            samples.append(Sample(str(rec["scene"]), str(rec["scene_id"]), str(rec["object_category"]), q, i, root / rec["image"], root / rec["mask"]))
    samples.sort(key=lambda s: (s.scene_type, s.scene_id, s.object, s.question_index))
    return samples


def load_dataset(root, *, scene_types: Iterable[str] | None = None, limit: int | None = None, fraction: float | None = None, seed: int = 0) -> list[Sample]:
    """All samples of a dataset, in a deterministic order, optionally filtered (`select_samples`).

    Args:
      root: dataset folder (released layout, or holding ``metadata.jsonl``).
      scene_types: see `select_samples`.
      limit: see `select_samples`.
      fraction: see `select_samples`.
      seed: see `select_samples`.

    Raises:
      ValueError: missing folder, malformed metadata, no samples, or a bad filter.
    """
    root = Path(root)
    if not root.is_dir():
        raise ValueError(f"dataset folder not found: {root}")
    meta = root / "metadata.jsonl"
    samples = _metadata(root, meta) if meta.is_file() else _released(root)
    if not samples:
        raise ValueError(f"no samples found in {root} (expected <scene_type>/<scene_id>/<object>/affordance_question.txt or metadata.jsonl)")
    return select_samples(samples, scene_types=scene_types, limit=limit, fraction=fraction, seed=seed)


def select_samples(samples: list[Sample], *, scene_types: Iterable[str] | None = None, limit: int | None = None, fraction: float | None = None, seed: int = 0) -> list[Sample]:
    """A subset of a dataset's samples, order preserved.

    Args:
      samples: all samples (`load_dataset`).
      scene_types: keep only these scene types (each must occur in ``samples``).
      fraction: keep a seeded random fraction in (0, 1] (the paper's 10% ablation subset).
      seed: seed of the fraction.
      limit: keep the first ``limit >= 1`` samples (after the other filters).

    Raises:
      ValueError: an unknown scene type, or a fraction or limit out of range.
    """
    if scene_types:
        wanted = set(scene_types)
        unknown = sorted(wanted - {s.scene_type for s in samples})
        if unknown:
            raise ValueError(f"scene type(s) {unknown} not in the dataset (it has {sorted({s.scene_type for s in samples})})")
        samples = [s for s in samples if s.scene_type in wanted]
    if fraction is not None:
        if not 0 < fraction <= 1:
            raise ValueError(f"fraction must be in (0, 1], got {fraction}")
        k = max(1, round(len(samples) * fraction))
        keep = set(random.Random(seed).sample(range(len(samples)), k))
        samples = [s for i, s in enumerate(samples) if i in keep]
    if limit is not None:
        if limit < 1:
            raise ValueError(f"limit must be >= 1, got {limit}")
        samples = samples[:limit]
    return samples
