"""Pattern labels per frame, segments, and the generated progress targets.

A segment is a maximal run of one label over frames ``start..end`` (inclusive).
Progress inside it is generated, never annotated (paper, supplement eq. S2)::

    phi_t = (t - s) / max(e - s, 1)         s <= t <= e

so a one-frame segment gets 0 and longer ones go 0 -> 1.
"""

from __future__ import annotations

from collections.abc import Iterable, Sequence
from dataclasses import dataclass

import numpy as np

from hint.patterns.vocabulary import BIMANUAL, FAMILIES, Vocabulary


class LabelError(ValueError):
    """Malformed labels or segments (the message says which frame or segment)."""


@dataclass(frozen=True)
class Segment:
    """Frames ``start..end`` inclusive carry pattern ``label``."""

    start: int
    end: int
    label: int

    def __post_init__(self) -> None:
        if self.start < 0 or self.end < self.start:
            raise LabelError(f"segment needs 0 <= start <= end, got {self.start}..{self.end}")

    @property
    def length(self) -> int:
        return self.end - self.start + 1

    def to_json(self) -> list[int]:
        return [self.start, self.end, self.label]

    @classmethod
    def from_json(cls, item: Sequence[int]) -> Segment:
        if len(item) != 3:
            raise LabelError(f"a segment is [start, end, label], got {item!r}")
        return cls(int(item[0]), int(item[1]), int(item[2]))


def validate_episode_labels(
    labels: np.ndarray, vocab: Vocabulary = BIMANUAL, where: str = "episode"
) -> np.ndarray:
    """Check one episode's per-frame labels; return them as int64."""
    labels = np.asarray(labels)
    if labels.ndim != 1:
        raise LabelError(f"{where}: labels must be 1-D (one per frame), got shape {labels.shape}")
    if labels.size == 0:
        raise LabelError(f"{where}: episode has no frames; drop it or record at least one frame")
    vocab.validate_labels(labels, where=where)
    return labels.astype(np.int64)


def labels_to_segments(labels: np.ndarray, vocab: Vocabulary = BIMANUAL) -> list[Segment]:
    """Maximal constant-label runs of one episode."""
    labels = validate_episode_labels(labels, vocab)
    change = np.flatnonzero(np.diff(labels)) + 1
    starts = np.concatenate([[0], change])
    ends = np.concatenate([change - 1, [labels.size - 1]])
    return [Segment(int(s), int(e), int(labels[s])) for s, e in zip(starts, ends, strict=True)]


def segments_to_labels(
    segments: Iterable[Segment], length: int | None = None, vocab: Vocabulary = BIMANUAL
) -> np.ndarray:
    """Per-frame labels from segments that tile ``0..length-1`` exactly."""
    segments = sorted(segments, key=lambda s: s.start)
    if not segments:
        raise LabelError("no segments given; an episode needs at least one")
    expected_start = 0
    for seg in segments:
        if seg.start != expected_start:
            kind = "gap" if seg.start > expected_start else "overlap"
            raise LabelError(
                f"segments must tile the episode: {kind} at frame {expected_start} "
                f"(next segment starts at {seg.start})"
            )
        vocab.pattern(seg.label)  # raises UnknownLabelError with the vocabulary listed
        expected_start = seg.end + 1
    if length is not None and expected_start != length:
        raise LabelError(f"segments cover {expected_start} frames but the episode has {length}")
    out = np.empty(expected_start, dtype=np.int64)
    for seg in segments:
        out[seg.start : seg.end + 1] = seg.label
    return out


def progress(labels: np.ndarray, vocab: Vocabulary = BIMANUAL) -> np.ndarray:
    """phi_t for every frame of one episode, float32 in [0, 1]."""
    out = np.zeros(len(labels), dtype=np.float32)
    for seg in labels_to_segments(labels, vocab):
        t = np.arange(seg.length, dtype=np.float32)
        out[seg.start : seg.end + 1] = t / max(seg.length - 1, 1)
    return out


def progress_targets(
    labels: np.ndarray, vocab: Vocabulary = BIMANUAL
) -> tuple[np.ndarray, np.ndarray]:
    """Per-family progress targets and their mask, both (T, 4).

    Two heads are supervised at each frame (the "weighted MSE" of the paper
    masks the rest): the active family's head with phi_t, and the head of
    the family of the segment just left with 1.0 (that pattern is complete).
    These are exactly the two values the transition gate reads at a
    boundary: ``progress[family(current)] > hi`` for the pattern being left
    and ``progress[family(candidate)] < lo`` for the one being entered. A
    mid-segment flicker still sees the current family's head at its true
    phi, so the gate keeps rejecting it.
    """
    phi = progress(labels, vocab)
    fam = vocab.family_index(labels)
    targets = np.zeros((len(labels), len(FAMILIES)), dtype=np.float32)
    mask = np.zeros((len(labels), len(FAMILIES)), dtype=bool)
    segs = labels_to_segments(labels, vocab)
    for prev, seg in zip([None, *segs[:-1]], segs, strict=True):
        if prev is None:
            continue
        done = int(vocab.family(prev.label))
        if done != int(vocab.family(seg.label)):
            targets[seg.start : seg.end + 1, done] = 1.0
            mask[seg.start : seg.end + 1, done] = True
    rows = np.arange(len(labels))
    targets[rows, fam] = phi
    mask[rows, fam] = True
    return targets, mask


def boundaries(labels: np.ndarray) -> list[tuple[int, int, int]]:
    """(frame, from_label, to_label) for every label change; frame is the first new one."""
    labels = np.asarray(labels)
    idx = np.flatnonzero(np.diff(labels)) + 1
    return [(int(t), int(labels[t - 1]), int(labels[t])) for t in idx]
