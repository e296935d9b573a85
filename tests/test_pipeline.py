import json
import math

import numpy as np
import pytest

import panogeo as pg
from pap_agent import get_preset, predict
from pap_agent.backends import BoxSegmenter, ColorDetector, OracleVLM, ScriptedVLM
from pap_agent.backends.rex_omni import parse_rex_omni
from pap_agent.config import PapConfig
from pap_agent.grid_prompt import draw_grid
from pap_agent.synth import SynthObject, make_scene
from pap_agent.trace import write_outputs

HW = (512, 1024)


def answer(cells, name="thing", small=False):
    return "### Output\n" + json.dumps(dict(grid_boxes=cells, object_name=name, object_part=name, small=small))




@pytest.fixture(scope="module")
def scene():
    objs = [SynthObject("red box", 179, -5, 20, 15, color=(230, 30, 30)), SynthObject("blue box", -60, 10, 5, 4, color=(30, 40, 230))]
    return make_scene(HW, objs)


def test_grid_drawing_scales_and_styles():
    img = np.zeros((500, 1000, 3), np.uint8)
    lines = draw_grid(img, PapConfig())
    assert lines.shape == img.shape and lines[:, 250].any()
    blocks = draw_grid(img, PapConfig(grid_style="blocks"))
    assert (blocks != lines).any()


def test_scripted_routing_recursion_and_views(scene):
    erp, masks = scene
    vlm = ScriptedVLM([answer([6], "blue box", small=True), answer([1, 2], "blue box")])
    pred = predict(erp, "touch the blue box", get_preset("paper"), vlm=vlm, detector=ColorDetector((30, 40, 230)), segmenter=BoxSegmenter())
    assert len(pred.routing.rounds) == 2 and pred.routing.cells == (1, 2)
    assert vlm.calls[0]["shape"] == (1000, 2000, 3) and vlm.calls[1]["shape"] == (1000, 1500, 3)
    assert pred.gaze.cameras is not None and pred.failure is None
    iou = (pred.mask & masks["blue box"]).sum() / (pred.mask | masks["blue box"]).sum()
    assert iou > 0.5


def test_seam_object_gets_a_view_and_is_found(scene):
    erp, masks = scene
    gt = masks["red box"]
    assert pg.touches_both_borders(gt)
    pred = predict(erp, "the red box", get_preset("paper"), vlm=OracleVLM(gt, "red box"), detector=ColorDetector((230, 30, 30)), segmenter=BoxSegmenter())
    assert pred.gaze.cameras is not None
    assert pred.mask[:, 0].any() and pred.mask[:, -1].any()
    iou = (pred.mask & gt).sum() / (pred.mask | gt).sum()
    assert iou > 0.6


def test_official_preset_runs_on_erp_for_several_cells(scene):
    erp, masks = scene
    pred = predict(erp, "the red box", get_preset("official", keep_detections="all"), vlm=OracleVLM(masks["red box"], "red box"), detector=ColorDetector((230, 30, 30)), segmenter=BoxSegmenter())
    assert pred.gaze.cameras is None and "several cells" in pred.gaze.reason
    assert pred.views[0].window is not None and pred.mask.any()


def test_official_fixed_fov_for_one_cell():
    from pap_agent.gazing import plan_gaze
    from pap_agent.routing import RoutingResult

    r = RoutingResult([], pg.Grid(), (6,), "x", "x")
    plan = plan_gaze(r, get_preset("official"))
    assert plan.cameras.width == plan.cameras.height == 1200
    assert math.degrees(float(plan.cameras.fov_x[0])) == pytest.approx(90)
    adaptive = plan_gaze(r, get_preset("paper"))
    assert math.degrees(float(adaptive.cameras.fov_x[0])) == pytest.approx(100, abs=0.5)


def test_failures_are_recorded_not_raised(scene):
    erp, _ = scene
    pred = predict(erp, "anything", vlm=ScriptedVLM("I don't know."), detector=ColorDetector((0, 255, 0)), segmenter=BoxSegmenter())
    assert pred.failure.kind.value == "unparseable" and "no JSON" in pred.failure.message and not pred.mask.any()

    class Broken:
        def chat(self, *a, **k):
            raise ConnectionError("server down")

    pred2 = predict(erp, "anything", vlm=Broken(), detector=ColorDetector((0, 255, 0)), segmenter=BoxSegmenter())
    assert pred2.failure.is_error and "server down" in pred2.failure.message
    pred3 = predict(erp, "x", vlm=ScriptedVLM(answer([6], "green thing")), detector=ColorDetector((0, 255, 0)), segmenter=BoxSegmenter())
    assert pred3.failure.kind.value == "nothing_detected" and not pred3.failure.is_error
    with pytest.raises(ValueError, match="task"):
        predict(erp, "  ", vlm=ScriptedVLM(GOOD_ANY := answer([1])), detector=None, segmenter=None)
    with pytest.raises(ValueError, match="2:1"):
        predict(np.zeros((10, 10, 3), np.uint8), "x", vlm=ScriptedVLM(GOOD_ANY), detector=None, segmenter=None)


@pytest.mark.parametrize("preset, floor", [("paper", 0.9), ("official", 0.6)])
def test_oracle_ceiling_is_high(scene, preset, floor):
    from pap_agent.backends import GroundTruthView

    erp, masks = scene
    for name in ("blue box", "red box"):
        gt = masks[name]
        oracle = GroundTruthView(gt)
        pred = predict(erp, name, get_preset(preset), vlm=OracleVLM(gt, name), detector=oracle, segmenter=oracle)
        iou = (pred.mask & gt).sum() / (pred.mask | gt).sum()
        assert iou > floor, (name, iou)


def test_trace_outputs(tmp_path, scene):
    erp, masks = scene
    pred = predict(erp, "the red box", vlm=OracleVLM(masks["red box"], "red box"), detector=ColorDetector((230, 30, 30)), segmenter=BoxSegmenter())
    paths = write_outputs(pred, erp, tmp_path)
    trace = json.loads(paths["trace"].read_text())
    assert trace["routing"]["cells"] and trace["views"] and "routing" in trace["timings"]
    from panogeo.io import read_image

    assert read_image(paths["mask"], "L").shape == HW
    assert read_image(paths["figure"]).shape[1] == 1600


def test_rex_omni_parser():
    text = "<|object_ref_start|>chair<|object_ref_end|><|box_start|><0><0><999><499>, <100><200><300><400><|box_end|>"
    d = parse_rex_omni(text, 1000, 500)
    np.testing.assert_allclose(d.boxes[0], [0, 0, 1000, 249.75], atol=0.5)
    assert len(d.boxes) == 2 and d.box_names == ("chair", "chair")
    p = parse_rex_omni("<|object_ref_start|>x<|object_ref_end|><|box_start|><500><500><|box_end|>", 100, 100)
    assert p.points.shape == (1, 2) and len(p.boxes) == 0
    assert len(parse_rex_omni("garbage", 10, 10).boxes) == 0


def test_config_validation():
    with pytest.raises(ValueError, match="gaze"):
        PapConfig(gaze="stare")
    with pytest.raises(ValueError, match="preset"):
        get_preset("fast")
    assert get_preset("official").multi_cell == "erp"


def test_panorama_source_decodes_only_what_is_needed(tmp_path, scene):
    from pap_agent.imaging import PanoramaSource
    from PIL import Image

    erp, masks = scene
    path = tmp_path / "p.jpg"
    Image.fromarray(erp).save(path, quality=95)
    src = PanoramaSource(path)
    assert src.shape == HW
    quarter = src.at_width(200)
    assert quarter.shape == (HW[0] // 4, HW[1] // 4, 3)
    assert src.at_width(HW[1]).shape == HW + (3,)
    assert np.abs(src.full().astype(int) - erp).mean() < 5  # JPEG of a noisy scene
    pred = predict(path, "the red box", vlm=OracleVLM(masks["red box"], "red box"), detector=ColorDetector((230, 30, 30)), segmenter=BoxSegmenter())
    assert pred.mask.shape == HW and pred.mask.any()
    Image.fromarray(erp[:, :600]).save(tmp_path / "bad.png")
    with pytest.raises(ValueError, match="2:1"):
        PanoramaSource(tmp_path / "bad.png")


@pytest.mark.parametrize("name, cells", [("pap_demo_lib.jpg", [6]), ("pap_demo_classroom.png", [10])])
def test_real_panorama_fixtures(fixtures_dir, tmp_path, name, cells):
    """Real photos end to end (scripted VLM, stand-in grounding): decoding, routing, views, outputs."""
    from pap_agent.backends.base import Detections
    from pap_agent.imaging import PanoramaSource
    from tests.conftest import fixture_file

    class CentreBox:
        def detect(self, image, query):
            h, w = image.shape[:2]
            return Detections(boxes=[[w * 0.4, h * 0.4, w * 0.6, h * 0.6]], scores=[1.0], query=query)

    path = fixture_file(fixtures_dir, name)
    src = PanoramaSource(path)
    pred = predict(src, "a task", get_preset("paper"), vlm=ScriptedVLM(answer(cells, "object")), detector=CentreBox(), segmenter=BoxSegmenter())
    assert pred.failure is None and pred.mask.shape == src.shape and pred.mask.any()
    assert pred.routing.rounds[0].image.shape == (1000, 2000, 3)
    cam = pred.gaze.cameras
    # The view's centre pixel looks where the routed cells' centre is.
    centre = pg.union_regions(pg.Grid().cells(cells))
    lon, lat = (float(x) for x in pg.vec_to_lonlat(cam[0].rotation()[:, 2]))
    assert abs(lon - centre.lon_center) < 1e-4 and abs(lat - centre.lat_center) < 1e-4
    paths = write_outputs(pred, src, tmp_path)
    assert paths["figure"].is_file()
