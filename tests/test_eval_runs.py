"""Runs you can trust, through the CLI: errors are not results, provenance is recorded and enforced, merges refuse
conflicts, every table says what it is, the oracle follows the grid, Ctrl-C and bad arguments end in one line."""

import json
import os
import shutil
import signal
import subprocess
import sys
import time

import numpy as np
import pytest

from pap_agent.cli import main as cli_main
from pap_agent.eval.runner import read_results, unique_results
from tests.flaky_server import FlakyServer

ANSWER = '### Output\n{"grid_boxes": [6, 7], "object_name": "red chair", "object_part": "red chair", "small": false}'


@pytest.fixture(scope="module")
def synth(tmp_path_factory):
    root = tmp_path_factory.mktemp("synth") / "data"
    assert cli_main(["eval", "synth", str(root), "--scenes", "3", "--objects", "2", "--height", "128", "--seed", "1"]) == 0
    return root


@pytest.fixture(scope="module")
def oracle_run(synth, tmp_path_factory):
    """One finished --oracle all run (copy it before changing it)."""
    out = tmp_path_factory.mktemp("oracle") / "run"
    assert cli_main(["eval", str(synth), "--out", str(out), "--oracle", "all", "--no-progress"]) == 0
    return out


@pytest.fixture()
def server():
    s = FlakyServer(ANSWER)
    yield s
    s.close()


def _outcomes(run):
    keep = ("sample_id", "errored", "failed", "failure", "intersection", "union", "pred_pixels", "iou", "cells", "object_name")
    return sorted(json.dumps({k: r.get(k) for k in keep}, sort_keys=True) for r in unique_results(run))


def _http_eval(synth, out, url, *extra):
    return ["eval", str(synth), "--out", str(out), "--vlm-base-url", url, "--vlm-model", "m", "--vlm-retries", "0", "--detector", "color:220,40,40", "--segmenter", "box", "--no-progress", *extra]


def test_server_errors_are_not_results_and_are_redone(synth, tmp_path, server, capsys):
    """A server answering 500: every sample errored, exit 3 with the count; after it recovers the same command redoes them."""
    out = tmp_path / "run"
    server.down = True
    assert cli_main(_http_eval(synth, out, server.url, "--max-errors", "0")) == 3
    captured = capsys.readouterr()
    recs = unique_results(out)
    assert recs and all(r["errored"] and r["failure"]["kind"] == "backend_error" and "HTTP 500" in r["failure"]["message"] for r in recs)
    assert f"{len(recs)} of {len(recs)} samples errored (backend_error: {len(recs)})" in captured.err
    assert "| all | 0 | - | - | - | - |" in captured.out  # nothing is scored, nothing is NaN
    assert cli_main(["eval", "score", str(out)]) == 0
    assert f"{len(recs)} errored" in capsys.readouterr().out

    server.down = False
    before = server.posts
    assert cli_main(_http_eval(synth, out, server.url)) == 0
    assert server.posts - before == len(recs)  # one routing call per redone sample
    reference = tmp_path / "reference"
    assert cli_main(_http_eval(synth, reference, server.url)) == 0
    assert _outcomes(out) == _outcomes(reference)
    assert not any(r["errored"] for r in unique_results(out))

    # Half the samples fail, then the server recovers: the rerun redoes exactly those.
    partial = tmp_path / "partial"
    server.fail_first = 3
    assert cli_main(_http_eval(synth, partial, server.url)) == 3
    assert sum(r["errored"] for r in unique_results(partial)) == 3
    before = server.posts
    assert cli_main(_http_eval(synth, partial, server.url)) == 0
    assert server.posts - before == 3 and _outcomes(partial) == _outcomes(reference)


def test_a_dead_backend_stops_the_run_early(synth, tmp_path, server, capsys):
    server.down = True
    out = tmp_path / "run"
    assert cli_main(_http_eval(synth, out, server.url, "--max-errors", "2")) == 3
    assert "stopped early: 2 samples in a row hit a backend error" in capsys.readouterr().err
    assert len(read_results(out)) == 2


def test_run_json_records_what_produced_the_run_and_never_the_key(synth, tmp_path, server, monkeypatch):
    monkeypatch.setenv("PAP_TEST_KEY", "sk-very-secret")
    out = tmp_path / "run"
    assert cli_main(_http_eval(synth, out, server.url, "--vlm-api-key-env", "PAP_TEST_KEY", "--preset", "official", "--margin-deg", "3", "--limit", "2")) == 0
    assert server.auth[-1] == "Bearer sk-very-secret"  # the key reached the server...
    text = (out / "run.json").read_text() + (out / "results.jsonl").read_text()
    assert "sk-very-secret" not in text  # ...and nothing that was written
    ident = json.loads((out / "run.json").read_text())["identity"]
    assert ident["config"]["preset"] == "official" and ident["config"]["margin_deg"] == 3.0
    assert ident["backends"]["vlm"] == {"kind": "openai-http", "base_url": f"http://127.0.0.1:{server.port}/v1", "model": "m", "json_schema": False}
    assert ident["backends"]["detector"] == {"kind": "color", "rgb": "220,40,40"} and ident["backends"]["segmenter"] == {"kind": "box"}
    assert ident["oracle"] == {"mode": "none"}
    from pap_agent.eval.dataset import load_dataset

    assert ident["dataset"]["samples"] == len(load_dataset(synth)) and len(ident["dataset"]["sha256"]) == 64
    assert ident["versions"]["numpy"] == np.__version__ and ident["versions"]["python"]
    commit = subprocess.run(["git", "-C", os.path.dirname(os.path.dirname(__file__)), "rev-parse", "HEAD"], capture_output=True, text=True).stdout.strip()
    assert ident["git"]["commit"] == (commit or None)


def test_kill_then_resume_with_other_backends_is_refused(synth, oracle_run, tmp_path, capsys):
    """SIGKILL an --oracle all run, then resume it with a scripted VLM and stand-ins: refused, naming what differs."""
    out = tmp_path / "killed"
    cmd = [sys.executable, "-m", "pap_agent.cli", "eval", str(synth), "--out", str(out), "--oracle", "all", "--no-progress"]
    proc = subprocess.Popen(cmd, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    deadline = time.time() + 120
    while time.time() < deadline and len(read_results(out)) < 2:
        time.sleep(0.05)
    proc.send_signal(signal.SIGKILL)
    proc.wait()
    partial = (out / "results.jsonl").read_text()
    answers = tmp_path / "a.json"
    answers.write_text(json.dumps([ANSWER]))
    other = ["eval", str(synth), "--out", str(out), "--scripted-vlm", str(answers), "--detector", "color:220,40,40", "--segmenter", "box", "--no-progress"]
    assert cli_main(other) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and err.startswith("pap: error: --out")
    assert 'backends.vlm.kind: "oracle" (run) != "scripted" (now)' in err and 'oracle.mode: "all" (run) != "none" (now)' in err
    assert (out / "results.jsonl").read_text() == partial  # nothing was mixed in
    assert cli_main(["eval", str(synth), "--out", str(out), "--oracle", "all", "--no-progress"]) == 0
    assert _outcomes(out) == _outcomes(oracle_run)
    # With the override the run goes on, and says so.
    assert cli_main(other + ["--allow-mismatch", "--limit", "1"]) == 0
    inv = json.loads((out / "run.json").read_text())["invocations"]
    assert any("backends.vlm.kind" in d for d in inv[-1]["mismatch_allowed"])
    assert cli_main(["eval", "report", str(out)]) == 0
    assert "MIXED RUN" in (out / "report.md").read_text()


def test_recorded_urls_drop_credentials():
    from pap_agent.preflight import public_url

    assert public_url("https://user:hunter2@api.example.com:8443/v1/?api-key=sk-1#x") == "https://api.example.com:8443/v1"


@pytest.mark.parametrize(
    "edit, named",
    [
        (lambda i: i["identity"]["versions"].update(numpy="0.0.1"), "versions.numpy"),
        (lambda i: i["identity"]["git"].update(commit="0" * 40), "git.commit"),
        (lambda i: i["identity"]["oracle"].update(drop_rate=0.5), "oracle.drop_rate"),
    ],
)
def test_resume_refuses_other_versions_code_or_error_model(synth, oracle_run, tmp_path, capsys, edit, named):
    out = tmp_path / "run"
    shutil.copytree(oracle_run, out)
    info = json.loads((out / "run.json").read_text())
    edit(info)
    (out / "run.json").write_text(json.dumps(info))
    assert cli_main(["eval", str(synth), "--out", str(out), "--oracle", "all", "--no-progress"]) == 2
    assert named in capsys.readouterr().err


def test_resume_refuses_a_changed_dataset(synth, oracle_run, tmp_path, capsys):
    data, out = tmp_path / "data", tmp_path / "run"
    shutil.copytree(synth, data)
    shutil.copytree(oracle_run, out)
    qfile = sorted(data.glob("*/*/*/affordance_question.txt"))[0]
    qfile.write_text(qfile.read_text() + "One more question?\n")
    assert cli_main(["eval", str(data), "--out", str(out), "--oracle", "all", "--no-progress"]) == 2
    assert "dataset.samples" in capsys.readouterr().err


def test_merge_refuses_existing_out_conflicts_and_mismatches(synth, oracle_run, tmp_path, capsys):
    a, b = tmp_path / "a", tmp_path / "b"
    shutil.copytree(oracle_run, a)
    shutil.copytree(oracle_run, b)
    existing = tmp_path / "existing"
    existing.mkdir()
    (existing / "keep.txt").write_text("mine")
    assert cli_main(["eval", "merge", str(a), str(b), "--out", str(existing)]) == 2
    assert "already exists" in capsys.readouterr().err and [p.name for p in existing.iterdir()] == ["keep.txt"]
    # Identical duplicates merge to the same run.
    assert cli_main(["eval", "merge", str(a), str(b), "--out", str(tmp_path / "same")]) == 0
    assert _outcomes(tmp_path / "same") == _outcomes(oracle_run)
    # A sample with another result in b: refused, named, whatever the order; nothing written.
    recs = read_results(b)
    recs[1].update(iou=0.5, intersection=recs[1]["intersection"] // 2)
    (b / "results.jsonl").write_text("".join(json.dumps(r) + "\n" for r in recs))
    for order in ([a, b], [b, a]):
        assert cli_main(["eval", "merge", *map(str, order), "--out", str(tmp_path / "m")]) == 2
        err = capsys.readouterr().err
        assert "1 sample(s) have different results" in err and recs[1]["sample_id"] in err and not (tmp_path / "m").exists()
    # Shards made with another option: refused naming it, unless --allow-mismatch (then the report says MIXED).
    s0, s1 = tmp_path / "s0", tmp_path / "s1"
    assert cli_main(["eval", str(synth), "--out", str(s0), "--oracle", "all", "--no-progress", "--shard", "0/2"]) == 0
    assert cli_main(["eval", str(synth), "--out", str(s1), "--oracle", "all", "--no-progress", "--shard", "1/2", "--margin-deg", "3"]) == 0
    assert cli_main(["eval", "merge", str(s0), str(s1), "--out", str(tmp_path / "m2")]) == 2
    assert "config.margin_deg: 10.0 (run) != 3.0 (now)" in capsys.readouterr().err and not (tmp_path / "m2").exists()
    assert cli_main(["eval", "merge", str(s0), str(s1), "--out", str(tmp_path / "m2"), "--allow-mismatch"]) == 0
    assert cli_main(["eval", "report", str(tmp_path / "m2")]) == 0
    assert "MIXED RUN" in (tmp_path / "m2" / "report.md").read_text()


def test_tables_and_reports_say_what_they_are(synth, tmp_path, capsys):
    out = tmp_path / "run"
    assert cli_main(["eval", str(synth), "--out", str(out), "--oracle", "all", "--preset", "official", "--margin-deg", "3", "--no-progress"]) == 0
    printed = capsys.readouterr().out
    assert cli_main(["eval", "score", str(out)]) == 0
    score = capsys.readouterr().out
    for text in (printed, score):
        assert "ORACLE RUN: NOT A MODEL RESULT" in text and "preset: official" in text
        assert "margin_deg=3.0 (preset: 0.0)" in text and "VLM: oracle" in text and "detector: oracle-gt-view" in text
        assert "failure policy: exclude (from the run's config, preset official)" in text and "empty-GT policy: zero" in text
    assert (out / "scores_exclude_zero.json").is_file()
    assert cli_main(["eval", "score", str(out), "--failure-policy", "zero"]) == 0
    assert "failure policy: zero (from --failure-policy)" in capsys.readouterr().out
    assert cli_main(["eval", "report", str(out)]) == 0
    md = (out / "report.md").read_text()
    assert "## ⚠ ORACLE RUN: NOT A MODEL RESULT" in md and "| preset | official |" in md and "margin\\_deg=3.0" in md
    page = (out / "report.html").read_text()
    assert '<h2 class="oracle">' in page and "<table>" in page and "| preset |" not in page and "`" not in page
    # A run of real (here scripted) backends carries no oracle banner.
    answers = tmp_path / "a.json"
    answers.write_text(json.dumps([ANSWER]))
    real = tmp_path / "real"
    assert cli_main(["eval", str(synth), "--out", str(real), "--scripted-vlm", str(answers), "--detector", "color:220,40,40", "--segmenter", "box", "--no-progress", "--limit", "2"]) == 0
    assert "ORACLE" not in capsys.readouterr().out
    assert cli_main(["eval", "report", str(real)]) == 0
    assert "ORACLE" not in (real / "report.md").read_text() and "scripted file a.json" in (real / "report.md").read_text()


def test_the_oracle_follows_the_grid_options(synth, oracle_run, tmp_path):
    from panogeo.io import read_image

    out = tmp_path / "grid52"
    assert cli_main(["eval", str(synth), "--out", str(out), "--oracle", "all", "--grid-cols", "5", "--grid-rows", "2", "--max-depth", "1", "--no-progress"]) == 0
    recs, ref = unique_results(out), unique_results(oracle_run)
    for r in recs:  # the cells of the 5x2 grid that hold GT pixels (pixel centres, reading order)
        ys, xs = np.nonzero(read_image(r["mask"], "L") > 127)
        h, w = read_image(r["mask"], "L").shape
        expected = sorted({int((y + 0.5) * 2 // h) * 5 + int((x + 0.5) * 5 // w) + 1 for y, x in zip(ys, xs)})
        assert r["cells"] == expected, r["sample_id"]
    # The ceiling stays a ceiling: the geometry loses next to nothing on the 5x2 grid either.
    assert np.mean([r["iou"] for r in recs]) >= np.mean([r["iou"] for r in ref]) - 0.01


@pytest.mark.parametrize("workers", [1, 2])
def test_ctrl_c_stops_with_one_line_and_resumes(synth, oracle_run, tmp_path, workers):
    out = tmp_path / "run"
    cmd = [sys.executable, "-m", "pap_agent.cli", "eval", str(synth), "--out", str(out), "--oracle", "all", "--no-progress", "--workers", str(workers)]
    proc = subprocess.Popen(cmd, stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, text=True)
    deadline = time.time() + 120
    while time.time() < deadline and len(read_results(out)) < 2:
        time.sleep(0.05)
    proc.send_signal(signal.SIGINT)
    _, err = proc.communicate(timeout=120)
    assert proc.returncode == 130
    assert err.count("\n") == 1 and err.startswith("pap: interrupted: ") and "the same command resumes" in err, err
    assert 0 < len(unique_results(out)) < len(unique_results(oracle_run))
    assert cli_main(["eval", str(synth), "--out", str(out), "--oracle", "all", "--no-progress"]) == 0
    assert _outcomes(out) == _outcomes(oracle_run)


@pytest.mark.parametrize(
    "args, message",
    [
        (["--limit", "-1"], "argument --limit: must be >= 1, got -1"),
        (["--limit", "0"], "argument --limit: must be >= 1, got 0"),
        (["--workers", "0"], "argument --workers: must be >= 1"),
        (["--fraction", "2"], "argument --fraction: must be in (0, 1]"),
        (["--shard", "2/2"], "--shard 2/2: shard needs 0 <= i < n"),
        (["--oracle-error", "0.1,2"], "--oracle-error 0.1,2: both numbers must lie in [0, 1]"),
        (["--scene-types", "ofice"], "scene type(s) ['ofice'] not in the dataset"),
        (["--vlm-timeout", "-5"], "argument --vlm-timeout: must be > 0, got -5"),
        (["--vlm-retries", "-1"], "argument --vlm-retries: must be >= 0, got -1"),
        (["--margin-deg", "500"], "margin_deg must be in [0, max_fov_deg)"),
        (["--max-errors", "-2"], "argument --max-errors: must be >= 0"),
    ],
)
def test_bad_eval_arguments_are_one_line(synth, tmp_path, capsys, args, message):
    out = tmp_path / "run"
    assert cli_main(["eval", str(synth), "--out", str(out), "--oracle", "all", "--no-progress", *args]) == 2
    err = capsys.readouterr().err
    assert err.startswith("pap: error: ") and err.count("\n") == 1 and message in err, err
    assert not out.exists()


def test_bad_eval_folders_are_refused_before_any_work(synth, oracle_run, tmp_path, capsys):
    before = sorted(p.relative_to(synth) for p in synth.rglob("*"))
    assert cli_main(["eval", "score", str(synth)]) == 2
    assert "not a run folder" in capsys.readouterr().err
    assert cli_main(["eval", "report", str(synth)]) == 2
    assert cli_main(["eval", str(synth), "--out", str(synth / "runs"), "--oracle", "all"]) == 2
    assert "inside the dataset folder" in capsys.readouterr().err
    assert sorted(p.relative_to(synth) for p in synth.rglob("*")) == before  # nothing written into the dataset
    busy = tmp_path / "busy"
    busy.mkdir()
    (busy / "notes.txt").write_text("x")
    assert cli_main(["eval", str(synth), "--out", str(busy), "--oracle", "all"]) == 2
    assert "is not a run folder" in capsys.readouterr().err
    afile = tmp_path / "file"
    afile.write_text("x")
    assert cli_main(["eval", str(synth), "--out", str(afile), "--oracle", "all"]) == 2
    assert "exists and is not a folder" in capsys.readouterr().err
    assert cli_main(["eval", str(tmp_path / "nope"), "--out", str(tmp_path / "r"), "--oracle", "all"]) == 2
    assert "dataset folder not found" in capsys.readouterr().err
    assert cli_main(["eval", "synth", str(busy)]) == 2
    assert "already exists" in capsys.readouterr().err
    assert cli_main(["eval", "merge", str(synth), "--out", str(tmp_path / "m")]) == 2
    assert "not a run folder" in capsys.readouterr().err


@pytest.mark.parametrize("exc", ["BackendError", "ValueError"])
def test_a_backend_error_beside_a_good_mask_is_errored(synth, tmp_path, exc):
    """The detector finds the object in one view and crashes on the fallback query of the others: the mask is not
    empty but may be incomplete, so the sample is errored (redone), not a result; a ValueError from a backend is a
    backend error, not an "unusable image" (runner level: no CLI flag makes such a detector)."""
    from pap_agent.backends import BoxSegmenter, ColorDetector, ScriptedVLM
    from pap_agent.backends.base import BackendError
    from pap_agent.config import get_preset
    from pap_agent.eval.dataset import load_dataset
    from pap_agent.eval.runner import run_eval
    from pap_agent.eval.synth import COLORS

    class Flaky(ColorDetector):
        def __init__(self, rgb, name):
            super().__init__(rgb)
            self.name = name

        def detect(self, image, query):
            if query != self.name:
                raise (BackendError if exc == "BackendError" else ValueError)("the detector server went away")
            return super().detect(image, query)

    def factory(sample, gt, config):
        name = sample.object.replace("_", " ")
        answer = json.dumps(dict(grid_boxes=[5, 6, 7, 8], object_name=name, object_part=name, small=False))
        return ScriptedVLM(answer), Flaky(COLORS[name.split()[0]], name), BoxSegmenter()

    out = tmp_path / "run"
    outcome = run_eval(load_dataset(synth), out, get_preset("paper", view_size=128), factory, progress=False)
    recs = unique_results(out)
    assert all(r["errored"] == bool(r["errors"]) for r in recs)
    errored = [r for r in recs if r["errored"]]
    assert all(r["failure"]["kind"] == "backend_error" and r["failure"]["message"] == f"{exc}: the detector server went away" and r["mask_file"] is None for r in errored)
    assert any(r["pred_pixels"] > 0 for r in errored)  # a mask was found, and still the sample is not a result
    assert outcome.error_counts() == {"backend_error": len(errored)}
