"""Grounding DINO open-vocabulary detector (transformers ``GroundingDinoForObjectDetection``)."""

from __future__ import annotations

import cv2
import numpy as np

from .base import Detections
from .hf_common import IMAGENET_MEAN, IMAGENET_STD, load_model, normalize, to_tensor


class GroundingDinoDetector:
    """Boxes for a text query; a box's score is its best sigmoid over the query's tokens.

    Args:
      shortest_side, longest_side: the resize rule of Grounding DINO (800, 1333).
    """

    def __init__(self, name_or_path: str, device: str | None = None, dtype: str | None = None, shortest_side: int = 800, longest_side: int = 1333):
        from transformers import AutoTokenizer, GroundingDinoForObjectDetection

        self.model = load_model(GroundingDinoForObjectDetection, name_or_path, device, dtype)
        self.tokenizer = AutoTokenizer.from_pretrained(name_or_path)
        self.shortest_side, self.longest_side = shortest_side, longest_side

    def detect(self, image: np.ndarray, query: str) -> Detections:
        import torch

        h, w = image.shape[:2]
        scale = min(self.shortest_side / min(h, w), self.longest_side / max(h, w))
        rw, rh = max(1, round(w * scale)), max(1, round(h * scale))
        x = normalize(cv2.resize(image, (rw, rh), interpolation=cv2.INTER_LINEAR), IMAGENET_MEAN, IMAGENET_STD)
        text = query.strip().lower()
        text = text if text.endswith(".") else text + "."
        max_len = self.model.config.max_text_len
        tok = self.tokenizer([text], return_tensors="pt", truncation=True, max_length=max_len)
        dev = next(self.model.parameters()).device
        ids = tok["input_ids"].to(dev)
        mask = tok["attention_mask"].to(dev)
        types = tok.get("token_type_ids", torch.zeros_like(tok["input_ids"])).to(dev)
        with torch.no_grad():
            out = self.model(pixel_values=to_tensor(x, self.model), input_ids=ids, attention_mask=mask, token_type_ids=types, pixel_mask=torch.ones((1, rh, rw), dtype=torch.long, device=dev))
        logits = torch.sigmoid(out.logits[0]).float().cpu().numpy()  # (queries, max_text_len)
        special = set(self.tokenizer.all_special_ids) | {self.tokenizer.convert_tokens_to_ids(".")}
        valid = [i for i, t in enumerate(ids[0].tolist()) if t not in special and i < logits.shape[1]]
        scores = logits[:, valid].max(axis=1) if valid else np.zeros(len(logits), np.float32)
        cxcywh = out.pred_boxes[0].float().cpu().numpy() * [w, h, w, h]
        boxes = np.clip(np.concatenate([cxcywh[:, :2] - cxcywh[:, 2:] / 2, cxcywh[:, :2] + cxcywh[:, 2:] / 2], axis=1), 0, [w, h, w, h])
        order = np.argsort(-scores)
        return Detections(boxes=boxes[order], scores=scores[order], query=query)
