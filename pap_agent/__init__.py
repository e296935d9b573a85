"""pap_agent: the PAP panoramic affordance pipeline on top of panogeo.

``predict(image, task, config, vlm=..., detector=..., segmenter=...)`` runs
Recursive Visual Routing, Adaptive Gaze, Cascaded Grounding and
back-projection; every bit of geometry is panogeo's.
"""

from .config import PRESETS, PapConfig, get_preset
from .pipeline import Prediction, predict, save_prediction

__all__ = ["PRESETS", "PapConfig", "Prediction", "get_preset", "predict", "save_prediction"]
