"""Fine-grained subtask prompts for HINT-Bench datasets (the paper's second baseline form).

A policy trained with ``--prompt subtask`` reads, at every frame, the instruction of
the subtask being carried out ("put the banana in the blue basket") instead of the
episode's ("sort the fruits into the blue basket ..."). At run time the prompt comes
from the Task Manager (``HintAgent`` with ``AgentConfig(prompt="subtask")``), so the
training prompts are built the same way: the grammar planner reads the episode's
instruction and scene and phrases each subtask with ``subtask_prompt``. The text a
policy trains on is then exactly the text it is given at run time. With ``--prompt
phase`` the text also follows the subtask's phase: "pick up the banana" while the frame's
target (``hint.target``) is the item, "put the banana in the blue basket" once it is the
goal, as the Task Manager's commitment switches role at run time.

The episodes' scenes come from the collect log (``meta/hint_episodes.jsonl``, or the
source dataset's for a ``hint data render`` output): each record's variant is sampled
again from its task, split, setting and seed, and checked against the recorded
instruction.
"""

from __future__ import annotations

import json
from pathlib import Path

from hint.data.schema import DatasetSchemaError


def collect_log_of(root: str | Path) -> tuple[Path, list[dict]]:
    """(the folder whose log it is, the collect log records) of a dataset or its render
    source; raises when neither has one."""
    from hint.bench.collect import read_episode_log
    from hint.data.render import MARKER

    root = Path(root)
    log = read_episode_log(root)
    if log:
        return root, log
    marker = root / "meta" / MARKER
    if marker.is_file():
        source = Path(json.loads(marker.read_text())["job"].get("source", ""))
        log = read_episode_log(source)
        if log:
            return source, log
        raise DatasetSchemaError(
            f"'{root}' is a render of '{source}', which has no collect log "
            "(meta/hint_episodes.jsonl); subtask prompts need the episodes' scenes: render "
            "it again from its `hint bench collect` dataset"
        )
    raise DatasetSchemaError(
        f"'{root}' has no collect log (meta/hint_episodes.jsonl): subtask prompts are built "
        "from HINT-Bench episodes' plans (a `hint bench collect` dataset or its render)"
    )


def episode_plans(root: str | Path) -> dict[int, tuple[tuple, ...]]:
    """Dataset episode index -> per subtask of its plan, in plan order (the
    ``hint.subtask`` column indexes it): (the grammar planner's subtask, the entity name of
    its goal in the bench's plan, which the ``hint.target`` column names)."""
    from hint.bench.facts import scene_facts
    from hint.bench.tasks import TASKS
    from hint.semantics.planner import GrammarPlanner

    folder, log = collect_log_of(root)
    planner = GrammarPlanner()
    out: dict[int, tuple[tuple, ...]] = {}
    for rec in log:
        if not rec.get("written"):
            continue
        v = rec["variant"]
        variant = TASKS[v["task"]]().sample(int(v["seed"]), v["split"], v["setting"])
        if variant.instruction != rec["instruction"] or len(variant.plan) != len(v["plan"]):
            raise DatasetSchemaError(
                f"{folder}: episode {rec['episode_index']} (seed {v['seed']}) was collected "
                "from another scene than this version of HINT-Bench samples for its seed; "
                "collect the dataset again to train with subtask prompts"
            )
        plan = planner.plan(variant.instruction, None, scene_facts(variant))
        if len(plan.subtasks) != len(variant.plan):
            raise DatasetSchemaError(
                f"{folder}: the grammar planner reads {len(plan.subtasks)} subtasks from "
                f"episode {rec['episode_index']}'s instruction, its plan has {len(variant.plan)}"
            )
        subtasks = tuple(
            (sub, ref.goal) for sub, ref in zip(plan.subtasks, variant.plan, strict=True)
        )
        first = int(rec["episode_index"])
        for k in range(len(rec.get("segments", [None]))):  # a takeover writes one per segment
            out[first + k] = subtasks
    return out


def episode_subtask_prompts(root: str | Path) -> dict[int, tuple[str, ...]]:
    """Dataset episode index -> the Task Manager's prompt for each subtask of its plan, in
    plan order (the ``hint.subtask`` column indexes it)."""
    from hint.semantics.plan import subtask_prompt

    return {
        e: tuple(subtask_prompt(sub) for sub, _ in subtasks)
        for e, subtasks in episode_plans(root).items()
    }


def episode_phase_prompts(root: str | Path) -> dict[int, tuple[tuple[str, str, int], ...]]:
    """Dataset episode index -> per subtask (the pick prompt, the place prompt, the goal's
    entity id): a frame whose ``hint.target`` is the goal reads the place prompt."""
    from hint.data.schema import ENTITIES_FILE
    from hint.semantics.plan import policy_prompt
    from hint.types import Role

    folder, _ = collect_log_of(root)
    entities = folder / "meta" / ENTITIES_FILE  # the collect's; a render keeps its ids
    if not entities.is_file():
        raise DatasetSchemaError(
            f"'{folder}' has no meta/{ENTITIES_FILE}: phase prompts tell the phases apart by "
            "the hint.target entity; collect the dataset again with `hint bench collect`"
        )
    ids = {name: int(i) for i, name in json.loads(entities.read_text()).items()}
    return {
        e: tuple(
            (
                policy_prompt(sub, Role.OBJECT, "phase"),
                policy_prompt(sub, Role.GOAL, "phase"),
                ids[goal],
            )
            for sub, goal in subtasks
        )
        for e, subtasks in episode_plans(root).items()
    }
