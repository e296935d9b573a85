"""The OpenAI-compatible HTTP backend against a real loopback server, and the CLI end to end."""

import json
import threading
import time
from http.server import BaseHTTPRequestHandler, ThreadingHTTPServer

import numpy as np
import pytest

from pap_agent.backends.base import BackendError
from pap_agent.backends.openai_chat import OpenAIChatClient, OpenAIVLM, RexOmniHTTPDetector
from pap_agent.cli import main as cli_main
from pap_agent.synth import SynthObject, make_scene
from panogeo.io import read_image, write_image


class FakeServer:
    """A loopback chat-completions server whose replies are scripted per request."""

    def __init__(self):
        self.script = []  # items: ("ok", text) | ("status", code) | ("malformed", body) | ("sleep", seconds)
        self.requests = []
        server = self

        class Handler(BaseHTTPRequestHandler):
            def log_message(self, *a):
                pass

            def do_GET(self):
                self._send(200, json.dumps({"data": []}).encode())

            def do_POST(self):
                body = json.loads(self.rfile.read(int(self.headers["Content-Length"])))
                server.requests.append(dict(body=body, auth=self.headers.get("Authorization")))
                kind, val = server.script.pop(0) if len(server.script) > 1 else server.script[0]
                if kind == "sleep":
                    time.sleep(val)
                    kind, val = "ok", "late"
                if kind == "status":
                    return self._send(val, b'{"error": "boom"}')
                if kind == "malformed":
                    return self._send(200, val.encode())
                self._send(200, json.dumps({"choices": [{"message": {"role": "assistant", "content": val}}]}).encode())

            def _send(self, code, payload):
                self.send_response(code)
                self.send_header("Content-Type", "application/json")
                self.send_header("Content-Length", str(len(payload)))
                self.end_headers()
                self.wfile.write(payload)

        self.httpd = ThreadingHTTPServer(("127.0.0.1", 0), Handler)
        self.url = f"http://127.0.0.1:{self.httpd.server_address[1]}/v1"
        threading.Thread(target=self.httpd.serve_forever, daemon=True).start()

    def close(self):
        self.httpd.shutdown()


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
