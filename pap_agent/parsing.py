"""Robust parsing of the VLM's routing answer.

The appendix prompt asks for free-text reasoning, then a JSON block with
``grid_boxes``, ``object_name``, ``object_part`` and ``small``. Real models
add code fences, copy the prompt's ``//`` comments, use single quotes,
trailing commas, strings for numbers and booleans, or answer with no JSON.
:func:`parse_routing_answer` turns any of these into a
:class:`RoutingDecision` or a :class:`ParseFailure` with its reason; it never
raises.
"""

from __future__ import annotations

import ast
import dataclasses
import json
import re
from typing import Any

from .failures import FailureKind

_TRUE = {"true", "yes", "y", "1", "small"}
_FALSE = {"false", "no", "n", "0", "none", "null", "", "not small"}


@dataclasses.dataclass(frozen=True)
class RoutingDecision:
    """A valid answer: 1-based cells (sorted, unique, in range), names, and whether the target is small."""

    cells: tuple[int, ...]
    object_name: str
    object_part: str
    small: bool
    reasoning: str = ""
    warnings: tuple[str, ...] = ()

    def to_dict(self) -> dict:
        return dataclasses.asdict(self)


@dataclasses.dataclass(frozen=True)
class ParseFailure:
    """Why an answer could not be used (``kind``: a :class:`~pap_agent.failures.FailureKind`)."""

    reason: str
    raw: str
    kind: FailureKind = FailureKind.UNPARSEABLE

    def to_dict(self) -> dict:
        return dict(reason=self.reason, raw=self.raw, kind=self.kind.value)


def _strip_comments(text: str) -> str:
    """Remove // and /* */ comments that sit outside JSON strings."""
    out, i, n, quote = [], 0, len(text), None
    while i < n:
        ch = text[i]
        if quote:
            out.append(ch)
            if ch == "\\" and i + 1 < n:
                out.append(text[i + 1])
                i += 2
                continue
            if ch == quote:
                quote = None
        elif ch in "\"'":
            quote = ch
            out.append(ch)
        elif text.startswith("//", i):
            while i < n and text[i] != "\n":
                i += 1
            continue
        elif text.startswith("/*", i):
            end = text.find("*/", i + 2)
            i = n if end < 0 else end + 2
            continue
        else:
            out.append(ch)
        i += 1
    return "".join(out)


def _balanced_objects(text: str) -> list[str]:
    """Every top-level ``{...}`` block, honouring strings."""
    blocks, depth, start, quote = [], 0, None, None
    i = 0
    while i < len(text):
        ch = text[i]
        if quote:
            if ch == "\\":
                i += 2
                continue
            if ch == quote:
                quote = None
        elif ch in "\"'" and depth > 0:
            quote = ch
        elif ch == "{":
            if depth == 0:
                start = i
            depth += 1
        elif ch == "}" and depth > 0:
            depth -= 1
            if depth == 0:
                blocks.append(text[start : i + 1])
        i += 1
    return blocks


def _loads_lenient(block: str) -> Any:
    cleaned = _strip_comments(block)
    cleaned = re.sub(r",\s*([}\]])", r"\1", cleaned)  # trailing commas
    try:
        return json.loads(cleaned)
    except json.JSONDecodeError:
        pass
    pythonish = re.sub(r"\btrue\b", "True", cleaned)
    pythonish = re.sub(r"\bfalse\b", "False", pythonish)
    pythonish = re.sub(r"\bnull\b", "None", pythonish)
    try:
        return ast.literal_eval(pythonish)
    except (ValueError, SyntaxError, MemoryError, RecursionError):
        return None


def _as_bool(value: Any) -> bool | None:
    if isinstance(value, bool):
        return value
    if isinstance(value, (int, float)):
        return bool(value)
    if isinstance(value, str):
        v = value.strip().lower()
        if v in _TRUE:
            return True
        if v in _FALSE:
            return False
    return None


def _as_cells(value: Any, num_cells: int) -> tuple[list[int], list[str]]:
    warnings: list[str] = []
    if isinstance(value, (int, float, str)):
        value = [value]
    if not isinstance(value, (list, tuple)):
        return [], [f"grid_boxes is not a list: {value!r}"]
    cells: list[int] = []
    for item in value:
        try:
            if isinstance(item, bool):
                raise ValueError
            num = float(str(item).strip().strip("#"))
            if num != int(num):
                raise ValueError
            cell = int(num)
        except (TypeError, ValueError):
            warnings.append(f"ignored non-integer cell {item!r}")
            continue
        if not 1 <= cell <= num_cells:
            warnings.append(f"ignored out-of-range cell {cell}")
            continue
        if cell in cells:
            warnings.append(f"ignored duplicate cell {cell}")
            continue
        cells.append(cell)
    return sorted(cells), warnings


def _find_json(text: str) -> tuple[dict | None, str]:
    """The routing dict in an answer, searching after '### Output', in code fences, then anywhere."""
    candidates: list[str] = []
    marker = re.search(r"#+\s*Output", text, flags=re.IGNORECASE)
    if marker:
        candidates += _balanced_objects(text[marker.end() :])
    for fence in re.findall(r"```(?:json)?\s*(.*?)```", text, flags=re.DOTALL | re.IGNORECASE):
        candidates += _balanced_objects(fence)
    candidates += _balanced_objects(text)
    for block in candidates:
        obj = _loads_lenient(block)
        if isinstance(obj, dict) and any(k in obj for k in ("grid_boxes", "object_name", "cells")):
            reasoning = text[: text.find(block)].strip()
            return obj, reasoning
    return None, text.strip()


def parse_routing_answer(text: Any, num_cells: int = 12, need_small: bool = True) -> RoutingDecision | ParseFailure:
    """Parse a VLM answer into a decision or a failure (never raises).

    Args:
      text: the model's raw answer.
      num_cells: cells in the grid shown (valid indices are ``1..num_cells``).
      need_small: whether ``small`` matters (only when one cell is chosen).
    """
    if not isinstance(text, str):
        return ParseFailure(reason=f"answer is not text ({type(text).__name__})", raw=repr(text), kind=FailureKind.NO_ANSWER)
    if not text.strip():
        return ParseFailure(reason="empty answer", raw=text, kind=FailureKind.NO_ANSWER)
    obj, reasoning = _find_json(text)
    if obj is None:
        return ParseFailure(reason="no JSON object with grid_boxes/object_name found", raw=text)
    lowered = {str(k).strip().lower(): v for k, v in obj.items()}
    cells, warnings = _as_cells(lowered.get("grid_boxes", lowered.get("cells")), num_cells)
    if not cells:
        return ParseFailure(reason="no valid grid cell in the answer" + (f" ({'; '.join(warnings)})" if warnings else ""), raw=text, kind=FailureKind.NO_CELLS)
    name = lowered.get("object_name")
    part = lowered.get("object_part")
    name = name.strip() if isinstance(name, str) else ""
    part = part.strip() if isinstance(part, str) else ""
    if not name and not part:
        return ParseFailure(reason="answer names no object (object_name and object_part missing)", raw=text, kind=FailureKind.NO_OBJECT)
    if not name:
        name, warnings = part, warnings + ["object_name missing: using object_part"]
    if not part:
        part, warnings = name, warnings + ["object_part missing: using object_name"]
    small = _as_bool(lowered.get("small"))
    if small is None:
        if need_small and len(cells) == 1 and "small" in lowered:
            warnings.append(f"unreadable small={lowered.get('small')!r}: taken as false")
        small = False
    return RoutingDecision(cells=tuple(cells), object_name=name, object_part=part, small=small, reasoning=reasoning, warnings=tuple(warnings))
