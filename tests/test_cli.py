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


def test_pap_help_lists_every_command(capsys):
    with pytest.raises(SystemExit):
        cli_main(["--help"])
    text = " ".join(capsys.readouterr().out.split())
    for command in ("predict", "eval", "pap eval merge", "score", "report", "synth", "demo", "pap dataset qa", "pap dataset pseudo", "pap dataset stats", "pap annotate"):
        assert command in text, command
    assert "{predict,eval,demo,dataset,annotate}" in text
    assert cli_main(["dataset", "--help"]) == 0  # what the list names answers its own --help
    assert "pseudo" in capsys.readouterr().out
    with pytest.raises(SystemExit):
        cli_main(["dataset", "pseudo", "--help"])
    assert "--ray-address" in capsys.readouterr().out


def test_demo_runs(tmp_path):
    assert cli_main(["demo", "--out", str(tmp_path)]) == 0
    assert (tmp_path / "red_chair" / "trace.png").is_file()


def test_cli_missing_model_folder_is_a_clear_error(pano, tmp_path, capsys):
    path, _ = pano
    answers = tmp_path / "a.txt"
    answers.write_text('{"grid_boxes": [7], "object_name": "x", "small": false}')
    rc = cli_main(["predict", str(path), "--task", "x", "--out", str(tmp_path / "o"), "--scripted-vlm", str(answers), "--detector", "color:1,2,3", "--segmenter", f"sam:{tmp_path / 'no_such_model'}"])
    assert rc == 2 and "--segmenter" in (err := capsys.readouterr().err) and "no such folder" in err


# --- every bad input ends in one line, before any model loads or any work starts ---------------------------------

ANSWER = '{"grid_boxes": [7], "object_name": "red box", "object_part": "red box", "small": false}'


@pytest.fixture()
def answers(tmp_path):
    p = tmp_path / "answers.json"
    p.write_text(json.dumps([ANSWER]))
    return p


def _predict(image, out, *extra):
    return ["predict", str(image), "--task", "grab the red box", "--out", str(out), *extra]


def _one_line_error(capsys, *needles):
    err = capsys.readouterr().err
    assert err.startswith("pap: error: ") and err.count("\n") == 1, err
    for n in needles:
        assert n in err, err
    return err


def test_truncated_jpeg_is_refused_before_the_models(pano, tmp_path, answers, capsys):
    from PIL import Image

    erp = read_image(pano[0])
    Image.fromarray(erp).save(tmp_path / "p.jpg", quality=90)
    data = (tmp_path / "p.jpg").read_bytes()
    (tmp_path / "cut.jpg").write_bytes(data[: len(data) * 2 // 3])
    # The segmenter spec would fail too, so an image error proves the image is checked first.
    assert cli_main(_predict(tmp_path / "cut.jpg", tmp_path / "o", "--scripted-vlm", str(answers), "--detector", "color:230,30,30", "--segmenter", f"sam:{tmp_path / 'none'}")) == 2
    _one_line_error(capsys, "cannot read image", "cut.jpg")
    assert not (tmp_path / "o").exists()


def test_out_naming_a_file_is_refused_before_the_pipeline(pano, tmp_path, capsys):
    from tests.flaky_server import FlakyServer

    server = FlakyServer("### Output\n" + ANSWER)
    try:
        target = tmp_path / "out.txt"
        target.write_text("keep me")
        assert cli_main(_predict(pano[0], target, "--vlm-base-url", server.url, "--vlm-model", "m", "--detector", "color:230,30,30", "--segmenter", "box")) == 2
        _one_line_error(capsys, "--out", "exists and is not a folder")
        assert server.posts == 0 and target.read_text() == "keep me"
    finally:
        server.close()


@pytest.mark.parametrize(
    "device, needle",
    [("banana", "--device banana: not a torch device"), ("cuda", "--device cuda: "), ("cuda:7", "--device cuda:7: "), ("meta", "unsupported device type")],
)
def test_bad_devices(pano, tmp_path, answers, capsys, device, needle):
    import torch

    if (device == "cuda" and torch.cuda.is_available()) or (device == "cuda:7" and torch.cuda.device_count() > 7):
        pytest.skip("this machine has that GPU")
    assert cli_main(_predict(pano[0], tmp_path / "o", "--scripted-vlm", str(answers), "--detector", "color:230,30,30", "--segmenter", "box", "--device", device)) == 2
    err = _one_line_error(capsys, needle)
    if device == "cuda" and torch.version.cuda is None:
        assert "has no CUDA support" in err


def test_server_probe_honours_the_timeout(pano, tmp_path, capsys):
    from tests.flaky_server import FlakyServer

    server = FlakyServer("### Output\n" + ANSWER)
    server.get_delay = 2.0  # a server that hangs
    try:
        args = _predict(pano[0], tmp_path / "o", "--vlm-base-url", server.url, "--vlm-model", "m", "--detector", "color:230,30,30", "--segmenter", "box")
        assert cli_main(args + ["--vlm-timeout", "0.3"]) == 2
        _one_line_error(capsys, "--vlm-base-url", "no answer within --vlm-timeout 0.3 s")
        assert server.posts == 0
        assert cli_main(args + ["--vlm-timeout", "10"]) == 0  # a patient timeout waits for it
    finally:
        server.close()


@pytest.mark.parametrize(
    "extra, needles",
    [
        (["--vlm-timeout", "-1"], ["argument --vlm-timeout: must be > 0, got -1"]),
        (["--vlm-timeout", "0"], ["argument --vlm-timeout: must be > 0"]),
        (["--vlm-retries", "-2"], ["argument --vlm-retries: must be >= 0, got -2"]),
        (["--detector", "owlv2:/no/such/folder"], ["--detector owlv2:/no/such/folder: no such folder /no/such/folder"]),
        (["--detector", "yolo:x"], ["--detector yolo:x: unknown kind 'yolo'"]),
        (["--detector", "color:300,1,1"], ["color needs R,G,B in 0..255"]),
        (["--segmenter", "sam2:./missing"], ["--segmenter sam2:./missing: no such folder"]),
        (["--vlm", "qwen:Qwen/Qwen3-VL-8B-Instruct"], ["--scripted-vlm and --vlm: give only one VLM source"]),
        (["--grid-cols", "0"], ["grid_cols and grid_rows must be >= 1"]),
        (["--gaze", "sideways"], ["argument --gaze: invalid choice: 'sideways'"]),
    ],
)
def test_bad_model_and_option_flags(pano, tmp_path, answers, capsys, extra, needles):
    base = _predict(pano[0], tmp_path / "o", "--scripted-vlm", str(answers))
    flags = {"--detector": "color:230,30,30", "--segmenter": "box"}
    for k, v in flags.items():
        if k not in extra:
            base += [k, v]
    assert cli_main(base + extra) == 2
    _one_line_error(capsys, *needles)
    assert not (tmp_path / "o").exists()


def test_a_model_folder_of_another_kind_is_named_in_one_short_line(pano, tmp_path, answers, capsys):
    owl = tmp_path / "owl"
    owl.mkdir()
    (owl / "config.json").write_text(json.dumps({"model_type": "owlv2", "architectures": ["Owlv2ForObjectDetection"]}))
    assert cli_main(_predict(pano[0], tmp_path / "o", "--scripted-vlm", str(answers), "--detector", "color:230,30,30", "--segmenter", f"sam2:{owl}")) == 2
    err = _one_line_error(capsys, "--segmenter", "holds a 'owlv2' model", "sam2 needs sam2 or sam2_video")
    assert len(err) < 400


def test_rex_omni_http_without_a_server_is_refused_before_loading_the_vlm(pano, tmp_path, capsys):
    assert cli_main(_predict(pano[0], tmp_path / "o", "--vlm", f"qwen:{tmp_path / 'nothing-here'}/")) == 2
    _one_line_error(capsys, "--vlm", "no such folder")
    assert cli_main(_predict(pano[0], tmp_path / "o", "--vlm", "qwen:Qwen/Qwen3-VL-8B-Instruct")) == 2
    _one_line_error(capsys, "--detector rex-omni-http needs a server")


def test_a_good_merged_mask_is_a_result_even_when_most_views_are_empty(pano, tmp_path, capsys):
    """Cells 5-8 (the whole middle row) give many views; the box shows in few of them: exit 0, per-view outcomes in the trace."""
    path, gt = pano
    answers = tmp_path / "a.json"
    answers.write_text(json.dumps(['{"grid_boxes": [5, 6, 7, 8], "object_name": "red box", "object_part": "red box", "small": false}']))
    out = tmp_path / "o"
    assert cli_main(_predict(path, out, "--scripted-vlm", str(answers), "--detector", "color:230,30,30", "--segmenter", "box", "--view-size", "256")) == 0
    trace = json.loads((out / "trace.json").read_text())
    kinds = [(v["grounding"]["failure"] or {}).get("kind") for v in trace["views"]]
    assert len(kinds) >= 4 and kinds.count("nothing_detected") >= len(kinds) / 2 and kinds.count(None) >= 1
    assert trace["failure"] is None and trace["errors"] == []
    mask = read_image(out / "mask.png", "L") > 127
    assert (mask & gt).sum() / (mask | gt).sum() > 0.5


def test_sixteen_bit_grey_panorama_is_predicted_on_its_real_pixels(tmp_path, answers):
    """A 16-bit grey PNG used to become all white (the colour detector then matched the whole view)."""
    from PIL import Image

    erp, masks = make_scene((256, 512), [SynthObject("red box", 30, 0, 25, 20, color=(230, 230, 230))])
    grey = (erp.mean(-1) * 257 * 0.4).astype(np.uint16)  # a dark room: only the box is near white
    grey[masks["red box"]] = 60000
    Image.fromarray(grey).save(tmp_path / "g16.png")
    out = tmp_path / "o"
    assert cli_main(_predict(tmp_path / "g16.png", out, "--scripted-vlm", str(answers), "--detector", "color:233,233,233", "--segmenter", "box")) == 0
    mask = read_image(out / "mask.png", "L") > 127
    gt = masks["red box"]
    assert (mask & gt).sum() / (mask | gt).sum() > 0.6


def test_backend_errors_in_predict_exit_3(pano, tmp_path, capsys):
    from tests.flaky_server import FlakyServer

    server = FlakyServer("### Output\n" + ANSWER)
    server.down = True
    try:
        rc = cli_main(_predict(pano[0], tmp_path / "o", "--vlm-base-url", server.url, "--vlm-model", "m", "--vlm-retries", "0", "--detector", "color:230,30,30", "--segmenter", "box"))
        assert rc == 3 and "backend_error (routing)" in capsys.readouterr().err
    finally:
        server.close()
