"""Phase 1: the question-generation agent (appendix "Affordance Question Generation").

For each panorama a VLM sees seven images in one user turn: the ERP panorama
and its six cube faces in the order Front, Right, Back, Left, Top, Bottom
(`panogeo.e2c`), with the appendix's system prompt. It answers in JSON
Lines, one ``{"object": ..., "affordance_question": ...}`` per line, 2 to 4
questions per object. Several models can run over the same panoramas (the
paper merged Gemini-3-Pro and GPT-5); their proposals are merged per object
and de-duplicated into a review queue that ``pap annotate`` opens.

A run folder holds:

- ``run.json``: the image options (a rerun must use the same);
- ``answers.jsonl``: one fsynced line per (panorama, model) with the raw answer,
  the parsed pairs, warnings, the failure if any and the worker (``host:pid``)
  that asked. A rerun skips every pair with a line except backend errors
  (server down, timeout), which are retried;
- ``queue.jsonl``: the merged candidates, one per line, rewritten atomically
  after every run (see `Candidate`).

VLM backends need ``chat_many(images, prompt, *, system=None) -> str`` (several
images in one user turn). Panoramas are the tasks of an executor
(`pap_agent.executors`): ``--workers`` threads here, or a Ray actor pool
whose actors build their own models (`QAModels`).
"""

from __future__ import annotations

import dataclasses
import difflib
import functools
import hashlib
import json
import os
import re
import socket
import time
from pathlib import Path
from typing import TYPE_CHECKING, Callable, Mapping, Protocol, Sequence, runtime_checkable

import numpy as np
import panogeo as pg

from ..backends.base import BackendError
from ..eval.dataset import IMAGE_SUFFIXES, slug
from ..imaging import PanoramaSource, as_source, resize
from ..files import JsonlWriter, atomic_write, read_jsonl, write_json

if TYPE_CHECKING:
    from ..executors import ExecutorSpec

FACE_NAMES = ("Front", "Right", "Back", "Left", "Top", "Bottom")
"""Cube faces in the order the prompt names them (panogeo's ``e2c`` order F R B L U D)."""

QA_SYSTEM_PROMPT = """### Role

You are an expert AI agent specializing in Visual Question Answering (VQA) dataset generation.

### Task

You will be provided with **7 images** for each scene:
1. **Image 1:** A 360-degree equirectangular panoramic view of the room.
2. **Images 2-7:** Six cubemap projection faces generated from the panoramic view (in order: Front, Right, Back, Left, Top, Bottom), these images can assist you to understand the spatial context and object details.

Your task is to analyze these images collectively to identify distinct objects and generate "Affordance VQA" pairs. You must prioritize generating unambiguous questions where the target object is the only logical answer.

### Definition of Affordance

An "affordance" defines the possible actions an agent can perform with an object.
* **Goal:** Create a query regarding a need/intent where the **unique solution** is the specific object.

### Step-by-Step Instructions

1. **Object Detection & Adaptive Description:** Identify objects and valid interactable parts using all available views.
   * **Rule:** **Adaptive Detail.**
     * **Simple Scenes/Unique Objects:** If an object is unique and unambiguous in the scene (e.g., only one sofa), use a **concise name** (e.g., "sofa").
     * **Complex Scenes/Ambiguous Objects:** If there are multiple similar objects or the scene is crowded, you **MUST** provide a **detailed description** including **Location** (e.g., "on the left desk"), **Appearance** (e.g., "red ceramic"), or **State** (e.g., "open/closed") to distinguish it.
   * *Goal:* Keep it short when possible, but specific when necessary.
2. **Disambiguation Logic:** Ensure the question points *only* to the target object.
   * *Distinguish Surface vs. Tool:* "Write **on**" (Whiteboard) vs. "Write **with**" (Pen).
   * *Distinguish Container vs. Content:* "Pour **into**" (Cup) vs. "Drink" (Water).
   * *Distinguish Identical Objects:* Use the detailed description from Step 1 if multiple instances exist (e.g., "the open laptop" vs "the closed laptop").
3. **Question Phrasing (CRITICAL):**
   * **DO NOT** start every question with "I need" or "I want".
   * You **MUST** rotate between the following **4 phrasing styles**:
     * **Style A (Search/Location):** "Where can I find a [property] place to [action]?"
     * **Style B (Problem/Context):** "[Situation description], what can I use to [solve it]?"
     * **Style C (Operational/How-to):** "How can I [action] using an object in this room?"
     * **Style D (Functional Selection):** "Which object allows me to [specific capability]?"
   * Formulate **2 to 4** distinct questions for the same target object based on its various functional uses.
4. **Formatting:** Output strictly in **JSON Lines** format.

### Output Format Schema

Each line must follow this exact JSON structure: {"object": "<Adaptive Object Description (Concise or Detailed)>", "affordance_question": ""}

### Examples (Demonstrating Variety & Adaptive Detail)

**Input Image Context:** A living room with a beige sofa, a wall-mounted TV, drawn curtains, a wooden coffee table, and TWO remote controls (one on the sofa, one on the table).

**Output:**
{"object": "sofa", "affordance_question": "I am feeling exhausted and looking for a soft place to lie down."}
{"object": "television", "affordance_question": "Which device should I look at to watch the evening news?"}
{"object": "curtains", "affordance_question": "The sun is too bright in my eyes; what can I use to block the light?"}
{"object": "coffee_table", "affordance_question": "Where is a stable surface specifically designed to hold my beverages?"}
{"object": "remote control on the sofa armrest", "affordance_question": "How can I change the channel without standing up?"}
{"object": "carpet", "affordance_question": "I want to sit on the floor but need something warmer than the tiles."}

### Constraints

1. **Variety is Key:** Ensure the questions sound natural and distinct from one another. Avoid repetitive sentence starters.
2. **Avoid Ambiguity:** The question should not arguably apply to other common objects.
3. **Adaptive Detail:** Use detailed descriptions ONLY when necessary to distinguish objects. Otherwise, keep the object name concise.
4. **Format:** One JSON object per line. No markdown blocks.
5. **Language:** English only.
"""

QA_USER_PROMPT = (
    "Image 1 is the equirectangular panorama; images 2-7 are its cube faces in the order Front, Right, Back, Left, Top, Bottom. "
    "Generate the affordance VQA pairs for this scene, one JSON object per line."
)


@runtime_checkable
class MultiImageVLM(Protocol):
    """A VLM that answers several images and a prompt in one user turn."""

    def chat_many(self, images: Sequence[np.ndarray], prompt: str, *, system: str | None = None) -> str:
        """Answer ``prompt`` about ``images`` (each ``(H, W, 3)`` uint8 RGB); ``system`` is the system turn."""
        ...


# --------------------------------------------------------------------------- panoramas


@dataclasses.dataclass(frozen=True)
class Panorama:
    """One input panorama and the scene it becomes in the PAP-12K layout."""

    path: Path
    scene_type: str
    scene_id: str

    @property
    def key(self) -> str:
        """``scene_type/scene_id``."""
        return f"{self.scene_type}/{self.scene_id}"


_SAFE_NAME = re.compile(r"^[A-Za-z0-9][A-Za-z0-9_.-]{0,127}$")


def is_safe_name(name: str) -> bool:
    """True for a name usable as one folder name on every system: letters, digits, ``_ . -``, no ``..``."""
    return bool(_SAFE_NAME.match(name)) and ".." not in name


def safe_name(name: str) -> str:
    """``name`` if `is_safe_name`, else a slug of it (scene types and ids come from file names)."""
    return name if is_safe_name(name) else slug(name, 64)


def find_panoramas(folder, scene_type: str | None = None) -> list[Panorama]:
    """The 2:1 panoramas under ``folder`` and their scenes, sorted.

    The scene id is the file name without suffix; the scene type is the first
    folder below ``folder`` (``bedroom/room1.jpg``, or the released layout
    ``bedroom/room1/room1.jpg``), else ``scene_type`` (default ``others``).
    ``scene_type`` given overrides the folders. Masks (``mask*.png``), hidden
    folders and images that are not 2:1 or unreadable are skipped (the error
    names them when nothing is left).

    Raises:
      ValueError: no such folder, no panorama, or two panoramas for one scene.
    """
    root = Path(folder)
    if not root.is_dir():
        raise ValueError(f"panorama folder not found: {root}")
    from PIL import Image

    Image.MAX_IMAGE_PIXELS = None
    found: dict[str, Panorama] = {}
    skipped: list[str] = []  # "name (why)", named when nothing is found
    for p in sorted(root.rglob("*")):
        rel = p.relative_to(root)
        if p.suffix not in IMAGE_SUFFIXES or not p.is_file() or p.name.lower().startswith("mask") or any(part.startswith(".") for part in rel.parts):
            continue
        try:
            with Image.open(p) as im:
                w, h = im.size
        except OSError as e:
            skipped.append(f"{rel} (unreadable: {e})")
            continue
        if w != 2 * h:
            skipped.append(f"{rel} ({w}x{h}, not 2:1)")
            continue
        st = scene_type or (rel.parts[0] if len(rel.parts) > 1 else "others")
        pano = Panorama(p.resolve(), safe_name(st), safe_name(p.stem))
        if pano.key in found:
            raise ValueError(f"two panoramas for scene {pano.key}: {found[pano.key].path} and {p}")
        found[pano.key] = pano
    if not found:
        shown = "; ".join(skipped[:5]) + (f"; and {len(skipped) - 5} more" if len(skipped) > 5 else "")
        raise ValueError(f"no 2:1 panorama found under {root}" + (f"; skipped {len(skipped)} image(s): {shown}" if skipped else f" (no {'/'.join(sorted(IMAGE_SUFFIXES))} file)"))
    return sorted(found.values(), key=lambda x: (x.scene_type, x.scene_id))


def qa_images(image, *, erp_width: int = 2000, face_size: int = 1024) -> list[np.ndarray]:
    """The seven images the VLM sees: the ERP at ``erp_width x erp_width/2``, then the six cube faces.

    Faces are ``face_size`` squares in the order of `FACE_NAMES`, sampled
    from a decode at least ``4 * face_size`` wide (a 90-degree face spans a
    quarter of the panorama's width). All ``(h, w, 3)`` uint8 RGB.
    """
    if erp_width < 2 or face_size < 2:
        raise ValueError(f"erp_width and face_size must be >= 2, got {erp_width} and {face_size}")
    src = as_source(image)
    erp = resize(src.at_width(erp_width), erp_width, erp_width // 2)
    faces = pg.e2c(src.at_width(4 * face_size), face_w=face_size, cube_format="list")
    return [erp] + [np.asarray(f) for f in faces]


# --------------------------------------------------------------------------- parsing


@dataclasses.dataclass(frozen=True)
class QAPair:
    """One proposed (object, question) pair and the answer text it was read from."""

    object: str
    question: str
    raw: str

    def to_dict(self) -> dict:
        return dataclasses.asdict(self)


_OBJECT_KEYS = ("object", "object_name", "object_description", "answer", "target")
_QUESTION_KEYS = ("affordance_question", "affordance_questions", "question", "questions")


def _text(value) -> str:
    return " ".join(value.split()) if isinstance(value, str) else ""


def _pairs_of(obj, raw: str) -> tuple[list[QAPair], list[str]]:
    """Pairs in one parsed JSON value (a dict, or a list of dicts); warnings for unusable items."""
    if isinstance(obj, list):
        pairs, warns = [], []
        for item in obj:
            p, w = _pairs_of(item, raw)
            pairs += p
            warns += w
        return pairs, warns
    if not isinstance(obj, dict) or not obj:
        return [], []
    low = {str(k).strip().lower(): v for k, v in obj.items()}
    name = next((_text(low[k]) for k in _OBJECT_KEYS if _text(low.get(k))), "")
    qs = next((low[k] for k in _QUESTION_KEYS if k in low), None)
    questions = [_text(q) for q in (qs if isinstance(qs, list) else [qs])]
    questions = [q for q in questions if q]
    if not name or not questions:
        return [], [f"ignored an entry without {'an object' if not name else 'a question'}: {raw[:120]!r}"]
    return [QAPair(name, q, raw) for q in questions], []


def parse_qa_answer(text) -> tuple[list[QAPair], list[str], str | None]:
    """Read a QA answer into pairs; never raises.

    JSON Lines as asked, and also code fences, prose around the lines, a JSON
    array, pretty-printed objects, ``//`` comments, single quotes, trailing
    commas and a cut-off last line (repaired by the ``json_repair`` library);
    ``affordance_questions`` lists and ``object_name`` keys are accepted.

    Returns:
      ``(pairs, warnings, failure)``: ``failure`` is the reason when no pair
      could be read, else None.
    """
    import json_repair

    if not isinstance(text, str) or not text.strip():
        return [], [], "empty answer"
    body = "\n".join(line for line in text.splitlines() if not line.strip().startswith("```"))
    pairs: list[QAPair] = []
    warnings: list[str] = []
    for line in body.splitlines():
        s = line.strip()
        if "{" not in s:
            continue
        s = s[s.index("{") :].rstrip(",")
        p, w = _pairs_of(json_repair.loads(s), line.strip())
        pairs += p
        warnings += w
    if not pairs:  # pretty-printed objects or an array spread over several lines
        starts = [i for i in (body.find("["), body.find("{")) if i >= 0]
        if starts:
            chunk = body[min(starts) :]
            chunk = chunk if chunk.lstrip().startswith("[") else "[" + chunk + "]"
            p, w = _pairs_of(json_repair.loads(chunk), chunk)
            pairs, warnings = p, warnings + w
    if not pairs:
        return [], warnings, "no {object, affordance_question} entry found in the answer"
    return pairs, warnings, None


# --------------------------------------------------------------------------- merging

_ARTICLES = {"a", "an", "the"}


def object_key(name: str) -> str:
    """The normalised object description that merging compares: lower case, ``_``/punctuation as spaces, no leading article."""
    words = re.sub(r"[^a-z0-9]+", " ", name.lower()).split()
    while words and words[0] in _ARTICLES:
        words = words[1:]
    return " ".join(words)


def question_key(question: str) -> str:
    """The normalised question text that de-duplication compares."""
    return " ".join(re.sub(r"[^a-z0-9]+", " ", question.lower()).split())


def candidate_id(scene_type: str, scene_id: str, obj: str) -> str:
    """Stable, file-name-safe id of an object proposal: readable slug plus a hash of the normalised identity."""
    digest = hashlib.sha1("\x1f".join([scene_type, scene_id, object_key(obj)]).encode("utf-8")).hexdigest()[:10]
    return "-".join(slug(x, 24) for x in (scene_type, scene_id, obj)) + f"-{digest}"


@dataclasses.dataclass
class Candidate:
    """One object of one panorama with its proposed questions: a line of the review queue.

    Attributes:
      id: `candidate_id`.
      panorama: path of the source panorama.
      object: the object description (the answer), as the first model wrote it.
      questions: ``{"text", "models", "raw"}`` per distinct question, in proposal order.
      models: the models that proposed this object.
    """

    id: str
    scene_type: str
    scene_id: str
    panorama: str
    object: str
    questions: list[dict]
    models: list[str]

    def to_dict(self) -> dict:
        return dataclasses.asdict(self)

    @classmethod
    def from_dict(cls, d: Mapping) -> "Candidate":
        """A candidate from a queue line; ValueError naming the missing field."""
        missing = [k for k in ("scene_type", "scene_id", "panorama", "object", "questions") if k not in d]
        if missing:
            raise ValueError(f"queue line misses field(s) {missing}")
        qs = [q if isinstance(q, dict) else {"text": str(q)} for q in d["questions"]]
        qs = [dict(q, text=_text(q.get("text", ""))) for q in qs if _text(q.get("text", ""))]
        st, sid, obj = str(d["scene_type"]), str(d["scene_id"]), _text(str(d["object"]))
        return cls(candidate_id(st, sid, obj), st, sid, str(d["panorama"]), obj, qs, [str(m) for m in d.get("models", [])])


def _same_question(a: str, b: str, threshold: float) -> bool:
    return a == b or difflib.SequenceMatcher(None, a, b).ratio() >= threshold


def merge_candidates(answers: Sequence[Mapping], *, similarity: float = 0.9) -> list[Candidate]:
    """Merge the pairs of every (panorama, model) answer into one candidate per object.

    Objects merge when their `object_key` is equal; within an object a
    question is dropped when its `question_key` matches an earlier one
    exactly or with ``difflib`` similarity ``>= similarity`` (the proposing
    models are added to the kept question). Order: scene, then first proposal.
    """
    merged: dict[tuple[str, str, str], Candidate] = {}
    for a in answers:
        for pair in a.get("pairs", []):
            key = (a["scene_type"], a["scene_id"], object_key(pair["object"]))
            if not key[2]:
                continue
            c = merged.get(key)
            if c is None:
                c = merged[key] = Candidate(candidate_id(a["scene_type"], a["scene_id"], pair["object"]), a["scene_type"], a["scene_id"], a["panorama"], pair["object"], [], [])
            if a["model"] not in c.models:
                c.models.append(a["model"])
            qk = question_key(pair["question"])
            same = next((q for q in c.questions if _same_question(question_key(q["text"]), qk, similarity)), None)
            if same is None:
                c.questions.append(dict(text=pair["question"], models=[a["model"]], raw=pair.get("raw", "")))
            elif a["model"] not in same["models"]:
                same["models"].append(a["model"])
    return sorted(merged.values(), key=lambda c: (c.scene_type, c.scene_id))


def read_queue(path) -> list[Candidate]:
    """The candidates of a ``queue.jsonl`` (or a run folder holding one); ValueError for a bad line."""
    p = Path(path)
    p = p / "queue.jsonl" if p.is_dir() else p
    if not p.is_file():
        raise ValueError(f"review queue not found: {p}")
    out = []
    for n, line in enumerate(p.read_text(encoding="utf-8").splitlines(), 1):
        if not line.strip():
            continue
        try:
            out.append(Candidate.from_dict(json.loads(line)))
        except (json.JSONDecodeError, ValueError, TypeError, AttributeError) as e:
            raise ValueError(f"{p}:{n}: {e}") from None
    return out


# --------------------------------------------------------------------------- the run


def _ask(vlm, images: list[np.ndarray]) -> str:
    fn = getattr(vlm, "chat_many", None)
    if fn is None:
        raise ValueError(f"{type(vlm).__name__} cannot take several images in one turn (it has no chat_many)")
    return fn(images, QA_USER_PROMPT, system=QA_SYSTEM_PROMPT)


def _answer_key(pano: Panorama, model: str) -> str:
    return f"{pano.key}|{model}"


@dataclasses.dataclass(frozen=True)
class QAModels:
    """The QA models by label, built where they run.

    Attributes:
      labels: the model labels, in the order each panorama asks them (stored with every proposal).
      build: ``() -> {label: VLM}``, called once per worker process (once here for threads, which
        share what it builds; once in every Ray actor, so each builds its own). Picklable for Ray.
    """

    labels: tuple[str, ...]
    build: Callable[[], Mapping[str, object]]

    @classmethod
    def built(cls, vlms: Mapping[str, object]) -> "QAModels":
        """Models already built here (threads share them; Ray actors get pickled copies)."""
        return cls(tuple(vlms), functools.partial(dict, vlms))


def _answers(pano: Panorama, vlms: Mapping[str, object], erp_width: int, face_size: int) -> list[dict]:
    """One answers.jsonl record per model of ``vlms`` for one panorama (its seven images made once)."""
    recs, images = [], None
    for model, vlm in vlms.items():
        t0 = time.perf_counter()
        rec = dict(key=_answer_key(pano, model), panorama=str(pano.path), scene_type=pano.scene_type, scene_id=pano.scene_id, model=model, raw=None, pairs=[], warnings=[], failure=None, error=False)
        try:
            if images is None:
                images = qa_images(PanoramaSource(pano.path), erp_width=erp_width, face_size=face_size)
            raw = _ask(vlm, images)
            pairs, warnings, failure = parse_qa_answer(raw)
            rec.update(raw=raw, pairs=[p.to_dict() for p in pairs], warnings=warnings, failure=failure)
        except BackendError as e:  # infrastructure: retried by the next run
            rec.update(failure=f"backend error: {e}", error=True)
        except ValueError as e:  # an unreadable panorama is final
            rec.update(failure=f"unusable panorama: {e}")
        rec["seconds"] = round(time.perf_counter() - t0, 3)
        rec["worker"] = f"{socket.gethostname()}:{os.getpid()}"  # which process asked (a thread here, or a Ray actor)
        recs.append(rec)
    return recs


def run_qa(
    panoramas: Sequence[Panorama],
    vlms: Mapping[str, object] | QAModels,
    out_dir,
    *,
    erp_width: int = 2000,
    face_size: int = 1024,
    progress: bool = True,
    executor: ExecutorSpec | None = None,
) -> list[Candidate]:
    """Ask every model about every panorama (skipping what a previous run finished) and write the queue.

    Each panorama is one task of the executor: its seven images are made once and every model
    still to answer is asked in turn; its records are written (fsynced) as soon as the task ends,
    whichever worker ran it, so a crash loses only the panoramas in flight.

    Args:
      panoramas: from `find_panoramas`.
      vlms: model label -> VLM with ``chat_many`` (built here), or `QAModels` (built in
        each worker process: what a Ray run of in-process models needs); labels are stored with
        every proposal.
      out_dir: the run folder (created; rerun to resume or to add models).
      erp_width: width of the ERP image sent (`qa_images`).
      face_size: side of the six cube faces sent (`qa_images`).
      progress: show a progress bar.
      executor: a `ExecutorSpec` (default: one worker, here).

    Returns:
      The merged candidates (also written to ``queue.jsonl``).

    Raises:
      ValueError: no model, or the folder holds a run with other image options.
    """
    from ..executors import ExecutorSpec, run_tasks

    models = vlms if isinstance(vlms, QAModels) else QAModels.built(vlms)
    if not models.labels:
        raise ValueError("vlms must name at least one model")
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    options = dict(erp_width=erp_width, face_size=face_size, system_prompt_sha1=hashlib.sha1(QA_SYSTEM_PROMPT.encode()).hexdigest())
    meta = out / "run.json"
    if meta.is_file():
        old = json.loads(meta.read_text(encoding="utf-8"))
        if old.get("options") != options:
            raise ValueError(f"{out} holds a QA run with other options ({old.get('options')}); use a new --out folder")
    labels = sorted(set(json.loads(meta.read_text(encoding="utf-8")).get("models", [])) | set(models.labels)) if meta.is_file() else sorted(models.labels)
    write_json(meta, dict(options=options, models=labels))
    done = {r["key"] for r in read_jsonl(out / "answers.jsonl") if "key" in r and not r.get("error")}
    tasks = [(p, todo) for p in panoramas if (todo := tuple(m for m in models.labels if _answer_key(p, m) not in done))]
    total = len(panoramas) * len(models.labels)
    bar = None
    if progress:
        from tqdm import tqdm

        bar = tqdm(total=total, initial=total - sum(len(t) for _, t in tasks), desc="pap dataset qa", unit="answer", dynamic_ncols=True)
    writer = JsonlWriter(out / "answers.jsonl")

    def setup():
        built = models.build()

        def compute(task):
            pano, todo = task
            return _answers(pano, {m: built[m] for m in todo}, erp_width, face_size)

        return compute

    def sink(task, recs: list[dict]) -> None:
        for rec in recs:
            writer.write(rec)
        if bar is not None:
            bar.update(len(recs))

    try:
        run_tasks(tasks, setup, sink, executor or ExecutorSpec())
    finally:
        writer.close()
        if bar is not None:
            bar.close()
    return write_queue(out)


def write_queue(run_dir) -> list[Candidate]:
    """Rebuild ``queue.jsonl`` of a QA run folder from its answers (the last line per key wins)."""
    run = Path(run_dir)
    latest = {r["key"]: r for r in read_jsonl(run / "answers.jsonl") if "key" in r}
    cands = merge_candidates(list(latest.values()))
    atomic_write(run / "queue.jsonl", "".join(json.dumps(c.to_dict(), ensure_ascii=False) + "\n" for c in cands))
    return cands


class ReplayMany:
    """Gives a one-image VLM (e.g. `ScriptedVLM`) the ``chat_many`` call: replays its answers.

    The wrapped VLM sees the first image; the sizes of all images are recorded
    in `calls`. For dry runs of ``pap dataset qa --scripted-vlm``.
    """

    def __init__(self, vlm):
        self.vlm = vlm
        self.calls: list[dict] = []

    def chat_many(self, images, prompt: str, *, system: str | None = None) -> str:
        self.calls.append(dict(shapes=[tuple(np.shape(im)) for im in images], prompt=prompt, system=system))
        return self.vlm.chat(images[0], prompt, system=system)


def _model_builders(args) -> dict[str, Callable[[], object]]:
    """Model label -> ``() -> VLM`` of the repeatable model flags of ``pap dataset qa`` (nothing built or probed yet).

    Raises:
      ValueError: no model, a model given twice, or URLs that do not pair with the model names.
    """
    out: dict[str, Callable[[], object]] = {}

    def add(label: str, build: Callable[[], object]) -> None:
        if label in out:
            raise ValueError(f"model {label!r} given twice")
        out[label] = build

    urls, names = args.vlm_base_url, args.vlm_model
    if names or urls:
        if not names or not urls or len(urls) not in (1, len(names)):
            raise ValueError("give --vlm-model with one --vlm-base-url for all of them, or one --vlm-base-url per --vlm-model")
        for i, name in enumerate(names):
            add(name, functools.partial(_http_vlm, args, urls[0] if len(urls) == 1 else urls[i], name))
    for spec in args.vlm:
        add(spec, functools.partial(_in_process_vlm, args, spec))
    for path in args.scripted_vlm:
        add(f"scripted:{path.name}", functools.partial(_scripted_vlm, path))
    if not out:
        raise ValueError("name at least one model: --vlm-base-url URL --vlm-model NAME, --vlm qwen:PATH, or --scripted-vlm FILE")
    return out


def _http_vlm(args, url: str, name: str):
    from ..backends.openai_chat import OpenAIVLM
    from ..preflight import http_client, probe_server

    client = http_client(args, url, name)
    probe_server(client, "--vlm-base-url")  # before any panorama is decoded
    return OpenAIVLM(client, max_tokens=args.max_tokens)


def _in_process_vlm(args, spec: str):
    from ..backends.registry import make_vlm

    return make_vlm(spec, args.device, args.dtype)


def _scripted_vlm(path):
    from ..backends import ScriptedVLM

    return ReplayMany(ScriptedVLM.from_file(path))


def _build_all(builders: Mapping[str, Callable[[], object]]) -> dict:
    return {label: build() for label, build in builders.items()}


def qa_models(args) -> dict:
    """Model label -> multi-image VLM, from the repeatable model flags of ``pap dataset qa`` (servers probed first).

    Raises:
      ValueError: no model, a model given twice, or URLs that do not pair with the model names.
    """
    return _build_all(_model_builders(args))


def qa_model_set(args) -> QAModels:
    """The models of the flags as a `QAModels` that each worker process builds for itself (for Ray)."""
    builders = _model_builders(args)
    return QAModels(tuple(builders), functools.partial(_build_all, builders))


def qa_backends(args) -> dict:
    """The QA models' kinds as ``run.json`` records backends (what the executor's GPU default reads)."""
    out = {f"qa:{name}": dict(kind="openai-http") for name in args.vlm_model}
    out.update({f"qa:{spec}": dict(kind=spec.split(":")[0]) for spec in args.vlm})
    out.update({f"qa:scripted:{path.name}": dict(kind="scripted") for path in args.scripted_vlm})
    return out


def qa_executor(args) -> tuple[ExecutorSpec, QAModels]:
    """``(ExecutorSpec, QAModels)``: the executor of the QA step and its models: built here for threads, in every actor for Ray (servers probed here first).

    Raises:
      ValueError: bad model flags; `ArgError` (a ValueError) for bad
        executor flags or an unreachable server.
    """
    from ..executors import executor_from_args, has_in_process_model

    backends = qa_backends(args)
    executor = executor_from_args(args, backends)
    if executor.kind == "local":
        return executor, QAModels.built(qa_models(args))
    if not has_in_process_model(backends):
        qa_models(args)  # probes the servers: an unreachable one is one line, before any actor starts
    return executor, qa_model_set(args)
