"""Expert demonstrations -> a LeRobotDataset v3 with HINT's ground-truth columns.

Episodes are added to one open dataset, finalised every ``FINALIZE_EVERY_S`` and at
the end, each time with a checkpoint (``hint.data.checkpoint``), so a run stopped in
any way, a kill included, loses at most the episodes since then; running the same
command again rolls back to the checkpoint and resumes after its last episode
(episode k always uses seed ``seed + k`` plus however many seeds failed before it,
recorded in ``meta/hint_episodes.jsonl``). Failed expert runs are not written as
demonstrations but are listed there with ``"written": false``.

``action_space="ee"`` stores the expert's end-effector command
(``ExpertStep.ee_action``: per arm x, y, z, yaw, gripper, the env's ``ee`` action
space) as ``action``, with feature names ``<side>_x ... <side>_gripper``; the
simulation is still driven by the expert's joint targets, which are the env's
IK solution of that same command. ``action_space_of(features)`` reads it back.

``noise=ActionNoise(...)`` (``--action-noise``) executes the expert's ee command
plus correlated noise while ``action`` keeps the clean command: recovery
demonstrations (``hint.bench.action_noise``). The expert plans from its own
clean command, so every recorded label leads back to its path.

``workers > 1`` (``--workers``) simulates that many seeds at once in spawned worker
processes while this one writes, in seed order: every run depends on its seed alone,
so the dataset and its log are those of a serial collect.

``takeover=Takeover(policy)`` (``--takeover-policy``) lets a learned policy drive
the first steps of each episode and records only the expert's frames after it
takes over from the state the policy reached: on-policy recovery data
(``hint.bench.takeover``). Each episode's log record says how long the policy
drove and what was left of the plan. With ``switches > 1`` the policy and the
expert alternate, and each expert segment becomes its own dataset episode (the
log record lists their lengths in ``segments``); ``episodes`` still counts
rollouts.
"""

from __future__ import annotations

import atexit
import itertools
import json
import shutil
import time
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
from tqdm import tqdm

from hint.bench.action_noise import ActionNoise, NoisyExecution
from hint.bench.env import HintBenchEnv
from hint.bench.expert import ExpertConfig, ScriptedExpert, resume_plan
from hint.bench.scene import VIEWS, mask_box
from hint.bench.takeover import PolicyDriver, Takeover
from hint.data import checkpoint
from hint.data.schema import (
    EE_FIELDS,
    EE_POSE_KEY,
    EFFORT_KEY,
    ENTITIES_FILE,
    PATTERN_KEY,
    STATE_KEY,
    SUBTASK_KEY,
    TARGET_KEY,
    box_key,
    ee_action_names,
    ground_truth_features,
    hint_features,
    image_key,
    mask_key,
    pack_mask,
)

EPISODES_FILE = "hint_episodes.jsonl"
# in meta/ while a collect is writing: the dataset (and log) as of its last finalize
CHECKPOINT_FILE = "hint_collect_checkpoint.json"
LOGGED = (f"meta/{EPISODES_FILE}",)  # the log grows in place, so a roll back restores it
# how often the dataset is finalised (hint.data.checkpoint says why not after every episode)
FINALIZE_EVERY_S = checkpoint.FINALIZE_EVERY_S


def action_space_of(features: dict) -> str:
    """'ee' when the dataset's ``action`` carries the ee names written here, else 'joint'."""
    names = (features.get("action") or {}).get("names")
    if isinstance(names, dict):  # LeRobot also allows {"axes": [...]}
        names = next(iter(names.values()), None)
    if names and len(names) % len(EE_FIELDS) == 0:
        sides = [str(n).rsplit("_", 1)[0] for n in names[:: len(EE_FIELDS)]]
        if list(names) == ee_action_names(sides):
            return "ee"
    return "joint"


@dataclass(frozen=True)
class CollectConfig:
    task: str = "sorting"
    split: str = "id"
    setting: str | None = None
    episodes: int = 10
    seed: int = 0
    # an explicit list of variant seeds, tried once each in this order (instead of
    # consecutive seeds from ``seed``): scenes chosen by their layout (hint.bench.seeds)
    seeds: tuple[int, ...] | None = None
    image_size: int = 224
    max_steps: int = 900
    repo_id: str | None = None
    action_space: str = "joint"  # what `action` stores: joint targets or the ee command
    noise: ActionNoise = field(default_factory=ActionNoise)  # on the executed command; off
    takeover: Takeover = field(default_factory=Takeover)  # a policy drives first; off
    # how the expert demonstrates (its align time and grips; ExpertConfig.options())
    expert: ExpertConfig = field(default_factory=ExpertConfig)

    def __post_init__(self) -> None:
        if self.action_space not in ("joint", "ee"):
            raise ValueError(f"action_space must be 'joint' or 'ee', got {self.action_space!r}")
        if self.noise.enabled and self.action_space != "ee":
            # the joint label would be the clean IK answer of a pose the arm is not near
            raise ValueError("action noise needs action_space='ee' (use --action-space ee)")
        if self.seeds is not None:
            if not self.seeds:
                raise ValueError("seeds: the list is empty; give at least one seed")
            if len(set(self.seeds)) != len(self.seeds):
                raise ValueError(f"seeds: the list repeats a seed ({list(self.seeds)})")


def read_episode_log(root: str | Path) -> list[dict]:
    """The records of ``meta/hint_episodes.jsonl`` (every seed tried; [] when none)."""
    path = Path(root) / "meta" / EPISODES_FILE
    if not path.is_file():
        return []
    return [json.loads(line) for line in path.read_text().splitlines() if line.strip()]


def _dataset_episodes(record: dict) -> int:
    """How many dataset episodes a log record wrote (a multi-switch takeover writes one per
    expert segment)."""
    return len(record.get("segments", [None])) if record["written"] else 0


def _append_log(root: Path, record: dict) -> None:
    with open(root / "meta" / EPISODES_FILE, "a") as f:
        f.write(json.dumps(record) + "\n")


def record_episode(
    env: HintBenchEnv,
    seed: int,
    action_space: str = "joint",
    noise: ActionNoise | None = None,
    driver: PolicyDriver | None = None,
    expert_config: ExpertConfig | None = None,
):
    """Run the expert once (after the takeover policy's drives, if any).

    Returns (segments, success, info): ``segments`` holds one list of frames per
    expert segment, each to be written as its own dataset episode (one segment
    without a multi-switch takeover).
    """
    expert_config = expert_config or ExpertConfig()
    env.reset(seed=seed)
    obs = env.observe()
    schedule = driver.spec.schedule(seed) if driver is not None else [(0, None)]
    segments: list[list[dict]] = []
    drives: list[dict] = []
    retries: dict[int, int] = {}
    used = 0  # control steps so far (the policy's and the expert's)
    for k, (drive, record) in enumerate(schedule):
        if driver is None:
            expert = ScriptedExpert(env.scene, env.variant, dt=env.dt, config=expert_config)
        else:
            obs, ran = driver.drive(env, min(drive, env.max_steps - used), obs)
            used += ran
            order_free = getattr(env.task_spec, "plan_order_free", False)
            plan, held = resume_plan(env.scene, env.variant, order_free=order_free)
            drives.append(
                {
                    "steps": ran,
                    "cycles": len(env.judge.cycles),
                    "left": [s.index for s in plan],
                    "held": held,
                }
            )
            if not plan or used >= env.max_steps:  # nothing left for the expert to show
                break
            expert = ScriptedExpert(
                env.scene, env.variant, dt=env.dt, config=expert_config, plan=plan, held=held
            )
        limit = env.max_steps - used if record is None else min(record, env.max_steps - used)
        # each expert segment has its own seeded noise (segment 0: the plain episode's)
        noisy = (
            NoisyExecution(noise, len(env.robot.arms), env.dt, seed, stream=k)
            if noise and noise.enabled
            else None
        )
        frames, obs, finished = _expert_segment(env, expert, obs, limit, action_space, noisy)
        used += len(frames)
        if frames:
            segments.append(frames)
        for sub, n in expert.retries.items():
            retries[sub] = retries.get(sub, 0) + n
        if finished or used >= env.max_steps:
            break
    score = env.judge.score()
    info: dict = {"score": score.as_dict(), "retries": retries}
    if drives:
        info["policy_prefix"] = drives[0]
        if driver.spec.switches > 1:
            info["policy_drives"] = drives
    return segments, bool(score.full_success) and bool(segments), info


def _expert_segment(env, expert, obs, limit, action_space, noisy):
    """Record up to ``limit`` expert steps from ``obs``; returns (frames, obs, finished)."""
    vocab = env.task_spec.entity_vocabulary()
    names = env.variant.entity_names()
    frames = []
    for _ in range(limit):
        st = expert.step()
        seg = env.last_segmentation
        target = st.target
        frame = {
            STATE_KEY: obs["agent_pos"],
            EFFORT_KEY: obs["effort"],
            EE_POSE_KEY: obs["ee_pose"],
            "action": st.action if action_space == "joint" else st.ee_action,
            PATTERN_KEY: np.array([st.label], dtype=np.int64),
            SUBTASK_KEY: np.array([st.subtask], dtype=np.int64),
            TARGET_KEY: np.array([vocab.index(target) if target else -1], dtype=np.int64),
            "task": obs["task"],
        }
        for v in VIEWS:
            frame[image_key(v)] = obs["pixels"][str(v)]
            mask = seg[v] == names.index(target) if target else np.zeros(seg[v].shape, bool)
            frame[mask_key(v)] = pack_mask(mask)
            frame[box_key(v)] = mask_box(mask)
        frames.append(frame)
        executed = (
            st.action if noisy is None else env.ee_to_joint(noisy.perturb(st.ee_action, st.label))
        )
        obs, _, _, truncated, _ = env.step(executed)
        if st.done or truncated:
            return frames, obs, bool(st.done)
    return frames, obs, False


def _make_env(cfg: CollectConfig) -> HintBenchEnv:
    return HintBenchEnv(
        task=cfg.task,
        split=cfg.split,
        setting=cfg.setting,
        action_space="joint",
        image_size=cfg.image_size,
        max_steps=cfg.max_steps,
        ground_truth=True,
    )


def _simulate(env: HintBenchEnv, cfg: CollectConfig, driver, seed: int) -> tuple:
    """One seed's expert run and what its log record needs of the env afterwards."""
    segments, success, info = record_episode(
        env, seed, cfg.action_space, cfg.noise, driver, cfg.expert
    )
    return seed, segments, success, info, env.variant.instruction, env.variant_info()


_WORKER: dict = {}  # a simulation worker's env and takeover driver (one per process)


def _init_worker(cfg: CollectConfig, threads: int) -> None:
    import torch

    torch.set_num_threads(threads)  # the takeover policy's share of the cores
    _WORKER["cfg"] = cfg
    _WORKER["env"] = _make_env(cfg)
    _WORKER["driver"] = PolicyDriver(cfg.takeover) if cfg.takeover.enabled else None


def _close_worker() -> None:
    _WORKER.pop("env").close()
    if (driver := _WORKER.pop("driver", None)) is not None:
        driver.close()


def _simulate_in_worker(seed: int) -> tuple:
    result = _simulate(_WORKER["env"], _WORKER["cfg"], _WORKER["driver"], seed)
    if not _WORKER.get("closes_at_exit"):
        # the env closed before EGL terminates its display: EGL registers that at exit
        # on its first render, and exit handlers run last-registered first. A renderer
        # left to the garbage collector prints EGLError tracebacks though all went well
        atexit.register(_close_worker)
        _WORKER["closes_at_exit"] = True
    return result


def _simulated(cfg: CollectConfig, seeds, workers: int, env, driver):
    """``_simulate`` for each seed, in seed order. With ``workers > 1`` the seeds run in
    that many spawned processes, a few ahead of the writer; each run depends on its seed
    alone, so the episodes are those of a serial collect (the ones simulated ahead and not
    needed are dropped when the caller stops)."""
    if workers <= 1:
        for seed in seeds:
            yield _simulate(env, cfg, driver, seed)
        return
    import multiprocessing as mp
    import os
    from collections import deque
    from concurrent.futures import ProcessPoolExecutor

    threads = max(1, (os.cpu_count() or 1) // workers)
    pool = ProcessPoolExecutor(
        workers,
        mp_context=mp.get_context("spawn"),
        initializer=_init_worker,
        initargs=(cfg, threads),
    )
    ahead: deque = deque()
    try:
        for seed in seeds:
            ahead.append(pool.submit(_simulate_in_worker, seed))
            if len(ahead) > workers:  # the window: every worker busy, one result waiting
                yield ahead.popleft().result()
        while ahead:
            yield ahead.popleft().result()
    finally:
        pool.shutdown(wait=True, cancel_futures=True)


def collect(out: str | Path, cfg: CollectConfig, progress: bool = True, workers: int = 1) -> dict:
    """Write (or resume) a demonstration dataset; returns a summary. ``workers > 1``
    simulates that many seeds at once in worker processes (the same episodes)."""
    from lerobot.datasets.lerobot_dataset import LeRobotDataset

    if workers < 1:
        raise ValueError(f"workers must be >= 1, got {workers}")
    root = Path(out)
    repo_id = cfg.repo_id or f"local/{root.name}"
    # a run that was stopped leaves what it wrote since its last finalize unreadable
    checkpoint.roll_back(root, CHECKPOINT_FILE)
    env = _make_env(cfg)
    takeover = cfg.takeover.as_dict()
    log = read_episode_log(root)
    done = sum(1 for r in log if r["written"])  # episodes (seeds) written
    stored = sum(_dataset_episodes(r) for r in log)  # dataset episodes they became
    if log:  # resuming: the same task, split and setting, or the dataset would be a mix
        v = log[0]["variant"]
        want = (cfg.task, cfg.split, env.setting)
        if (v["task"], v["split"], v["setting"]) != want:
            raise ValueError(
                f"{root} holds {v['task']}/{v['split']}/{v['setting']} demonstrations; "
                f"collecting {'/'.join(want)} into it would mix them; choose a new --out"
            )
        have = log[0].get("action_space", "joint")
        if have != cfg.action_space:
            raise ValueError(
                f"{root} stores {have} actions; collecting {cfg.action_space} actions into it "
                "would mix them; choose a new --out"
            )
        # logs written before a field existed hold its default
        had = {**ActionNoise().as_dict(), **log[0].get("action_noise", {})}
        if had != cfg.noise.as_dict():
            raise ValueError(
                f"{root} was collected with action noise {had}; collecting with "
                f"{cfg.noise.as_dict()} into it would mix them; choose a new --out"
            )
        had = {**ExpertConfig().options(), **log[0].get("expert", {})}
        if had != cfg.expert.options():
            raise ValueError(
                f"{root} was collected with expert {had}; collecting with {cfg.expert.options()} "
                "into it would mix them; choose a new --out"
            )
        had = log[0].get("takeover", {"policy": None})
        if not Takeover.same_data(had, takeover):
            raise ValueError(
                f"{root} was collected with takeover {had}; collecting with {takeover} "
                "into it would mix them (another policy, or retrained weights); choose a new --out"
            )
    info_file = root / "meta" / "info.json"
    if info_file.is_file():
        total = int(json.loads(info_file.read_text()).get("total_episodes", 0))
        if total == 0 and done == 0:  # crashed inside the very first episode
            shutil.rmtree(root)
        elif total != stored:
            raise RuntimeError(
                f"{root}: the dataset has {total} episodes but {EPISODES_FILE} lists {stored} "
                "written; it was not made by `hint bench collect`, was edited, or a crash hit "
                "between writing an episode and logging it; use a new --out folder"
            )
    elif root.exists() and any(root.iterdir()):
        raise FileExistsError(f"{root} exists and is not a HINT-Bench dataset; choose a new --out")
    features = hint_features((cfg.image_size, cfg.image_size)) | ground_truth_features(
        (cfg.image_size, cfg.image_size)
    )
    ee_names = ee_action_names(a.side for a in env.robot.arms)
    features[EE_POSE_KEY] = {"dtype": "float32", "shape": (len(ee_names),), "names": ee_names}
    # the workers bring their own drivers; this process then only writes
    driver = PolicyDriver(cfg.takeover) if cfg.takeover.enabled and workers <= 1 else None
    if cfg.seeds is not None and log:
        tried = [r["seed"] for r in log]
        if tried != list(cfg.seeds[: len(tried)]):
            raise ValueError(
                f"{root} was collected from seeds {tried}, which do not start the given "
                f"list {list(cfg.seeds)}; collecting into it would mix scenes; choose a new --out"
            )
    # the seeds still to try: the rest of the given list, or consecutive ones
    seeds = (
        iter(cfg.seeds[len(log) :])
        if cfg.seeds is not None
        else itertools.count(cfg.seed + len(log))
    )
    written, failed = done, 0
    # The log records of the episodes since the last finalize (and of failed runs) wait
    # here: the log must list exactly what a reader of the dataset finds.
    pending: list[dict] = []
    ds, since = None, 0.0

    def open_writer():
        if (root / "meta" / "info.json").is_file():
            if not (root / "meta" / CHECKPOINT_FILE).is_file():  # what a kill returns to
                checkpoint.write_checkpoint(root, CHECKPOINT_FILE, written, LOGGED)
            return LeRobotDataset.resume(repo_id, root=root)
        if root.exists():  # an empty folder
            shutil.rmtree(root)
        if cfg.action_space == "ee":
            features["action"] = dict(features[EE_POSE_KEY])
        new = LeRobotDataset.create(
            repo_id, fps=round(1 / env.dt), features=features, root=root, use_videos=True
        )
        vocab = env.task_spec.entity_vocabulary()
        (root / "meta" / ENTITIES_FILE).write_text(
            json.dumps({str(i): n for i, n in enumerate(vocab)}, indent=1)
        )
        checkpoint.write_checkpoint(root, CHECKPOINT_FILE, 0, LOGGED)  # a kill starts over
        return new

    def finalize():
        nonlocal ds
        if ds is not None:
            ds.finalize()
            ds = None
        if (root / "meta" / "info.json").is_file():
            for r in pending:
                _append_log(root, r)
            pending.clear()
            checkpoint.write_checkpoint(root, CHECKPOINT_FILE, written, LOGGED)

    bar = tqdm(
        total=cfg.episodes,
        initial=done,
        desc=f"collect {cfg.task}/{cfg.split}",
        disable=not progress,
    )
    exhausted = False
    runs = _simulated(cfg, seeds, workers, env, driver)
    try:
        for seed, segments, success, info, instruction, variant in (
            runs if written < cfg.episodes else ()
        ):
            record = {
                "seed": seed,
                "action_space": cfg.action_space,
                "action_noise": cfg.noise.as_dict(),
                "expert": cfg.expert.options(),
                "takeover": takeover,
                "written": success,
                "frames": sum(len(f) for f in segments),
                "instruction": instruction,
                "variant": variant,
                **info,
            }
            if cfg.takeover.switches > 1:  # one dataset episode per expert segment
                record["segments"] = [len(f) for f in segments]
            if success:
                if ds is None:
                    ds, since = open_writer(), time.monotonic()
                record["episode_index"] = stored  # the first of its segments
                for frames in segments:
                    for f in frames:
                        ds.add_frame(f)
                    ds.save_episode()
                    stored += 1
                written += 1
                bar.update(1)
            else:
                failed += 1
            pending.append(record)
            bar.set_postfix(failed=failed)
            if written >= cfg.episodes:
                break
            if ds is not None and time.monotonic() - since >= FINALIZE_EVERY_S:
                finalize()
        else:  # the given seeds ran out first
            exhausted = written < cfg.episodes
        finalize()
        (root / "meta" / CHECKPOINT_FILE).unlink(missing_ok=True)  # all of it is readable
    finally:
        runs.close()  # stops the workers (seeds simulated ahead are not logged)
    bar.close()
    env.close()
    if driver is not None:
        driver.close()
    if exhausted:
        print(
            f"collect: all {len(cfg.seeds)} given seeds tried; {written} of the {cfg.episodes} "
            "episodes asked for written (the expert failed on the others); give more seeds "
            "to write the rest"
        )
    return {"episodes": written, "failed_this_run": failed, "root": str(root)}
