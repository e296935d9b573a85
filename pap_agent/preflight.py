"""Checks of the ``pap`` command's arguments and inputs, run before any model loads or any work starts.

Each check raises `ArgError` with a message that starts with the
argument it is about (``--device banana: ...``); the CLI prints it as the
one line ``pap: error: ...`` and exits with status 2. Nothing here imports
torch or transformers unless ``--device`` asks for it.
"""

from __future__ import annotations

import argparse
import hashlib
import json
import os
import re
import typing
from pathlib import Path
from urllib.parse import urlsplit, urlunsplit

DETECTOR_KINDS = ("rex-omni-http", "rex-omni", "owlv2", "grounding-dino", "color")
SEGMENTER_KINDS = ("sam2", "sam", "box")
VLM_KINDS = ("qwen",)
MODEL_TYPES = {
    "qwen": ("qwen3_vl", "qwen3_vl_moe", "qwen2_5_vl", "qwen2_vl"),
    "rex-omni": ("qwen2_5_vl",),
    "owlv2": ("owlv2",),
    "grounding-dino": ("grounding-dino",),
    "sam2": ("sam2", "sam2_video"),
    "sam": ("sam",),
}
"""``config.json`` ``model_type`` values each in-process spec accepts (checked before loading)."""
_HUB_ID = re.compile(r"^[A-Za-z0-9][\w.-]*(/[\w.-]+)?$")


def is_loopback(host: str) -> bool:
    """True for ``localhost`` and the loopback addresses (127.0.0.0/8, ::1; IPv6 in brackets too)."""
    import ipaddress

    host = host.strip("[]")
    if host == "localhost":
        return True
    try:
        return ipaddress.ip_address(host).is_loopback
    except ValueError:
        return False


class ArgError(ValueError):
    """A bad argument or input; the message names the argument."""


class Parser(argparse.ArgumentParser):
    """An argument parser whose errors are one line naming the argument (raised as `ArgError`)."""

    def error(self, message: str) -> typing.NoReturn:
        raise ArgError(f"{message} (see '{self.prog} --help')")


def _number(kind, test, what: str):
    """An argparse ``type=`` that parses ``kind`` and checks ``test`` (the message says ``what`` was expected)."""

    def parse(text: str):
        try:
            value = kind(text)
        except ValueError:
            raise argparse.ArgumentTypeError(f"not a{'n integer' if kind is int else ' number'}: {text!r}") from None
        if not test(value):
            raise argparse.ArgumentTypeError(f"must be {what}, got {text}")
        return value

    return parse


positive_int = _number(int, lambda v: v >= 1, ">= 1")
nonnegative_int = _number(int, lambda v: v >= 0, ">= 0")
positive_float = _number(float, lambda v: v > 0, "> 0")
unit_fraction = _number(float, lambda v: 0 < v <= 1, "in (0, 1]")
port_number = _number(int, lambda v: 1 <= v <= 65535, "a TCP port, 1..65535")


def split_spec(spec: str) -> tuple[str, str]:
    """``"KIND:ARG"`` -> ``(kind, arg)`` with the registry's default model for a bare kind."""
    from .backends.registry import _split

    return _split(spec)


def check_url(flag: str, url: str) -> None:
    """An http(s) URL with a host."""
    parts = urlsplit(url)
    if parts.scheme not in ("http", "https") or not parts.hostname:
        raise ArgError(f"{flag} {url}: not an http(s) URL (e.g. http://localhost:8000/v1)")


def public_url(url: str | None) -> str | None:
    """``url`` without user, password, query or fragment: safe to record (keys never reach run.json)."""
    if not url:
        return url
    p = urlsplit(url)
    netloc = p.hostname or ""
    if p.port:
        netloc += f":{p.port}"
    return urlunsplit((p.scheme, netloc, p.path.rstrip("/"), "", ""))


def _model_folder(flag: str, spec: str, kind: str, arg: str) -> None:
    """A local folder must exist and hold a model of the kind; anything else must look like a hub id."""
    p = Path(arg).expanduser()
    looks_local = p.is_absolute() or arg.startswith((".", "~")) or "\\" in arg or arg.count("/") > 1
    if p.exists():
        if not p.is_dir():
            raise ArgError(f"{flag} {spec}: {arg} is a file; give the model's folder (with config.json) or a hub id")
        cfg = p / "config.json"
        if not cfg.is_file():
            raise ArgError(f"{flag} {spec}: the folder {arg} has no config.json (not a transformers model folder)")
        try:
            model_type = json.loads(cfg.read_text(encoding="utf-8")).get("model_type")
        except (OSError, ValueError) as e:
            raise ArgError(f"{flag} {spec}: cannot read {cfg}: {e}") from None
        wanted = MODEL_TYPES[kind]
        if model_type and model_type not in wanted:
            raise ArgError(f"{flag} {spec}: the folder holds a {model_type!r} model (config.json model_type); {kind} needs {' or '.join(wanted)}")
    elif looks_local:
        raise ArgError(f"{flag} {spec}: no such folder {arg}")
    elif not _HUB_ID.match(arg):
        raise ArgError(f"{flag} {spec}: {arg!r} is neither a local folder nor a hub id (owner/name)")


def check_spec(flag: str, spec: str, kinds: tuple[str, ...]) -> tuple[str, str]:
    """A backend spec's kind is known and its argument usable; returns ``(kind, arg)``."""
    kind, arg = split_spec(spec)
    if kind not in kinds:
        raise ArgError(f"{flag} {spec}: unknown kind {kind!r}; choose from {', '.join(kinds)}")
    if kind == "color":
        try:
            rgb = [int(c) for c in arg.split(",")]
        except ValueError:
            rgb = []
        if len(rgb) != 3 or not all(0 <= c <= 255 for c in rgb):
            raise ArgError(f"{flag} {spec}: color needs R,G,B in 0..255, e.g. color:230,30,30")
    elif kind in MODEL_TYPES:
        _model_folder(flag, spec, kind, arg)
    return kind, arg


def check_device(device: str | None) -> None:
    """``--device`` names a torch device that exists here (imports torch only when a device is given)."""
    if not device:
        return
    try:
        import torch
    except ImportError:
        raise ArgError(f"--device {device}: in-process models need torch (pip install 'panogeo[agent]')") from None
    try:
        d = torch.device(device)
    except (RuntimeError, ValueError):
        raise ArgError(f"--device {device}: not a torch device (use cpu, cuda, cuda:N or mps)") from None
    if d.type == "cuda":
        if torch.version.cuda is None:
            raise ArgError(f"--device {device}: this torch build ({torch.__version__}) has no CUDA support; use --device cpu or install a CUDA build")
        count = torch.cuda.device_count()
        if count == 0:
            raise ArgError(f"--device {device}: CUDA sees no GPU on this machine")
        if d.index is not None and d.index >= count:
            raise ArgError(f"--device {device}: only {count} GPU(s) here (cuda:0..cuda:{count - 1})")
    elif d.type == "mps":
        if not (getattr(torch.backends, "mps", None) is not None and torch.backends.mps.is_available()):
            raise ArgError(f"--device {device}: MPS is not available on this machine")
    elif d.type != "cpu":
        raise ArgError(f"--device {device}: unsupported device type {d.type!r} (use cpu, cuda, cuda:N or mps)")


def check_method_args(args) -> str:
    """``--method`` and ``--grounder`` go together (a grounder is PAP's stage); returns the method's name.

    A baseline without ``--segmenter`` gets its official SAM-2 checkpoint, and every method without
    ``--segmenter-dtype`` the precision of its official SAM-2 call (both set in ``args``);
    ``--method-input original`` only for the methods that have it.
    """
    from .methods import METHOD_INPUT_NAMES, get_method

    method = getattr(args, "method", None) or "pap"
    grounder = getattr(args, "grounder", None)
    if grounder and method != "pap":
        raise ArgError(f"--grounder {grounder}: is PAP's grounding stage; it does not combine with --method {method}")
    method_input = getattr(args, "method_input", None) or "resized"
    if method_input != "resized" and method not in METHOD_INPUT_NAMES:
        raise ArgError(f"--method-input {method_input}: only --method {' or '.join(METHOD_INPUT_NAMES)} has it (where its SAM-2 runs)")
    official = getattr(get_method(method), "segmenter", None)
    if official and not args.segmenter:
        args.segmenter = official
    if getattr(args, "segmenter_dtype", None) is None:
        args.segmenter_dtype = getattr(get_method(method), "segmenter_dtype", "auto")
    gen = getattr(args, "vlm_generation_config", None)
    if gen is not None:
        from .backends.generation import read_generation_config

        try:
            read_generation_config(gen)
        except ValueError as e:
            raise ArgError(f"--vlm-generation-config {e}") from None
    return method


def vlm_generation_config(args) -> dict | None:
    """The served VLM's ``generation_config.json``: ``--vlm-generation-config``, else looked up by ``--vlm-model`` (local folder, HF cache), else None."""
    from .backends.generation import read_generation_config, served_generation_config

    if getattr(args, "vlm_generation_config", None) is not None:
        return read_generation_config(args.vlm_generation_config)
    return served_generation_config(getattr(args, "vlm_model", None)) if getattr(args, "vlm_base_url", None) else None


def check_grounder_model(args, grounder: str) -> None:
    """The grounder's model: ``--detector qwen:PATH``, or ``--detector-base-url`` with the served name in ``--detector-model``."""
    if args.detector and split_spec(args.detector)[0] != "qwen":
        raise ArgError(f"--detector {args.detector}: with --grounder {grounder} the detector is the grounder's model: qwen:PATH in process, or --detector-base-url URL --detector-model NAME")
    if not args.detector and not args.detector_base_url:
        raise ArgError(f"--grounder {grounder}: needs its model: --detector-base-url URL --detector-model NAME (served), or --detector qwen:PATH")
    if not args.detector and args.detector_model == REX_OMNI_MODEL:
        raise ArgError(f"--grounder {grounder}: --detector-model is still {REX_OMNI_MODEL}; give the name of the {grounder} model on --detector-base-url")
    if args.detector:
        check_spec("--detector", args.detector, VLM_KINDS)
    else:
        check_url("--detector-base-url", args.detector_base_url)


REX_OMNI_MODEL = "IDEA-Research/Rex-Omni"


def check_model_args(args, need_vlm: bool = True, need_grounding: bool = True, need_detector: bool = True) -> None:
    """Every model flag of ``pap predict`` / ``pap eval``: one VLM source, known specs, folders, URLs, device.

    ``need_detector=False``: a method that uses no detector (the flags are not checked).
    """
    if need_vlm:
        given = [f for f, v in (("--scripted-vlm", args.scripted_vlm), ("--vlm", args.vlm), ("--vlm-base-url", args.vlm_base_url)) if v]
        if not given:
            raise ArgError("no VLM: give --vlm-base-url URL --vlm-model NAME, --vlm qwen:PATH, or --scripted-vlm FILE")
        if len(given) > 1:
            raise ArgError(f"{' and '.join(given)}: give only one VLM source")
        if args.scripted_vlm:
            from .backends import ScriptedVLM

            p = Path(args.scripted_vlm)
            if not p.is_file():
                raise ArgError(f"--scripted-vlm {p}: file not found")
            try:
                ScriptedVLM.from_file(p)
            except (OSError, UnicodeDecodeError, ValueError) as e:
                raise ArgError(f"--scripted-vlm {p}: {e}") from None
        if args.vlm:
            check_spec("--vlm", args.vlm, VLM_KINDS)
        if args.vlm_base_url:
            check_url("--vlm-base-url", args.vlm_base_url)
            if not args.vlm_model:
                raise ArgError("--vlm-base-url needs --vlm-model (the model name on that server)")
    grounder = getattr(args, "grounder", None)
    if need_grounding and need_detector and grounder:
        check_grounder_model(args, grounder)
    if need_grounding and need_detector and not grounder:
        kind, _ = check_spec("--detector", detector_spec(args), DETECTOR_KINDS)
        if kind == "rex-omni-http":
            url = args.detector_base_url or args.vlm_base_url
            if not url:
                raise ArgError("--detector rex-omni-http needs a server: --detector-base-url URL (or --vlm-base-url)")
            if args.detector_base_url:
                check_url("--detector-base-url", args.detector_base_url)
    if need_grounding:
        check_spec("--segmenter", segmenter_spec(args), SEGMENTER_KINDS)
    check_device(args.device)


def detector_spec(args) -> str:
    """``--detector`` or its default (``rex-omni-http``)."""
    return args.detector or "rex-omni-http"


def segmenter_spec(args) -> str:
    """``--segmenter`` or its default (``sam2``)."""
    return args.segmenter or "sam2"


def file_sha256(path) -> str:
    """The sha256 of a file's bytes."""
    return hashlib.sha256(Path(path).read_bytes()).hexdigest()


def _detector_entry(args) -> dict:
    """The detector's run.json entry (with ``--grounder``: the grounder's model)."""
    grounder = getattr(args, "grounder", None)
    if grounder:
        if args.detector:
            return dict(kind=f"{grounder} grounder, qwen", model=split_spec(args.detector)[1], dtype=args.dtype)
        return dict(kind=f"{grounder} grounder, openai-http", base_url=public_url(args.detector_base_url), model=args.detector_model)
    kind, arg = split_spec(detector_spec(args))
    if kind == "rex-omni-http":
        return dict(kind=kind, base_url=public_url(args.detector_base_url or args.vlm_base_url), model=args.detector_model)
    if kind == "color":
        return dict(kind=kind, rgb=arg)
    return dict(kind=kind, model=arg, dtype=args.dtype)


def describe_backends(args, need_vlm: bool = True, need_grounding: bool = True, need_detector: bool = True) -> dict:
    """The backends the model flags ask for, as recorded in run.json: kinds, model ids, server URLs, dtypes; no keys."""
    out: dict[str, dict] = {}
    if need_vlm:
        if args.scripted_vlm:
            out["vlm"] = dict(kind="scripted", file=Path(args.scripted_vlm).name, sha256=file_sha256(args.scripted_vlm))
        elif args.vlm:
            kind, arg = split_spec(args.vlm)
            out["vlm"] = dict(kind=kind, model=arg, dtype=args.dtype)
        else:
            out["vlm"] = dict(kind="openai-http", base_url=public_url(args.vlm_base_url), model=args.vlm_model, json_schema=bool(args.vlm_json_schema))
    if need_grounding and need_detector:
        out["detector"] = _detector_entry(args)
    if need_grounding:
        kind, arg = split_spec(segmenter_spec(args))
        out["segmenter"] = dict(kind=kind) if kind == "box" else dict(kind=kind, model=arg, dtype=args.dtype, precision=getattr(args, "segmenter_dtype", None) or "auto")
    return out


def http_client(args, url: str, model: str):
    """The OpenAI-compatible client of the model flags (``--vlm-api-key-env``, ``--vlm-timeout``, ``--vlm-retries``).

    It lets as many requests be in flight as the command has ``--workers`` threads sharing it
    (and at least `DEFAULT_MAX_CONCURRENCY`): with the
    client's default bound, ``--workers 8`` asked 4 panoramas at a time.
    """
    from .backends.openai_chat import DEFAULT_MAX_CONCURRENCY, OpenAIChatClient

    concurrency = max(DEFAULT_MAX_CONCURRENCY, int(getattr(args, "workers", 1) or 1))
    return OpenAIChatClient(url, model, api_key_env=args.vlm_api_key_env, timeout=args.vlm_timeout, retries=args.vlm_retries, max_concurrency=concurrency)


def probe_server(client, flag: str) -> None:
    """Fail fast when an HTTP server cannot be reached within the client's own timeout (``--vlm-timeout``)."""
    import httpx

    try:
        client._client.get(f"{client.base_url}/models")  # the client's timeout applies
    except httpx.TimeoutException:
        raise ArgError(f"{flag} {public_url(client.base_url)}: no answer within --vlm-timeout {client._client.timeout.read:g} s") from None
    except httpx.TransportError as e:
        raise ArgError(f"{flag} {public_url(client.base_url)}: cannot reach the server ({e})") from None


def build_backends(args, need_vlm: bool = True, need_detector: bool = True) -> tuple:
    """``(vlm, detector, segmenter)`` from checked model flags: servers probed first, then models loaded.

    ``need_detector=False``: no detector (None); with ``--grounder`` the detector is
    that method answering on each view (`GrounderDetector`).

    Images travel losslessly (PNG): the pipeline itself applies the config's
    ``vlm_image_encoding`` before the VLM sees an image, so every backend gets
    the same pixels and nothing is encoded twice.

    Raises:
      ArgError: a server is unreachable or a model cannot be loaded (the flag named).
    """
    from .backends import ScriptedVLM
    from .backends.openai_chat import OpenAIVLM
    from .backends.registry import make_detector, make_segmenter, make_vlm
    from .prompts import ROUTING_JSON_SCHEMA

    vlm_client = http_client(args, args.vlm_base_url, args.vlm_model) if need_vlm and args.vlm_base_url else None
    grounder = getattr(args, "grounder", None)
    det_url = args.detector_base_url or (None if grounder else args.vlm_base_url)
    http_detector = need_detector and (detector_spec(args) == "rex-omni-http" if not grounder else not args.detector)
    det_client = http_client(args, det_url, args.detector_model) if det_url and http_detector else None
    if vlm_client is not None:
        probe_server(vlm_client, "--vlm-base-url")
    if det_client is not None and (vlm_client is None or det_url != args.vlm_base_url):
        probe_server(det_client, "--detector-base-url" if args.detector_base_url else "--vlm-base-url")

    def load(flag: str, spec: str, make):
        try:
            return make()
        except ModuleNotFoundError:
            raise
        except Exception as e:  # noqa: BLE001 - from_pretrained: no weights, no network, a broken folder, out of memory
            first = (str(e).strip().splitlines() or [""])[0][:300]
            raise ArgError(f"{flag} {spec}: cannot load the model ({type(e).__name__}: {first})") from None

    vlm = None
    if need_vlm:
        if args.scripted_vlm:
            vlm = ScriptedVLM.from_file(args.scripted_vlm)
        elif args.vlm:
            vlm = load("--vlm", args.vlm, lambda: make_vlm(args.vlm, args.device, args.dtype))
        else:
            vlm = OpenAIVLM(vlm_client, json_schema=ROUTING_JSON_SCHEMA if args.vlm_json_schema else None, generation_config=vlm_generation_config(args))
    det = detector_spec(args)
    if not need_detector:
        detector = None
    elif grounder:
        from .methods import get_method
        from .methods.grounder import GrounderDetector

        model = OpenAIVLM(det_client) if det_client is not None else load("--detector", args.detector, lambda: make_vlm(args.detector, args.device, args.dtype))
        detector = GrounderDetector(get_method(grounder), model)
    else:
        detector = load("--detector", det, lambda: make_detector(det, args.device, args.dtype, http_client=det_client))
    seg = segmenter_spec(args)
    segmenter = load("--segmenter", seg, lambda: make_segmenter(seg, args.device, args.dtype, getattr(args, "segmenter_dtype", None) or "auto"))
    return vlm, detector, segmenter


def check_output_folder(path: Path, flag: str = "--out") -> None:
    """``path`` may be created (or reused) as a folder: it is not a file and its nearest existing parent is writable."""
    path = Path(path)
    if path.exists() and not path.is_dir():
        raise ArgError(f"{flag} {path}: exists and is not a folder")
    parent = path
    while not parent.exists():
        parent = parent.parent
    if not parent.is_dir():
        raise ArgError(f"{flag} {path}: {parent} is a file")
    if not os.access(parent, os.W_OK | os.X_OK):
        raise ArgError(f"{flag} {path}: {parent} is not writable")


def check_new_folder(path: Path, flag: str = "--out") -> None:
    """``path`` does not exist yet (or is an empty folder), and can be created."""
    path = Path(path)
    if path.exists() and not (path.is_dir() and not any(path.iterdir())):
        raise ArgError(f"{flag} {path}: already exists; give a new folder")
    check_output_folder(path, flag)


def check_run_folder(path: Path, dataset: Path | None = None, flag: str = "--out") -> None:
    """An evaluation's ``--out``: new, empty, or a run folder (to resume); never the dataset or a folder inside it."""
    path = Path(path)
    check_output_folder(path, flag)
    if dataset is not None:
        d, p = Path(dataset).resolve(), path.resolve()
        if p == d or d in p.parents:
            raise ArgError(f"{flag} {path}: is inside the dataset folder {dataset}; put runs elsewhere")
    if path.is_dir() and any(path.iterdir()) and not (path / "run.json").is_file():
        raise ArgError(f"{flag} {path}: exists, is not empty and is not a run folder (no run.json)")
