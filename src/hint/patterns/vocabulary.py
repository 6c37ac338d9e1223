"""The manipulation-pattern vocabulary: families, routed labels, views, roles.

Four families (order = progress-vector index)::

    [free_move, pre_contact, transport_contact, dexterous_contact]

On a bimanual robot the wrist-side families are resolved per arm, giving six
routed labels (paper, supplement "Operational Definition")::

    1 free_move          -> global
    2 pre_contact        -> left_wrist
    3 pre_contact        -> right_wrist
    4 dexterous_contact  -> left_wrist  (+ effort)
    5 dexterous_contact  -> right_wrist (+ effort)
    6 transport_contact  -> global

A single-arm robot has one wrist camera, so families map one-to-one to four
labels, kept in the same relative order as the bimanual ids::

    1 free_move -> global, 2 pre_contact -> wrist,
    3 dexterous_contact -> wrist (+ effort), 4 transport_contact -> global
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from hint.types import Family, Pattern, Role, View

FAMILIES: tuple[Family, ...] = tuple(Family)
FREE_MOVE_LABEL = 1  # free_move is label 1 in every vocabulary


class UnknownLabelError(ValueError):
    """A pattern id that the vocabulary does not define."""


@dataclass(frozen=True)
class Vocabulary:
    """An ordered set of routed labels with ids 1..N, plus the camera order."""

    name: str
    patterns: tuple[Pattern, ...]
    views: tuple[View, ...]

    def __post_init__(self) -> None:
        ids = [p.id for p in self.patterns]
        if ids != list(range(1, len(ids) + 1)):
            raise ValueError(f"vocabulary '{self.name}' ids must be 1..N in order, got {ids}")
        if self.patterns[0].family is not Family.FREE_MOVE:
            raise ValueError("label 1 must be free_move (the gate relies on it)")
        for p in self.patterns:
            missing = [v for v in p.views if v not in self.views]
            if missing:
                raise ValueError(f"pattern {p.id} routes to views {missing} not in {self.views}")

    @property
    def num_labels(self) -> int:
        return len(self.patterns)

    @property
    def ids(self) -> tuple[int, ...]:
        return tuple(p.id for p in self.patterns)

    def pattern(self, label: int) -> Pattern:
        label = int(label)
        if not 1 <= label <= self.num_labels:
            raise UnknownLabelError(
                f"unknown pattern label {label}; vocabulary '{self.name}' has ids "
                f"1..{self.num_labels} ({', '.join(f'{p.id}={p.name}' for p in self.patterns)})"
            )
        return self.patterns[label - 1]

    def family(self, label: int) -> Family:
        return self.pattern(label).family

    def routed_views(self, label: int) -> tuple[View, ...]:
        return self.pattern(label).views

    def role(self, label: int) -> Role:
        return self.pattern(label).role

    def uses_effort(self, label: int) -> bool:
        return self.pattern(label).uses_effort

    def is_contact_side(self, label: int) -> bool:
        """Everything except free move (transitions among these are not gated)."""
        return self.family(label) is not Family.FREE_MOVE

    def family_index(self, labels: np.ndarray) -> np.ndarray:
        """Vectorised label -> family index (0..3) for an int array of labels."""
        labels = np.asarray(labels)
        self.validate_labels(labels)
        table = np.array([0] + [int(p.family) for p in self.patterns], dtype=np.int64)
        return table[labels.astype(np.int64)]

    def validate_labels(self, labels: np.ndarray, where: str = "labels") -> None:
        """Raise ``UnknownLabelError`` naming the first offending frame."""
        labels = np.asarray(labels)
        if labels.size == 0:
            return
        if not np.issubdtype(labels.dtype, np.integer):
            not_int = ~np.isfinite(labels) | (labels != np.round(labels))
            if not_int.any():
                bad = int(np.flatnonzero(not_int)[0])
                raise UnknownLabelError(
                    f"{where}: pattern labels must be integers, frame {bad} has {labels.flat[bad]}"
                )
        bad = np.flatnonzero((labels < 1) | (labels > self.num_labels))
        if bad.size:
            i = int(bad[0])
            raise UnknownLabelError(
                f"{where}: frame {i} has unknown pattern label {labels.flat[i]} "
                f"({bad.size} bad frames); vocabulary '{self.name}' uses ids 1..{self.num_labels}"
            )


BIMANUAL = Vocabulary(
    name="bimanual",
    views=(View.GLOBAL, View.LEFT_WRIST, View.RIGHT_WRIST),
    patterns=(
        Pattern(1, "free_move", Family.FREE_MOVE, (View.GLOBAL,)),
        Pattern(2, "pre_contact_left", Family.PRE_CONTACT, (View.LEFT_WRIST,)),
        Pattern(3, "pre_contact_right", Family.PRE_CONTACT, (View.RIGHT_WRIST,)),
        Pattern(4, "dexterous_contact_left", Family.DEXTEROUS_CONTACT, (View.LEFT_WRIST,), True),
        Pattern(5, "dexterous_contact_right", Family.DEXTEROUS_CONTACT, (View.RIGHT_WRIST,), True),
        Pattern(6, "transport_contact", Family.TRANSPORT_CONTACT, (View.GLOBAL,)),
    ),
)

SINGLE_ARM = Vocabulary(
    name="single_arm",
    views=(View.GLOBAL, View.WRIST),
    patterns=(
        Pattern(1, "free_move", Family.FREE_MOVE, (View.GLOBAL,)),
        Pattern(2, "pre_contact", Family.PRE_CONTACT, (View.WRIST,)),
        Pattern(3, "dexterous_contact", Family.DEXTEROUS_CONTACT, (View.WRIST,), True),
        Pattern(4, "transport_contact", Family.TRANSPORT_CONTACT, (View.GLOBAL,)),
    ),
)

VOCABULARIES: dict[str, Vocabulary] = {v.name: v for v in (BIMANUAL, SINGLE_ARM)}


def get_vocabulary(name: str) -> Vocabulary:
    try:
        return VOCABULARIES[name]
    except KeyError:
        raise ValueError(
            f"unknown vocabulary '{name}'; choose one of {sorted(VOCABULARIES)}"
        ) from None


# Module-level shorthands for the default (bimanual) vocabulary.
def family_of(label: int, vocab: Vocabulary = BIMANUAL) -> Family:
    return vocab.family(label)


def routed_views(label: int, vocab: Vocabulary = BIMANUAL) -> tuple[View, ...]:
    return vocab.routed_views(label)


def target_role(label: int, vocab: Vocabulary = BIMANUAL) -> Role:
    return vocab.role(label)
