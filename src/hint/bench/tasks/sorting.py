"""Fruit-vegetable sorting: put every item into the receptacle its group maps to.

ID: items from 10 categories, a blue and a red basket behind the items.
OOD: 7 categories never seen in ID; new layouts (receptacles in front or at the
sides); in the ``mixed`` setting plates of other colours replace the baskets.
``easy``: fruits always go to the blue basket, vegetables to the red one.
``mixed``: the instruction sets the group -> receptacle mapping per episode.
"""

from __future__ import annotations

import numpy as np

from hint.bench.entities import basket_entity, item_entity, plate_entity
from hint.bench.scene import Placement
from hint.bench.tasks.base import Subtask, Variant, check_split_setting, sample_positions

FRUITS_ID = ("apple", "banana", "orange", "pear", "grapes")
VEGETABLES_ID = ("carrot", "eggplant", "broccoli", "corn", "cucumber")
FRUITS_OOD = ("peach", "kiwi", "plum", "watermelon")
VEGETABLES_OOD = ("potato", "onion", "radish", "bell_pepper")
PLATE_COLOURS_OOD = ("green", "yellow", "purple", "white", "orange")

TEMPLATES = (
    "Classify fruits and vegetables into the {f} and {v} {r}s, respectively.",
    "Put the fruits {p} the {f} {r} and the vegetables {p} the {v} {r}.",
    "Sort the items: fruits go to the {f} {r}, vegetables go to the {v} {r}.",
    "Place every fruit {into} the {f} {r} and every vegetable {into} the {v} {r}.",
    "Vegetables belong {p} the {v} {r} and fruits {p} the {f} {r}; sort them all.",
)


def _display(category: str) -> str:
    return category.replace("_", " ")


def _instruction_preposition(kind: str) -> str:
    return "in" if kind == "basket" else "on"


class SortingTask:
    name = "sorting"
    settings = ("easy", "mixed")
    plan_order_free = True  # items may be sorted in any order (the score is per item)

    @staticmethod
    def entity_vocabulary() -> list[str]:
        """Every entity name a sorting episode can contain (dataset entity ids index this)."""
        from hint.bench.entities import COLOURS

        items = [*FRUITS_ID, *VEGETABLES_ID, *FRUITS_OOD, *VEGETABLES_OOD]
        return items + [f"{c}_{k}" for k in ("basket", "plate") for c in COLOURS]

    def __init__(self, n_items: int = 4):
        if not 2 <= n_items <= 6:
            raise ValueError(f"sorting: n_items must be between 2 and 6, got {n_items}")
        self.n_items = n_items

    def sample(self, seed: int, split: str = "id", setting: str | None = "easy") -> Variant:
        setting = check_split_setting(self, split, setting)
        rng = np.random.default_rng([seed, 0 if split == "id" else 1, self.settings.index(setting)])
        fruits, vegetables = (
            (FRUITS_ID, VEGETABLES_ID) if split == "id" else (FRUITS_OOD, VEGETABLES_OOD)
        )
        # at least one of each group, the rest drawn from both; no repeated category
        n_f = int(rng.integers(1, self.n_items))
        cats = list(rng.choice(fruits, min(n_f, len(fruits)), replace=False))
        cats += list(
            rng.choice(vegetables, min(self.n_items - len(cats), len(vegetables)), replace=False)
        )
        rng.shuffle(cats)

        if split == "ood" and setting == "mixed":
            kind = "plate"
            colours = tuple(rng.choice(PLATE_COLOURS_OOD, 2, replace=False))
        else:
            kind, colours = "basket", ("blue", "red")
        fruit_colour, veg_colour = colours
        if setting == "mixed" and rng.random() < 0.5:
            fruit_colour, veg_colour = veg_colour, fruit_colour
        make = basket_entity if kind == "basket" else plate_entity
        receptacles = {c: make(f"{c}_{kind}", c) for c in colours}

        # layouts: receptacle slots (x, y) and item regions. Receptacles stay near the
        # centre line: a ViperX reaches ~0.55 m with the gripper pointing down, and
        # either arm must be able to serve either receptacle.
        if split == "id":
            slots = [(0.0, 0.43), (0.0, 0.65)]
            regions = [(-0.27, -0.13, 0.34, 0.72), (0.13, 0.27, 0.34, 0.72)]
        else:
            layout = int(rng.integers(0, 2))
            if layout == 0:  # receptacles on a diagonal, items in the corners
                slots = [(-0.035, 0.41), (0.035, 0.63)]
                regions = [
                    (-0.28, -0.14, 0.33, 0.46),
                    (0.14, 0.28, 0.6, 0.74),
                    (-0.28, -0.14, 0.6, 0.74),
                    (0.14, 0.28, 0.33, 0.46),
                ]
            else:  # receptacles further apart, items close to the centre line
                slots = [(0.0, 0.38), (0.0, 0.66)]
                regions = [(-0.2, -0.1, 0.42, 0.62), (0.1, 0.2, 0.42, 0.62)]
        order = rng.permutation(2)
        placements = [
            Placement(receptacles[c], (slots[i][0], slots[i][1], 0.0))
            for c, i in zip(colours, order, strict=True)
        ]
        xy = sample_positions(
            rng, len(cats), regions, min_dist=0.085, avoid=slots, avoid_dist=0.115
        )
        items = []
        for cat, p in zip(cats, xy, strict=True):
            is_fruit = cat in fruits
            ent = item_entity(f"{cat}", cat, is_fruit)
            items.append(ent)
            placements.append(
                Placement(ent, (p[0], p[1], 0.002), float(rng.uniform(-np.pi, np.pi)))
            )

        template = TEMPLATES[int(rng.integers(len(TEMPLATES)))]
        prep = _instruction_preposition(kind)
        instruction = template.format(
            f=fruit_colour, v=veg_colour, r=kind, p=prep, into="into" if prep == "in" else "onto"
        )
        target_of = {
            "fruit": receptacles[fruit_colour].name,
            "vegetable": receptacles[veg_colour].name,
        }

        # reference plan: each arm clears its own side, front-most (smallest y) first, arms
        # alternate. Ordering by y, not by distance to the arm's base (|x|), is what a
        # policy can see: a side's region is 14 cm wide but 38 cm deep, so two items on one
        # side differ by a median 16 cm in y and only 4 cm in |x| (under 2 cm in a quarter
        # of the ID scenes); a policy that cannot tell which comes first hovers between
        # the two (docs/bench.md)
        pos = {p.entity.name: p.pos for p in placements}
        sides = {"left": [], "right": []}
        for ent in items:
            sides["left" if pos[ent.name][0] < 0 else "right"].append(ent)
        for s in sides.values():
            s.sort(key=lambda e: pos[e.name][1])
        sequence = []
        while sides["left"] or sides["right"]:
            for s in ("left", "right"):
                if sides[s]:
                    sequence.append((s, sides[s].pop(0)))
        # items sharing a receptacle are released at different spots so none lands on another
        spots = [(-1, -1), (1, 1), (-1, 1), (1, -1), (0, 0)]
        used = {name: 0 for name in target_of.values()}
        spread = 0.026 if kind == "basket" else 0.032
        plan = []
        for i, (side, ent) in enumerate(sequence):
            goal = target_of[ent.attrs["group"]]
            sx, sy = spots[used[goal] % len(spots)]
            used[goal] += 1
            goal_colour = fruit_colour if ent.attrs["group"] == "fruit" else veg_colour
            prep = _instruction_preposition(kind)
            plan.append(
                Subtask(
                    index=i,
                    object=ent.name,
                    goal=goal,
                    arm=side,
                    instruction=f"put the {_display(ent.attrs['category'])} {prep} the {goal_colour} {kind}",
                    goal_offset=(sx * spread, sy * spread, 0.0),
                )
            )
        return Variant(
            task=self.name,
            split=split,
            setting=setting,
            seed=seed,
            placements=tuple(placements),
            instruction=instruction,
            plan=tuple(plan),
            details={
                "mapping": {"fruit": fruit_colour, "vegetable": veg_colour},
                "receptacle": kind,
            },
        )
