"""The trace figure: mask colours that stand out on any object, views separated and labelled with their cameras."""

import numpy as np
import pytest

from pap_agent.backends import BoxSegmenter, ColorDetector, OracleVLM
from pap_agent.config import get_preset
from pap_agent.imaging import MASK_COLORS, contrast_color, draw_mask
from pap_agent.pipeline import predict
from pap_agent.synth import SynthObject, make_scene
from pap_agent.trace import FIG_WIDTH, GUTTER, _view_caption, _view_rows


@pytest.mark.parametrize("colour", [(220, 40, 40), (40, 60, 220), (230, 40, 230), (40, 220, 230), (250, 120, 10), (240, 240, 240), (15, 15, 15)])
def test_mask_stays_visible_on_an_object_of_any_colour(colour):
    img = np.full((64, 64, 3), 128, np.uint8)
    mask = np.zeros((64, 64), bool)
    mask[16:48, 16:48] = True
    img[mask] = colour
    pick = contrast_color(img, mask)
    assert pick in MASK_COLORS
    out = draw_mask(img, mask, pick, alpha=0.45, thickness=2).astype(int)
    inside = np.linalg.norm(out[24:40, 24:40] - np.asarray(colour), axis=-1)
    assert inside.min() > 60  # the tint changes the object's colour clearly
    edge = out[16:18, 20:44]  # the outline: the chosen colour or its dark halo, never the object's colour
    assert np.linalg.norm(edge - np.asarray(colour), axis=-1).min() > 60


@pytest.fixture(scope="module")
def seam_prediction():
    obj = SynthObject("red chair", yaw_deg=178, pitch_deg=-15, width_deg=30, height_deg=25, color=(220, 40, 40))
    erp, masks = make_scene((256, 512), [obj])
    cfg = get_preset("paper", view_size=256)
    pred = predict(erp, "I want to sit down.", cfg, vlm=OracleVLM.for_config(masks[obj.name], obj.name, cfg), detector=ColorDetector(obj.color), segmenter=BoxSegmenter())
    return pred, erp


def test_views_are_separated_by_gutters(seam_prediction):
    pred, _ = seam_prediction
    assert len(pred.views) >= 2
    (row,) = _view_rows(pred.views, (0, 230, 255))[:1]
    tile_w = (FIG_WIDTH - 4 * GUTTER) // 3
    for j in range(1, min(3, len(pred.views))):  # the white band between tile j-1 and tile j
        x = GUTTER + j * (tile_w + GUTTER) - GUTTER
        assert (row[:, x : x + GUTTER] == 255).all()
        assert not (row[:, x - 2] == 255).all()  # the tile's frame is right beside it


def test_each_view_is_labelled_with_its_camera(seam_prediction):
    pred, _ = seam_prediction
    for i, v in enumerate(pred.views, 1):
        c = v.camera.to_dict()
        text = " ".join(t for t, *_ in _view_caption(i, len(pred.views), v))
        assert f"View {i}/{len(pred.views)}" in text and f"yaw {c['yaw_deg']:.1f}°" in text and f"pitch {c['pitch_deg']:.1f}°" in text
        assert f"FoV {c['fov_x_deg']:.0f}°x{c['fov_y_deg']:.0f}°" in text
