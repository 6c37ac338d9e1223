"""Expert success over many seeds, without rendering (the table of issue item 3)."""

from __future__ import annotations

from collections.abc import Iterable

from tqdm import tqdm

from hint.bench.expert import ExpertConfig, ScriptedExpert
from hint.bench.robot import ALOHA_VIPERX
from hint.bench.scene import Scene
from hint.bench.scoring import EpisodeJudge
from hint.bench.tasks import TASKS


def run_expert(
    task: str,
    split: str,
    setting: str | None,
    seed: int,
    max_steps: int = 900,
    config: ExpertConfig | None = None,
) -> dict:
    t = TASKS[task]()
    variant = t.sample(seed, split, setting)
    scene = Scene(ALOHA_VIPERX, variant.placements)
    scene.step_physics(50)
    judge = EpisodeJudge(scene, variant)
    expert = ScriptedExpert(scene, variant, config=config or ExpertConfig())
    steps = 0
    while steps < max_steps:
        st = expert.step()
        scene.apply_joint_action(st.action)
        scene.step_physics(50)
        judge.update()
        steps += 1
        if st.done:
            break
    score = judge.score()
    return {
        "seed": seed,
        "success": bool(score.full_success),
        "credits": score.credits,
        "IS": score.intention_score,
        "steps": steps,
        "retries": expert.retries,
    }


def check_expert(
    task: str,
    split: str,
    setting: str | None,
    seeds: Iterable[int],
    config: ExpertConfig | None = None,
) -> dict:
    setting = setting or TASKS[task].settings[0]
    rows = [
        run_expert(task, split, setting, s, config=config)
        for s in tqdm(list(seeds), desc=f"{task}/{split}/{setting}")
    ]
    ok = sum(r["success"] for r in rows)
    return {
        "task": task,
        "split": split,
        "setting": setting,
        "episodes": len(rows),
        "successes": ok,
        "success_rate": ok / max(len(rows), 1),
        "per_seed": rows,
    }
