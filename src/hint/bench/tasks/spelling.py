"""Word spelling: put letter blocks into ordered slots to spell a word.

Blocks carry their letter on the top face (a Pillow-drawn texture). The word's
letters are mixed with distractor letters. ID: words from ``WORDS_ID`` over
``LETTERS_ID`` in ``COLOURS_ID``, slots in front of the robot. OOD: unseen
words, letters and block colours, slots at the back.
Settings: ``standard`` (each split's own layout) and ``both_layouts`` (the split's
words, letters and colours; the layout drawn per scene from the ID or the OOD one),
which lets a policy trained from few demonstrations see the whole workspace while
the unseen words, letters and colours stay out of its training data.
Credit (paper): 1 for the right letter face-up in the right slot, 0.5 for the
right letter face-down or in a wrong slot.
"""

from __future__ import annotations

import numpy as np

from hint.bench.entities import letter_block_entity, slot_entity
from hint.bench.scene import Placement
from hint.bench.tasks.base import (
    Subtask,
    Variant,
    check_split_setting,
    sample_positions,
    uses_ood_layout,
)

LETTERS_ID = tuple("ACDGMNOPSTU")
LETTERS_OOD = tuple("BEFHKLRWY")
WORDS_ID = ("CAT", "DOG", "SUN", "MAP", "TOP", "CUP", "PAN", "DOT", "MUD", "NAP", "GUM", "COD")
WORDS_OOD = ("KEY", "WEB", "ELF", "FLY", "BYE", "HER", "FEW", "ELK")
COLOURS_ID = ("yellow", "cyan", "orange")
COLOURS_OOD = ("pink", "green", "purple", "white")
N_DISTRACTORS = 2

TEMPLATES = (
    "Spell the word {w} in the slots from left to right.",
    "Use the letter blocks to spell {w}, left to right.",
    "Put the letters {letters} into the slots in that order to write {w}.",
    "Arrange the blocks so that the slots read {w} from left to right.",
    "Write {w} with the letter blocks, one letter per slot, starting on the left.",
)


class SpellingTask:
    name = "spelling"
    settings = ("standard", "both_layouts")

    @staticmethod
    def entity_vocabulary() -> list[str]:
        letters = [f"block_{c}" for c in (*LETTERS_ID, *LETTERS_OOD)]
        return letters + [f"slot_{i}" for i in range(6)]

    def sample(self, seed: int, split: str = "id", setting: str | None = None) -> Variant:
        setting = check_split_setting(self, split, setting)
        rng = np.random.default_rng([seed, 0 if split == "id" else 1, 7])
        words, letters, colours = (
            (WORDS_ID, LETTERS_ID, COLOURS_ID)
            if split == "id"
            else (WORDS_OOD, LETTERS_OOD, COLOURS_OOD)
        )
        back = uses_ood_layout(split, setting, seed, 7)  # slots at the back, blocks nearer
        word = str(rng.choice(words))
        others = [c for c in letters if c not in word]
        distractors = list(rng.choice(others, N_DISTRACTORS, replace=False))
        n = len(word)
        spacing = 0.075
        slot_y = 0.69 if back else 0.38
        slots = [((i - (n - 1) / 2) * spacing, slot_y) for i in range(n)]
        placements = [
            Placement(slot_entity(f"slot_{i}", i), (x, y, 0.0)) for i, (x, y) in enumerate(slots)
        ]
        block_y = (0.33, 0.58) if back else (0.47, 0.74)
        regions = [(-0.27, -0.12, *block_y), (0.12, 0.27, *block_y)]
        chars = list(word) + distractors
        order = rng.permutation(len(chars))
        xy = sample_positions(
            rng, len(chars), regions, min_dist=0.075, avoid=slots, avoid_dist=0.08
        )
        blocks = {}
        for k, j in enumerate(order):
            c = chars[j]
            ent = letter_block_entity(f"block_{c}", c, str(rng.choice(colours)))
            blocks[c] = ent
            p = xy[k]
            placements.append(Placement(ent, (p[0], p[1], 0.002), float(rng.uniform(-0.6, 0.6))))
        pos = {p.entity.name: p.pos for p in placements}
        plan = tuple(
            Subtask(
                index=i,
                object=blocks[c].name,
                goal=f"slot_{i}",
                arm="left" if pos[blocks[c].name][0] < 0 else "right",
                instruction=f"put the {c} block in slot {i + 1}",
            )
            for i, c in enumerate(word)
        )
        template = TEMPLATES[int(rng.integers(len(TEMPLATES)))]
        instruction = template.format(w=word, letters=", ".join(word))
        return Variant(
            task=self.name,
            split=split,
            setting=setting,
            seed=seed,
            placements=tuple(placements),
            instruction=instruction,
            plan=plan,
            details={"word": word, "distractors": distractors, "layout": "ood" if back else "id"},
        )
