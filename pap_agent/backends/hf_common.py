"""Shared pieces of the in-process transformers backends: loading, devices, precision, checkpoint files.

Every backend feeds its model what the model's reference processor would:
transformers' PIL-backed image processors (``*ImageProcessorPil``, no
torchvision needed) configured from the checkpoint's own
``preprocessor_config.json``, so a hub checkpoint brings its own settings.
Only SAM-2's processor needs torchvision; `hf_sam` reproduces it.

Precision: ``dtype=None`` loads the weights in what the model card recommends on a
CUDA GPU (``gpu_dtype``) and float32 elsewhere; pass ``"float32"`` to load them in
full precision. SAM and SAM-2 load in float32 either way; the precision their call
computes in is an autocast of its own (`hf_sam.SEGMENTER_DTYPES`). ``device="auto"`` spreads a model that does not fit one device over
all of them (``device_map="auto"``, needs ``accelerate``).
"""

from __future__ import annotations

import contextlib
import json

import numpy as np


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


def resolve_dtype(dtype: str | None, device: str, gpu_dtype: str | None = None):
    """The torch dtype to load weights in: ``dtype`` by name, else ``gpu_dtype`` on CUDA, else None (float32).

    ``device="auto"`` counts as CUDA when a CUDA GPU is present.
    """
    import torch

    on_gpu = device.startswith("cuda") or (device == "auto" and torch.cuda.is_available())
    name = dtype or (gpu_dtype if on_gpu else None)
    if name is None:
        return None
    value = getattr(torch, str(name), None)
    if not isinstance(value, torch.dtype):
        raise ValueError(f"dtype must be a torch dtype name such as 'bfloat16' or 'float32', got {name!r}")
    return value


def load_model(cls, name_or_path: str, device: str | None, dtype: str | None = None, *, gpu_dtype: str | None = None):
    """``cls.from_pretrained`` (local folder or hub id) on ``device`` in eval mode.

    ``device="auto"`` loads with ``device_map="auto"`` (several GPUs, or GPU + CPU).
    """
    dev = torch_device(device)
    kwargs = {}
    torch_dtype = resolve_dtype(dtype, dev, gpu_dtype)
    if torch_dtype is not None:
        kwargs["dtype"] = torch_dtype
    if dev == "auto":
        model = cls.from_pretrained(name_or_path, device_map="auto", **kwargs)
    else:
        model = cls.from_pretrained(name_or_path, **kwargs).to(dev)
    return model.eval()


def model_device_dtype(model):
    """``(device, dtype)`` of the model's first parameter (where its inputs go)."""
    p = next(model.parameters())
    return p.device, p.dtype


def to_model(batch: dict, model) -> dict:
    """Tensors of ``batch`` moved to the model's input device; floating ones cast to its dtype."""
    import torch

    device, dtype = model_device_dtype(model)
    out = {}
    for k, v in batch.items():
        if isinstance(v, np.ndarray):
            v = torch.from_numpy(v)
        if isinstance(v, torch.Tensor):
            v = v.to(device=device, dtype=dtype) if v.is_floating_point() else v.to(device)
        out[k] = v
    return out


def inference(model, autocast_dtype: str | None = None, devices: tuple[str, ...] = ("cuda",)):
    """``torch.inference_mode()``, plus autocast to ``autocast_dtype`` when given and the model is on one of ``devices`` (device types)."""
    import torch

    stack = contextlib.ExitStack()
    stack.enter_context(torch.inference_mode())
    device, _ = model_device_dtype(model)
    if autocast_dtype and device.type in devices:
        stack.enter_context(torch.autocast(device.type, dtype=getattr(torch, autocast_dtype)))
    return stack


def checkpoint_file(name_or_path: str, filename: str) -> str | None:
    """Local path of ``filename`` in a checkpoint folder or hub repo, or None when it has none."""
    from transformers.utils import cached_file

    try:
        return cached_file(name_or_path, filename, _raise_exceptions_for_missing_entries=False, _raise_exceptions_for_connection_errors=False)
    except OSError:
        return None


def checkpoint_json(name_or_path: str, filename: str) -> dict:
    """A JSON file of the checkpoint; ValueError naming the checkpoint when it is missing."""
    path = checkpoint_file(name_or_path, filename)
    if path is None:
        raise ValueError(f"{name_or_path} has no {filename}; the backend configures its preprocessing from it")
    with open(path, encoding="utf-8") as f:
        return json.load(f)


def pil_image_processor(cls, name_or_path: str, **overrides):
    """A transformers ``*ImageProcessorPil`` from the checkpoint's ``preprocessor_config.json`` (+ overrides)."""
    checkpoint_json(name_or_path, "preprocessor_config.json")  # clear error when absent
    return cls.from_pretrained(name_or_path, **overrides)


def rgb_images(images) -> list[np.ndarray]:
    """``(h, w, 3)`` uint8 RGB arrays, C-contiguous and writable; ValueError naming the bad argument otherwise.

    A read-only input (a memory-mapped file, a JAX array's numpy view) is
    copied: ``torch.from_numpy`` warns on, and must not write through, memory
    it cannot write.
    """
    out = []
    for i, im in enumerate(images):
        a = np.asarray(im)
        if a.ndim != 3 or a.shape[2] < 3 or a.dtype != np.uint8:
            raise ValueError(f"image {i} must be (h, w, 3) uint8 RGB, got shape {a.shape} dtype {a.dtype}")
        out.append(np.require(a[..., :3], requirements=("C", "W")))
    return out

