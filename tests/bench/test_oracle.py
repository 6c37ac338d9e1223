"""HINT-Bench ground truth for the closed loop: phrases -> entities, scene patterns."""

import numpy as np
import pytest

from hint.bench.env import HintBenchEnv
from hint.bench.expert import ScriptedExpert
from hint.bench.facts import scene_facts
from hint.bench.oracle import LiveSegmentation, PhraseResolver, ScenePatternOracle
from hint.bench.tasks import TASKS


@pytest.fixture(scope="module")
def planner():
    from hint.semantics.planner import GrammarPlanner

    return GrammarPlanner()


@pytest.mark.parametrize("task", ["sorting", "spelling", "peg"])
def test_every_planned_phrase_names_the_right_entity(planner, task):
    t = TASKS[task]()
    for seed in range(12):
        for split in ("id", "ood"):
            for setting in t.settings:
                v = t.sample(seed, split, setting)
                resolve = PhraseResolver(v)
                plan = planner.plan(v.instruction, scene=scene_facts(v))
                got = [(resolve(s.obj), resolve(s.goal)) for s in plan.subtasks]
                want = {(s.object, s.goal) for s in v.plan}
                assert set(got) == want, (v.instruction, got)
    assert PhraseResolver(v)("the purple elephant") is None


def _collapse(labels):
    return [int(a) for i, a in enumerate(labels) if i == 0 or a != labels[i - 1]]


@pytest.mark.parametrize(("task", "setting"), [("sorting", "mixed"), ("peg", None)])
def test_scene_patterns_agree_with_the_expert_labels(task, setting):
    env = HintBenchEnv(task=task, setting=setting, image_size=32, ground_truth=True)
    env.reset(seed=3)
    expert = ScriptedExpert(env.scene, env.variant, dt=env.dt)
    oracle = ScenePatternOracle()
    truth, seen = [], []
    for _ in range(env.max_steps):
        st = expert.step()
        truth.append(st.label)
        seen.append(oracle.label(env))
        env.step(st.action)
        if st.done:
            break
    env.close()
    assert np.mean(np.equal(truth, seen)) > 0.85
    assert _collapse(seen) == _collapse(truth)  # the same phases, boundaries a few frames off


def test_live_segmentation_masks_the_named_entity():
    env = HintBenchEnv(task="sorting", image_size=48, ground_truth=True)
    env.reset(seed=0)
    seg = LiveSegmentation(env)
    name = env.variant.plan[0].object
    mask = seg.target_mask("global", name)
    assert mask.dtype == bool and mask.shape == (48, 48) and mask.any()
    assert seg.target_mask("global", "no_such_entity") is None
    env.close()
    with pytest.raises(ValueError, match="ground_truth=True"):
        LiveSegmentation(HintBenchEnv(task="sorting", image_size=48))
