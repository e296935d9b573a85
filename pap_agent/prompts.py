"""The routing prompts: the paper's appendix prompt (with the CoT and text-grid ablations) and the authors' released ones.

`routing_messages` is the one entry point: it returns what goes to the
VLM for a routing round (system text or None, user text), following the
config's ``routing_prompt``, ``chain_of_thought``, ``grid_style``,
``message_layout`` and ``sub_route_prompt``.
"""

from __future__ import annotations

import functools
from importlib import resources

from .config import PapConfig

RELEASED_PROMPT_FILE = "visual_grid_prompting_released.md"
"""The authors' ``system_prompt/visual_grid_prompting.md`` (EnVision-Research/PAP at 59f8984), byte for byte."""


@functools.cache
def released_routing_template() -> str:
    """The authors' released routing prompt with its ``TASK`` placeholder (for a 4x3 grid)."""
    return resources.files("pap_agent").joinpath("prompt_texts", RELEASED_PROMPT_FILE).read_text(encoding="utf-8")


def _reading_order(cols: int, rows: int) -> str:
    names = {0: "Top-Row", rows - 1: "Bottom-Row"}
    parts = []
    for r in range(rows):
        label = names.get(r, "Middle-Row" if rows == 3 else f"Row-{r + 1}")
        cells = ", ".join(str(r * cols + c + 1) for c in range(cols))
        parts.append(f"{label} ({cells})")
    return ", ".join(parts)


def text_grid_description(cols: int, rows: int) -> str:
    """The grid in words, for the text-only ablation: each cell's share of the width and height."""
    lines = []
    for r in range(rows):
        for c in range(cols):
            x0, x1 = round(100 * c / cols), round(100 * (c + 1) / cols)
            y0, y1 = round(100 * r / rows), round(100 * (r + 1) / rows)
            lines.append(f"- Cell {r * cols + c + 1}: horizontally {x0}% to {x1}% of the image width (from the left), vertically {y0}% to {y1}% of its height (from the top).")
    return "\n".join(lines)


def routing_prompt(task: str, cols: int = 4, rows: int = 3, *, chain_of_thought: bool = True, text_grid: bool = False) -> str:
    """The Recursive Visual Routing prompt of the paper's appendix for a ``cols x rows`` grid.

    Args:
      task: the task instruction, quoted in the prompt.
      cols: the grid's columns.
      rows: the grid's rows.
      chain_of_thought: ask for step-by-step reasoning (``### Thinking``) before
        the JSON; ``False`` keeps the rules and asks for the JSON only (the
        paper's CoT ablation).
      text_grid: no grid is drawn on the image; the cells are described in
        words instead (the paper's "textual spatial description" ablation).
    """
    n = cols * rows
    grid = f"{cols}x{rows}"
    if text_grid:
        reference = (
            f"To assist your spatial reasoning, the image is divided into a *{grid} grid of equal cells numbered 1 through {n}* "
            f"(no lines or numbers are drawn on the image). The grid follows a standard reading order: {_reading_order(cols, rows)}. "
            f"The cells are:\n{text_grid_description(cols, rows)}\nThese numbers serve as your spatial reference system."
        )
    else:
        reference = (
            f"To assist your spatial reasoning, the image is overlaid with a *{grid} grid marked with large numbers 1 through {n}*. "
            f"The grid follows a standard reading order: {_reading_order(cols, rows)}. These numbers serve as your spatial reference system."
        )
    json_line = '{"grid_boxes": [index1, index2, ...], "task": "the task instruction", "object_name": "the name of the object", "object_part": "the part of the object", "small": true/false}'
    note = f"(grid_boxes are {grid} grid indices 1-{n}, e.g. [4, 5] or [5]; if the whole object is the target, object_part is the same as object_name.)"
    head = f"""## Environment Setting
Given a panoramic image of a scene, the task is to decide which object to use and predict the part of the object that matches the provided task. The task instruction is "{task}". {reference}

## Your task
1. Identify the target object in the {grid} grid panoramic image according to the task instructions.
2. Accurately locate the grid boxes corresponding to the target object.
3. *STRICTLY* follow the output format, especially the JSON format.
"""
    if not chain_of_thought:
        return head + f"""
## Rules
- Choose the object that best matches the task; give its name "object_name" and the part to interact with "object_part". If there are multiple similar objects in the image, make "object_name" or "object_part" uniquely identifiable by adding additional descriptions.
- List *ALL* grid boxes that contain any part of the target object. If the object's body or edges cross the edge line, include all grid boxes on both sides of the line.
- When the target object occupies *only ONE* grid box, set "small" to true if it is small compared to other normal objects, making it difficult to precisely segment for the task.

## Output format:
Answer with the JSON only, no reasoning:
### Output
{json_line}
{note}
"""
    return head + f"""
## Follow these reasoning steps:
1. *Step 1 Identify the Target*
   - First identify the target to use from the scene that best matches the provided task.
   - Then, identify the key components of this object in the image (e.g., shape, features, possible points of interaction).
   - Finally, analyze the object and the task instruction, provide the final answer "object_name" or a more specific part of the object "object_part".
   - *Rule*: If there are multiple similar objects in the image, please make sure your "object_name" or "object_part" is uniquely identifiable and clearly distinguishable from the other similar objects by adding additional descriptions.
2. *Step 2 Spatial Occupancy (Grid Mapping)*
   - Closely observe the *{grid} grid numbering (1-{n})*.
   - List *ALL* grid boxes that contain any part of the target object.
   - *Rule*: If the object's body or edges cross the edge line, include all grid boxes on both sides of the line.
3. *Step 3 Clarity Analysis (Small Object Refinement)*
   - When the target object occupies *only ONE* grid box, judge whether the object appears *small*.
   - *Rule*: An object is "small" compared to other normal objects, making it difficult to precisely segment for the task.
4. *Step 4 Output*
   - Output the result in a structured JSON format. *STRICTLY* follow the output format.

## Output format:
### Thinking
Thinking process 1. Identify the target object. 2. Identify the number of grid boxes. 3. Identify whether the target object is small.
### Output
{json_line}
{note}
"""


def released_sub_prompt(cell: int, task: str, object_name: str, cols: int = 4, rows: int = 3) -> str:
    """The authors' round-2 prompt (``run.py:361-366``): which sub-cells of the zoomed cell hold the target."""
    n = cols * rows
    return (
        f"This image is a zoomed-in crop of grid box {cell} from a panoramic scene. "
        f"A {cols}\u00d7{rows} sub-grid (1-{n}) is overlaid. Task: {task}. Target object: {object_name}. "
        f"Identify which sub-grid cell(s) (1-{n}) contain the target object. "
        f'Output JSON: {{"sub_grid_boxes": [index1, index2, ...]}}'
    )


def routing_messages(task: str, config: PapConfig, depth: int, *, parent_cell: int | None = None, object_name: str = "") -> tuple[str | None, str]:
    """``(system, user_text)`` of routing round ``depth`` (0 = the whole panorama).

    Deeper rounds with ``sub_route_prompt="released"`` send the authors' short
    prompt about ``parent_cell`` and ``object_name``; otherwise every round
    sends the routing prompt, laid out by ``message_layout``: ``"system"`` puts
    it in a system turn and the task in the user turn; ``"user"`` sends one user
    turn with the prompt (task substituted), as the authors do.
    """
    cols, rows = config.grid_cols, config.grid_rows
    if depth > 0 and config.sub_route_prompt == "released":
        return None, released_sub_prompt(parent_cell or 0, task, object_name, cols, rows)
    if config.routing_prompt == "released":  # PapConfig checks it is a drawn 4x3 grid with CoT
        prompt = released_routing_template().replace("TASK", task)
    else:
        prompt = routing_prompt(task, cols, rows, chain_of_thought=config.chain_of_thought, text_grid=config.grid_style == "text")
    if config.message_layout == "user":
        return None, prompt
    return prompt, f"The task instruction is: {task}"


ROUTING_JSON_SCHEMA = {
    "type": "object",
    "properties": {
        "thinking": {"type": "string"},
        "grid_boxes": {"type": "array", "items": {"type": "integer"}},
        "task": {"type": "string"},
        "object_name": {"type": "string"},
        "object_part": {"type": "string"},
        "small": {"type": "boolean"},
    },
    "required": ["thinking", "grid_boxes", "object_name", "object_part", "small"],
}
"""Schema for servers with constrained decoding; ``thinking`` keeps the free-text reasoning."""
