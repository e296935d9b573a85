"""OpenAI-compatible chat-completions backends (vLLM, SGLang, Ollama, hosted APIs)."""

from __future__ import annotations

import os
import threading
import time
from typing import Sequence

import httpx
import numpy as np

from . import rex_omni
from .base import BackendError, ChatRequest, Detections
from .encoding import image_data_url, parse_image_encoding


DEFAULT_MAX_CONCURRENCY = 4
"""Requests one `OpenAIChatClient` has in flight at once unless told otherwise."""


class OpenAIChatClient:
    """A small, thread-safe client for ``POST {base_url}/chat/completions``.

    Args:
      base_url: e.g. ``http://localhost:8000/v1``.
      model: the served model name.
      api_key_env: name of the environment variable holding the API key
        (the key itself is never stored in configs, traces or logs).
      timeout: seconds per request.
      retries: extra attempts after a timeout, connection error, HTTP 429/5xx
        or a malformed body, with exponential backoff.
      max_concurrency: requests in flight at once across threads (the commands raise it to their
        ``--workers``, so the threads sharing a client are never held back by it).
    """

    def __init__(self, base_url: str, model: str, *, api_key_env: str | None = "OPENAI_API_KEY", timeout: float = 120.0, retries: int = 3, backoff: float = 1.0, max_concurrency: int = DEFAULT_MAX_CONCURRENCY, transport: httpx.BaseTransport | None = None):
        if not base_url:
            raise ValueError("base_url must not be empty")
        self.base_url = base_url.rstrip("/")
        self.model = model
        self.retries = retries
        self.backoff = backoff
        key = os.environ.get(api_key_env, "") if api_key_env else ""
        headers = {"Authorization": f"Bearer {key}"} if key else {}
        self._client = httpx.Client(timeout=timeout, headers=headers, transport=transport)
        self._slots = threading.BoundedSemaphore(max_concurrency)

    def __repr__(self) -> str:  # never shows the key
        return f"OpenAIChatClient(base_url={self.base_url!r}, model={self.model!r})"

    def complete(self, messages: list[dict], **params) -> str:
        """The first choice's message content; raises BackendError after the retries."""
        body = dict(model=self.model, messages=messages, **params)
        last = "no attempt made"
        for attempt in range(self.retries + 1):
            if attempt:
                time.sleep(self.backoff * 2 ** (attempt - 1))
            try:
                with self._slots:
                    r = self._client.post(f"{self.base_url}/chat/completions", json=body)
            except httpx.TimeoutException as e:
                last = f"timeout: {e}"
                continue
            except httpx.TransportError as e:
                last = f"cannot reach {self.base_url}: {e}"
                continue
            if r.status_code == 429 or r.status_code >= 500:
                last = f"HTTP {r.status_code}: {r.text[:200]}"
                continue
            if r.status_code >= 400:
                raise BackendError(f"HTTP {r.status_code} from {self.base_url}: {r.text[:300]}")
            try:
                content = r.json()["choices"][0]["message"]["content"]
                if not isinstance(content, str):
                    raise TypeError("content is not a string")
                return content
            except (ValueError, KeyError, IndexError, TypeError) as e:
                last = f"malformed response body ({type(e).__name__}: {e}): {r.text[:200]}"
                continue
        raise BackendError(f"chat completion failed after {self.retries + 1} attempt(s): {last}")

    def close(self) -> None:
        self._client.close()


def image_part(image: np.ndarray, encoding: str) -> dict:
    """One image of a chat message: a base64 data URL in the given encoding (`encoding`)."""
    return {"type": "image_url", "image_url": {"url": image_data_url(image, encoding)}}


def user_turn(images: Sequence[np.ndarray], text: str, encoding: str, system: str | None = None, *, text_first: bool = False) -> list[dict]:
    """Messages: an optional system turn, then one user turn holding the images in order and then the text (or the text first)."""
    parts, txt = [image_part(im, encoding) for im in images], [{"type": "text", "text": text}]
    content = txt + parts if text_first else parts + txt
    return ([] if system is None else [{"role": "system", "content": system}]) + [{"role": "user", "content": content}]


class OpenAIVLM:
    """A VLM served over the OpenAI chat API (the authors' setup: temperature 0, 1024 tokens).

    Args:
      image_encoding: ``"png"`` (lossless, default) or ``"jpeg:Q"`` (the authors send ``"jpeg:75"``).
      json_schema: constrain the answer (vLLM / SGLang ``response_format``).
      sampling: further request parameters (``top_p``, ``top_k``, ``repetition_penalty``; vLLM takes them).
      generation_config: the served checkpoint's ``generation_config.json`` when known
        (`served_generation_config`); a method that asks
        with the checkpoint's own sampling reads it (A4-Agent's local thinker).
    """

    transport = "http"

    @property
    def model_name(self) -> str:
        """The served model's name (what the official code of a method may choose its request by)."""
        return self.client.model

    def __init__(self, client: OpenAIChatClient, *, temperature: float | None = 0.0, max_tokens: int = 1024, json_schema: dict | None = None, image_encoding: str = "png", text_first: bool = False, sampling: dict | None = None, generation_config: dict | None = None):
        parse_image_encoding(image_encoding)
        self.client = client
        self.image_encoding = image_encoding
        self.text_first = text_first
        self.generation_config = generation_config
        self.params = dict(max_tokens=max_tokens) if temperature is None else dict(temperature=temperature, max_tokens=max_tokens)
        self.params.update(sampling or {})
        if json_schema is not None:
            self.params["response_format"] = {"type": "json_schema", "json_schema": {"name": "routing", "schema": json_schema}}

    def with_request(self, request: ChatRequest) -> "OpenAIVLM":
        """The same server and model asked as ``request`` says (a method's official settings; no schema)."""
        return OpenAIVLM(self.client, temperature=request.temperature, max_tokens=request.max_tokens, image_encoding=request.image_encoding, text_first=request.text_first, sampling=dict(request.sampling), generation_config=self.generation_config)

    def chat(self, image: np.ndarray, prompt: str, *, system: str | None = None) -> str:
        """Answer ``prompt`` about one ``(H, W, 3)`` uint8 RGB image."""
        return self.chat_many([image], prompt, system=system)

    def chat_many(self, images: Sequence[np.ndarray], prompt: str, *, system: str | None = None) -> str:
        """Answer ``prompt`` about several images sent in order in one user turn (images first, then the text)."""
        return self.client.complete(user_turn(images, prompt, self.image_encoding, system, text_first=self.text_first), **self.params)


class RexOmniHTTPDetector:
    """Rex-Omni served by vLLM over the OpenAI API, with the official settings (`rex_omni`).

    Each request carries the official system message, greedy decoding
    (temperature 0, top-k 1), ``repetition_penalty`` 1.05, ``max_tokens``
    4096, ``skip_special_tokens=False``, the stop string ``<|im_end|>`` and
    the pixel budget as ``mm_processor_kwargs`` (vLLM's per-request processor
    arguments). Serve with ``--max-model-len`` large enough for the image
    tokens plus ``max_tokens`` (8192 covers the budget). A box question and a
    point question per detection; ``detect_batch`` is a loop of requests.

    Args:
      image_encoding: ``"png"`` (lossless, default: the pixels the in-process model gets).
    """

    def __init__(self, client: OpenAIChatClient, *, points: bool = True, image_encoding: str = "png", system: str = rex_omni.SYSTEM_PROMPT, max_tokens: int = rex_omni.MAX_NEW_TOKENS, repetition_penalty: float = rex_omni.REPETITION_PENALTY, min_pixels: int = rex_omni.MIN_PIXELS, max_pixels: int = rex_omni.MAX_PIXELS):
        parse_image_encoding(image_encoding)
        self.client = client
        self.points = points
        self.system = system
        self.image_encoding = image_encoding
        self.params = dict(
            temperature=0.0, top_k=1, max_tokens=max_tokens, repetition_penalty=repetition_penalty, skip_special_tokens=False, stop=list(rex_omni.STOP),
            mm_processor_kwargs=dict(min_pixels=min_pixels, max_pixels=max_pixels),
        )

    def _ask(self, image: np.ndarray, text: str) -> str:
        return self.client.complete(user_turn([image], text, self.image_encoding, self.system), **self.params)

    def detect(self, image: np.ndarray, query: str) -> Detections:
        """Boxes and points of ``query``, with the names Rex-Omni gave them (official parser)."""
        return rex_omni.detect_with(self._ask, image, query, self.points)

    def detect_batch(self, images: Sequence[np.ndarray], query: str) -> list[Detections]:
        """`detect` on each image (one request pair per image)."""
        return [self.detect(im, query) for im in images]
