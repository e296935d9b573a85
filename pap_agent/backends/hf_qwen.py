"""In-process Qwen-VL models via transformers: Qwen3-VL / Qwen2.5-VL as the VLM, Rex-Omni as the detector.

The image is patchified here (the transformers image processors for these
models need torchvision, which does not install beside the CPU torch).
"""

from __future__ import annotations

import math

import cv2
import numpy as np

from .base import Detections
from .hf_common import CLIP_MEAN, CLIP_STD, load_model, normalize
from .rex_omni import combine, detect_prompt, parse_rex_omni


def smart_resize(height: int, width: int, factor: int, min_pixels: int, max_pixels: int) -> tuple[int, int]:
    """Qwen-VL's resize rule: sides multiples of ``factor``, area within [min_pixels, max_pixels], aspect kept."""
    h = max(factor, round(height / factor) * factor)
    w = max(factor, round(width / factor) * factor)
    if h * w > max_pixels:
        beta = math.sqrt(height * width / max_pixels)
        h = max(factor, math.floor(height / beta / factor) * factor)
        w = max(factor, math.floor(width / beta / factor) * factor)
    elif h * w < min_pixels:
        beta = math.sqrt(min_pixels / (height * width))
        h = math.ceil(height * beta / factor) * factor
        w = math.ceil(width * beta / factor) * factor
    return h, w


def patchify(image: np.ndarray, patch: int, merge: int, temporal: int, min_pixels: int, max_pixels: int):
    """Qwen-VL ``pixel_values`` ``(t*h*w, C*temporal*patch*patch)`` and ``image_grid_thw`` ``(1, 3)``."""
    rh, rw = smart_resize(image.shape[0], image.shape[1], patch * merge, min_pixels, max_pixels)
    x = normalize(cv2.resize(image, (rw, rh), interpolation=cv2.INTER_CUBIC), CLIP_MEAN, CLIP_STD)  # (C, H, W)
    frames = np.repeat(x[None], temporal, axis=0)  # a still image fills the temporal patch
    c = x.shape[0]
    gh, gw = rh // patch, rw // patch
    p = frames.reshape(1, temporal, c, gh // merge, merge, patch, gw // merge, merge, patch)
    p = p.transpose(0, 3, 6, 4, 7, 2, 1, 5, 8)
    return p.reshape(gh * gw, c * temporal * patch * patch), np.array([[1, gh, gw]], np.int64)


class QwenVL:
    """A Qwen3-VL or Qwen2.5-VL model answering one image and prompt (greedy decoding)."""

    def __init__(self, name_or_path: str, device: str | None = None, dtype: str | None = None, *, max_new_tokens: int = 1024, min_pixels: int = 256 * 28 * 28, max_pixels: int = 1280 * 28 * 28, skip_special_tokens: bool = True):
        from transformers import AutoConfig, AutoTokenizer

        cfg = AutoConfig.from_pretrained(name_or_path)
        if cfg.model_type == "qwen3_vl":
            from transformers import Qwen3VLForConditionalGeneration as cls
        elif cfg.model_type == "qwen2_5_vl":
            from transformers import Qwen2_5_VLForConditionalGeneration as cls
        else:
            raise ValueError(f"{name_or_path} is a {cfg.model_type!r} model, not Qwen3-VL or Qwen2.5-VL")
        self.model = load_model(cls, name_or_path, device, dtype)
        self.tokenizer = AutoTokenizer.from_pretrained(name_or_path)
        vc = self.model.config.vision_config
        self.patch, self.merge, self.temporal = vc.patch_size, vc.spatial_merge_size, vc.temporal_patch_size
        self.max_new_tokens = max_new_tokens
        self.min_pixels, self.max_pixels = min_pixels, max_pixels
        self.skip_special_tokens = skip_special_tokens

    def _prompt(self, n_image_tokens: int, prompt: str, system: str | None) -> str:
        sys_part = f"<|im_start|>system\n{system}<|im_end|>\n" if system else ""
        image = "<|vision_start|>" + "<|image_pad|>" * n_image_tokens + "<|vision_end|>"
        return f"{sys_part}<|im_start|>user\n{image}{prompt}<|im_end|>\n<|im_start|>assistant\n"

    def chat(self, image: np.ndarray, prompt: str, *, system: str | None = None) -> str:
        import torch

        pixels, grid = patchify(image[..., :3], self.patch, self.merge, self.temporal, self.min_pixels, self.max_pixels)
        n_tokens = int(grid.prod()) // (self.merge**2)
        enc = self.tokenizer(self._prompt(n_tokens, prompt, system), return_tensors="pt", add_special_tokens=False)
        p = next(self.model.parameters())
        with torch.no_grad():
            out = self.model.generate(
                input_ids=enc["input_ids"].to(p.device),
                attention_mask=enc["attention_mask"].to(p.device),
                pixel_values=torch.from_numpy(pixels).to(p.device, p.dtype),
                image_grid_thw=torch.from_numpy(grid).to(p.device),
                max_new_tokens=self.max_new_tokens,
                do_sample=False,
            )
        new = out[0, enc["input_ids"].shape[1] :]
        return self.tokenizer.decode(new, skip_special_tokens=self.skip_special_tokens)


class RexOmniDetector:
    """Rex-Omni (a Qwen2.5-VL fine-tune) in process: box and point queries, parsed from its tokens."""

    def __init__(self, name_or_path: str = "IDEA-Research/Rex-Omni", device: str | None = None, dtype: str | None = None, *, points: bool = True, **kwargs):
        self.vlm = QwenVL(name_or_path, device, dtype, skip_special_tokens=False, **kwargs)
        self.points = points

    def detect(self, image: np.ndarray, query: str) -> Detections:
        h, w = image.shape[:2]
        boxes = parse_rex_omni(self.vlm.chat(image, detect_prompt(query, "box")), w, h)
        pts = parse_rex_omni(self.vlm.chat(image, detect_prompt(query, "point")), w, h) if self.points else Detections()
        return combine(query, boxes, pts)
