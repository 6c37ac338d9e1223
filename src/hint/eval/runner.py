"""``hint eval``: HINT-Bench episodes through the closed loop, one ``TrialRecord`` each.

Each episode runs in its own worker process when ``workers > 1`` (spawned, so
MuJoCo's GL context and torch threads start clean) and writes
``trials/<cell>/<method>/<seed>.json`` as soon as it ends: a rerun skips
finished episodes (and retries crashed ones; it refuses ones run with other
policy or router weights, ``weight_digests``), and an episode whose worker
crashes (an exception, or the process dying) is recorded as failed with its
error while the others complete.
"""

from __future__ import annotations

import hashlib
import json
import os
import time
import traceback
from collections.abc import Callable
from dataclasses import asdict, dataclass, replace
from pathlib import Path

import numpy as np

from hint.data.schema import EE_POSE_KEY
from hint.eval.records import StepTiming, TrialRecord
from hint.types import check_prompt, prompt_from_plan

POLICY_EXPERT = "expert"


@dataclass(frozen=True)
class EvalConfig:
    task: str = "sorting"
    split: str = "id"
    setting: str | None = None
    episodes: int = 5
    seed: int = 0  # episodes use seeds seed, seed+1, ...
    policy: str = POLICY_EXPERT  # "expert" | LeRobot checkpoint folder | "module:factory"
    hint: bool = True
    ablations: tuple[str, ...] = ()
    router: str = "oracle"  # "oracle" | a pattern-router checkpoint folder
    planner: str = "grammar"  # "grammar" (offline planner) | "oracle" (ground-truth plan)
    perception: str = "oracle"  # "oracle" | "models" (Grounding DINO + SAM2; needs weights)
    grounder_path: str | None = None
    tracker_path: str | None = None
    async_reasoning: bool = False
    action_space: str = "joint"
    image_size: int = 224
    max_steps: int | None = None
    device: str = "cpu"
    video: bool = True
    rerun: bool = False
    bad_observation: str = "raise"
    # ACT-style temporal ensembling of a relative-action chunking policy (its weight
    # coefficient; None: execute relative_action_steps of each chunk, then re-plan)
    temporal_ensemble: float | None = None
    # the learned router chooses only among the families the task's plan can pass through
    # (AgentConfig.plan_patterns)
    plan_patterns: bool = False
    # what the policy reads: "episode", the episode's instruction; "subtask", the Task
    # Manager's prompt for the active subtask (the paper's fine-grained subtask prompts;
    # the base row then runs inside the agent too, with no highlight and no prior)
    prompt: str = "episode"

    def __post_init__(self) -> None:
        check_prompt(self.prompt)

    @property
    def agent(self) -> bool:
        """Whether the policy runs inside ``HintAgent`` (router + Task Manager)."""
        return self.hint or prompt_from_plan(self.prompt)

    @property
    def method(self) -> str:
        name = "base" if not self.hint else "hint"
        if self.hint and self.ablations:
            name += "/" + "+".join(self.ablations)
        if self.hint and self.async_reasoning:
            name += "@async"
        if self.agent and self.plan_patterns:  # switches differently: trials of their own
            name += "@plan-patterns"
        if prompt_from_plan(self.prompt):  # reads other text: trials of their own
            name += f"@{self.prompt}-prompts"
        if self.temporal_ensemble is not None:  # acts differently: trials of their own
            name += f"@ens{self.temporal_ensemble:g}"
        return name

    def seeds(self) -> list[int]:
        return list(range(self.seed, self.seed + self.episodes))


# ------------------------------------------------------------------ building blocks


def make_env(cfg: EvalConfig):
    from hint.bench.env import HintBenchEnv

    return HintBenchEnv(
        task=cfg.task,
        split=cfg.split,
        setting=cfg.setting,
        action_space=cfg.action_space,
        image_size=cfg.image_size,
        max_steps=cfg.max_steps,
        ground_truth=True,  # the judge needs none, but oracle perception and the GT timeline do
    )


def _import(spec: str) -> Callable:
    import importlib

    module, _, attr = spec.partition(":")
    try:
        return getattr(importlib.import_module(module), attr)
    except (ImportError, AttributeError) as e:
        raise ValueError(f"cannot import policy factory {spec!r}: {e}") from e


def make_policy(cfg: EvalConfig, env):
    from hint.runtime.policy import ExpertPolicy, LeRobotPolicy

    factory = ":" in cfg.policy and not Path(cfg.policy).exists()
    if cfg.temporal_ensemble is not None and (cfg.policy == POLICY_EXPERT or factory):
        raise ValueError(
            "--temporal-ensemble ensembles a LeRobot checkpoint's action chunks (tiny_vla "
            f"with relative actions); --policy {cfg.policy!r} is not one: drop the flag"
        )
    if cfg.policy == POLICY_EXPERT:
        return ExpertPolicy(env, cfg.action_space)
    if factory:
        return _import(cfg.policy)(cfg, env)  # user factory: (EvalConfig, env) -> ActionPolicy
    path = Path(cfg.policy)
    if not path.exists():
        raise FileNotFoundError(
            f"--policy {cfg.policy!r}: no such folder. Give 'expert', a LeRobot checkpoint "
            "folder (…/checkpoints/last/pretrained_model) or 'module:factory'."
        )
    config = path / "config.json"
    trained = json.loads(config.read_text()).get("prompt") if config.is_file() else None
    if trained not in (None, cfg.prompt):  # recorded by tiny_vla (TinyVLAConfig.prompt)
        raise ValueError(
            f"the policy at {path} was trained on {trained} prompts (its config.json); run "
            f"with --prompt {trained}"
        )
    attention = cfg.hint and "no_attention" not in cfg.ablations
    policy = LeRobotPolicy.from_pretrained(
        str(path), device=cfg.device, attention=attention, temporal_ensemble=cfg.temporal_ensemble
    )
    if policy.action_space not in (None, cfg.action_space):
        policy.close()
        raise ValueError(
            f"the policy at {path} outputs {policy.action_space} actions (its config.json); "
            f"run with --action-space {policy.action_space}"
        )
    return policy


class _Resolver:
    """Grounder phrase -> entity of the env's current variant (privileged)."""

    def __init__(self, env):
        self.env = env
        self._variant, self._table = None, None

    def __call__(self, phrase: str) -> str | None:
        from hint.bench.oracle import PhraseResolver

        if self._variant is not self.env.variant:
            self._variant, self._table = self.env.variant, PhraseResolver(self.env.variant)
        return self._table(phrase)


class GroundTruthPlanner:
    """The variant's reference plan, phrased with entity names (privileged)."""

    def __init__(self, env):
        self.env = env

    def plan(self, instruction, images=None, scene=None):
        from hint.semantics.plan import Plan, Subtask, TaskFamily

        v = self.env.variant
        subs = tuple(Subtask(s.object, s.goal) for s in v.plan)
        return Plan(TaskFamily(v.task), instruction, subs, {"source": "ground truth"})


def make_perception(cfg: EvalConfig, env, agent_cfg):
    from hint.bench.oracle import LiveSegmentation
    from hint.semantics.grounder import OracleGrounder
    from hint.semantics.perception import Perception
    from hint.semantics.tracker import HoldTracker, OracleTracker

    if cfg.planner == "grammar":
        from hint.semantics.planner import GrammarPlanner

        planner = GrammarPlanner()
    elif cfg.planner == "oracle":
        planner = GroundTruthPlanner(env)
    else:
        raise ValueError(f"planner must be 'grammar' or 'oracle', got {cfg.planner!r}")
    if cfg.perception == "oracle" or agent_cfg.oracle_perception:
        source, names = LiveSegmentation(env), _Resolver(env)
        grounder = OracleGrounder(source, entity_of=names)
        tracker = OracleTracker(source, entity_of=names)
    elif cfg.perception == "models":
        from hint.semantics.grounder import GroundingDinoGrounder
        from hint.semantics.tracker import Sam2Tracker

        grounder = GroundingDinoGrounder.from_pretrained(
            *([cfg.grounder_path] if cfg.grounder_path else [])
        )
        tracker = Sam2Tracker.from_pretrained(*([cfg.tracker_path] if cfg.tracker_path else []))
    else:
        raise ValueError(f"perception must be 'oracle' or 'models', got {cfg.perception!r}")
    if not agent_cfg.tracking:
        tracker = HoldTracker(agent_cfg.reground_every)
    return Perception(planner, grounder, tracker)


def make_router(cfg: EvalConfig, env):
    if cfg.router == "oracle":
        from hint.runtime.router import OraclePatternRouter

        return OraclePatternRouter(env)
    from hint.patterns.online import OnlinePatternRouter
    from hint.patterns.router import PatternRouter

    return OnlinePatternRouter(PatternRouter.from_pretrained(cfg.router), device=cfg.device)


def make_agent(cfg: EvalConfig, env, policy):
    from hint.runtime.agent import AgentConfig, HintAgent

    agent_cfg = AgentConfig.ablation(
        cfg.ablations,
        async_reasoning=cfg.async_reasoning,
        bad_observation=cfg.bad_observation,
        plan_patterns=cfg.plan_patterns,
        prompt=cfg.prompt,
    )
    if not cfg.hint:  # the base row with subtask prompts: the Task Manager's text only
        agent_cfg = replace(agent_cfg, highlight=False, attention=False)
    return HintAgent(policy, make_router(cfg, env), make_perception(cfg, env, agent_cfg), agent_cfg)


# ------------------------------------------------------------------ one episode


def _commitment_dict(frame: int, c, resolve) -> dict:
    """One commitment, with the scene entity its phrase names (None: names nothing)."""
    if c is None:
        keys = ("subtask_index", "target", "entity", "role", "instruction")
        return {"frame": frame, **dict.fromkeys(keys)}
    return {
        "frame": frame,
        "subtask_index": c.subtask_index,
        "target": c.target,
        "entity": resolve(c.target),
        "role": str(c.role),
        "instruction": c.instruction,
    }


def run_trial(
    cfg: EvalConfig,
    seed: int,
    out_dir: str | Path | None = None,
    progress: bool = False,
    weights: dict[str, str] | None = None,
) -> TrialRecord:
    """One HINT-Bench episode with ``cfg``'s policy (and HINT unless ``cfg.hint`` is False).
    ``weights``: ``weight_digests(cfg)`` when the caller has it already (``run_eval``)."""
    from hint.bench.facts import scene_facts
    from hint.bench.oracle import ScenePatternOracle
    from hint.runtime.policy import PolicyInput
    from hint.runtime.timing import StepClock

    t_start = time.perf_counter()
    env = make_env(cfg)
    obs, _ = env.reset(seed=seed)
    v = env.variant
    policy = make_policy(cfg, env)
    agent = make_agent(cfg, env, policy) if cfg.agent else None
    gt = ScenePatternOracle()
    resolve = _Resolver(env)
    rec = TrialRecord(
        task=cfg.task,
        split=cfg.split,
        setting=v.setting if cfg.task == "sorting" else None,
        seed=seed,
        method=cfg.method,
        policy=cfg.policy,
        weights=weight_digests(cfg) if weights is None else weights,
        instruction=v.instruction,
        plan=[{"object": s.object, "goal": s.goal, "dexterous": s.dexterous} for s in v.plan],
        decisions=[],
        credits=[],
        full_success=False,
        cycles=[],
        steps=0,
        pattern_source="scene",
    )
    sinks = []  # per-step viewers: the mp4, the rerun recording
    if cfg.video and out_dir is not None:
        video = _open_video(cfg, seed, out_dir)
        rec.video = str(Path("videos") / Path(video.path).name)
        sinks.append(video)
    if cfg.rerun and out_dir is not None:
        from hint.eval.rerun_log import RerunLog

        sinks.append(RerunLog(Path(out_dir) / "rerun" / f"{Path(_open_name(cfg, seed)).stem}.rrd"))
    clock = StepClock.for_device(cfg.device)
    reach = _reach_tracker(env)
    info: dict = {}
    last_commit = ("unset",)
    try:
        if agent is not None:
            agent.reset(v.instruction, obs, scene=scene_facts(v))
        else:
            policy.reset()
        bar = _bar(env.max_steps, f"seed {seed}", progress)
        for t in range(env.max_steps):
            rec.pattern_true.append(int(gt.label(env)))
            if agent is not None:
                action, step = agent.step(obs)
                rec.pattern_raw.append(int(step.raw_label) if step.raw_label is not None else 0)
                rec.pattern_gated.append(int(step.label) if step.label is not None else 0)
                if step.transition is not None:
                    tr = step.transition
                    rec.transitions.append(
                        {
                            "frame": t,
                            "from": tr.from_label,
                            "to": tr.to_label,
                            "reason": str(tr.reason),
                        }
                    )
                c = step.commitment
                key = None if c is None else (c.subtask_index, c.target, str(c.role))
                if key != last_commit:
                    rec.commitments.append(
                        _commitment_dict(t, c, resolve) | {"prompt": step.prompt}
                    )
                    last_commit = key
                rec.timings.append(StepTiming(step.kind, dict(step.timings)))
                for sink in sinks:
                    sink.add_frame(step, obs, env, t)
            else:
                clock.start()
                with clock.time("policy"):
                    action = policy.act(
                        PolicyInput(
                            {k: obs["pixels"][k] for k in obs["pixels"]},
                            obs["agent_pos"],
                            v.instruction,
                            extras={EE_POSE_KEY: obs["ee_pose"]} if "ee_pose" in obs else {},
                        )
                    )
                rec.timings.append(StepTiming("base", clock.stop()))
                for sink in sinks:
                    sink.add_frame(None, obs, env, t)
            obs, _, terminated, truncated, info = env.step(action)
            if reach is not None:
                reach.update(obs["ee_pose"], _item_positions(env, reach))
            bar.update(1)
            expert_done = getattr(getattr(policy, "_expert", None), "finished", False)
            if terminated or truncated or expert_done:
                break
        bar.close()
        score = info.get("hint_score") or env.judge.score().as_dict()
        rec.decisions, rec.credits = list(score["decisions"]), list(score["credits"])
        rec.full_success, rec.cycles = bool(score["full_success"]), list(score["cycles"])
        rec.steps = t + 1
        rec.reach = reach.summary() if reach is not None else []
        if agent is not None:
            rec.perception = agent.perception.report()
            rec.perception["reset_planner_ms"] = agent.reset_ms  # planning at reset, off the loop
            if agent.worker is not None:
                rec.perception["async"] = {
                    "superseded": agent.worker.superseded,
                    "compute_ms": agent.worker.compute_ms,
                    "latency_ms": agent.worker.latencies_ms,
                    "lag_steps": agent.worker.lag_steps,
                    "failures": dict(agent.worker.failures),
                }
            if agent.skipped:
                rec.perception["skipped_observations"] = agent.skipped
    finally:
        for sink in sinks:
            sink.close()
        if agent is not None:
            agent.close()
        env.close()
    rec.wall_s = time.perf_counter() - t_start
    return rec


def _reach_tracker(env):
    """A ReachTracker for HINT-Bench's ee-pose observations (None for other environments)."""
    from hint.bench.ik import EE_DIM_PER_ARM
    from hint.eval.reach import ReachTracker

    scene, v = getattr(env, "scene", None), getattr(env, "variant", None)
    if scene is None or v is None or not hasattr(scene, "ee_state"):
        return None
    sides = [a.side for a in scene.robot.arms]
    ents = scene.entities

    def half(goal):  # a receptacle's or slot's footprint; None for a peg's block (its hole)
        return ents[goal].attrs.get("half") if goal in ents else None

    from hint.bench.expert import ExpertConfig, grasp_z_of

    def grasp_z(obj):  # the scripted expert's grasp height for it
        return grasp_z_of(ents[obj], ExpertConfig()) if obj in ents else None

    items = [(s.object, s.arm, s.goal, half(s.goal), grasp_z(s.object)) for s in v.plan]
    return ReachTracker(items, sides, EE_DIM_PER_ARM)


def _item_positions(env, reach) -> dict:
    return {n: env.scene.entity_pose(n)[0] for n in reach.names() if n in env.scene.entities}


def _bar(total: int, desc: str, enabled: bool):
    from tqdm.auto import tqdm

    return tqdm(total=total, desc=desc, leave=False, disable=not enabled, unit="step")


def _open_video(cfg: EvalConfig, seed: int, out_dir):
    from hint.eval.video import TrialVideo

    return TrialVideo(Path(out_dir) / "videos" / _open_name(cfg, seed))


def _open_name(cfg: EvalConfig, seed: int) -> str:
    return f"{cfg.task}_{cfg.split}_{cfg.setting or 'default'}_{_slug(cfg.method)}_{seed}.mp4"


def _slug(method: str) -> str:
    return method.replace("/", "-").replace("+", "-").replace("@", "-")


# ------------------------------------------------------------------ many episodes


_FULL_HASH_BYTES = 64 << 20  # larger files (a pi0.5 checkpoint): size + first/last MiB


def checkpoint_digest(spec: str) -> str | None:
    """Content digest of a checkpoint folder or file, None for "expert", "oracle" or a
    "module:factory" spec. Retrained weights saved to the same path get a new digest."""
    path = Path(spec)
    if not path.exists():
        return None
    files = sorted(f for f in path.rglob("*") if f.is_file()) if path.is_dir() else [path]
    h = hashlib.sha256()
    for f in files:
        size = f.stat().st_size
        h.update(f"{f.relative_to(path) if path.is_dir() else f.name}:{size}".encode())
        with f.open("rb") as fh:
            if size <= _FULL_HASH_BYTES:
                h.update(fh.read())
            else:
                h.update(fh.read(1 << 20))
                fh.seek(-(1 << 20), os.SEEK_END)
                h.update(fh.read())
    return h.hexdigest()[:16]


def weight_digests(cfg: EvalConfig) -> dict[str, str]:
    """What an episode's result depends on besides the config: the learned weights."""
    out = {"policy": checkpoint_digest(cfg.policy), "router": checkpoint_digest(cfg.router)}
    return {k: v for k, v in out.items() if v is not None}


def _refuse_other_weights(folder: Path, weights: dict[str, str]) -> None:
    """Raise if an episode in ``folder`` (one cell and method) was run with other weights."""
    for p in sorted(folder.glob("*.json")):
        old = json.loads(p.read_text()).get("weights") or {}
        # records written before weights were recorded have none: they cannot be checked
        if old and old != weights:
            changed = sorted(k for k in {*old, *weights} if old.get(k) != weights.get(k))
            raise ValueError(
                f"{p} was run with other {' and '.join(changed)} weights (retrained since?); "
                "the report pools every episode of a cell and method, so running here would "
                "mix two models in one result. Evaluate into a new --out, or move "
                f"{folder} away to run these episodes again"
            )


def _trial_path(out: Path, cfg: EvalConfig, seed: int) -> Path:
    return (
        out
        / "trials"
        / f"{cfg.task}_{cfg.split}_{cfg.setting or 'default'}"
        / _slug(cfg.method)
        / f"{seed}.json"
    )


def _failed(cfg: EvalConfig, seed: int, error: str) -> TrialRecord:
    return TrialRecord(
        task=cfg.task,
        split=cfg.split,
        setting=cfg.setting,
        seed=seed,
        method=cfg.method,
        policy=cfg.policy,
        instruction="",
        plan=[],
        decisions=[],
        credits=[],
        full_success=False,
        cycles=[],
        steps=0,
        error=error,
    )


def _worker(
    cfg_dict: dict, seed: int, out: str, path: str, weights: dict[str, str], threads: int = 1
) -> None:
    """Child process: run one episode and write its record (or its error)."""
    import torch

    from hint.machine import quiet_known_warnings

    quiet_known_warnings()
    # each worker gets its share of the cores: torch's default (all cores in every
    # process) oversubscribes them and slowed 2 workers on 2 cores several times over
    torch.set_num_threads(threads)
    cfg = EvalConfig(**{**cfg_dict, "ablations": tuple(cfg_dict["ablations"])})
    try:
        rec = run_trial(cfg, seed, out, weights=weights)
    except Exception as e:  # reported as a failed trial, not lost
        rec = _failed(cfg, seed, _describe(e))
    _write(Path(path), rec)


def _describe(err: Exception) -> str:
    """The error line, then the traceback (the report fences it)."""
    return f"{type(err).__name__}: {err}\n{traceback.format_exc(limit=8)}"


def _write(path: Path, rec: TrialRecord) -> None:
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = path.with_suffix(".tmp")
    tmp.write_text(json.dumps(rec.as_dict(), default=_json_default))
    os.replace(tmp, path)  # atomic: a half-written record never looks finished


def _json_default(x):
    if isinstance(x, np.generic):
        return x.item()
    if isinstance(x, np.ndarray):
        return x.tolist()
    raise TypeError(f"not JSON serialisable: {type(x).__name__}")


def run_eval(
    cfg: EvalConfig,
    out: str | Path,
    workers: int = 1,
    progress: bool = True,
    on_trial: Callable[[TrialRecord], None] | None = None,
) -> list[TrialRecord]:
    """Every seed of ``cfg``; finished episodes (``trials/...json``) are reused, crashed ones
    are run again."""
    import multiprocessing as mp

    from tqdm.auto import tqdm

    out = Path(out)
    todo, records = [], {}
    weights = weight_digests(cfg)
    # every episode of this cell and method already in OUT, not only this run's seeds: the
    # report pools them all into one row, so one from other weights would mix two models
    _refuse_other_weights(_trial_path(out, cfg, 0).parent, weights)
    for seed in cfg.seeds():
        p = _trial_path(out, cfg, seed)
        old = TrialRecord.from_dict(json.loads(p.read_text())) if p.exists() else None
        if old is not None and old.error is None:
            records[seed] = old  # finished: reused
        else:
            todo.append(seed)  # new, or crashed last time: (re)run
    bar = tqdm(
        total=len(todo),
        desc=f"{cfg.task}/{cfg.split} {cfg.method}",
        unit="episode",
        disable=not progress,
    )
    if workers <= 1:
        for seed in todo:
            try:
                rec = run_trial(cfg, seed, out, progress=progress, weights=weights)
            except Exception as e:
                rec = _failed(cfg, seed, _describe(e))
            _write(_trial_path(out, cfg, seed), rec)
            records[seed] = rec
            if on_trial:
                on_trial(rec)
            bar.update(1)
    else:
        ctx = mp.get_context("spawn")
        cfg_dict = asdict(cfg)
        threads = max(1, (os.cpu_count() or 1) // workers)
        running: dict[int, mp.Process] = {}
        queue = list(todo)
        while queue or running:
            while queue and len(running) < workers:
                seed = queue.pop(0)
                proc = ctx.Process(
                    target=_worker,
                    daemon=True,
                    args=(
                        cfg_dict,
                        seed,
                        str(out),
                        str(_trial_path(out, cfg, seed)),
                        weights,
                        threads,
                    ),
                )
                proc.start()
                running[seed] = proc
            time.sleep(0.2)
            for seed, proc in list(running.items()):
                if proc.is_alive():
                    continue
                proc.join()
                del running[seed]
                p = _trial_path(out, cfg, seed)
                if p.exists():
                    rec = TrialRecord.from_dict(json.loads(p.read_text()))
                else:  # the process died without a word (segfault, OOM kill, os._exit)
                    rec = _failed(cfg, seed, f"worker process exited with code {proc.exitcode}")
                    _write(p, rec)
                records[seed] = rec
                if on_trial:
                    on_trial(rec)
                bar.update(1)
    bar.close()
    return [records[s] for s in cfg.seeds()]
