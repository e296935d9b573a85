"""Shared pieces of the in-process transformers backends.

The image preprocessing is done here with numpy/OpenCV, not with the
transformers processors: several of those need torchvision, which cannot be
installed beside the CPU torch this project tests with.
"""

from __future__ import annotations

import numpy as np

IMAGENET_MEAN = np.array([0.485, 0.456, 0.406], np.float32)
IMAGENET_STD = np.array([0.229, 0.224, 0.225], np.float32)
CLIP_MEAN = np.array([0.48145466, 0.4578275, 0.40821073], np.float32)
CLIP_STD = np.array([0.26862954, 0.26130258, 0.27577711], np.float32)


def torch_device(device: str | None) -> str:
    """``device`` or the best available: cuda, then mps, then cpu."""
    import torch

    if device:
        return device
    if torch.cuda.is_available():
        return "cuda"
    if getattr(torch.backends, "mps", None) is not None and torch.backends.mps.is_available():
        return "mps"
    return "cpu"


def load_model(cls, name_or_path: str, device: str | None, dtype: str | None = None):
    """``cls.from_pretrained`` (local folder or hub id) moved to ``device`` in eval mode."""
    import torch

    kwargs = {}
    if dtype:
        kwargs["dtype"] = getattr(torch, dtype)
    model = cls.from_pretrained(name_or_path, **kwargs)
    return model.to(torch_device(device)).eval()


def normalize(image: np.ndarray, mean: np.ndarray, std: np.ndarray) -> np.ndarray:
    """uint8 ``(h, w, 3)`` to float ``(3, h, w)``, scaled to [0, 1] then standardised."""
    x = (image.astype(np.float32) / 255.0 - mean) / std
    return np.ascontiguousarray(x.transpose(2, 0, 1))


def to_tensor(array: np.ndarray, model):
    """A batch-of-one float tensor on the model's device and dtype."""
    import torch

    p = next(model.parameters())
    return torch.from_numpy(np.asarray(array)[None]).to(device=p.device, dtype=p.dtype)
