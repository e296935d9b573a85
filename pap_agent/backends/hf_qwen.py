"""In-process Qwen-VL models via transformers: Qwen3-VL / Qwen2.5-VL as the VLM, Rex-Omni as the detector.

`QwenInputs` does for images + text what ``Qwen3VLProcessor`` /
``Qwen2_5_VLProcessor`` do (those processors cannot be built without
torchvision, which their video processor needs): the checkpoint's chat
template, ``Qwen2VLImageProcessorPil`` configured from the checkpoint's
``preprocessor_config.json``, each ``<|image_pad|>`` expanded to the image's
token count, and ``mm_token_type_ids`` (1 on image tokens), without which
transformers 5.x gives image tokens 1-D instead of multimodal (M-RoPE)
positions.
"""

from __future__ import annotations

import copy
import json
from typing import Sequence

import numpy as np

from . import rex_omni
from .base import ChatRequest, Detections
from .encoding import parse_image_encoding, roundtrip
from .hf_common import checkpoint_file, inference, load_model, pil_image_processor, rgb_images, to_model


def checkpoint_chat_template(name_or_path: str, tokenizer) -> str:
    """The processor's chat template (``chat_template.jinja`` / ``.json``), else the tokenizer's; ValueError if none."""
    path = checkpoint_file(name_or_path, "chat_template.jinja")
    if path is not None:
        with open(path, encoding="utf-8") as f:
            return f.read()
    path = checkpoint_file(name_or_path, "chat_template.json")
    if path is not None:
        with open(path, encoding="utf-8") as f:
            return json.load(f)["chat_template"]
    if getattr(tokenizer, "chat_template", None):
        return tokenizer.chat_template
    raise ValueError(f"{name_or_path} has no chat template (chat_template.jinja, chat_template.json or the tokenizer's)")


class QwenInputs:
    """Model inputs for one user turn of images + text, as the Qwen-VL processors build them.

    Args:
      name_or_path: checkpoint folder or hub id (tokenizer, chat template, preprocessor config).
      min_pixels: override the checkpoint's lower pixel budget (Rex-Omni's official code does).
      max_pixels: override the checkpoint's upper pixel budget (Rex-Omni's official code does).
    """

    def __init__(self, name_or_path: str, *, min_pixels: int | None = None, max_pixels: int | None = None, tokenizer=None):
        from transformers import AutoTokenizer, Qwen2VLImageProcessorPil

        overrides = {k: v for k, v in dict(min_pixels=min_pixels, max_pixels=max_pixels).items() if v is not None}
        self.image_processor = pil_image_processor(Qwen2VLImageProcessorPil, name_or_path, **overrides)
        self.tokenizer = tokenizer or AutoTokenizer.from_pretrained(name_or_path)
        self.chat_template = checkpoint_chat_template(name_or_path, self.tokenizer)
        self.image_token = getattr(self.tokenizer, "image_token", None) or "<|image_pad|>"
        self.image_token_id = self.tokenizer.convert_tokens_to_ids(self.image_token)

    def messages(self, n_images: int, prompt: str, system: str | None, text_first: bool = False) -> list[dict]:
        """Chat messages: an optional system turn, then one user turn with the images in order, then the text (or the text first)."""
        images, text = [{"type": "image"} for _ in range(n_images)], [{"type": "text", "text": prompt}]
        content = text + images if text_first else images + text
        return ([{"role": "system", "content": system}] if system is not None else []) + [{"role": "user", "content": content}]

    def text(self, n_images: int, prompt: str, system: str | None, text_first: bool = False) -> str:
        """The chat-template rendering with the generation prompt (image placeholders not yet expanded)."""
        return self.tokenizer.apply_chat_template(self.messages(n_images, prompt, system, text_first), chat_template=self.chat_template, tokenize=False, add_generation_prompt=True)

    def __call__(self, images: Sequence[np.ndarray], prompt: str, system: str | None = None, text_first: bool = False) -> dict:
        """``input_ids``, ``attention_mask``, ``mm_token_type_ids`` ``(1, L)`` and ``pixel_values``, ``image_grid_thw``."""
        import torch

        vision = self.image_processor(images=list(images), return_tensors="pt")
        grid = vision["image_grid_thw"]
        merge = self.image_processor.merge_size
        parts = self.text(len(images), prompt, system, text_first).split(self.image_token)
        if len(parts) != len(images) + 1:
            raise ValueError(f"the chat template rendered {len(parts) - 1} image placeholders for {len(images)} images")
        text = parts[0] + "".join(self.image_token * (int(g.prod()) // merge**2) + p for g, p in zip(grid, parts[1:], strict=True))
        enc = self.tokenizer([text], return_tensors="pt")
        ids = enc["input_ids"]
        return dict(input_ids=ids, attention_mask=enc["attention_mask"], mm_token_type_ids=(ids == self.image_token_id).to(torch.int64), pixel_values=vision["pixel_values"], image_grid_thw=grid)


def model_class(name_or_path: str):
    """The transformers class of a Qwen3-VL or Qwen2.5-VL checkpoint; ValueError for anything else."""
    import transformers

    cfg = transformers.AutoConfig.from_pretrained(name_or_path)
    classes = {"qwen3_vl": "Qwen3VLForConditionalGeneration", "qwen2_5_vl": "Qwen2_5_VLForConditionalGeneration"}
    if cfg.model_type not in classes:
        raise ValueError(f"{name_or_path} is a {cfg.model_type!r} model, not Qwen3-VL or Qwen2.5-VL")
    return getattr(transformers, classes[cfg.model_type])


class QwenVL:
    """A Qwen3-VL or Qwen2.5-VL model answering images + a prompt (greedy decoding).

    Args:
      name_or_path: checkpoint folder or hub id.
      device: see `hf_common`.
      dtype: see `hf_common` (bf16 on a CUDA GPU by default, as the model cards load it).
      max_new_tokens: generation budget.
      min_pixels: lower pixel budget per image; None keeps the checkpoint's.
      max_pixels: upper pixel budget per image; None keeps the checkpoint's.
      image_encoding: the round trip every image takes first (``"png"`` = none, ``"jpeg:75"``
        = what an HTTP client sending JPEG q75 would deliver), so in-process and served models see the same pixels.
      skip_special_tokens: drop special tokens from the decoded answer.
      generation: extra ``generate`` arguments (e.g. ``repetition_penalty``); the checkpoint's
        ``generation_config.json`` supplies the rest (end-of-turn tokens, its own penalty).
    """

    gpu_dtype = "bfloat16"
    transport = "in-process"

    def __init__(self, name_or_path: str, device: str | None = None, dtype: str | None = None, *, max_new_tokens: int = 1024, min_pixels: int | None = None, max_pixels: int | None = None, image_encoding: str = "png", skip_special_tokens: bool = True, generation: dict | None = None):
        parse_image_encoding(image_encoding)
        self.model_name = name_or_path
        self.model = load_model(model_class(name_or_path), name_or_path, device, dtype, gpu_dtype=self.gpu_dtype)
        self.inputs = QwenInputs(name_or_path, min_pixels=min_pixels, max_pixels=max_pixels)
        self.tokenizer = self.inputs.tokenizer
        self.max_new_tokens = max_new_tokens
        self.image_encoding = image_encoding
        self.skip_special_tokens = skip_special_tokens
        self.generation = dict(generation or {})
        self.text_first = False
        self.sampling: dict = {"do_sample": False}

    def with_request(self, request: ChatRequest) -> "QwenVL":
        """The same loaded model asked as ``request`` says (a method's official settings); shares the weights.

        Temperature 0 is greedy, None leaves ``do_sample`` and the rest to the
        checkpoint's ``generation_config.json`` (``model.generate`` with no
        sampling arguments), above 0 samples at that temperature.
        """
        parse_image_encoding(request.image_encoding)
        out = copy.copy(self)
        out.max_new_tokens = request.max_tokens
        out.image_encoding = request.image_encoding
        out.text_first = request.text_first
        t = request.temperature
        out.sampling = {} if t is None else ({"do_sample": False} if t == 0 else {"do_sample": True, "temperature": float(t)})
        out.sampling.update(dict(request.sampling))
        return out

    def chat(self, image: np.ndarray, prompt: str, *, system: str | None = None) -> str:
        """Answer ``prompt`` about one ``(H, W, 3)`` uint8 RGB image."""
        return self.chat_many([image], prompt, system=system)

    def chat_many(self, images: Sequence[np.ndarray], prompt: str, *, system: str | None = None) -> str:
        """Answer ``prompt`` about several images given in order in one user turn (images first, then the text)."""
        images = [roundtrip(im, self.image_encoding) for im in rgb_images(images)]
        batch = to_model(self.inputs(images, prompt, system, self.text_first), self.model)
        with inference(self.model):
            out = self.model.generate(**batch, max_new_tokens=self.max_new_tokens, **self.sampling, **self.generation)
        new = out[0, batch["input_ids"].shape[1] :]
        return self.tokenizer.decode(new, skip_special_tokens=self.skip_special_tokens, clean_up_tokenization_spaces=False)


class RexOmniDetector:
    """Rex-Omni (a Qwen2.5-VL fine-tune) in process, with the official inference settings.

    System message, pixel budget (16·28² .. 2560·28²), 4096 new tokens,
    repetition penalty 1.05, greedy decoding, special tokens kept for the
    parser (`rex_omni`). ``detect_batch`` is a loop: batching
    ``generate`` pads the prompts, which changes the numerics of the answers.
    """

    def __init__(self, name_or_path: str = "IDEA-Research/Rex-Omni", device: str | None = None, dtype: str | None = None, *, points: bool = True, image_encoding: str = "png", system: str = rex_omni.SYSTEM_PROMPT, min_pixels: int = rex_omni.MIN_PIXELS, max_pixels: int = rex_omni.MAX_PIXELS, max_new_tokens: int = rex_omni.MAX_NEW_TOKENS, repetition_penalty: float = rex_omni.REPETITION_PENALTY):
        self.vlm = QwenVL(name_or_path, device, dtype, max_new_tokens=max_new_tokens, min_pixels=min_pixels, max_pixels=max_pixels, image_encoding=image_encoding, skip_special_tokens=False, generation=dict(repetition_penalty=repetition_penalty))
        self.points = points
        self.system = system

    def _ask(self, image: np.ndarray, text: str) -> str:
        return self.vlm.chat(image, text, system=self.system)

    def detect(self, image: np.ndarray, query: str) -> Detections:
        """Boxes (detection prompt) and points (pointing prompt) of ``query``, with the names Rex-Omni gave them."""
        return rex_omni.detect_with(self._ask, image, query, self.points)

    def detect_batch(self, images: Sequence[np.ndarray], query: str) -> list[Detections]:
        """`detect` on each image (a loop; see the class docstring)."""
        return [self.detect(im, query) for im in images]
