"""Cascaded grounding: several instances, points paired with their boxes, all views batched, failures typed."""

import json

import numpy as np
import pytest

from pap_agent import get_preset, predict
from pap_agent.backends.base import BackendError, Detections, Prompt
from pap_agent.backends.scripted import BoxSegmenter, ScriptedVLM, box_mask
from pap_agent.failures import FailureKind
from pap_agent.grounding import build_prompts, ground_views, keep_detections
from pap_agent.synth import SynthObject, make_scene

PAPER = get_preset("paper")


def answer(cells, name="chair"):
    return "### Output\n" + json.dumps(dict(grid_boxes=cells, object_name=name, object_part=name, small=False))


@pytest.fixture(scope="module")
def erp():
    return make_scene((256, 512), [SynthObject("chair", 0, 0, 30, 20)], seed=1)[0]


class BatchDetector:
    """``detect_batch``-capable; answers each image by a rule and counts the calls."""

    def __init__(self, rule):
        self.rule, self.batch_calls, self.single_calls = rule, [], 0

    def detect(self, image, query):
        self.single_calls += 1
        return self.rule(image, query, 0)

    def detect_batch(self, images, query):
        self.batch_calls.append((len(images), query))
        return [self.rule(im, query, i) for i, im in enumerate(images)]


class BatchSegmenter(BoxSegmenter):
    def __init__(self):
        self.batch_calls, self.single_calls = [], 0

    def segment(self, image, prompts, *, multimask="auto"):
        self.single_calls += 1
        return super().segment(image, prompts, multimask=multimask)

    def segment_batch(self, images, prompts, *, multimask="auto"):
        self.batch_calls.append([len(p) for p in prompts])
        return [BoxSegmenter.segment(self, im, p) for im, p in zip(images, prompts)]


def two_chairs(image, query, i):
    h, w = image.shape[:2]
    return Detections([[10, 10, 60, 60], [100, 20, 180, 90]], [0.9, 0.6], [[30, 30], [150, 50]], query)


def test_every_instance_is_segmented_and_merged():
    img = np.zeros((120, 200, 3), np.uint8)
    (g,) = ground_views([img], "chair", "chair", BatchDetector(two_chairs), BoxSegmenter(), PAPER)
    expected = box_mask([10, 10, 60, 60], 120, 200) | box_mask([100, 20, 180, 90], 120, 200)
    np.testing.assert_array_equal(g.mask, expected)
    assert [p.points.tolist() for p in g.prompts] == [[[30, 30]], [[150, 50]]]
    (one,) = ground_views([img], "chair", "chair", BatchDetector(two_chairs), BoxSegmenter(), PAPER.replace(max_boxes=1))
    np.testing.assert_array_equal(one.mask, box_mask([10, 10, 60, 60], 120, 200))


def test_points_go_to_the_smallest_box_that_holds_them_and_stray_points_are_dropped():
    det = Detections([[0, 0, 100, 100], [40, 40, 60, 60]], [1, 1], [[50, 50], [10, 10], [150, 150]])
    prompts = build_prompts(det, PAPER)
    assert prompts[0].points.tolist() == [[10, 10]] and prompts[1].points.tolist() == [[50, 50]]
    only_points = build_prompts(Detections(points=[[5, 5], [7, 8]]), PAPER)
    assert [p.lone_point() for p in only_points] == [True, True]
    assert build_prompts(det, PAPER.replace(use_points=False))[0].points.shape == (0, 2)


def test_threshold_and_authors_rule():
    det = Detections([[0, 0, 5, 5], [0, 0, 9, 9]], [0.2, 0.8], [[1, 1]], "cup", box_names=("cup", "mug"), point_names=("cup",))
    assert keep_detections(det, PAPER.replace(detection_threshold=0.5)).scores.tolist() == [pytest.approx(0.8)]
    authors = keep_detections(det, get_preset("official"))
    assert authors.box_names == ("cup",) and len(authors.points) == 1


def test_views_of_one_query_are_detected_and_segmented_in_one_batch(erp):
    det, seg = BatchDetector(two_chairs), BatchSegmenter()
    pred = predict(erp, "sit", PAPER, vlm=ScriptedVLM(answer([5, 6, 7, 8])), detector=det, segmenter=seg)
    n = pred.gaze.cameras.batch_shape[0]
    assert n > 1 and det.batch_calls == [(n, "chair")] and det.single_calls == 0
    assert seg.batch_calls == [[2] * n] and seg.single_calls == 0


def test_fallback_queries_only_for_views_still_empty(erp):
    def rule(image, query, i):
        return two_chairs(image, query, i) if (i == 0 or query == "chair") else Detections(query=query)

    det = BatchDetector(rule)
    pred = predict(erp, "sit", PAPER, vlm=ScriptedVLM(answer([5, 6, 7, 8], "old chair")), detector=det, segmenter=BoxSegmenter())
    n = pred.gaze.cameras.batch_shape[0]
    assert det.batch_calls[0] == (n, "old chair") and det.batch_calls[1] == (n - 1, "chair")
    assert pred.views[0].grounding.queries == ["old chair"] and pred.views[1].grounding.queries == ["old chair", "chair"]


def test_failure_only_when_the_final_mask_is_empty(erp):
    def first_view_only(image, query, i):
        return two_chairs(image, query, i) if i == 0 else Detections(query=query)

    pred = predict(erp, "sit", PAPER, vlm=ScriptedVLM(answer([5, 6, 7, 8])), detector=BatchDetector(first_view_only), segmenter=BoxSegmenter())
    per_view = [v.grounding.failure for v in pred.views]
    assert pred.mask.any() and pred.failure is None and not pred.errors
    assert per_view[0] is None and all(f.kind == FailureKind.NOTHING_DETECTED for f in per_view[1:])


def test_backend_errors_are_typed_and_kept_even_with_a_mask(erp):
    class Down:
        def detect(self, image, query):
            raise BackendError("cannot reach http://127.0.0.1:9/v1")

    pred = predict(erp, "sit", PAPER, vlm=ScriptedVLM(answer([6])), detector=Down(), segmenter=BoxSegmenter())
    assert pred.failure.kind == FailureKind.BACKEND_ERROR and pred.failure.stage == "detection" and pred.errored

    class HalfBroken(BoxSegmenter):
        def segment(self, image, prompts, *, multimask="auto"):
            return np.zeros((len(prompts) + 1, *image.shape[:2]), bool)  # one mask too many: a backend bug

    pred2 = predict(erp, "sit", PAPER, vlm=ScriptedVLM(answer([6])), detector=BatchDetector(two_chairs), segmenter=HalfBroken())
    assert pred2.failure.kind == FailureKind.BACKEND_ERROR and "shape" in pred2.failure.message


def test_empty_segmentation_is_its_own_failure(erp):
    class Empty(BoxSegmenter):
        def segment(self, image, prompts, *, multimask="auto"):
            return np.zeros((len(prompts), *image.shape[:2]), bool)

    pred = predict(erp, "sit", PAPER, vlm=ScriptedVLM(answer([6])), detector=BatchDetector(two_chairs), segmenter=Empty())
    assert pred.failure.kind == FailureKind.EMPTY_MASK and not pred.failure.is_error


def test_prompt_validation():
    with pytest.raises(ValueError, match="box or at least one point"):
        Prompt()
    with pytest.raises(ValueError, match="x1 >= x0"):
        Prompt([10, 0, 5, 5])
    with pytest.raises(ValueError, match="labels"):
        Prompt(points=[[1, 1], [2, 2]], labels=[1])
    shifted = Prompt([10, 20, 30, 40], [[15, 25]]).shifted(10, 20, scale=2)
    np.testing.assert_allclose(shifted.box, [0, 0, 40, 40])
    np.testing.assert_allclose(shifted.points, [[10, 10]])


def test_a_backend_error_in_a_deeper_routing_round_is_an_error_not_a_result(erp):
    from pap_agent.backends.base import BackendError

    class FailsSecond:
        def __init__(self):
            self.calls = 0

        def chat(self, image, prompt, *, system=None):
            self.calls += 1
            if self.calls > 1:
                raise BackendError("HTTP 503 after 3 retries")
            return "### Output\n" + json.dumps(dict(grid_boxes=[6], object_name="chair", object_part="chair", small=True))

    pred = predict(erp, "sit", PAPER, vlm=FailsSecond(), detector=BatchDetector(two_chairs), segmenter=BoxSegmenter())
    assert pred.errored and pred.failure.kind == FailureKind.BACKEND_ERROR and pred.failure.stage == "routing"
    assert not pred.mask.any() and len(pred.routing.rounds) == 2


class ScoredSegmenter(BoxSegmenter):
    """Box masks scored by a rule: ``segment_batch_scored`` as SAM's (one score per prompt)."""

    def __init__(self, score=lambda box: 0.5 + box[0] / 1000, shape=None):
        self.score, self.shape, self.calls = score, shape, 0

    def segment_batch_scored(self, images, prompts, *, multimask="auto"):
        self.calls += 1
        out = []
        for im, ps in zip(images, prompts, strict=True):
            scores = np.array([self.score(p.box) for p in ps], np.float32)
            out.append((BoxSegmenter.segment(self, im, ps), scores if self.shape is None else np.zeros(self.shape, np.float32)))
        return out


def test_the_segmenters_scores_reach_grounding_the_trace_and_the_quality_signals(erp):
    from pap_agent.datatools.quality import quality_signals

    img = np.zeros((120, 200, 3), np.uint8)
    seg = ScoredSegmenter()
    (g,) = ground_views([img], "chair", "chair", BatchDetector(two_chairs), seg, PAPER)
    assert seg.calls == 1 and g.mask_scores.tolist() == pytest.approx([0.51, 0.6])  # one per prompt, in prompt order
    assert g.to_dict()["mask_scores"] == [0.51, 0.6]
    (plain,) = ground_views([img], "chair", "chair", BatchDetector(two_chairs), BoxSegmenter(), PAPER)
    assert plain.mask_scores is None and plain.to_dict()["mask_scores"] is None
    pred = predict(erp, "sit", PAPER, vlm=ScriptedVLM(answer([6])), detector=BatchDetector(two_chairs), segmenter=ScoredSegmenter(score=lambda box: 0.25 + box[0] / 1000))
    assert quality_signals(pred)["segmenter_score"] == 0.26  # the weakest mask of the views
    bad = predict(erp, "sit", PAPER, vlm=ScriptedVLM(answer([6])), detector=BatchDetector(two_chairs), segmenter=ScoredSegmenter(shape=(3,)))
    assert bad.failure.kind == FailureKind.BACKEND_ERROR and "one finite score per prompt" in bad.failure.message
