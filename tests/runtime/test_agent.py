"""HintAgent on HINT-Bench: the closed loop, ablations and robustness."""

import dataclasses

import numpy as np
import pytest

from hint.bench.facts import scene_facts
from hint.bench.scoring import receptacle_at
from hint.eval.runner import EvalConfig, make_agent, make_env, make_policy
from hint.injection.highlight import HighlightStyle
from hint.runtime.agent import AgentConfig, BadObservation, HintAgent, global_only
from hint.runtime.policy import LeRobotPolicy
from hint.types import Role, View

SIZE = 64


def _episode(cfg: EvalConfig, seed=1, steps=None, policy=None, reorder=None):
    env = make_env(cfg)
    obs, _ = env.reset(seed=seed)
    pol = policy or make_policy(cfg, env)
    agent = make_agent(cfg, env, pol)
    facts = scene_facts(env.variant)
    if reorder is not None:  # the planner told the items in another order than the expert's
        facts = dataclasses.replace(facts, items=reorder(facts.items))
    agent.reset(env.variant.instruction, obs, scene=facts)
    records = []
    for _ in range(steps or env.max_steps):
        action, rec = agent.step(obs)
        records.append((rec, obs))
        obs, _, term, trunc, _info = env.step(action)
        if term or trunc or getattr(getattr(pol, "_expert", None), "finished", False):
            break
    score = env.judge.score()
    return env, agent, records, score


# the expert ignores the highlight and keeps its own order, so the Task Manager's
# placement check is off here: the blind grammar walks the plan cycle by cycle
EXPERT_SORTING = EvalConfig(
    task="sorting", setting="mixed", planner="grammar", image_size=SIZE, ablations=("no_verify",)
)


@pytest.fixture(scope="module")
def expert_sorting():
    return _episode(EXPERT_SORTING)


def test_placement_check_follows_what_was_placed_in_any_order():
    cfg = EvalConfig(task="sorting", setting="mixed", planner="grammar", image_size=SIZE)
    # scene_facts lists the items in the expert's order; reversed, the planner asks for them
    # in another order than the expert takes them
    env, agent, _, score = _episode(cfg, reorder=lambda items: items[::-1])
    assert score.full_success
    manager = agent.perception.manager
    ctx = manager.context
    # the expert keeps its own order, not the planner's: cycles that closed on another
    # object were refused (the blind grammar would have moved on), and the subtasks marked
    # complete, in whatever order, are exactly ones whose object lies in its receptacle
    assert manager.unplaced > 0 and len(ctx.completed) >= 2
    assert ctx.completed != tuple(range(len(ctx.completed)))  # completed out of order
    entity = agent.perception.grounder.inner.entity
    for i in ctx.completed:
        sub = ctx.plan.subtasks[i]
        assert receptacle_at(env.scene, entity(sub.obj)) == entity(sub.goal)


def test_closed_loop_commits_object_then_goal_for_every_subtask(expert_sorting):
    env, agent, records, score = expert_sorting
    assert score.full_success
    commits = []
    for rec, _ in records:
        c = rec.commitment
        key = None if c is None else (c.subtask_index, c.role, c.target)
        if not commits or commits[-1] != key:
            commits.append(key)
    # the planner's order (not necessarily the expert's): per subtask the object, then
    # its goal; the goal is the right receptacle for that object
    resolver = agent.perception.grounder.inner._entity_of
    goal_of = {s.object: s.goal for s in env.variant.plan}
    assert [(i, role) for i, role, _ in commits] == [
        (i, role) for i in range(len(goal_of)) for role in (Role.OBJECT, Role.GOAL)
    ]
    objects = [resolver(t) for _, role, t in commits if role is Role.OBJECT]
    goals = [resolver(t) for _, role, t in commits if role is Role.GOAL]
    assert sorted(objects) == sorted(goal_of)
    assert goals == [goal_of[o] for o in objects]


def test_subtask_prompts_follow_the_task_managers_commitments(expert_sorting):
    from hint.semantics.plan import subtask_prompt

    env, _, records, _ = expert_sorting  # the default: the episode's instruction throughout
    assert {rec.prompt for rec, _ in records} == {env.variant.instruction}
    cfg = dataclasses.replace(EXPERT_SORTING, prompt="subtask")
    env, agent, records, _ = _episode(cfg, steps=160)
    subtasks = agent.plan.subtasks
    seen = []
    for rec, _ in records:
        c = rec.commitment
        assert c is not None  # the first step commits at once
        # one text for both phases of a subtask: the reach and the carry
        assert rec.prompt == subtask_prompt(subtasks[c.subtask_index])
        if not seen or seen[-1] != rec.prompt:
            seen.append(rec.prompt)
    assert seen[:2] == [subtask_prompt(s) for s in subtasks[:2]]
    assert seen[0] == f"put the {subtasks[0].obj} in the {subtasks[0].goal}"


def test_phase_prompts_follow_the_role_of_each_commitment():
    cfg = dataclasses.replace(EXPERT_SORTING, prompt="phase")
    _, agent, records, _ = _episode(cfg, steps=160)
    subtasks = agent.plan.subtasks
    roles = []
    for rec, _ in records:
        c = rec.commitment
        assert rec.prompt == subtasks[c.subtask_index].instruction(c.role)
        if not roles or roles[-1] != (c.subtask_index, c.role):
            roles.append((c.subtask_index, c.role))
    assert roles[:2] == [(0, Role.OBJECT), (0, Role.GOAL)]  # the reach's text, then the carry's
    assert records[0][0].prompt == f"pick up the {subtasks[0].obj}"


def test_reasoning_only_on_transitions_and_timings_recorded(expert_sorting):
    _, _agent, records, _ = expert_sorting
    kinds = [r.kind for r, _ in records]
    transitions = [r.t for r, _ in records if r.transition is not None]
    reasoning = [r.t for r, _ in records if r.kind == "reasoning"]
    # step 0 (the first commitment) and every accepted transition reason; oracle
    # perception may re-ground once in a while when a target is occluded
    assert set([0, *transitions]) <= set(reasoning)
    assert kinds.count("tracking") > 0.8 * len(kinds)
    for r, _ in records:
        assert {"router", "policy", "total", "overhead"} <= set(r.timings)
        assert r.timings["total"] >= r.timings["policy"]
        if r.kind == "tracking":
            assert "grounder" not in r.timings


def test_routed_views_follow_the_pattern_and_only_they_are_highlighted(expert_sorting):
    _, agent, records, _ = expert_sorting
    vocab = agent.perception.vocab
    seen_wrist = False
    for rec, obs in records:
        if rec.commitment is None:
            continue
        assert rec.routed == vocab.routed_views(rec.label)
        for v in (View.GLOBAL, View.LEFT_WRIST, View.RIGHT_WRIST):
            same = np.array_equal(rec.images[v], obs["pixels"][str(v)])
            assert same == (v not in rec.highlighted)
            if v in rec.highlighted:
                assert v in rec.routed
                seen_wrist |= v != View.GLOBAL
    assert seen_wrist  # pre-contact frames highlight a wrist view
    assert agent.style == HighlightStyle()  # a policy that records no style: the default


def test_an_explicit_style_overrides_the_policys(expert_sorting):
    _, agent, _, _ = expert_sorting
    style = HighlightStyle(contour_px=2, contour_reference=None)
    other = HintAgent(agent.policy, agent.router, agent.perception, AgentConfig(style=style))
    assert other.style == style


def test_highlight_and_prior_reach_a_real_lerobot_policy(act_checkpoint):
    cfg = EvalConfig(task="sorting", setting="easy", planner="oracle", image_size=SIZE)
    env = make_env(cfg)
    env.reset(seed=0)
    policy = LeRobotPolicy.from_pretrained(str(act_checkpoint))
    _, agent, records, _ = _episode(cfg, seed=0, steps=6, policy=policy)
    rec = records[-1][0]
    assert rec.highlighted == (View.GLOBAL,)  # free move: the global view, target visible
    assert rec.prior_mass > 0
    assert policy.injector.applied == {"act.decoder.1.cross_attn": 1, "act.decoder.2.cross_attn": 1}
    # ACT's config has no highlight record: it gets `hint data render`'s default style
    # (tiny_vla checkpoints record theirs; test_tiny_vla_train checks it)
    assert agent.style == HighlightStyle()
    agent.close()  # hooks removed with the agent
    assert all(not m._forward_pre_hooks and not m._forward_hooks for m in policy.policy.modules())


@pytest.mark.parametrize(
    ("ablation", "check"),
    [
        ("no_highlight", lambda rec: rec.highlighted == () and rec.prior_mass > 0),
        ("no_attention", lambda rec: rec.prior_mass == 0 and rec.highlighted == (View.GLOBAL,)),
    ],
)
def test_injection_ablations(act_checkpoint, ablation, check):
    cfg = EvalConfig(
        task="sorting", setting="easy", planner="oracle", image_size=SIZE, ablations=(ablation,)
    )
    policy = LeRobotPolicy.from_pretrained(
        str(act_checkpoint), attention=ablation != "no_attention"
    )
    _, agent, records, _ = _episode(cfg, seed=0, steps=4, policy=policy)
    assert check(records[-1][0])
    if ablation == "no_attention":
        assert policy.injector is None
    agent.close()


def test_no_wrist_routes_everything_to_the_global_view():
    cfg = EvalConfig(task="sorting", planner="oracle", image_size=SIZE, ablations=("no_wrist",))
    _, agent, records, _ = _episode(cfg, seed=2, steps=70)
    assert {r.routed for r, _ in records if r.commitment is not None} == {(View.GLOBAL,)}
    assert any(r.label in (2, 3) for r, _ in records)  # the router still switches patterns
    assert global_only(agent.router.vocab).routed_views(2) == (View.GLOBAL,)


def test_no_tracking_regrounds_every_second_frame():
    cfg = EvalConfig(task="sorting", planner="oracle", image_size=SIZE, ablations=("no_tracking",))
    _, agent, records, _score = _episode(cfg, seed=2, steps=60)
    calls = agent.perception.machine.counts
    routed_frames = sum(len(r.routed) for r, _ in records)
    # half the routed frames are held, the other half (and each new target) grounded
    assert abs(calls["grounded"] - routed_frames / 2) <= 2 + sum(
        r.transition is not None for r, _ in records
    )
    kinds = [r.kind for r, _ in records[10:]]
    assert 0.3 < kinds.count("reasoning") / len(kinds) < 0.7


def test_ablation_names_are_checked():
    with pytest.raises(ValueError, match="unknown ablation"):
        AgentConfig.ablation("no_brain")
    cfg = AgentConfig.ablation("no_highlight,no_attention")
    assert not cfg.highlight and not cfg.attention and cfg.tracking


# ---------------------------------------------------------------- robustness


@pytest.fixture
def agent_and_obs():
    cfg = EvalConfig(task="sorting", planner="oracle", image_size=SIZE)
    env = make_env(cfg)
    obs, _ = env.reset(seed=0)
    agent = make_agent(cfg, env, make_policy(cfg, env))
    agent.reset(env.variant.instruction, obs)
    yield agent, obs, env
    agent.close()
    env.close()


def test_missing_camera_frame_names_the_key(agent_and_obs):
    agent, obs, _ = agent_and_obs
    bad = {**obs, "pixels": {k: v for k, v in obs["pixels"].items() if k != "left_wrist"}}
    with pytest.raises(BadObservation, match=r"pixels\.left_wrist"):
        agent.step(bad)


def test_nan_state_names_the_key(agent_and_obs):
    agent, obs, _ = agent_and_obs
    state = obs["agent_pos"].copy()
    state[3] = np.nan
    with pytest.raises(BadObservation, match="agent_pos"):
        agent.step({**obs, "agent_pos": state})


def test_the_ee_pose_reaches_the_policy_as_an_extra_input(agent_and_obs):
    from hint.data.schema import EE_POSE_KEY

    agent, obs, _ = agent_and_obs
    seen = []
    act = agent.policy.act
    agent.policy.act = lambda inp: seen.append(inp.extras) or act(inp)
    agent.step(obs)
    np.testing.assert_array_equal(seen[0][EE_POSE_KEY], obs["ee_pose"])
    pose = obs["ee_pose"].copy()
    pose[0] = np.inf
    with pytest.raises(BadObservation, match="ee_pose"):
        agent.step({**obs, "ee_pose": pose})


def test_skip_mode_repeats_the_last_action_and_counts_it():
    cfg = EvalConfig(task="sorting", planner="oracle", image_size=SIZE, bad_observation="skip")
    env = make_env(cfg)
    obs, _ = env.reset(seed=0)
    agent = make_agent(cfg, env, make_policy(cfg, env))
    agent.reset(env.variant.instruction, obs)
    with pytest.raises(BadObservation):  # nothing to repeat on the very first step
        agent.step({**obs, "agent_pos": obs["agent_pos"] * np.nan})
    a0, _ = agent.step(obs)
    a1, rec = agent.step({**obs, "agent_pos": obs["agent_pos"] * np.nan})
    assert np.array_equal(a0, a1) and "agent_pos" in rec.skipped and agent.skipped == 1
    agent.close()


class FlakyGrounder:
    """Wraps a real grounder; finds nothing for the first ``misses`` calls (occlusion)."""

    def __init__(self, inner, misses):
        self.inner, self.misses, self.calls = inner, misses, 0
        self.privileged = inner.privileged

    def ground(self, image, view, commitment):
        self.calls += 1
        if self.calls <= self.misses:
            return None
        return self.inner.ground(image, view, commitment)


def test_no_detection_holds_the_commitment_and_retries_next_frame():
    from hint.runtime.agent import HintAgent
    from hint.types import TargetSource

    cfg = EvalConfig(task="sorting", planner="oracle", image_size=SIZE)
    env = make_env(cfg)
    obs, _ = env.reset(seed=0)
    base = make_agent(cfg, env, make_policy(cfg, env))
    p = base.perception
    flaky = FlakyGrounder(p.grounder.inner, misses=3)
    from hint.semantics.perception import Perception

    agent = HintAgent(
        base.policy, base.router, Perception(p.planner, flaky, p.tracker.inner), base.config
    )
    agent.reset(env.variant.instruction, obs)
    sources = []
    for _ in range(5):
        action, rec = agent.step(obs)
        sources.append(rec.targets[View.GLOBAL].source)
        assert rec.commitment is not None and rec.commitment.role is Role.OBJECT
        obs, *_ = env.step(action)
    assert sources[:3] == [TargetSource.HELD] * 3
    assert sources[3] == TargetSource.GROUNDED and sources[4] == TargetSource.TRACKED
    assert agent.perception.failures["no_detection"] == 3
    assert [r for r in (rec,) if r.kind == "tracking"]  # tracking resumes once found
    agent.close()


def test_temporal_ensemble_weights_the_oldest_plan_most_and_averages_yaw_on_the_circle():
    from hint.runtime.policy import ensemble_weights, temporal_ensemble

    w = ensemble_weights(3, 0.5)
    assert w.sum() == pytest.approx(1.0) and w[0] > w[1] > w[2]
    np.testing.assert_allclose(ensemble_weights(4, 0.0), [0.25] * 4)
    preds = np.array([[0.0, 3.1], [1.0, -3.1]])  # yaw 3.1 and -3.1: 0.08 rad apart
    out = temporal_ensemble(preds, 0.0, angle_dims=[1])
    assert out[0] == pytest.approx(0.5)
    assert abs(out[1]) == pytest.approx(np.pi, abs=1e-6)  # not 0, the arithmetic mean
    with pytest.raises(ValueError, match="predictions"):
        temporal_ensemble(np.zeros((0, 2)), 0.1)


def test_temporal_ensemble_is_refused_for_a_policy_without_chunks():
    cfg = EvalConfig(policy="expert", temporal_ensemble=0.1)
    assert cfg.method == "hint@ens0.1"  # its trials are kept apart from plain hint's
    assert dataclasses.replace(cfg, hint=False).method == "base@ens0.1"
    with pytest.raises(ValueError, match="temporal-ensemble"):
        make_policy(cfg, env=None)
