"""``HintAgent``: router, gate, perception and injection around any action policy.

Every control step::

    pattern = router.step(obs)                 # raw label, progress, gated label, transition
    if transition (or the first step):         # reasoning frame
        commitment = Task Manager(label)       # what
        targets = ground(commitment, routed)   # where (then tracked)
    else:                                      # tracking frame
        targets = track(routed)
    images = highlight(images, targets)        # pixel-level intent
    priors = patch priors(targets, routed)     # attention-level intent
    action = policy.act(images, state, task, priors)

Actions are closed-loop at every step; the Task Manager and the grounder run
only on accepted transitions and on re-grounding. With
``AgentConfig(async_reasoning=True)`` a transition's grounding runs in a
background thread while the loop keeps acting on the previous commitment's
tracked target (see ``hint.runtime.worker``).
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass, replace

import numpy as np

from hint.data.schema import EE_POSE_KEY
from hint.injection.highlight import HighlightStyle
from hint.patterns.online import PatternStep
from hint.patterns.vocabulary import FREE_MOVE_LABEL, Vocabulary
from hint.runtime.policy import ActionPolicy, PolicyInput
from hint.runtime.timing import StepClock, TimedGrounder, TimedTracker
from hint.semantics.perception import Perception
from hint.semantics.plan import pattern_families, policy_prompt
from hint.types import (
    Commitment,
    Observation,
    Role,
    TargetState,
    Transition,
    View,
    check_prompt,
    prompt_from_plan,
)

ABLATIONS = (
    "no_highlight",
    "no_attention",
    "no_tracking",
    "no_wrist",
    "oracle_perception",
    "no_verify",
)


@dataclass(frozen=True)
class AgentConfig:
    highlight: bool = True  # pixel-level highlight on routed views
    attention: bool = True  # attention prior (when the policy has an injector)
    tracking: bool = True  # False: hold the box and re-ground every `reground_every` frames
    reground_every: int = 2
    wrist: bool = True  # False: perception on the global view only (router still switches)
    oracle_perception: bool = False  # privileged grounder/tracker (set by the runner)
    # a subtask completes only when its object is seen at its goal (Perception.placed);
    # False: every closed pattern cycle completes it, as a blind grammar would
    verify_placement: bool = True
    async_reasoning: bool = False  # ground transitions in a background worker
    confidence: float = 0.5  # below it a target is neither highlighted nor given a prior
    # None: the style the policy was trained on (LeRobotPolicy.highlight_style), so that
    # deployment draws what training saw; else this one
    style: HighlightStyle | None = None
    bad_observation: str = "raise"  # "raise" | "skip" (repeat the last action, count it)
    # the router chooses only among the pattern families the plan's task can pass through
    # (hint.semantics.plan.pattern_families: no dexterous contact without an insertion)
    plan_patterns: bool = False
    # what the policy reads as its task: "episode", the human's instruction; "subtask", the
    # Task Manager's prompt for the active subtask (hint.semantics.plan.subtask_prompt;
    # the paper's fine-grained subtask prompts); "phase", for the subtask's active role
    # (policy_prompt); the last one kept once the plan is done
    prompt: str = "episode"

    def __post_init__(self) -> None:
        check_prompt(self.prompt)
        if self.bad_observation not in ("raise", "skip"):
            raise ValueError(
                f"bad_observation must be 'raise' or 'skip', got {self.bad_observation!r}"
            )
        if self.reground_every < 1:
            raise ValueError(f"reground_every must be >= 1, got {self.reground_every}")

    @classmethod
    def ablation(cls, names: str | tuple[str, ...] | list[str] | None, **kw) -> AgentConfig:
        """The paper's ablations by name (several may be combined)."""
        if names is None:
            names = ()
        if isinstance(names, str):
            names = tuple(n for n in names.split(",") if n)
        unknown = [n for n in names if n not in ABLATIONS]
        if unknown:
            raise ValueError(f"unknown ablation(s) {unknown}; choose from {list(ABLATIONS)}")
        flags = {
            "no_highlight": {"highlight": False},
            "no_attention": {"attention": False},
            "no_tracking": {"tracking": False},
            "no_wrist": {"wrist": False},
            "oracle_perception": {"oracle_perception": True},
            "no_verify": {"verify_placement": False},
        }
        cfg = cls(**kw)
        for n in names:
            cfg = replace(cfg, **flags[n])
        return cfg


def global_only(vocab: Vocabulary) -> Vocabulary:
    """The same labels, every one routed to the global view (the no-wrist ablation)."""
    pats = tuple(replace(p, views=(View.GLOBAL,)) for p in vocab.patterns)
    return Vocabulary(f"{vocab.name}-global", pats, vocab.views)


@dataclass(frozen=True, eq=False)
class StepRecord:
    t: int
    raw_label: int | None
    progress: np.ndarray | None
    label: int | None  # gated pattern
    transition: Transition | None
    commitment: Commitment | None
    targets: Mapping[View, TargetState]
    routed: tuple[View, ...]
    kind: str  # "reasoning" (planner or grounder ran this step) | "tracking"
    timings: Mapping[str, float]
    highlighted: tuple[View, ...] = ()
    prior_mass: float = 0.0  # sum of the step's priors (0: the policy ran unbiased)
    pending: bool = False  # async: a grounding is in flight, acting on the previous target
    skipped: str | None = None  # bad observation skipped (bad_observation="skip")
    images: Mapping[View, np.ndarray] | None = None  # what the policy saw
    prompt: str | None = None  # the task text the policy read


class BadObservation(ValueError):
    """An observation the agent cannot act on; the message names the key."""


def to_observation(obs: Mapping, views: tuple[View, ...]) -> Observation:
    """A HINT-Bench / gym observation dict -> ``Observation``, naming any bad key."""
    pixels = obs.get("pixels")
    if not isinstance(pixels, Mapping):
        raise BadObservation("observation has no 'pixels' dict of camera images")
    images = {}
    for v in views:
        img = pixels.get(str(v))
        if img is None:
            raise BadObservation(f"observation lacks camera frame 'pixels.{v}'")
        img = np.asarray(img)
        if img.dtype != np.uint8 or img.ndim != 3 or img.shape[2] != 3:
            raise BadObservation(f"'pixels.{v}' must be uint8 HxWx3, got {img.dtype} {img.shape}")
        images[View(v)] = img
    state = np.asarray(obs.get("agent_pos"), dtype=np.float32)
    if state.ndim != 1 or not np.all(np.isfinite(state)):
        raise BadObservation(f"'agent_pos' must be a finite 1-D vector, got {state}")
    effort = obs.get("effort")
    if effort is not None:
        effort = np.asarray(effort, dtype=np.float32)
        if not np.all(np.isfinite(effort)):
            raise BadObservation(f"'effort' contains NaN or inf: {effort}")
    ee_pose = obs.get("ee_pose")
    if ee_pose is not None:
        ee_pose = np.asarray(ee_pose, dtype=np.float32)
        if ee_pose.ndim != 1 or not np.all(np.isfinite(ee_pose)):
            raise BadObservation(f"'ee_pose' must be a finite 1-D vector, got {ee_pose}")
    return Observation(
        images=images, state=state, effort=effort, task=str(obs.get("task", "")), ee_pose=ee_pose
    )


def policy_extras(o: Observation) -> dict:
    """Observation parts a policy may take besides images and state, by dataset key."""
    return {} if o.ee_pose is None else {EE_POSE_KEY: o.ee_pose}


def _target_mask(state: TargetState, shape: tuple[int, int]) -> np.ndarray | None:
    if state.mask is not None:
        return state.mask
    if state.box is None:
        return None
    m = np.zeros(shape, dtype=bool)  # box-only backends: the box is the region
    x1, y1, x2, y2 = (round(c) for c in state.box.as_xyxy())
    m[max(y1, 0) : max(y2, 0), max(x1, 0) : max(x2, 0)] = True
    return m


class HintAgent:
    def __init__(
        self,
        policy: ActionPolicy,
        router,
        perception: Perception,
        config: AgentConfig | None = None,
    ):
        self.policy, self.router = policy, router
        self.config = config or AgentConfig()
        self.style = (
            self.config.style or getattr(policy, "highlight_style", None) or HighlightStyle()
        )
        self.clock = StepClock.for_device(getattr(policy, "device", "cpu"))
        # charge grounder/tracker calls to their modules on this clock (a perception reused
        # from another agent is unwrapped first: its old clock would get the time)
        grounder, tracker = perception.grounder, perception.tracker
        grounder = grounder.inner if isinstance(grounder, TimedGrounder) else grounder
        tracker = tracker.inner if isinstance(tracker, TimedTracker) else tracker
        perception.grounder = TimedGrounder(grounder, self.clock)
        perception.tracker = TimedTracker(tracker, self.clock)
        if not self.config.wrist:
            perception.vocab = global_only(perception.vocab)
        perception.verify_placement = self.config.verify_placement
        perception.__post_init__()  # rebuild manager/machine around the wrapped backends
        self.perception = perception
        self.views = tuple(self.router.vocab.views)
        self.worker = None
        if self.config.async_reasoning:
            from hint.runtime.worker import ReasoningWorker

            self.worker = ReasoningWorker(perception.grounder.inner)
        self._t = 0
        self._last_action: np.ndarray | None = None
        self.skipped = 0

    # ------------------------------------------------------------------ life cycle
    def reset(self, instruction: str, obs: Mapping, scene=None):
        o = to_observation(obs, self.views)
        self.router.reset()
        self.policy.reset()
        if self.worker is not None:
            self.worker.cancel()
        self._t = 0
        self._last_action = None
        self.skipped = 0
        self.clock.start()
        with self.clock.time("planner"):
            plan = self.perception.on_reset(instruction, o.images, scene)
        self.reset_ms = self.clock.ms.get("planner", 0.0)
        if hasattr(self.router, "restrict"):  # a learned router (the oracle needs none)
            self.router.restrict(
                pattern_families(plan.family) if self.config.plan_patterns else None
            )
        self.instruction = instruction
        self.plan = plan
        # subtask prompts: the first subtask's until the Task Manager commits (at once,
        # unless reasoning is asynchronous)
        from_plan = prompt_from_plan(self.config.prompt) and plan.subtasks
        self.prompt = (
            policy_prompt(plan.subtasks[0], Role.OBJECT, self.config.prompt)
            if from_plan
            else instruction
        )
        return plan

    def close(self) -> None:
        if self.worker is not None:
            self.worker.close()
        close = getattr(self.policy, "close", None)
        if close is not None:
            close()

    # ------------------------------------------------------------------ one step
    def step(self, obs: Mapping) -> tuple[np.ndarray, StepRecord]:
        clock = self.clock
        clock.start()
        try:
            o = to_observation(obs, self.views)
        except BadObservation as e:
            if self.config.bad_observation == "raise" or self._last_action is None:
                raise
            self.skipped += 1
            rec = StepRecord(
                self._t,
                None,
                None,
                None,
                None,
                self.perception.commitment,
                {},
                (),
                "tracking",
                clock.stop(),
                skipped=str(e),
            )
            self._t += 1
            return self._last_action, rec
        with clock.time("router"):
            p: PatternStep = self.router.step(o)
        kind, pending = "tracking", False
        first = self._t == 0
        if first or p.transition is not None:
            label = FREE_MOVE_LABEL if first and p.transition is None else p.label
            targets, pending = self._on_transition(label, o.images)
            kind = "reasoning"  # a semantic event (in async mode its grounding is off-loop)
        else:
            targets, pending = self._on_frame(o.images)
        if "grounder" in clock.ms:
            kind = "reasoning"  # a re-grounding also makes this a reasoning frame
        routed = self.perception.routed
        images, highlighted, priors, mass = self._inject(o.images, targets, routed)
        self.prompt = self._prompt(self.perception.commitment)
        with clock.time("policy"):
            action = self.policy.act(
                PolicyInput(images, o.state, self.prompt, priors, extras=policy_extras(o))
            )
        self._last_action = action
        rec = StepRecord(
            t=self._t,
            raw_label=p.raw_label,
            progress=p.progress,
            label=p.label,
            transition=p.transition,
            commitment=self.perception.commitment,
            targets=dict(targets),
            routed=tuple(routed),
            kind=kind,
            timings=clock.stop(),
            highlighted=highlighted,
            prior_mass=mass,
            pending=pending,
            images=images,
            prompt=self.prompt,
        )
        self._t += 1
        return action, rec

    def _prompt(self, commitment: Commitment | None) -> str:
        """The task text for this step (AgentConfig.prompt); with subtask prompts the
        previous step's stays while no subtask is active (after the last one)."""
        if self.config.prompt == "episode":
            return self.instruction
        if commitment is None:
            return self.prompt
        sub = self.plan.subtasks[commitment.subtask_index]
        return policy_prompt(sub, commitment.role, self.config.prompt)

    def _commit(self, label: int, images):
        """The Task Manager's decision, timed as planner (its placement check's groundings
        go to the grounder: the clock charges nested blocks to their own key)."""
        with self.clock.time("planner"):
            return self.perception.commit(label, images)

    def _on_transition(self, label: int, images) -> tuple[dict, bool]:
        if self.worker is None:
            commitment = self._commit(label, images)
            if commitment is None:
                return {}, False
            routed = self.perception.vocab.routed_views(label)
            return self.perception.machine.on_transition(commitment, routed, images), False
        # asynchronous: decide the commitment now (cheap), ground in the background
        previous = self.perception.machine.commitment
        commitment = self._commit(label, images)
        if commitment is None:  # plan complete (commit cleared the targets)
            self.worker.cancel()
            return {}, False
        routed = self.perception.vocab.routed_views(label)
        self.worker.submit(commitment, routed, images, self._t)
        if previous is None:  # nothing to act on yet: the loop keeps acting unhighlighted
            return {}, True
        return self.perception.machine.on_frame(images), True

    def _on_frame(self, images) -> tuple[dict, bool]:
        if self.worker is not None:
            done = self.worker.poll(self._t)
            if done is not None:
                job, found = done
                return (
                    self.perception.adopt(job.commitment, job.routed, found, job.images, images),
                    self.worker.busy,
                )
            if self.worker.busy:
                if self.perception.machine.commitment is None:
                    return {}, True
                return self.perception.machine.on_frame(images), True
        return self.perception.on_frame(images), False

    def _inject(self, images, targets, routed):
        cfg = self.config
        masks: dict[View, np.ndarray | None] = {}
        conf: dict[str, float] = {}
        for v, st in targets.items():
            if st.box is None or st.confidence < cfg.confidence:
                continue
            masks[v] = _target_mask(st, images[v].shape[:2])
            conf[str(v)] = st.confidence
        shown = dict(images)
        highlighted = []
        if cfg.highlight:
            for v, m in masks.items():
                if m is not None and m.any():
                    shown[v] = self.style.apply(images[v], m)
                    highlighted.append(v)
        priors, mass = None, 0.0
        injector = getattr(self.policy, "injector", None)
        if cfg.attention and injector is not None:
            cams = [k.removeprefix("observation.images.") for k in injector.camera_keys]
            priors = injector.priors_from_masks(
                {c: masks.get(View(c)) for c in cams}, [str(v) for v in routed], conf
            )
            mass = float(sum(float(p.sum()) for p in priors.values()))
        return shown, tuple(highlighted), priors, mass
