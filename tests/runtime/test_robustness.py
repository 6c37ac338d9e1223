"""Long runs, crashing episodes and reruns."""

import dataclasses
import gc
import json
import os

import numpy as np
import pytest
import torch

from hint.eval.runner import EvalConfig, make_env, make_perception, run_eval
from hint.patterns.online import OnlinePatternRouter
from hint.patterns.router import PatternRouter, RouterConfig
from hint.runtime.agent import AgentConfig, HintAgent
from hint.runtime.policy import LeRobotPolicy


def _rss_mib() -> float:
    with open("/proc/self/statm") as f:
        return int(f.read().split()[1]) * os.sysconf("SC_PAGE_SIZE") / 2**20


def _soak(tmp_path, steps: int):
    """The learned router (tiny, random), oracle perception and a real ACT policy with the
    attention prior on one scene; observations jitter so the router keeps switching."""
    from runtime_fixtures import build_act_checkpoint

    cfg = EvalConfig(task="sorting", planner="oracle", image_size=32)
    env = make_env(cfg)
    obs, _ = env.reset(seed=0)
    torch.manual_seed(0)
    router = OnlinePatternRouter(PatternRouter(RouterConfig(image_size=(24, 32))))
    policy = LeRobotPolicy.from_pretrained(str(build_act_checkpoint(tmp_path / "act", 32)))
    agent = HintAgent(policy, router, make_perception(cfg, env, AgentConfig()), AgentConfig())
    agent.reset(env.variant.instruction, obs)
    rng = np.random.default_rng(0)
    threads = torch.get_num_threads()
    torch.set_num_threads(1)  # small models: one thread is faster than two fighting
    marks = {}
    reasoning = 0
    try:
        for t in range(steps):
            pix = {
                k: np.clip(v.astype(np.int16) + rng.integers(-40, 40, v.shape), 0, 255).astype(
                    np.uint8
                )
                for k, v in obs["pixels"].items()
            }
            state = obs["agent_pos"] + rng.normal(0, 0.5, 14).astype(np.float32)
            _, rec = agent.step({**obs, "pixels": pix, "agent_pos": state})
            reasoning += rec.kind == "reasoning"
            if t in (steps // 4, steps - 1):
                gc.collect()
                marks[t] = (len(gc.get_objects()), _rss_mib())
    finally:
        torch.set_num_threads(threads)
        agent.close()
        env.close()
    (o0, r0), (o1, r1) = marks.values()
    return reasoning, o1 - o0, r1 - r0


def test_soak_keeps_memory_flat(tmp_path):
    reasoning, objects, rss = _soak(tmp_path, 240)
    assert reasoning >= 1
    assert objects < 500, f"{objects} more live Python objects after 180 more steps"
    assert rss < 32, f"RSS grew {rss:.0f} MiB over 180 steps"


@pytest.mark.slow
def test_two_thousand_step_soak_keeps_memory_flat(tmp_path):
    reasoning, objects, rss = _soak(tmp_path, 2000)
    assert reasoning >= 1
    assert objects < 500, f"{objects} more live Python objects after 1,500 more steps"
    assert rss < 32, f"RSS grew {rss:.0f} MiB over 1,500 steps"


def crashing_policy(cfg, env):
    """A policy factory for ``--policy tests...:crashing_policy``: seed 1 raises, seed 2
    kills its process, the others act with the expert."""
    from hint.runtime.policy import ExpertPolicy

    seed = env.variant.seed
    if seed == 1:
        raise RuntimeError("policy failed to load on seed 1")
    if seed == 2:
        os._exit(3)
    return ExpertPolicy(env)


def test_a_crashing_episode_is_reported_and_the_others_complete(tmp_path, monkeypatch):
    here = os.path.dirname(__file__)
    monkeypatch.setenv("PYTHONPATH", here + os.pathsep + os.environ.get("PYTHONPATH", ""))
    monkeypatch.syspath_prepend(here)
    cfg = EvalConfig(
        task="sorting",
        planner="oracle",
        image_size=48,
        episodes=3,
        seed=0,
        video=False,
        policy="test_robustness:crashing_policy",
        max_steps=40,
    )
    records = run_eval(cfg, tmp_path, workers=2, progress=False)
    assert [r.seed for r in records] == [0, 1, 2]
    ok, raised, died = records
    assert ok.error is None and ok.steps == 40 and len(ok.pattern_true) == 40
    assert "policy failed to load on seed 1" in raised.error and not raised.full_success
    assert "exited with code 3" in died.error
    files = sorted((tmp_path / "trials").rglob("*.json"))
    assert len(files) == 3
    # a rerun reuses the finished episode and retries the crashed ones
    finished = next(f for f in files if f.name == "0.json")
    stamp = finished.stat().st_mtime_ns
    again = run_eval(cfg, tmp_path, workers=2, progress=False)  # seed 2 still dies
    assert finished.stat().st_mtime_ns == stamp
    assert again[0].as_dict() == ok.as_dict()
    assert "policy failed to load on seed 1" in again[1].error
    assert "exited with code 3" in again[2].error


def test_a_rerun_after_retraining_is_refused_instead_of_mixing_two_models(tmp_path):
    import shutil

    from runtime_fixtures import build_act_checkpoint
    from safetensors.torch import load_file, save_file

    from hint.eval.runner import checkpoint_digest

    ckpt = build_act_checkpoint(tmp_path / "act", 32)
    cfg = EvalConfig(task="sorting", planner="oracle", image_size=32, policy=str(ckpt), max_steps=3)
    cfg = dataclasses.replace(cfg, episodes=1, video=False)
    out = tmp_path / "eval"
    (rec,) = run_eval(cfg, out, progress=False)
    assert rec.error is None and rec.weights == {"policy": checkpoint_digest(str(ckpt))}
    (again,) = run_eval(cfg, out, progress=False)  # same weights: the episode is reused
    assert again.as_dict() == rec.as_dict()
    # a copy of the same checkpoint has the same digest (it hashes contents, not paths/times)
    shutil.copytree(ckpt, tmp_path / "copy")
    assert checkpoint_digest(str(tmp_path / "copy")) == rec.weights["policy"]
    # "retrained": other weights saved to the same folder
    weights = ckpt / "model.safetensors"
    tensors = load_file(weights)
    name = next(iter(tensors))
    tensors[name] = tensors[name] + 0.01
    save_file(tensors, weights)
    assert checkpoint_digest(str(ckpt)) != rec.weights["policy"]
    with pytest.raises(ValueError, match=r"other policy weights.*new --out"):
        run_eval(cfg, out, progress=False)
    # other seeds too: the report would pool them with the old episode in one row
    with pytest.raises(ValueError, match=r"0\.json was run with other policy weights"):
        run_eval(dataclasses.replace(cfg, seed=7), out, progress=False)
    (kept,) = (out / "trials").rglob("0.json")  # the old result is kept, not overwritten
    assert json.loads(kept.read_text())["weights"] == rec.weights
    assert not (kept.parent / "7.json").exists()  # refused before the episode ran
    (fresh,) = run_eval(cfg, tmp_path / "eval2", progress=False)
    assert fresh.error is None and fresh.weights["policy"] == checkpoint_digest(str(ckpt))


@pytest.mark.parametrize(
    ("task", "plan_patterns", "allowed"),
    [
        ("sorting", True, {1, 2, 3, 6}),  # no insertion: never dexterous contact (4, 5)
        ("peg", True, {1, 2, 3, 4, 5, 6}),
        ("sorting", False, None),  # the paper's router: every label
    ],
)
def test_the_agent_restricts_the_router_to_the_plans_families(task, plan_patterns, allowed):
    from hint.runtime.policy import ExpertPolicy

    cfg = EvalConfig(task=task, planner="oracle", image_size=32)
    env = make_env(cfg)
    obs, _ = env.reset(seed=0)
    router = OnlinePatternRouter(PatternRouter(RouterConfig(image_size=(24, 32))))
    router.allowed = frozenset({1})  # left over from another episode: reset replaces it
    agent_cfg = AgentConfig(plan_patterns=plan_patterns)
    perception = make_perception(cfg, env, agent_cfg)
    agent = HintAgent(ExpertPolicy(env, "joint"), router, perception, agent_cfg)
    try:
        agent.reset(env.variant.instruction, obs)
        assert router.allowed == allowed
    finally:
        agent.close()
        env.close()
