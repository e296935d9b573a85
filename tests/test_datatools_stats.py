"""Dataset statistics on masks with known answers, and the CLI on PAP-Synth."""

import json

import numpy as np
import pytest

from pap_agent.cli import main as cli_main
from pap_agent.datatools.stats import dataset_stats, is_polar, markdown_table
from pap_agent.eval.synth import generate
from panogeo.io import read_image, write_image

H, W = 90, 180  # 2 degrees per pixel


def _obj(root, st, sid, name, mask, questions):
    d = root / st / sid
    write_image(d / f"{sid}.jpg", np.zeros((H, W, 3), np.uint8))
    write_image(d / name / "mask.png", mask)
    (d / name / "affordance_question.txt").write_text("\n".join(questions) + "\n")


def _mask(rows, cols):
    m = np.zeros((H, W), bool)
    m[rows, cols] = True
    return m


@pytest.fixture()
def known(tmp_path):
    _obj(tmp_path, "office", "o1", "seam_board", _mask(slice(40, 50), np.r_[0:5, 175:180]), ["q1", "q2"])  # touches both borders
    _obj(tmp_path, "office", "o1", "big_rug", _mask(slice(45, 74), slice(0, 170)), ["q1"])  # > 30%: 29*170/16200 = 30.4%, lat >= -58
    _obj(tmp_path, "office", "o2", "dot", _mask(slice(44, 45), slice(80, 81)), ["q1", "q2", "q3"])  # 1 px < 0.1%
    _obj(tmp_path, "kitchen", "k1", "lamp", _mask(slice(14, 16), slice(60, 70)), ["q1"])  # rows 14-15: lat 62..58 -> polar
    _obj(tmp_path, "kitchen", "k1", "cup", _mask(slice(16, 20), slice(60, 70)), ["q1", "q2"])  # lat <= 58: not polar, 40 px = 0.25%
    return tmp_path


def test_counts_hard_criteria_and_polar_on_known_masks(known):
    s = dataset_stats(known)
    per = s.per_scene_type()
    assert list(per) == ["kitchen", "office"]  # PAP-12K's order
    assert (per["office"]["images"], per["office"]["objects"], per["office"]["questions"]) == (2, 3, 6)
    assert (per["kitchen"]["images"], per["kitchen"]["objects"], per["kitchen"]["questions"]) == (1, 2, 3)
    t = s.totals()
    assert (t["large"], t["tiny"], t["seam"], t["hard"], t["polar"]) == (1, 1, 1, 3, 1)
    assert t["hard_questions"] == 2 + 1 + 3
    by = {o.object: o for o in s.objects}
    assert by["lamp"].polar and not by["cup"].polar and by["cup"].criteria.pixel_fraction == pytest.approx(40 / (H * W))
    table = markdown_table(s)
    assert "| **total** | 3 | 5 | 9 | 3 (60.0%) | 1 | 1 |" in table
    assert "| touches both side borders (seam) | 1 (20.0%) | 22.2% |" in table


def test_is_polar_threshold_is_at_pixel_edges():
    assert is_polar(_mask(slice(15, 16), slice(0, 3)))  # row 15 spans lat 60..58: its edge reaches 60
    assert not is_polar(_mask(slice(16, 17), slice(0, 3)))
    assert is_polar(_mask(slice(89, 90), slice(0, 3)))  # south pole row
    assert not is_polar(np.zeros((H, W), bool))


def test_cli_stats_writes_figure_table_and_json(tmp_path):
    data = generate(tmp_path / "synth", n_scenes=3, objects_per_scene=2, erp_hw=(128, 256), seed=5)
    out = tmp_path / "stats"
    assert cli_main(["dataset", "stats", str(data), "--out", str(out)]) == 0
    fig = read_image(out / "stats.png")
    assert fig.shape[0] > 400 and fig.shape[1] > 800 and fig.std() > 10  # a drawn figure, not a blank canvas
    info = [json.loads(x) for x in (data / "synth_info.jsonl").read_text().splitlines()]
    st = json.loads((out / "stats.json").read_text())
    assert st["totals"]["objects"] == len(info)
    assert st["totals"]["hard"] == sum(r["hard"] for r in info)
    assert "| **total** |" in (out / "stats.md").read_text()
    assert cli_main(["dataset", "stats", str(tmp_path / "nothing"), "--out", str(out)]) == 2
