"""TransformersVLM on a tiny random Qwen3VLForConditionalGeneration with a local tokenizer."""

import numpy as np
import pytest
import torch
from tiny_models import tiny_qwen3_vl

from hint.semantics.grounder import GroundingError, QwenGrounder
from hint.semantics.parse import ParseError, parse_bbox_2d
from hint.semantics.vlm import TransformersVLM, VLMUnavailable
from hint.types import Commitment, Role, View

IMG = np.random.default_rng(0).integers(0, 255, (48, 64, 3), dtype=np.uint8)


@pytest.fixture(scope="module")
def vlm():
    torch.manual_seed(0)
    return TransformersVLM(*tiny_qwen3_vl())


def test_generates_end_to_end_with_an_image(vlm):
    calls = []
    real_generate = vlm.model.generate

    def spy(**kwargs):
        calls.append(kwargs)
        return real_generate(**kwargs)

    vlm.model.generate = spy
    try:
        text = vlm.generate("Locate 'apple'.", [IMG], max_new_tokens=6)
    finally:
        vlm.model.generate = real_generate
    assert isinstance(text, str)
    (kwargs,) = calls
    ids = kwargs["input_ids"][0].tolist()
    image_pad = vlm.processor.tokenizer.convert_tokens_to_ids("<|image_pad|>")
    # 64x64 after resizing: 4x4 patches of 16 px, merged 2x2 -> 4 image tokens
    assert ids.count(image_pad) == 4
    assert kwargs["pixel_values"].shape[0] == 16 and kwargs["max_new_tokens"] == 6
    # greedy decoding is deterministic; the budget bounds the reply
    again = vlm.generate("Locate 'apple'.", [IMG], max_new_tokens=6)
    assert again == text
    assert len(vlm.processor.tokenizer(text)["input_ids"]) <= 6 + 2


def test_text_only_and_schema_prompt(vlm):
    msgs = vlm.messages("spell it", 0, {"type": "string"})
    assert msgs[0]["content"] == [
        {
            "type": "text",
            "text": 'spell it\nAnswer with JSON matching this schema: {"type": "string"}',
        }
    ]
    assert isinstance(vlm.generate("spell it", [], max_new_tokens=3), str)


def test_qwen_grounder_runs_on_the_in_process_model(vlm):
    g = QwenGrounder(vlm)
    c = Commitment("pick up the apple", "apple", Role.OBJECT, 0)
    text = vlm.generate(QwenGrounder.prompt(c.target), [IMG], g.config.max_new_tokens)
    # random weights rarely emit a box list; either way the grounder agrees with the parser
    try:
        boxes = parse_bbox_2d(text, 64, 48)
    except ParseError:
        with pytest.raises(GroundingError, match="unreadable"):
            g.ground(IMG, View.GLOBAL, c)
    else:
        found = g.ground(IMG, View.GLOBAL, c)
        assert (found is None) == (not boxes)


def test_bad_image_and_missing_weights(vlm):
    with pytest.raises(ValueError, match="uint8 HxWx3"):
        vlm.generate("x", [IMG.astype(np.float32)])
    with pytest.raises(VLMUnavailable, match=r"TransformersVLM.*Qwen3-VL.*OpenAIVLM"):
        TransformersVLM.from_pretrained("/nonexistent/qwen")
