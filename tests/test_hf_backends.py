"""transformers backends with tiny random models, loaded through the real from_pretrained path."""

import numpy as np
import pytest

pytest.importorskip("torch")
pytest.importorskip("transformers")

from tests import tiny_models  # noqa: E402


@pytest.fixture(scope="module")
def image():
    return np.random.default_rng(0).integers(0, 255, (48, 80, 3)).astype(np.uint8)


def test_sam_segmenter(tmp_path, image):
    from pap_agent.backends.hf_sam import SamSegmenter

    from pap_agent.backends.base import Prompt

    seg = SamSegmenter(str(tiny_models.tiny_sam(tmp_path / "sam")))
    masks = seg.segment(image, [Prompt([5, 5, 40, 30]), Prompt([10, 10, 70, 40])])
    assert masks.shape == (2, 48, 80) and masks.dtype == bool
    by_point = seg.segment(image, [Prompt(points=[[20.0, 20.0]])])
    assert by_point.shape == (1, 48, 80)
    with pytest.raises(ValueError, match="box or at least one point"):
        Prompt()


def test_sam2_segmenter(tmp_path, image):
    from pap_agent.backends.hf_sam import Sam2Segmenter

    from pap_agent.backends.base import Prompt

    seg = Sam2Segmenter(str(tiny_models.tiny_sam2(tmp_path / "sam2")))
    masks = seg.segment(image, [Prompt([5, 5, 40, 30], [[20.0, 15.0]])])
    assert masks.shape == (1, 48, 80) and masks.dtype == bool


def test_owlv2_detector(tmp_path, image):
    from pap_agent.backends.hf_owl import Owlv2Detector

    det = Owlv2Detector(str(tiny_models.tiny_owlv2(tmp_path / "owl")))
    d = det.detect(image, "red chair")
    assert d.boxes.shape[1] == 4 and len(d.boxes) == len(d.scores) > 0
    assert (d.boxes[:, 2] >= d.boxes[:, 0]).all() and (d.boxes <= [80, 48, 80, 48]).all()
    assert np.all((d.scores >= 0) & (d.scores <= 1))


@pytest.mark.parametrize("kind", ["qwen2_5_vl", "qwen3_vl"])
def test_qwen_vl_chat(tmp_path, image, kind):
    from pap_agent.backends.hf_qwen import QwenVL

    vlm = QwenVL(str(tiny_models.tiny_qwen_vl(tmp_path / kind, kind)), max_new_tokens=8, min_pixels=32 * 32, max_pixels=64 * 64)
    text = vlm.chat(image, "Where is the chair?", system="You route.")
    assert isinstance(text, str)


def test_rex_omni_in_process(tmp_path, image):
    from pap_agent.backends.hf_qwen import RexOmniDetector

    det = RexOmniDetector(str(tiny_models.tiny_qwen_vl(tmp_path / "rex")), max_new_tokens=8, min_pixels=32 * 32, max_pixels=64 * 64)
    d = det.detect(image, "cup")  # random weights: no boxes, but the whole path runs
    assert d.boxes.shape[1] == 4 and d.query == "cup"


def test_patchify_matches_grid():
    from pap_agent.backends.hf_qwen import patchify, smart_resize

    assert smart_resize(1000, 2000, 28, 4 * 28 * 28, 1280 * 28 * 28) == (700, 1400)
    pix, grid = patchify(np.zeros((60, 120, 3), np.uint8), 14, 2, 2, 28 * 28, 10**6)
    assert pix.shape == (int(grid.prod()), 3 * 2 * 14 * 14)
    assert grid[0, 1] % 2 == 0 and grid[0, 2] % 2 == 0


def test_grounding_dino_detector(tmp_path, image):
    from pap_agent.backends.hf_gdino import GroundingDinoDetector

    det = GroundingDinoDetector(str(tiny_models.tiny_grounding_dino(tmp_path / "gd")), shortest_side=64, longest_side=128)
    d = det.detect(image, "red chair")
    assert d.boxes.shape == (10, 4) and np.all(np.diff(d.scores) <= 0)
    assert (d.boxes <= [80, 48, 80, 48]).all()


def test_cli_with_tiny_detector_and_segmenter(tmp_path):
    import json

    from pap_agent.cli import main
    from pap_agent.synth import SynthObject, make_scene
    from panogeo.io import write_image

    erp, _ = make_scene((128, 256), [SynthObject("red box", 30, 0, 25, 20)])
    write_image(tmp_path / "p.png", erp)
    (tmp_path / "a.txt").write_text('{"grid_boxes": [7], "object_name": "red box", "object_part": "red box", "small": false}')
    owl = tiny_models.tiny_owlv2(tmp_path / "owl")
    sam = tiny_models.tiny_sam(tmp_path / "sam")
    rc = main(["predict", str(tmp_path / "p.png"), "--task", "grab it", "--out", str(tmp_path / "o"), "--scripted-vlm", str(tmp_path / "a.txt"), "--detector", f"owlv2:{owl}", "--segmenter", f"sam:{sam}", "--view-size", "64", "--max-boxes", "1"])
    trace = json.loads((tmp_path / "o" / "trace.json").read_text())
    assert rc == 0 and trace["failure"] is None
    grounding = trace["views"][0]["grounding"]
    assert grounding["queries"] == ["red box"] and len(grounding["kept"]["boxes"]) == 1  # max_boxes = 1
