"""One Ray instance per command: pap dataset pseudo's QA step and its pipeline share the instance the command starts.

In a module of its own: the Ray instance of tests/test_pseudo.py must not be running here.
"""

import os

import numpy as np
import pytest
from panogeo.io import write_image

from pap_agent.cli import main as cli_main
from pap_agent.datatools.qa import QA_SYSTEM_PROMPT
from pap_agent.files import read_jsonl
from tests.fake_server import FakeServer
from tests.test_pseudo import QA, ROUTE, STANDINS


def test_pseudo_starts_one_ray_instance_for_the_qa_step_and_the_pipeline(tmp_path, monkeypatch):
    ray = pytest.importorskip("ray")
    if ray.is_initialized():  # another module's instance: this test is about the command starting its own
        ray.shutdown()
    img = (np.full((128, 256, 3), 120)).astype(np.uint8)
    img[55:75, 40:80] = (220, 40, 40)
    write_image(tmp_path / "panos" / "room" / "pano0.png", img)
    inits, nodes = [], []
    real_init = ray.init

    def init(*a, **k):
        inits.append(k)
        real_init(*a, **k)
        nodes.extend(n["NodeManagerAddress"] for n in ray.nodes())

    monkeypatch.setattr(ray, "init", init)
    server = FakeServer()
    server.reply = lambda body: QA if body["messages"][0]["content"] == QA_SYSTEM_PROMPT else ROUTE
    out = tmp_path / "ds"
    try:
        argv = ["dataset", "pseudo", str(tmp_path / "panos"), "--out", str(out), "--vlm-base-url", server.url, "--vlm-model", "m", "--vlm-retries", "0", *STANDINS, "--executor", "ray", "--workers", "1"]
        assert cli_main(argv) == 0
    finally:
        server.close()
    assert len(inits) == 1  # one instance for both steps (two, one per step, before)
    assert nodes == ["127.0.0.1"]  # the command's own instance is on loopback (it bound to the machine's network address before)
    assert not ray.is_initialized()  # the command started it, so the command shut it down
    answers = read_jsonl(out / ".pap_pseudo" / "qa" / "answers.jsonl")
    assert answers and all(r["worker"].split(":")[1] != str(os.getpid()) for r in answers)  # the QA step ran in an actor
    assert len(read_jsonl(out / ".pap_pseudo" / "results.jsonl")) == 3  # and the pipeline, on every question
