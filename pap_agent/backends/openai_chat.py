"""OpenAI-compatible chat-completions backends (vLLM, SGLang, Ollama, hosted APIs)."""

from __future__ import annotations

import base64
import io
import os
import threading
import time

import httpx
import numpy as np
from PIL import Image

from .base import BackendError, Detections
from .rex_omni import combine, detect_prompt, parse_rex_omni


def image_data_url(image: np.ndarray, quality: int = 90) -> str:
    """A base64 JPEG data URL of an RGB uint8 image."""
    buf = io.BytesIO()
    Image.fromarray(np.ascontiguousarray(image[..., :3])).save(buf, format="JPEG", quality=quality)
    return "data:image/jpeg;base64," + base64.b64encode(buf.getvalue()).decode("ascii")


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
      max_concurrency: requests in flight at once across threads.
    """

    def __init__(self, base_url: str, model: str, *, api_key_env: str | None = "OPENAI_API_KEY", timeout: float = 120.0, retries: int = 3, backoff: float = 1.0, max_concurrency: int = 4, transport: httpx.BaseTransport | None = None):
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


class OpenAIVLM:
    """A VLM served over the OpenAI chat API (the authors' setup: temperature 0, 1024 tokens)."""

    def __init__(self, client: OpenAIChatClient, *, temperature: float = 0.0, max_tokens: int = 1024, json_schema: dict | None = None):
        self.client = client
        self.params = dict(temperature=temperature, max_tokens=max_tokens)
        if json_schema is not None:
            self.params["response_format"] = {"type": "json_schema", "json_schema": {"name": "routing", "schema": json_schema}}

    def chat(self, image: np.ndarray, prompt: str, *, system: str | None = None) -> str:
        messages = [] if system is None else [{"role": "system", "content": system}]
        messages.append({"role": "user", "content": [{"type": "image_url", "image_url": {"url": image_data_url(image)}}, {"type": "text", "text": prompt}]})
        return self.client.complete(messages, **self.params)


class RexOmniHTTPDetector:
    """Rex-Omni served over the OpenAI API: a box query and a point query per call."""

    def __init__(self, client: OpenAIChatClient, *, points: bool = True, max_tokens: int = 1024):
        self.client = client
        self.points = points
        self.params = dict(temperature=0.0, max_tokens=max_tokens, skip_special_tokens=False)

    def _ask(self, image: np.ndarray, text: str) -> str:
        content = [{"type": "image_url", "image_url": {"url": image_data_url(image)}}, {"type": "text", "text": text}]
        return self.client.complete([{"role": "user", "content": content}], **self.params)

    def detect(self, image: np.ndarray, query: str) -> Detections:
        h, w = image.shape[:2]
        boxes = parse_rex_omni(self._ask(image, detect_prompt(query, "box")), w, h)
        pts = parse_rex_omni(self._ask(image, detect_prompt(query, "point")), w, h) if self.points else Detections()
        return combine(query, boxes, pts)
