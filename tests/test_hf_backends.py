"""The in-process transformers backends feed their models what the reference processors would.

Tiny random models (tests/tiny_models.py) carrying the real checkpoints'
preprocessing files are loaded through ``from_pretrained``. Forward hooks
capture the tensors that reach each model on a 1200x900 crop of a real photo;
they are compared with the reference processor's output for the same image,
configured here with the official settings written out (not read from the
checkpoint), and the backends' detections and masks with the reference
post-processing of the same raw outputs.
"""

from __future__ import annotations

import numpy as np
import pytest

torch = pytest.importorskip("torch")
pytest.importorskip("transformers")

from pap_agent.backends.base import Prompt  # noqa: E402
from tests import tiny_models  # noqa: E402
from tests.conftest import fixture_file  # noqa: E402

IMAGENET_MEAN, IMAGENET_STD = np.float32(tiny_models.IMAGENET_MEAN), np.float32(tiny_models.IMAGENET_STD)
CLIP_MEAN, CLIP_STD = np.float32(tiny_models.CLIP_MEAN), np.float32(tiny_models.CLIP_STD)
ONE_LEVEL = 1 / 255


@pytest.fixture(scope="module")
def photo(fixtures_dir):
    """A 1200x900 crop of a real photograph (``(900, 1200, 3)`` uint8)."""
    from PIL import Image

    with Image.open(fixture_file(fixtures_dir, "park_5376x2688.jpg")) as im:
        return np.asarray(im.convert("RGB"))[1000:1900, 2000:3200].copy()


@pytest.fixture(scope="module")
def big_photo(fixtures_dir):
    """A 2400x1800 crop of the same photograph (``(1800, 2400, 3)`` uint8)."""
    from PIL import Image

    with Image.open(fixture_file(fixtures_dir, "park_5376x2688.jpg")) as im:
        return np.asarray(im.convert("RGB"))[500:2300, 1000:3400].copy()


@pytest.fixture(scope="module")
def tiny(tmp_path_factory):
    """``tiny(name)``: the folder of a tiny model, built once per module."""
    built = {}
    builders = {"sam": tiny_models.tiny_sam, "sam2": tiny_models.tiny_sam2, "owlv2": tiny_models.tiny_owlv2, "grounding_dino": tiny_models.tiny_grounding_dino}

    def get(name: str) -> str:
        if name not in built:
            folder = tmp_path_factory.mktemp(name)
            if name in ("qwen3_vl", "qwen2_5_vl"):
                tiny_models.tiny_qwen_vl(folder, name)
            else:
                builders[name](folder)
            built[name] = str(folder)
        return built[name]

    return get


class Capture:
    """Records the arguments (pre-hook) or a copy of the outputs (hook) of a module's calls.

    ``inference_mode`` records, per call, whether ``torch.inference_mode()`` was on.
    """

    def __init__(self, module, output: bool = False):
        self.calls, self.inference_mode = [], []
        if output:  # a copy: the caller may replace the output's fields afterwards
            self.handle = module.register_forward_hook(self._output, with_kwargs=True)
        else:
            self.handle = module.register_forward_pre_hook(self._input, with_kwargs=True)

    def _input(self, module, args, kwargs):
        self.inference_mode.append(torch.is_inference_mode_enabled())
        self.calls.append((args, dict(kwargs)))

    def _output(self, module, args, kwargs, out):
        self.inference_mode.append(torch.is_inference_mode_enabled())
        self.calls.append(type(out)(**{n: v.clone() if isinstance(v, torch.Tensor) else v for n, v in out.items()}))

    def close(self):
        self.handle.remove()


def intensity_mad(a, b, std, channel_axis: int, label: str = "") -> float:
    """Mean absolute difference of two normalised tensors in image intensity units (0..1); prints it and the max."""
    a, b = np.asarray(a, np.float64), np.asarray(b, np.float64)
    assert a.shape == b.shape
    shape = [1] * a.ndim
    shape[channel_axis] = len(std)
    d = np.abs(a - b) * np.asarray(std, np.float64).reshape(shape)
    print(f"measured {label}: shape {a.shape}, mean |diff| {d.mean() * 255:.4f}/255, max {d.max() * 255:.4f}/255")
    return float(d.mean())


# ----------------------------------------------------------------------------------------------- Qwen-VL

# The official preprocessing (hub preprocessor_config.json of Qwen/Qwen3-VL-8B-Instruct, Qwen/Qwen2.5-VL-3B-Instruct).
QWEN_OFFICIAL = {
    "qwen3_vl": dict(patch_size=16, merge_size=2, temporal_patch_size=2, image_mean=[0.5] * 3, image_std=[0.5] * 3, min_pixels=65536, max_pixels=16777216),
    "qwen2_5_vl": dict(patch_size=14, merge_size=2, temporal_patch_size=2, image_mean=list(CLIP_MEAN), image_std=list(CLIP_STD), min_pixels=3136, max_pixels=12845056),
}


def reference_qwen_processor(folder: str, kind: str, monkeypatch, **override):
    """transformers' own Qwen3VLProcessor / Qwen2_5_VLProcessor with the PIL image processor and no video processor.

    The processor's constructor type-checks a video processor class that needs
    torchvision; the check is switched off (images and text never use it).
    """
    import json
    from pathlib import Path

    import transformers
    from transformers import AutoTokenizer, Qwen2VLImageProcessorPil
    from transformers.processing_utils import ProcessorMixin

    monkeypatch.setattr(ProcessorMixin, "check_argument_for_proper_class", lambda self, name, arg: None)
    cls = transformers.Qwen3VLProcessor if kind == "qwen3_vl" else transformers.Qwen2_5_VLProcessor
    template = json.loads((Path(folder) / "chat_template.json").read_text())["chat_template"]
    image_processor = Qwen2VLImageProcessorPil(**{**QWEN_OFFICIAL[kind], **override})
    return cls(image_processor=image_processor, tokenizer=AutoTokenizer.from_pretrained(folder), video_processor=None, chat_template=template)


def run_captured(vlm, call):
    """Run ``call()`` and return what reached the model: the outer model's inputs, the vision tower's, the LM's positions."""
    inner = vlm.model.model
    outer, visual, lm = Capture(inner), Capture(inner.visual), Capture(inner.language_model)
    try:
        answer = call()
    finally:
        for c in (outer, visual, lm):
            c.close()
    assert all(outer.inference_mode)
    return answer, outer.calls[0][1], visual.calls[0], lm.calls[0][1]


def check_qwen_call(vlm, kind, folder, monkeypatch, images, prompt, system, reference_override=None):
    """The backend's first forward equals the reference processor's inputs; positions equal get_rope_index's."""
    answer, outer, (vis_args, vis_kwargs), lm = run_captured(vlm, lambda: vlm.chat_many(images, prompt, system=system) if len(images) > 1 else vlm.chat(images[0], prompt, system=system))
    assert isinstance(answer, str)
    proc = reference_qwen_processor(folder, kind, monkeypatch, **(reference_override or {}))
    messages = ([{"role": "system", "content": system}] if system is not None else []) + [{"role": "user", "content": [{"type": "image"}] * len(images) + [{"type": "text", "text": prompt}]}]
    ref = proc(text=[proc.apply_chat_template(messages, add_generation_prompt=True, tokenize=False)], images=list(images), return_tensors="pt")
    np.testing.assert_array_equal(outer["input_ids"].numpy(), ref["input_ids"].numpy())
    np.testing.assert_array_equal(outer["mm_token_type_ids"].numpy(), ref["mm_token_type_ids"].numpy())
    pixels = vis_kwargs.get("hidden_states", vis_args[0] if vis_args else None)
    grid = vis_kwargs.get("grid_thw", vis_args[1] if len(vis_args) > 1 else None)
    np.testing.assert_array_equal(grid.numpy(), ref["image_grid_thw"].numpy())
    assert pixels.shape == ref["pixel_values"].shape
    c, t, p = 3, QWEN_OFFICIAL[kind]["temporal_patch_size"], QWEN_OFFICIAL[kind]["patch_size"]
    mad = intensity_mad(pixels.numpy().reshape(len(pixels), c, t * p * p), ref["pixel_values"].numpy().reshape(len(pixels), c, t * p * p), QWEN_OFFICIAL[kind]["image_std"], 1, f"{kind} pixel_values vs {type(proc).__name__}")
    assert mad <= ONE_LEVEL
    rope, _ = vlm.model.model.get_rope_index(input_ids=ref["input_ids"], mm_token_type_ids=ref["mm_token_type_ids"], image_grid_thw=ref["image_grid_thw"], attention_mask=ref["attention_mask"])
    image_tokens = ref["mm_token_type_ids"][0].bool()
    assert (rope[1, 0, image_tokens] != rope[2, 0, image_tokens]).any()  # multimodal positions, not 1-D
    np.testing.assert_array_equal(lm["position_ids"][-3:].numpy(), rope.numpy())
    return ref


@pytest.mark.parametrize("kind", ["qwen3_vl", "qwen2_5_vl"])
def test_qwen_chat_inputs_and_positions_match_the_reference(tiny, photo, monkeypatch, kind):
    from pap_agent.backends.hf_qwen import QwenVL

    folder = tiny(kind)
    vlm = QwenVL(folder, max_new_tokens=2)
    ref = check_qwen_call(vlm, kind, folder, monkeypatch, [photo], "Where can I sit?", "You route.")
    # the official resize of a 1200x900 image: sides rounded to multiples of patch*merge
    side = 2 * QWEN_OFFICIAL[kind]["patch_size"]
    assert ref["image_grid_thw"].tolist() == [[1, round(900 / side) * 2, round(1200 / side) * 2]]


@pytest.mark.parametrize("kind", ["qwen3_vl", "qwen2_5_vl"])
def test_qwen_chat_many_puts_the_images_in_order_in_one_turn(tiny, photo, monkeypatch, kind):
    from pap_agent.backends.hf_qwen import QwenVL

    folder = tiny(kind)
    vlm = QwenVL(folder, max_new_tokens=2)
    small = photo[100:400, 300:700]
    views = [small, np.ascontiguousarray(photo[::2, ::2]), np.ascontiguousarray(small[::-1])]
    ref = check_qwen_call(vlm, kind, folder, monkeypatch, views, "Which view shows the bench?", None)
    assert len(ref["image_grid_thw"]) == 3


def test_qwen3_vl_routing_image_gets_the_official_token_count(tiny):
    from pap_agent.backends.hf_qwen import QwenInputs

    batch = QwenInputs(tiny("qwen3_vl"))([np.zeros((1000, 2000, 3), np.uint8)], "route")
    # smart_resize(1000, 2000, factor 32, 65536 .. 16777216 pixels) = 992 x 1984 (round half to even) -> 31 x 62 tokens
    assert int(batch["mm_token_type_ids"].sum()) == 31 * 62


def test_qwen_image_encoding_round_trip_reaches_the_model(tiny, photo):
    from pap_agent.backends.encoding import roundtrip
    from pap_agent.backends.hf_qwen import QwenVL

    vlm = QwenVL(tiny("qwen3_vl"), max_new_tokens=1, image_encoding="jpeg:75")
    _, _, (args, kwargs), _ = run_captured(vlm, lambda: vlm.chat(photo, "x"))
    jpeg = vlm.inputs([roundtrip(photo, "jpeg:75")], "x")["pixel_values"]
    lossless = vlm.inputs([photo], "x")["pixel_values"]
    seen = kwargs.get("hidden_states", args[0] if args else None)
    np.testing.assert_array_equal(seen.numpy(), jpeg.numpy())
    assert not np.array_equal(seen.numpy(), lossless.numpy())


# ----------------------------------------------------------------------------------------------- Rex-Omni

def test_rex_omni_in_process_uses_the_official_settings(tiny, photo, monkeypatch):
    from pap_agent.backends.hf_qwen import RexOmniDetector

    folder = tiny("qwen2_5_vl")
    det = RexOmniDetector(folder)
    seen = []
    real_generate = det.vlm.model.generate

    def generate(**kwargs):
        seen.append(kwargs)
        return real_generate(**{**kwargs, "max_new_tokens": 2})

    monkeypatch.setattr(det.vlm.model, "generate", generate)
    # IDEA-Research/Rex-Omni rex_omni/wrapper.py: min/max pixels 16*28*28 .. 2560*28*28, system message,
    # greedy, max_new_tokens 4096, repetition_penalty 1.05
    official = dict(min_pixels=16 * 28 * 28, max_pixels=2560 * 28 * 28)
    tiny_image = photo[:90, :120]  # 10,800 px: below the official minimum, above the checkpoint's (3136)
    ref = check_qwen_call_rex(det, folder, monkeypatch, tiny_image, official)
    assert ref["image_grid_thw"].prod() * 14 * 14 >= official["min_pixels"]
    big = np.zeros((1800, 2400, 3), np.uint8)  # 4.3 Mpx: above the official maximum, below the checkpoint's
    grid = det.vlm.inputs([big], "x")["image_grid_thw"]
    ref_grid = reference_qwen_processor(folder, "qwen2_5_vl", monkeypatch, **official).image_processor(images=[big], return_tensors="pt")["image_grid_thw"]
    np.testing.assert_array_equal(grid.numpy(), ref_grid.numpy())
    assert grid.prod() * 14 * 14 <= official["max_pixels"]
    assert len(seen) == 2  # a box question and a point question
    for kwargs in seen:
        assert kwargs["max_new_tokens"] == 4096 and kwargs["repetition_penalty"] == 1.05 and kwargs["do_sample"] is False


def check_qwen_call_rex(det, folder, monkeypatch, image, official):
    """Rex-Omni's box question reaches the model exactly as the official processor + system message build it."""
    answer, outer, _, _ = run_captured(det.vlm, lambda: det.detect(image, "bench"))
    proc = reference_qwen_processor(folder, "qwen2_5_vl", monkeypatch, **official)
    prompt = "Detect bench. Output the bounding box coordinates in [x0, y0, x1, y1] format."
    messages = [{"role": "system", "content": "You are a helpful assistant"}, {"role": "user", "content": [{"type": "image"}, {"type": "text", "text": prompt}]}]
    ref = proc(text=[proc.apply_chat_template(messages, add_generation_prompt=True, tokenize=False)], images=[image], return_tensors="pt")
    np.testing.assert_array_equal(outer["input_ids"].numpy(), ref["input_ids"].numpy())
    return ref


def test_rex_omni_in_process_keeps_special_tokens_for_the_parser(tiny, monkeypatch):
    from pap_agent.backends.hf_qwen import RexOmniDetector

    det = RexOmniDetector(tiny("qwen2_5_vl"))
    tok = det.vlm.tokenizer
    answers = {
        "Detect": "<|object_ref_start|>cup<|object_ref_end|><|box_start|><100><200><300><400>, <500><500><600><700><|box_end|><|im_end|>",
        "Point": "<|object_ref_start|>cup<|object_ref_end|><|box_start|><150><250><|box_end|><|im_end|>",
    }

    def generate(input_ids, **kwargs):  # answers as token ids, as a trained Rex-Omni would
        text = tok.decode(input_ids[0])
        key = "Detect" if "Detect cup" in text else "Point"
        new = tok(answers[key], add_special_tokens=False, return_tensors="pt")["input_ids"]
        return torch.cat([input_ids, new], dim=1)

    monkeypatch.setattr(det.vlm.model, "generate", generate)
    d = det.detect(np.zeros((500, 1000, 3), np.uint8), "cup")
    np.testing.assert_allclose(d.boxes, [[100.1, 100.1, 300.3, 200.2], [500.5, 250.25, 600.6, 350.35]], atol=0.01)
    np.testing.assert_allclose(d.points, [[150.15, 125.125]], atol=0.01)
    assert d.box_names == ("cup", "cup") and d.point_names == ("cup",)
    assert [x.boxes.shape[0] for x in det.detect_batch([np.zeros((50, 100, 3), np.uint8)] * 2, "cup")] == [2, 2]


# ----------------------------------------------------------------------------------------------- SAM / SAM-2

PROMPTS = [  # image coordinates in the 1200x900 photo
    Prompt([100, 150, 500, 600]),
    Prompt([650, 100, 1150, 700], [[800, 300], [900, 500]], [1, 0]),
    Prompt([300, 620, 700, 880], [[500, 750]]),
    Prompt(points=[[950, 800]]),
    Prompt(points=[[200, 300], [260, 340]]),
]


def sam_capture(seg, call):
    """``call()``'s result, the vision encoder's pixel_values, and each prompt-decoder call's kwargs and outputs."""
    enc = Capture(seg.model.vision_encoder)
    calls, outs = Capture(seg.model), Capture(seg.model, output=True)
    try:
        result = call()
    finally:
        for c in (enc, calls, outs):
            c.close()
    assert all(enc.inference_mode + calls.inference_mode)
    pixel_values = enc.calls[0][1].get("pixel_values", enc.calls[0][0][0] if enc.calls[0][0] else None)
    return result, pixel_values, [k for _, k in calls.calls], outs.calls


def decoded_prompts(call_kwargs, prompts_in_call):
    """The (box, points, labels) each prompt got in the decoder calls, in the model's input coordinates."""
    got = {}
    for kw, idx in zip(call_kwargs, prompts_in_call, strict=True):
        for j, i in enumerate(idx):
            box = kw.get("input_boxes")
            pts, lab = kw.get("input_points"), kw.get("input_labels")
            got[i] = (None if box is None else box[0, j].numpy(), None if pts is None else pts[0, j].numpy(), None if lab is None else lab[0, j].numpy())
    return got


def call_groups(call_kwargs, prompts):
    """Which prompts went into which decoder call (calls are in first-appearance order of their kind)."""
    from pap_agent.backends.hf_sam import prompt_groups

    groups = list(prompt_groups(prompts, "auto").values())
    assert len(groups) == len(call_kwargs)
    return groups


def test_sam_inputs_and_masks_match_the_reference_processor(tiny, photo):
    from transformers import SamImageProcessorPil, SamProcessor

    from pap_agent.backends.hf_sam import SamSegmenter

    seg = SamSegmenter(tiny("sam"))
    masks, pixel_values, call_kwargs, outputs = sam_capture(seg, lambda: seg.segment(photo, PROMPTS))
    # facebook/sam-vit-huge: longest side 1024 (PIL bilinear), ImageNet mean/std, zero padding to 1024x1024
    official = SamImageProcessorPil(size={"longest_edge": 1024}, pad_size={"height": 1024, "width": 1024}, image_mean=list(IMAGENET_MEAN), image_std=list(IMAGENET_STD))
    ref = SamProcessor(image_processor=official)(images=[photo], input_boxes=[[PROMPTS[0].box.tolist()]], input_points=[[[[800, 300], [900, 500]]]], input_labels=[[[1, 0]]], return_tensors="pt")
    assert pixel_values.shape == ref["pixel_values"].shape == (1, 3, 1024, 1024)
    assert intensity_mad(pixel_values.numpy(), ref["pixel_values"].numpy(), IMAGENET_STD, 1, "SAM pixel_values vs SamProcessor(SamImageProcessorPil)") <= ONE_LEVEL
    groups = call_groups(call_kwargs, PROMPTS)
    got = decoded_prompts(call_kwargs, groups)
    np.testing.assert_allclose(got[0][0], ref["input_boxes"][0, 0].numpy(), atol=1e-3)
    np.testing.assert_allclose(got[1][1], ref["input_points"][0, 0].numpy(), atol=1e-3)
    np.testing.assert_array_equal(got[1][2], ref["input_labels"][0, 0].numpy())
    # masks: the reference post-processing of the decoder's own outputs, the candidate SAM's policy picks
    sizes, reshaped = ref["original_sizes"], ref["reshaped_input_sizes"]
    for kw, idx, out in zip(call_kwargs, groups, outputs, strict=True):
        best = out.iou_scores[0].argmax(-1) if kw["multimask_output"] else torch.zeros(len(idx), dtype=torch.long)
        low = out.pred_masks[0, torch.arange(len(idx)), best][:, None]
        expected = official.post_process_masks([low], sizes, reshaped)[0][:, 0].numpy()
        np.testing.assert_array_equal(masks[idx], expected)
    assert masks.shape == (len(PROMPTS), 900, 1200) and 0 < masks.mean() < 1


@pytest.mark.parametrize("policy, expected", [
    ("auto", {(True, False): False, (True, True): False, (False, True, 1): True, (False, True, 2): False}),
    ("best", {(True, False): True, (True, True): True, (False, True, 1): True, (False, True, 2): True}),
    ("single", {(True, False): False, (True, True): False, (False, True, 1): False, (False, True, 2): False}),
])
def test_sam_multimask_policy(tiny, photo, policy, expected):
    from pap_agent.backends.hf_sam import SamSegmenter

    seg = SamSegmenter(tiny("sam"))
    for prompt in PROMPTS:
        _, _, call_kwargs, _ = sam_capture(seg, lambda p=prompt: seg.segment(photo, [p], multimask=policy))
        key = (True, len(prompt.points) > 0) if prompt.box is not None else (False, True, len(prompt.points))
        assert call_kwargs[0]["multimask_output"] is expected[key]  # SAM's guidance: 3 candidates only for a lone point
    with pytest.raises(ValueError, match="multimask"):
        seg.segment(photo, PROMPTS[:1], multimask="many")


def test_sam2_inputs_match_the_reference_transforms(tiny, photo, big_photo):
    import torch.nn.functional as F
    from PIL import Image
    from transformers import SamImageProcessorPil
    from transformers.models.sam2.processing_sam2 import Sam2Processor

    from pap_agent.backends.hf_sam import Sam2Segmenter

    seg = Sam2Segmenter(tiny("sam2"))
    mean, std = torch.tensor(IMAGENET_MEAN)[:, None, None], torch.tensor(IMAGENET_STD)[:, None, None]
    for image in (big_photo, photo):  # a 0.43x downscale (antialiasing matters) and the 1200x900 crop
        masks, pixel_values, call_kwargs, outputs = sam_capture(seg, lambda im=image: seg.segment(im, PROMPTS))
        x = torch.from_numpy(image).permute(2, 0, 1)[None]
        references = {
            # transformers Sam2ImageProcessorFast: torchvision resize_image of the uint8 image, then normalise;
            # torchvision uses torch's uint8 kernel iff "AVX2" is in the CPU capability, else float32 + round
            "transformers/torchvision": (F.interpolate(x, (1024, 1024), mode="bilinear", align_corners=False, antialias=True).float() if "AVX2" in torch.backends.cpu.get_cpu_capability()
                                         else F.interpolate(x.float(), (1024, 1024), mode="bilinear", align_corners=False, antialias=True).round()) / 255,
            # facebookresearch/sam2 SAM2Transforms: ToTensor, Resize((1024, 1024)) on the float image, Normalize
            "sam2 SAM2Transforms": F.interpolate(x.float() / 255, (1024, 1024), mode="bilinear", align_corners=False, antialias=True),
            "PIL bilinear": torch.from_numpy(np.array(Image.fromarray(image).resize((1024, 1024), Image.BILINEAR))).permute(2, 0, 1)[None].float() / 255,
        }
        assert pixel_values.shape == (1, 3, 1024, 1024)
        for label, reference in references.items():
            assert intensity_mad(pixel_values.numpy(), ((reference - mean) / std).numpy(), IMAGENET_STD, 1, f"SAM-2 pixel_values of {image.shape[1]}x{image.shape[0]} vs {label}") <= ONE_LEVEL
        if image is big_photo:  # the check has teeth: a resize without antialiasing is more than a level off
            plain = F.interpolate(x.float(), (1024, 1024), mode="bilinear", align_corners=False) / 255
            assert intensity_mad(pixel_values.numpy(), ((plain - mean) / std).numpy(), IMAGENET_STD, 1, "SAM-2 pixel_values vs a resize without antialiasing") > ONE_LEVEL
    # prompts: Sam2Processor's scaling and -10 padding, for the group of box prompts with points (2 and 1 points)
    proc = Sam2Processor(image_processor=SamImageProcessorPil(), target_size=1024)
    ref = proc(original_sizes=[[900, 1200]], input_boxes=[[PROMPTS[1].box.tolist(), PROMPTS[2].box.tolist()]], input_points=[[[[800, 300], [900, 500]], [[500, 750]]]], input_labels=[[[1, 0], [1]]], return_tensors="pt")
    groups = call_groups(call_kwargs, PROMPTS)
    (kw,) = [k for k, idx in zip(call_kwargs, groups, strict=True) if idx == [1, 2]]
    np.testing.assert_allclose(kw["input_boxes"].numpy(), ref["input_boxes"].numpy(), atol=1e-3)
    np.testing.assert_allclose(kw["input_points"].numpy(), ref["input_points"].numpy(), atol=1e-3)
    np.testing.assert_array_equal(kw["input_labels"].numpy(), ref["input_labels"].numpy())
    # masks: Sam2ImageProcessor.post_process_masks / SAM2Transforms.postprocess_masks of the chosen candidate
    for kw, idx, out in zip(call_kwargs, groups, outputs, strict=True):
        best = out.iou_scores[0].argmax(-1) if kw["multimask_output"] else torch.zeros(len(idx), dtype=torch.long)
        low = out.pred_masks[0, torch.arange(len(idx)), best][:, None].float()
        expected = (F.interpolate(low, (900, 1200), mode="bilinear", align_corners=False) > 0)[:, 0].numpy()
        np.testing.assert_array_equal(masks[idx], expected)


@pytest.mark.parametrize("name", ["sam", "sam2"])
def test_sam_scores_are_the_decoders_predicted_iou_of_each_returned_mask(tiny, photo, name):
    from pap_agent.backends.hf_sam import SamSegmenter, Sam2Segmenter, prompt_groups

    seg = (SamSegmenter if name == "sam" else Sam2Segmenter)(tiny(name))
    (scored,), _, call_kwargs, outputs = sam_capture(seg, lambda: seg.segment_batch_scored([photo], [PROMPTS], multimask="best"))
    masks, scores = scored
    assert scores.dtype == np.float32 and scores.shape == (len(PROMPTS),)
    np.testing.assert_array_equal(masks, seg.segment(photo, PROMPTS, multimask="best"))  # the same masks as without scores
    firsts = []
    for kw, idx, out in zip(call_kwargs, list(prompt_groups(PROMPTS, "best").values()), outputs, strict=True):
        assert kw["multimask_output"] is True  # "best": three candidates for every prompt
        iou = out.iou_scores[0].float()
        np.testing.assert_array_equal(scores[idx], iou[torch.arange(len(idx)), iou.argmax(-1)].numpy())  # the returned mask's own score
        firsts += iou[:, 0].tolist()
    if name == "sam":  # the tiny SAM's best candidate is not always the first: the check tells them apart (SAM-2's tiny model picks the first)
        assert not np.array_equal(np.sort(scores), np.sort(firsts))
    (single,), _, call_kwargs, outputs = sam_capture(seg, lambda: seg.segment_batch_scored([photo], [PROMPTS[:1]], multimask="single"))
    assert call_kwargs[0]["multimask_output"] is False and single[1][0] == outputs[0].iou_scores[0, 0, 0].float().item()


@pytest.mark.parametrize("name", ["sam", "sam2"])
def test_sam_batches_views_and_prompts(tiny, photo, name):
    from pap_agent.backends.hf_sam import SamSegmenter, Sam2Segmenter

    seg = (SamSegmenter if name == "sam" else Sam2Segmenter)(tiny(name))
    views = [photo, photo[::-1].copy()]
    same_kind = [Prompt([100, 150, 500, 600], [[300, 300]]), Prompt([650, 100, 1150, 700], [[800, 300]])]
    batched, pixel_values, call_kwargs, _ = sam_capture(seg, lambda: seg.segment_batch(views, [same_kind, PROMPTS[:1]]))
    assert pixel_values.shape[0] == 2  # one image-encoder forward for both views
    assert len(call_kwargs) == 2 and call_kwargs[0]["input_boxes"].shape[1] == 2  # one decoder call per view here
    one_by_one = [seg.segment(views[0], [p]) for p in same_kind] + [seg.segment(views[1], PROMPTS[:1])]
    np.testing.assert_array_equal(batched[0], np.concatenate(one_by_one[:2]))
    np.testing.assert_array_equal(batched[1], one_by_one[2])
    empty = seg.segment_batch([photo[:10]], [[]])
    assert empty[0].shape == (0, 10, 1200)


# torch.from_numpy's "not writable" UserWarning fails the test (only that one: a stray warning from an
# earlier test's garbage must not). torch warns once per process, so the arrays are checked directly too.
@pytest.mark.filterwarnings("error:.*not writable:UserWarning")
@pytest.mark.parametrize("name", ["sam", "sam2"])
def test_sam_takes_read_only_images(tiny, name):
    from pap_agent.backends.hf_common import rgb_images
    from pap_agent.backends.hf_sam import SamSegmenter, Sam2Segmenter

    seg = (SamSegmenter if name == "sam" else Sam2Segmenter)(tiny(name))
    image = np.random.default_rng(3).integers(0, 256, (180, 240, 3), dtype=np.uint8)
    frozen = image.copy()
    frozen.flags.writeable = False
    prompts = [Prompt([20, 30, 150, 160], [[80, 90]]), Prompt(None, [[200, 40]])]
    masks = seg.segment_batch([frozen, frozen[:, ::-1]], [prompts, prompts[:1]])
    expected = seg.segment_batch([image, image[:, ::-1].copy()], [prompts, prompts[:1]])
    for got, want in zip(masks, expected, strict=True):
        np.testing.assert_array_equal(got, want)
    assert not frozen.flags.writeable
    assert all(a.flags.writeable and a.flags.c_contiguous for a in rgb_images([frozen, frozen[:, ::-1]]))


# ----------------------------------------------------------------------------------------------- OWLv2

def run_detector(det, image, query):
    """``det.detect(image, query)``, the model's keyword inputs and a copy of its raw outputs."""
    calls, outs = Capture(det.model), Capture(det.model, output=True)
    try:
        d = det.detect(image, query)
    finally:
        calls.close(), outs.close()
    assert calls.inference_mode == [True]
    return d, calls.calls[0][1], outs.calls[0]


def test_owlv2_inputs_and_boxes_match_the_reference(tiny, photo):
    from transformers import AutoTokenizer, Owlv2ImageProcessorPil, Owlv2Processor

    from pap_agent.backends.hf_owl import Owlv2Detector

    folder = tiny("owlv2")
    d, seen, raw = run_detector(Owlv2Detector(folder), photo, "red chair")
    # google/owlv2-base-patch16-ensemble: pad to a square with 0, 960x960, CLIP mean/std; text padded to 16
    official = Owlv2ImageProcessorPil(size={"height": 960, "width": 960}, image_mean=list(CLIP_MEAN), image_std=list(CLIP_STD))
    proc = Owlv2Processor(image_processor=official, tokenizer=AutoTokenizer.from_pretrained(folder))
    ref = proc(images=[photo], text=[["red chair"]], return_tensors="pt")
    np.testing.assert_array_equal(seen["input_ids"].numpy(), ref["input_ids"].numpy())
    assert seen["pixel_values"].shape == ref["pixel_values"].shape == (1, 3, 960, 960)
    assert intensity_mad(seen["pixel_values"].numpy(), ref["pixel_values"].numpy(), CLIP_STD, 1, "OWLv2 pixel_values vs Owlv2Processor(Owlv2ImageProcessorPil)") <= ONE_LEVEL
    black = (-CLIP_MEAN / CLIP_STD)[:, None, None]
    np.testing.assert_allclose(seen["pixel_values"][0, :, 740:].numpy(), np.broadcast_to(black, (3, 220, 960)), atol=1e-4)  # zero padding below the photo
    expected = official.post_process_object_detection(raw, target_sizes=[(900, 1200)])[0]  # its default threshold
    order = np.argsort(-expected["scores"].numpy(), kind="stable")
    assert len(d.boxes) == len(order) > 0
    np.testing.assert_allclose(d.boxes, expected["boxes"].numpy()[order], atol=0.5)
    np.testing.assert_allclose(d.scores, expected["scores"].numpy()[order], atol=1e-6)


@pytest.mark.parametrize("name", ["owlv2", "grounding_dino"])
def test_detectors_batch_views_in_one_forward(tiny, photo, name):
    from pap_agent.backends.hf_gdino import GroundingDinoDetector
    from pap_agent.backends.hf_owl import Owlv2Detector

    det = (Owlv2Detector if name == "owlv2" else GroundingDinoDetector)(tiny(name), threshold=0.0)
    views = [photo, photo[:, ::-1].copy()]
    calls = Capture(det.model)
    try:
        batched = det.detect_batch(views, "red chair")
    finally:
        calls.close()
    assert len(calls.calls) == 1 and calls.calls[0][1]["pixel_values"].shape[0] == 2
    for view, b in zip(views, batched, strict=True):
        single = det.detect(view, "red chair")
        assert abs(len(b.boxes) - len(single.boxes)) <= 0.01 * len(single.boxes)  # scores near 0 may cross the threshold
        np.testing.assert_allclose(b.boxes[:50], single.boxes[:50], atol=0.05)
        np.testing.assert_allclose(b.scores[:50], single.scores[:50], atol=1e-5)
    assert not np.allclose(batched[0].boxes[:50], batched[1].boxes[:50])


# ----------------------------------------------------------------------------------------------- Grounding DINO

def test_grounding_dino_inputs_and_boxes_match_the_reference(tiny, photo):
    from transformers import AutoTokenizer, GroundingDinoImageProcessorPil, GroundingDinoProcessor

    from pap_agent.backends.hf_gdino import GroundingDinoDetector

    folder = tiny("grounding_dino")
    # IDEA-Research/grounding-dino-base: shortest side 800, longest 1333, ImageNet mean/std; "red chair." lower-cased
    official = GroundingDinoImageProcessorPil(size={"shortest_edge": 800, "longest_edge": 1333}, image_mean=list(IMAGENET_MEAN), image_std=list(IMAGENET_STD))
    proc = GroundingDinoProcessor(image_processor=official, tokenizer=AutoTokenizer.from_pretrained(folder))
    ref = proc(images=[photo], text=[["Red Chair"]], return_tensors="pt")
    assert proc.tokenizer.decode(ref["input_ids"][0], skip_special_tokens=True) == "red chair."
    for thresholds in (dict(threshold=0.0), {}):  # every box, and the post-processor's defaults (0.25 box, 0.25 text)
        d, seen, raw = run_detector(GroundingDinoDetector(folder, **thresholds), photo, "Red Chair")
        for key in ("input_ids", "attention_mask", "token_type_ids", "pixel_mask"):
            np.testing.assert_array_equal(seen[key].numpy(), ref[key].numpy())
        assert seen["pixel_values"].shape == ref["pixel_values"].shape == (1, 3, 800, 1066)
        assert intensity_mad(seen["pixel_values"].numpy(), ref["pixel_values"].numpy(), IMAGENET_STD, 1, "Grounding DINO pixel_values vs GroundingDinoProcessor(GroundingDinoImageProcessorPil)") <= ONE_LEVEL
        expected = proc.post_process_grounded_object_detection(raw, input_ids=ref["input_ids"], target_sizes=[(900, 1200)], **thresholds)[0]
        order = np.argsort(-expected["scores"].numpy(), kind="stable")
        assert len(d.boxes) == len(order)
        np.testing.assert_allclose(d.boxes, expected["boxes"].numpy()[order], atol=0.5)
        np.testing.assert_allclose(d.scores, expected["scores"].numpy()[order], atol=1e-6)
    # the reference score is the max over all text tokens, [CLS] / [SEP] / "." included: here that differs
    probs = torch.sigmoid(raw.logits[0])
    ids = ref["input_ids"][0].tolist()
    special = torch.tensor([t in proc.tokenizer.all_special_ids or t == proc.tokenizer.convert_tokens_to_ids(".") for t in ids])
    assert (probs[:, : len(ids)].max(-1).values > probs[:, : len(ids)][:, ~special].max(-1).values).any()


# ----------------------------------------------------------------------------------------------- loading

def test_dtype_and_device_policy():
    from pap_agent.backends.hf_common import resolve_dtype

    assert resolve_dtype(None, "cuda", "bfloat16") is torch.bfloat16  # the model card's GPU precision
    assert resolve_dtype(None, "cpu", "bfloat16") is None  # float32 off the GPU
    assert resolve_dtype("float32", "cuda", "bfloat16") is torch.float32
    assert resolve_dtype(None, "auto", "bfloat16") is (torch.bfloat16 if torch.cuda.is_available() else None)
    with pytest.raises(ValueError, match="dtype"):
        resolve_dtype("bf17", "cuda")


def test_load_model_precision_on_a_gpu(monkeypatch):
    from pap_agent.backends import hf_common

    class Fake:  # stands in for a transformers model class on a machine without a GPU
        seen = []

        @classmethod
        def from_pretrained(cls, path, **kwargs):
            cls.seen.append(kwargs)
            return cls()

        def to(self, device):
            return self

        def eval(self):
            return self

    hf_common.load_model(Fake, "x", "cuda", gpu_dtype="bfloat16")
    hf_common.load_model(Fake, "x", "cuda")
    hf_common.load_model(Fake, "x", "cuda", "float32", gpu_dtype="bfloat16")
    hf_common.load_model(Fake, "x", "cpu", gpu_dtype="bfloat16")
    assert [k.get("dtype") for k in Fake.seen] == [torch.bfloat16, None, torch.float32, None]


def test_device_auto_loads_with_a_device_map(tiny, photo, monkeypatch):
    pytest.importorskip("accelerate")
    import transformers

    from pap_agent.backends.hf_sam import SamSegmenter

    seen = []
    real = transformers.SamModel.from_pretrained.__func__
    monkeypatch.setattr(transformers.SamModel, "from_pretrained", classmethod(lambda cls, *a, **k: seen.append(k) or real(cls, *a, **k)))
    seg = SamSegmenter(tiny("sam"), device="auto")
    assert seen[-1].get("device_map") == "auto"  # accelerate places the layers (several GPUs, or GPU + CPU)
    ref = SamSegmenter(tiny("sam"), device="cpu")
    assert "device_map" not in seen[-1]
    np.testing.assert_array_equal(seg.segment(photo, PROMPTS[:2]), ref.segment(photo, PROMPTS[:2]))


def test_missing_preprocessor_config_is_a_clear_error(tiny, tmp_path):
    import shutil

    from pap_agent.backends.hf_owl import Owlv2Detector

    folder = tmp_path / "owl"
    shutil.copytree(tiny("owlv2"), folder)
    (folder / "preprocessor_config.json").unlink()
    with pytest.raises(ValueError, match="preprocessor_config.json"):
        Owlv2Detector(str(folder))


def test_cli_with_tiny_detector_and_segmenter(tmp_path):
    import json

    from panogeo.io import write_image
    from pap_agent.cli import main
    from pap_agent.synth import SynthObject, make_scene

    erp, _ = make_scene((128, 256), [SynthObject("red box", 30, 0, 25, 20)])
    write_image(tmp_path / "p.png", erp)
    (tmp_path / "a.txt").write_text('{"grid_boxes": [7], "object_name": "red box", "object_part": "red box", "small": false}')
    owl = tiny_models.tiny_owlv2(tmp_path / "owl")
    sam = tiny_models.tiny_sam(tmp_path / "sam")
    rc = main(["predict", str(tmp_path / "p.png"), "--task", "grab it", "--out", str(tmp_path / "o"), "--scripted-vlm", str(tmp_path / "a.txt"), "--detector", f"owlv2:{owl}", "--segmenter", f"sam:{sam}", "--view-size", "64", "--max-boxes", "1"])
    trace = json.loads((tmp_path / "o" / "trace.json").read_text())
    assert rc in (0, 1) and (trace["failure"] is None or "empty_mask" in str(trace["failure"]))  # random weights may segment nothing
    grounding = trace["views"][0]["grounding"]
    assert grounding["queries"] == ["red box"] and len(grounding["kept"]["boxes"]) == 1  # max_boxes = 1


@pytest.mark.parametrize("method, flag, expected", [
    # VisionReasoner: SAM2ImagePredictor in float32, no autocast around generate_masks (vision_reasoner_model.py:72,176-221)
    ("vision-reasoner", None, None),
    # Affordance-R1: torch.autocast("cuda", dtype=torch.bfloat16) around the SAM-2 calls (evaluation_aff_r1.py:192)
    ("affordance-r1", None, "bfloat16"),
    # A4-Agent: torch.autocast(device.type, dtype=torch.bfloat16) (agent.py:85)
    ("a4-agent", None, "bfloat16"),
    ("a4-agent", "float32", None),
    ("vision-reasoner", "float16", "float16"),
    ("pap", None, None),  # "auto": bf16 autocast on CUDA only; this is a CPU
])
def test_sam2_call_runs_in_the_method_precision(tiny, method, flag, expected):
    import torch

    from pap_agent.backends.registry import make_segmenter
    from pap_agent.cli import build_parser
    from pap_agent.preflight import check_method_args, describe_backends

    argv = ["eval", "data", "--out", "run", "--method", method, "--segmenter", f"sam2:{tiny('sam2')}"] + (["--segmenter-dtype", flag] if flag else [])
    args = build_parser().parse_args(argv)
    check_method_args(args)
    assert describe_backends(args, need_vlm=False)["segmenter"]["precision"] == (flag or {"vision-reasoner": "float32", "pap": "auto"}.get(method, "bfloat16"))
    seg = make_segmenter(args.segmenter, "cpu", args.dtype, args.segmenter_dtype)
    seen = []

    def hook(module, inputs, output):  # what a layer of each stage computes in
        seen.append((type(module).__name__, torch.is_autocast_enabled("cpu"), torch.get_autocast_dtype("cpu"), output.dtype))

    linears = [m for m in seg.model.vision_encoder.modules() if isinstance(m, torch.nn.Linear)][:1] + [m for m in seg.model.mask_decoder.modules() if isinstance(m, torch.nn.Linear)][:1]
    handles = [m.register_forward_hook(hook) for m in linears]
    try:
        image = np.random.default_rng(0).integers(0, 256, (120, 160, 3), dtype=np.uint8)
        masks = seg.segment(image, [Prompt([20, 20, 100, 90], [[60, 50]])], multimask="best")
    finally:
        for h in handles:
            h.remove()
    assert masks.shape == (1, 120, 160)
    assert {s[0] for s in seen} == {"Linear"} and len(seen) >= 2
    for _, enabled, dtype, out in seen:
        assert enabled == (expected is not None)
        if expected is not None:
            assert dtype == getattr(torch, expected) and out == getattr(torch, expected)
        else:
            assert out == torch.float32
