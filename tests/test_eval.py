import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest

from pap_agent.eval.dataset import load_dataset
from pap_agent.eval.metrics import score_mask, summarize
from pap_agent.eval.runner import read_results
from pap_agent.cli import main as cli_main
from panogeo.io import write_image


def m(shape, *slices):
    a = np.zeros(shape, bool)
    for s in slices:
        a[s] = True
    return a


def test_metrics_known_answers():
    gt = m((10, 10), np.s_[0:5, 0:4])  # 20 px
    half = m((10, 10), np.s_[0:5, 0:2])  # IoU 0.5 exactly
    s_half = score_mask(half, gt)
    s_full = score_mask(gt, gt)
    s_fail = score_mask(None, gt)
    assert s_half.iou() == 0.5 and s_full.iou() == 1.0 and s_fail.failed and s_fail.union == 20
    summ = summarize([s_half, s_full, s_fail])
    assert summ.giou == pytest.approx(100 * 1.5 / 3)
    assert summ.ciou == pytest.approx(100 * (10 + 20) / (20 + 20 + 20))
    assert summ.p50 == pytest.approx(100 / 3)  # 0.5 is not > 0.5
    assert summ.p50_95 == pytest.approx(100 / 3)
    excl = summarize([s_half, s_full, s_fail], failure_policy="exclude")
    assert excl.n == 2 and excl.giou == pytest.approx(75) and excl.excluded == 1


def test_empty_gt_policies_and_size_mismatch():
    empty = np.zeros((4, 8), bool)
    both_empty = score_mask(empty, empty)
    assert summarize([both_empty]).giou == 0
    assert summarize([both_empty], empty_gt_policy="one").giou == 100
    assert summarize([both_empty], empty_gt_policy="exclude").n == 0
    gt = np.zeros((8, 16), np.uint8)
    gt[:, :8] = 255
    small_pred = np.zeros((4, 8), np.uint8)
    small_pred[:, :4] = 200  # > 127 after nearest resize
    assert score_mask(small_pred, gt).iou() == 1.0
    with pytest.raises(ValueError, match="failure_policy"):
        summarize([both_empty], failure_policy="maybe")


def _released(root: Path):
    for st, sid, obj, qs in [("office", "s1", "mouse", ["click it", "use the mouse"]), ("kitchen", "s2", "cup/../x", ["drink"])]:
        d = root / st / sid
        d.mkdir(parents=True, exist_ok=True)
        write_image(d / f"{sid}.jpg", np.zeros((8, 16, 3), np.uint8))
        od = d / obj.replace("/", "_")
        od.mkdir(exist_ok=True)
        write_image(od / "mask.png", np.zeros((8, 16), bool))
        (od / "affordance_question.txt").write_text("\n".join(qs) + "\n")
    write_image(root / "office" / "s1" / "mouse" / "mask_refined.png", np.ones((8, 16), bool))


def test_dataset_layouts(tmp_path):
    _released(tmp_path / "rel")
    samples = load_dataset(tmp_path / "rel")
    assert [s.scene_type for s in samples] == ["kitchen", "office", "office"]
    assert samples[1].mask.name == "mask_refined.png"
    ids = [s.sample_id for s in samples]
    assert len(set(ids)) == 3 and all(all(c.isalnum() or c in "-_" for c in i) for i in ids)
    assert len(load_dataset(tmp_path / "rel", scene_types=["office"])) == 2
    assert len(load_dataset(tmp_path / "rel", limit=1)) == 1
    frac = load_dataset(tmp_path / "rel", fraction=0.5, seed=3)
    assert frac == load_dataset(tmp_path / "rel", fraction=0.5, seed=3) and len(frac) == 2
    meta = tmp_path / "hub"
    meta.mkdir()
    rec = dict(scene="office", scene_id="s1", object_category="mouse", image="a.jpg", mask="m.png", affordance_question="q1\nq2")
    (meta / "metadata.jsonl").write_text(json.dumps(rec) + "\n")
    hub = load_dataset(meta)
    assert [s.question for s in hub] == ["q1", "q2"] and hub[0].image == meta / "a.jpg"
    (meta / "metadata.jsonl").write_text(json.dumps(rec) + "\n{oops\n")
    with pytest.raises(ValueError, match="metadata.jsonl:2"):
        load_dataset(meta)
    with pytest.raises(ValueError, match="not found"):
        load_dataset(tmp_path / "nothing")


@pytest.fixture(scope="module")
def synth(tmp_path_factory):
    root = tmp_path_factory.mktemp("synth") / "data"
    assert cli_main(["eval", "synth", str(root), "--scenes", "3", "--objects", "2", "--height", "128", "--seed", "1"]) == 0
    return root


def _strip(recs):
    return sorted((json.dumps({k: v for k, v in r.items() if k != "seconds"}, sort_keys=True) for r in recs))


def test_synth_end_to_end_with_oracles(synth, tmp_path):
    out = tmp_path / "run"
    assert cli_main(["eval", str(synth), "--out", str(out), "--oracle", "all", "--no-progress"]) == 0
    recs = read_results(out)
    assert recs and all(not r["failed"] for r in recs)
    assert np.mean([r["iou"] for r in recs]) > 0.9
    assert cli_main(["eval", "report", str(out)]) == 0
    html = (out / "report.html").read_text()
    assert "gallery/" in html and "Hard" in html
    assert cli_main(["eval", "score", str(out), "--failure-policy", "exclude", "--recount"]) == 0
    # Rerun: nothing to redo.
    before = (out / "results.jsonl").read_text()
    assert cli_main(["eval", str(synth), "--out", str(out), "--oracle", "all", "--no-progress"]) == 0
    assert (out / "results.jsonl").read_text() == before
    # Another configuration in the same folder is refused.
    assert cli_main(["eval", str(synth), "--out", str(out), "--oracle", "all", "--no-progress", "--margin-deg", "3"]) == 2


def test_shard_and_merge_equal_whole_run(synth, tmp_path):
    whole = tmp_path / "whole"
    assert cli_main(["eval", str(synth), "--out", str(whole), "--oracle", "all", "--no-progress"]) == 0
    for i in range(2):
        assert cli_main(["eval", str(synth), "--out", str(tmp_path / f"s{i}"), "--oracle", "all", "--shard", f"{i}/2", "--no-progress"]) == 0
    assert cli_main(["eval", "merge", str(tmp_path / "s0"), str(tmp_path / "s1"), "--out", str(tmp_path / "merged")]) == 0
    assert _strip(read_results(tmp_path / "merged")) == _strip(read_results(whole))
    assert cli_main(["eval", str(synth), "--out", str(tmp_path / "bad"), "--oracle", "all", "--shard", "2/2"]) == 2


def test_kill_and_resume_loses_nothing(synth, tmp_path):
    whole = tmp_path / "whole"
    assert cli_main(["eval", str(synth), "--out", str(whole), "--oracle", "all", "--no-progress"]) == 0
    n = len(read_results(whole))
    out = tmp_path / "killed"
    cmd = [sys.executable, "-m", "pap_agent.cli", "eval", str(synth), "--out", str(out), "--oracle", "all", "--no-progress"]
    proc = subprocess.Popen(cmd, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL, env=dict(os.environ, PYTHONUNBUFFERED="1"))
    deadline = time.time() + 120
    while time.time() < deadline and len(read_results(out)) < 2:
        time.sleep(0.05)
    proc.send_signal(signal.SIGKILL)
    proc.wait()
    partial = len(read_results(out))
    assert 0 < partial < n, partial
    with open(out / "results.jsonl", "a") as f:  # a torn line, as a kill mid-write leaves
        f.write('{"sample_id": "torn')
    assert cli_main(["eval", str(synth), "--out", str(out), "--oracle", "all", "--no-progress"]) == 0
    assert _strip(read_results(out)) == _strip(read_results(whole))


def test_unusable_inputs_are_errored_not_scored(synth, tmp_path, capsys):
    """A broken panorama, a GT mask of the wrong size and a 0/1 GT mask: errored (exit 3), never scored, named."""
    import shutil

    data = tmp_path / "data"
    shutil.copytree(synth, data)
    scenes = sorted(p for p in data.glob("*/*") if p.is_dir())
    (scenes[0] / f"{scenes[0].name}.jpg").write_bytes(b"broken")
    objs = sorted(p for p in scenes[1].iterdir() if p.is_dir())
    write_image(objs[0] / "mask.png", np.ones((32, 64), bool))  # the panorama is 256x128
    zero_one = objs[1] / "mask.png"
    from panogeo.io import read_image

    write_image(zero_one, (read_image(zero_one, "L") > 127).astype(np.uint8))  # values 0/1: empty once binarised
    out = tmp_path / "run"
    assert cli_main(["eval", str(data), "--out", str(out), "--oracle", "all", "--no-progress"]) == 3
    err = capsys.readouterr().err
    assert "have unusable files" in err and "samples errored (image_unusable:" in err
    recs = {r["sample_id"]: r for r in read_results(out)}
    samples = load_dataset(data)
    assert len(recs) == len(samples)
    by_dir = {s.sample_id: Path(s.mask).parent for s in samples}
    for sid, r in recs.items():
        if by_dir[sid].parent == scenes[0]:
            assert r["errored"] and r["failure"]["kind"] == "image_unusable" and r["failure"]["stage"] == "load"
        elif by_dir[sid] == objs[0]:
            assert r["errored"] and "is 64x32 but the panorama is 256x128" in r["failure"]["message"]
        elif by_dir[sid] == objs[1]:
            assert r["errored"] and "values only up to 1" in r["failure"]["message"]
        else:
            assert not r["errored"] and r["iou"] > 0.9
    from pap_agent.eval.runner import scores_of

    scores, errored = scores_of(out)
    assert {s.sample_id for s in scores} == {sid for sid, r in recs.items() if not r["errored"]}
    assert len(errored) == sum(r["errored"] for r in recs.values())


def test_pipeline_failure_counts_as_failed(synth, tmp_path):
    out = tmp_path / "run"
    answers = tmp_path / "a.txt"
    answers.write_text("I have no idea.")
    assert cli_main(["eval", str(synth), "--out", str(out), "--scripted-vlm", str(answers), "--detector", "color:1,2,3", "--segmenter", "box", "--no-progress", "--limit", "2"]) == 0
    recs = read_results(out)
    assert all(r["failed"] and not r["errored"] and r["failure"]["kind"] == "unparseable" and "no JSON" in r["failure"]["message"] for r in recs)
    from pap_agent.eval.runner import scores_of

    scores, _ = scores_of(out)
    assert summarize(scores).giou == 0 and summarize(scores, failure_policy="exclude").n == 0
