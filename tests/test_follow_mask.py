"""follow_mask: a view whose mask its border cuts is re-gazed on the mask's extent (exact PAP-Synth objects, oracle backends)."""

import json
import subprocess
import sys

import numpy as np
import panogeo as pg
import pytest

from pap_agent import get_preset
from pap_agent.backends import GroundTruthView, OracleVLM, ScriptedVLM

from pap_agent.cli import main
from pap_agent.pipeline import predict
from pap_agent.sphere_segmentation import carried_prompts
from pap_agent.synth import SynthObject, make_scene
from pap_agent.trace import write_outputs

ERP = (512, 1024)
HARSH = dict(drop_fraction=0.5, drop_rate=1.0)  # every cell holding less than half of the object is left out
CASES = {
    # The oracle names cell 5 only (most of the object lies left of the seam, in cell 8's neighbour across it).
    "seam": SynthObject("red box", 188.0, 5.0, 40.0, 30.0),
    # Over the north pole: cell 1 holds most of it, cells 2 and 4 the rest.
    "polar": SynthObject("red box", -100.0, 68.0, 70.0, 40.0),
    # Cut in half by the chosen cell: 55% in cell 7, 45% in cell 6.
    "cut": SynthObject("red box", 5.0, 0.0, 40.0, 30.0),
}


def _iou(a, b):
    return (a & b).sum() / (a | b).sum()


@pytest.fixture(scope="module")
def scenes():
    return {k: make_scene(ERP, [obj], seed=3) for k, obj in CASES.items()}


def _run(erp, gt, config, vlm=None):
    view = GroundTruthView(gt)
    vlm = vlm or OracleVLM.for_config(gt, "red box", config, **HARSH)
    return predict(erp, "use the red box", config, vlm=vlm, detector=view, segmenter=view)


@pytest.mark.parametrize("kind", list(CASES))
def test_a_cut_object_comes_back_whole_only_with_follow_mask(scenes, kind):
    erp, masks = scenes[kind]
    gt = masks["red box"]
    off = _run(erp, gt, get_preset("paper", view_size=400))
    on = _run(erp, gt, get_preset("paper", view_size=400, follow_mask=2))
    assert off.routing.cells == on.routing.cells and len(off.routing.cells) == 1  # routing named one cell only
    assert _iou(off.mask, gt) < 0.95, _iou(off.mask, gt)
    assert _iou(on.mask, gt) > 0.95, (_iou(on.mask, gt), [r.to_dict() for r in on.follow])
    assert off.follow == [] and off.view_count == 1
    first = on.follow[0]
    assert sorted(first.touched) == [0] and first.touched[0]  # the one gaze view cut it, on named sides
    assert on.follow[-1].stop and not on.follow[-1].touched  # it ended because nothing was cut any more
    assert on.view_count == 1 + sum(len(r.cameras) for r in on.follow[1:]) <= 1 + 6 * 2
    if kind == "seam":
        assert pg.touches_both_borders(on.mask)


def test_detector_prompts_follow_the_same_way(scenes):
    erp, masks = scenes["seam"]
    gt = masks["red box"]
    on = _run(erp, gt, get_preset("paper", view_size=400, follow_mask=2, follow_prompts="detector"))
    assert _iou(on.mask, gt) > 0.95
    assert on.follow_views[0].grounding.queries == ["red box"]  # the detector ran again in the new view


def test_an_object_larger_than_any_view_stops_after_n_rounds_with_the_views_capped():
    erp, _ = make_scene(ERP, [], seed=0)
    gt = np.zeros(ERP, bool)
    gt[ERP[0] // 2 - 70 : ERP[0] // 2 + 70] = True  # a band around the room: every view cuts it
    answer = json.dumps(dict(grid_boxes=[6], object_name="band", object_part="band", small=False))
    pred = _run(erp, gt, get_preset("paper", view_size=300, follow_mask=2), vlm=ScriptedVLM([answer]))
    assert len(pred.follow) == 3 and "round limit" in pred.follow[-1].stop and pred.follow[-1].touched
    assert all(len(r.cameras) <= pg.framing.DEFAULT_MAX_VIEWS for r in pred.follow)
    sizes = [int(r.mask_after.sum()) for r in pred.follow]
    assert sizes[0] < sizes[1] < sizes[2]  # every round went on further round the band
    once = _run(erp, gt, get_preset("paper", view_size=300, follow_mask=1), vlm=ScriptedVLM([answer]))
    assert _iou(once.mask, gt) < _iou(pred.mask, gt)


def test_the_follow_rounds_share_the_view_cap_with_the_gaze_views():
    erp, _ = make_scene(ERP, [], seed=0)
    gt = np.zeros(ERP, bool)
    gt[ERP[0] // 2 - 70 : ERP[0] // 2 + 70] = True  # a band around the room: every view cuts it
    cap = pg.framing.DEFAULT_MAX_VIEWS

    def run(cells, follow_mask):
        answer = json.dumps(dict(grid_boxes=cells, object_name="band", object_part="band", small=False))
        return _run(erp, gt, get_preset("paper", view_size=300, follow_mask=follow_mask), vlm=ScriptedVLM([answer]))

    # Six cells: the gaze alone uses the whole cap, the band is cut, and no follow view is grounded.
    full, off = run([1, 2, 3, 5, 6, 7], 2), run([1, 2, 3, 5, 6, 7], 0)
    assert len(full.views) == cap and full.follow[0].touched  # the gaze views cut the mask
    assert full.view_count == cap and full.follow_views == [] and "view budget spent" in full.follow[0].stop
    assert np.array_equal(full.mask, off.mask)
    # Five gaze views: the framing of the cut parts needs more than the one view left, so none is grounded.
    five = run([5, 6, 7], 2)
    assert len(five.views) == cap - 1 and five.view_count == cap - 1 and "needs more views" in five.follow[0].stop
    # One gaze view: the follow rounds run on the five views left, and it grows the mask.
    one, one_off = run([6], 2), run([6], 0)
    assert len(one.follow) > 2 and 1 < one.view_count <= cap
    assert _iou(one.mask, gt) > _iou(one_off.mask, gt) + 0.2


def test_carried_prompts_open_the_box_on_the_cut_side():
    h, w = ERP
    old = pg.Camera.from_degrees(0, 0, 0, 60, width=200, height=200)
    view_mask = np.zeros((200, 200), bool)
    view_mask[80:120, 150:] = True  # cut by the old view's right border
    res = pg.backproject_window(view_mask, old, ERP, mode="nearest")
    previous = res.window.paste(np.asarray(res.values), fill=False).astype(np.uint8)
    cut = pg.view_border_contact(view_mask, old)["right"]
    new = pg.Camera.from_degrees(30, 0, 0, 60, width=200, height=200)  # centred on the cut
    (p,) = carried_prompts(new, previous, cut)
    assert p.box[2] == 200 and 0 < p.box[0] < 100  # right side opened to the edge; left side where the mask starts
    assert 75 <= p.box[1] and p.box[3] <= 125  # top and bottom stay (not cut)
    assert len(p.points) == 1 and p.box[0] < p.points[0, 0] < 100  # an interior point of what was seen
    (closed,) = carried_prompts(new, previous, None)
    assert closed.box[2] < 110
    assert carried_prompts(pg.Camera.from_degrees(180, 0, 0, 60, width=200, height=200), previous, cut) == []


def test_presets_keep_it_off_except_best():
    assert get_preset("paper").follow_mask == 0 and get_preset("official").follow_mask == 0
    best = get_preset("best")
    assert set(best.diff(get_preset("paper"))) == {"preset", "follow_mask"} and best.follow_mask > 0


def test_trace_shows_every_round(scenes, tmp_path):
    erp, masks = scenes["cut"]
    gt = masks["red box"]
    pred = _run(erp, gt, get_preset("paper", view_size=400, follow_mask=2))
    paths = write_outputs(pred, erp, tmp_path)
    trace = json.loads(paths["trace"].read_text())
    rounds = trace["follow"]
    assert rounds[0]["touched_views"] == [0] and "views" not in rounds[0]  # round 0: the gaze views, listed under "views"
    assert rounds[1]["views"][0]["grounding"]["prompts"][0]["box"] is not None  # the carried box
    assert rounds[1]["mask_pixels_after"] > rounds[1]["mask_pixels_before"]
    assert trace["view_count"] == pred.view_count == 1 + len(rounds[1]["views"])
    off = write_outputs(_run(erp, gt, get_preset("paper", view_size=400)), erp, tmp_path / "off")
    from panogeo.io import read_image

    assert read_image(paths["figure"]).shape[0] > read_image(off["figure"]).shape[0] + 300  # the follow panels


@pytest.mark.parametrize("value, says", [("-1", "follow_mask must be a whole number"), ("1.5", "invalid int value"), ("two", "invalid int value")])
def test_bad_follow_mask_is_refused_before_any_model_loads(tmp_path, capsys, value, says):
    # The VLM named here does not exist: loading it would fail differently; the option check comes first.
    argv = ["predict", str(tmp_path / "pano.jpg"), "--task", "sit", "--out", str(tmp_path / "o"), "--vlm", "qwen:/nonexistent", "--follow-mask", value]
    assert main(argv) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and err[0].startswith("pap: error:") and says in err[0] and "follow" in err[0]
    assert main(["eval", str(tmp_path), "--out", str(tmp_path / "r"), "--oracle", "all", "--follow-mask", value]) == 2
    assert says in capsys.readouterr().err


def test_follow_mask_flag_reaches_the_config():
    out = subprocess.run([sys.executable, "-m", "pap_agent.cli", "predict", "--help"], capture_output=True, text=True, check=True).stdout
    assert "--follow-mask" in out and "--follow-prompts" in out
