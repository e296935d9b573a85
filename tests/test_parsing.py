import pytest

from pap_agent.parsing import ParseFailure, RoutingDecision, parse_routing_answer

GOOD = '### Thinking\nThe chair is in 6.\n### Output\n{"grid_boxes": [6], "task": "sit", "object_name": "chair", "object_part": "seat", "small": false}'


@pytest.mark.parametrize(
    "answer, cells, small",
    [
        (GOOD, (6,), False),
        ('```json\n{"grid_boxes": [4, 5], "object_name": "sofa", "object_part": "sofa", "small": false}\n```', (4, 5), False),
        ('{ "grid_boxes": [4, 5], // e.g., [4, 5]\n "object_name": "sofa", // name\n "object_part": "cushion", "small": true }', (4, 5), True),
        ("{'grid_boxes': [7], 'object_name': 'mug', 'object_part': 'handle', 'small': True}", (7,), True),
        ('{"grid_boxes": [3, 2,], "object_name": "tv", "object_part": "tv", "small": "false",}', (2, 3), False),
        ('{"grid_boxes": ["5", "6"], "object_name": "door", "small": "true"}', (5, 6), True),
        ('{"grid_boxes": [5, 5, 13, 0, "x"], "object_name": "lamp", "object_part": "switch", "small": false}', (5,), False),
        ('{"grid_boxes": 9, "object_name": "bin", "object_part": "lid", "small": "no"}', (9,), False),
        ("Thinking...\n### Output\n{\"grid_boxes\": [1], \"object_name\": \"clock\", \"object_part\": \"clock\", \"small\": \"maybe\"}", (1,), False),
        ('{"example": 1} then {"grid_boxes": [2], "object_name": "fan", "object_part": "fan", "small": false}', (2,), False),
    ],
)
def test_parse_variants(answer, cells, small):
    d = parse_routing_answer(answer, 12)
    assert isinstance(d, RoutingDecision), d
    assert d.cells == cells and d.small is small and d.object_name


def test_missing_fields_fall_back():
    d = parse_routing_answer('{"grid_boxes": [3], "object_part": "handle"}')
    assert isinstance(d, RoutingDecision) and d.object_name == "handle" and d.warnings
    d2 = parse_routing_answer(GOOD.replace('"small": false', '"small": "false"'))
    assert d2.small is False  # the authors' code reads the string "false" as true


@pytest.mark.parametrize(
    "answer, reason",
    [
        ("", "empty"),
        ("I think it is the chair in cell six.", "no JSON"),
        ('{"grid_boxes": [], "object_name": "chair"}', "no valid grid cell"),
        ('{"grid_boxes": [13, 14], "object_name": "chair"}', "out-of-range"),
        ('{"grid_boxes": [2]}', "names no object"),
        (None, "not text"),
        ("{broken json", "no JSON"),
    ],
)
def test_parse_failures_have_reasons(answer, reason):
    f = parse_routing_answer(answer)
    assert isinstance(f, ParseFailure) and reason in f.reason
