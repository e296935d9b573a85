"""The routing prompt of the paper's appendix, parameterised by the grid."""

from __future__ import annotations


def _reading_order(cols: int, rows: int) -> str:
    names = {0: "Top-Row", rows - 1: "Bottom-Row"}
    parts = []
    for r in range(rows):
        label = names.get(r, "Middle-Row" if rows == 3 else f"Row-{r + 1}")
        cells = ", ".join(str(r * cols + c + 1) for c in range(cols))
        parts.append(f"{label} ({cells})")
    return ", ".join(parts)


def routing_prompt(task: str, cols: int = 4, rows: int = 3) -> str:
    """The system prompt of Recursive Visual Routing (appendix), for a ``cols x rows`` grid."""
    n = cols * rows
    grid = f"{cols}x{rows}"
    return f"""## Environment Setting
Given a panoramic image of a scene, the task is to decide which object to use and predict the part of the object that matches the provided task. The task instruction is "{task}". To assist your spatial reasoning, the image is overlaid with a *{grid} grid marked with large numbers 1 through {n}*. The grid follows a standard reading order: {_reading_order(cols, rows)}. These numbers serve as your spatial reference system.

## Your task
1. Identify the target object in the {grid} grid panoramic image according to the task instructions.
2. Accurately locate the grid boxes corresponding to the target object.
3. *STRICTLY* follow the output format, especially the JSON format.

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
{{"grid_boxes": [index1, index2, ...], "task": "the task instruction", "object_name": "the name of the object", "object_part": "the part of the object", "small": true/false}}
(grid_boxes are {grid} grid indices 1-{n}, e.g. [4, 5] or [5]; if the whole object is the target, object_part is the same as object_name.)
"""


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
