"""Parsing the VLM's routing answers: lenient (the default) or strict (the authors' parser).

Lenient
    Real models add code fences, copy the prompt's ``//`` comments, use single
    quotes, trailing commas, strings for numbers and booleans, or several JSON
    objects. The JSON is found and repaired by the ``json-repair`` library
    (after ``### Output`` first, then in code fences, then anywhere); only the
    schema coercion is ours: cells as integers in range (duplicates and bad
    entries dropped with a warning), ``small`` from booleans, numbers and
    words (``"false"`` is false), names from either field.
Strict (``parser="strict"``, EnVision-Research/PAP ``utils/agent_utils.py:13-42`` and ``run.py:326-333``)
    The text after the last ``"### Output\\n"``, the greedy ``\\{.*\\}`` match,
    ``json.loads``; ``small`` by truthiness (``"false"`` is true), cells as
    listed (order and duplicates kept), the object name defaulting to the task.

`parse_routing_answer` returns a `RoutingDecision` or a
`ParseFailure`; it never raises.
"""

from __future__ import annotations

import dataclasses
import json
import re
from typing import Any, Literal

from .failures import FailureKind

ParserKind = Literal["lenient", "strict"]

_TRUE = {"true", "yes", "y", "1", "small"}
_FALSE = {"false", "no", "n", "0", "none", "null", "", "not small"}
_MARKER = re.compile(r"#+\s*Output", flags=re.IGNORECASE)
_FENCE = re.compile(r"```(?:json)?\s*(.*?)```", flags=re.DOTALL | re.IGNORECASE)


@dataclasses.dataclass(frozen=True)
class RoutingDecision:
    """A usable answer: 1-based cells, names, and whether the target is small.

    With the lenient parser the cells are sorted, unique and in range; with
    the strict parser they are as listed.
    """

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
    """Why an answer could not be used.

    Attributes:
      reason: human-readable.
      raw: the answer.
      kind: a `FailureKind`.
      object_name: the object the answer named, if it named one.
      recoverable: False where the authors' code raises (strict parser on
        invalid JSON, or an unreadable single cell); True where it carries on
        (no JSON: it grounds on the ERP with the task as query; no cells: with
        the name).
    """

    reason: str
    raw: str
    kind: FailureKind = FailureKind.UNPARSEABLE
    object_name: str = ""
    recoverable: bool = True

    def to_dict(self) -> dict:
        return dict(reason=self.reason, raw=self.raw, kind=self.kind.value, object_name=self.object_name, recoverable=self.recoverable)


def json_objects(text: str) -> list[dict]:
    """Every JSON object (dict) found in ``text``, repaired with ``json-repair``, searched in order.

    Sections are tried after the last ``### Output`` marker, then inside code
    fences, then the whole text; objects nested in lists are flattened.
    """
    from json_repair import loads

    sections = []
    markers = list(_MARKER.finditer(text))
    if markers:
        sections.append(text[markers[-1].end() :])
    sections += _FENCE.findall(text)
    sections.append(text)
    out: list[dict] = []
    for section in sections:
        if "{" not in section:
            continue
        stack = [loads(section[section.index("{") :])]
        while stack:
            item = stack.pop(0)
            if isinstance(item, dict):
                out.append(item)
            elif isinstance(item, list):
                stack = list(item) + stack
    return out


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


def _as_cell(item: Any) -> int | None:
    if isinstance(item, bool):
        return None
    try:
        num = float(str(item).strip().strip("#"))
    except (TypeError, ValueError):
        return None
    return int(num) if num == int(num) else None


def _as_cells(value: Any, num_cells: int) -> tuple[list[int], list[str]]:
    warnings: list[str] = []
    if isinstance(value, (int, float, str)):
        value = [value]
    if not isinstance(value, (list, tuple)):
        return [], [f"grid_boxes is not a list: {value!r}"]
    cells: list[int] = []
    for item in value:
        cell = _as_cell(item)
        if cell is None:
            warnings.append(f"ignored non-integer cell {item!r}")
        elif not 1 <= cell <= num_cells:
            warnings.append(f"ignored out-of-range cell {cell}")
        elif cell in cells:
            warnings.append(f"ignored duplicate cell {cell}")
        else:
            cells.append(cell)
    return sorted(cells), warnings


def _text(value: Any) -> str:
    return value.strip() if isinstance(value, str) else ""


def _lenient(text: str, num_cells: int, cells_key: str, need_object: bool, default_name: str) -> RoutingDecision | ParseFailure:
    keys = (cells_key, "cells", "object_name", "object_part")
    found = next((o for o in json_objects(text) if any(str(k).strip().lower() in keys for k in o)), None)
    if found is None:
        return ParseFailure(f"no JSON object with {cells_key}/object_name found", text)
    obj = {str(k).strip().lower(): v for k, v in found.items()}
    marker = list(_MARKER.finditer(text))
    reasoning = (text[: marker[-1].start()] if marker else text[: text.find("{")]).strip()
    name, part = _text(obj.get("object_name")), _text(obj.get("object_part"))
    cells, warnings = _as_cells(obj.get(cells_key, obj.get("cells")), num_cells)
    if not cells:
        return ParseFailure("no valid grid cell in the answer" + (f" ({'; '.join(warnings)})" if warnings else ""), text, FailureKind.NO_CELLS, name or part)
    if not name and not part:
        if need_object:
            return ParseFailure("answer names no object (object_name and object_part missing)", text, FailureKind.NO_OBJECT)
        name = part = default_name
    if not name:
        name, warnings = part, warnings + ["object_name missing: using object_part"]
    if not part:
        part, warnings = name, warnings + ["object_part missing: using object_name"]
    small = _as_bool(obj.get("small"))
    if small is None:
        if len(cells) == 1 and "small" in obj:
            warnings.append(f"unreadable small={obj.get('small')!r}: taken as false")
        small = False
    return RoutingDecision(tuple(cells), name, part, small, reasoning, tuple(warnings))


def _strict(text: str, num_cells: int, cells_key: str, default_name: str) -> RoutingDecision | ParseFailure:
    section = text.split("### Output\n")[-1]
    match = re.search(r"\{.*\}", section, re.DOTALL)
    if not match:
        return ParseFailure("no JSON object after '### Output' (strict parser)", text)
    try:
        data = json.loads(match.group(0))
    except json.JSONDecodeError as e:
        return ParseFailure(f"invalid JSON (strict parser; the authors' code raises here): {e.msg}", text, recoverable=False)
    if not isinstance(data, dict):
        return ParseFailure("the JSON is not an object (strict parser)", text, recoverable=False)
    name = data.get("object_name", default_name)
    name = name if isinstance(name, str) else str(name)
    listed = data.get(cells_key, [])
    if not isinstance(listed, (list, tuple, str)):
        return ParseFailure(f"{cells_key} is not a list: {listed!r} (strict parser; the authors' code raises here)", text, recoverable=False)
    listed = list(listed)
    if not listed:
        return ParseFailure(f"{cells_key} is empty or missing", text, FailureKind.NO_CELLS, name)
    cells = [_as_cell(c) for c in listed]
    if len(cells) == 1 and (cells[0] is None or not 1 <= cells[0] <= num_cells):
        return ParseFailure(f"unusable single cell {listed[0]!r} (strict parser; the authors' code raises or looks at an undefined cell)", text, FailureKind.NO_CELLS, name, recoverable=False)
    warnings = tuple(f"ignored unusable cell {c!r}" for c, v in zip(listed, cells, strict=True) if v is None or not 1 <= v <= num_cells)
    kept = tuple(v for v in cells if v is not None and 1 <= v <= num_cells)
    if not kept:
        return ParseFailure(f"no usable cell in {listed!r}", text, FailureKind.NO_CELLS, name)
    part = data.get("object_part", name)
    return RoutingDecision(kept, name, part if isinstance(part, str) else name, bool(data.get("small", False)), section[: match.start()].strip(), warnings)


def parse_routing_answer(
    text: Any,
    num_cells: int = 12,
    *,
    parser: ParserKind = "lenient",
    cells_key: str = "grid_boxes",
    need_object: bool = True,
    default_name: str = "",
) -> RoutingDecision | ParseFailure:
    """Parse a VLM answer into a decision or a failure (never raises).

    Args:
      text: the model's raw answer.
      num_cells: cells in the grid shown (valid indices are ``1..num_cells``).
      parser: ``"lenient"`` or ``"strict"`` (module docstring).
      cells_key: the key holding the cells (``"sub_grid_boxes"`` for the
        authors' round-2 prompt).
      need_object: whether an answer without a name fails (the round-2 prompt
        asks for cells only; ``default_name`` is used then).
      default_name: the name when the answer gives none (the strict parser
        always falls back to it, as the authors' code falls back to the task).
    """
    if not isinstance(text, str):
        return ParseFailure(f"answer is not text ({type(text).__name__})", repr(text), FailureKind.NO_ANSWER)
    if not text.strip():
        return ParseFailure("empty answer", text, FailureKind.NO_ANSWER)
    if parser == "strict":
        return _strict(text, num_cells, cells_key, default_name)
    if parser != "lenient":
        raise ValueError(f"parser must be 'lenient' or 'strict', got {parser!r}")
    return _lenient(text, num_cells, cells_key, need_object, default_name)
