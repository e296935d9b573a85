"""The OpenAI-compatible HTTP backends against a real loopback server."""

import numpy as np
import pytest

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
    assert body["messages"][1]["content"][0]["image_url"]["url"].startswith("data:image/jpeg;base64,")
    assert "sk-secret" not in repr(client)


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


def test_rex_omni_http(server):
    server.script = [
        ("ok", "<|object_ref_start|>cup<|object_ref_end|><|box_start|><100><100><300><400><|box_end|>"),
        ("ok", "<|object_ref_start|>cup<|object_ref_end|><|box_start|><200><250><|box_end|>"),
    ]
    det = RexOmniHTTPDetector(OpenAIChatClient(server.url, "rex", api_key_env=None, retries=0))
    d = det.detect(np.zeros((100, 200, 3), np.uint8), "cup")
    assert d.boxes.shape == (1, 4) and d.points.shape == (1, 2)
    assert server.requests[0]["body"]["skip_special_tokens"] is False
    assert "Detect cup." in server.requests[0]["body"]["messages"][0]["content"][1]["text"]
