"""The annotation store: the samples of a dataset folder, their state, and saving in the PAP-12K layout.

An *item* is one object of one panorama (a queued candidate from ``pap
dataset qa``, or an object already in the dataset). Saving it writes the
released layout, each file atomically::

    <dataset>/<scene_type>/<scene_id>/<scene_id>.jpg          (copied from the queue's panorama once)
    <dataset>/<scene_type>/<scene_id>/<object>/mask.png         (0/255)
    <dataset>/<scene_type>/<scene_id>/<object>/affordance_question.txt
    <dataset>/<scene_type>/<scene_id>/<object>/annotation.json  (the item's state and log)

``annotation.json`` holds the version, the object description, every question
with its decision (accepted / edited / rejected, and the original text), the
history (who, when, what: the prompts of every save) and the reviews.
Rejected items that were never saved keep their state in
``<dataset>/.pap_annotate/rejected/<item id>.json``; rejecting a saved item
moves its folder to ``.pap_annotate/trash/``.

Every write states the version it was based on: a stale one raises
`Conflict` (two browsers never silently overwrite each other). The
version is read from disk under a per-item file lock in
``.pap_annotate/locks/``, held until the item's files are written, so two
processes writing one dataset also get one write and one conflict, never a
mix of both. Item ids are looked up, never turned into paths; folder names are
checked safe and every path, ``.pap_annotate`` included, is checked to lie
inside the dataset folder.

An item whose files are malformed (``annotation.json`` unreadable or of the
wrong shape, a mask or panorama that is not a readable image, a panorama
that is not 2:1) is skipped, with the reason in `Store.skipped`.
"""

from __future__ import annotations

import contextlib
import copy
import dataclasses
import datetime
import hashlib
import json
import os
import re
import shutil
import threading
from collections import defaultdict
from pathlib import Path
from typing import Sequence

import cv2
import numpy as np
from panogeo.io import read_image

from ...eval.dataset import IMAGE_SUFFIXES, slug
from ...files import atomic_write, write_json
from ..qa import Candidate, is_safe_name

try:  # POSIX: cross-process item locks; elsewhere a thread lock only
    import fcntl
except ImportError:  # pragma: no cover
    fcntl = None

STATE_DIR = ".pap_annotate"
QUESTION_DECISIONS = ("pending", "accepted", "edited", "rejected")
STATUSES = ("todo", "annotated", "approved", "flagged", "rejected")


class NotFound(KeyError):
    """No item with that id."""


class Malformed(ValueError):
    """An item's files cannot be read as a sample (the reason is the message)."""


class TooLarge(ValueError):
    """A write over one of the store's size limits (the message names it)."""


MAX_HISTORY_ENTRY_BYTES = 512 * 1024  # one save's log entry (its prompts, strokes and note), as JSON
MAX_QUESTIONS = 64  # questions per sample
MAX_TEXT_CHARS = 2000  # a question, the object description, a note or a reason


def state_problem(state) -> str | None:
    """Why ``state`` (a parsed ``annotation.json``) cannot be used, or None when its shape is right.

    Checked: an object with an integer ``version`` >= 0; ``history`` and ``reviews``
    lists of objects; ``questions`` a list of objects with a string ``text``;
    ``object`` a string. Values are not judged: they are shown as text.
    """
    if not isinstance(state, dict):
        return "not a JSON object"
    v = state.get("version")
    if isinstance(v, bool) or not isinstance(v, int) or v < 0:
        return f"'version' must be an integer >= 0, got {v!r}"[:120]
    for key in ("history", "reviews", "questions"):
        if key in state and not (isinstance(state[key], list) and all(isinstance(x, dict) for x in state[key])):
            return f"'{key}' must be a list of objects, got {type(state[key]).__name__}"
    if not all(isinstance(q.get("text"), str) for q in state.get("questions", [])):
        return "every question needs a string 'text'"
    if "object" in state and not isinstance(state["object"], str):
        return f"'object' must be a string, got {type(state['object']).__name__}"
    return None


def image_problem(path: Path, *, panorama: bool) -> str | None:
    """Why the image file cannot be shown (unreadable, truncated, not 2:1 when ``panorama``), or None.

    Reads the header and the file's last bytes only (a 12K panorama is not decoded here).
    """
    from PIL import Image

    Image.MAX_IMAGE_PIXELS = None
    try:
        with Image.open(path) as im:
            fmt, (w, h) = im.format, im.size
            if fmt == "PNG" and not panorama:
                im.verify()  # chunk CRCs: a masked garbled in the middle shows here
    except Exception as e:  # PIL raises many types for a bad file
        return f"unreadable image {path.name} ({type(e).__name__}: {e})"[:200]
    with open(path, "rb") as f:
        f.seek(max(0, path.stat().st_size - 4096))
        tail = f.read()
    if (fmt == "JPEG" and b"\xff\xd9" not in tail) or (fmt == "PNG" and b"IEND" not in tail):
        return f"truncated image {path.name} (no end marker)"
    if panorama and w != 2 * h:
        return f"panorama {path.name} is {w}x{h}, not 2:1"
    return None


class Conflict(RuntimeError):
    """The item changed since the version the client based its write on."""

    def __init__(self, message: str, state: dict):
        super().__init__(message)
        self.state = state


def _now() -> str:
    return datetime.datetime.now(datetime.timezone.utc).isoformat(timespec="seconds")


def _one_line(text: str) -> str:
    """A question as one line of ``affordance_question.txt`` (a newline would split it into two samples)."""
    return " ".join(str(text).split())


@dataclasses.dataclass
class Item:
    """One object of one panorama, as the store knows it."""

    id: str
    scene_type: str
    scene_id: str
    image: Path
    object: str
    questions: list[dict]
    models: list[str]
    object_dir: str | None = None  # set once saved

    @property
    def scene(self) -> str:
        return f"{self.scene_type}/{self.scene_id}"


class Store:
    """The items of a dataset folder (plus a review queue) and their annotation state.

    Args:
      root: the dataset folder (created).
      candidates: queued candidates from ``pap dataset qa`` (optional).
      review_round: the review round that `review` records and review mode walks.
    """

    def __init__(self, root, candidates: Sequence[Candidate] = (), review_round: int = 1):
        if review_round < 1:
            raise ValueError(f"review_round must be >= 1, got {review_round}")
        self.root = Path(root).resolve()
        self.root.mkdir(parents=True, exist_ok=True)
        self.state_dir  # refuses a .pap_annotate that leads out of the dataset before anything is written
        self.review_round = review_round
        self._locks: dict[str, threading.Lock] = defaultdict(threading.Lock)
        self._names = threading.Lock()  # object folder names are claimed one at a time across items
        self._skip_lock = threading.Lock()
        self.items: dict[str, Item] = {}
        self.skipped: list[str] = []
        for c in candidates:
            if not (is_safe_name(c.scene_type) and is_safe_name(c.scene_id)):
                self.skipped.append(f"{c.scene_type}/{c.scene_id}: unsafe scene name")
                continue
            qs = [dict(text=q["text"], original=q["text"], decision="pending", models=list(q.get("models", []))) for q in c.questions]
            self.items.setdefault(c.id, Item(c.id, c.scene_type, c.scene_id, Path(c.panorama), c.object, qs, list(c.models)))
        self._scan_disk()
        images: dict[Path, str | None] = {}
        for item in list(self.items.values()):
            why = self._problem(item, images)
            if why:
                del self.items[item.id]
                self.skipped.append(f"{item.scene}/{item.object_dir or item.object}: {why}")

    def _problem(self, item: Item, images: dict) -> str | None:
        """Why the item cannot be opened (its panorama, state file or mask), or None."""
        pano = self.image_path(item)
        if pano not in images:
            images[pano] = f"panorama not found: {pano.name}" if not pano.is_file() else image_problem(pano, panorama=True)
        if images[pano]:
            return images[pano]
        try:
            self.state(item.id)
        except Malformed as e:
            return str(e)
        obj = self.object_path(item)
        for name in ("mask_refined.png", "mask.png"):
            if obj is not None and (obj / name).is_file():
                return image_problem(obj / name, panorama=False)
        return None

    def skip(self, item_id: str, why: str) -> None:
        """Drop an item found malformed while serving (listed in `skipped`)."""
        with self._skip_lock:
            item = self.items.pop(item_id, None)
            if item is not None:
                self.skipped.append(f"{item.scene}/{item.object_dir or item.object}: {why}")

    # ------------------------------------------------------------------ paths
    def _inside(self, *parts: str) -> Path:
        for p in parts:
            if not is_safe_name(p):
                raise ValueError(f"unsafe folder name {p!r}")
        path = self.root.joinpath(*parts).resolve()
        if not path.is_relative_to(self.root):
            raise ValueError(f"{path} lies outside the dataset folder")
        return path

    def scene_dir(self, item: Item) -> Path:
        return self._inside(item.scene_type, item.scene_id)

    def object_path(self, item: Item) -> Path | None:
        """The item's object folder once saved."""
        return None if item.object_dir is None else self._inside(item.scene_type, item.scene_id, item.object_dir)

    @property
    def state_dir(self) -> Path:
        """``<dataset>/.pap_annotate`` (`state_dir_of`)."""
        return state_dir_of(self.root)

    def _state_path(self, *parts: str) -> Path:
        """A path under ``<dataset>/.pap_annotate`` (its folder name is the one name allowed to start with a dot)."""
        path = (self.state_dir / self._inside(*parts).relative_to(self.root)).resolve()
        if not path.is_relative_to(self.state_dir):
            raise ValueError(f"{path} lies outside {self.state_dir}")
        return path

    @contextlib.contextmanager
    def _item_lock(self, item_id: str):
        """This item's writes one at a time: a thread lock, and a file lock that other processes respect."""
        with self._locks[item_id]:
            if fcntl is None:  # pragma: no cover
                yield
                return
            path = self._state_path("locks", hashlib.sha1(item_id.encode()).hexdigest()[:20] + ".lock")
            path.parent.mkdir(parents=True, exist_ok=True)
            with open(path, "a+b") as f:
                fcntl.flock(f.fileno(), fcntl.LOCK_EX)
                try:
                    self._refresh_dir(self.get(item_id))
                    yield
                finally:
                    fcntl.flock(f.fileno(), fcntl.LOCK_UN)

    def _refresh_dir(self, item: Item) -> None:
        """The item's object folder as it is on disk now (another process may have saved or rejected it)."""
        obj = self.object_path(item)
        if obj is not None and (obj / "affordance_question.txt").is_file():
            return
        item.object_dir = None
        scene = self.scene_dir(item)
        for a in sorted(scene.glob("*/annotation.json")) if scene.is_dir() else ():
            if is_safe_name(a.parent.name) and self._read_json(a).get("item_id") == item.id:
                item.object_dir = a.parent.name
                return

    def _rejected_path(self, item_id: str) -> Path:
        return self._state_path("rejected", f"{item_id}.json")

    def image_path(self, item: Item) -> Path:
        """The panorama: the dataset's copy when present, else the queue's source file."""
        d = self.scene_dir(item)
        for s in IMAGE_SUFFIXES:
            if (d / f"{item.scene_id}{s}").is_file():
                return d / f"{item.scene_id}{s}"
        return item.image

    # ------------------------------------------------------------------ loading
    def _scan_disk(self) -> None:
        for qfile in sorted(self.root.glob("*/*/*/affordance_question.txt")):
            obj_dir = qfile.parent
            st, sid, name = obj_dir.parent.parent.name, obj_dir.parent.name, obj_dir.name
            if st.startswith(".") or not all(is_safe_name(x) for x in (st, sid, name)):
                self.skipped.append(f"{st}/{sid}/{name}: unsafe folder name")
                continue
            try:
                log = self._read_state(obj_dir / "annotation.json") or {}
            except Malformed as e:
                self.skipped.append(f"{st}/{sid}/{name}: {e}")
                continue
            item_id = log.get("item_id") if isinstance(log.get("item_id"), str) else None
            if item_id in self.items:
                self.items[item_id].object_dir = name
                continue
            item_id = item_id if item_id and re.fullmatch(r"[A-Za-z0-9_-]{1,120}", item_id) else f"disk-{slug(st, 24)}-{slug(sid, 24)}-{slug(name, 24)}-" + hashlib.sha1(f"{st}/{sid}/{name}".encode()).hexdigest()[:10]
            qs = [dict(text=q, original=q, decision="accepted", models=[]) for q in (_one_line(x) for x in qfile.read_text(encoding="utf-8", errors="replace").splitlines()) if q]
            self.items[item_id] = Item(item_id, st, sid, obj_dir.parent / f"{sid}.jpg", str(log.get("object") or name.replace("_", " ")), qs, [], name)

    @staticmethod
    def _read_state(path: Path) -> dict | None:
        """A state file: None when absent, `Malformed` when it is not a usable state."""
        try:
            text = path.read_text(encoding="utf-8")
        except FileNotFoundError:
            return None
        except (OSError, UnicodeDecodeError) as e:
            raise Malformed(f"{path.name}: unreadable ({e})") from None
        try:
            d = json.loads(text)
        except json.JSONDecodeError as e:
            raise Malformed(f"{path.name}: not JSON ({e})") from None
        why = state_problem(d)
        if why:
            raise Malformed(f"{path.name}: {why}")
        return d

    @staticmethod
    def _read_json(path: Path) -> dict:
        try:
            d = json.loads(path.read_text(encoding="utf-8"))
            return d if isinstance(d, dict) else {}
        except (OSError, json.JSONDecodeError):
            return {}

    def get(self, item_id: str) -> Item:
        """The item with that id; `NotFound` otherwise."""
        try:
            return self.items[item_id]
        except (KeyError, TypeError):
            raise NotFound(item_id) from None

    # ------------------------------------------------------------------ state
    def state(self, item_id: str) -> dict:
        """The item's current state (a fresh one, version 0, when nothing was ever written)."""
        item = self.get(item_id)
        obj = self.object_path(item)
        saved = self._read_state(obj / "annotation.json") if obj is not None else None
        if saved:
            return saved
        rejected = self._read_state(self._rejected_path(item_id))
        if rejected:
            return rejected
        return dict(
            item_id=item.id, version=0, scene_type=item.scene_type, scene_id=item.scene_id, object=item.object, object_dir=item.object_dir,
            questions=copy.deepcopy(item.questions), models=item.models, history=[], reviews=[], rejected=False,
            source=dict(panorama=str(item.image)),
        )

    @staticmethod
    def status(state: dict) -> str:
        """One of `STATUSES`."""
        if state.get("rejected"):
            return "rejected"
        saves = [h for h in state.get("history", []) if h.get("action") == "save"]
        if not saves:
            return "todo"
        current = [r for r in state.get("reviews", []) if r.get("saved_version") == saves[-1].get("version")]
        if not current:
            return "annotated"
        return "approved" if current[-1].get("verdict") == "approve" else "flagged"

    def needs_review(self, state: dict) -> bool:
        """Saved, and not yet reviewed in this round since its last save."""
        saves = [h for h in state.get("history", []) if h.get("action") == "save"]
        if state.get("rejected") or not saves:
            return False
        return not any(r.get("round") == self.review_round and r.get("saved_version") == saves[-1].get("version") for r in state.get("reviews", []))

    def saved_mask(self, item_id: str) -> np.ndarray | None:
        """The saved mask ``(H, W)`` bool, or None."""
        obj = self.object_path(self.get(item_id))
        if obj is None:
            return None
        for name in ("mask_refined.png", "mask.png"):
            if (obj / name).is_file():
                try:
                    return read_image(obj / name, "L") > 127
                except Exception as e:  # a mask garbled after the start
                    raise Malformed(f"unreadable mask {name} ({type(e).__name__}: {e})"[:200]) from None
        return None

    def _check_version(self, item_id: str, version: int | None) -> dict:
        state = self.state(item_id)
        if version is None or int(version) != int(state["version"]):
            who = (state.get("history") or [{}])[-1].get("who", "someone")
            raise Conflict(f"this sample changed (version {state['version']}, last written by {who}); reload it before writing", state)
        return state

    # ------------------------------------------------------------------ writes
    def _assign_object_dir(self, item: Item) -> str:
        """A new object folder for the item (its slug, ``_2``, ``_3``... when taken), created so no other item can take it."""
        base = slug(item.object, 48)
        scene = self.scene_dir(item)
        with self._names:
            taken = {i.object_dir for i in self.items.values() if i.scene == item.scene and i.id != item.id and i.object_dir}
            name, k = base, 1
            while name in taken or (scene / name).exists():
                k += 1
                name = f"{base}_{k}"
            (scene / name).mkdir(parents=True)
            return name

    def _ensure_panorama(self, item: Item) -> Path:
        target = self.image_path(item)
        if target.parent == self.scene_dir(item):
            return target
        return place_panorama(item.image, self.scene_dir(item), item.scene_id)

    def save(self, item_id: str, *, version: int | None, mask: np.ndarray, questions: Sequence[dict], object: str | None = None, who: str, prompts: Sequence[dict] = (), views: Sequence[dict] = (), note: str = "") -> dict:
        """Write the item in the PAP-12K layout; returns the new state.

        Args:
          version: the version the client edited (`Conflict` when stale).
          mask: ``(H, W)`` bool, the panorama's size.
          questions: ``{"text", "decision"}`` per question (``original`` kept from the queue; new ones allowed).
          object: the (edited) object description.
          who: the annotator.
          prompts: the prompts that made the mask (logged).
          views: the views that made the mask (logged).

        Raises:
          Conflict, ValueError (empty mask, no kept question, a pending question, wrong mask size).
        """
        item = self.get(item_id)
        with self._item_lock(item_id):
            state = self._check_version(item_id, version)
            mask = np.asarray(mask, bool)
            qs = []
            originals = {q.get("original", q["text"]) for q in state["questions"]}
            originals = {o for o in originals if isinstance(o, str)}
            if not isinstance(questions, (list, tuple)) or not all(isinstance(q, dict) for q in questions):
                raise ValueError("questions must be a list of {\"text\", \"decision\"} objects")
            if len(questions) > MAX_QUESTIONS:
                raise ValueError(f"{len(questions)} questions, over the limit of {MAX_QUESTIONS} (questions per sample)")
            for q in questions:
                text, decision = _one_line(q.get("text", "")), q.get("decision", "pending")
                if len(text) > MAX_TEXT_CHARS:
                    raise ValueError(f"a question of {len(text)} characters, over the limit of {MAX_TEXT_CHARS} (text length)")
                if not isinstance(decision, str) or decision not in QUESTION_DECISIONS:
                    raise ValueError(f"question decision must be one of {QUESTION_DECISIONS}, got {decision!r}"[:200])
                original = q.get("original") if isinstance(q.get("original"), str) and q.get("original") in originals else None
                if decision == "pending":
                    raise ValueError(f"decide every question before saving (pending: {text!r})")
                if decision == "accepted" and original is not None and text != _one_line(original):
                    decision = "edited"
                if text:
                    models = q.get("models", [])
                    qs.append(dict(text=text, original=original, decision=decision, models=[str(m)[:200] for m in models] if isinstance(models, list) else []))
            kept = [q["text"] for q in qs if q["decision"] != "rejected"]
            if not kept:
                raise ValueError("keep at least one question, or reject the object")
            if not mask.any():
                raise ValueError("the mask is empty: segment the object before saving")
            for name, text in (("object", object or ""), ("note", note)):
                if len(str(text)) > MAX_TEXT_CHARS:
                    raise ValueError(f"the {name} has {len(str(text))} characters, over the limit of {MAX_TEXT_CHARS} (text length)")
            new_version = int(state["version"]) + 1
            entry = dict(action="save", who=who, when=_now(), version=new_version, prompts=list(prompts), views=list(views), note=note)
            size = len(json.dumps(entry))
            if size > MAX_HISTORY_ENTRY_BYTES:
                raise TooLarge(f"this save's history entry is {size} bytes, over the {MAX_HISTORY_ENTRY_BYTES} byte limit (history entry size): fewer strokes or a shorter note")
            self._ensure_panorama(item)
            h, w = read_shape(self.image_path(item))
            if mask.shape != (h, w):
                raise ValueError(f"mask has shape {mask.shape}, the panorama is {(h, w)}")
            if item.object_dir is None:
                item.object_dir = self._assign_object_dir(item)
            obj = self.object_path(item)
            _, png = cv2.imencode(".png", mask.view(np.uint8) * np.uint8(255), [cv2.IMWRITE_PNG_COMPRESSION, 3])
            atomic_write(obj / "mask.png", png.tobytes())
            atomic_write(obj / "affordance_question.txt", "".join(q + "\n" for q in kept))
            new = dict(state, version=new_version, object=_one_line(object) if object and _one_line(object) else state["object"], object_dir=item.object_dir, questions=qs, rejected=False)
            new["mask"] = dict(file="mask.png", pixels=int(mask.sum()), fraction=float(mask.mean()))
            new["history"] = state.get("history", []) + [entry]
            write_json(obj / "annotation.json", new)
            self._rejected_path(item_id).unlink(missing_ok=True)
            return new

    def reject(self, item_id: str, *, version: int | None, who: str, reason: str = "") -> dict:
        """Drop the object from the dataset (its folder goes to the trash when it was saved); returns the new state."""
        item = self.get(item_id)
        if len(reason) > MAX_TEXT_CHARS:
            raise ValueError(f"the reason has {len(reason)} characters, over the limit of {MAX_TEXT_CHARS} (text length)")
        with self._item_lock(item_id):
            state = self._check_version(item_id, version)
            new = dict(state, version=int(state["version"]) + 1, rejected=True)
            new["history"] = state.get("history", []) + [dict(action="reject", who=who, when=_now(), version=new["version"], note=reason)]
            write_json(self._rejected_path(item_id), new)
            obj = self.object_path(item)
            if obj is not None and obj.exists():
                trash = self._state_path("trash", f"{item_id}-v{state['version']}")
                trash.parent.mkdir(parents=True, exist_ok=True)
                os.replace(obj, trash)
                item.object_dir = None
            return new

    def review(self, item_id: str, *, version: int | None, verdict: str, who: str, note: str = "") -> dict:
        """Approve or flag (with a note) the item's last save in the current review round; returns the new state."""
        if verdict not in ("approve", "flag"):
            raise ValueError(f"verdict must be 'approve' or 'flag', got {verdict!r}")
        item = self.get(item_id)
        if len(note) > MAX_TEXT_CHARS:
            raise ValueError(f"the note has {len(note)} characters, over the limit of {MAX_TEXT_CHARS} (text length)")
        with self._item_lock(item_id):
            state = self._check_version(item_id, version)
            saves = [h for h in state.get("history", []) if h.get("action") == "save"]
            if state.get("rejected") or not saves or item.object_dir is None:
                raise ValueError("only saved samples can be reviewed")
            if verdict == "flag" and not note.strip():
                raise ValueError("a flag needs a note saying what is wrong")
            new = dict(state, version=int(state["version"]) + 1)
            new["reviews"] = state.get("reviews", []) + [dict(round=self.review_round, verdict=verdict, note=note.strip(), who=who, when=_now(), saved_version=saves[-1].get("version"))]
            new["history"] = state.get("history", []) + [dict(action=f"review:{verdict}", who=who, when=_now(), version=new["version"], note=note.strip())]
            write_json(self.object_path(item) / "annotation.json", new)
            return new

    # ------------------------------------------------------------------ listing
    def summaries(self) -> list[dict]:
        """Every item with its status, sorted by scene then object."""
        out = []
        for item in sorted(list(self.items.values()), key=lambda i: (i.scene_type, i.scene_id, i.object.lower(), i.id)):
            try:
                st = self.state(item.id)
            except Malformed as e:  # changed on disk since the start
                self.skip(item.id, str(e))
                continue
            flags = [r for r in st.get("reviews", []) if r.get("verdict") == "flag"]
            out.append(dict(id=item.id, scene=item.scene, scene_type=item.scene_type, scene_id=item.scene_id, object=st.get("object", item.object), status=self.status(st), needs_review=self.needs_review(st), version=st["version"], questions=len(st.get("questions", [])), flag_note=str(flags[-1].get("note", "")) if flags and self.status(st) == "flagged" else "", pseudo=bool(st.get("pseudo_label"))))
        return out

    @staticmethod
    def progress(summaries: Sequence[dict]) -> dict[str, dict]:
        """``scene -> {total, done, left, <status>: n}``: done = decided (saved or rejected), left = to do or flagged."""
        per: dict[str, dict] = {}
        for s in summaries:
            p = per.setdefault(s["scene"], dict(total=0, **{k: 0 for k in STATUSES}))
            p["total"] += 1
            p[s["status"]] += 1
        for p in per.values():
            p["left"] = p["todo"] + p["flagged"]
            p["done"] = p["total"] - p["left"]
        return per


def state_dir_of(root) -> Path:
    """``<root>/.pap_annotate``, resolved; ValueError when it (a link, say) leads out of the dataset folder ``root``."""
    root = Path(root).resolve()
    path = (root / STATE_DIR).resolve()
    if not path.is_relative_to(root) or path == root:
        raise ValueError(f"{root / STATE_DIR} leads to {path}, outside the dataset folder: the app keeps its state and trash inside the dataset (remove the link)")
    return path


def place_panorama(image: Path, scene_dir: Path, scene_id: str) -> Path:
    """The scene's panorama in the released layout, ``scene_dir/<scene_id>.jpg`` (hard-linked when it can be, else copied).

    An existing one (any image suffix) is kept. Raises ValueError when ``image`` does not exist.
    """
    for suffix in IMAGE_SUFFIXES:
        if (scene_dir / f"{scene_id}{suffix}").is_file():
            return scene_dir / f"{scene_id}{suffix}"
    image = Path(image)
    if not image.is_file():
        raise ValueError(f"panorama not found: {image}")
    dest = scene_dir / f"{scene_id}{image.suffix.lower() if image.suffix.lower() in ('.jpg', '.jpeg', '.png') else '.jpg'}"
    dest.parent.mkdir(parents=True, exist_ok=True)
    tmp = dest.with_name(f".{dest.name}.{os.getpid()}.tmp")
    try:
        os.link(image, tmp)  # same file system: no copy
    except OSError:
        shutil.copyfile(image, tmp)
    os.replace(tmp, dest)
    return dest


def read_shape(path: Path) -> tuple[int, int]:
    """``(H, W)`` of an image file from its header."""
    from PIL import Image

    Image.MAX_IMAGE_PIXELS = None
    with Image.open(path) as im:
        return im.size[1], im.size[0]
