"""The OpenAI-compatible HTTP backends against a real loopback server, and Rex-Omni's official parser."""

import base64
import io

import numpy as np
import pytest
from PIL import Image

from pap_agent.backends.base import BackendError
from pap_agent.backends.openai_chat import OpenAIChatClient, OpenAIVLM, RexOmniHTTPDetector
from tests.fake_server import FakeServer


@pytest.fixture()
def server():
    s = FakeServer()
    yield s
    s.close()


def test_vlm_request_shape_and_secret_key(server, monkeypatch):
    monkeypatch.setenv("PAP_TEST_KEY", "sk-secret")
    server.script = [("ok", "hello")]
    client = OpenAIChatClient(server.url, "qwen", api_key_env="PAP_TEST_KEY", retries=0)
    vlm = OpenAIVLM(client, json_schema={"type": "object"})
    assert vlm.chat(np.zeros((8, 16, 3), np.uint8), "where?", system="sys") == "hello"
    req = server.requests[0]
    assert req["auth"] == "Bearer sk-secret"
    body = req["body"]
    assert body["temperature"] == 0.0 and body["max_tokens"] == 1024 and body["response_format"]["type"] == "json_schema"
    assert body["messages"][0]["role"] == "system"
    assert "sk-secret" not in repr(client)


def _decoded(part: dict) -> tuple[str, np.ndarray]:
    """MIME type and pixels of an ``image_url`` content part."""
    head, data = part["image_url"]["url"].split(",", 1)
    return head, np.asarray(Image.open(io.BytesIO(base64.b64decode(data))).convert("RGB"))


def _photo_like(h=48, w=64):
    """Smooth colours plus noise: JPEG loses something on it, PNG nothing."""
    rng = np.random.default_rng(1)
    y, x = np.mgrid[0:h, 0:w]
    base = np.stack([x * 255 // w, y * 255 // h, (x + y) * 127 // (h + w)], -1)
    return np.clip(base + rng.integers(-20, 20, (h, w, 3)), 0, 255).astype(np.uint8)


def test_vlm_sends_lossless_png_by_default_and_jpeg_on_request(server):
    server.script = [("ok", "a")]
    img = _photo_like()
    OpenAIVLM(OpenAIChatClient(server.url, "qwen", api_key_env=None, retries=0)).chat(img, "where?")
    head, pixels = _decoded(server.requests[0]["body"]["messages"][0]["content"][0])
    assert head == "data:image/png;base64" and np.array_equal(pixels, img)
    OpenAIVLM(OpenAIChatClient(server.url, "qwen", api_key_env=None, retries=0), image_encoding="jpeg:75").chat(img, "where?")
    head, pixels = _decoded(server.requests[1]["body"]["messages"][0]["content"][0])
    buf = io.BytesIO()
    Image.fromarray(img).save(buf, format="JPEG")  # PIL's default quality, the authors' encoding
    assert head == "data:image/jpeg;base64" and np.array_equal(pixels, np.asarray(Image.open(buf)))
    assert not np.array_equal(pixels, img)
    with pytest.raises(ValueError, match="image encoding"):
        OpenAIVLM(OpenAIChatClient(server.url, "q", api_key_env=None), image_encoding="webp")


def test_vlm_chat_many_sends_the_images_in_order_then_the_text(server):
    server.script = [("ok", "seven")]
    images = [np.full((8 + i, 16, 3), 30 * i, np.uint8) for i in range(7)]
    vlm = OpenAIVLM(OpenAIChatClient(server.url, "qwen", api_key_env=None, retries=0))
    assert vlm.chat_many(images, "which one?", system="sys") == "seven"
    messages = server.requests[0]["body"]["messages"]
    assert [m["role"] for m in messages] == ["system", "user"]
    parts = messages[1]["content"]
    assert [p["type"] for p in parts] == ["image_url"] * 7 + ["text"] and parts[-1]["text"] == "which one?"
    for part, img in zip(parts[:7], images, strict=True):
        assert np.array_equal(_decoded(part)[1], img)


def test_retries_after_500_and_malformed(server):
    server.script = [("status", 500), ("malformed", "{not json"), ("ok", "fine")]
    client = OpenAIChatClient(server.url, "m", api_key_env=None, retries=3, backoff=0.01)
    assert client.complete([{"role": "user", "content": "x"}]) == "fine"
    assert len(server.requests) == 3


def test_gives_up_with_reason(server):
    server.script = [("status", 503)]
    client = OpenAIChatClient(server.url, "m", api_key_env=None, retries=2, backoff=0.01)
    with pytest.raises(BackendError, match="HTTP 503"):
        client.complete([])
    assert len(server.requests) == 3
    server.script = [("status", 400)]
    with pytest.raises(BackendError, match="HTTP 400"):
        client.complete([])


def test_timeout_then_retry(server):
    server.script = [("sleep", 1.0), ("ok", "quick")]
    client = OpenAIChatClient(server.url, "m", api_key_env=None, timeout=0.3, retries=1, backoff=0.01)
    assert client.complete([]) == "quick"


def test_unreachable_server():
    client = OpenAIChatClient("http://127.0.0.1:9/v1", "m", api_key_env=None, retries=0)
    with pytest.raises(BackendError, match="cannot reach"):
        client.complete([])


def test_rex_omni_http_sends_the_official_settings(server):
    server.script = [
        ("ok", "<|object_ref_start|>cup<|object_ref_end|><|box_start|><100><100><300><400><|box_end|>"),
        ("ok", "<|object_ref_start|>cup<|object_ref_end|><|box_start|><200><250><|box_end|>"),
    ]
    img = _photo_like(100, 200)
    det = RexOmniHTTPDetector(OpenAIChatClient(server.url, "rex", api_key_env=None, retries=0))
    d = det.detect(img, "cup")
    np.testing.assert_allclose(d.boxes, [[100 / 999 * 200, 100 / 999 * 100, 300 / 999 * 200, 400 / 999 * 100]], atol=1e-3)
    np.testing.assert_allclose(d.points, [[200 / 999 * 200, 250 / 999 * 100]], atol=1e-3)
    assert d.box_names == ("cup",) and d.point_names == ("cup",)
    box_req, point_req = (r["body"] for r in server.requests)
    # IDEA-Research/Rex-Omni rex_omni/wrapper.py: RexOmniWrapper defaults, vLLM SamplingParams and messages
    for body in (box_req, point_req):
        assert body["messages"][0] == {"role": "system", "content": "You are a helpful assistant"}
        assert body["temperature"] == 0.0 and body["top_k"] == 1 and body["repetition_penalty"] == 1.05 and body["max_tokens"] == 4096
        assert body["skip_special_tokens"] is False and body["stop"] == ["<|im_end|>"]
        assert body["mm_processor_kwargs"] == {"min_pixels": 16 * 28 * 28, "max_pixels": 2560 * 28 * 28}
        head, pixels = _decoded(body["messages"][1]["content"][0])
        assert head == "data:image/png;base64" and np.array_equal(pixels, img)
    assert box_req["messages"][1]["content"][1]["text"] == "Detect cup. Output the bounding box coordinates in [x0, y0, x1, y1] format."
    assert point_req["messages"][1]["content"][1]["text"] == "Point to cup."


def test_rex_omni_http_keeps_the_boxes_of_an_answer_cut_by_the_token_limit(server):
    server.script = [("ok", "<|object_ref_start|>chair<|object_ref_end|><|box_start|><100><200><300><400>, <500><600><700><800>"), ("ok", "nothing")]
    d = RexOmniHTTPDetector(OpenAIChatClient(server.url, "rex", api_key_env=None, retries=0)).detect(np.zeros((500, 1000, 3), np.uint8), "chair")
    assert len(d.boxes) == 2 and len(d.points) == 0


# Expected values: IDEA-Research/Rex-Omni rex_omni/parser.py parse_standard_prediction(text, w=1000, h=500), run on these texts.
OFFICIAL_PARSES = [
    ("<|object_ref_start|>chair<|object_ref_end|><|box_start|><0><35><980><987>, <646><0><999><940><|box_end|><|im_end|>",
     [("chair", [0.0, 17.5175, 980.981, 493.994]), ("chair", [646.647, 0.0, 1000.0, 470.470])], []),
    # cut by the token limit after a complete box: the official parser appends <|box_end|> and keeps both
    ("<|object_ref_start|>chair<|object_ref_end|><|box_start|><100><200><300><400>, <500><600><700><800>",
     [("chair", [100.100, 100.100, 300.300, 200.200]), ("chair", [500.501, 300.300, 700.701, 400.400])], []),
    # cut inside a box: the two complete numbers read as a point
    ("<|object_ref_start|>chair<|object_ref_end|><|box_start|><100><200><300><400>, <500><600><7",
     [("chair", [100.100, 100.100, 300.300, 200.200])], [("chair", [500.501, 300.300])]),
    ("<|object_ref_start|> red cup <|object_ref_end|><|box_start|><1><2><3><4><|box_end|>, <|object_ref_start|>mug<|object_ref_end|><|box_start|><5><6><7><8><|box_end|>",
     [("red cup", [1.001, 1.001, 3.003, 2.002]), ("mug", [5.005, 3.003, 7.007, 4.004])], []),
    ("<|object_ref_start|>cup<|object_ref_end|><|box_start|><1><2><3><4><|box_end|><|im_end|><|object_ref_start|>cup<|object_ref_end|><|box_start|><9><9><9><9><|box_end|>",
     [("cup", [1.001, 1.001, 3.003, 2.002])], []),
    ("<|object_ref_start|>cup<|object_ref_end|><|box_start|><500><250>, <10><20><|box_end|>", [], [("cup", [500.501, 125.125]), ("cup", [10.010, 10.010])]),
    ("<|object_ref_start|>cup<|object_ref_end|><|box_start|><1><2><3><4><5><6><|box_end|>", [], []),  # a polygon
    ("<|object_ref_start|>cup<|object_ref_end|>\n<|box_start|><1><2><3><4>\n<|box_end|>", [], []),  # no match across lines
    ("<|object_ref_start|>cup<|object_ref_end|><|box_start|><1><2><3><4><|box_end|>, <|object_ref_start|>cu", [("cup", [1.001, 1.001, 3.003, 2.002])], []),
    ("There is no cup.", [], []),
]


@pytest.mark.parametrize("text, boxes, points", OFFICIAL_PARSES)
def test_rex_omni_parser_matches_the_official_parser(text, boxes, points):
    from pap_agent.backends.rex_omni import parse_rex_omni

    d = parse_rex_omni(text, 1000, 500)
    assert d.box_names == tuple(n for n, _ in boxes) and d.point_names == tuple(n for n, _ in points)
    np.testing.assert_allclose(d.boxes, np.array([c for _, c in boxes]).reshape(-1, 4), atol=1e-2)
    np.testing.assert_allclose(d.points, np.array([c for _, c in points]).reshape(-1, 2), atol=1e-2)


def test_a_checkpoint_generation_config_becomes_explicit_sampling(tmp_path, server):
    import json as _json

    from pap_agent.backends.base import ChatRequest
    from pap_agent.backends.generation import generate_defaults, served_generation_config

    # do_sample: the file's values, transformers' defaults for what it leaves out (top_k 50, top_p 1, penalty 1)
    assert generate_defaults({"do_sample": True, "temperature": 0.1, "top_p": 0.001}) == (0.1, (("top_p", 0.001), ("top_k", 50), ("repetition_penalty", 1.0)))
    assert generate_defaults({"do_sample": False, "temperature": 0.7}) == (0.0, ())
    assert generate_defaults(None) == (0.0, ())  # unknown: greedy
    (tmp_path / "ckpt").mkdir()
    assert served_generation_config(str(tmp_path / "ckpt")) is None
    (tmp_path / "ckpt" / "generation_config.json").write_text(_json.dumps({"do_sample": True, "top_k": 1}))
    assert served_generation_config(str(tmp_path / "ckpt")) == {"do_sample": True, "top_k": 1}
    assert served_generation_config(None) is None
    # the sampling values travel as request parameters
    server.script = [("ok", "fine")]
    vlm = OpenAIVLM(OpenAIChatClient(server.url, "m", api_key_env=None, retries=0)).with_request(ChatRequest(max_tokens=5, temperature=0.1, sampling=(("top_k", 1), ("repetition_penalty", 1.05))))
    vlm.chat(np.zeros((8, 8, 3), np.uint8), "hi")
    body = server.requests[-1]["body"]
    assert (body["temperature"], body["max_tokens"], body["top_k"], body["repetition_penalty"]) == (0.1, 5, 1, 1.05)
