"""Build backends from short spec strings (used by the CLI and the evaluation runner).

Specs: ``KIND`` or ``KIND:ARG``, where ARG is a local folder or hub id for the
transformers models. ``device`` / ``dtype`` follow `hf_common` (``device="auto"``
spreads a model over several GPUs; ``dtype=None`` is the model card's GPU precision).

- VLM: ``qwen:PATH`` (Qwen3-VL or Qwen2.5-VL in process); HTTP servers are built from URL flags.
- Detector: ``rex-omni:PATH``, ``owlv2:PATH``, ``grounding-dino:PATH``, ``rex-omni-http``, ``color:R,G,B``.
- Segmenter: ``sam2:PATH``, ``sam:PATH``, ``box``.
"""

from __future__ import annotations

DEFAULTS = {
    "qwen": "Qwen/Qwen3-VL-8B-Instruct",
    "rex-omni": "IDEA-Research/Rex-Omni",
    "owlv2": "google/owlv2-base-patch16-ensemble",
    "grounding-dino": "IDEA-Research/grounding-dino-base",
    "sam2": "facebook/sam2.1-hiera-large",
    "sam": "facebook/sam-vit-huge",
}


def _split(spec: str) -> tuple[str, str]:
    kind, _, arg = spec.partition(":")
    return kind.strip().lower(), arg.strip() or DEFAULTS.get(kind.strip().lower(), "")


def make_vlm(spec: str, device: str | None = None, dtype: str | None = None, image_encoding: str = "png"):
    """An in-process VLM from a spec (``qwen:PATH``); ``image_encoding`` is the round trip its images take."""
    kind, arg = _split(spec)
    if kind == "qwen":
        from .hf_qwen import QwenVL

        return QwenVL(arg, device, dtype, image_encoding=image_encoding)
    raise ValueError(f"unknown VLM spec {spec!r} (use qwen:PATH, or --vlm-base-url for a server)")


def make_detector(spec: str, device: str | None = None, dtype: str | None = None, http_client=None, image_encoding: str = "png"):
    """A detector from a spec; ``rex-omni-http`` needs ``http_client`` (an OpenAIChatClient).

    ``image_encoding`` is how Rex-Omni's images travel (HTTP) or the round trip they take (in process).
    """
    kind, arg = _split(spec)
    if kind == "color":
        from .scripted import ColorDetector

        try:
            return ColorDetector(int(c) for c in arg.split(","))
        except ValueError:
            raise ValueError(f"color detector needs R,G,B, got {arg!r}") from None
    if kind == "rex-omni-http":
        if http_client is None:
            raise ValueError("rex-omni-http needs a server (--detector-base-url or --vlm-base-url)")
        from .openai_chat import RexOmniHTTPDetector

        return RexOmniHTTPDetector(http_client, image_encoding=image_encoding)
    if kind == "rex-omni":
        from .hf_qwen import RexOmniDetector

        return RexOmniDetector(arg, device, dtype, image_encoding=image_encoding)
    if kind == "owlv2":
        from .hf_owl import Owlv2Detector

        return Owlv2Detector(arg, device, dtype)
    if kind == "grounding-dino":
        from .hf_gdino import GroundingDinoDetector

        return GroundingDinoDetector(arg, device, dtype)
    raise ValueError(f"unknown detector spec {spec!r}")


def make_segmenter(spec: str, device: str | None = None, dtype: str | None = None, precision: str = "auto"):
    """A segmenter from a spec (``sam2[:PATH]``, ``sam[:PATH]``, ``box``); ``precision`` is the SAM call's (``hf_sam.SEGMENTER_DTYPES``)."""
    kind, arg = _split(spec)
    if kind == "box":
        from .scripted import BoxSegmenter

        return BoxSegmenter()
    if kind == "sam2":
        from .hf_sam import Sam2Segmenter

        return Sam2Segmenter(arg, device, dtype, precision)
    if kind == "sam":
        from .hf_sam import SamSegmenter

        return SamSegmenter(arg, device, dtype, precision)
    raise ValueError(f"unknown segmenter spec {spec!r}")
