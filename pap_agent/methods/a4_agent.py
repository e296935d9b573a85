"""A4-Agent (the thinker + spotter path without the dreamer), on the ERP resized to 2000x1000 as the paper runs it.

Transcribed from ``mausam48/A4-Agent`` at ``0f6af78`` (commits by the author;
``EnVision-Research/A4-Agent`` holds little): ``inference/agent.py`` ("agent.py"),
``utils/agent_utils.py``, ``utils/model_utils.py``, ``system_prompts/thinker-base.md``.

- image: the ERP resized to 2000x1000 (paper, appendix). The filter is not stated; PIL LANCZOS,
  the PAP authors' own resize to 2000x1000 (EnVision-Research/PAP ``run.py:654``), is used;
- thinker prompt: ``thinker-base.md`` byte for byte with ``TASK`` replaced by the question
  (``agent.py:254``; ``prompt_texts/a4_agent_thinker_base.md``);
- thinker request over an OpenAI-compatible server (``OpenAIInterface``, ``model_utils.py:137-177``):
  one user turn, the text *then* the image as a PNG data URL (``model_utils.py:150-163``),
  ``temperature=0.7``, ``max_tokens=8192`` (the ``BaseModelInterface`` defaults, ``model_utils.py:61``,
  never overridden by ``generate_response``, ``model_utils.py:257-294``). In process (``LocalInterface``
  to ``inference/qwen_2_5vl_server.py``): the image as a JPEG at PIL's default quality
  (``model_utils.py:205``), the image then the text (``qwen_2_5vl_server.py:55-58``),
  ``max_new_tokens=1280`` and the checkpoint's own generation defaults (``qwen_2_5vl_server.py:82``);
- parser (``agent_utils.py:5-56``): the text after the last ``### Output\\n``, greedy ``\\{.*\\}``
  (DOTALL), ``json.loads``, then ``object_part``, ``[part_bbox]``, ``key_points`` and their first
  elements read. Anything failing there raises in the official code (no mask for the sample): here a
  typed failure (``no_answer``, ``unparseable``, ``no_object`` for a missing ``object_part``). Only
  ``object_part`` is used further (``agent.py:308-313``);
- spotter: Rex-Omni detection then pointing of ``[object_part]`` on the same image
  (``agent.py:36-72``), each keeping only the first category of the answer (``key_list[0]``);
  no box or no point: no mask (``agent.py:66-68,78-80``);
- SAM-2 (``facebook/sam2.1-hiera-large``, ``agent.py:200``) under bf16 autocast: box ``i`` with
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
from ..failures import Failure, FailureKind, backend_failure
from .base import MethodPrediction, announce_whole, ordered_box, segment_onto_erp, send_image, with_request

PROMPT_FILE = "a4_agent_thinker_base.md"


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


def first_category(det: Detections) -> tuple[np.ndarray, np.ndarray]:
    """Boxes and points of the first category Rex-Omni named (``predictions[key_list[0]]``, ``agent.py:44-61``)."""
    boxes = det.boxes[[i for i, n in enumerate(det.box_names) if n == det.box_names[0]]] if len(det.boxes) else det.boxes
    points = det.points[[i for i, n in enumerate(det.point_names) if n == det.point_names[0]]] if len(det.points) else det.points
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
    requests: tuple[tuple[str, ChatRequest], ...] = (
        ("http", ChatRequest(max_tokens=8192, temperature=0.7, text_first=True, image_encoding="png")),
        ("in-process", ChatRequest(max_tokens=1280, temperature=None, text_first=False, image_encoding="jpeg:75")),
    )
    needs: tuple[str, ...] = ("vlm", "detector", "segmenter")
    segmenter: str = "sam2:facebook/sam2.1-hiera-large"  # agent.py:200, the default --segmenter

    def prompt(self, task: str) -> str:
        """The thinker prompt: the template with ``TASK`` replaced (``agent.py:254``)."""
        return thinker_template().replace("TASK", task)

    def identity(self) -> dict:
        """The method's name and every constant that decides its results."""
        return dict(name=self.name, size=f"{self.size[0]}x{self.size[1]}", resize=f"PIL {self.resample}", template=thinker_template(),
                    requests={k: dataclasses.asdict(v) for k, v in self.requests}, spotter="Rex-Omni detect + point of object_part, first category; SAM-2 zip or points only, 3 masks, argmax, OR")

    def predict(self, image, task: str, config=None, *, vlm, detector, segmenter) -> MethodPrediction:
        """Thinker, then spotter, on the ERP resized to ``size``; the mask nearest-resized onto the ERP."""
        src, sent = send_image(image, self.size, self.resample)
        erp_hw = src.shape
        out = MethodPrediction(np.zeros(erp_hw, bool), task, self.name, self.size, prompt=self.prompt(task))
        announce_whole([vlm, detector, segmenter], sent.shape[:2], erp_hw)
        try:
            out.answer = with_request(vlm, dict(self.requests)).chat(sent, out.prompt)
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
        if not len(boxes) or not len(points):
            out.failure = Failure(FailureKind.NOTHING_DETECTED, "detection", f"Rex-Omni gave {len(boxes)} box(es) and {len(points)} point(s) for {out.object_name!r}; the official spotter needs both (agent.py:66-68)")
            return out
        return segment_onto_erp(out, segmenter, sent, spotter_prompts(boxes, points), erp_hw)


METHOD = A4AgentMethod()
