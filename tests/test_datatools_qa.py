"""The question-generation agent: the seven images, robust parsing, merging of models, resumable runs."""

import json
import threading

import numpy as np
import panogeo as pg
import pytest

from pap_agent.backends.base import BackendError
from pap_agent.datatools.qa import (
    QA_SYSTEM_PROMPT,
    find_panoramas,
    merge_candidates,
    parse_qa_answer,
    qa_images,
    read_queue,
    run_qa,
)
from pap_agent.eval.synth import generate
from panogeo.io import write_image


class RecordingVLM:
    """A scripted multi-image VLM: answers in turn (the last repeats) and records what it was sent."""

    def __init__(self, answers):
        self.answers = list(answers)
        self.calls = []

    def chat_many(self, images, prompt, *, system=None):
        self.calls.append(dict(images=[np.array(im) for im in images], prompt=prompt, system=system))
        a = self.answers[min(len(self.calls) - 1, len(self.answers) - 1)]
        if isinstance(a, Exception):
            raise a
        return a


@pytest.fixture(scope="module")
def synth(tmp_path_factory):
    return generate(tmp_path_factory.mktemp("synth"), n_scenes=2, objects_per_scene=2, erp_hw=(256, 512), seed=3)


def test_vlm_sees_the_panorama_and_the_six_faces_in_order(synth):
    pano = find_panoramas(synth)[0]
    vlm = RecordingVLM(['{"object": "sofa", "affordance_question": "Where can I lie down?"}'])
    run_qa([pano], {"m": vlm}, synth.parent / "qa_faces", erp_width=400, face_size=64, progress=False)
    (call,) = vlm.calls
    assert call["system"] == QA_SYSTEM_PROMPT and "Front, Right, Back, Left, Top, Bottom" in call["system"]
    assert "2 to 4" in call["system"] and "Style D" in call["system"]
    imgs = call["images"]
    assert len(imgs) == 7 and imgs[0].shape == (200, 400, 3) and all(f.shape == (64, 64, 3) for f in imgs[1:])
    # Each face is the 90-degree view of its direction: compare with gaze at the yaw/pitch of F R B L U D.
    erp = np.asarray(pg.io.read_image(pano.path))
    for face, (yaw, pitch) in zip(imgs[1:], [(0, 0), (90, 0), (180, 0), (-90, 0), (0, 90), (0, -90)], strict=True):
        ref = np.asarray(pg.gaze(erp, pg.Camera.from_degrees(yaw, pitch, 0.0, 90.0, width=64, convention="centers")))
        assert np.abs(face.astype(int) - ref.astype(int)).mean() < 6


def test_faces_follow_the_panorama_content():
    erp = np.zeros((128, 256, 3), np.uint8)
    erp[:, 192:] = 255  # lon 90..180: the Right face looks at lon 90, the Back face at 180
    faces = qa_images(erp, erp_width=256, face_size=32)[1:]
    front, right, back, left = (f.mean() for f in faces[:4])
    assert front < 1 and left < 1 and right > 100 and back > 100


@pytest.mark.parametrize(
    "answer, expected",
    [
        ('{"object": "sofa", "affordance_question": "Where can I rest?"}\n{"object": "tv", "affordance_question": "What shows the news?"}', [("sofa", "Where can I rest?"), ("tv", "What shows the news?")]),
        ('Sure!\n```json\n{"object": "lamp", "affordance_question": "How do I light the room?",}\n// note\n{\'object\': \'door\', \'affordance_question\': "Where do I leave?"}\n```', [("lamp", "How do I light the room?"), ("door", "Where do I leave?")]),
        ('[{"object": "cup", "affordance_questions": ["What holds tea?", "Where do I pour milk?"]}]', [("cup", "What holds tea?"), ("cup", "Where do I pour milk?")]),
        ('{\n  "object": "bed",\n  "affordance_question": "Where can I sleep?"\n}\n{\n  "object": "desk",\n  "affordance_question": "Where do I write?"\n}', [("bed", "Where can I sleep?"), ("desk", "Where do I write?")]),
        ('{"object": "rug", "affordance_question": "What warms my feet?"}\n{"object": "sink", "affordance_question": "Where do I wash', [("rug", "What warms my feet?"), ("sink", "Where do I wash")]),
    ],
)
def test_parse_qa_answer_variants(answer, expected):
    pairs, _, failure = parse_qa_answer(answer)
    assert failure is None
    assert [(p.object, p.question) for p in pairs] == expected


def test_parse_qa_answer_failures_and_warnings():
    assert parse_qa_answer("")[2] == "empty answer"
    assert parse_qa_answer("I cannot see any objects.")[2].startswith("no {object")
    pairs, warnings, failure = parse_qa_answer('{"object": "", "affordance_question": "q?"}\n{"object": "tv", "affordance_question": "Watch?"}')
    assert failure is None and [p.object for p in pairs] == ["tv"] and len(warnings) == 1


def test_merge_two_models_dedups_objects_and_questions():
    a = dict(scene_type="office", scene_id="s1", panorama="/p.jpg", model="gpt", pairs=[dict(object="Coffee_table", question="Where can I put my cup?"), dict(object="lamp", question="What lights the desk?")])
    b = dict(scene_type="office", scene_id="s1", panorama="/p.jpg", model="gemini", pairs=[dict(object="the coffee table", question="Where can I put my cup ?"), dict(object="coffee table", question="Which surface holds my magazines?")])
    cands = merge_candidates([a, b])
    table = next(c for c in cands if c.object == "Coffee_table")
    assert [q["text"] for q in table.questions] == ["Where can I put my cup?", "Which surface holds my magazines?"]
    assert table.questions[0]["models"] == ["gpt", "gemini"] and table.models == ["gpt", "gemini"]
    assert {c.object for c in cands} == {"Coffee_table", "lamp"}
    assert len({c.id for c in cands}) == 2


def test_run_is_resumable_records_failures_and_retries_backend_errors(synth, tmp_path):
    panos = find_panoramas(synth)
    good = '{"object": "red chair", "affordance_question": "Where can I sit?"}\n{"object": "red chair", "affordance_question": "What can I stand on to reach the shelf?"}'
    m1 = RecordingVLM([good, "no json here"])
    m2 = RecordingVLM([BackendError("HTTP 503"), '{"object": "Red chair", "affordance_question": "Which object lets me rest my legs?"}'])
    out = tmp_path / "qa"
    run_qa(panos, {"m1": m1, "m2": m2}, out, erp_width=200, face_size=32, progress=False)
    lines = [json.loads(x) for x in (out / "answers.jsonl").read_text().splitlines()]
    assert len(lines) == 4
    assert sum(r["error"] for r in lines) == 1 and any(r["failure"] == "no {object, affordance_question} entry found in the answer" for r in lines)
    # Rerun: only the backend error is redone; the unparseable answer is a final result.
    m1b, m2b = RecordingVLM([good]), RecordingVLM([good])
    cands = run_qa(panos, {"m1": m1b, "m2": m2b}, out, erp_width=200, face_size=32, progress=False)
    assert len(m1b.calls) == 0 and len(m2b.calls) == 1
    queue = read_queue(out)
    assert [c.id for c in queue] == [c.id for c in cands]
    chair = next(c for c in queue if c.scene_id == panos[0].scene_id)
    assert chair.models == ["m1", "m2"] and len(chair.questions) == 2
    assert chair.panorama == str(panos[0].path)
    with pytest.raises(ValueError, match="other options"):
        run_qa(panos, {"m1": m1b}, out, erp_width=300, face_size=32, progress=False)


def test_find_panoramas_layouts(tmp_path):
    img = np.zeros((16, 32, 3), np.uint8)
    write_image(tmp_path / "kitchen" / "k1.jpg", img)
    write_image(tmp_path / "bedroom" / "b1" / "b1.jpg", img)
    write_image(tmp_path / "bedroom" / "b1" / "lamp" / "mask.png", img[..., 0])
    write_image(tmp_path / "flat pano.png", img)
    write_image(tmp_path / "not_a_pano.png", np.zeros((16, 16, 3), np.uint8))
    found = {(p.scene_type, p.scene_id) for p in find_panoramas(tmp_path)}
    assert found == {("kitchen", "k1"), ("bedroom", "b1"), ("others", "flat_pano")}
    assert {p.scene_type for p in find_panoramas(tmp_path, scene_type="gym")} == {"gym"}
    write_image(tmp_path / "gym" / "k1.jpg", img)
    with pytest.raises(ValueError, match="two panoramas"):
        find_panoramas(tmp_path, scene_type="x")


class Meeting:
    """The first call to :meth:`arrive` waits (up to 10 s) for a second one: ``met`` says whether two calls overlapped."""

    def __init__(self):
        self.lock = threading.Lock()
        self.calls = 0
        self.second = threading.Event()
        self.met = None

    def arrive(self):
        with self.lock:
            self.calls += 1
            first = self.calls == 1
        if first:
            self.met = self.second.wait(10.0)
        else:
            self.second.set()


class MeetingVLM(RecordingVLM):
    """A RecordingVLM that arrives at a :class:`Meeting` before answering."""

    def __init__(self, answers, meeting):
        super().__init__(answers)
        self.meeting = meeting

    def chat_many(self, images, prompt, *, system=None):
        self.meeting.arrive()
        return super().chat_many(images, prompt, system=system)


def test_workers_ask_panoramas_at_once_and_write_what_one_worker_writes(tmp_path, monkeypatch):
    import pap_agent.datatools.qa as qa

    from pap_agent.executors import ExecutorSpec

    panos = find_panoramas(generate(tmp_path / "synth", n_scenes=4, objects_per_scene=1, erp_hw=(128, 256), seed=5))
    answers = ['{"object": "red chair", "affordance_question": "Where can I sit?"}', '{"object": "lamp", "affordance_question": "What lights the room?"}']
    made = []
    real_images = qa.qa_images
    monkeypatch.setattr(qa, "qa_images", lambda *a, **k: made.append(1) or real_images(*a, **k))

    def stripped(out):
        return sorted(json.dumps({k: v for k, v in r.items() if k not in ("seconds", "worker")}, sort_keys=True) for r in map(json.loads, (out / "answers.jsonl").read_text().splitlines()))

    one = tmp_path / "one"
    run_qa(panos, {"m1": RecordingVLM(answers[:1]), "m2": RecordingVLM(answers[1:])}, one, erp_width=200, face_size=32, progress=False)
    assert len(made) == 4  # one set of seven images per panorama, shared by its two models
    meeting = Meeting()
    m1, m2 = MeetingVLM(answers[:1], meeting), MeetingVLM(answers[1:], meeting)
    many = tmp_path / "many"
    run_qa(panos, {"m1": m1, "m2": m2}, many, erp_width=200, face_size=32, progress=False, executor=ExecutorSpec("local", 3))
    assert meeting.met is True  # a second panorama was asked while the first waited: the workers overlap
    assert len(made) == 8 and len(m1.calls) == len(m2.calls) == 4
    assert (many / "queue.jsonl").read_bytes() == (one / "queue.jsonl").read_bytes()
    assert stripped(many) == stripped(one)
    assert {r["worker"] for r in map(json.loads, (many / "answers.jsonl").read_text().splitlines())} == {f"{__import__('socket').gethostname()}:{__import__('os').getpid()}"}


def test_qa_command_takes_workers_and_refuses_ray_flags_without_ray(synth, tmp_path, capsys):
    from pap_agent.cli import main as cli_main

    script = tmp_path / "qa.json"
    script.write_text(json.dumps(['{"object": "red chair", "affordance_question": "Where can I sit?"}']))
    base = ["dataset", "qa", str(synth), "--scripted-vlm", str(script), "--no-progress", "--erp-width", "200", "--face-size", "32"]
    assert cli_main(base + ["--out", str(tmp_path / "a"), "--workers", "2"]) == 0
    assert len((tmp_path / "a" / "answers.jsonl").read_text().splitlines()) == len(find_panoramas(synth))
    capsys.readouterr()
    assert cli_main(base + ["--out", str(tmp_path / "b"), "--ray-address", "auto"]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert err == ["pap dataset qa: error: --ray-address and --ray-gpus-per-worker need --executor ray"]
    assert not (tmp_path / "b").exists()


def test_workers_are_not_held_back_by_the_http_clients_bound(tmp_path):
    """--workers 6 has six requests in flight at once on one server (the client's default bound of 4 held them to 4)."""
    from pap_agent.backends.openai_chat import DEFAULT_MAX_CONCURRENCY
    from pap_agent.cli import main as cli_main
    from tests.fake_server import FakeServer

    workers = DEFAULT_MAX_CONCURRENCY + 2
    panos = generate(tmp_path / "synth", n_scenes=workers, objects_per_scene=1, erp_hw=(64, 128), seed=11)
    lock, in_flight, peak, all_in = threading.Lock(), [0], [0], threading.Event()

    def reply(body):
        with lock:
            in_flight[0] += 1
            peak[0] = max(peak[0], in_flight[0])
            if in_flight[0] == workers:
                all_in.set()
        all_in.wait(10.0)  # every request waits (at most 10 s) until all of them are in flight
        with lock:
            in_flight[0] -= 1
        return '{"object": "red chair", "affordance_question": "Where can I sit?"}'

    server = FakeServer()
    server.reply = reply
    try:
        argv = ["dataset", "qa", str(panos), "--out", str(tmp_path / "qa"), "--vlm-base-url", server.url, "--vlm-model", "m", "--no-progress", "--erp-width", "128", "--face-size", "16", "--workers", str(workers)]
        assert cli_main(argv) == 0
    finally:
        server.close()
    assert peak[0] == workers and all_in.is_set()
