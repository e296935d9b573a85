"""Tiny randomly initialised models, saved and reloaded through from_pretrained (no network).

Each folder holds what the hub checkpoint holds: weights, config, tokenizer and
the *real* checkpoint's preprocessing settings (``preprocessor_config.json``,
chat template), so the backends are tested with the settings a user gets.
The image sizes are the real ones too (SAM 1024, OWLv2 960, Grounding DINO
800..1333, the Qwen pixel budgets); only the networks are tiny.
"""

from __future__ import annotations

import json
from pathlib import Path

WORDS = "a an the chair red blue box cup mouse computer flag pole fire extinguisher desk sofa door handle lamp screen of on in".split()

IMAGENET_MEAN, IMAGENET_STD = [0.485, 0.456, 0.406], [0.229, 0.224, 0.225]
CLIP_MEAN, CLIP_STD = [0.48145466, 0.4578275, 0.40821073], [0.26862954, 0.26130258, 0.27577711]

# preprocessor_config.json of the hub checkpoints docs/backends.md names (copied field by field).
PREPROCESSOR = {
    # Qwen/Qwen3-VL-8B-Instruct
    "qwen3_vl": {"image_processor_type": "Qwen2VLImageProcessorFast", "processor_class": "Qwen3VLProcessor", "do_convert_rgb": True, "do_normalize": True, "do_rescale": True, "do_resize": True, "image_mean": [0.5, 0.5, 0.5], "image_std": [0.5, 0.5, 0.5], "merge_size": 2, "patch_size": 16, "resample": 3, "rescale_factor": 1 / 255, "size": {"longest_edge": 16777216, "shortest_edge": 65536}, "temporal_patch_size": 2},
    # Qwen/Qwen2.5-VL-3B-Instruct (Rex-Omni's base; IDEA-Research/Rex-Omni ships the same)
    "qwen2_5_vl": {"image_processor_type": "Qwen2VLImageProcessor", "processor_class": "Qwen2_5_VLProcessor", "do_convert_rgb": True, "do_normalize": True, "do_rescale": True, "do_resize": True, "image_mean": CLIP_MEAN, "image_std": CLIP_STD, "max_pixels": 12845056, "min_pixels": 3136, "merge_size": 2, "patch_size": 14, "resample": 3, "rescale_factor": 1 / 255, "temporal_patch_size": 2},
    # facebook/sam-vit-huge
    "sam": {"image_processor_type": "SamImageProcessor", "processor_class": "SamProcessor", "do_convert_rgb": True, "do_normalize": True, "do_pad": True, "do_rescale": True, "do_resize": True, "image_mean": IMAGENET_MEAN, "image_std": IMAGENET_STD, "pad_size": {"height": 1024, "width": 1024}, "resample": 2, "rescale_factor": 1 / 255, "size": {"longest_edge": 1024}},
    # facebook/sam2.1-hiera-large
    "sam2": {"image_processor_type": "Sam2ImageProcessorFast", "processor_class": "Sam2Processor", "do_convert_rgb": True, "do_normalize": True, "do_rescale": True, "do_resize": True, "image_mean": IMAGENET_MEAN, "image_std": IMAGENET_STD, "mask_size": {"height": 256, "width": 256}, "resample": 2, "rescale_factor": 1 / 255, "size": {"height": 1024, "width": 1024}},
    # google/owlv2-base-patch16-ensemble
    "owlv2": {"image_processor_type": "Owlv2ImageProcessor", "processor_class": "Owlv2Processor", "do_normalize": True, "do_pad": True, "do_rescale": True, "do_resize": True, "image_mean": CLIP_MEAN, "image_std": CLIP_STD, "resample": 2, "rescale_factor": 1 / 255, "size": {"height": 960, "width": 960}},
    # IDEA-Research/grounding-dino-base
    "grounding_dino": {"image_processor_type": "GroundingDinoImageProcessor", "processor_class": "GroundingDinoProcessor", "do_normalize": True, "do_pad": True, "do_rescale": True, "do_resize": True, "format": "coco_detection", "image_mean": IMAGENET_MEAN, "image_std": IMAGENET_STD, "resample": 2, "rescale_factor": 1 / 255, "size": {"longest_edge": 1333, "shortest_edge": 800}},
}

# Qwen2-VL / Qwen2.5-VL chat template (a default system turn when none is given).
QWEN2_VL_TEMPLATE = (
    "{% set image_count = namespace(value=0) %}{% set video_count = namespace(value=0) %}{% for message in messages %}"
    "{% if loop.first and message['role'] != 'system' %}<|im_start|>system\nYou are a helpful assistant.<|im_end|>\n{% endif %}"
    "<|im_start|>{{ message['role'] }}\n{% if message['content'] is string %}{{ message['content'] }}<|im_end|>\n{% else %}"
    "{% for content in message['content'] %}{% if content['type'] == 'image' or 'image' in content or 'image_url' in content %}"
    "{% set image_count.value = image_count.value + 1 %}{% if add_vision_id %}Picture {{ image_count.value }}: {% endif %}"
    "<|vision_start|><|image_pad|><|vision_end|>{% elif content['type'] == 'video' or 'video' in content %}"
    "{% set video_count.value = video_count.value + 1 %}{% if add_vision_id %}Video {{ video_count.value }}: {% endif %}"
    "<|vision_start|><|video_pad|><|vision_end|>{% elif 'text' in content %}{{ content['text'] }}{% endif %}{% endfor %}<|im_end|>\n"
    "{% endif %}{% endfor %}{% if add_generation_prompt %}<|im_start|>assistant\n{% endif %}"
)

# Qwen3-VL-Instruct chat template, the branch without tools (no default system turn).
QWEN3_VL_TEMPLATE = (
    "{%- if messages[0].role == 'system' %}{{- '<|im_start|>system\\n' }}{%- if messages[0].content is string %}{{- messages[0].content }}"
    "{%- else %}{%- for content in messages[0].content %}{%- if 'text' in content %}{{- content.text }}{%- endif %}{%- endfor %}{%- endif %}"
    "{{- '<|im_end|>\\n' }}{%- endif %}{%- set image_count = namespace(value=0) %}"
    "{%- for message in messages %}{%- if message.role == 'user' or message.role == 'assistant' %}{{- '<|im_start|>' + message.role + '\\n' }}"
    "{%- if message.content is string %}{{- message.content }}{%- else %}{%- for content in message.content %}"
    "{%- if content.type == 'image' or 'image' in content or 'image_url' in content %}{%- set image_count.value = image_count.value + 1 %}"
    "{%- if add_vision_id %}Picture {{ image_count.value }}: {% endif -%}<|vision_start|><|image_pad|><|vision_end|>"
    "{%- elif 'text' in content %}{{- content.text }}{%- endif %}{%- endfor %}{%- endif %}{{- '<|im_end|>\\n' }}{%- endif %}{%- endfor %}"
    "{%- if add_generation_prompt %}{{- '<|im_start|>assistant\\n' }}{%- endif %}"
)


def _seed() -> None:
    """The same random weights on every run."""
    import torch

    torch.manual_seed(0)


def save_preprocessor(folder: Path, kind: str) -> None:
    """Write the real checkpoint's ``preprocessor_config.json`` of ``kind`` into ``folder``."""
    folder.mkdir(parents=True, exist_ok=True)
    (folder / "preprocessor_config.json").write_text(json.dumps(PREPROCESSOR[kind], indent=1))


def train_tokenizer(folder: Path, vocab_size: int = 300, special=("<pad>", "<unk>", "<s>", "</s>"), template: tuple[str, str] | None = None, **kwargs):
    """A byte-level BPE tokenizer trained in milliseconds, saved as a PreTrainedTokenizerFast.

    ``template = (first, last)`` wraps every encoding in those special tokens
    (BERT's ``[CLS] .. [SEP]``, CLIP's start/end of text).
    """
    from tokenizers import Tokenizer, decoders, models, pre_tokenizers, processors, trainers
    from transformers import PreTrainedTokenizerFast

    tok = Tokenizer(models.BPE(unk_token="<unk>"))
    tok.pre_tokenizer = pre_tokenizers.ByteLevel(add_prefix_space=False)
    tok.decoder = decoders.ByteLevel()
    trainer = trainers.BpeTrainer(vocab_size=vocab_size, special_tokens=list(special), initial_alphabet=pre_tokenizers.ByteLevel.alphabet())
    corpus = [" ".join(WORDS[i:] + WORDS[:i]) for i in range(len(WORDS))] * 4
    tok.train_from_iterator(corpus, trainer)
    if template is not None:
        first, last = template
        tok.post_processor = processors.TemplateProcessing(single=f"{first} $A {last}", special_tokens=[(first, tok.token_to_id(first)), (last, tok.token_to_id(last))])
    fast = PreTrainedTokenizerFast(tokenizer_object=tok, pad_token="<pad>", unk_token="<unk>", bos_token="<s>", eos_token="</s>", **kwargs)
    fast.save_pretrained(folder)
    return fast


def tiny_sam(folder: Path) -> Path:
    """SAM (ViT) at the real 1024 input size: 64x64 patches of 16."""
    from transformers import SamConfig, SamModel

    cfg = SamConfig(
        vision_config=dict(hidden_size=32, num_hidden_layers=2, num_attention_heads=2, intermediate_size=64, image_size=1024, patch_size=16, output_channels=32, global_attn_indexes=[1], window_size=8, mlp_dim=64, num_pos_feats=16),
        prompt_encoder_config=dict(hidden_size=32, image_size=1024, patch_size=16, mask_input_channels=4),
        mask_decoder_config=dict(hidden_size=32, num_hidden_layers=2, num_attention_heads=2, mlp_dim=64, iou_head_hidden_dim=32),
    )
    _seed()
    SamModel(cfg).save_pretrained(folder)
    save_preprocessor(folder, "sam")
    return folder


def tiny_sam2(folder: Path) -> Path:
    """SAM-2 (Hiera) at the real 1024 input size."""
    from transformers import Sam2Config, Sam2Model

    backbone = dict(
        model_type="sam2_hiera_det_model", hidden_size=8, num_attention_heads=1, image_size=[1024, 1024], blocks_per_stage=[1, 1, 2, 1], embed_dim_per_stage=[8, 16, 32, 64],
        num_attention_heads_per_stage=[1, 1, 1, 1], window_size_per_stage=[8, 4, 14, 7], global_attention_blocks=[3], window_positional_embedding_background_size=[2, 2],
    )
    cfg = Sam2Config(
        vision_config=dict(backbone_config=backbone, backbone_channel_list=[64, 32, 16, 8], backbone_feature_sizes=[[256, 256], [128, 128], [64, 64]], fpn_hidden_size=32),
        prompt_encoder_config=dict(hidden_size=32, image_size=1024, patch_size=16, mask_input_channels=4),
        mask_decoder_config=dict(hidden_size=32, mlp_dim=64, num_attention_heads=2, iou_head_hidden_dim=32),
    )
    _seed()
    Sam2Model(cfg).save_pretrained(folder)
    save_preprocessor(folder, "sam2")
    return folder


def tiny_owlv2(folder: Path) -> Path:
    """OWLv2 at the real 960 input size (60x60 patches of 16); CLIP-style tokenizer padded to 16 tokens."""
    from transformers import Owlv2Config, Owlv2ForObjectDetection

    tok = train_tokenizer(folder, template=("<s>", "</s>"), model_max_length=16)
    cfg = Owlv2Config(
        text_config=dict(hidden_size=32, intermediate_size=64, num_attention_heads=2, num_hidden_layers=2, vocab_size=len(tok), max_position_embeddings=16, pad_token_id=tok.pad_token_id, bos_token_id=tok.bos_token_id, eos_token_id=tok.eos_token_id),
        vision_config=dict(hidden_size=32, intermediate_size=64, num_attention_heads=2, num_hidden_layers=2, image_size=960, patch_size=16),
        projection_dim=32,
    )
    import torch

    _seed()
    model = Owlv2ForObjectDetection(cfg)
    with torch.no_grad():  # small box offsets: boxes near OWLv2's grid prior instead of saturated ones
        model.box_head.dense2.weight.mul_(0.01)
        model.box_head.dense2.bias.zero_()
    model.save_pretrained(folder)
    save_preprocessor(folder, "owlv2")
    return folder


QWEN_SPECIAL = ["<|endoftext|>", "<|im_start|>", "<|im_end|>", "<|vision_start|>", "<|vision_end|>", "<|image_pad|>", "<|video_pad|>", "<|object_ref_start|>", "<|object_ref_end|>", "<|box_start|>", "<|box_end|>"]


def tiny_qwen_vl(folder: Path, kind: str = "qwen2_5_vl") -> Path:
    """A 2-layer Qwen2.5-VL or Qwen3-VL with a trained tokenizer, the real preprocessor config and chat template."""
    tok = train_tokenizer(folder, vocab_size=400, special=("<pad>", "<unk>", "<s>", "</s>", *QWEN_SPECIAL))
    ids = {t: tok.convert_tokens_to_ids(t) for t in QWEN_SPECIAL}
    text = dict(vocab_size=len(tok), bos_token_id=ids["<|endoftext|>"], eos_token_id=ids["<|im_end|>"], hidden_size=32, intermediate_size=64, num_hidden_layers=2, num_attention_heads=2, num_key_value_heads=1, max_position_embeddings=8192, pad_token_id=tok.pad_token_id)
    tokens = dict(image_token_id=ids["<|image_pad|>"], video_token_id=ids["<|video_pad|>"], vision_start_token_id=ids["<|vision_start|>"], vision_end_token_id=ids["<|vision_end|>"])
    if kind == "qwen2_5_vl":
        from transformers import Qwen2_5_VLConfig as Cfg
        from transformers import Qwen2_5_VLForConditionalGeneration as Model

        text["rope_parameters"] = dict(rope_type="default", rope_theta=10000.0, mrope_section=[2, 3, 3])
        vision = dict(depth=2, hidden_size=32, intermediate_size=64, num_heads=2, out_hidden_size=32, patch_size=14, spatial_merge_size=2, temporal_patch_size=2, window_size=112, fullatt_block_indexes=[1])
        template = QWEN2_VL_TEMPLATE
    elif kind == "qwen3_vl":
        from transformers import Qwen3VLConfig as Cfg
        from transformers import Qwen3VLForConditionalGeneration as Model

        text["head_dim"] = 16
        text["rope_parameters"] = dict(rope_type="default", rope_theta=10000.0, mrope_section=[2, 3, 3], mrope_interleaved=True)
        vision = dict(depth=2, hidden_size=32, intermediate_size=64, num_heads=2, out_hidden_size=32, patch_size=16, spatial_merge_size=2, temporal_patch_size=2, num_position_embeddings=64, deepstack_visual_indexes=[1])
        template = QWEN3_VL_TEMPLATE
    else:
        raise ValueError(f"kind must be qwen2_5_vl or qwen3_vl, got {kind!r}")
    cfg = Cfg(text_config=text, vision_config=vision, **tokens)
    cfg.eos_token_id = ids["<|im_end|>"]
    _seed()
    model = Model(cfg)
    model.generation_config.eos_token_id = [ids["<|im_end|>"], ids["<|endoftext|>"]]
    model.generation_config.pad_token_id = ids["<|endoftext|>"]
    model.save_pretrained(folder)
    save_preprocessor(folder, kind)
    (folder / "chat_template.json").write_text(json.dumps({"chat_template": template}))
    return folder


def tiny_grounding_dino(folder: Path) -> Path:
    """Grounding DINO with a BERT-style ([CLS] .. [SEP]) tokenizer and the real 800..1333 resize."""
    from transformers import GroundingDinoConfig, GroundingDinoForObjectDetection

    tok = train_tokenizer(folder, special=("<pad>", "<unk>", "<s>", "</s>", "[CLS]", "[SEP]"), template=("[CLS]", "[SEP]"), cls_token="[CLS]", sep_token="[SEP]")
    cfg = GroundingDinoConfig(
        backbone_config=dict(model_type="swin", embed_dim=16, depths=[1, 1, 1, 1], num_heads=[1, 1, 1, 1], window_size=4, image_size=224, out_features=["stage2", "stage3", "stage4"], out_indices=[2, 3, 4]),
        text_config=dict(model_type="bert", vocab_size=len(tok), hidden_size=32, num_hidden_layers=1, num_attention_heads=2, intermediate_size=64, max_position_embeddings=64, pad_token_id=tok.pad_token_id),
        d_model=32, encoder_layers=1, decoder_layers=2, encoder_ffn_dim=64, decoder_ffn_dim=64, encoder_attention_heads=2, decoder_attention_heads=2,
        num_queries=30, max_text_len=16, num_feature_levels=4, encoder_n_points=2, decoder_n_points=2, use_timm_backbone=False,
    )
    _seed()
    GroundingDinoForObjectDetection(cfg).save_pretrained(folder)
    save_preprocessor(folder, "grounding_dino")
    return folder
