"""A checkpoint's own decoding defaults (``generation_config.json``), asked for explicitly over HTTP.

``model.generate(**inputs, max_new_tokens=N)`` with no sampling arguments (what
some official inference servers call, e.g. A4-Agent's ``qwen_2_5vl_server.py:82``)
decodes as the checkpoint's ``generation_config.json`` says. An OpenAI-compatible
server may or may not apply that file, so a method reproducing such a call sends
the values themselves (`generate_defaults`), read from the checkpoint when it
is known here (`served_generation_config`); when it is not, greedy decoding.
"""

from __future__ import annotations

import json
from pathlib import Path

HF_SAMPLING_DEFAULTS = dict(temperature=1.0, top_p=1.0, top_k=50, repetition_penalty=1.0)
"""transformers' ``GenerationConfig`` defaults of the values a ``generation_config.json`` may leave out."""


def read_generation_config(path) -> dict:
    """A ``generation_config.json`` file as a dict; ValueError naming the file when it is not a JSON object."""
    try:
        data = json.loads(Path(path).read_text(encoding="utf-8"))
    except (OSError, ValueError) as e:
        raise ValueError(f"{path}: cannot read a generation config ({type(e).__name__}: {e})") from None
    if not isinstance(data, dict):
        raise ValueError(f"{path}: a generation config must be a JSON object, got {type(data).__name__}")
    return data


def served_generation_config(name_or_path: str | None) -> dict | None:
    """The ``generation_config.json`` of a checkpoint folder, or of a hub id already in the local Hugging Face cache; None when neither.

    Never goes to the network (``huggingface_hub.try_to_load_from_cache``).
    """
    if not name_or_path:
        return None
    folder = Path(name_or_path)
    if folder.is_dir():
        f = folder / "generation_config.json"
        return read_generation_config(f) if f.is_file() else None
    try:
        from huggingface_hub import try_to_load_from_cache
    except ImportError:
        return None
    try:
        path = try_to_load_from_cache(name_or_path, "generation_config.json")
    except Exception:  # noqa: BLE001 - not a valid repo id: unknown
        return None
    return read_generation_config(path) if isinstance(path, str) else None


def generate_defaults(config: dict | None) -> tuple[float, tuple[tuple[str, float], ...]]:
    """``(temperature, sampling)`` for an OpenAI-compatible request that decodes as ``generate`` with the checkpoint's defaults.

    ``do_sample`` true: the file's ``temperature``, ``top_p``, ``top_k`` and
    ``repetition_penalty``, transformers' defaults for the ones it leaves out
    (`HF_SAMPLING_DEFAULTS`). ``do_sample`` false or absent: greedy
    (temperature 0), with the file's ``repetition_penalty`` when it sets one
    (``generate`` applies it to greedy decoding too). ``config`` None (unknown): greedy.
    """
    if not config:
        return 0.0, ()
    if not config.get("do_sample", False):
        rp = config.get("repetition_penalty")
        return 0.0, ((("repetition_penalty", float(rp)),) if rp not in (None, 1.0) else ())
    v = {k: config.get(k, d) if config.get(k) is not None else d for k, d in HF_SAMPLING_DEFAULTS.items()}
    return float(v["temperature"]), (("top_p", float(v["top_p"])), ("top_k", int(v["top_k"])), ("repetition_penalty", float(v["repetition_penalty"])))
