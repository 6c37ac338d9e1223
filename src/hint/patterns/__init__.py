"""Which & when: pattern vocabulary, labels/progress, router, gate, training, metrics."""

from hint.patterns.gate import TransitionGate
from hint.patterns.online import OnlinePatternRouter, PatternStep
from hint.patterns.router import PatternRouter, RouterConfig, preprocess_images
from hint.patterns.vocabulary import BIMANUAL, SINGLE_ARM, Vocabulary

__all__ = [
    "BIMANUAL",
    "SINGLE_ARM",
    "OnlinePatternRouter",
    "PatternRouter",
    "PatternStep",
    "RouterConfig",
    "TransitionGate",
    "Vocabulary",
    "preprocess_images",
]
