"""The ordered plan P = [sigma_r], the execution context C_k = (P, H_k, r_k), and
the output schemas of the three task families (paper supplement).

A subtask sigma_r names the entity to acquire (``obj``) and where it goes
(``goal``); the Task Manager turns it into a commitment for the current role:
``pick up the <obj>`` / target ``<obj>`` while acquiring, ``put the <obj> in
the <goal>`` / target ``<goal>`` in contact phases.

Plan builders are pure functions of already-resolved facts (object names and
categories, the word, the peg selection), so a VLM, the offline grammar planner
or a test can produce the same plan.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field, replace
from enum import StrEnum
from typing import Any

from hint.semantics.parse import validate
from hint.types import Family, Role


class TaskFamily(StrEnum):
    SORTING = "sorting"
    SPELLING = "spelling"
    PEG = "peg"
    PICK_PLACE = "pick_place"  # generic ordered pick-and-place


def pattern_families(family: TaskFamily) -> frozenset[Family]:
    """The manipulation-pattern families a task of this family passes through: every task
    moves, approaches and carries; only peg's insertion is dexterous contact (the
    generic pick-and-place might be anything, so it keeps every family)."""
    if family in (TaskFamily.SORTING, TaskFamily.SPELLING):
        return frozenset((Family.FREE_MOVE, Family.PRE_CONTACT, Family.TRANSPORT_CONTACT))
    return frozenset(Family)


@dataclass(frozen=True)
class Subtask:
    """sigma_r: the entity, its goal, and how to say it."""

    obj: str  # phrase of the entity to acquire, e.g. "apple"
    goal: str  # phrase of where it goes, e.g. "blue basket"
    relation: str = "in"  # "put the <obj> <relation> the <goal>"
    attributes: Mapping[str, str] = field(default_factory=dict)  # e.g. {"category": "fruit"}

    def __post_init__(self) -> None:
        if not self.obj.strip() or not self.goal.strip():
            raise ValueError(f"subtask needs an object and a goal, got {self.obj!r}/{self.goal!r}")

    def instruction(self, role: Role) -> str:
        if role is Role.OBJECT:
            return f"pick up the {self.obj}"
        return f"put the {self.obj} {self.relation} the {self.goal}"

    def target(self, role: Role) -> str:
        return self.obj if role is Role.OBJECT else self.goal


def subtask_prompt(sub: Subtask) -> str:
    """The fine-grained prompt a policy reads for ``sub`` (``--prompt subtask``): the whole
    subtask, in both of its phases, so that one text covers the reach and the carry."""
    return sub.instruction(Role.GOAL)


def policy_prompt(sub: Subtask, role: Role, kind: str) -> str:
    """The text a policy trained with ``--prompt kind`` reads while ``role`` of ``sub`` is
    active: the whole subtask ("subtask") or the role's own instruction ("phase": "pick up
    the apple" until it is held, then "put the apple in the blue basket")."""
    if kind == "subtask":
        return subtask_prompt(sub)
    if kind == "phase":
        return sub.instruction(role)
    raise ValueError(f"no plan prompt of kind {kind!r} (subtask or phase)")


@dataclass(frozen=True)
class Plan:
    """P = [sigma_r], in execution order, with the facts it was built from."""

    family: TaskFamily
    instruction: str  # the human's overall instruction l
    subtasks: tuple[Subtask, ...]
    facts: Mapping[str, Any] = field(default_factory=dict)  # schema payloads behind the plan

    def __post_init__(self) -> None:
        if not self.subtasks:
            raise ValueError(f"a {self.family} plan needs at least one subtask")

    def __len__(self) -> int:
        return len(self.subtasks)


@dataclass(frozen=True)
class ExecutionContext:
    """C_k = (P, H_k, r_k): the plan, completed subtask indices, the active index."""

    plan: Plan
    completed: tuple[int, ...] = ()
    active: int = 0

    @property
    def done(self) -> bool:
        return self.active >= len(self.plan)

    @property
    def subtask(self) -> Subtask:
        if self.done:
            raise IndexError(f"all {len(self.plan)} subtasks are complete")
        return self.plan.subtasks[self.active]

    def complete_active(self) -> ExecutionContext:
        """H_k gains r_k; r_k moves to the next subtask."""
        if self.done:
            return self
        return self.complete(self.active)

    def complete(self, index: int) -> ExecutionContext:
        """H_k gains ``index`` (the active subtask or a later one done out of order); r_k
        becomes the first subtask not yet complete."""
        if index in self.completed or not 0 <= index < len(self.plan):
            return self
        done = replace(self, completed=(*self.completed, index))
        return replace(done, active=next(iter(done.pending), len(self.plan)))

    def reopen(self, index: int) -> ExecutionContext:
        """H_k loses ``index`` (a completion that a later look refuted); r_k becomes the
        first subtask not complete, which may be ``index`` again."""
        if index not in self.completed:
            return self
        kept = replace(self, completed=tuple(i for i in self.completed if i != index))
        return replace(kept, active=kept.pending[0])

    @property
    def pending(self) -> tuple[int, ...]:
        return tuple(i for i in range(len(self.plan)) if i not in self.completed)


@dataclass(frozen=True)
class BlockFacts:
    """A peg-task block as the scene reports it (global-view pixels, y down)."""

    position: tuple[float, float]
    holes: tuple[str, ...] = ()  # hole shapes, top to bottom


@dataclass(frozen=True)
class SceneFacts:
    """What a planner may know about the scene besides the images.

    ``items``: names of the movable entities (sorting inventory, e.g. from a
    detector or the simulator); ``blocks``: colour -> facts (peg task);
    ``pegs``: peg shape -> colour.
    """

    items: tuple[str, ...] = ()
    blocks: Mapping[str, BlockFacts] = field(default_factory=dict)
    pegs: Mapping[str, str] = field(default_factory=dict)

    @classmethod
    def coerce(cls, scene: SceneFacts | Sequence[str] | None) -> SceneFacts:
        if scene is None:
            return cls()
        if isinstance(scene, SceneFacts):
            return scene
        if isinstance(scene, str):
            raise TypeError("scene must be SceneFacts or a sequence of item names, not a str")
        return cls(items=tuple(scene))


class PlanError(ValueError):
    """The instruction (or the planner's output) does not give a valid plan."""


# ---------------------------------------------------------------- schemas (supplement)

CATEGORIES = ("fruit", "vegetable")
PEG_SHAPES = ("l shaped", "circular", "rectangular")

SORTING_OBJECT_SCHEMA: dict[str, Any] = {
    "type": "object",
    "properties": {
        "label": {"type": "string", "minLength": 1},
        "category": {"type": "string", "enum": list(CATEGORIES)},
    },
    "required": ["label", "category"],
    "additionalProperties": False,
}
# the scene inventory: one supplement object record per item
SORTING_INVENTORY_SCHEMA: dict[str, Any] = {
    "type": "object",
    "properties": {"objects": {"type": "array", "items": SORTING_OBJECT_SCHEMA, "minItems": 1}},
    "required": ["objects"],
    "additionalProperties": False,
}
# which receptacle each category goes to, read from the instruction
SORTING_RULES_SCHEMA: dict[str, Any] = {
    "type": "object",
    "properties": {c: {"type": "string", "minLength": 1} for c in CATEGORIES},
    "required": list(CATEGORIES),
    "additionalProperties": False,
}
SPELLING_WORD_SCHEMA: dict[str, Any] = {"type": "string", "pattern": "[a-z]+"}
PEG_PLAN_SCHEMA: dict[str, Any] = {
    "type": "object",
    "properties": {
        "selected_block_color": {"type": "string", "minLength": 1},
        "selected_block_holes_top_to_bottom": {
            "type": "array",
            "items": {"type": "string", "enum": list(PEG_SHAPES)},
            "minItems": 1,
        },
        "selected_peg_color": {"type": "string", "minLength": 1},
        "selected_peg_shape": {"type": "string", "enum": list(PEG_SHAPES)},
        "instruction": {"type": "string", "minLength": 1},
    },
    "required": [
        "selected_block_color",
        "selected_block_holes_top_to_bottom",
        "selected_peg_color",
        "selected_peg_shape",
        "instruction",
    ],
    "additionalProperties": False,
}
PICK_PLACE_SCHEMA: dict[str, Any] = {
    "type": "object",
    "properties": {
        "steps": {
            "type": "array",
            "items": {
                "type": "object",
                "properties": {
                    "object": {"type": "string", "minLength": 1},
                    "goal": {"type": "string", "minLength": 1},
                },
                "required": ["object", "goal"],
                "additionalProperties": False,
            },
            "minItems": 1,
        }
    },
    "required": ["steps"],
    "additionalProperties": False,
}


# ---------------------------------------------------------------- phrases and builders


@dataclass(frozen=True)
class PhraseTemplates:
    """How entities are named for the grounder (direct templates, supplement)."""

    letter: str = "letter {letter} block"
    letter_goal: str = "slot {position}"  # 1-based position in the word
    block: str = "{color} block"
    block_goal: str = "block slot"
    peg: str = "{color} {shape} peg"
    peg_goal: str = "{shape} hole of the {color} block"


DEFAULT_PHRASES = PhraseTemplates()


def sorting_plan(
    instruction: str,
    objects: Sequence[Mapping[str, str]],
    goals: Mapping[str, str],
) -> Plan:
    """One subtask per object in the given order, goal = the receptacle of its category.

    ``objects`` are supplement records ``{"label", "category"}``; ``goals`` maps each
    category to a receptacle phrase, e.g. ``{"fruit": "blue basket", ...}``.
    """
    subtasks = []
    for rec in objects:
        validate(rec, SORTING_OBJECT_SCHEMA)
        if rec["category"] not in goals:
            raise ValueError(f"no receptacle for category {rec['category']!r}; goals: {goals}")
        subtasks.append(
            Subtask(rec["label"], goals[rec["category"]], attributes={"category": rec["category"]})
        )
    facts = {"objects": [dict(o) for o in objects], "goals": dict(goals)}
    return Plan(TaskFamily.SORTING, instruction, tuple(subtasks), facts)


def spelling_plan(instruction: str, word: str, phrases: PhraseTemplates = DEFAULT_PHRASES) -> Plan:
    """One subtask per letter, in reading order, each to its position."""
    word = word.strip().lower()
    validate(word, SPELLING_WORD_SCHEMA)
    subtasks = tuple(
        Subtask(
            phrases.letter.format(letter=ch.upper()),
            phrases.letter_goal.format(position=i + 1),
            relation="on",
            attributes={"letter": ch, "position": str(i + 1)},
        )
        for i, ch in enumerate(word)
    )
    return Plan(TaskFamily.SPELLING, instruction, subtasks, {"word": word})


def peg_plan(
    instruction: str, selection: Mapping[str, Any], phrases: PhraseTemplates = DEFAULT_PHRASES
) -> Plan:
    """Block to its slot, then the peg into the matching hole of that block."""
    validate(selection, PEG_PLAN_SCHEMA)
    color = selection["selected_block_color"]
    shape = selection["selected_peg_shape"]
    if shape not in selection["selected_block_holes_top_to_bottom"]:
        raise ValueError(
            f"peg shape {shape!r} has no hole in the {color} block "
            f"({selection['selected_block_holes_top_to_bottom']})"
        )
    block = Subtask(phrases.block.format(color=color), phrases.block_goal)
    peg = Subtask(
        phrases.peg.format(color=selection["selected_peg_color"], shape=shape),
        phrases.peg_goal.format(shape=shape, color=color),
        relation="into",
        attributes={"shape": shape},
    )
    return Plan(TaskFamily.PEG, instruction, (block, peg), dict(selection))


def pick_place_plan(instruction: str, payload: Mapping[str, Any]) -> Plan:
    """The generic ordered plan ``{"steps": [{"object", "goal"}, ...]}``."""
    validate(payload, PICK_PLACE_SCHEMA)
    subtasks = tuple(Subtask(s["object"], s["goal"]) for s in payload["steps"])
    return Plan(TaskFamily.PICK_PLACE, instruction, subtasks, dict(payload))


def peg_instruction(selection: Mapping[str, Any]) -> str:
    """The canonical two-step instruction of a peg selection."""
    return (
        f"place the {selection['selected_block_color']} block in the slot, then insert the "
        f"{selection['selected_peg_color']} {selection['selected_peg_shape']} peg into its hole"
    )
