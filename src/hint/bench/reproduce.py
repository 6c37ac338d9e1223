"""``hint bench reproduce``: the HINT-Bench experiment, in resumable stages.

The experiment is a list of ordinary ``hint`` commands (collect, render, train,
router, eval), run as subprocesses so that what ``docs/results.md`` lists is
exactly what ran. Every command is itself resumable (collect, render and
training continue where they stopped; eval skips finished episodes), and a
command that finished is recorded in ``OUT/log/done/`` and not run again, so
the experiment can be spread over several sessions: run a stage, stop, run the
next. ``--stage report`` turns whatever has been evaluated so far into
``docs/results.md``.

Protocol (the paper's backbone-matched setup): per task, the base and HINT
tiny_vla policies train on the same demonstrations (two renders of the same
collected episodes: ``--prior`` for base, highlight + prior for HINT, so
both see re-encoded frames), with the same architecture, optimiser, schedule,
seed and step budget. Only the images (raw vs highlighted) and whether the
prior is applied differ.
"""

from __future__ import annotations

import dataclasses
import json
import os
import shlex
import shutil
import subprocess
import sys
import time
from collections.abc import Sequence
from concurrent.futures import ThreadPoolExecutor
from dataclasses import dataclass
from pathlib import Path

STAGES = ("collect", "render", "train", "router", "eval", "export", "report")
REFERENCE_TASK = "sorting"  # the reference policies `hint demo` uses
REPO = Path(__file__).resolve().parents[3]  # a source checkout: checkpoints/ lives here


@dataclass(frozen=True)
class TakeoverSpec:
    """How an on-policy recovery set is collected (``hint bench collect --takeover-*``):
    ``policy`` drives, the expert finishes from where it got to (docs/bench.md)."""

    # a relative path is the repository's. Point at a copy under checkpoints/takeover/
    # (not the reference folders, which `--stage export` replaces), so that the recipe's
    # data stay the same
    policy: str
    steps: tuple[int, int] = (10, 150)  # control steps the policy drives first
    switches: int = 1  # > 1: policy and expert alternate (--takeover-switches)
    expert_steps: tuple[int, int] = (20, 60)  # expert steps between two drives
    # the data set's name suffix (sorting_id_easy_<name>) and its label in docs/results.md;
    # sets collected differently need different names
    name: str = "takeover"

    def path(self) -> Path:
        if not self.policy:
            raise ValueError(f"takeover set {self.name!r} has no policy to drive it")
        path = Path(self.policy)
        return path if path.is_absolute() else REPO / path

    def flags(self) -> list[str]:
        """The ``hint bench collect`` options; one switch keeps the one-switch command."""
        argv = ["--takeover-policy", str(self.path())]
        argv += ["--takeover-steps", *map(str, self.steps)]
        if self.switches > 1:
            argv += ["--takeover-switches", str(self.switches)]
            argv += ["--takeover-expert-steps", *map(str, self.expert_steps)]
        return argv


@dataclass(frozen=True)
class DataSpec:
    """One demonstration set: ``episodes`` expert episodes from seed ``seed`` on."""

    split: str
    setting: str | None
    episodes: int
    seed: int
    # on-policy recovery episodes: a policy drives first, the expert finishes
    takeover: TakeoverSpec | None = None
    # (lo, hi) m: only scenes whose first object lies at x < lo or x > hi, the first such
    # seeds from ``seed`` on (hint.bench.seeds); named <task>_<split>_<setting>_edge
    first_object_outside: tuple[float, float] | None = None
    # seeds tried beyond ``episodes`` for a picked set, in case the expert fails on some
    spare_seeds: int = 4
    # (x-y m, z m, yaw rad): this set's recovery noise instead of the experiment's
    action_noise: tuple[float, float, float] | None = None

    def noise(self, exp: Experiment) -> tuple[float, float, float]:
        return exp.action_noise if self.action_noise is None else self.action_noise

    def name(self, task: str) -> str:
        parts = (task, self.split, self.setting, self.takeover.name if self.takeover else None)
        parts += ("edge" if self.first_object_outside else None,)
        return "_".join(x for x in parts if x)

    def seed_flags(self, task: str) -> list[str]:
        """``--seed S``, or ``--seeds ...`` for a set picked by its scenes' layout."""
        if self.first_object_outside is None:
            return ["--seed", str(self.seed)]
        from hint.bench.seeds import seeds_with_first_object_outside  # numpy: only when used

        seeds = seeds_with_first_object_outside(
            task,
            self.split,
            self.setting,
            self.first_object_outside,
            self.episodes + self.spare_seeds,
            start=self.seed,
        )
        return ["--seeds", *map(str, seeds)]


@dataclass(frozen=True)
class Cell:
    split: str
    setting: str | None
    trials: int


@dataclass(frozen=True)
class Ablation:
    """A HINT row with one injection path removed, trained as its own variant."""

    variant: str  # tiny_vla variant trained for it
    flag: str  # hint eval --ablation
    cell: Cell


@dataclass(frozen=True)
class TaskPlan:
    task: str
    data: tuple[DataSpec, ...]
    cells: tuple[Cell, ...]
    max_steps: int  # closed-loop episode cap (about 2x the expert's mean length)
    ablations: tuple[Ablation, ...] = ()


@dataclass(frozen=True)
class Experiment:
    tasks: tuple[TaskPlan, ...]
    # (task, setting) of each plain expert set the one Pattern Router trains on: all three
    # tasks', as the paper's (since 2026-12-24; sorting's easy set alone before, which
    # detected 41 of peg's 106 switches against this one's 66; docs/tiny_vla.md). Its
    # command (`hint router train --dataset A B C`) needs all their tasks in --task
    router_data: tuple[tuple[str, str | None], ...] = (
        ("sorting", "easy"),
        ("spelling", None),
        ("peg", None),
    )
    image_size: int = 96  # tiny_vla's input; the prior grid is image_size / 12
    grid: int = 8
    action_space: str = "ee"
    # the third run's budget (its policies are the reference checkpoints): 2700 steps took
    # 47-49 min there (0.92-0.95 steps/s on one thread while a second run shares the CPU),
    # a few minutes over the 45 min budget; 2500 would fit on an idle machine
    train_steps: int = 2700
    batch: int = 32
    # peak learning rate (`--lr`). 3e-4 until 2026-12-18: at it the reach read the item's
    # y and barely its x by the end of the schedule; at 1e-3 (nineteenth run, same data
    # and budget) the HINT policy's first descent follows the item's x with slope 0.66
    # (0.10) and misses it by 8 mm (25) (docs/tiny_vla.md)
    lr: float = 1e-3
    # the options that made tiny_vla use its cameras at all (docs/results.md at commit
    # f4f5df7): without them it ignored the images and extrapolated the demonstrated
    # path from its own position
    keypoints: int = 16
    target_loss: float = 1.0
    # 0.5 until the sixth run: in normalised units that is 3.5 cm of noise on the ee height
    # (std 7 cm), and relative actions need the height exactly (the grasp height is a fixed
    # table height, so its offset is grasp_z - z). On the fifth run's own training frames
    # the base's first action was 10 mm off in z in every phase, against 2 mm in x-y while
    # descending (benchmarks/tiny_vla_action_error.py, benchmarks/README.md); 0.1 keeps
    # the regulariser at 7 mm
    state_noise: float = 0.1
    # offsets from the measured end effector (re-planning every step): with world targets
    # the arm stopped 1-2 cm off the object on its own training frames (docs/results.md at
    # commit cda284f)
    relative_actions: bool = True
    # recovery demonstrations (`hint bench collect --action-noise`, x-y m, z m, yaw rad).
    # The fourth run (0.012, 0.003, 0.06, scaled 0.3x while grasping, absolute actions and
    # state noise 0.5) made both policies worse. The sixth run's policies hovered ~1 cm off
    # the item and closed beside it: the clean expert aligns before it descends, so no
    # demonstration re-centres during a descent. From the seventh run the approach is noisy
    # and the offset fades out during the descent (contact tau), so grasps start off-centre
    # and their labels re-centre the hand before the close
    action_noise: tuple[float, float, float] = (0.01, 0.004, 0.05)
    action_noise_contact_tau: float = 0.3  # s; > 0: the offset fades out while grasping
    # `hint train-policy --recovery-weight / --recovery-frames`: draw the first frames after
    # every takeover more often (1: uniform, the runs so far)
    recovery_weight: float = 1.0
    recovery_frames: int = 10
    # `hint train-policy --color-jitter / --hue-jitter` for every variant alike (0: off, the
    # runs so far). Sorting's OOD HINT policy goes to the unseen item and hovers over it
    # (docs/tiny_vla.md): the candidate remedy is appearance augmentation, not more data
    color_jitter: float = 0.0
    hue_jitter: float = 0.0
    jitter_prob: float = 1.0  # `--jitter-prob`: the share of samples jittered
    # `--random-shift` (pixels) for every variant alike (0: off, the runs so far)
    random_shift: int = 0
    # `--symmetric-gripper` for every variant alike: yaw actions scored modulo half a turn
    symmetric_gripper: bool = False
    # `--keep-highlight` for the highlighted variants: their jitter leaves the highlight in
    # its true colours (the base variant shows none, so its command is the same)
    keep_highlight: bool = False
    # `hint bench collect --expert-align-s` for every task's demonstrations (0: the runs so
    # far). Peg's policies close on the block turned 10-30 degrees against it: the expert
    # sets the grasp yaw during the reach, where the block is a few overhead pixels
    expert_align_s: float = 0.0
    expert_square_grip: bool = False  # `--expert-square-grip` likewise
    expert_round_grip: bool = False  # `--expert-round-grip` likewise
    # a short, higher-lr router schedule (the paper's 50 epochs do not fit a CPU session);
    # `hint router train` alone keeps the paper's defaults
    router_epochs: int = 1
    router_warmup_epochs: int = 0
    router_batch: int = 32
    router_lr: float = 1e-3
    # a cap on the router's steps (None: the full epochs); all three tasks' plain sets make
    # an epoch of about 1260 steps (66 min here with decoding). 360 steps were tried: the
    # router then mixes sorting's contact with peg's insertion (docs/tiny_vla.md)
    router_max_steps: int | None = None
    # `hint eval --plan-patterns` on the HINT rows: the router chooses only among the
    # pattern families of the task's plan (hint.semantics.plan.pattern_families)
    plan_patterns: bool = True
    # what the policies read (`hint train-policy --prompt`, `hint eval --prompt`), every
    # variant alike: "episode", the episode's instruction; "subtask", the paper's
    # fine-grained subtask prompts; "phase", the prompt of the subtask's active role (with
    # either, the base rows run under the router and Task Manager too, with
    # --plan-patterns when it is set, and no highlight or prior)
    prompt: str = "episode"
    eval_seed: int = 10_000  # eval scenes are never training scenes (those start at 0 / 1000)
    variants: tuple[str, ...] = ("base", "hint")

    def __post_init__(self):
        # the trainer checks these too, but only once the train stage starts
        if not 0 <= self.color_jitter < 1:
            raise ValueError(f"color jitter must be in [0, 1), got {self.color_jitter}")
        if not 0 <= self.hue_jitter <= 180:
            raise ValueError(f"hue jitter must be 0-180 degrees, got {self.hue_jitter}")
        if not 0 <= self.jitter_prob <= 1:
            raise ValueError(f"jitter prob must be in [0, 1], got {self.jitter_prob}")
        if not 0 <= self.random_shift <= 16:
            raise ValueError(f"random shift must be 0-16 pixels, got {self.random_shift}")
        if not 0 <= self.expert_align_s <= 3:
            raise ValueError(f"expert align must be 0-3 seconds, got {self.expert_align_s}")
        if self.router_max_steps is not None and self.router_max_steps < 1:
            raise ValueError(f"--router-max-steps {self.router_max_steps}: give at least 1")
        from hint.types import check_prompt  # numpy: only when used

        check_prompt(self.prompt)
        if self.keep_highlight and not (self.color_jitter or self.hue_jitter):
            raise ValueError(
                "keep highlight changes the colour jitter: give a colour or hue jitter, or "
                "turn it off (--no-keep-highlight)"
            )

    def method(self, variant: str, flag: str | None = None) -> str:
        """The method name `hint eval` records for a row (EvalConfig.method): base, hint,
        hint/<ablation>, with ``@plan-patterns`` on the rows the router runs in when the
        recipe sets it and ``@subtask-prompts`` / ``@phase-prompts`` with plan prompts."""
        from hint.eval.runner import EvalConfig  # numpy: only when used

        return EvalConfig(
            hint=variant != "base",
            ablations=(flag,) if flag else (),
            plan_patterns=self.plan_patterns,
            prompt=self.prompt,
        ).method

    def routed(self, variant: str) -> bool:
        """Whether the row's policy runs inside the agent (router + Task Manager)."""
        return variant != "base" or self.prompt != "episode"  # plan prompts: the agent's

    def plan(self, task: str) -> TaskPlan:
        for p in self.tasks:
            if p.task == task:
                return p
        raise ValueError(f"no task {task!r} in the experiment ({[p.task for p in self.tasks]})")


# From the eighth sorting run: the seventh run's base policy drives for 10-150 steps, once
RUN7_BASE_TAKEOVER = TakeoverSpec("checkpoints/takeover/tiny_vla_sorting_base_run7")

# the middle of the left item region (x in [-0.27, -0.13] m) where the eighth run's
# policies grasped their first item; outside it they did not (docs/tiny_vla.md)
FIRST_ITEM_BAND = (-0.24, -0.155)

# Edge coverage (the tenth run, a candidate not adopted): the eighth run's HINT policy
# grasped its first item in 16/20 trials when it lay at x in [-0.24, -0.155] m and 0/10
# outside, where the recipe's sets put 27 of their 90 first items (the eval scenes: 40%).
# These expert episodes all have their first item outside; trained on by both variants
# they did not make the HINT policy grasp there (docs/tiny_vla.md)
EDGE_SETS = (
    DataSpec("id", "easy", 20, 200, first_object_outside=FIRST_ITEM_BAND),
    DataSpec("id", "mixed", 20, 1200, first_object_outside=FIRST_ITEM_BAND),
)

# The paper: 50 sorting, 80 spelling, 150 peg demonstrations; 20 ID / 10 OOD trials;
# the semantic-interface ablation on OOD spelling. Sorting demonstrations come from
# both ID settings (half easy: fixed fruit->blue mapping; half mixed: the instruction
# sets the mapping, swapped in about half the episodes), so the data holds both the
# visual shortcut and episodes where only the instruction (or HINT's highlight)
# tells the right receptacle.
EXPERIMENT = Experiment(
    tasks=(
        TaskPlan(
            "sorting",
            data=(
                DataSpec("id", "easy", 25, 0),
                DataSpec("id", "mixed", 25, 1000),
                # on-policy recovery episodes (from the eighth run): the base policy drives,
                # then the expert finishes from the states it reached
                DataSpec("id", "easy", 20, 100, takeover=RUN7_BASE_TAKEOVER),
                DataSpec("id", "mixed", 20, 1100, takeover=RUN7_BASE_TAKEOVER),
            ),
            cells=(Cell("id", "easy", 20), Cell("id", "mixed", 20), Cell("ood", "mixed", 10)),
            max_steps=500,
        ),
        TaskPlan(
            "spelling",
            # both layouts (ID words, letters and colours): trained on the ID layout alone,
            # the policies descended to 1 of 40 first letters in OOD (the OOD layout; docs/
            # tiny_vla.md "OOD spelling")
            data=(DataSpec("id", "both_layouts", 80, 0),),
            cells=(Cell("id", None, 20), Cell("ood", None, 10)),
            max_steps=400,
            ablations=(
                Ablation("attention", "no_highlight", Cell("ood", None, 10)),
                Ablation("highlight", "no_attention", Cell("ood", None, 10)),
            ),
        ),
        TaskPlan(
            "peg",
            # half the x-y and z noise: at the recipe's the expert itself seated the block
            # or inserted the peg in only 5 of 15 scenes (the carry keeps the full noise up
            # to the release, and a seat or a 1.2 mm clearance has no room for 1 cm); at
            # half, 150 of 213 (seeds 0-212, 2026-12-18)
            # both layouts, as spelling's: OOD peg is the other layout (docs/tiny_vla.md)
            data=(DataSpec("id", "both_layouts", 150, 0, action_noise=(0.005, 0.002, 0.05)),),
            cells=(Cell("id", None, 20), Cell("ood", None, 10)),
            max_steps=320,
        ),
    ),
    # the adopted recipe (2026-12-24, docs/tiny_vla.md): appearance jitter for every variant
    # (sorting's OOD HINT policy hovered over the unseen items without it), the highlight
    # kept in its colours for the variants that show one (the jitter otherwise washes out
    # what they follow), and square items taken across the faces nearest the arm (the x-axis
    # grasp demonstrated opposite wrist turns for nearly the same scene)
    color_jitter=0.4,
    hue_jitter=45.0,
    keep_highlight=True,
    expert_square_grip=True,
)


@dataclass(frozen=True)
class Command:
    key: str  # unique; names the done marker
    stage: str
    task: str
    argv: tuple[str, ...]  # after `hint`
    threads: int | None = None  # torch threads (OMP_NUM_THREADS) for the subprocess

    @property
    def line(self) -> str:
        return "hint " + " ".join(shlex.quote(a) for a in self.argv)


@dataclass
class Paths:
    out: Path

    def data(self, name: str, render: str | None = None) -> Path:
        return self.out / "data" / (name if render is None else f"{name}.{render}")

    def run(self, name: str) -> Path:
        return self.out / "runs" / name

    def policy(self, task: str, variant: str) -> Path:
        return self.run(f"{task}_{variant}") / "checkpoints" / "last" / "pretrained_model"

    @property
    def router(self) -> Path:
        return self.run("router") / "checkpoint"

    def metrics(self, name: str) -> Path:
        return self.run(name) / ("train_log.json" if name == "router" else "metrics.json")

    def eval(self, task: str) -> Path:
        return self.out / "eval" / task

    @property
    def log(self) -> Path:
        return self.out / "log"


# --------------------------------------------------------------------- commands


def _render_of(variant: str) -> str:
    """Which render a variant trains on (the prior-free ones ignore the prior columns)."""
    return "hint" if variant in ("hint", "highlight") else "prior"


def takeover_specs(exp: Experiment, tasks: Sequence[str] | None = None) -> list[TakeoverSpec]:
    """The distinct ways the experiment's takeover sets are collected, in recipe order."""
    out: list[TakeoverSpec] = []
    for plan in exp.tasks:
        for d in plan.data:
            if (tasks is None or plan.task in tasks) and d.takeover and d.takeover not in out:
                out.append(d.takeover)
    return out


def takeover_drivers(exp: Experiment) -> list[Path]:
    """The policies that drive the takeover sets, as given (relative: the repository's)."""
    paths = [Path(t.policy) for t in takeover_specs(exp)]
    return [p for i, p in enumerate(paths) if p not in paths[:i]]


def router_tasks(exp: Experiment) -> list[str]:
    """The tasks whose data the router trains on, in recipe order."""
    return list(dict.fromkeys(t for t, _ in exp.router_data))


def router_set_label(task: str, setting: str | None) -> str:
    """``("sorting", "easy")`` -> ``"sorting:easy"``, ``("peg", None)`` -> ``"peg"``: the
    form ``--router-data`` takes (``parse_router_data`` reads it back)."""
    return f"{task}:{setting}" if setting else task


def parse_router_data(items: Sequence[str]) -> tuple[tuple[str, str | None], ...]:
    """``["sorting:easy", "spelling"]`` -> ``(("sorting", "easy"), ("spelling", None))``."""
    pairs = []
    for item in items:
        task, _, setting = item.partition(":")
        if not task:
            raise ValueError(f"--router-data {item!r}: give TASK or TASK:SETTING")
        pairs.append((task, setting or None))
    if len(set(pairs)) != len(pairs):
        raise ValueError(f"--router-data names a set twice: {' '.join(items)}")
    return tuple(pairs)


def with_data_settings(exp: Experiment, items: Sequence[str]) -> Experiment:
    """``["spelling:both_layouts"]``: every demonstration set of that task drawn from that
    setting (its data folders are then named after it). The cells keep their settings: this
    changes what the policies train on, not what they are scored on."""
    from hint.bench.tasks import TASKS  # numpy: only when used

    chosen: dict[str, str] = {}
    for item in items:
        task, _, setting = item.partition(":")
        if not task or not setting:
            raise ValueError(
                f"--data-setting {item!r}: give TASK:SETTING, e.g. spelling:both_layouts"
            )
        exp.plan(task)  # a clear error for an unknown task
        allowed = TASKS[task].settings
        if setting not in allowed:
            raise ValueError(f"--data-setting {item!r}: {task} settings are {', '.join(allowed)}")
        if task in chosen:
            raise ValueError(f"--data-setting names {task} twice: {' '.join(items)}")
        chosen[task] = setting
    plans = tuple(
        dataclasses.replace(
            p, data=tuple(dataclasses.replace(d, setting=chosen[p.task]) for d in p.data)
        )
        if p.task in chosen
        else p
        for p in exp.tasks
    )
    return dataclasses.replace(exp, tasks=plans)


def router_set_names(exp: Experiment) -> list[str]:
    """The data sets (names under OUT/data) the router trains on: each router_data entry's
    plain expert set (not a takeover or edge set) of that task and setting. A bare task
    (no setting) names the task's plain set when it has only one, whatever its setting
    (`--data-setting` can move it)."""
    names = []
    for task, setting in exp.router_data:
        plain = [d for d in exp.plan(task).data if not d.takeover and not d.first_object_outside]
        spec = next((d for d in plain if d.setting == setting), None)
        if spec is None and setting is None and len(plain) == 1:
            spec = plain[0]
        if spec is None:
            have = [router_set_label(task, d.setting) for d in plain]
            raise ValueError(
                f"the router's data: {task} has no plain expert set "
                f"{router_set_label(task, setting)!r}; "
                f"its sets: {' '.join(have)}"
            )
        names.append(spec.name(task))
    return names


def task_variants(exp: Experiment, plan: TaskPlan) -> list[str]:
    return [*exp.variants, *(a.variant for a in plan.ablations if a.variant not in exp.variants)]


def commands(
    exp: Experiment,
    out: Path,
    tasks: Sequence[str],
    jobs: int = 1,
    steps: int | None = None,
    max_trials: int | None = None,
) -> list[Command]:
    """Every command of the experiment for ``tasks``, in stage order.

    ``max_trials`` evaluates at most that many trials per cell (the first seeds); such a
    partial eval gets its own key, so a later full run still runs (and reuses the
    finished episodes)."""
    p = Paths(Path(out))
    cmds: list[Command] = []
    size = str(exp.image_size)
    # the cores the parallel collects leave: a task with one set (spelling, peg)
    # simulates its seeds in `jobs` worker processes
    n_collect = sum(len(exp.plan(t).data) for t in tasks)
    collect_workers = max(1, jobs // max(1, n_collect))
    for task in tasks:
        plan = exp.plan(task)
        names = [d.name(task) for d in plan.data]
        clash = sorted({n for n in names if names.count(n) > 1})
        if clash:  # they would be collected into one folder
            raise ValueError(
                f"{task}: several data sets are named {', '.join(clash)}; give the takeover "
                "sets of one split and setting different TakeoverSpec names"
            )
        for d in plan.data:
            name = d.name(task)
            argv = ["bench", "collect", "--task", task, "--split", d.split]
            argv += ["--setting", d.setting] if d.setting else []
            argv += ["--episodes", str(d.episodes), *d.seed_flags(task), "--image-size", size]
            argv += ["--action-space", exp.action_space, "--out", str(p.data(name))]
            if any(d.noise(exp)):
                argv += ["--action-noise", *(str(x) for x in d.noise(exp))]
                if exp.action_noise_contact_tau > 0:
                    argv += ["--action-noise-contact-tau", str(exp.action_noise_contact_tau)]
            argv += ["--expert-align-s", f"{exp.expert_align_s:g}"] if exp.expert_align_s else []
            argv += ["--expert-square-grip"] if exp.expert_square_grip else []
            argv += ["--expert-round-grip"] if exp.expert_round_grip else []
            argv += d.takeover.flags() if d.takeover else []
            argv += ["--workers", str(collect_workers)] if collect_workers > 1 else []
            cmds.append(Command(f"collect-{name}", "collect", task, tuple(argv), threads=1))
        for d in plan.data:
            name = d.name(task)
            for render, flags in (("prior", ["--prior"]), ("hint", [])):
                argv = ["data", "render", "--in", str(p.data(name))]
                argv += ["--out", str(p.data(name, render)), *flags, "--grid", str(exp.grid)]
                cmds.append(Command(f"render-{name}.{render}", "render", task, tuple(argv), 1))
        for variant in task_variants(exp, plan):
            sets = [str(p.data(d.name(task), _render_of(variant))) for d in plan.data]
            argv = ["train-policy", "--policy", "tiny_vla", "--variant", variant]
            argv += ["--dataset", *sets, "--out", str(p.run(f"{task}_{variant}"))]
            argv += ["--steps", str(steps or exp.train_steps), "--batch", str(exp.batch)]
            argv += ["--lr", f"{exp.lr:g}", "--action-space", exp.action_space, "--threads", "1"]
            argv += ["--keypoints", str(exp.keypoints), "--target-loss", str(exp.target_loss)]
            argv += ["--state-noise", str(exp.state_noise)]
            argv += ["--relative-actions"] if exp.relative_actions else []
            if exp.recovery_weight != 1:
                argv += ["--recovery-weight", str(exp.recovery_weight)]
                argv += ["--recovery-frames", str(exp.recovery_frames)]
            argv += ["--color-jitter", f"{exp.color_jitter:g}"] if exp.color_jitter else []
            argv += ["--hue-jitter", f"{exp.hue_jitter:g}"] if exp.hue_jitter else []
            jittered = (exp.color_jitter or exp.hue_jitter) and exp.jitter_prob != 1
            argv += ["--jitter-prob", f"{exp.jitter_prob:g}"] if jittered else []
            argv += ["--random-shift", str(exp.random_shift)] if exp.random_shift else []
            argv += ["--symmetric-gripper"] if exp.symmetric_gripper else []
            highlighted = _render_of(variant) == "hint"
            argv += ["--keep-highlight"] if exp.keep_highlight and highlighted else []
            argv += ["--prompt", exp.prompt] if exp.prompt != "episode" else []
            cmds.append(Command(f"train-{task}_{variant}", "train", task, tuple(argv), 1))
    if set(router_tasks(exp)) <= set(tasks):
        sets = [str(p.data(name)) for name in router_set_names(exp)]
        argv = ["router", "train", "--dataset", *sets]
        argv += ["--out", str(p.run("router")), "--epochs", str(exp.router_epochs)]
        argv += ["--warmup-epochs", str(exp.router_warmup_epochs)]
        argv += ["--batch-size", str(exp.router_batch)]
        argv += ["--lr", str(exp.router_lr), "--min-lr", "1e-5"]
        if exp.router_max_steps is not None:
            argv += ["--max-steps", str(exp.router_max_steps)]
        task = exp.router_data[0][0]  # the command log files it under its first set's task
        cmds.append(Command("router", "router", task, tuple(argv), threads=max(1, jobs)))
    for task in tasks:
        plan = exp.plan(task)
        rows = [(c, v, None) for c in plan.cells for v in exp.variants]
        rows += [(a.cell, a.variant, a.flag) for a in plan.ablations]
        for cell, variant, flag in rows:
            argv = ["eval", "--task", task, "--split", cell.split]
            argv += ["--setting", cell.setting] if cell.setting else []
            n = cell.trials if max_trials is None else min(cell.trials, max_trials)
            argv += ["--episodes", str(n), "--seed", str(exp.eval_seed)]
            argv += ["--policy", str(p.policy(task, variant))]
            argv += ["--no-hint"] if variant == "base" else []
            argv += ["--ablation", flag] if flag else []
            argv += ["--plan-patterns"] if exp.plan_patterns and exp.routed(variant) else []
            argv += ["--prompt", exp.prompt] if exp.prompt != "episode" else []
            argv += ["--router", str(p.router), "--image-size", size]
            argv += ["--max-steps", str(plan.max_steps), "--workers", str(max(1, jobs))]
            argv += ["--out", str(p.eval(task))]
            cell_name = "_".join(x for x in (task, cell.split, cell.setting) if x)
            method = "base" if variant == "base" else "hint" + (f"-{flag}" if flag else "")
            # one torch thread per episode worker: the workers already use the cores
            part = "" if n == cell.trials else f"-first{n}"
            cmds.append(Command(f"eval-{cell_name}-{method}{part}", "eval", task, tuple(argv), 1))
    return cmds


# --------------------------------------------------------------------- running


def _done_path(log: Path, cmd: Command) -> Path:
    return log / "done" / f"{cmd.key}.json"


def _recorded(log: Path, cmd: Command) -> str | None:
    """The command line its done marker records ("" for a marker without one), or None."""
    path = _done_path(log, cmd)
    return json.loads(path.read_text()).get("command", "") if path.is_file() else None


# Options that say how a command runs, not what it computes (eval trials are seeded per
# episode, so ``--workers`` follows ``--jobs`` and changes no result).
_EXECUTION_OPTIONS = ("--workers",)


def _recipe_part(line: str) -> list[str]:
    """A command line without its execution options (and their values)."""
    words, kept = shlex.split(line), []
    skip = False
    for w in words:
        if skip:
            skip = False
        elif w in _EXECUTION_OPTIONS:
            skip = True
        else:
            kept.append(w)
    return kept


def _state(recorded: str | None, cmd: Command) -> str:
    if recorded is None:
        return "todo"
    same = recorded == "" or _recipe_part(recorded) == _recipe_part(cmd.line)
    return "done" if same else "changed"


def marker_state(log: Path, cmd: Command) -> str:
    """``todo``, ``done``, or ``changed``: finished, but its marker records another command
    line (the recipe changed since), so its outputs are not this recipe's."""
    return _state(_recorded(log, cmd), cmd)


_RERUN_ADVICE = (
    "Their outputs are not this recipe's. Use a new --out, or delete each marker and what "
    "its command made (its --out folder) to run it again."
)
_REPORT_ADVICE = (
    "The report would describe another recipe than the one that ran: give --stage report "
    "the options the experiment ran with (--color-jitter, --hue-jitter, --router-data, "
    "--router-max-steps, --steps, ...)."
)


def _states(log: Path, cmds: Sequence[Command], advice: str = _RERUN_ADVICE) -> dict[str, str]:
    """Every command's marker state; refuses (naming both lines) if any is ``changed``."""
    recorded = {c.key: _recorded(log, c) for c in cmds}
    state = {c.key: _state(recorded[c.key], c) for c in cmds}
    changed = [c for c in cmds if state[c.key] == "changed"]
    if changed:
        lines = []
        for c in changed:
            lines += [
                f"  {_done_path(log, c)}:",
                f"    ran: {recorded[c.key]}",
                f"    now: {c.line}",
            ]
        raise ValueError(
            "these commands finished with another command line than the recipe's now:\n"
            + "\n".join(lines)
            + "\n"
            + advice
        )
    return state


def run_command(cmd: Command, log: Path, hint_exe: Sequence[str]) -> dict:
    """Run one command (its output to ``log/<key>.log``); returns its record."""
    log.mkdir(parents=True, exist_ok=True)
    env = dict(os.environ)
    env.setdefault("MUJOCO_GL", "egl")
    env.setdefault("HF_HUB_OFFLINE", "1")
    if cmd.threads:
        env["OMP_NUM_THREADS"] = str(cmd.threads)
    t0 = time.time()
    with open(log / f"{cmd.key}.log", "a") as fh:
        fh.write(f"\n$ {cmd.line}\n")
        fh.flush()
        rc = subprocess.call([*hint_exe, *cmd.argv], stdout=fh, stderr=subprocess.STDOUT, env=env)
    rec = {
        "key": cmd.key,
        "stage": cmd.stage,
        "task": cmd.task,
        "command": cmd.line,
        "started": time.strftime("%Y-%m-%d %H:%M:%S", time.gmtime(t0)),
        "wall_s": round(time.time() - t0, 1),
        "rc": rc,
    }
    with open(log / "commands.jsonl", "a") as fh:
        fh.write(json.dumps(rec) + "\n")
    if rc == 0:
        done = _done_path(log, cmd)
        done.parent.mkdir(parents=True, exist_ok=True)
        done.write_text(json.dumps(rec, indent=1))
    return rec


def run_stage(
    cmds: Sequence[Command],
    out: Path,
    jobs: int = 1,
    hint_exe: Sequence[str] | None = None,
    echo=print,
) -> list[dict]:
    """Run the commands not yet done; ``jobs`` at a time for collect/render/train (each
    single-threaded), one at a time otherwise (router and eval use ``jobs`` themselves)."""
    log = Paths(Path(out)).log
    exe = list(hint_exe or [sys.executable, "-m", "hint"])
    state = _states(log, cmds)
    todo = [c for c in cmds if state[c.key] == "todo"]
    for c in cmds:
        if c not in todo:
            echo(f"  done already: {c.key}")
    if not todo:
        return []
    parallel = jobs > 1 and all(c.stage in ("collect", "render", "train") for c in todo)
    results = []

    def one(c: Command) -> dict:
        echo(f"  run: {c.line}   (log: {log / (c.key + '.log')})")
        rec = run_command(c, log, exe)
        status = "ok" if rec["rc"] == 0 else f"FAILED (exit {rec['rc']})"
        echo(f"  {status}: {c.key} in {rec['wall_s']:.0f} s")
        return rec

    if parallel:
        with ThreadPoolExecutor(jobs) as pool:
            results = list(pool.map(one, todo))
    else:
        for c in todo:
            results.append(one(c))
            if results[-1]["rc"] != 0:
                break
    failed = [r for r in results if r["rc"] != 0]
    if failed:
        raise RuntimeError(
            "failed: "
            + ", ".join(f"{r['key']} (see {log / (r['key'] + '.log')})" for r in failed)
            + "; fix the cause and rerun the same command (finished work is kept)"
        )
    return results


# Stages whose commands each write one folder of their own (eval folders are per task,
# shared by its cells), so a finished one can be taken over from another experiment.
REUSABLE_STAGES = ("collect", "render", "train", "router")


def _output_of(argv: Sequence[str]) -> Path:
    return Path(argv[list(argv).index("--out") + 1])


def _under(word: str, roots: Sequence[str]) -> str:
    """``word`` with a leading experiment folder written as ``OUT``."""
    for root in roots:
        if word == root or word.startswith(root + os.sep):
            return "OUT" + word[len(root) :]
    return word


def reusable(cmds: Sequence[Command], out: Path, source: Path) -> dict[str, Path]:
    """The commands not yet run in ``out`` that finished in experiment ``source`` with the
    same command line (up to the experiment folder): key -> their output folder there."""
    out, source = Path(out), Path(source)
    if not (Paths(source).log / "done").is_dir():
        raise ValueError(
            f"--reuse {source}: no finished commands there ({Paths(source).log / 'done'} is "
            "missing); give the --out folder of an earlier `hint bench reproduce`"
        )
    if source.resolve() == out.resolve():
        raise ValueError(f"--reuse {source} is the experiment folder itself; give another one")
    state = _states(Paths(out).log, cmds)
    ours_roots = [str(out)]
    theirs_roots = sorted({str(source), str(source.resolve())}, key=len, reverse=True)
    found: dict[str, Path] = {}
    for c in cmds:
        if c.stage not in REUSABLE_STAGES or state[c.key] != "todo":
            continue
        recorded = _recorded(Paths(source).log, c)
        if not recorded:  # not finished there, or a marker without its command line
            continue
        theirs = [_under(w, theirs_roots) for w in _recipe_part(recorded)]
        if theirs != [_under(w, ours_roots) for w in _recipe_part(c.line)]:
            continue
        src = source / _output_of(c.argv).relative_to(out)
        if not src.is_dir():
            raise ValueError(
                f"{source} records {c.key} as finished but its output {src} is gone; run "
                "without --reuse (or restore the folder)"
            )
        found[c.key] = src
    return found


def _link_tree(src: Path, dst: Path) -> None:
    """``dst`` as a copy of ``src`` whose files are hard links (no disk space, no copy
    time); copied where the file system cannot link."""

    def link(a, b):
        try:
            os.link(a, b)
        except OSError:
            shutil.copy2(a, b)

    shutil.copytree(src, dst, symlinks=True, copy_function=link)


def take_over(
    cmds: Sequence[Command], out: Path, source: Path, found: dict[str, Path], echo=print
) -> list[dict]:
    """Bring the ``found`` outputs of ``source`` into ``out`` (see :func:`reusable`) and mark
    their commands finished, with a note naming where they ran."""
    log = Paths(Path(out)).log
    recs = []
    for c in cmds:
        if c.key not in found:
            continue
        dst = _output_of(c.argv)
        if dst.exists():  # a partial run of our own: never mixed with the source's files
            raise ValueError(
                f"{dst} exists but {c.key} has not finished in {out}; delete that folder to "
                f"take {found[c.key]} over, or run without --reuse to let it resume"
            )
        dst.parent.mkdir(parents=True, exist_ok=True)
        _link_tree(found[c.key], dst)
        ran = json.loads(_done_path(Paths(Path(source)).log, c).read_text())
        rec = {
            "key": c.key,
            "stage": c.stage,
            "task": c.task,
            "command": c.line,
            "started": ran.get("started", ""),
            "wall_s": ran.get("wall_s", 0.0),
            "rc": 0,
            "note": f"reused from {source} (ran there; files hard-linked)",
        }
        log.mkdir(parents=True, exist_ok=True)
        with open(log / "commands.jsonl", "a") as fh:
            fh.write(json.dumps(rec) + "\n")
        done = _done_path(log, c)
        done.parent.mkdir(parents=True, exist_ok=True)
        done.write_text(json.dumps(rec, indent=1))
        echo(f"  reused: {c.key} from {found[c.key]}")
        recs.append(rec)
    return recs


def read_log(out: Path) -> list[dict]:
    """The last successful (or annotated) record of every command (commands.jsonl)."""
    path = Paths(Path(out)).log / "commands.jsonl"
    if not path.is_file():
        return []
    last: dict[str, dict] = {}
    for line in path.read_text().splitlines():
        if line.strip():
            rec = json.loads(line)
            if rec["rc"] == 0 or rec.get("note"):  # annotated runs are kept, e.g. interrupted
                last[rec["key"]] = rec
    return list(last.values())


def export_checkpoints(exp: Experiment, out: Path, dest: Path) -> list[Path]:
    """Copy the reference checkpoints into ``dest`` (the repository's ``checkpoints/``):
    the router (stored in float16, which halves it to fit the 25 MB limit) and the
    reference task's base and HINT tiny_vla policies, each with its training metrics
    and loss curve."""
    import shutil

    import torch

    from hint.patterns.router import PatternRouter

    p, dest = Paths(Path(out)), Path(dest)
    written = []

    def replace(to: Path, fill) -> None:
        """Fill a fresh folder, then swap it in: ``to`` is never left half-written, and a
        source that lives in ``to`` (an experiment whose router links to checkpoints/) is
        read before the old folder goes."""
        tmp = to.with_name(to.name + ".export-tmp")
        if tmp.exists():
            shutil.rmtree(tmp)
        fill(tmp)
        if to.exists():
            shutil.rmtree(to)
        tmp.rename(to)
        written.append(to)

    for variant in ("hint", "base"):
        name = f"{REFERENCE_TASK}_{variant}"
        src = p.policy(REFERENCE_TASK, variant)
        if not (src / "model.safetensors").is_file():
            raise FileNotFoundError(f"no trained policy at {src}; run --stage train first")

        def policy(tmp: Path, src=src, name=name) -> None:
            shutil.copytree(src.resolve(), tmp)
            for extra in ("metrics.json", "loss.png"):
                shutil.copy2(p.run(name) / extra, tmp / extra)

        replace(dest / f"tiny_vla_{name}", policy)
    if not (p.router / "model.safetensors").is_file():
        raise FileNotFoundError(f"no trained router at {p.router}; run --stage router first")
    to = dest / "router"
    if p.router.resolve() == to.resolve():  # the experiment uses the committed router itself
        written.append(to)
    else:

        def router(tmp: Path) -> None:
            PatternRouter.from_pretrained(p.router).save_pretrained(tmp, dtype=torch.float16)
            shutil.copy2(p.metrics("router"), tmp / "metrics.json")
            shutil.copy2(p.run("router") / "loss.png", tmp / "loss.png")

        replace(to, router)
    readme = dest / "README.md"
    kept = hand_written_part(readme.read_text()) if readme.is_file() else ""
    # a first export ends with the bare marker, so notes added later land where they are kept
    readme.write_text(_checkpoints_readme(exp, p, written) + (kept or f"\n{HAND_WRITTEN_MARKER}\n"))
    return written


# What checkpoints/README.md says about folders the export does not write (candidates,
# encoders) lives below this line, and the export keeps it instead of regenerating it.
HAND_WRITTEN_MARKER = "<!-- written by hand below this line: the export keeps it -->"


def hand_written_part(readme: str) -> str:
    """The marker line and everything after it in ``readme``, or "" without the marker."""
    at = readme.find(HAND_WRITTEN_MARKER)
    return "" if at < 0 else "\n" + readme[at:]


def _checkpoints_readme(exp: Experiment, p: Paths, folders: list[Path]) -> str:
    log = {r["key"]: r for r in read_log(p.out)}
    lines = [
        "# Reference checkpoints",
        "",
        "Written by `hint bench reproduce --stage export` from the experiment "
        "in docs/results.md; `hint demo` loads them. Regenerate them with the commands below "
        "(paths relative to the experiment folder `OUT`).",
        "",
        "| folder | what | weights | training |",
        "|---|---|---|---|",
    ]
    for f in folders:
        size = (f / "model.safetensors").stat().st_size / 2**20
        m = json.loads((f / "metrics.json").read_text())
        if f.name == "router":
            hist = m.get("history", [{}])
            last = hist[-1] if hist else {}
            acc = last.get("val_frame_accuracy")
            sets = ", ".join(f"`{n}`" for n in router_set_names(exp))
            what = f"Pattern Router (ResNet-18 trunk, 3 views; one for every task: {sets}), float16"
            train = f"{last.get('step', '?')} steps" + (
                f", held-out frame accuracy {acc:.1%}" if acc is not None else ""
            )
            key = "router"
        else:
            variant = m["variant"]
            what = f"tiny_vla `{variant}` for {REFERENCE_TASK}, float32"
            train = (
                f"{m['steps']} steps, batch {m['batch_size']}, L1 {m['first_loss']:.3f} -> "
                f"{m['final_loss']:.4f}, {m['episodes']} episodes"
            )
            key = f"train-{REFERENCE_TASK}_{variant}"
        lines.append(f"| `{f.name}/` | {what} | {size:.1f} MB | {train} |")
        if key in log:
            lines.append(f"| | | | `{log[key]['command'].replace(str(p.out), 'OUT')}` |")
    lines += [
        "",
        "Each folder also holds its `metrics.json` (the training metrics) and `loss.png`.",
        "",
    ]
    for driver in takeover_drivers(exp):
        if driver.parts[:1] != ("checkpoints",):
            continue
        lines += [
            f"`{driver.relative_to('checkpoints')}/` is not written by the "
            "export: it is a policy that drives the experiment's takeover data sets "
            "(`hint bench collect --takeover-policy`, docs/bench.md), kept so that the "
            "recipe's data do not change when the reference checkpoints above are replaced.",
            "",
        ]
    return "\n".join(lines)


@dataclass
class ReproduceArgs:
    out: Path
    stages: tuple[str, ...] = STAGES
    tasks: tuple[str, ...] = ("sorting", "spelling", "peg")
    jobs: int = 1
    results: Path = Path("docs/results.md")
    snapshots: Path | None = Path("docs/results")  # per-task snapshots (hint.bench.results)
    checkpoints: Path = Path("checkpoints")
    steps: int | None = None
    max_trials: int | None = None
    dry_run: bool = False
    reuse: Path | None = None  # an earlier experiment folder whose finished work is taken


def _no_router(exp: Experiment, out: Path, tasks: Sequence[str]) -> str:
    """What to run when an eval stage finds no router in ``out``."""
    need = router_tasks(exp)
    msg = (
        f"every eval cell runs with the router of {Paths(Path(out)).router}, which is not "
        f"there yet: run --stage router --task {' '.join(need)} first"
    )
    if not set(need) <= set(tasks):  # e.g. --task sorting with a joint router
        msg += (
            f" (it trains on {', '.join(router_set_names(exp))}), or give --router-data "
            "sets of this run's tasks only"
        )
    return msg


def reproduce(args: ReproduceArgs, exp: Experiment = EXPERIMENT, echo=print) -> Path | None:
    cmds = commands(exp, args.out, args.tasks, args.jobs, args.steps, args.max_trials)
    for stage in args.stages:
        if stage == "report":
            continue
        if stage == "export":
            if args.dry_run:
                echo(f"[export] would copy the reference checkpoints to {args.checkpoints}")
            elif REFERENCE_TASK in args.tasks:
                for path in export_checkpoints(exp, args.out, args.checkpoints):
                    echo(f"[export] {path}")
            continue
        todo = [c for c in cmds if c.stage == stage]
        if stage == "router" and not todo and set(router_tasks(exp)) & set(args.tasks):
            echo(
                f"[router] trains on {', '.join(router_set_names(exp))}: run this stage with "
                f"--task {' '.join(router_tasks(exp))}"
            )
            continue
        found = reusable(todo, args.out, args.reuse) if args.reuse else {}
        if args.dry_run:  # what a real run would do: finished commands are skipped
            log = Paths(Path(args.out)).log
            state = {c.key: marker_state(log, c) for c in todo}
            state |= {k: "reuse" for k in found}
            done = [c for c in todo if state[c.key] == "done"]
            echo(
                f"[{stage}] {len(todo)} commands"
                + (f", {len(done)} done" if done else "")
                + (f", {len(found)} reused from {args.reuse}" if found else "")
            )
            tag = {"todo": "  ", "done": "  (done) ", "changed": "  (done with another command) "}
            tag["reuse"] = "  (reused) "
            for c in todo:
                echo(tag[state[c.key]] + c.line)
            continue
        if stage == "eval" and todo and not Paths(Path(args.out)).router.is_dir():
            raise ValueError(_no_router(exp, args.out, args.tasks))
        echo(f"[{stage}] {len(todo)} commands")
        if found:
            take_over(todo, args.out, args.reuse, found, echo=echo)
        run_stage(todo, args.out, args.jobs, echo=echo)
    if "report" in args.stages and not args.dry_run:
        from hint.bench.results import write_results

        # the report states the recipe it is given: refuse one whose commands are not
        # the ones that ran here (another --color-jitter, --router-data, --steps, ...)
        _states(Paths(Path(args.out)).log, cmds, _REPORT_ADVICE)
        path = write_results(exp, args.out, args.results, args.tasks, args.snapshots)
        echo(f"[report] wrote {path}")
        return path
    return None
