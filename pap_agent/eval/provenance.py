"""What produced a run: the identity recorded in ``run.json`` and compared on resume and merge.

A run's *identity* is everything that decides its results:

- ``method``: the method (``pap``, or a baseline and its official constants: `pap_agent.methods`);
- ``config``: every pipeline option (`PapConfig`);
- ``backends``: the VLM, detector and segmenter as specs, model ids, server
  URLs (without credentials) and dtypes; never an API key;
- ``oracle``: the oracle mode and its error model;
- ``dataset``: a fingerprint of the dataset (`dataset_fingerprint`);
- ``versions``: the versions of the packages that compute the results;
- ``git``: the commit of the code, when it runs from a git checkout.

Two runs may share a folder (resume) or be joined (merge) only when their
identities are equal; `identity_differences` names every difference.
What does not change results (workers, progress bars, the device, timeouts,
which samples were selected) is recorded per invocation, not compared.
"""

from __future__ import annotations

import hashlib
import json
import platform
import subprocess
from importlib import metadata
from pathlib import Path
from typing import Iterable

RUN_FORMAT = 2
PACKAGES = ("panogeo", "jax", "jaxlib", "numpy", "pillow", "opencv-python-headless", "simplejpeg", "torch", "transformers", "tokenizers", "safetensors", "httpx")
"""Distributions whose versions are part of a run's identity (absent ones are recorded as None)."""


def package_versions(packages: Iterable[str] = PACKAGES) -> dict[str, str | None]:
    """``{distribution: version or None}``, plus ``python``."""
    out: dict[str, str | None] = {"python": platform.python_version()}
    for name in packages:
        try:
            out[name] = metadata.version(name)
        except metadata.PackageNotFoundError:
            out[name] = None
    return out


def git_state(path: Path | None = None) -> dict:
    """``{"commit": sha or None, "dirty": bool or None}`` of the checkout holding this package (None outside git)."""
    where = Path(path) if path is not None else Path(__file__).resolve().parents[2]

    def git(*args: str) -> str | None:
        try:
            r = subprocess.run(["git", "-C", str(where), *args], capture_output=True, text=True, timeout=10)
        except (OSError, subprocess.SubprocessError):
            return None
        return r.stdout.strip() if r.returncode == 0 else None

    commit = git("rev-parse", "HEAD")
    if commit is None:
        return dict(commit=None, dirty=None)
    status = git("status", "--porcelain", "--untracked-files=no")
    return dict(commit=commit, dirty=None if status is None else bool(status))


def dataset_fingerprint(samples, root) -> dict:
    """A fingerprint of a whole dataset (before any selection): its samples and its files' sizes.

    Hashes every sample id (which covers scene, object, question index and
    question text) with the path (relative to ``root``) and byte size of its
    image and mask. Cheap (one ``stat`` per file) and stable across copies;
    a file rewritten with the very same size is not detected.
    """
    root = Path(root)
    h = hashlib.sha256()
    sizes: dict[Path, int | None] = {}

    def size(p: Path) -> int | None:
        if p not in sizes:
            try:
                sizes[p] = p.stat().st_size
            except OSError:
                sizes[p] = None
        return sizes[p]

    def rel(p: Path) -> str:
        try:
            return Path(p).relative_to(root).as_posix()
        except ValueError:
            return Path(p).as_posix()

    for s in sorted(samples, key=lambda s: s.sample_id):
        h.update(json.dumps([s.sample_id, rel(s.image), size(s.image), rel(s.mask), size(s.mask)]).encode())
    return dict(samples=len(samples), sha256=h.hexdigest())


def identity_key(identity: dict) -> str:
    """A short stable hash of an identity (written into every result line)."""
    return hashlib.sha256(json.dumps(identity, sort_keys=True).encode()).hexdigest()[:12]


def _flatten(d, prefix: str = "") -> dict:
    if not isinstance(d, dict):
        return {prefix: d}
    out = {}
    for k, v in d.items():
        out.update(_flatten(v, f"{prefix}.{k}" if prefix else str(k)))
    return out


def identity_differences(old: dict, new: dict) -> list[str]:
    """Every leaf that differs, as ``"config.margin_deg: 10.0 (run) != 3.0 (now)"``; empty when equal."""
    a, b = _flatten(old), _flatten(new)
    out = []
    for k in sorted(set(a) | set(b)):
        if a.get(k, "<absent>") != b.get(k, "<absent>"):
            out.append(f"{k}: {json.dumps(a.get(k, '<absent>'))} (run) != {json.dumps(b.get(k, '<absent>'))} (now)")
    return out


_GROUPS = ("method", "backends", "oracle", "config", "dataset", "versions", "git")


_ROLES = ("vlm", "detector", "segmenter")


def _group(diff: str) -> str:
    parts = diff.split(":", 1)[0].split(".")
    return ".".join(parts[:2]) if parts[0] == "backends" else parts[0]


def _importance(diff: str) -> tuple:
    key = diff.split(":", 1)[0]
    parts = key.split(".")
    role = _ROLES.index(parts[1]) if parts[0] == "backends" and len(parts) > 1 and parts[1] in _ROLES else 0
    return (_GROUPS.index(parts[0]) if parts[0] in _GROUPS else len(_GROUPS), role, parts[-1] not in ("kind", "mode", "model", "preset", "name"), key)


class RunMismatch(ValueError):
    """A run folder (or shard) was produced by something else than what is asked now.

    The message names the first differences of each part of the identity
    (backends and oracle first, then options, dataset, versions, code).
    """

    def __init__(self, what: str, differences: list[str], hint: str):
        self.differences = sorted(differences, key=_importance)
        shown, per_group = [], {}
        for d in self.differences:
            group = _group(d)
            per_group[group] = per_group.get(group, 0) + 1
            if per_group[group] <= 1 + (group in ('oracle', 'config')):
                shown.append(d)
        more = len(self.differences) - len(shown)
        super().__init__(f"{what} differs ({hint}): " + "; ".join(shown) + (f"; {more} more difference(s)" if more else ""))


def summarize_identity(identity: dict) -> dict[str, str]:
    """One line per backend for people: ``{"vlm": "...", "detector": "...", "segmenter": "..."}``."""
    return {role: describe_backend(identity.get("backends", {}).get(role)) for role in ("vlm", "detector", "segmenter")}


def describe_backend(entry: dict | None) -> str:
    """``"openai-http Qwen/Qwen3-VL-32B at http://host:8000/v1"``-style text for a backend entry."""
    if not entry:
        return "-"
    parts = [entry.get("kind", "?")]
    if entry.get("model"):
        parts.append(str(entry["model"]))
    if entry.get("base_url"):
        parts.append(f"at {entry['base_url']}")
    if entry.get("file"):
        parts.append(f"file {entry['file']} (sha256 {str(entry.get('sha256', ''))[:12]})")
    if entry.get("rgb"):
        parts.append(f"rgb {entry['rgb']}")
    if entry.get("dtype"):
        parts.append(f"dtype {entry['dtype']}")
    return " ".join(parts)
