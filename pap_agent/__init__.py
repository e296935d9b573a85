"""pap_agent: the PAP panoramic affordance pipeline on top of panogeo.

``predict(image, task, config, vlm=..., detector=..., segmenter=...)`` runs
Recursive Visual Routing, Adaptive Gaze, Cascaded Grounding and
back-projection; every bit of geometry is panogeo's.
"""

from .config import PRESETS, PapConfig, get_preset

__all__ = ["PRESETS", "PapConfig", "Prediction", "get_preset", "predict", "save_prediction"]


def __getattr__(name: str):
    # The pipeline needs the 'agent' extra (OpenCV, Pillow): imported on first use, so that `pap`
    # can start without it and say which extra to install.
    if name in ("Prediction", "predict", "save_prediction"):
        from . import pipeline

        return getattr(pipeline, name)
    raise AttributeError(f"module 'pap_agent' has no attribute {name!r}")
