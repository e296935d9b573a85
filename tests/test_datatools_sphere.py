"""Clicks segmented on the sphere: seam-split, polar, distorted and huge objects come out whole from one click."""

import json

import cv2
import numpy as np
import panogeo as pg
import pytest

from pap_agent.backends.base import Prompt
from pap_agent.datatools.annotate.fill import FillSegmenter
from pap_agent.datatools.annotate.sphere import prompt_region, segment_on_sphere
from pap_agent.eval.synth import generate
from pap_agent.imaging import PanoramaSource
from panogeo.io import read_image


@pytest.fixture(scope="module")
def objects(tmp_path_factory):
    d = generate(tmp_path_factory.mktemp("sphere"), n_scenes=5, objects_per_scene=3, erp_hw=(512, 1024), seed=1)
    out = {}
    for r in (json.loads(x) for x in (d / "synth_info.jsonl").read_text().splitlines()):
        scene = d / r["scene_type"] / r["scene_id"]
        out.setdefault(r["kind"], (PanoramaSource(scene / f"{r['scene_id']}.jpg"), read_image(scene / r["object"] / "mask.png", "L") > 127))
    return out


def _click(mask):
    dist = cv2.distanceTransform(np.pad(mask, 1).astype(np.uint8), cv2.DIST_L2, 3)[1:-1, 1:-1]
    j, i = np.unravel_index(int(dist.argmax()), dist.shape)
    return [[i + 0.5, j + 0.5]]


def _iou(a, b):
    return (a & b).sum() / (a | b).sum()


@pytest.mark.parametrize("kind", ["seam", "pole", "distorted", "huge"])
def test_one_click_gives_the_whole_object(objects, kind):
    src, gt = objects[kind]
    res = segment_on_sphere(src, Prompt(points=_click(gt)), FillSegmenter(), view_size=384, context_deg=40)
    assert _iou(res.mask, gt) > 0.8, (kind, _iou(res.mask, gt), res.rounds)
    if kind == "seam":
        assert pg.touches_both_borders(res.mask) and len(res.cameras) == 1
    if kind == "huge":  # wider than one view: the views grew to follow the mask, and it took several
        assert res.rounds > 1 and len(res.cameras) > 1
        once = segment_on_sphere(src, Prompt(points=_click(gt)), FillSegmenter(), view_size=384, context_deg=40, max_rounds=1)
        assert _iou(once.mask, gt) < _iou(res.mask, gt) - 0.2


def test_a_box_keeps_only_what_it_holds(objects):
    src, gt = objects["seam"]
    both = segment_on_sphere(src, Prompt(points=_click(gt)), FillSegmenter(), view_size=384)
    # A box around the object's part left of the seam (ending at the right border) keeps that part; the box's
    # straight edges are curves in the view, so its bounding box there lets a few pixels past the seam.
    left_part = gt.copy()
    left_part[:, :512] = False
    cols, rows = np.flatnonzero(left_part.any(0)), np.flatnonzero(left_part.any(1))
    box = [cols.min(), rows.min(), 1024, rows.max() + 1]
    left = segment_on_sphere(src, Prompt(box=box, points=_click(left_part)), FillSegmenter(), view_size=384)
    assert _iou(left.mask, left_part) > 0.85 and left.mask.sum() < 0.6 * both.mask.sum() and left.mask[:, :512].sum() < 0.05 * left_part.sum()


def test_prompt_region_wraps_the_seam_and_reaches_the_pole():
    region = prompt_region(Prompt(box=[1000, 10, 1048, 40]), (512, 1024))  # dragged 24 px past the seam
    assert region.crosses_seam and region.lon_width == pytest.approx(np.deg2rad(48 * 360 / 1024))
    top = prompt_region(Prompt(points=[[10, 0.5], [522, 0.5]]), (512, 1024))
    assert top.lat_max == pytest.approx(np.pi / 2, abs=1e-6)
    assert prompt_region(Prompt(points=[[5, 5]], labels=[0]), (512, 1024)) is None  # only a negative point: nothing to frame
