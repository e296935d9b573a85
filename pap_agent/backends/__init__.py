"""Model backends behind three small protocols (:mod:`pap_agent.backends.base`)."""

from .base import BackendError, Detections, Detector, Segmenter, VLM
from .oracle import OracleVLM
from .scripted import BoxSegmenter, ColorDetector, MaskOracleDetector, MaskOracleSegmenter, ScriptedVLM

__all__ = [
    "BackendError", "BoxSegmenter", "ColorDetector", "Detections", "Detector", "MaskOracleDetector",
    "MaskOracleSegmenter", "OracleVLM", "ScriptedVLM", "Segmenter", "VLM",
]
