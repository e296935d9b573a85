"""Model backends behind three small protocols (`pap_agent.backends.base`)."""

from .base import BackendError, Detections, Detector, Segmenter, ViewAware, VLM
from .oracle import GroundTruthView, OracleVLM
from .scripted import BoxSegmenter, ColorDetector, ScriptedVLM

__all__ = [
    "BackendError", "BoxSegmenter", "GroundTruthView", "ViewAware", "ColorDetector", "Detections", "Detector", "OracleVLM", "ScriptedVLM", "Segmenter", "VLM",
]
