"""GroundingDinoGrounder on a tiny random GroundingDinoForObjectDetection (local BERT vocab)."""

import numpy as np
import pytest
import torch
from tiny_models import tiny_grounding_dino

from hint.semantics.grounder import (
    GrounderUnavailable,
    GroundingDinoConfig,
    GroundingDinoGrounder,
    dino_prompt,
)
from hint.semantics.plan import TaskFamily
from hint.types import Commitment, Role, View

IMG = np.random.default_rng(0).integers(0, 255, (60, 80, 3), dtype=np.uint8)
GOAL = Commitment("put the apple in the blue basket", "Blue Basket", Role.GOAL, 0)


@pytest.fixture(scope="module")
def dino(tmp_path_factory):
    torch.manual_seed(0)
    return tiny_grounding_dino(tmp_path_factory.mktemp("bert"))


def test_prompt_and_tokens(dino):
    _, processor = dino
    assert dino_prompt("Blue Basket") == "blue basket."
    batch = processor(images=IMG, text=dino_prompt("Blue Basket"), return_tensors="pt")
    ids = batch["input_ids"][0].tolist()
    tokens = processor.tokenizer.convert_ids_to_tokens(ids)
    assert tokens == ["[CLS]", "blue", "basket", ".", "[SEP]"]


def test_detections_are_pixel_boxes_best_first(dino):
    g = GroundingDinoGrounder(*dino, GroundingDinoConfig(box_threshold=0.0, text_threshold=0.0))
    found = g.detect(IMG, "blue basket")
    assert found, "threshold 0 keeps every query"
    scores = [s for _, s in found]
    assert scores == sorted(scores, reverse=True)
    for box, _ in found:
        assert 0 <= box.x1 < box.x2 <= 80 and 0 <= box.y1 < box.y2 <= 60
    best = g.ground(IMG, View.GLOBAL, GOAL)
    assert best.box == found[0][0] and best.confidence == pytest.approx(scores[0])


def test_box_threshold_filters(dino):
    top = GroundingDinoGrounder(*dino, GroundingDinoConfig(0.0, 0.0)).detect(IMG, "blue basket")
    best = top[0][1]
    strict = GroundingDinoGrounder(*dino, GroundingDinoConfig(box_threshold=best))
    assert strict.ground(IMG, View.GLOBAL, GOAL) is None  # kept only when score > threshold
    below = GroundingDinoGrounder(*dino, GroundingDinoConfig(box_threshold=best - 1e-6))
    assert below.ground(IMG, View.GLOBAL, GOAL).box == top[0][0]


def test_task_thresholds_and_missing_weights():
    assert GroundingDinoConfig.for_task(TaskFamily.SORTING).box_threshold == 0.22
    assert GroundingDinoConfig.for_task(TaskFamily.SORTING).text_threshold == 0.18
    assert GroundingDinoConfig.for_task(TaskFamily.SPELLING).box_threshold == 0.25
    with pytest.raises(GrounderUnavailable, match=r"GroundingDinoGrounder.*grounding-dino-tiny"):
        GroundingDinoGrounder.from_pretrained("/nonexistent/dino")
