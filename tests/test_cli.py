"""The CLI end to end (over a loopback HTTP server, with scripted and stand-in backends)."""

import json

import numpy as np
import pytest

from pap_agent.cli import main as cli_main
from pap_agent.synth import SynthObject, make_scene
from panogeo.io import read_image, write_image
from tests.fake_server import FakeServer


@pytest.fixture()
def server():
    s = FakeServer()
    yield s
    s.close()


@pytest.fixture(scope="module")
def pano(tmp_path_factory):
    erp, masks = make_scene((256, 512), [SynthObject("red box", 30, 0, 25, 20, color=(230, 30, 30))])
    p = tmp_path_factory.mktemp("pano") / "pano.png"
    write_image(p, erp)
    return p, masks["red box"]


def test_cli_predict_end_to_end_over_http(server, pano, tmp_path):
    path, gt = pano
    server.script = [("ok", '### Output\n{"grid_boxes": [7], "object_name": "red box", "object_part": "red box", "small": false}')]
    out = tmp_path / "run"
    rc = cli_main(["predict", str(path), "--task", "grab the red box", "--out", str(out), "--vlm-base-url", server.url, "--vlm-model", "q", "--detector", "color:230,30,30", "--segmenter", "box", "--margin-deg", "12", "--view-size", "400"])
    assert rc == 0
    mask = read_image(out / "mask.png", "L") > 127
    assert mask.shape == gt.shape and (mask & gt).sum() / (mask | gt).sum() > 0.6
    trace = json.loads((out / "trace.json").read_text())
    assert trace["config"]["margin_deg"] == 12 and trace["views"][0]["size"][0] == 400
    assert (out / "trace.png").is_file() and (out / "overlay.png").is_file()


def test_cli_scripted_and_errors(pano, tmp_path, capsys):
    path, _ = pano
    answers = tmp_path / "answers.json"
    answers.write_text(json.dumps(['{"grid_boxes": [7], "object_name": "red box", "object_part": "red box", "small": false}']))
    official = ["predict", str(path), "--task", "x", "--scripted-vlm", str(answers), "--detector", "color:230,30,30", "--segmenter", "box", "--preset", "official"]
    # The authors keep a detection only with a box and a point; the colour detector gives boxes only.
    assert cli_main(official + ["--out", str(tmp_path / "o0")]) == 1
    assert "nothing_detected" in capsys.readouterr().err
    assert cli_main(official + ["--out", str(tmp_path / "o"), "--keep-detections", "all"]) == 0
    assert cli_main(["predict", str(tmp_path / "nope.jpg"), "--task", "x", "--out", str(tmp_path / "o2"), "--scripted-vlm", str(answers)]) == 2
    assert "not found" in capsys.readouterr().err
    assert cli_main(["predict", str(path), "--task", " ", "--out", str(tmp_path / "o3"), "--scripted-vlm", str(answers)]) == 2
    assert cli_main(["predict", str(path), "--task", "x", "--out", str(tmp_path / "o4"), "--vlm-base-url", "http://127.0.0.1:9/v1", "--vlm-model", "m", "--detector", "color:1,2,3", "--segmenter", "box"]) == 2
    assert "cannot reach" in capsys.readouterr().err
    bad = tmp_path / "bad.png"
    bad.write_bytes(b"not an image")
    assert cli_main(["predict", str(bad), "--task", "x", "--out", str(tmp_path / "o5"), "--scripted-vlm", str(answers)]) == 2


def test_cli_help_documents_every_option(capsys):
    with pytest.raises(SystemExit):
        cli_main(["predict", "--help"])
    text = capsys.readouterr().out
    from dataclasses import fields

    from pap_agent.config import PapConfig

    for f in fields(PapConfig):
        if f.name != "preset":
            assert "--" + f.name.replace("_", "-") in text


def test_demo_runs(tmp_path):
    assert cli_main(["demo", "--out", str(tmp_path)]) == 0
    assert (tmp_path / "red_chair" / "trace.png").is_file()


def test_cli_missing_model_folder_is_a_clear_error(pano, tmp_path, capsys):
    path, _ = pano
    answers = tmp_path / "a.txt"
    answers.write_text('{"grid_boxes": [7], "object_name": "x", "small": false}')
    rc = cli_main(["predict", str(path), "--task", "x", "--out", str(tmp_path / "o"), "--scripted-vlm", str(answers), "--detector", "color:1,2,3", "--segmenter", f"sam:{tmp_path / 'no_such_model'}"])
    assert rc == 2 and "cannot load a model" in capsys.readouterr().err
