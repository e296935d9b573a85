"""SAM and SAM-2 segmenters (transformers ``SamModel`` / ``Sam2Model``), prompted by boxes and points.

Inputs are what the reference processors build. SAM: ``SamImageProcessorPil``
from the checkpoint (longest side to 1024, PIL bilinear, normalised, zero
padded to 1024²) and its ``post_process_masks``. SAM-2: ``Sam2ImageProcessor``
needs torchvision, so `Sam2ImageInputs` reproduces it (square resize
with torchvision's antialiased bilinear filter on the uint8 image, then
normalised) and `sam2_masks` its ``post_process_masks``.
Prompt coordinates are scaled to the resized image as ``SamProcessor`` /
``Sam2Processor`` scale them; prompts of one image with different numbers of
points are padded with points labelled -10 (the processors' pad value, which
the prompt encoder turns into zero embeddings).

All prompts of one image that share a kind (box or not, points or not, one or
three candidate masks) go through one prompt-encoder/mask-decoder call, and
``segment_batch`` runs the image encoder once for all images.
``segment_batch_scored`` also returns the decoder's predicted IoU of every mask
(the segmenter's own confidence, a quality signal of ``pap dataset pseudo``).
"""

from __future__ import annotations

from typing import Sequence

import numpy as np

from .base import MULTIMASK_POLICIES, Prompt
from .hf_common import checkpoint_json, inference, load_model, pil_image_processor, rgb_images, to_model

SEGMENTER_DTYPES: tuple[str, ...] = ("auto", "float32", "bfloat16", "float16")
"""The precisions a SAM / SAM-2 call can run in (``--segmenter-dtype``).

``"auto"``: the class's CUDA autocast (SAM-2: bf16, as the ``sam2`` README and the PAP authors
run it), float32 elsewhere. ``"float32"``: no autocast anywhere (VisionReasoner's
``generate_masks``). ``"bfloat16"`` / ``"float16"``: autocast to it on whatever device the model
is on, the CPU included (Affordance-R1 ``evaluation_aff_r1.py:192``, A4-Agent ``agent.py:85``).
The weights stay as loaded (``dtype``); only the computation is cast.
"""

POINT_PAD = -10
"""Label (and coordinate) of padding points, as ``SamProcessor`` / ``Sam2Processor`` pad."""


def wants_multimask(prompt: Prompt, policy: str) -> bool:
    """Whether to ask for three candidate masks (see `MultimaskPolicy`)."""
    return policy == "best" or (policy == "auto" and prompt.lone_point())


def prompt_groups(prompts: Sequence[Prompt], policy: str) -> dict[tuple[bool, bool, bool], list[int]]:
    """Indices of the prompts that can share one decoder call: ``{(has_box, has_points, multimask): [i, ...]}``."""
    if policy not in MULTIMASK_POLICIES:
        raise ValueError(f"multimask must be one of {list(MULTIMASK_POLICIES)}, got {policy!r}")
    groups: dict[tuple[bool, bool, bool], list[int]] = {}
    for i, p in enumerate(prompts):
        if not isinstance(p, Prompt):
            raise ValueError(f"prompts must be Prompt objects, got {type(p).__name__} at {i}")
        groups.setdefault((p.box is not None, len(p.points) > 0, wants_multimask(p, policy)), []).append(i)
    return groups


def prompt_arrays(prompts: Sequence[Prompt], sx: float, sy: float) -> dict[str, np.ndarray]:
    """One group's prompts as model inputs for one image, scaled by ``(sx, sy)``.

    Returns ``input_boxes`` ``(1, n, 4)`` float32 and/or ``input_points``
    ``(1, n, k, 2)`` float32 with ``input_labels`` ``(1, n, k)`` int64, padded
    to the longest prompt with `POINT_PAD`.
    """
    out = {}
    if prompts[0].box is not None:
        out["input_boxes"] = np.stack([p.box * np.float32([sx, sy, sx, sy]) for p in prompts])[None].astype(np.float32)
    k = max(len(p.points) for p in prompts)
    if k:
        pts = np.full((len(prompts), k, 2), POINT_PAD, np.float32)
        lab = np.full((len(prompts), k), POINT_PAD, np.int64)
        for j, p in enumerate(prompts):
            pts[j, : len(p.points)] = p.points * np.float32([sx, sy])
            lab[j, : len(p.points)] = p.labels
        out["input_points"], out["input_labels"] = pts[None], lab[None]
    return out


def best_of(pred_masks, iou_scores):
    """The highest-predicted-IoU candidate of each prompt: ``(n, 1, hm, wm)`` logits from ``(1, n, k, hm, wm)``, and its predicted IoU ``(n,)``."""
    import torch

    idx = iou_scores[0].float().argmax(-1)  # (n,)
    rows = torch.arange(len(idx))
    return pred_masks[0, rows, idx][:, None], iou_scores[0, rows, idx]


class _SamBase:
    """The shared loop: encode all images once, decode each image's prompt groups, upscale the chosen masks."""

    model_class = ""  # the transformers class name
    autocast: str | None = None  # CUDA autocast dtype under precision "auto" (the official inference code's)

    def __init__(self, name_or_path: str, device: str | None = None, dtype: str | None = None, precision: str = "auto"):
        import transformers

        if precision not in SEGMENTER_DTYPES:
            raise ValueError(f"precision must be one of {list(SEGMENTER_DTYPES)}, got {precision!r}")
        self.precision = precision
        self.model = load_model(getattr(transformers, self.model_class), name_or_path, device, dtype)

    def autocast_args(self) -> tuple[str | None, tuple[str, ...]]:
        """``(autocast dtype, device types it applies on)`` of `precision` (see `SEGMENTER_DTYPES`)."""
        if self.precision == "auto":
            return self.autocast, ("cuda",)
        if self.precision == "float32":
            return None, ()
        return self.precision, ("cuda", "cpu", "mps")

    def segment(self, image: np.ndarray, prompts: Sequence[Prompt], *, multimask: str = "auto") -> np.ndarray:
        """Masks ``(len(prompts), h, w)`` bool, one per prompt (see `pap_agent.backends.base`)."""
        return self.segment_batch([image], [prompts], multimask=multimask)[0]

    def segment_batch(self, images: Sequence[np.ndarray], prompts: Sequence[Sequence[Prompt]], *, multimask: str = "auto") -> list[np.ndarray]:
        """`segment` for several images; one image-encoder forward for all of them."""
        return [m for m, _ in self.segment_batch_scored(images, prompts, multimask=multimask)]

    def segment_batch_scored(self, images: Sequence[np.ndarray], prompts: Sequence[Sequence[Prompt]], *, multimask: str = "auto") -> list[tuple[np.ndarray, np.ndarray]]:
        """`segment_batch` with the mask decoder's predicted IoU of each mask: ``(masks, scores)`` per image, scores ``(len(prompts),)`` float32.

        The score is the decoder's ``iou_scores`` entry of the mask returned (the best of three
        candidates under multimask output, as the mask itself).
        """
        images = rgb_images(images)
        if len(prompts) != len(images):
            raise ValueError(f"{len(images)} images but {len(prompts)} prompt lists")
        groups = [prompt_groups(p, multimask) for p in prompts]
        out = [(np.zeros((len(p), *im.shape[:2]), bool), np.zeros(len(p), np.float32)) for im, p in zip(images, prompts, strict=True)]
        todo = [i for i, p in enumerate(prompts) if len(p)]
        if not todo:
            return out
        batch = self._preprocess([images[i] for i in todo])
        with inference(self.model, *self.autocast_args()):
            embeddings = self.model.get_image_embeddings(to_model({"pixel_values": batch.pop("pixel_values")}, self.model)["pixel_values"])
            for b, i in enumerate(todo):
                for (_, _, multi), idx in groups[i].items():
                    arrays = prompt_arrays([prompts[i][j] for j in idx], *self._scale(batch, b))
                    res = self.model(image_embeddings=self._embedding(embeddings, b), multimask_output=multi, **to_model(arrays, self.model))
                    masks, scores = best_of(res.pred_masks, res.iou_scores) if multi else (res.pred_masks[0], res.iou_scores[0, :, 0])
                    out[i][0][idx] = self._postprocess(masks.float(), batch, b)
                    out[i][1][idx] = scores.float().cpu().numpy()
        return out


class SamSegmenter(_SamBase):
    """SAM (``SamModel``) with ``SamImageProcessorPil`` from the checkpoint and its ``post_process_masks``."""

    model_class = "SamModel"

    def __init__(self, name_or_path: str, device: str | None = None, dtype: str | None = None, precision: str = "auto"):
        from transformers import SamImageProcessorPil

        super().__init__(name_or_path, device, dtype, precision)
        self.image_processor = pil_image_processor(SamImageProcessorPil, name_or_path)

    def _preprocess(self, images):
        enc = self.image_processor(images=images, return_tensors="pt")
        return dict(pixel_values=enc["pixel_values"], original_sizes=enc["original_sizes"].tolist(), reshaped_input_sizes=enc["reshaped_input_sizes"].tolist())

    def _scale(self, batch, b):
        (h, w), (rh, rw) = batch["original_sizes"][b], batch["reshaped_input_sizes"][b]
        return rw / w, rh / h

    def _embedding(self, embeddings, b):
        return embeddings[b : b + 1]

    def _postprocess(self, masks, batch, b):
        m = self.image_processor.post_process_masks([masks.cpu()], [batch["original_sizes"][b]], [batch["reshaped_input_sizes"][b]])[0]
        return m[:, 0].numpy()


def torchvision_resize_uint8(image, size: tuple[int, int]):
    """torchvision's ``resize`` of a uint8 ``(B, C, H, W)`` tensor, bilinear with antialiasing, on CPU.

    torchvision (``transforms.v2.functional.resize_image``) runs torch's native
    uint8 kernel when the CPU capability string contains "AVX2", and otherwise
    (AVX512 CPUs, GPUs) interpolates in float32 and rounds back to uint8; the
    two differ by at most one level. Reproduced branch for branch.
    """
    import torch
    import torch.nn.functional as F

    if "AVX2" in torch.backends.cpu.get_cpu_capability():
        return F.interpolate(image, size=size, mode="bilinear", align_corners=False, antialias=True)
    out = F.interpolate(image.float(), size=size, mode="bilinear", align_corners=False, antialias=True)
    return out.round_().to(torch.uint8)


class Sam2ImageInputs:
    """``Sam2ImageProcessor``'s image path without torchvision, configured from ``preprocessor_config.json``.

    uint8 image -> `torchvision_resize_uint8` to ``size`` (bilinear,
    antialiased, on CPU as the processor runs by default) -> ``*
    rescale_factor`` -> ``(x - mean) / std``; ``(B, 3, H, W)`` float32.
    """

    def __init__(self, config: dict):
        size = config.get("size", {"height": 1024, "width": 1024})
        if not (isinstance(size, dict) and "height" in size and "width" in size):
            raise ValueError(f"SAM-2 preprocessor size must be {{'height', 'width'}}, got {size!r}")
        if config.get("resample", 2) != 2:
            raise ValueError(f"only bilinear resampling (2) is reproduced, the checkpoint asks for {config.get('resample')}")
        self.size = (int(size["height"]), int(size["width"]))
        self.rescale = float(config.get("rescale_factor", 1 / 255)) if config.get("do_rescale", True) else 1.0
        self.mean = np.asarray(config.get("image_mean", [0.485, 0.456, 0.406]), np.float32) if config.get("do_normalize", True) else np.zeros(3, np.float32)
        self.std = np.asarray(config.get("image_std", [0.229, 0.224, 0.225]), np.float32) if config.get("do_normalize", True) else np.ones(3, np.float32)

    def __call__(self, images: Sequence[np.ndarray]):
        import torch

        out = []
        for im in images:
            x = torch.from_numpy(np.ascontiguousarray(im)).permute(2, 0, 1)[None]
            out.append(torchvision_resize_uint8(x, self.size) if tuple(x.shape[-2:]) != self.size else x)
        x = torch.cat(out).float() * self.rescale
        return (x - torch.from_numpy(self.mean)[:, None, None]) / torch.from_numpy(self.std)[:, None, None]


def sam2_masks(low_res, original_size: tuple[int, int]) -> np.ndarray:
    """``Sam2ImageProcessor.post_process_masks``: bilinear (align_corners=False) to the image size, logits > 0."""
    import torch.nn.functional as F

    return (F.interpolate(low_res, tuple(original_size), mode="bilinear", align_corners=False) > 0).cpu().numpy()


class Sam2Segmenter(_SamBase):
    """SAM-2 (``Sam2Model``); ``precision="auto"``: bf16 autocast on CUDA like the official predictor's README and the PAP authors.

    ``precision`` (`SEGMENTER_DTYPES`) is each method's own: float32 for VisionReasoner,
    bf16 autocast for Affordance-R1 and A4-Agent (``--segmenter-dtype``).
    """

    model_class = "Sam2Model"
    autocast = "bfloat16"

    def __init__(self, name_or_path: str, device: str | None = None, dtype: str | None = None, precision: str = "auto"):
        super().__init__(name_or_path, device, dtype, precision)
        self.image_inputs = Sam2ImageInputs(checkpoint_json(name_or_path, "preprocessor_config.json"))

    def _preprocess(self, images):
        return dict(pixel_values=self.image_inputs(images), original_sizes=[im.shape[:2] for im in images])

    def _scale(self, batch, b):
        (h, w), (th, tw) = batch["original_sizes"][b], self.image_inputs.size
        return tw / w, th / h

    def _embedding(self, embeddings, b):
        return [e[b : b + 1] for e in embeddings]

    def _postprocess(self, masks, batch, b):
        return sam2_masks(masks, batch["original_sizes"][b])[:, 0]
