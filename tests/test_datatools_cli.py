"""The three commands from the command line: pap dataset qa, pap annotate (a real server process), pap dataset stats."""

import json
import os
import re
import socket
import subprocess
import sys
import time
from pathlib import Path

import httpx
import pytest

from pap_agent.cli import main as cli_main
from pap_agent.preflight import is_loopback
from pap_agent.datatools.qa import read_queue
from pap_agent.eval.synth import generate

ROOT = Path(__file__).resolve().parents[1]


@pytest.fixture(scope="module")
def panoramas(tmp_path_factory):
    return generate(tmp_path_factory.mktemp("cli") / "panos", n_scenes=2, objects_per_scene=2, erp_hw=(128, 256), seed=2)



def _first_answer(url: str):
    """The first response of a server that is still starting (10 s at most)."""
    for _ in range(100):
        try:
            return httpx.get(url, timeout=2)
        except httpx.TransportError:
            time.sleep(0.1)
    raise AssertionError(f"no answer from {url}")

def test_pap_dataset_qa_with_two_scripted_models(panoramas, tmp_path, capsys):
    a = tmp_path / "a.txt"
    b = tmp_path / "b.txt"
    a.write_text('{"object": "sofa", "affordance_question": "Where can I lie down?"}\n{"object": "lamp", "affordance_question": "What lights the room?"}')
    b.write_text('```json\n{"object": "the sofa", "affordance_question": "Which object lets me nap?"}\n```')
    out = tmp_path / "qa"
    assert cli_main(["dataset", "qa", str(panoramas), "--out", str(out), "--scripted-vlm", str(a), "--scripted-vlm", str(b), "--erp-width", "128", "--face-size", "16", "--no-progress"]) == 0
    assert "4 candidate object(s), 6 question(s)" in capsys.readouterr().out  # 2 scenes x (sofa with 2 questions, lamp)
    queue = read_queue(out / "queue.jsonl")
    sofa = next(c for c in queue if c.object == "sofa")
    assert sofa.models == ["scripted:a.txt", "scripted:b.txt"] and len(sofa.questions) == 2
    assert cli_main(["dataset", "qa", str(panoramas), "--out", str(out)]) == 2  # no model named
    assert "at least one model" in capsys.readouterr().err
    assert cli_main(["dataset", "qa", str(tmp_path / "none"), "--out", str(out), "--scripted-vlm", str(a)]) == 2
    assert cli_main(["dataset", "qa", str(panoramas), "--out", str(out), "--vlm-model", "m1", "--vlm-model", "m2", "--vlm-base-url", "http://127.0.0.1:9/v1", "--vlm-base-url", "x", "--vlm-base-url", "y"]) == 2
    assert "one --vlm-base-url per --vlm-model" in capsys.readouterr().err


def test_pap_dataset_qa_refuses_bad_flags_and_dead_servers_and_redoes_backend_errors(panoramas, tmp_path, capsys):
    from tests.flaky_server import FlakyServer

    out = tmp_path / "qa"
    base = ["dataset", "qa", str(panoramas), "--out", str(out), "--erp-width", "128", "--face-size", "16", "--no-progress"]
    for flag, value in (("--vlm-timeout", "-1"), ("--vlm-retries", "-2"), ("--face-size", "0")):
        assert cli_main(base + ["--scripted-vlm", "x", flag, value]) == 2
        err = capsys.readouterr().err
        assert err.count("\n") == 1 and f"argument {flag}: must be" in err, err
    assert cli_main(base + ["--vlm-base-url", "http://127.0.0.1:9/v1", "--vlm-model", "m"]) == 2
    assert "cannot reach the server" in capsys.readouterr().err and not out.exists()  # refused before any work
    server = FlakyServer('{"object": "sofa", "affordance_question": "Where can I lie down?"}')
    try:
        server.down = True
        http = base + ["--vlm-base-url", server.url, "--vlm-model", "m", "--vlm-retries", "0"]
        assert cli_main(http) == 3
        assert "2 answer(s) hit a backend error" in capsys.readouterr().err
        server.down = False
        before = len(server.requests)
        assert cli_main(http) == 0 and len(server.requests) - before == 2  # exactly the errored answers again
        assert "2 candidate object(s)" in capsys.readouterr().out
    finally:
        server.close()


def test_pap_help_names_the_data_tools(capsys):
    with pytest.raises(SystemExit):
        cli_main(["--help"])
    assert "pap dataset qa" in capsys.readouterr().out
    assert cli_main(["dataset"]) == 2 and cli_main(["dataset", "--help"]) == 0
    assert cli_main(["annotate", str(Path("/nonexistent/dataset")), "--segmenter", "fill"]) == 2


def _free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def test_pap_annotate_serves_and_needs_a_token_off_loopback(panoramas, tmp_path):
    assert is_loopback("127.0.0.1") and is_loopback("::1") and is_loopback("localhost") and not is_loopback("0.0.0.0")
    a = tmp_path / "a.txt"
    a.write_text('{"object": "red thing", "affordance_question": "Where is it?"}')
    assert cli_main(["dataset", "qa", str(panoramas), "--out", str(tmp_path / "qa"), "--scripted-vlm", str(a), "--erp-width", "64", "--face-size", "8", "--no-progress"]) == 0
    port = _free_port()
    env = dict(os.environ, PYTHONPATH=str(ROOT))
    cmd = [sys.executable, "-m", "pap_agent.cli", "annotate", str(tmp_path / "ds"), "--queue", str(tmp_path / "qa"), "--segmenter", "fill", "--host", "0.0.0.0", "--port", str(port)]
    proc = subprocess.Popen(cmd, stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True, env=env)
    try:
        line = proc.stdout.readline()
        m = re.search(r"\?token=(\S+)", line)
        assert m and "2 sample(s)" in line, line
        url = f"http://127.0.0.1:{port}"
        r = _first_answer(url + "/api/items")
        assert r.status_code == 401
        ok = httpx.get(url + "/api/items", headers={"X-Token": m.group(1)}, timeout=5)
        assert ok.status_code == 200 and len(ok.json()["items"]) == 2
    finally:
        proc.terminate()
        proc.wait(timeout=20)
        proc.stdout.close()
    assert json.loads((tmp_path / "qa" / "run.json").read_text())["options"]["erp_width"] == 64


def test_pap_dataset_qa_names_the_images_it_skipped(tmp_path, capsys):
    from PIL import Image

    folder = tmp_path / "panos"
    (folder / "bedroom").mkdir(parents=True)
    (folder / "bedroom" / "broken.jpg").write_bytes(b"not a jpeg at all")
    Image.new("RGB", (400, 300)).save(folder / "bedroom" / "photo.png")
    Image.new("RGB", (64, 64)).save(folder / "mask_x.png")  # masks are not candidates: not named
    a = tmp_path / "a.txt"
    a.write_text('{"object": "sofa", "affordance_question": "Where can I lie down?"}')
    assert cli_main(["dataset", "qa", str(folder), "--out", str(tmp_path / "qa"), "--scripted-vlm", str(a), "--no-progress"]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1, err
    assert "no 2:1 panorama found" in err and "skipped 2 image(s)" in err
    assert re.search(r"bedroom/broken\.jpg \(unreadable: [^)]*cannot identify image file", err), err
    assert "bedroom/photo.png (400x300, not 2:1)" in err and "mask_x" not in err
    assert not (tmp_path / "qa").exists()  # refused before any work


def test_pap_annotate_refuses_a_bad_or_busy_port_in_one_line(panoramas, tmp_path, capsys):
    a = tmp_path / "a.txt"
    a.write_text('{"object": "red thing", "affordance_question": "Where is it?"}')
    assert cli_main(["dataset", "qa", str(panoramas), "--out", str(tmp_path / "qa"), "--scripted-vlm", str(a), "--erp-width", "64", "--face-size", "8", "--no-progress"]) == 0
    capsys.readouterr()
    base = ["annotate", str(tmp_path / "ds"), "--queue", str(tmp_path / "qa"), "--segmenter", "fill"]
    for port, why in (("99999", "must be a TCP port, 1..65535, got 99999"), ("0", "must be a TCP port, 1..65535, got 0"), ("http", "not an integer: 'http'")):
        assert cli_main(base + ["--port", port]) == 2
        err = capsys.readouterr().err
        assert err.count("\n") == 1 and err.startswith(f"pap: error: argument --port: {why}"), err
    with socket.socket() as busy:  # a port in use: refused before the address is printed
        busy.bind(("127.0.0.1", 0))
        busy.listen()
        port = busy.getsockname()[1]
        env = dict(os.environ, PYTHONPATH=str(ROOT))
        proc = subprocess.run([sys.executable, "-m", "pap_agent.cli", *base, "--port", str(port)], capture_output=True, text=True, env=env, timeout=120)
    assert proc.returncode == 2, proc
    assert proc.stdout == "" and proc.stderr.count("\n") == 1, proc
    assert f"--port {port}: address already in use on 127.0.0.1" in proc.stderr
    assert not (tmp_path / "ds").exists()  # nothing started: no dataset folder made


def test_pap_annotate_on_loopback_needs_the_token_and_holds_the_dataset(panoramas, tmp_path):
    """The token from PAP_ANNOTATE_TOKEN (not the command line), a foreign Host refused, and a second server on the dataset stopped in one line."""
    a = tmp_path / "a.txt"
    a.write_text('{"object": "red thing", "affordance_question": "Where is it?"}')
    assert cli_main(["dataset", "qa", str(panoramas), "--out", str(tmp_path / "qa"), "--scripted-vlm", str(a), "--erp-width", "64", "--face-size", "8", "--no-progress"]) == 0
    bad = tmp_path / "ds" / "office" / "room" / "lamp"  # a malformed object already in the dataset: named at start
    bad.mkdir(parents=True)
    (bad / "affordance_question.txt").write_text("Where is the lamp?\n")
    (bad / "annotation.json").write_text('{"version": 1, "history": "x"}')
    port, port2 = _free_port(), _free_port()
    env = dict(os.environ, PYTHONPATH=str(ROOT), PAP_ANNOTATE_TOKEN="from-the-env")
    cmd = [sys.executable, "-m", "pap_agent.cli", "annotate", str(tmp_path / "ds"), "--queue", str(tmp_path / "qa"), "--segmenter", "fill"]
    proc = subprocess.Popen(cmd + ["--port", str(port)], stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True, env=env)
    try:
        line = proc.stdout.readline()
        assert f"open http://127.0.0.1:{port}/?token=from-the-env" in line, line
        skipped = proc.stdout.readline()
        assert "skipped office/room/lamp: annotation.json: 'history' must be a list" in skipped, skipped
        url = f"http://127.0.0.1:{port}"
        r = _first_answer(url + "/api/info")
        assert r.status_code == 401
        assert httpx.get(url + "/api/info", headers={"X-Token": "from-the-env"}, timeout=5).status_code == 200
        assert httpx.get(url + "/api/info", headers={"X-Token": "from-the-env", "Host": f"evil.example:{port}"}, timeout=5).status_code == 403
        second = subprocess.run(cmd + ["--port", str(port2)], capture_output=True, text=True, env=env, timeout=120)
        assert second.returncode == 2 and second.stdout == "" and second.stderr.count("\n") == 1, second
        assert f"already being served by pid {proc.pid}" in second.stderr and f"http://127.0.0.1:{port}/" in second.stderr, second.stderr
        assert "from-the-env" not in second.stderr
    finally:
        proc.terminate()
        proc.wait(timeout=20)
        proc.stdout.close()
