"""What one evaluated trial leaves behind: the record the runner writes and the report reads.

One ``TrialRecord`` per HINT-Bench episode, written to ``results.json`` as a
plain dict (``as_dict`` / ``from_dict`` round-trip). The runtime fills the
routing, commitment and timing streams; a policy run without HINT leaves them
empty. Everything the report computes (IS, Sub.SR, Full SR, CIs, event table,
first-cause failures, Pattern/Switch SR, latency) is derived from these
fields, so a results file can be re-reported without re-running.
"""

from __future__ import annotations

from dataclasses import asdict, dataclass, field, fields

# Keys of one step's timing dict (milliseconds, wall clock; CUDA synchronised).
TIMING_KEYS = (
    "policy",  # the action policy's inference (select_action / chunk step)
    "router",  # pattern router forward
    "planner",  # Task Manager (VLM or offline planner) on a transition
    "grounder",  # open-vocabulary grounding (transition, re-grounding, retry)
    "tracker",  # tracker update on a tracking frame
    "overhead",  # HINT's own work: scheduling, gate, highlight, prior, bias set-up
    "total",  # the whole control step
)
STEP_KINDS = ("reasoning", "tracking", "base")  # base: a policy run without HINT


@dataclass
class StepTiming:
    kind: str  # one of STEP_KINDS: reasoning = a step that ran the planner or grounder
    ms: dict[str, float]  # subset of TIMING_KEYS -> milliseconds (absent: not run)


@dataclass
class TrialRecord:
    # identity
    task: str  # sorting | spelling | peg
    split: str  # id | ood
    setting: str | None  # sorting: easy | mixed
    seed: int
    method: str  # "base", "hint", "hint/no_highlight", ... (ablation after the slash)
    policy: str  # what acted, e.g. "act:outputs/act/checkpoints/last" or "expert"
    instruction: str
    plan: list[dict]  # ground truth: [{"object": name, "goal": name}, ...] in order
    # outcome (HINT-Bench's judge, hint.bench.scoring.Score.as_dict)
    decisions: list[int]  # y_i in {0, 1}
    credits: list[float]  # s_j in {0, 0.5, 1}
    full_success: bool  # z
    cycles: list[dict]  # {"object", "arm", "t_grasp", "t_release", "place"}
    steps: int
    # routing (empty without HINT)
    pattern_true: list[int] = field(default_factory=list)  # per step, when known
    pattern_source: str | None = None  # where pattern_true came from (e.g. "scene")
    pattern_raw: list[int] = field(default_factory=list)  # router argmax per step
    pattern_gated: list[int] = field(default_factory=list)  # gate output per step
    transitions: list[dict] = field(default_factory=list)  # {"frame","from","to","reason"}
    # semantic commitments, one per accepted transition (and reset)
    commitments: list[dict] = field(default_factory=list)
    # {"frame", "subtask_index", "target", "role", "instruction"}; target None: plan done
    # latency
    timings: list[StepTiming] = field(default_factory=list)
    # perception bookkeeping (hint.semantics.Perception.report(): privileged, failures, calls)
    perception: dict = field(default_factory=dict)
    # run bookkeeping
    # per plan item, how near its arm's gripper came (hint.eval.reach): {"object", "arm",
    # "min_xy_mm", "min_z_mm"}; empty for records written before it existed
    reach: list[dict] = field(default_factory=list)
    error: str | None = None  # set when the episode crashed; outcome fields are then empty
    video: str | None = None  # path of the episode video, relative to the report folder
    wall_s: float = 0.0
    # "policy" / "router" -> digest of its checkpoint files (hint.eval.runner.weight_digests):
    # a rerun into the same folder reuses an episode only when they still match
    weights: dict[str, str] = field(default_factory=dict)

    def as_dict(self) -> dict:
        return asdict(self)

    @classmethod
    def from_dict(cls, d: dict) -> TrialRecord:
        known = {f.name for f in fields(cls)}
        unknown = sorted(set(d) - known)
        if unknown:
            raise ValueError(f"trial record has unknown fields {unknown}; known: {sorted(known)}")
        d = dict(d)
        d["timings"] = [
            t if isinstance(t, StepTiming) else StepTiming(**t) for t in d.get("timings", [])
        ]
        return cls(**d)
