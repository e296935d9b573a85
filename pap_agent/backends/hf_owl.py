"""OWLv2 open-vocabulary detector (transformers ``Owlv2ForObjectDetection``)."""

from __future__ import annotations

import cv2
import numpy as np

from .base import Detections
from .hf_common import CLIP_MEAN, CLIP_STD, load_model, normalize, to_tensor


class Owlv2Detector:
    """Boxes for a text query; the image is padded square with grey, as OWLv2 was trained."""

    def __init__(self, name_or_path: str, device: str | None = None, dtype: str | None = None, max_text_length: int = 16):
        from transformers import AutoTokenizer, Owlv2ForObjectDetection

        self.model = load_model(Owlv2ForObjectDetection, name_or_path, device, dtype)
        self.tokenizer = AutoTokenizer.from_pretrained(name_or_path)
        self.max_text_length = max_text_length

    def detect(self, image: np.ndarray, query: str) -> Detections:
        import torch

        h, w = image.shape[:2]
        side = max(h, w)
        padded = np.full((side, side, 3), 127, np.uint8)  # OWLv2 pads with 0.5 grey
        padded[:h, :w] = image
        s = self.model.config.vision_config.image_size
        x = normalize(cv2.resize(padded, (s, s), interpolation=cv2.INTER_LINEAR), CLIP_MEAN, CLIP_STD)
        tok = self.tokenizer([query], padding="max_length", truncation=True, max_length=self.max_text_length, return_tensors="pt")
        dev = next(self.model.parameters()).device
        with torch.no_grad():
            out = self.model(input_ids=tok["input_ids"].to(dev), attention_mask=tok["attention_mask"].to(dev), pixel_values=to_tensor(x, self.model))
        scores = torch.sigmoid(out.logits[0, :, 0]).float().cpu().numpy()
        cxcywh = out.pred_boxes[0].float().cpu().numpy() * side
        boxes = np.concatenate([cxcywh[:, :2] - cxcywh[:, 2:] / 2, cxcywh[:, :2] + cxcywh[:, 2:] / 2], axis=1)
        boxes = np.clip(boxes, 0, [w, h, w, h])
        order = np.argsort(-scores)[:100]
        return Detections(boxes=boxes[order], scores=scores[order], query=query)
