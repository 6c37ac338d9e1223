"""Peg-in-hole insertion, two stages.

1. Pick the base block named by colour (ID) or by its relation to another block
   (OOD: left/right of, above/below = further/nearer in the overhead view) and
   seat it in the fixture with its white mark against the fixture's mark.
2. Pick the peg whose cross-section matches the block's hole (circular,
   rectangular, l-shaped; 1.2 mm clearance per side) and insert it: the last
   part is a slow, closed-loop dexterous-contact phase.

ID: red/blue/green blocks with fixed colour -> shape pairs, blocks in a row.
OOD: unseen colours with new colour -> shape pairs, blocks in a column,
relational instructions. Credit 0.5 for the right block seated with the wrong
orientation.
Settings: ``standard`` (each split's own layout) and ``both_layouts`` (the split's
colours, shapes and instructions; the layout drawn per scene from the ID or the OOD
one), which lets a policy trained from few demonstrations see the whole workspace while
the unseen colours and relational instructions stay out of its training data.
"""

from __future__ import annotations

import numpy as np

from hint.bench.entities import PEG_SHAPES, fixture_entity, holed_block_entity, peg_entity
from hint.bench.scene import Placement
from hint.bench.tasks.base import Subtask, Variant, check_split_setting, uses_ood_layout

COLOURS_ID = ("red", "blue", "green")
# A row's middle block (x within +-1 cm of the centre line) goes to the left arm. By the
# sign of x, its arm was decided by a jitter of a pixel or two in the overhead view: in a
# third of the scenes the demonstrations took it with either arm at random, and policies
# trained on them froze over it, between the two (docs/bench.md)
MIDDLE_BLOCK_X = 0.06
SHAPE_OF_ID = {"red": "circular", "blue": "rectangular", "green": "l_shaped"}
COLOURS_OOD = ("yellow", "purple", "orange")
SHAPE_WORDS = {"circular": "circular", "rectangular": "rectangular", "l_shaped": "L-shaped"}

TEMPLATES = (
    "Place {desc} into the fixture and insert the peg that fits its hole.",
    "Put {desc} in the holder, then insert the matching peg.",
    "Seat {desc} in the fixture; then pick the peg with the matching shape and insert it.",
    "First seat {desc} in the fixture, then insert the peg whose shape matches its hole.",
)
SEAT_RELEASE_DZ = 0.003  # block base 3 mm above the pocket floor when let go
INSERT_DEPTH = 0.018  # peg base below the block top when let go (hole is 20 mm deep)


class PegInsertionTask:
    name = "peg"
    settings = ("standard", "both_layouts")

    @staticmethod
    def entity_vocabulary() -> list[str]:
        blocks = [f"{c}_block" for c in (*COLOURS_ID, *COLOURS_OOD)]
        return [*blocks, *(f"{s}_peg" for s in PEG_SHAPES), "fixture"]

    def sample(self, seed: int, split: str = "id", setting: str | None = None) -> Variant:
        setting = check_split_setting(self, split, setting)
        rng = np.random.default_rng([seed, 0 if split == "id" else 1, 11])
        if split == "id":
            colours = list(COLOURS_ID)
            shape_of = dict(SHAPE_OF_ID)
        else:
            colours = list(COLOURS_OOD)
            shapes = list(rng.permutation(PEG_SHAPES))
            shape_of = dict(zip(colours, shapes, strict=True))
        order = list(rng.permutation(colours))
        jitter = lambda: rng.uniform(-0.01, 0.01)  # noqa: E731
        fixture_behind = uses_ood_layout(split, setting, seed, 11)
        if not fixture_behind:  # fixture in front, blocks in a row behind it, pegs on the sides
            fixture_xy = (0.0, 0.40)
            column = False
            block_xy = [(-0.12 + 0.12 * i + jitter(), 0.64 + jitter()) for i in range(3)]
            peg_side = 1.0 if rng.random() < 0.5 else -1.0
            peg_xy = [(-0.17, 0.38), (0.17, 0.38), (0.18 * peg_side, 0.52)]
        else:  # fixture behind; blocks in a row in front or in a column on one side
            fixture_xy = (0.0, 0.64)
            column = rng.random() < 0.5
            side = 1.0 if rng.random() < 0.5 else -1.0
            if column:
                block_xy = [(0.19 * side + jitter(), 0.36 + 0.12 * i + jitter()) for i in range(3)]
                peg_xy = [(-0.17 * side, 0.37), (-0.17 * side, 0.51), (-0.07 * side, 0.44)]
            else:
                block_xy = [(-0.12 + 0.12 * i + jitter(), 0.38 + jitter()) for i in range(3)]
                peg_xy = [(-0.17, 0.55), (0.17, 0.55), (0.2 * side, 0.45)]
        blocks = {c: holed_block_entity(f"{c}_block", c, shape_of[c]) for c in colours}
        placements = [Placement(fixture_entity(), (*fixture_xy, 0.0))]
        for c, (x, y) in zip(order, block_xy, strict=True):
            placements.append(Placement(blocks[c], (x, y, 0.002), float(rng.uniform(-0.5, 0.5))))
        pegs = [peg_entity(f"{s}_peg", s) for s in rng.permutation(PEG_SHAPES)]
        for peg, (x, y) in zip(pegs, peg_xy, strict=True):
            placements.append(Placement(peg, (x, y, 0.002), float(rng.uniform(-0.6, 0.6))))

        if split == "id":
            target = str(rng.choice(colours))
            desc = f"the {target} block"
            relation = None
        else:  # relational: the neighbour of a reference block in the row/column
            i = int(rng.integers(0, 3))
            j = i + (1 if i == 0 else -1 if i == 2 else int(rng.choice([-1, 1])))
            target, ref = order[i], order[j]
            if column:  # index grows with y: further away = higher in the overhead view
                relation = "below" if i < j else "above"
            else:  # index grows with x
                relation = "to the left of" if i < j else "to the right of"
            desc = f"the block {relation} the {ref} block"
        shape = shape_of[target]
        pos = {p.entity.name: p.pos for p in placements}
        block_name, peg_name = blocks[target].name, f"{shape}_peg"
        plan = (
            Subtask(
                index=0,
                object=block_name,
                goal="fixture",
                arm="left" if pos[block_name][0] <= MIDDLE_BLOCK_X else "right",
                instruction=f"put {desc} in the fixture",
                goal_yaw=0.0,
                release_dz=SEAT_RELEASE_DZ,
            ),
            Subtask(
                index=1,
                object=peg_name,
                goal=block_name,
                arm="left" if pos[peg_name][0] <= 0 else "right",
                instruction=f"insert the {SHAPE_WORDS[shape]} peg into the {target} block",
                dexterous=True,
                goal_yaw=None if shape == "circular" else 0.0,
                yaw_symmetry=np.pi if shape == "rectangular" else 2 * np.pi,
                release_dz=-INSERT_DEPTH,
            ),
        )
        instruction = TEMPLATES[int(rng.integers(len(TEMPLATES)))].format(desc=desc)
        return Variant(
            task=self.name,
            split=split,
            setting=setting,
            seed=seed,
            placements=tuple(placements),
            instruction=instruction,
            plan=plan,
            details={
                "target": target,
                "shape": shape,
                "relation": relation,
                "shapes": shape_of,
                "layout": "ood" if fixture_behind else "id",
            },
        )
