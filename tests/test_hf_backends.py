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

    seg = SamSegmenter(str(tiny_models.tiny_sam(tmp_path / "sam")))
    masks = seg.segment(image, np.array([[5, 5, 40, 30], [10, 10, 70, 40]]), np.zeros((0, 2)))
    assert masks.shape == (2, 48, 80) and masks.dtype == bool
    by_point = seg.segment(image, np.zeros((0, 4)), np.array([[20.0, 20.0]]))
    assert by_point.shape == (1, 48, 80)
    with pytest.raises(ValueError, match="box or point"):
        seg.segment(image, np.zeros((0, 4)), np.zeros((0, 2)))


def test_sam2_segmenter(tmp_path, image):
    from pap_agent.backends.hf_sam import Sam2Segmenter

    seg = Sam2Segmenter(str(tiny_models.tiny_sam2(tmp_path / "sam2")))
    masks = seg.segment(image, np.array([[5, 5, 40, 30]]), np.array([[20.0, 15.0]]))
    assert masks.shape == (1, 48, 80) and masks.dtype == bool


def test_owlv2_detector(tmp_path, image):
    from pap_agent.backends.hf_owl import Owlv2Detector

    det = Owlv2Detector(str(tiny_models.tiny_owlv2(tmp_path / "owl")))
    d = det.detect(image, "red chair")
    assert d.boxes.shape[1] == 4 and len(d.boxes) == len(d.scores) > 0
    assert (d.boxes[:, 2] >= d.boxes[:, 0]).all() and (d.boxes <= [80, 48, 80, 48]).all()
    assert np.all((d.scores >= 0) & (d.scores <= 1))
