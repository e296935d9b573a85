"""SAM and SAM-2 segmenters (transformers ``SamModel`` / ``Sam2Model``), prompted by boxes and points."""

from __future__ import annotations

import cv2
import numpy as np

from .hf_common import IMAGENET_MEAN, IMAGENET_STD, load_model, normalize, to_tensor


def _multimask(prompt, policy: str) -> bool:
    """Whether to ask for three candidate masks (see :data:`~pap_agent.backends.base.MultimaskPolicy`)."""
    return policy == "best" or (policy == "auto" and prompt.lone_point())


def _best_mask(pred_masks, iou_scores) -> np.ndarray:
    """The highest-IoU-score mask of a single prompt: ``(hm, wm)`` float logits."""
    m = pred_masks[0, 0].float().cpu().numpy()  # (k, hm, wm)
    s = iou_scores[0, 0].float().cpu().numpy()  # (k,)
    return m[int(s.argmax())]


class _SamBase:
    model_class = ""  # the transformers class name

    def __init__(self, name_or_path: str, device: str | None = None, dtype: str | None = None):
        import transformers

        self.model = load_model(getattr(transformers, self.model_class), name_or_path, device, dtype)

    @property
    def size(self) -> int:
        s = self.model.config.vision_config.image_size if hasattr(self.model.config.vision_config, "image_size") else self.model.config.vision_config.backbone_config.image_size
        return int(s[0] if isinstance(s, (list, tuple)) else s)

    def _run(self, pixel_values, prompts, scale_xy, multimask: str) -> list[np.ndarray]:
        import torch

        p = next(self.model.parameters())
        sx, sy = scale_xy
        out_masks = []
        for pr in prompts:
            kwargs = {}
            if pr.box is not None:
                b = pr.box * np.array([sx, sy, sx, sy], np.float32)
                kwargs["input_boxes"] = torch.from_numpy(b[None, None]).to(p.device, p.dtype)
            if len(pr.points):
                q = pr.points * np.array([sx, sy], np.float32)
                kwargs["input_points"] = torch.from_numpy(q[None, None]).to(p.device, p.dtype)
                kwargs["input_labels"] = torch.from_numpy(pr.labels[None, None]).to(p.device)
            with torch.no_grad():
                out = self.model(pixel_values=pixel_values, multimask_output=_multimask(pr, multimask), **kwargs)
            out_masks.append(_best_mask(out.pred_masks, out.iou_scores))
        return out_masks


class SamSegmenter(_SamBase):
    """SAM (``SamModel``): longest side resized to the model size, padded square, ImageNet-normalised."""

    model_class = "SamModel"

    def segment(self, image: np.ndarray, prompts, *, multimask: str = "auto") -> np.ndarray:
        h, w = image.shape[:2]
        s = self.size
        scale = s / max(h, w)
        rh, rw = max(1, round(h * scale)), max(1, round(w * scale))
        x = np.zeros((s, s, 3), np.float32)
        x[:rh, :rw] = normalize(cv2.resize(image, (rw, rh), interpolation=cv2.INTER_LINEAR), IMAGENET_MEAN, IMAGENET_STD).transpose(1, 2, 0)
        low = self._run(to_tensor(x.transpose(2, 0, 1), self.model), prompts, (scale, scale), multimask)
        out = []
        for m in low:
            full = cv2.resize(m, (s, s), interpolation=cv2.INTER_LINEAR)[:rh, :rw]
            out.append(cv2.resize(full, (w, h), interpolation=cv2.INTER_LINEAR) > 0)
        return np.stack(out) if out else np.zeros((0, h, w), bool)


class Sam2Segmenter(_SamBase):
    """SAM-2 (``Sam2Model``): resized to the model's square size, ImageNet-normalised."""

    model_class = "Sam2Model"

    def segment(self, image: np.ndarray, prompts, *, multimask: str = "auto") -> np.ndarray:
        h, w = image.shape[:2]
        s = self.size
        x = normalize(cv2.resize(image, (s, s), interpolation=cv2.INTER_LINEAR), IMAGENET_MEAN, IMAGENET_STD)
        low = self._run(to_tensor(x, self.model), prompts, (s / w, s / h), multimask)
        return np.stack([cv2.resize(m, (w, h), interpolation=cv2.INTER_LINEAR) > 0 for m in low]) if low else np.zeros((0, h, w), bool)
