"""The data engine (pap dataset pseudo) and the executors: local and Ray write the same files, a killed Ray run
resumes without redoing what it wrote, backend errors are never labels, a folder refuses another preset, the
Parquet export round-trips every mask, and pap annotate's review sees (and keeps) the pseudo-labels."""

import io
import json
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import panogeo as pg
import pytest
from PIL import Image
from panogeo.io import read_image, write_image

from pap_agent.cli import main as cli_main
from pap_agent.files import read_jsonl
from tests.fake_server import FakeServer
from tests.flaky_server import FlakyServer
from tests.latency_server import LatencyServer

ROUTE = '{"grid_boxes": [5, 6, 7, 8], "object_name": "red box", "object_part": "red box", "small": false}'
QA = "\n".join(json.dumps(dict(object=o, affordance_question=q)) for o, q in [("red box", "Where can I put my cup?"), ("red box", "Which object holds my keys?"), ("grey wall", "What can I lean on?")])
STANDINS = ["--detector", "color:220,40,40", "--segmenter", "box", "--view-size", "96", "--no-progress"]
TIMING = ("seconds", "when", "started", "host", "worker")


@pytest.fixture(scope="module")
def inputs(tmp_path_factory):
    """Three small panoramas (a red box at two places, none in the third) and their QA queue."""
    root = tmp_path_factory.mktemp("pseudo")
    rng = np.random.default_rng(0)
    for i, (x0, w) in enumerate([(40, 30), (150, 45), (None, 0)]):
        img = (np.full((128, 256, 3), 120) + rng.integers(0, 20, (128, 256, 3))).astype(np.uint8)
        if x0 is not None:
            img[55:75, x0 : x0 + w] = (220, 40, 40)
        write_image(root / "panos" / "room" / f"pano{i}.png", img)
    (root / "qa.json").write_text(json.dumps([QA]))
    (root / "route.json").write_text(json.dumps([ROUTE]))
    assert cli_main(["dataset", "qa", str(root / "panos"), "--out", str(root / "qa"), "--scripted-vlm", str(root / "qa.json"), "--no-progress", "--erp-width", "256", "--face-size", "32"]) == 0
    return root


@pytest.fixture(scope="module")
def ray_instance():
    ray = pytest.importorskip("ray")
    from pap_agent.executors import init_ray, is_loopback

    init_ray(num_cpus=2)  # on 127.0.0.1 (ray.init's _node_ip_address="127.0.0.1" alone is not kept by Ray 2.61)
    assert all(is_loopback(n["NodeManagerAddress"]) for n in ray.nodes()), [n["NodeManagerAddress"] for n in ray.nodes()]
    yield ray.get_runtime_context().gcs_address
    ray.shutdown()


def _pseudo(inputs, out, *extra, vlm=("--scripted-vlm",)):
    vlm_flags = ["--scripted-vlm", str(inputs / "route.json")] if vlm == ("--scripted-vlm",) else list(vlm)
    return ["dataset", "pseudo", str(inputs / "panos"), "--out", str(out), "--queue", str(inputs / "qa"), *vlm_flags, *STANDINS, *extra]


def _strip(obj):
    """A record without its timings and timestamps (what may differ between two identical runs)."""
    if isinstance(obj, dict):
        return {k: _strip(v) for k, v in obj.items() if k not in TIMING}
    if isinstance(obj, list):
        return [_strip(v) for v in obj]
    return obj


def _files(ds: Path) -> dict:
    """Every file of a pseudo dataset: masks and panoramas as bytes, JSON without timings, logs as sorted stripped lines."""
    out = {}
    for p in sorted(ds.rglob("*")):
        rel = p.relative_to(ds).as_posix()
        if not p.is_file() or rel.startswith("parquet/"):
            continue
        if p.suffix == ".jsonl":
            out[rel] = sorted(json.dumps(_strip(r), sort_keys=True) for r in read_jsonl(p))
        elif p.name == "run.json":
            info = json.loads(p.read_text())
            out[rel] = _strip(dict(info, invocations=[{k: v for k, v in i.items() if k != "executor"} for i in info.get("invocations", [])]))
        elif p.suffix == ".json":
            out[rel] = _strip(json.loads(p.read_text()))
        else:
            out[rel] = p.read_bytes()
    return out


def test_local_and_ray_write_the_same_labels_and_logs(inputs, ray_instance, tmp_path):
    a, b = tmp_path / "local", tmp_path / "ray"
    assert cli_main(_pseudo(inputs, a, "--workers", "2")) == 0
    assert cli_main(_pseudo(inputs, b, "--workers", "2", "--executor", "ray")) == 0
    fa, fb = _files(a), _files(b)
    assert fa.keys() == fb.keys()
    assert [k for k in fa if fa[k] != fb[k]] == []
    masks = [k for k in fa if k.endswith("/mask.png") and not k.startswith(".")]
    assert len(masks) == 6 and all(read_image(a / k, "L").any() for k in masks)  # two panoramas x three questions
    assert len(fa[".pap_pseudo/results.jsonl"]) == 9  # one line per (panorama, question)
    assert json.loads((b / ".pap_pseudo" / "run.json").read_text())["invocations"][-1]["executor"]["kind"] == "ray"

    # pap eval on the new dataset: the same with both executors too.
    ea, eb = tmp_path / "eval_local", tmp_path / "eval_ray"
    ev = ["eval", str(a), "--scripted-vlm", str(inputs / "route.json"), *STANDINS, "--workers", "2"]
    assert cli_main(ev[:2] + ["--out", str(ea)] + ev[2:]) == 0
    assert cli_main(ev[:2] + ["--out", str(eb)] + ev[2:] + ["--executor", "ray"]) == 0
    assert _files(ea)["results.jsonl"] == _files(eb)["results.jsonl"]
    assert {p.name: p.read_bytes() for p in (ea / "masks").iterdir()} == {p.name: p.read_bytes() for p in (eb / "masks").iterdir()}
    # Every label is scored against itself: IoU 1.
    assert [r["iou"] for r in read_jsonl(ea / "results.jsonl")] == [1.0] * 6


def test_the_qa_step_runs_on_the_commands_executor(inputs, ray_instance, tmp_path):
    """Without --queue, pseudo asks the QA questions itself: in the Ray actors under --executor ray, with the same queue and labels as threads."""
    import os

    from pap_agent.datatools.qa import QA_SYSTEM_PROMPT

    server = FakeServer()
    server.reply = lambda body: QA if body["messages"][0]["content"] == QA_SYSTEM_PROMPT else ROUTE
    http = ["--vlm-base-url", server.url, "--vlm-model", "m", "--vlm-retries", "0"]
    runs = {}
    try:
        for kind in ("local", "ray"):
            out = tmp_path / kind
            cmd = ["dataset", "pseudo", str(inputs / "panos"), "--out", str(out), *http, *STANDINS, "--workers", "2", "--executor", kind]
            assert cli_main(cmd) == 0
            runs[kind] = out
    finally:
        server.close()
    workers = {k: {r["worker"].split(":")[1] for r in read_jsonl(out / ".pap_pseudo" / "qa" / "answers.jsonl")} for k, out in runs.items()}
    assert workers["local"] == {str(os.getpid())}
    assert workers["ray"] and str(os.getpid()) not in workers["ray"]  # the actors asked, not this process
    queues = {k: (out / ".pap_pseudo" / "qa" / "queue.jsonl").read_bytes() for k, out in runs.items()}
    assert queues["local"] == queues["ray"] and queues["local"].count(b"\n") == 6  # per panorama: the red box and the grey wall
    fa, fb = _files(runs["local"]), _files(runs["ray"])
    assert [k for k in fa if fa[k] != fb[k]] == [] and fa.keys() == fb.keys()


def test_ray_actors_use_the_drivers_compilation_cache(ray_instance, tmp_path):
    """An actor's first kernels come from the driver's persistent cache folder, not from fresh compiles."""
    import jax

    from pap_agent.executors import ExecutorSpec, run_tasks

    folder = tmp_path / "jax-cache"
    pg.enable_compilation_cache(folder)
    try:
        got = {}

        def setup():
            return lambda task: (__import__("jax").config.jax_compilation_cache_dir, task)

        run_tasks([7], setup, lambda t, r: got.setdefault(t, r), ExecutorSpec(kind="ray", workers=1, address=ray_instance))
        assert got == {7: (str(folder), 7)}
    finally:
        pg.disable_compilation_cache()
    assert jax.config.jax_compilation_cache_dir is None


def test_ray_tasks_per_actor_run_at_once_on_fewer_actors(ray_instance, caplog):
    """--workers 8 with 4 tasks per actor: 2 actors, each running its tasks on threads at once; every result once."""
    import logging

    from pap_agent.executors import ExecutorSpec, run_tasks

    def setup():
        import os
        import threading
        import time

        def compute(task):
            start = time.time()
            time.sleep(0.4)  # a request in flight
            return dict(task=task, pid=os.getpid(), thread=threading.get_ident(), start=start, end=time.time())
        return compute

    got = {}
    spec = ExecutorSpec(kind="ray", workers=8, address=ray_instance, tasks_per_actor=4)
    assert spec.actors == 2
    with caplog.at_level(logging.INFO, logger="pap_agent.executors"):
        run_tasks(list(range(16)), setup, lambda t, r: got.setdefault(t, []).append(r), spec)
    assert sorted(got) == list(range(16)) and all(len(v) == 1 and v[0]["task"] == t for t, v in got.items())
    results = [v[0] for v in got.values()]
    pids = {r["pid"] for r in results}
    assert len(pids) == 2
    for pid in pids:  # within an actor, tasks overlapped in time on several threads
        mine = sorted((r["start"], r["end"], r["thread"]) for r in results if r["pid"] == pid)
        assert len({t for _, _, t in mine}) > 1
        assert any(b[0] < a[1] for a, b in zip(mine, mine[1:]))
    summary = [json.loads(r.getMessage().split("ray actors: ", 1)[1]) for r in caplog.records if "ray actors: " in r.getMessage()]
    assert summary and summary[-1]["actors"] == 2  # one start timeline per actor, not per thread
    with pytest.raises(ValueError, match="tasks_per_actor must be >= 1"):
        ExecutorSpec(kind="ray", workers=2, tasks_per_actor=0)


def test_a_killed_ray_run_resumes_and_redoes_nothing_written(inputs, ray_instance, tmp_path):
    server = LatencyServer(ROUTE, delay=1.0)
    out = tmp_path / "ds"
    http = ("--vlm-base-url", server.url, "--vlm-model", "m", "--vlm-retries", "0")
    cmd = [sys.executable, "-m", "pap_agent.cli", *_pseudo(inputs, out, "--executor", "ray", "--ray-address", ray_instance, "--workers", "1", vlm=http)]
    proc = subprocess.Popen(cmd, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    log = out / ".pap_pseudo" / "results.jsonl"
    deadline = time.time() + 240
    while time.time() < deadline and len(read_jsonl(log)) < 2 and proc.poll() is None:
        time.sleep(0.05)
    proc.send_signal(signal.SIGKILL)
    proc.wait()
    before = read_jsonl(log)
    assert 2 <= len(before) < 9, "the run should be killed halfway"
    assert all((out / ".pap_pseudo" / r["mask_file"]).is_file() for r in before if r["mask_file"])  # a line means its mask is there
    assert cli_main(_pseudo(inputs, out, "--executor", "ray", "--workers", "2", vlm=http)) == 0
    after = read_jsonl(log)
    server.close()
    assert after[: len(before)] == before  # nothing written was rewritten...
    ids = [r["sample_id"] for r in after]
    assert len(ids) == len(set(ids)) == 9  # ...or redone: each question has exactly one line
    reference = tmp_path / "reference"
    assert cli_main(_pseudo(inputs, reference)) == 0
    masks = lambda d: {p.relative_to(d).as_posix(): p.read_bytes() for p in d.glob("*/*/*/mask.png")}  # noqa: E731
    assert masks(out) == masks(reference)


def test_backend_errors_are_retried_and_never_labels(inputs, tmp_path, capsys):
    server = FlakyServer(ROUTE)
    out = tmp_path / "ds"
    http = ("--vlm-base-url", server.url, "--vlm-model", "m", "--vlm-retries", "0")
    server.fail_first = 4
    assert cli_main(_pseudo(inputs, out, vlm=http)) == 3
    assert "4 of 9 questions errored (backend_error: 4)" in capsys.readouterr().err
    recs = {r["sample_id"]: r for r in read_jsonl(out / ".pap_pseudo" / "results.jsonl")}
    bad = [r for r in recs.values() if r["errored"]]
    assert len(bad) == 4 and all(r["mask_file"] is None and "HTTP 500" in r["failure"]["message"] for r in bad)
    for r in bad:  # no label, no mask, not even listed as dropped
        assert not (out / r["scene_type"] / r["scene_id"] / r["object_dir"]).exists()
    assert not {d["sample_id"] for d in read_jsonl(out / ".pap_pseudo" / "dropped.jsonl")} & {r["sample_id"] for r in bad}
    before = server.posts
    assert cli_main(_pseudo(inputs, out, vlm=http)) == 0
    assert server.posts - before == 4  # exactly the errored questions are asked again
    lines = read_jsonl(out / ".pap_pseudo" / "results.jsonl")
    assert len(lines) == 9 + 4 and {r["sample_id"] for r in lines[9:]} == {r["sample_id"] for r in bad}
    reference = tmp_path / "reference"
    assert cli_main(_pseudo(inputs, reference)) == 0
    assert sorted(p.relative_to(out) for p in out.glob("*/*/*/mask.png")) == sorted(p.relative_to(reference) for p in reference.glob("*/*/*/mask.png"))
    server.close()


def test_another_preset_or_backend_into_one_folder_is_refused(inputs, tmp_path, capsys):
    out = tmp_path / "ds"
    assert cli_main(_pseudo(inputs, out, "--limit", "1")) == 0
    log = (out / ".pap_pseudo" / "results.jsonl").read_bytes()
    capsys.readouterr()
    assert cli_main(_pseudo(inputs, out, "--limit", "1", "--preset", "official")) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and err.startswith("pap: error: --out") and 'config.preset: "paper" (run) != "official" (now)' in err
    assert cli_main(_pseudo(inputs, out, "--limit", "1", "--segmenter", "sam2")) == 2
    assert 'backends.segmenter.kind: "box" (run) != "sam2" (now)' in capsys.readouterr().err
    assert (out / ".pap_pseudo" / "results.jsonl").read_bytes() == log  # nothing ran, nothing was mixed in
    assert cli_main(_pseudo(inputs, out)) == 0  # the same options go on: the other panoramas are added
    assert len(read_jsonl(out / ".pap_pseudo" / "results.jsonl")) == 9


def test_min_quality_drops_with_reasons_and_review_keeps_what_people_did(inputs, tmp_path, capsys):
    from pap_agent.datatools.annotate.store import Store

    out = tmp_path / "ds"
    assert cli_main(_pseudo(inputs, out)) == 0
    capsys.readouterr()
    store = Store(out)
    rows = store.summaries()
    assert len(rows) == 6 and all(r["pseudo"] and r["status"] == "annotated" and r["needs_review"] for r in rows)  # all wait in review mode
    quality = {r["id"]: store.state(r["id"])["pseudo_label"]["quality"] for r in rows}
    scores = sorted({q["detector_score"] for q in quality.values()})
    assert len(scores) == 2  # the two boxes differ in size, so their detector scores differ
    cut = (scores[0] + scores[1]) / 2
    low = sorted(i for i, q in quality.items() if q["detector_score"] < cut)
    approved, rejected = low[0], low[1]
    store.review(approved, version=1, verdict="approve", who="ana")
    store.reject(rejected, version=1, who="ana", reason="not a box")

    assert cli_main(_pseudo(inputs, out, "--min-quality", f"detector_score={cut}")) == 0
    printed = capsys.readouterr().out
    dropped = {d["sample_id"]: d for d in read_jsonl(out / ".pap_pseudo" / "dropped.jsonl")}
    assert {d["reason"].split(":")[0] for d in dropped.values()} == {"no mask", "below --min-quality"}
    assert sum(d["reason"].startswith("below --min-quality: detector_score") for d in dropped.values()) == len(low) - 2  # people decided on the other two
    assert "dropped (below --min-quality: 1, no mask: 3)" in printed and "1 kept as people left them, 1 rejected in review" in printed
    left = {r["id"]: r for r in Store(out).summaries()}
    assert approved in left and left[approved]["status"] == "approved"  # reviewed: people's now, kept
    assert rejected not in left  # rejected in review: never written again
    assert all(i in left for i, q in quality.items() if q["detector_score"] >= cut)
    assert not any(i in left for i in low if i not in (approved, rejected))  # untouched low-score labels are removed


def test_parquet_export_round_trips_every_mask(inputs, tmp_path):
    datasets = pytest.importorskip("datasets")
    out = tmp_path / "ds"
    assert cli_main(_pseudo(inputs, out, "--export", "parquet", "--rows-per-shard", "4")) == 0
    shards = sorted((out / "parquet").glob("*.parquet"))
    assert [p.name for p in shards] == ["train-00000-of-00002.parquet", "train-00001-of-00002.parquet"]
    ds = datasets.load_dataset("parquet", data_files=[str(p) for p in shards], split="train", cache_dir=str(tmp_path / "hf"))
    assert len(ds) == 6
    from pap_agent.eval.dataset import load_dataset

    samples = {s.sample_id: s for s in load_dataset(out)}
    for row in ds:
        s = samples[row["sample_id"]]
        assert row["mask"] == Path(s.mask).read_bytes() and row["question"] == s.question and (out / row["image"]).samefile(s.image)
        decoded = np.asarray(Image.open(io.BytesIO(row["mask"])).convert("L"))
        assert np.array_equal(decoded, read_image(s.mask, "L"))
        q = json.loads((Path(s.mask).parent / "annotation.json").read_text())["pseudo_label"]["quality"]
        assert row["pseudo"] and row["status"] == "annotated" and row["object"] in ("red box", "grey wall")
        assert row["detector_score"] == q["detector_score"] and row["border_free"] == q["border_free"] and row["views"] == q["views"]
        # Each label's BFoV and rotated BFoV: boxes that hold the mask, the rotated one no larger.
        m = decoded > 127
        box, rbox = np.asarray(row["bfov"]), np.asarray(row["rbfov"])
        assert box.shape == (4,) and rbox.shape == (5,)
        np.testing.assert_allclose(box, pg.bfov_from_mask(m)[:4], atol=1e-5)
        assert np.asarray(pg.bfov_mask(box, m.shape))[m].all() and np.asarray(pg.bfov_mask(rbox, m.shape))[m].all()
        assert float(pg.bfov_solid_angle(rbox)) <= float(pg.bfov_solid_angle(box)) * (1 + 1e-6) < 4 * pg.solid_angle_fraction(m) * np.pi * 4


def test_quality_signals_from_the_views():
    """Two overlapping views that see the same object agree (IoU ~1); a view whose mask is shifted does not; a mask
    cut by a view's border counts."""
    from types import SimpleNamespace as NS

    from pap_agent.datatools.quality import parse_min_quality, quality_failure, quality_signals

    erp = np.zeros((256, 512), bool)
    erp[110:150, 240:280] = True  # around lon 0
    cams = pg.Camera.from_degrees(yaw=[-10.0, 15.0], pitch=[0.0, 0.0], roll=[0.0, 0.0], fov_x=[80.0, 80.0], width=128, height=128)
    views = [np.asarray(pg.gaze(erp.astype(np.uint8) * 255, cams[i])) > 127 for i in range(2)]

    def pred(masks, scores=(0.8, 0.5), mask_scores=(None, None)):
        vs = [NS(camera=cams[i], grounding=NS(mask=m, kept=NS(scores=np.array([s])), mask_scores=ms)) for i, (m, s, ms) in enumerate(zip(masks, scores, mask_scores))]
        return NS(views=vs, mask=erp)

    good = quality_signals(pred(views))
    assert good["view_agreement"] > 0.9 and good["detector_score"] == 0.8 and good["border_free"] == 1.0 and good["views"] == 2
    assert good["segmenter_score"] is None  # a segmenter without scores
    # The weakest mask of the views that hold one: the empty view's scores do not count.
    assert quality_signals(pred(views, mask_scores=(np.array([0.9, 0.7]), np.array([0.95]))))["segmenter_score"] == 0.7
    assert quality_signals(pred([views[0], np.zeros_like(views[1])], mask_scores=(np.array([0.9]), np.array([0.1]))))["segmenter_score"] == 0.9
    assert good["mask_fraction"] == round(erp.mean(), 6)
    assert 1.5 < good["sphere_fraction"] / good["mask_fraction"] < np.pi / 2  # an equator pixel holds pi/2 times the average solid angle
    shifted = np.roll(views[1], 30, axis=1)
    assert quality_signals(pred([views[0], shifted]))["view_agreement"] < 0.5
    cut = views[1].copy()
    cut[:, :70] = False
    cut[60:70, 127] = True  # the mask reaches the right border
    assert quality_signals(pred([views[0], cut]))["border_free"] == 0.5
    one = quality_signals(pred(views[:1]))
    assert one["view_agreement"] is None
    rules = parse_min_quality("detector_score=0.9,view_agreement=0.95,segmenter_score=0.5")
    assert quality_failure(one, rules) == "detector_score 0.8 < 0.9"  # no overlap, no scores: those rules do not apply
    assert quality_failure(dict(one, segmenter_score=0.4), rules) == "detector_score 0.8 < 0.9; segmenter_score 0.4 < 0.5"
    with pytest.raises(ValueError, match="KEY one of"):
        parse_min_quality("iou=3")


def test_executor_choices_and_gpus():
    from pap_agent.executors import ExecutorSpec, gpus_per_worker

    http = dict(vlm=dict(kind="openai-http"), detector=dict(kind="rex-omni-http"), segmenter=dict(kind="box"))
    assert gpus_per_worker(http, None) == 0
    assert gpus_per_worker(dict(http, segmenter=dict(kind="sam2")), None) == 1
    assert gpus_per_worker(dict(http, segmenter=dict(kind="sam2")), "cpu") == 0
    with pytest.raises(ValueError, match="executor must be one of"):
        ExecutorSpec("dask")


@pytest.mark.parametrize(
    "args, message",
    [
        (["--min-quality", "iou=1"], "--min-quality iou=1: each rule is KEY=VALUE"),
        (["--ray-address", "auto"], "--ray-address and --ray-gpus-per-worker need --executor ray"),
        (["--ray-node-ip", "127.0.0.1"], "--ray-node-ip needs --executor ray"),
        (["--ray-tasks-per-actor", "4"], "--ray-tasks-per-actor needs --executor ray"),
        (["--export-dir", "x"], "--export-dir needs --export parquet"),
        (["--workers", "0"], "argument --workers: must be >= 1"),
    ],
)
def test_bad_pseudo_arguments_are_one_line(inputs, tmp_path, capsys, args, message):
    out = tmp_path / "ds"
    assert cli_main(_pseudo(inputs, out, *args)) == 2
    err = capsys.readouterr().err
    assert err.startswith("pap: error: ") and err.count("\n") == 1 and message in err, err
    assert not out.exists()


def test_pseudo_refuses_an_out_inside_the_input_and_a_scripted_qa(inputs, tmp_path, capsys):
    assert cli_main(_pseudo(inputs, inputs / "panos" / "ds")) == 2
    assert "must not contain each other" in capsys.readouterr().err
    argv = _pseudo(inputs, tmp_path / "ds")
    i = argv.index("--queue")
    assert cli_main(argv[:i] + argv[i + 2 :]) == 2
    assert "--scripted-vlm cannot propose questions" in capsys.readouterr().err
