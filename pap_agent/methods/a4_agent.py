"""A4-Agent (the thinker + spotter path without the dreamer), on the ERP resized to 2000x1000 as the paper runs it.

Transcribed from ``mausam48/A4-Agent`` at ``0f6af78`` (commits by the author;
``EnVision-Research/A4-Agent`` holds little): ``inference/agent.py`` ("agent.py"),
``utils/agent_utils.py``, ``utils/model_utils.py``, ``system_prompts/thinker-base.md``.

- image: the ERP resized to 2000x1000 (paper, appendix). The filter is not stated; PIL LANCZOS,
  the PAP authors' own resize to 2000x1000 (EnVision-Research/PAP ``run.py:654``), is used;
- thinker prompt: ``thinker-base.md`` byte for byte with ``TASK`` replaced by the question
  (``agent.py:254``; ``prompt_texts/a4_agent_thinker_base.md``);
- thinker request, chosen by the model's name as ``create_model`` chooses its interface
  (``model_utils.py:242-255``; `thinker_request`): a name containing ``gpt``, ``openai``,
  ``o1`` or ``o3`` (lower-cased, after ``gpt-4o*`` became ``gpt-4o``) goes through ``OpenAIInterface``
  (``model_utils.py:137-177``): one user turn, the text *then* the image as a PNG data URL
  (``model_utils.py:150-163``), ``temperature=0.7``, ``max_tokens=8192`` (the ``BaseModelInterface``
  defaults, ``model_utils.py:61``, never overridden by ``generate_response``, ``model_utils.py:257-294``).
  Every other name (a Qwen-VL, as the paper runs it) goes through ``LocalInterface``
  (``model_utils.py:179-224``) to ``inference/qwen_2_5vl_server.py``: the image as a JPEG at PIL's
  default quality (75, ``model_utils.py:205``), the image then the text (``qwen_2_5vl_server.py:55-58``),
  ``max_new_tokens=1280`` and the checkpoint's own generation defaults (``qwen_2_5vl_server.py:82``).
  Over an OpenAI-compatible server that request is sent with ``max_tokens=1280`` and the sampling
  values of the served checkpoint's ``generation_config.json`` when it is known here (a local folder,
  the local Hugging Face cache, or ``--vlm-generation-config``), else greedy decoding; in process,
  ``generate`` gets ``max_new_tokens=1280`` and nothing else, as the server calls it. The choice
  (interface, model name, request) is in the trace (``request``) and the run identity (``thinker``);
- parser (``agent_utils.py:5-56``): the text after the last ``### Output\\n``, greedy ``\\{.*\\}``
  (DOTALL), ``json.loads``, then ``object_part``, ``[part_bbox]``, ``key_points`` and their first
  elements read. Anything failing there raises in the official code (no mask for the sample): here a
  typed failure (``no_answer``, ``unparseable``, ``no_object`` for a missing ``object_part``). Only
  ``object_part`` is used further (``agent.py:308-313``);
- spotter: Rex-Omni detection then pointing of ``[object_part]`` on the same image
  (``agent.py:36-72``), each keeping only the first category of its answer (``key_list[0]``,
  ``agent.py:46-49,57-60``), even when that category has no box or point
  (`first_category`). An answer naming no category at all makes that list None and the
  spotter returns no mask (``agent.py:51-52,62-68``); a category with an empty list (Rex-Omni's
  ``<|box_start|>None<|box_end|>`` parses to ``{part: []}``, ``rex_omni/parser.py:126-128``) does not:
  no box with points found segments each point alone (``agent.py:95-110``), no point gives no prompt
  and an all-empty mask (``agent.py:95-109``);
- SAM-2 (``facebook/sam2.1-hiera-large``, ``agent.py:200``) under bf16 autocast on the model's
  device (``torch.autocast(device.type, dtype=torch.bfloat16)``, ``agent.py:85``; the method's
  ``segmenter_dtype``, ``--segmenter-dtype``): box ``i`` with
  point ``i`` when the counts agree, else each point alone (``agent.py:95-110``);
  ``multimask_output=True``, argmax score, OR-ed (``agent.py:111-121``); the mask nearest-resized
  onto the panorama. A4-Agent has no metric script.
"""

from __future__ import annotations

import dataclasses
import json
import re
from importlib import resources

import numpy as np

from ..backends.base import ChatRequest, Detections, Prompt
from ..backends.generation import generate_defaults
from ..failures import Failure, FailureKind, backend_failure
from .base import MethodPrediction, announce_whole, ordered_box, segment_onto_erp, send_image

PROMPT_FILE = "a4_agent_thinker_base.md"

OPENAI_REQUEST = ChatRequest(max_tokens=8192, temperature=0.7, text_first=True, image_encoding="png")
"""``OpenAIInterface``: the text then a PNG (``model_utils.py:150-163``), ``temperature=0.7``, ``max_tokens=8192`` (``model_utils.py:61,165-170``)."""

IN_PROCESS_REQUEST = ChatRequest(max_tokens=1280, temperature=None, text_first=False, image_encoding="jpeg:75")
"""``LocalInterface`` to ``qwen_2_5vl_server.py`` run in process: a PIL JPEG (q75, ``model_utils.py:205``), image then text
(``qwen_2_5vl_server.py:55-58``), ``generate(max_new_tokens=1280)`` with the checkpoint's defaults (``qwen_2_5vl_server.py:82``)."""


def uses_openai_interface(model_name: str) -> bool:
    """Whether ``create_model`` (``model_utils.py:242-255``) gives ``model_name`` the ``OpenAIInterface`` (else ``LocalInterface``)."""
    name = "gpt-4o" if "gpt-4o" in model_name else model_name  # model_utils.py:242-243
    low = name.lower()
    return "gpt" in low or "openai" in low or "o1" in low or "o3" in low  # model_utils.py:250-253


def local_request(generation_config: dict | None) -> ChatRequest:
    """``LocalInterface``'s request over an OpenAI-compatible server: image first, JPEG q75, 1280 tokens, the checkpoint's sampling or greedy."""
    temperature, sampling = generate_defaults(generation_config)
    return ChatRequest(max_tokens=1280, temperature=temperature, text_first=False, image_encoding="jpeg:75", sampling=sampling)


def thinker_request(model_name: str, transport: str, generation_config: dict | None = None) -> tuple[str, ChatRequest]:
    """``(interface, request)``: how the official code asks a thinker called ``model_name`` (module docstring).

    Args:
      model_name: the VLM's name (the served model, or the in-process checkpoint).
      transport: ``"http"`` (an OpenAI-compatible server) or ``"in-process"``.
      generation_config: the checkpoint's ``generation_config.json`` when known (HTTP, ``LocalInterface``).
    """
    if transport == "in-process":
        return "LocalInterface", IN_PROCESS_REQUEST  # a model loaded here is qwen_2_5vl_server.py's
    if uses_openai_interface(model_name or ""):
        return "OpenAIInterface", OPENAI_REQUEST
    return "LocalInterface", local_request(generation_config)


def thinker_choice(model_name: str, transport: str, generation_config: dict | None = None) -> dict:
    """The thinker's interface and request as recorded in a trace and a run's identity (JSON-friendly)."""
    interface, request = thinker_request(model_name, transport, generation_config)
    return dict(interface=interface, model=model_name, transport=transport, generation_config_known=generation_config is not None,
                **request.to_dict())


def thinker_template() -> str:
    """``system_prompts/thinker-base.md`` at 0f6af78, byte for byte."""
    return resources.files("pap_agent").joinpath("prompt_texts", PROMPT_FILE).read_text(encoding="utf-8")


def parse_thinker(text: str, width: int, height: int) -> tuple[str, Failure | None]:
    """``object_part`` of a thinker answer, read as ``extract_json`` + ``post_process`` read it; or the failure.

    The statements of ``agent_utils.py:13-54`` run in order, so an answer fails
    exactly where the official code raises.
    """
    if not text or not text.strip():
        return "", Failure(FailureKind.NO_ANSWER, "answer", "the VLM answered with empty text")
    match = re.search(r"\{.*\}", text.split("### Output\n")[-1], re.DOTALL)
    if not match:
        return "", Failure(FailureKind.UNPARSEABLE, "answer", "no JSON object after '### Output' (the official post_process then raises: no mask)")
    try:
        data = json.loads(match.group(0))
        data["raw_response"] = text
    except Exception as e:  # noqa: BLE001
        return "", Failure(FailureKind.UNPARSEABLE, "answer", f"json.loads fails ({type(e).__name__}: {e}); the official extract_json then raises: no mask")
    if "object_part" not in data:
        return "", Failure(FailureKind.NO_OBJECT, "answer", "the JSON has no object_part (the official post_process raises KeyError: no mask)")
    try:
        bboxes = [data["part_bbox"]]
        points = data["key_points"]
        if isinstance(points[0][0], float):
            points = [[int(p[0] * width), int(p[1] * height)] for p in points]
        if isinstance(bboxes[0][0], float):
            bboxes = [[int(b[0] * width), int(b[1] * height), int(b[2] * width), int(b[3] * height)] for b in bboxes]
    except Exception as e:  # noqa: BLE001
        return "", Failure(FailureKind.UNPARSEABLE, "answer", f"part_bbox / key_points do not read as the official post_process reads them ({type(e).__name__}: {e}): no mask")
    return str(data["object_part"]), None


def first_category(det: Detections) -> tuple[np.ndarray | None, np.ndarray | None]:
    """Boxes and points of the first category each answer named (``predictions[key_list[0]]``, ``agent.py:44-61``).

    The first category is the answer's first key even when it holds no box or
    point (then an empty array); an answer naming no category gives None
    (``key_list[0]`` raises, the official ``except`` sets None, ``agent.py:51-52,62-63``).
    """
    boxes = det.boxes[[i for i, n in enumerate(det.box_names) if n == det.box_categories[0]]] if det.box_categories else None
    points = det.points[[i for i, n in enumerate(det.point_names) if n == det.point_categories[0]]] if det.point_categories else None
    return boxes, points


def spotter_prompts(boxes: np.ndarray, points: np.ndarray) -> list[Prompt]:
    """``spotter_segmentation``'s pairing (``agent.py:95-110``): zipped when the counts agree, else each point alone."""
    if len(points) and len(boxes) == len(points):
        return [Prompt(ordered_box(b), p[None]) for b, p in zip(boxes, points)]
    return [Prompt(points=p[None]) for p in points]


@dataclasses.dataclass(frozen=True)
class A4AgentMethod:
    """A4-Agent's thinker (a VLM) and spotter (Rex-Omni + SAM-2) on the ERP resized to ``size`` (module docstring)."""

    name: str = "a4-agent"
    size: tuple[int, int] = (2000, 1000)
    resample: str = "lanczos"
    needs: tuple[str, ...] = ("vlm", "detector", "segmenter")
    segmenter: str = "sam2:facebook/sam2.1-hiera-large"  # agent.py:200, the default --segmenter
    segmenter_dtype: str = "bfloat16"  # torch.autocast(device.type, dtype=torch.bfloat16), agent.py:85; the default --segmenter-dtype

    def prompt(self, task: str) -> str:
        """The thinker prompt: the template with ``TASK`` replaced (``agent.py:254``)."""
        return thinker_template().replace("TASK", task)

    def identity(self) -> dict:
        """The method's name and every constant that decides its results."""
        return dict(name=self.name, size=f"{self.size[0]}x{self.size[1]}", resize=f"PIL {self.resample}", template=thinker_template(),
                    requests=dict(openai=OPENAI_REQUEST.to_dict(), local="1280 tokens, image first, JPEG q75, the checkpoint's sampling (else greedy)", in_process=IN_PROCESS_REQUEST.to_dict()),
                    spotter="Rex-Omni detect + point of object_part, first category (key_list[0]); SAM-2 zip or points only, 3 masks, argmax, OR",
                    segmenter_dtype=self.segmenter_dtype)

    def predict(self, image, task: str, config=None, *, vlm, detector, segmenter) -> MethodPrediction:
        """Thinker, then spotter, on the ERP resized to ``size``; the mask nearest-resized onto the ERP."""
        src, sent = send_image(image, self.size, self.resample)
        erp_hw = src.shape
        out = MethodPrediction(np.zeros(erp_hw, bool), task, self.name, self.size, prompt=self.prompt(task))
        announce_whole([vlm, detector, segmenter], sent.shape[:2], erp_hw)
        if hasattr(vlm, "with_request"):  # scripted answers and oracles are used as they are
            out.request = thinker_choice(getattr(vlm, "model_name", ""), getattr(vlm, "transport", "http"), getattr(vlm, "generation_config", None))
            vlm = vlm.with_request(thinker_request(out.request["model"], out.request["transport"], getattr(vlm, "generation_config", None))[1])
        try:
            out.answer = vlm.chat(sent, out.prompt)
        except Exception as e:  # noqa: BLE001 - a backend error, recorded
            out.failure = backend_failure("answer", e)
            out.errors = (out.failure,)
            return out
        out.object_name, out.failure = parse_thinker(out.answer, sent.shape[1], sent.shape[0])
        if out.failure is not None:
            return out
        try:
            det = detector.detect(sent, out.object_name)
        except Exception as e:  # noqa: BLE001
            out.failure = backend_failure("detection", e)
            out.errors = (out.failure,)
            return out
        out.detections = det.to_dict()
        boxes, points = first_category(det)
        if boxes is None or points is None:
            out.failure = Failure(FailureKind.NOTHING_DETECTED, "detection", f"Rex-Omni named no category in its {'box' if boxes is None else 'point'} answer for {out.object_name!r}: the official spotter returns no mask (agent.py:51-52,62-68)")
            return out
        if not len(points):
            out.failure = Failure(FailureKind.NOTHING_DETECTED, "detection", f"Rex-Omni gave {len(boxes)} box(es) and no point for {out.object_name!r}: the official spotter has no prompt, an empty mask (agent.py:95-109)")
            return out
        return segment_onto_erp(out, segmenter, sent, spotter_prompts(boxes, points), erp_hw)


METHOD = A4AgentMethod()
