"""The ``official`` preset against the authors' code (EnVision-Research/PAP at 59f8984), one step at a time.

Each test drives a query through scripted backends that record what they
receive, and asserts what the authors' code does at that step (file:line of
their code in the test names' docstrings). The references for drawing,
resizing, JPEG, camera rays and the SAM-2 crop are small transcriptions of
their arithmetic, so a change of ours that departs from theirs fails here.
"""

import hashlib
import io
import json
import math

import numpy as np
import pytest
from PIL import Image, ImageDraw

from pap_agent import get_preset, predict
from pap_agent.backends.base import Detections
from pap_agent.backends.scripted import BoxSegmenter, ScriptedVLM, box_mask
from pap_agent.failures import FailureKind
from pap_agent.grid_prompt import draw_grid, grid_font
from pap_agent.prompts import released_routing_template, routing_prompt
from pap_agent.synth import SynthObject, make_scene

HW = (500, 1000)
TASK = "I want to sit down."
OFFICIAL = get_preset("official")
PAPER = get_preset("paper")


@pytest.fixture(scope="module")
def erp():
    image, _ = make_scene(HW, [SynthObject("red chair", -45, 0, 20, 20, color=(230, 30, 30))], seed=3)
    return image


def out(cells, name="red chair", small=False, **extra):
    return "### Thinking\nok\n### Output\n" + json.dumps(dict(grid_boxes=cells, task=TASK, object_name=name, small=small, **extra))


class RecordingDetector:
    """Answers every query with fixed detections (a box and a point in the view's middle by default)."""

    def __init__(self, make=None):
        self.calls = []
        self.make = make or (lambda w, h, q: Detections([[0.4 * w, 0.4 * h, 0.6 * w, 0.6 * h]], [1.0], [[0.5 * w, 0.5 * h]], q))

    def detect(self, image, query):
        self.calls.append(dict(image=image, query=query))
        return self.make(image.shape[1], image.shape[0], query)


class RecordingSegmenter(BoxSegmenter):
    """Fills the prompts' boxes and records the image, prompts and multimask policy it was given."""

    def __init__(self):
        self.calls = []

    def segment(self, image, prompts, *, multimask="auto"):
        self.calls.append(dict(shape=image.shape[:2], prompts=prompts, multimask=multimask))
        return super().segment(image, prompts, multimask=multimask)


def run(erp, config, answers, detector=None):
    vlm, det, seg = ScriptedVLM(answers), detector or RecordingDetector(), RecordingSegmenter()
    pred = predict(erp, TASK, config, vlm=vlm, detector=det, segmenter=seg)
    return pred, vlm, det, seg


# --- references transcribed from the authors' code --------------------------------------------------------------


def authors_grid(img: np.ndarray, font_size=50, line_thickness=5, cols=4, rows=3) -> np.ndarray:
    """``utils/pano_utils.py:240-286`` (draw_grid) with the font our authors' look resolves."""
    pil = Image.fromarray(img).copy()
    draw = ImageDraw.Draw(pil)
    w, h = pil.size
    cell_h, cell_w = h // rows, w // cols
    for i in range(1, cols):
        draw.line([(i * cell_w, 0), (i * cell_w, h)], fill="white", width=line_thickness)
    for i in range(1, rows):
        draw.line([(0, i * cell_h), (w, i * cell_h)], fill="white", width=line_thickness)
    font, _ = grid_font(font_size, "", "authors")
    for i in range(rows * cols):
        cx = (i % cols) * cell_w + cell_w // 2
        cy = (i // cols) * cell_h + cell_h // 2
        draw.text((cx, cy), str(i + 1), fill="black", font=font, anchor="mm", stroke_width=font_size // 25)
    return np.asarray(pil)


def authors_jpeg(img: np.ndarray) -> np.ndarray:
    """``run.py:84-93``: ``image.save(buf, format='JPEG')`` (quality 75), as the server decodes it."""
    buf = io.BytesIO()
    Image.fromarray(img).save(buf, format="JPEG")
    return np.asarray(Image.open(buf).convert("RGB"))


def authors_small(erp: np.ndarray) -> np.ndarray:
    """``run.py:875``: the full panorama resized to 2000x1000 with PIL LANCZOS."""
    return np.asarray(Image.fromarray(erp).resize((2000, 1000), Image.LANCZOS))


def authors_cell_centre(cell, sub=None, cols=4, rows=3):
    """``utils/pano_utils.py:68-83``: (t_lon, t_lat) in radians of a cell or of a sub-cell of it."""
    r, c = (cell - 1) // cols, (cell - 1) % cols
    lat_step, lon_step = math.pi / rows, 2 * math.pi / cols
    t_lat, t_lon = ((rows - 1) / 2 - r) * lat_step, (c - (cols - 1) / 2) * lon_step
    if sub is not None:
        sr, sc = (sub - 1) // cols, (sub - 1) % cols
        t_lat += ((rows - 1) / 2 - sr) * (lat_step / rows)
        t_lon += (sc - (cols - 1) / 2) * (lon_step / cols)
    return t_lon, t_lat


def authors_view_rays(t_lon, t_lat, fov_deg, n=1200, pixels=((0, 0), (599, 600), (1199, 0), (300, 1100))):
    """World directions (panogeo frame) of view pixels by ``extract_fov`` after ``process_panorama``."""
    hr = math.radians(fov_deg / 2)
    R = np.array([[math.cos(t_lon), -math.sin(t_lon), 0], [math.sin(t_lon), math.cos(t_lon), 0], [0, 0, 1]]) @ np.array(
        [[math.cos(t_lat), 0, -math.sin(t_lat)], [0, 1, 0], [math.sin(t_lat), 0, math.cos(t_lat)]]
    )
    rays = []
    for u, v in pixels:
        px, py = (2 * u / (n - 1) - 1) * math.tan(hr), (1 - 2 * v / (n - 1)) * math.tan(hr)
        lon, lat = math.atan(px), math.atan(py * math.cos(math.atan(px)))
        v_out = np.array([math.cos(lat) * math.cos(lon), math.cos(lat) * math.sin(lon), math.sin(lat)])
        x, y, z = R @ v_out  # the authors' frame: x forward, y right, z up
        rays.append([y, z, x])  # panogeo: x right, y up, z forward
    return np.array(rays)


def authors_sam_crop(image_wh, bboxes, points):
    """``run.py:440-533`` (crop_image_for_sam2): the crop box."""
    W, H = image_wh
    all_x = [v for b in bboxes for v in (b[0], b[2])] + [p[0] for p in points]
    all_y = [v for b in bboxes for v in (b[1], b[3])] + [p[1] for p in points]
    min_x, max_x, min_y, max_y = min(all_x), max(all_x), min(all_y), max(all_y)
    long_side = max(max_x - min_x, max_y - min_y)
    half = (long_side + 2 * max(100, long_side * 0.2)) / 2
    cx, cy = (min_x + max_x) / 2, (min_y + max_y) / 2
    x1, y1, x2, y2 = int(cx - half), int(cy - half), int(cx + half), int(cy + half)
    if x1 < 0:
        x1, x2 = x1 - x1, x2 - x1
    if y1 < 0:
        y1, y2 = y1 - y1, y2 - y1
    if x2 > W:
        x1, x2 = x1 - (x2 - W), x2 - (x2 - W)
    if y2 > H:
        y1, y2 = y1 - (y2 - H), y2 - (y2 - H)
    return max(0, x1), max(0, y1), min(W, x2), min(H, y2)


# --- the steps ----------------------------------------------------------------------------------------------------


def test_grid_drawing_matches_the_authors_draw_grid(erp):
    """utils/pano_utils.py:240-286, run.py:175-176: white 5 px lines at w//4, h//3 multiples, bold black numbers."""
    img = authors_small(erp)
    np.testing.assert_array_equal(draw_grid(img, OFFICIAL), authors_grid(img))
    odd = np.full((1000, 2002, 3), 90, np.uint8)  # 2002 // 4 = 500: lines at 500, 1000, 1500 (paper: 1001, 1502)
    np.testing.assert_array_equal(draw_grid(odd, OFFICIAL), authors_grid(odd))
    assert not np.array_equal(draw_grid(odd, PAPER), authors_grid(odd))


def test_round1_image_is_lanczos_from_full_resolution_sent_as_jpeg_q75(erp):
    """run.py:654, 875, 84-93: LANCZOS to 2000x1000 from the full panorama, uploaded as PIL's default JPEG."""
    _, vlm, _, _ = run(erp, OFFICIAL, [out([6])])
    np.testing.assert_array_equal(vlm.calls[0]["image"], authors_jpeg(authors_grid(authors_small(erp))))
    _, vlm_paper, _, _ = run(erp, PAPER, [out([6])])
    sent = vlm_paper.calls[0]["image"]
    assert sent.shape == (1000, 2000, 3) and not np.array_equal(sent, vlm.calls[0]["image"])
    from pap_agent.imaging import as_source
    from pap_agent.routing import first_route_image

    np.testing.assert_array_equal(sent, draw_grid(first_route_image(as_source(erp), PAPER), PAPER))  # paper: lossless
    assert np.abs(sent.astype(int) - authors_jpeg(sent).astype(int)).mean() > 0.1  # so JPEG would have changed it


def test_round1_image_of_a_large_jpeg_comes_from_the_full_decode(tmp_path):
    """run.py:651-654: ``Image.open(path).convert("RGB")`` then LANCZOS; the paper decodes only at the needed scale."""
    from pap_agent.imaging import PanoramaSource
    from pap_agent.routing import first_route_image

    rng = np.random.default_rng(0)
    big = np.kron(rng.integers(0, 255, (128, 256, 3)), np.ones((16, 16, 1))).astype(np.uint8)  # 4096x2048, sharp edges
    path = tmp_path / "big.jpg"
    Image.fromarray(big).save(path, quality=90)
    full = np.asarray(Image.open(path).convert("RGB"))
    official = first_route_image(PanoramaSource(path), OFFICIAL)
    np.testing.assert_array_equal(official, authors_small(full))
    assert np.abs(first_route_image(PanoramaSource(path), PAPER).astype(int) - official).mean() > 0.5


def test_routing_prompt_is_the_released_file_in_one_user_turn(erp):
    """system_prompt/visual_grid_prompting.md; run.py:111-127, 318: one user turn, TASK substituted."""
    template = released_routing_template()
    assert hashlib.sha256(template.encode("utf-8")).hexdigest() == "7ddc6ebbf724375a2ebd51e495b60fbdd643e14c0b8b73925e434b619da64def"
    assert "object_part" not in template and "// e.g." in template and "Identify Target Object" in template
    _, vlm, _, _ = run(erp, OFFICIAL, [out([6])])
    assert vlm.calls[0]["system"] is None and vlm.calls[0]["prompt"] == template.replace("TASK", TASK)
    _, vlm_paper, _, _ = run(erp, PAPER, [out([6])])
    assert vlm_paper.calls[0]["system"] == routing_prompt(TASK) and vlm_paper.calls[0]["prompt"] == f"The task instruction is: {TASK}"


def test_strict_parser_fails_on_copied_comments_where_the_lenient_one_reads_them(erp):
    """utils/agent_utils.py:13-42: json.loads raises on the prompt's // comment; the sample ends with no mask."""
    answer = '### Output\n{\n "grid_boxes": [6], // e.g., [4, 5]\n "task": "sit", "object_name": "red chair", "small": false\n}'
    pred, _, det, _ = run(erp, OFFICIAL, [answer])
    assert pred.failure.kind == FailureKind.UNPARSEABLE and not pred.mask.any() and not det.calls
    pred_paper, _, _, _ = run(erp, PAPER, [answer])
    assert pred_paper.failure is None and pred_paper.routing.cells == (6,)


def test_string_false_is_small_for_the_authors(erp):
    """run.py:332-336: ``refine = data.get("small")`` by truthiness: "false" recurses."""
    pred, vlm, _, _ = run(erp, OFFICIAL, [out([6], small="false"), '{"sub_grid_boxes": [6]}'])
    assert len(vlm.calls) == 2 and pred.routing.depth == 2
    _, vlm_paper, _, _ = run(erp, PAPER, [out([6], small="false")])
    assert len(vlm_paper.calls) == 1


def test_no_json_grounds_on_the_erp_with_the_question(erp):
    """run.py:326-329, 995-1008: no JSON: the detector runs on the 2000x1000 image with the question as query."""
    pred, vlm, det, _ = run(erp, OFFICIAL, ["I think it is the red chair in cell six."])
    assert [c["query"] for c in det.calls] == [TASK]
    np.testing.assert_array_equal(det.calls[0]["image"], authors_small(erp))
    assert pred.routing.erp_query == TASK and pred.mask.any() and pred.failure is None
    pred_paper, _, det_paper, _ = run(erp, PAPER, ["I think it is the red chair in cell six."])
    assert pred_paper.failure.kind == FailureKind.UNPARSEABLE and not det_paper.calls


def test_no_cells_grounds_on_the_erp_with_the_name(erp):
    """run.py:995-1000: valid JSON with no cells: the ERP with the object name."""
    pred, _, det, _ = run(erp, OFFICIAL, [out([])])
    assert [c["query"] for c in det.calls] == ["red chair"] and det.calls[0]["image"].shape == (1000, 2000, 3)
    assert pred.mask.any()


def test_several_cells_ground_on_the_routing_image(erp):
    """run.py:995-1008: several cells: no view; the 2000x1000 image, mask resized to the panorama with nearest."""
    pred, _, det, seg = run(erp, OFFICIAL, [out([5, 6])])
    assert pred.gaze.cameras is None and len(det.calls) == 1
    np.testing.assert_array_equal(det.calls[0]["image"], authors_small(erp))
    assert pred.mask.shape == HW and pred.mask.any()


def test_round2_image_prompt_and_kept_name(erp):
    """run.py:336-375: the cell cut from the 2000x1000 image (500x333) upscaled to 2000x1000; the sub_grid_boxes prompt."""
    pred, vlm, det, _ = run(erp, OFFICIAL, [out([6], small=True), '{"sub_grid_boxes": [7]}'])
    small = authors_small(erp)
    cell = np.asarray(Image.fromarray(small).crop((500, 333, 1000, 666)).resize((2000, 1000), Image.LANCZOS))
    np.testing.assert_array_equal(vlm.calls[1]["image"], authors_jpeg(authors_grid(cell)))
    expected = (
        "This image is a zoomed-in crop of grid box 6 from a panoramic scene. "
        f"A 4\u00d73 sub-grid (1-12) is overlaid. Task: {TASK}. Target object: red chair. "
        "Identify which sub-grid cell(s) (1-12) contain the target object. "
        'Output JSON: {"sub_grid_boxes": [index1, index2, ...]}'
    )
    assert vlm.calls[1]["prompt"] == expected and vlm.calls[1]["system"] is None
    assert [c["query"] for c in det.calls] == ["red chair"]  # round-1 name kept


@pytest.mark.parametrize("sub_answer, fov, sub", [('{"sub_grid_boxes": [7]}', 60, 7), ('{"sub_grid_boxes": [7, 8]}', 90, None), ("no idea", 90, None)])
def test_views_are_fixed_fov_squares_on_the_cell_or_sub_cell(erp, sub_answer, fov, sub):
    """run.py:925-932, pano_utils.py:57-181: 90 degrees on the cell, 60 on a single sub-cell, else the cell again."""
    pred, _, _, _ = run(erp, OFFICIAL, [out([6], small=True), sub_answer])
    cam = pred.gaze.cameras[0]
    assert (cam.width, cam.height, cam.convention) == (1200, 1200, "centers")
    t_lon, t_lat = authors_cell_centre(6, sub)
    pixels = ((0, 0), (599, 600), (1199, 0), (300, 1100))
    ours = np.asarray(cam.pixel_rays())[[v for _, v in pixels], [u for u, _ in pixels]]
    np.testing.assert_allclose(ours, authors_view_rays(t_lon, t_lat, fov, pixels=pixels), atol=1e-6)


def test_detection_query_is_the_name_only(erp):
    """run.py:397-422: categories=[object_name]; no fallback queries."""
    nothing = RecordingDetector(lambda w, h, q: Detections(query=q))
    pred, _, _, _ = run(erp, OFFICIAL, [out([6], name="old red chair", object_part="seat")], nothing)
    assert [c["query"] for c in nothing.calls] == ["old red chair"]
    assert pred.failure.kind == FailureKind.NOTHING_DETECTED and not pred.mask.any()
    paper_det = RecordingDetector(lambda w, h, q: Detections(query=q))
    run(erp, PAPER, [out([6], name="old red chair", object_part="seat")], paper_det)
    assert [c["query"] for c in paper_det.calls] == ["old red chair", "seat", "red chair", "chair"]


def test_only_detections_named_exactly_with_a_box_and_a_point_are_kept(erp):
    """run.py:405-424: predictions[description] only; both bboxes and points required."""

    def mixed(w, h, q):
        return Detections([[10, 10, 200, 200], [300, 300, 500, 500]], [1, 1], [[50, 50]], q, box_names=("red chair", "chair"), point_names=("red chair",))

    pred, _, _, seg = run(erp, OFFICIAL, [out([6])], RecordingDetector(mixed))
    (call,) = seg.calls
    assert len(call["prompts"]) == 1 and pred.views[0].grounding.kept.box_names == ("red chair",)
    boxes_only = RecordingDetector(lambda w, h, q: Detections([[10, 10, 200, 200]], [1], query=q))
    pred2, _, _, seg2 = run(erp, OFFICIAL, [out([6])], boxes_only)
    assert pred2.failure.kind == FailureKind.NOTHING_DETECTED and not seg2.calls
    pred3, _, _, _ = run(erp, PAPER, [out([6])], boxes_only)
    assert pred3.mask.any()  # the paper keeps a box without a point


def test_boxes_are_zipped_with_points_and_sam2_sees_the_authors_crop(erp):
    """run.py:567-577 (zip of boxes and points, best of three masks, OR), run.py:440-533 (the crop)."""
    boxes = [[100, 150, 300, 400], [700, 700, 900, 1100], [1000, 100, 1100, 200]]
    points = [[1050, 150], [200, 300]]  # point 0 lies in box 2, but the authors pair it with box 0

    pred, _, _, seg = run(erp, OFFICIAL, [out([6])], RecordingDetector(lambda w, h, q: Detections(boxes, [1, 1, 1], points, q)))
    (call,) = seg.calls
    x0, y0, x1, y1 = authors_sam_crop((1200, 1200), boxes, points)
    assert call["shape"] == (y1 - y0, x1 - x0) and call["multimask"] == "best"
    assert len(call["prompts"]) == 2
    for prompt, box, point in zip(call["prompts"], boxes, points):
        np.testing.assert_allclose(prompt.box, np.subtract(box, [x0, y0, x0, y0]))
        np.testing.assert_allclose(prompt.points, [np.subtract(point, [x0, y0])])
    view_mask = pred.views[0].grounding.mask
    expected = np.zeros((1200, 1200), bool)
    for b in boxes[:2]:
        expected |= box_mask(b, 1200, 1200) & box_mask([x0, y0, x1, y1], 1200, 1200)
    np.testing.assert_array_equal(view_mask, expected)

    _, _, _, seg_paper = run(erp, PAPER, [out([6])], RecordingDetector(lambda w, h, q: Detections(boxes, [1, 1, 1], points, q)))
    (paper_call,) = seg_paper.calls
    assert paper_call["multimask"] == "auto" and len(paper_call["prompts"]) == 3
    # the paper pairs each point with the box it lies in
    np.testing.assert_allclose(paper_call["prompts"][2].points, [points[0]])
    np.testing.assert_allclose(paper_call["prompts"][0].points, [points[1]])


@pytest.mark.parametrize("box", [[5, 5, 60, 40], [1100, 1150, 1195, 1199], [0, 0, 1200, 1200]])
def test_sam_crop_matches_the_authors_arithmetic(box):
    from pap_agent.grounding import detections_crop

    det = Detections([box], [1], [[box[0] + 3, box[1] + 2]])
    assert detections_crop(det, 1200, 1200) == authors_sam_crop((1200, 1200), [box], det.points.tolist())


def test_nothing_detected_is_a_failure_with_no_mask_excluded_from_the_metrics(erp):
    """run.py:950-953, metric.py: no detection: failed, no mask; the metric script skips it (policy exclude)."""
    pred, _, _, _ = run(erp, OFFICIAL, [out([6])], RecordingDetector(lambda w, h, q: Detections(query=q)))
    assert pred.failure.kind == FailureKind.NOTHING_DETECTED and not pred.failure.is_error and not pred.mask.any()
    assert OFFICIAL.failure_policy == "exclude" and PAPER.failure_policy == "zero"


def test_invalid_round2_json_fails_the_sample_like_the_authors_run(erp):
    """utils/agent_utils.py: extract_json raises on invalid JSON in round 2 too; the authors' run records an error."""
    pred, _, det, _ = run(erp, OFFICIAL, [out([6], small=True), '{"sub_grid_boxes": [7,]}'])
    assert pred.failure.kind == FailureKind.UNPARSEABLE and not det.calls
    pred_paper, _, _, _ = run(erp, PAPER.replace(sub_route_prompt="released"), [out([6], small=True), '{"sub_grid_boxes": [7,]}'])
    assert pred_paper.routing.depth == 2 and pred_paper.routing.cells == (7,)  # lenient: repaired


# --- the paper's prompt ablations ---------------------------------------------------------------------------------


def test_chain_of_thought_off_asks_for_the_json_only(erp):
    _, vlm, _, _ = run(erp, PAPER.replace(chain_of_thought=False), [out([6])])
    system = vlm.calls[0]["system"]
    assert "### Thinking" not in system and "reasoning steps" not in system and "Answer with the JSON only" in system
    assert "List *ALL* grid boxes" in system and '"grid_boxes"' in system
    assert "### Thinking" in routing_prompt(TASK)


def test_text_grid_draws_nothing_and_describes_the_cells(erp):
    pred, vlm, _, _ = run(erp, PAPER.replace(grid_style="text"), ['{"grid_boxes": [6], "object_name": "red chair", "small": false}'])
    sent = vlm.calls[0]["image"]
    np.testing.assert_array_equal(sent, pred.routing.rounds[0].clean)  # no overlay at all
    system = vlm.calls[0]["system"]
    assert "no lines or numbers are drawn" in system and "Cell 6: horizontally 25% to 50% of the image width" in system
    assert pred.routing.cells == (6,) and pred.mask.any()
    with pytest.raises(ValueError, match="released"):
        OFFICIAL.replace(grid_style="text")
