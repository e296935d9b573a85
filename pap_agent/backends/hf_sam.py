"""SAM and SAM-2 segmenters (transformers ``SamModel`` / ``Sam2Model``), prompted by boxes and points."""

from __future__ import annotations

import cv2
import numpy as np

from .hf_common import IMAGENET_MEAN, IMAGENET_STD, load_model, normalize, to_tensor


def _prompts(boxes: np.ndarray, points: np.ndarray):
    """Box prompts (paired with a point when counts match), else one prompt per point."""
    boxes = np.asarray(boxes, np.float32).reshape(-1, 4)
    points = np.asarray(points, np.float32).reshape(-1, 2)
    if len(boxes):
        return boxes, (points[:, None, :] if len(points) == len(boxes) else None)
    if len(points):
        return None, points[:, None, :]
    raise ValueError("the segmenter needs at least one box or point")


def _best_masks(pred_masks, iou_scores) -> np.ndarray:
    """The highest-IoU-score mask of each prompt: ``(n, hm, wm)`` float logits."""
    m = pred_masks[0].float().cpu().numpy()  # (n, k, hm, wm)
    s = iou_scores[0].float().cpu().numpy()  # (n, k)
    return m[np.arange(len(m)), s.argmax(-1)]


class _SamBase:
    model_class = ""  # the transformers class name

    def __init__(self, name_or_path: str, device: str | None = None, dtype: str | None = None):
        import transformers

        self.model = load_model(getattr(transformers, self.model_class), name_or_path, device, dtype)

    @property
    def size(self) -> int:
        s = self.model.config.vision_config.image_size if hasattr(self.model.config.vision_config, "image_size") else self.model.config.vision_config.backbone_config.image_size
        return int(s[0] if isinstance(s, (list, tuple)) else s)

    def _run(self, pixel_values, boxes, points, scale_xy):
        import torch

        p = next(self.model.parameters())
        kwargs = {}
        if boxes is not None:
            b = boxes.copy()
            b[:, [0, 2]] *= scale_xy[0]
            b[:, [1, 3]] *= scale_xy[1]
            kwargs["input_boxes"] = torch.from_numpy(b[None]).to(p.device, p.dtype)
        if points is not None:
            q = points.copy()
            q[..., 0] *= scale_xy[0]
            q[..., 1] *= scale_xy[1]
            kwargs["input_points"] = torch.from_numpy(q[None]).to(p.device, p.dtype)
            kwargs["input_labels"] = torch.ones(q.shape[:2], dtype=torch.long, device=p.device)[None]
        with torch.no_grad():
            out = self.model(pixel_values=pixel_values, multimask_output=True, **kwargs)
        return _best_masks(out.pred_masks, out.iou_scores)


class SamSegmenter(_SamBase):
    """SAM (``SamModel``): longest side resized to the model size, padded square, ImageNet-normalised."""

    model_class = "SamModel"

    def segment(self, image: np.ndarray, boxes: np.ndarray, points: np.ndarray) -> np.ndarray:
        h, w = image.shape[:2]
        s = self.size
        scale = s / max(h, w)
        rh, rw = max(1, round(h * scale)), max(1, round(w * scale))
        x = np.zeros((s, s, 3), np.float32)
        x[:rh, :rw] = normalize(cv2.resize(image, (rw, rh), interpolation=cv2.INTER_LINEAR), IMAGENET_MEAN, IMAGENET_STD).transpose(1, 2, 0)
        b, q = _prompts(boxes, points)
        low = self._run(to_tensor(x.transpose(2, 0, 1), self.model), b, q, (scale, scale))
        out = []
        for m in low:
            full = cv2.resize(m, (s, s), interpolation=cv2.INTER_LINEAR)[:rh, :rw]
            out.append(cv2.resize(full, (w, h), interpolation=cv2.INTER_LINEAR) > 0)
        return np.stack(out)


class Sam2Segmenter(_SamBase):
    """SAM-2 (``Sam2Model``): resized to the model's square size, ImageNet-normalised."""

    model_class = "Sam2Model"

    def segment(self, image: np.ndarray, boxes: np.ndarray, points: np.ndarray) -> np.ndarray:
        h, w = image.shape[:2]
        s = self.size
        x = normalize(cv2.resize(image, (s, s), interpolation=cv2.INTER_LINEAR), IMAGENET_MEAN, IMAGENET_STD)
        b, q = _prompts(boxes, points)
        low = self._run(to_tensor(x, self.model), b, q, (s / w, s / h))
        return np.stack([cv2.resize(m, (w, h), interpolation=cv2.INTER_LINEAR) > 0 for m in low])
