"""The paper's baselines as methods: each request is what its official code sends, answers land on the panorama.

Every expected value below is transcribed from the official repositories at the
commits the methods table (docs/methods.md) names, with the file and line.
"""

from __future__ import annotations

import base64
import io
import json

import numpy as np
import pytest
from PIL import Image

from pap_agent.backends import BoxSegmenter
from pap_agent.backends.openai_chat import OpenAIChatClient, OpenAIVLM
from pap_agent.failures import FailureKind
from pap_agent.methods import get_method
from tests.fake_server import FakeServer

# JIA-Lab-research/VisionReasoner c013132, vision_reasoner/models/vision_reasoner_model.py:85-91 (DETECTION_TEMPLATE)
VR_TEMPLATE = (
    'Please find "{Question}" with bboxs and points.'
    "Compare the difference between object(s) and find the most closely matched object(s)."
    "Output the thinking process in <think> </think> and final answer in <answer> </answer> tags."
    "Output the bbox(es) and point(s) inside the interested object(s) in JSON format."
    "i.e., <think> thinking process here </think>"
    "<answer>{Answer}</answer>"
)
# vision_reasoner_model.py:254
VR_ANSWER = '[{"bbox_2d": [10,100,200,210], "point_2d": [30,110]}, {"bbox_2d": [225,296,706,786], "point_2d": [302,410]}]'
# hq-King/Affordance-R1 d040e27, evaluation_scripts/evaluation_aff_r1.py:120-127 (QUESTION_TEMPLATE)
AR1_TEMPLATE = (
    'Please answer "{Question}" with bboxs and points.'
    "Analyze the functional properties of specific parts of each object in the image and carefully find all the part(s) that matches the problem."
    "Output the thinking process in <think> </think>, rethinking process in <rethink> </rethink> and final answer in <answer> </answer> tags."
    "Output the bbox(es) and point(s) and affordance tpye(s) inside the interested object(s) in JSON format."
    "i.e., <think> thinking process here </think>"
    "<rethink> rethinking process here </rethink>"
    "<answer>{Answer}</answer>"
)
# evaluation_aff_r1.py:145
AR1_ANSWER = '[{"bbox_2d": [10,100,200,210], "point_2d": [30,110], "affordance": "hold"}, {"bbox_2d": [225,296,706,786], "point_2d": [302,410], "affordance": "grasp"}]'

OFFICIAL = {
    # name: (template, answer example, max_new_tokens: vrm.py:289 / evaluation_aff_r1.py:181)
    "vision-reasoner": (VR_TEMPLATE, VR_ANSWER, 2048),
    "affordance-r1": (AR1_TEMPLATE, AR1_ANSWER, 1024),
}
TASK = 'Where can I sit down?"'


@pytest.fixture()
def server():
    s = FakeServer()
    yield s
    s.close()


def panorama(h: int = 500) -> np.ndarray:
    """A smooth 2:1 test panorama with noise (a resize filter shows in it)."""
    rng = np.random.default_rng(3)
    y, x = np.mgrid[0:h, 0 : 2 * h]
    base = np.stack([x * 255 // (2 * h), y * 255 // h, (x + 3 * y) % 256], -1)
    return np.clip(base + rng.integers(-25, 25, base.shape), 0, 255).astype(np.uint8)


def decoded(part: dict) -> tuple[str, np.ndarray]:
    head, data = part["image_url"]["url"].split(",", 1)
    return head, np.asarray(Image.open(io.BytesIO(base64.b64decode(data))).convert("RGB"))


def served_vlm(server) -> OpenAIVLM:
    """What ``pap --vlm-base-url`` builds (1024 tokens, temperature 0): the method must ask its own settings."""
    return OpenAIVLM(OpenAIChatClient(server.url, "Ricky06662/VisionReasoner-7B", api_key_env=None, retries=0))


def box_answer(items) -> str:
    return "<think> the chair </think><answer>" + json.dumps(items) + "</answer>"


@pytest.mark.parametrize("name", ["vision-reasoner", "affordance-r1"])
def test_request_is_what_the_official_code_sends(server, name):
    template, example, max_new_tokens = OFFICIAL[name]
    server.script = [("ok", box_answer([{"bbox_2d": [100, 200, 300, 400], "point_2d": [200, 300]}]))]
    erp = panorama()
    get_method(name).predict(erp, TASK, vlm=served_vlm(server), segmenter=BoxSegmenter())
    (req,) = server.requests
    body = req["body"]
    # greedy decoding, the official token budget; nothing else (no schema, no system turn)
    assert {k: v for k, v in body.items() if k not in ("model", "messages")} == {"temperature": 0.0, "max_tokens": max_new_tokens}
    (turn,) = body["messages"]
    assert turn["role"] == "user" and [p["type"] for p in turn["content"]] == ["image_url", "text"]
    # the question: .lower().strip(".\"?!") (vision_reasoner_model.py:253, evaluation_aff_r1.py:144), then str.format
    assert turn["content"][1]["text"] == template.format(Question="where can i sit down", Answer=example)
    # image.resize((840, 840), PILImage.BILINEAR) (vision_reasoner_model.py:248, evaluation_aff_r1.py:139), lossless
    head, pixels = decoded(turn["content"][0])
    assert head == "data:image/png;base64"
    np.testing.assert_array_equal(pixels, np.asarray(Image.fromarray(erp).resize((840, 840), Image.BILINEAR)))


@pytest.mark.parametrize("name", ["vision-reasoner", "affordance-r1"])
def test_answer_boxes_land_on_the_same_fractions_of_the_panorama(server, name):
    # two boxes at known fractions of the 840x840 image sent; the box segmenter fills them
    fractions = [(0.25, 0.125, 0.5, 0.375), (0.75, 0.5, 0.875, 0.875)]
    items = [{"bbox_2d": [round(f * 840) for f in fr], "point_2d": [round((fr[0] + fr[2]) * 420), round((fr[1] + fr[3]) * 420)]} for fr in fractions]
    server.script = [("ok", box_answer(items))]
    erp = panorama(h=600)  # 1200x600: 1.43 x 0.71 ERP pixels per sent pixel
    pred = get_method(name).predict(erp, TASK, vlm=served_vlm(server), segmenter=BoxSegmenter())
    assert pred.failure is None and pred.mask.shape == (600, 1200)
    px_x, px_y = 1200 / 840, 600 / 840
    for x0, y0, x1, y1 in fractions:
        inside = np.zeros_like(pred.mask)
        inside[int(y0 * 600) + 2 : int(y1 * 600) - 2, int(x0 * 1200) + 2 : int(x1 * 1200) - 2] = True
        assert pred.mask[inside].all()
        # the box's edges on the panorama: within one sent pixel of the fractions
        region = pred.mask[int(y0 * 600) - 5 : int(y1 * 600) + 5, int(x0 * 1200) - 5 : int(x1 * 1200) + 5]
        ys, xs = np.nonzero(region)
        assert abs(xs.min() + int(x0 * 1200) - 5 - x0 * 1200) <= px_x + 0.5 and abs(xs.max() + 1 + int(x0 * 1200) - 5 - x1 * 1200) <= px_x + 0.5
        assert abs(ys.min() + int(y0 * 600) - 5 - y0 * 600) <= px_y + 0.5 and abs(ys.max() + 1 + int(y0 * 600) - 5 - y1 * 600) <= px_y + 0.5
    expected = sum((x1 - x0) * (y1 - y0) for x0, y0, x1, y1 in fractions) * 1200 * 600
    assert abs(pred.mask.sum() - expected) / expected < 0.02


@pytest.mark.parametrize("name", ["vision-reasoner", "affordance-r1"])
@pytest.mark.parametrize(
    "answer, kind",
    [
        ("", FailureKind.NO_ANSWER),
        ("<think>a chair</think> [{\"bbox_2d\": [1, 2, 3, 4]}]", FailureKind.UNPARSEABLE),  # no <answer> tags: no boxes
        ("<answer>[{'bbox_2d': [1, 2, 3, 4], 'point_2d': [2, 3]}]</answer>", FailureKind.UNPARSEABLE),  # json.loads raises
        ('<answer>[{"bbox_2d": [1, 2, 3, 4]}]</answer>', FailureKind.UNPARSEABLE),  # no point_2d: KeyError
        ('<answer>{"bbox_2d": [1, 2, 3, 4], "point_2d": [2, 3]}</answer>', FailureKind.UNPARSEABLE),  # a dict: items are its keys
        ("<answer>[]</answer>", FailureKind.NOTHING_DETECTED),
    ],
)
def test_unusable_answer_is_an_empty_mask_with_a_typed_failure(server, name, answer, kind):
    server.script = [("ok", answer)]
    pred = get_method(name).predict(panorama(), TASK, vlm=served_vlm(server), segmenter=BoxSegmenter())
    assert pred.failure is not None and pred.failure.kind is kind and not pred.errored
    assert not pred.mask.any()


def test_official_rounding_of_answer_coordinates():
    from pap_agent.methods.box_point_json import parse_box_point_answer

    # int(v * factor + 0.5) (vision_reasoner_model.py:135-144): 10.4 -> 10, 10.5 -> 11, and scaled by W/840
    boxes, points, failure = parse_box_point_answer('<answer>[{"bbox_2d": [10.4, 10.5, 100, 200], "point_2d": [50, 60]}]</answer>', 2.0, 0.5)
    assert failure is None and boxes == [[21, 5, 200, 100]] and points == [[100, 30]]


def _synth(tmp_path, scenes=1):
    from pap_agent.eval.synth import generate

    return generate(tmp_path / "synth", n_scenes=scenes, objects_per_scene=2, erp_hw=(128, 256), seed=1)


def test_cli_eval_records_typed_failures_and_refuses_to_resume_another_method(server, tmp_path, capsys):
    from pap_agent.cli import main
    from pap_agent.eval.runner import read_run_info, unique_results

    data = _synth(tmp_path)
    run = tmp_path / "run"
    server.script = [("ok", "I think it is the chair, no tags")]
    args = ["eval", str(data), "--out", str(run), "--method", "vision-reasoner", "--vlm-base-url", server.url, "--vlm-model", "vr", "--segmenter", "box", "--no-progress", "--vlm-retries", "0"]
    assert main(args) == 0
    out = capsys.readouterr().out
    assert "method: vision-reasoner (the ERP resized to 840x840)" in out
    recs = unique_results(run)
    assert recs and all(r["failed"] and r["failure"]["kind"] == "unparseable" for r in recs)
    # scored as the official script scores it: intersection 0, union = |GT| (evaluation_segmentation.py:34-39)
    assert all(r["intersection"] == 0 and r["union"] == r["gt_pixels"] > 0 for r in recs)
    assert read_run_info(run)["identity"]["method"]["name"] == "vision-reasoner"
    # the same folder with PAP (or another baseline) is refused before any model loads
    pap = ["eval", str(data), "--out", str(run), "--vlm-base-url", server.url, "--vlm-model", "vr", "--detector", "color:1,2,3", "--segmenter", "box", "--no-progress"]
    assert main(pap) == 2
    err = capsys.readouterr().err
    assert "method.name" in err and '"vision-reasoner" (run)' in err and '"pap" (now)' in err
    assert main(args[:5] + ["affordance-r1"] + args[6:]) == 2
    assert '"affordance-r1" (now)' in capsys.readouterr().err
    assert main(args) == 0  # the same method resumes
    assert main(["eval", "report", str(run)]) == 0
    assert "| method | vision-reasoner (the ERP resized to 840x840) |" in (run / "report.md").read_text()


# ----------------------------------------------------------------------------------------------- A4-Agent

A4_PROMPT_SHA256 = "a299ab9ea08162293f70c12c6522b31407dfa3cdf16afc5c99a9020ddff55251"
"""sha256 of mausam48/A4-Agent 0f6af78:system_prompts/thinker-base.md."""


def rex(name: str, *groups) -> str:
    """A Rex-Omni answer: ``<|object_ref_start|>NAME<|object_ref_end|><|box_start|><b>...<|box_end|>`` per group."""
    return "".join(f"<|object_ref_start|>{n}<|object_ref_end|><|box_start|>" + ", ".join("".join(f"<{v}>" for v in item) for item in items) + "<|box_end|>" for n, items in groups) + "<|im_end|>"


def thinker(part: str = "the seat of the chair") -> str:
    answer = {"task": "sit", "object_name": "chair", "object_part": part, "part_bbox": [0.25, 0.5, 0.5, 0.75], "key_points": [[0.375, 0.625]]}
    return "### Thinking\nThe chair.\n### Output\n" + json.dumps(answer, indent=4)


@pytest.fixture()
def rex_server():
    s = FakeServer()
    yield s
    s.close()


def a4_backends(server, rex_server, model: str = "gpt-4o", generation_config: dict | None = None):
    from pap_agent.backends.openai_chat import RexOmniHTTPDetector

    vlm = OpenAIVLM(OpenAIChatClient(server.url, model, api_key_env=None, retries=0), generation_config=generation_config)
    det = RexOmniHTTPDetector(OpenAIChatClient(rex_server.url, "IDEA-Research/Rex-Omni", api_key_env=None, retries=0))
    return dict(vlm=vlm, detector=det, segmenter=BoxSegmenter())


# Qwen/Qwen2.5-VL-7B-Instruct's generation_config.json carries sampling values like these (do_sample with a
# near-greedy temperature / top_p / top_k and a repetition penalty); here only their pass-through is tested.
QWEN_LIKE_GENERATION_CONFIG = {"do_sample": True, "temperature": 0.1, "top_p": 0.001, "top_k": 1, "repetition_penalty": 1.05, "eos_token_id": [151645, 151643]}


@pytest.mark.parametrize("model, generation_config, expected", [
    # create_model (model_utils.py:242-255): "gpt" in the name -> OpenAIInterface: temperature 0.7, max_tokens 8192 (model_utils.py:61,165-170)
    ("gpt-4o-2024-08-06", None, {"temperature": 0.7, "max_tokens": 8192}),
    ("openai/o3-mini", QWEN_LIKE_GENERATION_CONFIG, {"temperature": 0.7, "max_tokens": 8192}),
    # any other name -> LocalInterface to qwen_2_5vl_server.py: max_new_tokens=1280 and the checkpoint's defaults (:82); unknown: greedy
    ("Qwen/Qwen2.5-VL-7B-Instruct", None, {"temperature": 0.0, "max_tokens": 1280}),
    ("Qwen/Qwen2.5-VL-7B-Instruct", QWEN_LIKE_GENERATION_CONFIG, {"temperature": 0.1, "top_p": 0.001, "top_k": 1, "repetition_penalty": 1.05, "max_tokens": 1280}),
    # do_sample false: generate decodes greedily (its repetition penalty still applies)
    ("qwen3-vl", {"do_sample": False, "repetition_penalty": 1.05, "temperature": 0.7}, {"temperature": 0.0, "repetition_penalty": 1.05, "max_tokens": 1280}),
])
def test_a4_agent_requests_and_mask_on_the_panorama(server, rex_server, model, generation_config, expected):
    import hashlib

    from pap_agent.backends.encoding import roundtrip
    from pap_agent.methods.a4_agent import thinker_template

    assert hashlib.sha256(thinker_template().encode("utf-8")).hexdigest() == A4_PROMPT_SHA256
    server.script = [("ok", thinker())]
    box = (250, 500, 500, 750)  # Rex-Omni bins 0..999 of the 2000x1000 image
    rex_server.script = [("ok", rex("n", ("the seat of the chair", [box]), ("chair", [(0, 0, 999, 999)]))), ("ok", rex("n", ("the seat of the chair", [(375, 625)])))]
    erp = panorama(h=600)
    pred = get_method("a4-agent").predict(erp, "I want to sit down.", **a4_backends(server, rex_server, model, generation_config))
    (req,) = server.requests
    body = req["body"]
    assert {k: v for k, v in body.items() if k not in ("model", "messages")} == expected
    (turn,) = body["messages"]
    openai = model.startswith(("gpt", "openai"))
    # OpenAIInterface: text, then a PNG image (model_utils.py:150-163); LocalInterface: a JPEG (:205), image first (qwen_2_5vl_server.py:55-58)
    assert [p["type"] for p in turn["content"]] == (["text", "image_url"] if openai else ["image_url", "text"])
    text = turn["content"][0 if openai else 1]["text"]
    # thinker_prompt = thinker_system_prompt.replace("TASK", question) (agent.py:254)
    assert text == thinker_template().replace("TASK", "I want to sit down.")
    assert text.startswith('Given the image of a scene, the task is to decide which object to use and predict the part of the object that matches the provided task. The task instruction is "I want to sit down.". ')
    head, pixels = decoded(turn["content"][1 if openai else 0])
    resized = np.asarray(Image.fromarray(erp).resize((2000, 1000), Image.LANCZOS))
    if openai:
        assert head == "data:image/png;base64"
        np.testing.assert_array_equal(pixels, resized)
    else:  # image.save(buf, format='JPEG'): PIL's default quality, 75
        assert head == "data:image/jpeg;base64"
        np.testing.assert_array_equal(pixels, roundtrip(resized, "jpeg:75"))
    # the choice is in the trace
    request = pred.trace()["request"]
    assert request["interface"] == ("OpenAIInterface" if openai else "LocalInterface") and request["model"] == model
    assert request["max_tokens"] == expected["max_tokens"] and request["generation_config_known"] == (generation_config is not None)
    # the spotter: Rex-Omni detection, then pointing, of object_part on the same image (agent.py:36-63)
    asked = [m["content"][-1]["text"] for m in (r["body"]["messages"][-1] for r in rex_server.requests)]
    assert asked == ["Detect the seat of the chair. Output the bounding box coordinates in [x0, y0, x1, y1] format.", "Point to the seat of the chair."]
    assert decoded(rex_server.requests[0]["body"]["messages"][-1]["content"][0])[1].shape == (1000, 2000, 3)
    # only the first category (key_list[0]) is kept: the seat's box, not the chair's
    assert pred.failure is None and len(pred.prompts) == 1 and pred.prompts[0].box is not None
    ys, xs = np.nonzero(pred.mask)
    for got, frac, size in ((xs.min(), box[0], 1200), (xs.max() + 1, box[2], 1200), (ys.min(), box[1], 600), (ys.max() + 1, box[3], 600)):
        assert abs(got - frac / 999 * size) <= size / (2000 if size == 1200 else 1000) * 1 + 1


def test_a4_agent_pairing_and_failures(server, rex_server):
    # 1 box, 2 points: "If bboxes list length mismatches points, we will ignore bboxes (points-only)" (agent.py:91-104)
    server.script = [("ok", thinker())]
    rex_server.script = [("ok", rex("n", ("the seat of the chair", [(250, 500, 500, 750)]))), ("ok", rex("n", ("the seat of the chair", [(300, 600), (400, 700)])))]
    pred = get_method("a4-agent").predict(panorama(), "sit", **a4_backends(server, rex_server))
    assert len(pred.prompts) == 2 and all(p.box is None and len(p.points) == 1 for p in pred.prompts)
    assert pred.failure.kind is FailureKind.EMPTY_MASK  # the box segmenter fills boxes only
    # Rex-Omni's negative detection answer with points found: {part: []} is not None (agent.py:46-52,65-68;
    # rex_omni/parser.py:126-128), so spotter_segmentation prompts each point alone (agent.py:95-110)
    rex_server.requests.clear()
    rex_server.script = [("ok", "<|object_ref_start|>the seat of the chair<|object_ref_end|><|box_start|>None<|box_end|><|im_end|>"), ("ok", rex("n", ("the seat of the chair", [(300, 600)])))]
    pred = get_method("a4-agent").predict(panorama(), "sit", **a4_backends(server, rex_server))
    assert pred.detections["boxes"] == [] and pred.detections["box_categories"] == ["the seat of the chair"]
    assert len(pred.prompts) == 1 and pred.prompts[0].box is None and len(pred.prompts[0].points) == 1
    # key_list[0] is the answer's first category even when it holds nothing: a later category's box is not used
    rex_server.requests.clear()
    rex_server.script = [("ok", rex("n", ("the seat", []), ("chair", [(0, 0, 999, 999)]))), ("ok", rex("n", ("the seat", [(300, 600)])))]
    pred = get_method("a4-agent").predict(panorama(), "sit", **a4_backends(server, rex_server))
    assert len(pred.prompts) == 1 and pred.prompts[0].box is None
    # no category in the box answer: bboxes = None, no mask (agent.py:51-52,66-68), though points were found
    rex_server.requests.clear()
    rex_server.script = [("ok", "nothing<|im_end|>"), ("ok", rex("n", ("the seat of the chair", [(300, 600)])))]
    pred = get_method("a4-agent").predict(panorama(), "sit", **a4_backends(server, rex_server))
    assert pred.failure.kind is FailureKind.NOTHING_DETECTED and not pred.mask.any() and pred.prompts == []
    # no point at all: spotter_detection returns None, None (agent.py:58-68): no mask
    rex_server.requests.clear()
    rex_server.script = [("ok", rex("n", ("the seat of the chair", [(250, 500, 500, 750)]))), ("ok", "nothing<|im_end|>")]
    pred = get_method("a4-agent").predict(panorama(), "sit", **a4_backends(server, rex_server))
    assert pred.failure.kind is FailureKind.NOTHING_DETECTED and not pred.mask.any()
    # the prompt's own example copied (a trailing comma): json.loads raises in extract_json (agent_utils.py:24)
    rex_server.requests.clear()
    for answer, kind in [("### Output\n{\n    \"object_part\": \"the seat\",\n}", FailureKind.UNPARSEABLE), ("### Output\nno json", FailureKind.UNPARSEABLE),
                         ('### Output\n{"object_name": "chair"}', FailureKind.NO_OBJECT), ('### Output\n{"object_part": "seat", "part_bbox": [0.1, 0.1, 0.2, 0.2], "key_points": []}', FailureKind.UNPARSEABLE)]:
        server.script = [("ok", answer)]
        pred = get_method("a4-agent").predict(panorama(), "sit", **a4_backends(server, rex_server))
        assert pred.failure.kind is kind and not pred.mask.any()
    assert rex_server.requests == []  # the spotter never ran


# ----------------------------------------------------------------------------------------------- --grounder

def test_grounder_asks_the_method_on_the_view_and_scales_back(server):
    from pap_agent.methods.grounder import GrounderDetector

    server.script = [("ok", box_answer([{"bbox_2d": [210, 210, 630, 630], "point_2d": [420, 420]}]))]
    view = panorama(h=450)[:, :600]  # a 600x450 "view"
    det = GrounderDetector(get_method("vision-reasoner"), served_vlm(server)).detect(view, "red chair")
    turn = server.requests[0]["body"]["messages"][0]
    assert turn["content"][1]["text"] == VR_TEMPLATE.format(Question="red chair", Answer=VR_ANSWER)
    np.testing.assert_array_equal(decoded(turn["content"][0])[1], np.asarray(Image.fromarray(view).resize((840, 840), Image.BILINEAR)))
    # x_factor = 600 / 840, y_factor = 450 / 840, int(v * f + 0.5) (vision_reasoner_model.py:135-144)
    np.testing.assert_array_equal(det.boxes, [[150, 113, 450, 338]])
    np.testing.assert_array_equal(det.points, [[300, 225]])


def test_cli_predict_with_a_grounder_inside_pap(server, tmp_path):
    from pap_agent.cli import main
    from pap_agent.synth import SynthObject, make_scene

    erp, masks = make_scene((256, 512), [SynthObject("red chair", 30.0, 0.0, 30.0, 25.0, color=(220, 40, 40))], seed=0)
    Image.fromarray(erp).save(tmp_path / "pano.png")
    routing = '### Thinking\nx\n### Output\n{"grid_boxes": [7], "task": "sit", "object_name": "red chair", "object_part": "seat", "small": false}'
    (tmp_path / "answers.json").write_text(json.dumps([routing]))
    server.script = [("ok", box_answer([{"bbox_2d": [200, 200, 640, 640], "point_2d": [420, 420]}]))]
    out = tmp_path / "out"
    code = main(["predict", str(tmp_path / "pano.png"), "--task", "sit", "--out", str(out), "--scripted-vlm", str(tmp_path / "answers.json"),
                 "--grounder", "vision-reasoner", "--detector-base-url", server.url, "--detector-model", "vr", "--segmenter", "box", "--vlm-retries", "0"])
    assert code == 0
    trace = json.loads((out / "trace.json").read_text())
    assert trace["config"]["point_pairing"] == "zip" and trace["config"]["multimask"] == "best"  # the method's SAM-2 call
    assert server.requests and all(decoded(r["body"]["messages"][0]["content"][0])[1].shape == (840, 840, 3) for r in server.requests)
    view = trace["views"][0]
    w, h = view["size"]
    assert view["grounding"]["detections"]["boxes"] == [[int(200 * w / 840 + 0.5), int(200 * h / 840 + 0.5), int(640 * w / 840 + 0.5), int(640 * h / 840 + 0.5)]]
    assert trace["views"][0]["grounding"]["queries"] == ["red chair"]


def test_grounder_flags_are_checked_before_anything_runs(tmp_path, capsys):
    from pap_agent.cli import main

    pano = tmp_path / "p.png"
    Image.fromarray(panorama(h=64)).save(pano)
    (tmp_path / "answers.json").write_text(json.dumps(["no answer"]))
    base = ["predict", str(pano), "--task", "sit", "--out", str(tmp_path / "o"), "--scripted-vlm", str(tmp_path / "answers.json")]
    assert main(base + ["--grounder", "vision-reasoner"]) == 2
    assert "--grounder vision-reasoner: needs its model" in capsys.readouterr().err
    assert main(base + ["--grounder", "vision-reasoner", "--detector-base-url", "http://127.0.0.1:9/v1"]) == 2
    assert "--detector-model is still IDEA-Research/Rex-Omni" in capsys.readouterr().err
    assert main(base + ["--method", "a4-agent", "--grounder", "vision-reasoner"]) == 2
    assert "does not combine with --method a4-agent" in capsys.readouterr().err


# ----------------------------------------------------------------------------------------------- in process

def tiny_qwen_recording(tmp_path, monkeypatch):
    """``(folder, vlm, calls)``: a tiny Qwen2.5-VL in process whose ``generate`` records its non-tensor arguments, then runs 2 tokens."""
    from pap_agent.backends.hf_qwen import QwenVL
    from tests import tiny_models

    folder = str(tiny_models.tiny_qwen_vl(tmp_path / "qwen", "qwen2_5_vl"))
    vlm = QwenVL(folder, max_new_tokens=3)
    calls, original = [], vlm.model.generate

    def generate(**kw):  # what the method asks for; then a short run (a tiny model never ends on its own)
        calls.append({k: v for k, v in kw.items() if not hasattr(v, "shape")})
        return original(**dict(kw, max_new_tokens=2))

    monkeypatch.setattr(vlm.model, "generate", generate)
    return folder, vlm, calls


def test_in_process_qwen25vl_gets_what_the_reference_processor_makes(tmp_path, monkeypatch):
    pytest.importorskip("torch")
    pytest.importorskip("transformers")
    from tests.test_hf_backends import QWEN_OFFICIAL, intensity_mad, reference_qwen_processor, run_captured

    folder, vlm, calls = tiny_qwen_recording(tmp_path, monkeypatch)
    erp = panorama(h=420)
    method = get_method("vision-reasoner")
    pred, outer, (vis_args, vis_kwargs), _ = run_captured(vlm, lambda: method.predict(erp, TASK, vlm=vlm, segmenter=BoxSegmenter()))
    assert pred.failure is not None and pred.failure.kind in (FailureKind.UNPARSEABLE, FailureKind.NO_ANSWER)  # a random model
    # greedy, 2048 new tokens (vision_reasoner_model.py:289)
    assert calls == [{"max_new_tokens": 2048, "do_sample": False}]
    # the processor: the 840x840 bilinear resize and the filled template in one user turn, the chat template's default system turn
    image = np.asarray(Image.fromarray(erp).resize((840, 840), Image.BILINEAR))
    proc = reference_qwen_processor(folder, "qwen2_5_vl", monkeypatch)
    messages = [{"role": "user", "content": [{"type": "image"}, {"type": "text", "text": VR_TEMPLATE.format(Question="where can i sit down", Answer=VR_ANSWER)}]}]
    rendered = proc.apply_chat_template(messages, add_generation_prompt=True, tokenize=False)
    assert rendered.startswith("<|im_start|>system\nYou are a helpful assistant.<|im_end|>\n<|im_start|>user\n<|vision_start|>")
    ref = proc(text=[rendered], images=[image], return_tensors="pt")
    np.testing.assert_array_equal(outer["input_ids"].numpy(), ref["input_ids"].numpy())
    assert ref["image_grid_thw"].tolist() == [[1, 60, 60]]  # 840 / 14: smart_resize keeps 840x840 (a multiple of 28)
    pixels = vis_kwargs.get("hidden_states", vis_args[0] if vis_args else None)
    p = QWEN_OFFICIAL["qwen2_5_vl"]["patch_size"]
    assert intensity_mad(pixels.numpy().reshape(len(pixels), 3, 2 * p * p), ref["pixel_values"].numpy().reshape(len(pixels), 3, 2 * p * p), QWEN_OFFICIAL["qwen2_5_vl"]["image_std"], 1, "vision-reasoner pixel_values") == 0.0


def test_in_process_a4_agent_asks_as_its_local_server(tmp_path, monkeypatch):
    pytest.importorskip("torch")
    pytest.importorskip("transformers")
    from pap_agent.backends.encoding import roundtrip
    from pap_agent.methods.a4_agent import thinker_template
    from tests.test_hf_backends import reference_qwen_processor, run_captured

    folder, vlm, calls = tiny_qwen_recording(tmp_path, monkeypatch)
    erp = panorama(h=300)
    pred, outer, _, _ = run_captured(vlm, lambda: get_method("a4-agent").predict(erp, "sit", vlm=vlm, detector=None, segmenter=BoxSegmenter()))
    assert pred.failure is not None  # a random model's answer
    # qwen_2_5vl_server.py:82: model.generate(**inputs, max_new_tokens=1280): sampling from the checkpoint's generation config
    assert calls == [{"max_new_tokens": 1280}]
    # LocalInterface: the image as a PIL JPEG (default quality 75, model_utils.py:205), then the text (qwen_2_5vl_server.py:55-58)
    image = roundtrip(np.asarray(Image.fromarray(erp).resize((2000, 1000), Image.LANCZOS)), "jpeg:75")
    proc = reference_qwen_processor(folder, "qwen2_5_vl", monkeypatch)
    messages = [{"role": "user", "content": [{"type": "image"}, {"type": "text", "text": thinker_template().replace("TASK", "sit")}]}]
    ref = proc(text=[proc.apply_chat_template(messages, add_generation_prompt=True, tokenize=False)], images=[image], return_tensors="pt")
    np.testing.assert_array_equal(outer["input_ids"].numpy(), ref["input_ids"].numpy())


def test_cli_predict_with_a_method_writes_the_mask_on_the_panorama(server, tmp_path):
    from pap_agent.cli import main

    Image.fromarray(panorama(h=200)).save(tmp_path / "pano.png")
    server.script = [("ok", box_answer([{"bbox_2d": [420, 0, 840, 420], "point_2d": [600, 200]}]))]
    out = tmp_path / "out"
    assert main(["predict", str(tmp_path / "pano.png"), "--task", "sit", "--out", str(out), "--method", "affordance-r1", "--vlm-base-url", server.url, "--vlm-model", "ar1", "--segmenter", "box"]) == 0
    mask = np.asarray(Image.open(out / "mask.png")) > 127
    assert mask.shape == (200, 400) and mask[:100, 200:].all() and not mask[100:].any() and not mask[:, :200].any()
    trace = json.loads((out / "trace.json").read_text())
    assert trace["method"] == "affordance-r1" and trace["sent_size"] == [840, 840] and not (out / "trace.png").exists()
    server.script = [("ok", "<answer>oops</answer>")]
    assert main(["predict", str(tmp_path / "pano.png"), "--task", "sit", "--out", str(out), "--method", "affordance-r1", "--vlm-base-url", server.url, "--vlm-model", "ar1", "--segmenter", "box"]) == 1


@pytest.mark.parametrize("extra", [["--method", "vision-reasoner"], ["--method", "a4-agent"], ["--grounder", "affordance-r1"]])
def test_cli_oracle_rows_answer_in_the_method_format(tmp_path, capsys, extra):
    from pap_agent.cli import main
    from pap_agent.eval.runner import read_run_info, unique_results

    data = _synth(tmp_path)
    run = tmp_path / "run"
    assert main(["eval", str(data), "--out", str(run), "--oracle", "all", "--limit", "3", "--no-progress", *extra]) == 0
    recs = unique_results(run)
    assert len(recs) == 3 and not any(r["failed"] for r in recs) and np.mean([r["iou"] for r in recs]) > 0.8
    identity = read_run_info(run)["identity"]
    assert identity["backends"]["vlm"]["kind"] == ("oracle" if extra[0] == "--grounder" else f"oracle-{extra[1]}-format")
    if extra[0] == "--grounder":
        assert identity["method"]["grounder"] == "affordance-r1" and identity["config"]["point_pairing"] == "zip"
        assert "grounding by affordance-r1 in the gaze views" in capsys.readouterr().out


@pytest.mark.parametrize("method, checkpoint", [("vision-reasoner", "facebook/sam2-hiera-large"), ("affordance-r1", "facebook/sam2-hiera-large"), ("a4-agent", "facebook/sam2.1-hiera-large"), ("pap", "facebook/sam2.1-hiera-large")])
def test_a_baseline_gets_its_official_sam2_checkpoint_by_default(method, checkpoint):
    # evaluation_segmentation.py:24, evaluation_aff_r1.py:18, agent.py:200; PAP: the registry's default
    from pap_agent.cli import build_parser
    from pap_agent.preflight import check_method_args, describe_backends

    args = build_parser().parse_args(["eval", "data", "--out", "run", "--method", method, "--vlm-base-url", "http://127.0.0.1:9/v1", "--vlm-model", "m"])
    check_method_args(args)
    assert describe_backends(args)["segmenter"]["model"] == checkpoint
    args = build_parser().parse_args(["eval", "data", "--out", "run", "--method", method, "--segmenter", "sam2:mine"])
    check_method_args(args)
    assert describe_backends(args, need_vlm=False)["segmenter"]["model"] == "mine"


# ----------------------------------------------------------------------------------------------- --method-input

class RecordingBoxSegmenter(BoxSegmenter):
    """The box segmenter, recording the images it is given."""

    def __init__(self):
        super().__init__()
        self.images = []

    def segment(self, image, prompts, *, multimask="auto"):
        self.images.append(np.array(image))
        return super().segment(image, prompts, multimask=multimask)


@pytest.mark.parametrize("name", ["vision-reasoner", "affordance-r1"])
@pytest.mark.parametrize("method_input", ["resized", "original"])
def test_method_input_says_where_sam_runs(server, name, method_input):
    server.script = [("ok", box_answer([{"bbox_2d": [210, 210, 630, 630], "point_2d": [420, 420]}]))]
    erp = panorama(h=600)  # 1200x600
    seg = RecordingBoxSegmenter()
    method = get_method(name, method_input)
    assert method.identity()["method_input"] == method_input
    pred = method.predict(erp, TASK, vlm=served_vlm(server), segmenter=seg)
    # the VLM gets 840x840 either way (vision_reasoner_model.py:248, evaluation_aff_r1.py:139)
    (turn,) = server.requests[0]["body"]["messages"]
    np.testing.assert_array_equal(decoded(turn["content"][0])[1], np.asarray(Image.fromarray(erp).resize((840, 840), Image.BILINEAR)))
    (image,) = seg.images
    if method_input == "resized":  # the ERP at 840x840 segmented, the mask nearest-resized back
        assert image.shape == (840, 840, 3)
        np.testing.assert_array_equal(pred.prompts[0].box, [210, 210, 630, 630])
    else:  # the full ERP segmented, the answer scaled by W / 840, H / 840, int(v * f + 0.5) (vrm:135-144,246; eval:32-41,197-198,216)
        np.testing.assert_array_equal(image, erp)
        np.testing.assert_array_equal(pred.prompts[0].box, [int(210 * 1200 / 840 + 0.5), int(210 * 600 / 840 + 0.5), int(630 * 1200 / 840 + 0.5), int(630 * 600 / 840 + 0.5)])
        np.testing.assert_array_equal(pred.prompts[0].points, [[600, 300]])
        ys, xs = np.nonzero(pred.mask)
        assert (xs.min(), xs.max() + 1, ys.min(), ys.max() + 1) == (300, 900, 150, 450)
    assert pred.failure is None and pred.mask.shape == (600, 1200)


def test_method_input_flag_is_checked_and_recorded(server, tmp_path, capsys):
    from pap_agent.cli import main
    from pap_agent.eval.runner import read_run_info

    data = _synth(tmp_path)
    base = ["eval", str(data), "--vlm-base-url", server.url, "--vlm-model", "vr", "--segmenter", "box", "--no-progress", "--limit", "1", "--vlm-retries", "0"]
    for method in ("a4-agent", "pap"):
        assert main(base + ["--out", str(tmp_path / method), "--method", method, "--method-input", "original"]) == 2
        assert "--method-input original: only --method vision-reasoner or affordance-r1" in capsys.readouterr().err
    server.script = [("ok", box_answer([{"bbox_2d": [0, 0, 420, 420], "point_2d": [200, 200]}]))]
    assert main(base + ["--out", str(tmp_path / "vr"), "--method", "vision-reasoner", "--method-input", "original"]) == 0
    identity = read_run_info(tmp_path / "vr")["identity"]
    assert identity["method"]["method_input"] == "original" and identity["method"]["segmenter_dtype"] == "float32"
    assert main(base + ["--out", str(tmp_path / "vr"), "--method", "vision-reasoner"]) == 2  # resized: another run
    assert "method.method_input" in capsys.readouterr().err


def test_a4_agent_thinker_choice_is_in_the_run_identity(server, tmp_path):
    from pap_agent.cli import main
    from pap_agent.eval.runner import read_run_info

    data = _synth(tmp_path)
    gen = tmp_path / "generation_config.json"
    gen.write_text(json.dumps(QWEN_LIKE_GENERATION_CONFIG))
    server.script = [("ok", thinker())]
    base = ["eval", str(data), "--method", "a4-agent", "--vlm-base-url", server.url, "--detector", "color:1,2,3", "--segmenter", "box", "--no-progress", "--limit", "1", "--vlm-retries", "0"]
    assert main(base + ["--out", str(tmp_path / "qwen"), "--vlm-model", "Qwen/Qwen2.5-VL-7B-Instruct", "--vlm-generation-config", str(gen)]) == 0
    body = server.requests[-1]["body"]
    assert body["max_tokens"] == 1280 and body["top_p"] == 0.001 and body["messages"][0]["content"][0]["type"] == "image_url"
    thinker_id = read_run_info(tmp_path / "qwen")["identity"]["method"]["thinker"]
    assert thinker_id["interface"] == "LocalInterface" and thinker_id["sampling"] == {"top_p": 0.001, "top_k": 1, "repetition_penalty": 1.05} and thinker_id["temperature"] == 0.1
    assert main(base + ["--out", str(tmp_path / "gpt"), "--vlm-model", "gpt-4o"]) == 0
    assert server.requests[-1]["body"]["max_tokens"] == 8192
    thinker_id = read_run_info(tmp_path / "gpt")["identity"]["method"]["thinker"]
    assert thinker_id["interface"] == "OpenAIInterface" and thinker_id["temperature"] == 0.7 and thinker_id["text_first"]
