"""Trial metrics, Wilson intervals and first-cause failure attribution (pure functions).

Metrics (paper, supplement "Metrics, Results, and Statistical Reporting")::

    IS      = (1/N_IS)    sum_i y_i     y_i in {0, 1}       semantic decisions
    Sub.SR  = (1/N_sub)   sum_j s_j     s_j in {0, 0.5, 1}  subtask credits
    Full SR = (1/N_trial) sum_r z_r     z_r in {0, 1}       whole trials

Confidence intervals: two-sided Wilson score intervals. The paper gives them
for Full SR only (binomial trials). For IS and Sub.SR we also give them, on
the pooled counts (successes = sum of y_i or of s_j, n = number of
opportunities). A half credit enters the sum as 0.5: the Wilson formula only
needs p_hat = successes / n, and a credit in {0, 0.5, 1} has a variance no
larger than a Bernoulli variable of the same mean, so treating the credit sum
as binomial is conservative in that respect. It is optimistic in another: the
decisions of one trial are not independent (one early error spoils the rest),
so these intervals are narrower than a trial-clustered interval would be.

First-cause failure attribution (supplement "Failure Analysis"): every trial
gets exactly one of ``success | reason | pick | place | contact``, the
earliest irreversible error. Rules, in the order they are checked (the first
rule that fires decides):

The judged cycles are the first ``len(plan)`` grasp -> release cycles, as in
``hint.bench.scoring``. They are walked in time order; for each one the
*needed* objects are: sorting, every plan object not yet released into its
goal (any order is fine); spelling, the next plan letter not yet placed; peg,
``plan[i]["object"]`` for the i-th cycle. The commitments used are the last
object-role commitment at or before ``t_grasp`` and the last goal-role
commitment at or before ``t_release`` (the commitment frame and the judge's
step share the control-step clock). A run "with HINT" is one that has
commitments; without HINT the commitment checks are skipped.

1. ``reason`` (HINT): the object commitment's target is not a needed object.
2. wrong object grasped (not a needed object): ``pick`` with HINT (the
   committed target was right, the policy took another object); ``reason``
   without HINT (the policy's own target selection was wrong; the paper's
   baseline discussion reads wrong-target grasps as semantic failures).
   With HINT, grasping another *needed* object than the committed one
   (sorting) is ``pick`` only if that cycle then ends wrong (not released
   into its goal with full credit); otherwise the trial goes on.
3. ``reason`` (HINT): the goal commitment of this subtask (the last one
   after the object commitment and before ``t_release``) is not the goal of
   the grasped object.
4. never released (held at the end): ``contact`` on the dexterous subtask
   unless the pattern stream shows it never reached dexterous contact (see
   5), else ``place``.
5. released outside its goal: without HINT, a release into another plan
   goal (a wrong choice of receptacle/slot/block) is ``reason``. Otherwise, on
   the dexterous subtask (peg's second stage, insertion) ``contact`` when the
   cycle reached a dexterous-contact pattern (``pattern_true`` when recorded,
   else ``pattern_gated``) or when no pattern stream was recorded at all; a
   dexterous subtask whose cycle never reached dexterous contact failed in
   transport: ``place``. Every other subtask: ``place`` (transport, ordering,
   release).
6. released in its goal but credit < 1 (spelling face-down, peg block seated
   the wrong way round): ``place`` (orientation); on the dexterous subtask
   ``contact``.
7. fewer judged cycles than subtasks (a subtask never started): ``reason``
   (HINT) when an object commitment after the last judged release targets
   no unfinished subtask's object, or declares the plan done (target None)
   while fewer distinct subtasks than the plan has were ever committed (the
   Task Manager's plan was too short); else ``pick``.
8. every judged cycle was right, yet a credit is below 1 (an object knocked
   out later): ``contact`` for the dexterous subtask, else ``place``.

Contact applies to peg only; sorting and spelling never get it (the report
prints "--"). A crashed episode (``error`` set) has no first cause:
``first_cause`` raises and the report lists it separately.

Commitment targets and plan entries: a target matches plan entry ``e`` for
``key`` ("object" or "goal") when it equals ``e[key]``, ``e[key + "_phrase"]``
or one of ``e[key + "_aliases"]``, so the runner may record entity names or
grounding phrases.
"""

from __future__ import annotations

import math
import re
from collections.abc import Iterable, Mapping, Sequence
from dataclasses import dataclass
from statistics import NormalDist

import numpy as np

from hint.patterns.metrics import confusion_matrix, pattern_sr, switch_events
from hint.patterns.vocabulary import BIMANUAL, Vocabulary
from hint.types import Family, Transition, TransitionReason

CAUSES = ("success", "reason", "pick", "place", "contact")
FAILURE_CAUSES = CAUSES[1:]
TASKS = ("sorting", "spelling", "peg")
NO_LABEL = 0  # pattern_raw / pattern_gated value of a step without a prediction
CONTACT_TASKS = ("peg",)  # tasks with a force-sensitive insertion stage


# ---------------------------------------------------------------- proportions


def _values(values: Iterable, allowed: tuple[float, ...], what: str) -> list[float]:
    out = [float(v) for v in values]
    if not out:
        raise ValueError(f"{what}: no values (need at least one)")
    bad = [v for v in out if v not in allowed]
    if bad:
        raise ValueError(f"{what}: values must be in {set(allowed)}, got {bad[:5]}")
    return out


def intention_score(decisions: Iterable[int]) -> float:
    """IS: the fraction of correct semantic decisions y_i in {0, 1}."""
    v = _values(decisions, (0.0, 1.0), "intention_score(decisions)")
    return sum(v) / len(v)


def subtask_sr(credits: Iterable[float]) -> float:
    """Sub.SR: the mean subtask credit s_j in {0, 0.5, 1}."""
    v = _values(credits, (0.0, 0.5, 1.0), "subtask_sr(credits)")
    return sum(v) / len(v)


def full_sr(outcomes: Iterable[bool | int]) -> float:
    """Full SR: the fraction of trials z_r in {0, 1} (bools accepted) that succeeded."""
    v = _values(outcomes, (0.0, 1.0), "full_sr(outcomes)")
    return sum(v) / len(v)


def wilson_interval(successes: float, n: int, confidence: float = 0.95) -> tuple[float, float]:
    """Two-sided Wilson score interval (lo, hi), as proportions in [0, 1].

    ``successes`` may be a credit sum with halves (Sub.SR); see the module notes.
    """
    if not isinstance(n, int | np.integer) or n <= 0:
        raise ValueError(f"wilson_interval: n must be a positive integer, got {n!r}")
    if not math.isfinite(successes) or not 0 <= successes <= n:
        raise ValueError(f"wilson_interval: successes must be in [0, n={n}], got {successes!r}")
    if not 0 < confidence < 1:
        raise ValueError(f"wilson_interval: confidence must be in (0, 1), got {confidence!r}")
    z = NormalDist().inv_cdf(0.5 + confidence / 2)
    p = successes / n
    z2n = z * z / n
    centre = (p + z2n / 2) / (1 + z2n)
    half = z * math.sqrt(p * (1 - p) / n + z2n / (4 * n)) / (1 + z2n)
    lo, hi = max(0.0, centre - half), min(1.0, centre + half)
    # p = 0 gives lo = 0 and p = 1 gives hi = 1 exactly; float rounding would miss by 1 ulp
    return (0.0 if successes == 0 else lo), (1.0 if successes == n else hi)


def format_ci(successes: float, n: int, confidence: float = 0.95) -> str:
    """The paper's "60.0 [38.7, 78.1]": percentage with its Wilson interval, one decimal."""
    lo, hi = wilson_interval(successes, n, confidence)
    return f"{100 * successes / n:.1f} [{100 * lo:.1f}, {100 * hi:.1f}]"


@dataclass(frozen=True)
class EventCount:
    """Credited successes over opportunities, e.g. ``38.5/44 (87.5%)``."""

    credited: float
    opportunities: int

    def __post_init__(self) -> None:
        if self.opportunities < 0:
            raise ValueError(f"opportunities must be >= 0, got {self.opportunities}")
        if not 0 <= self.credited <= max(self.opportunities, 0):
            raise ValueError(
                f"credited must be in [0, opportunities={self.opportunities}], got {self.credited}"
            )
        if (2 * self.credited) != int(2 * self.credited):
            raise ValueError(f"credited must be a multiple of 0.5, got {self.credited}")

    @property
    def rate(self) -> float:
        return self.credited / self.opportunities if self.opportunities else float("nan")

    def ci(self, confidence: float = 0.95) -> tuple[float, float]:
        return wilson_interval(self.credited, self.opportunities, confidence)

    def __add__(self, other: EventCount) -> EventCount:
        return EventCount(self.credited + other.credited, self.opportunities + other.opportunities)

    def __str__(self) -> str:
        if not self.opportunities:
            return "0/0 (--)"
        c = self.credited
        credited = f"{c:.0f}" if c == int(c) else f"{c:.1f}"  # halves only: 38.5, never 1e+06
        return f"{credited}/{self.opportunities} ({100 * self.rate:.1f}%)"

    @classmethod
    def of(cls, values: Iterable[float]) -> EventCount:
        v = [float(x) for x in values]
        return cls(sum(v), len(v))


# ---------------------------------------------------------------- first cause


def norm_name(name: str) -> str:
    """Case, underscores and punctuation do not matter: "blue_basket" == "Blue basket"."""
    return re.sub(r"\s+", " ", re.sub(r"[^a-z0-9 ]", " ", name.lower().replace("_", " "))).strip()


def _names(entry: Mapping, key: str) -> set[str]:
    names = [entry[key], entry.get(f"{key}_phrase"), *entry.get(f"{key}_aliases", ())]
    return {norm_name(n) for n in names if n}


def _matches(target, entries: Iterable[Mapping], key: str) -> bool:
    """``target``: a phrase / entity name, or a commitment dict (its ``entity``, when the
    phrase was resolved to a scene entity, else its ``target``)."""
    if isinstance(target, Mapping):
        target = target.get("entity") or target.get("target")
    return target is not None and any(norm_name(target) in _names(e, key) for e in entries)


def _last_commitment(
    commitments: Sequence[Mapping], t: int, role: str, after: int = -1
) -> Mapping | None:
    """The last ``role`` commitment in frames (after, t]."""
    best = None
    for c in commitments:
        if (
            after < c["frame"] <= t
            and c.get("role") == role
            and (best is None or c["frame"] >= best["frame"])
        ):
            best = c
    return best


def _reached_dexterous(
    cycle: Mapping, pattern_true: Sequence[int], pattern_gated: Sequence[int], vocab: Vocabulary
) -> bool | None:
    """Did a dexterous-contact pattern occur during the cycle? None: no pattern stream."""
    labels = pattern_true if len(pattern_true) else pattern_gated
    if not len(labels):
        return None
    t0 = cycle["t_grasp"]
    t1 = cycle["t_release"] if cycle.get("t_release") is not None else len(labels) - 1
    window = [int(x) for x in labels[t0 : t1 + 1] if int(x) != NO_LABEL]
    return any(vocab.family(x) is Family.DEXTEROUS_CONTACT for x in window)


def _needed(task: str, plan: Sequence[Mapping], i: int, done: set[str]) -> list[Mapping]:
    """Plan entries a correct i-th judged cycle may serve."""
    if task == "sorting":
        return [e for e in plan if e["object"] not in done]
    if task == "spelling":
        nxt = next((e for e in plan if e["object"] not in done), None)
        return [nxt] if nxt else []
    return [plan[i]] if i < len(plan) else []  # peg: the stages in order


def _contact_or(task: str, entry: Mapping, fallback: str) -> str:
    return "contact" if task in CONTACT_TASKS and entry.get("dexterous", False) else fallback


def first_cause(
    record=None,
    *,
    task: str | None = None,
    plan: Sequence[Mapping] | None = None,
    cycles: Sequence[Mapping] | None = None,
    credits: Sequence[float] | None = None,
    full_success: bool | None = None,
    commitments: Sequence[Mapping] | None = None,
    pattern_true: Sequence[int] = (),
    pattern_gated: Sequence[int] = (),
    vocab: Vocabulary = BIMANUAL,
) -> str:
    """One of ``CAUSES`` for a trial (a ``TrialRecord`` or its fields); rules in the module doc.

    Peg plans mark their second stage dexterous: entries without a ``dexterous``
    key are taken as dexterous when they are the last subtask of a peg plan.
    """
    if record is not None:
        if record.error is not None:
            raise ValueError(
                f"first_cause: episode seed={record.seed} crashed ({record.error}); "
                "crashed episodes have no first cause and are listed separately"
            )
        task, plan, cycles = record.task, record.plan, record.cycles
        credits, full_success = record.credits, record.full_success
        commitments = record.commitments
        pattern_true, pattern_gated = record.pattern_true, record.pattern_gated
    missing = [
        k
        for k, v in (("task", task), ("plan", plan), ("cycles", cycles), ("credits", credits))
        if v is None
    ]
    if missing or full_success is None:
        raise ValueError(
            f"first_cause needs a record or task/plan/cycles/credits/full_success; missing {missing or ['full_success']}"
        )
    if task not in TASKS:
        raise ValueError(f"first_cause: unknown task {task!r}; known: {', '.join(TASKS)}")
    if not plan:
        raise ValueError("first_cause: the plan is empty")
    if len(credits) != len(plan):
        raise ValueError(f"first_cause: {len(credits)} credits for a {len(plan)}-subtask plan")
    if full_success:
        if any(c != 1.0 for c in credits):
            raise ValueError(f"first_cause: full_success with credits {list(credits)}")
        return "success"
    plan = [dict(e) for e in plan]
    if task == "peg" and not any("dexterous" in e for e in plan):
        plan[-1]["dexterous"] = True
    goal_of = {e["object"]: e for e in plan}
    all_goals = {e["goal"] for e in plan}
    hint = bool(commitments)
    commitments = list(commitments or [])
    done: set[str] = set()
    judged = list(cycles)[: len(plan)]
    for i, cyc in enumerate(judged):
        needed = _needed(task, plan, i, done)
        obj_c = _last_commitment(commitments, cyc["t_grasp"], "object") if hint else None
        if obj_c is not None and not _matches(obj_c, needed, "object"):
            return "reason"  # rule 1
        entry = next((e for e in needed if e["object"] == cyc["object"]), None)
        if entry is None:  # rule 2
            return "pick" if hint else "reason"
        t_release = cyc.get("t_release")
        # the policy took another needed object than the committed one (sorting): harmless
        # if that cycle still ends right, else the policy's acquisition error
        deviated = obj_c is not None and not _matches(obj_c, [entry], "object")
        if deviated:
            j = plan.index(entry)
            if t_release is None or cyc.get("place") != entry["goal"] or credits[j] < 1.0:
                return "pick"
        elif hint and t_release is not None:  # rule 3: this subtask's goal commitment
            after = obj_c["frame"] if obj_c is not None else -1
            goal_c = _last_commitment(commitments, t_release, "goal", after)
            if goal_c is not None and not _matches(goal_c, [entry], "goal"):
                return "reason"
        # the insertion stage failed in contact unless the pattern stream shows it never got there
        dexterous = task in CONTACT_TASKS and entry.get("dexterous", False)
        in_contact = (
            dexterous and _reached_dexterous(cyc, pattern_true, pattern_gated, vocab) is not False
        )
        if t_release is None:  # rule 4
            return "contact" if in_contact else "place"
        if cyc.get("place") != entry["goal"]:  # rule 5
            if not hint and cyc.get("place") in all_goals:
                return "reason"
            return "contact" if in_contact else "place"
        j = plan.index(entry)
        if credits[j] < 1.0:  # rule 6
            return _contact_or(task, entry, "place")
        done.add(entry["object"])
    if len(judged) < len(plan):  # rule 7
        last = judged[-1]["t_release"] if judged and judged[-1].get("t_release") is not None else -1
        unfinished = [e for e in plan if e["object"] not in done]
        committed = {c.get("subtask_index") for c in commitments if c.get("target") is not None}
        started = False  # a None commitment before the first target is "not started yet"
        for c in sorted(commitments, key=lambda c: c["frame"]):
            started = started or c.get("target") is not None
            if c["frame"] <= last:
                continue
            if c.get("target") is None:
                if started and len(committed) < len(plan):  # the manager's plan ran out early
                    return "reason"
            elif c.get("role") == "object" and not _matches(c, unfinished, "object"):
                return "reason"
        return "pick"
    for e, s in zip(plan, credits, strict=True):  # rule 8
        if s < 1.0:
            return _contact_or(task, goal_of[e["object"]], "place")
    raise ValueError("first_cause: not a success, but no failed subtask found")  # pragma: no cover


# ---------------------------------------------------------------- routing


def transitions_from_dicts(items: Iterable[Mapping]) -> list[Transition]:
    """``{"frame", "from", "to", "reason"}`` dicts (TrialRecord.transitions) -> Transitions."""
    out = []
    for k, d in enumerate(items):
        try:
            out.append(
                Transition(
                    int(d["from"]), int(d["to"]), int(d["frame"]), TransitionReason(d["reason"])
                )
            )
        except KeyError as e:
            raise ValueError(f"transition {k} lacks key {e}; has {sorted(d)}") from None
    return out


def trial_pattern_sr(
    pattern_true: Sequence[Sequence[int]],
    pattern_pred: Sequence[Sequence[int]],
    vocab: Vocabulary = BIMANUAL,
) -> dict:
    """Pattern SR pooled over trials: per-label recall, their mean, frame accuracy.

    Label 0 (``NO_LABEL``) marks a step without a prediction (the runner's
    record of a router that had not answered yet): it counts as a miss.
    Each trial's prediction (router argmax or gate output) must be as long as
    its ``pattern_true``; trials without ground truth or without a prediction
    are skipped (``trials`` says how many were used).
    """
    true, pred = [], []
    for k, (t, p) in enumerate(zip(pattern_true, pattern_pred, strict=True)):
        if not len(t) or not len(p):
            continue
        if len(t) != len(p):
            raise ValueError(f"trial {k}: {len(t)} true pattern labels but {len(p)} predicted")
        true.append(np.asarray(t, dtype=np.int64))
        pred.append(np.asarray(p, dtype=np.int64))
    if not true:
        return {
            "trials": 0,
            "frames": 0,
            "pattern_sr": {},
            "mean_pattern_sr": float("nan"),
            "frame_accuracy": float("nan"),
        }
    t, p = np.concatenate(true), np.concatenate(pred)
    vocab.validate_labels(t, "pattern_true")
    vocab.validate_labels(p[p != NO_LABEL], "pattern prediction")
    # a step without a prediction (label 0) is a miss for its true label
    made = p != NO_LABEL
    conf = confusion_matrix(t[made], p[made], vocab.num_labels)
    missed = np.bincount(t[~made] - 1, minlength=vocab.num_labels)
    per = pattern_sr(np.hstack([conf, missed[:, None]]))  # rows: true; extra column: none
    valid = [v for v in per.values() if v is not None]
    return {
        "trials": len(true),
        "frames": len(t),
        "no_prediction": int((~made).sum()),
        "pattern_sr": {vocab.pattern(i).name: v for i, v in per.items()},
        "mean_pattern_sr": float(np.mean(valid)),
        "frame_accuracy": float((t == p).mean()),
    }


def trial_switch_sr(
    pattern_true: Sequence[Sequence[int]],
    transitions: Sequence[Sequence[Mapping]],
    k: int = 5,
) -> dict:
    """Switch SR pooled over trials (``switch_events`` per trial; k = gate persistence).

    ``spurious`` counts accepted transitions matched to no true boundary.
    """
    n_bound = n_ok = spurious = 0
    accepted_by: dict[str, int] = {}
    delays: list[int] = []
    for t, tr in zip(pattern_true, transitions, strict=True):
        events = transitions_from_dicts(tr)
        for e in events:
            accepted_by[str(e.reason)] = accepted_by.get(str(e.reason), 0) + 1
        if not len(t):
            continue
        sw = switch_events(np.asarray(t), events, k)
        n_bound += len(sw)
        ok = [s for s in sw if s["switched"]]
        n_ok += len(ok)
        delays += [s["delay"] for s in ok]
        spurious += len(events) - len(ok)
    return {
        "k": k,
        "boundaries": n_bound,
        "switched": n_ok,
        "switch_sr": n_ok / n_bound if n_bound else float("nan"),
        "mean_abs_delay": float(np.mean(np.abs(delays))) if delays else float("nan"),
        "spurious_transitions": spurious,
        "accepted_by": accepted_by,
    }


def commitments_ok(record) -> list[bool]:
    """Per commitment (in frame order): does it follow the ground-truth plan's progression?

    Plan progression, not physical success: a switch is judged on whether the
    Task Manager activated the intended next target, and a subtask the policy
    failed is still over for the manager once its goal phase has ended. The
    i-th distinct ``subtask_index`` committed is plan position i. Spelling and
    peg: its object / goal must be ``plan[i]``'s. Sorting (any order): its
    object must be a plan object not committed at an earlier position, its goal
    the goal of the object committed at this position. ``target`` None ("plan
    done") is right once every plan position has been committed (or before
    any target: nothing started yet). A commitment's ``entity`` (the phrase
    resolved to a scene entity by the runner) is preferred to its ``target``.
    """
    plan = record.plan
    goal_of = {e["object"]: e for e in plan}
    position: dict[object, int] = {}
    used: set[str] = set()  # sorting: plan objects already committed at earlier positions
    obj_at: dict[int, Mapping] = {}
    out = []
    for c in sorted(record.commitments, key=lambda c: c["frame"]):
        target, role = c.get("target"), c.get("role") or "object"
        if target is None:  # before the first target: not started yet; after: "plan done"
            out.append(not position or len(position) >= len(plan))
            continue
        pos = position.setdefault(c.get("subtask_index"), len(position))
        if pos >= len(plan):
            out.append(False)
            continue
        if record.task == "sorting":
            if role == "goal":
                entry = obj_at.get(pos)
                out.append(entry is not None and _matches(c, [entry], "goal"))
                continue
            free = [e for e in plan if e["object"] not in used or obj_at.get(pos) is e]
            entry = next((e for e in free if _matches(c, [e], "object")), None)
            out.append(entry is not None)
            if entry is not None:
                obj_at[pos] = goal_of[entry["object"]]
                used.add(entry["object"])
            continue
        out.append(_matches(c, [plan[pos]], "goal" if role == "goal" else "object"))
    return out


def record_switch_events(record, k: int = 5) -> list[dict]:
    """``switch_events`` for one trial, plus ``target_ok``: the commitment made at the
    matched transition (else the last one before it) names the right target.

    The paper counts a switch only when the transition is detected *and* the
    correct next semantic target is activated; ``target_ok`` is None when the
    trial has no commitments (routing without a Task Manager).
    """
    events = transitions_from_dicts(record.transitions)
    out = switch_events(np.asarray(record.pattern_true), events, k)
    commits = sorted(record.commitments, key=lambda c: c["frame"])
    ok = commitments_ok(record)
    for s in out:
        s["target_ok"] = None
        if s["event"] is None or not commits:
            continue
        f = events[s["event"]].frame
        # the commitment made at the transition, else the one still active then
        at = [i for i, c in enumerate(commits) if c["frame"] == f]
        at = at or [i for i, c in enumerate(commits) if c["frame"] <= f][-1:]
        s["target_ok"] = bool(at) and ok[at[-1]]
    return out


def records_switch_sr(records: Sequence, k: int = 5) -> dict:
    """Switch SR over trials with ground-truth patterns, the paper's way.

    ``switched``: detected boundaries whose transition also activated the right
    target (``target_ok`` not False); ``detected``: the pattern-level count
    alone. Spurious and accepted-by counts as in ``trial_switch_sr``.
    """
    n_bound = detected = switched = spurious = 0
    accepted_by: dict[str, int] = {}
    delays: list[int] = []
    for r in records:
        for t in r.transitions:
            accepted_by[str(t["reason"])] = accepted_by.get(str(t["reason"]), 0) + 1
        if not len(r.pattern_true):
            continue
        ev = record_switch_events(r, k)
        n_bound += len(ev)
        hit = [s for s in ev if s["switched"]]
        detected += len(hit)
        switched += sum(s["target_ok"] is not False for s in hit)
        delays += [s["delay"] for s in hit]
        spurious += len(r.transitions) - len(hit)
    return {
        "k": k,
        "boundaries": n_bound,
        "detected": detected,
        "switched": switched,
        "switch_sr": switched / n_bound if n_bound else float("nan"),
        "mean_abs_delay": float(np.mean(np.abs(delays))) if delays else float("nan"),
        "spurious_transitions": spurious,
        "accepted_by": accepted_by,
    }


def record_variant(record):
    """The trial's HINT-Bench variant, re-sampled from (task, split, setting, seed); None
    when the bench is not importable, the task unknown, or the rebuilt plan is not the
    record's (a different bench version, a hand-built record)."""
    try:
        from hint.bench.tasks import TASKS

        spec = TASKS[record.task]()
        variant = spec.sample(record.seed, record.split, record.setting or spec.settings[0])
    except (ImportError, KeyError, ValueError):
        return None
    if [(s.object, s.goal) for s in variant.plan] != [
        (e["object"], e["goal"]) for e in record.plan
    ]:
        return None
    return variant


def resolve_entities(record) -> bool:
    """Add ``entity`` to each commitment with a target phrase, from the episode's variant.

    HINT-Bench variants are a pure function of (task, split, setting, seed), so
    the scene can be re-sampled without simulating and the planner's phrases
    ("blue basket", "letter C block") resolved to entity names with
    ``hint.bench.oracle.PhraseResolver``. Returns False (record unchanged) when
    that resolver is not available, or the rebuilt variant's plan is not the
    record's (a different bench version, a hand-built record); matching
    then falls back to ``norm_name`` on the phrase. A phrase the scene does
    not know resolves to None (and stays a wrong target).
    """
    todo = [c for c in record.commitments if c.get("target") is not None and "entity" not in c]
    if not todo:
        return True
    variant = record_variant(record)
    if variant is None:
        return False
    from hint.bench.oracle import PhraseResolver

    resolve = PhraseResolver(variant)
    for c in todo:
        c["entity"] = resolve(c["target"])
    return True


def plan_length(record) -> int | None:
    """Subtasks of the trial's plan; for a crashed record without one, the plan of its
    re-sampled HINT-Bench variant (None when that cannot be rebuilt)."""
    if record.plan:
        return len(record.plan)
    try:
        from hint.bench.tasks import TASKS

        spec = TASKS[record.task]()
        return len(spec.sample(record.seed, record.split, record.setting or spec.settings[0]).plan)
    except (ImportError, KeyError, ValueError):
        return None


RELEASE_KINDS = ("own_goal", "other_receptacle", "elsewhere", "held")


def release_counts(records: Sequence) -> dict | None:
    """Where every grasped object went, over all pick-release cycles of a cell's trials
    (not only the judged ones): released into its own plan goal, into another receptacle
    (a basket, plate, slot or block it does not belong in), elsewhere (dropped, slipped,
    let go beside the goal), or still held at the end. ``choice`` is own_goal over the
    releases into any receptacle: which goal the policy chose once it got an object into
    one, apart from whether it could grasp and carry (a policy that cannot tell the
    receptacles apart scores near 1 / number of them). None when no trial has a cycle."""
    counts = dict.fromkeys(RELEASE_KINDS, 0)
    for r in records:
        if r.error is not None:
            continue
        goal_of = {p["object"]: p["goal"] for p in r.plan}
        for c in r.cycles:
            if c.get("t_release") is None:
                counts["held"] += 1
            elif c.get("place") is None:
                counts["elsewhere"] += 1
            elif c["place"] == goal_of.get(c["object"]):
                counts["own_goal"] += 1
            else:
                counts["other_receptacle"] += 1
    cycles = sum(counts.values())
    if not cycles:
        return None
    into = counts["own_goal"] + counts["other_receptacle"]
    lo, hi = wilson_interval(counts["own_goal"], into) if into else (None, None)
    return {
        "cycles": cycles,
        **counts,
        "choice": {
            "credited": counts["own_goal"],
            "opportunities": into,
            "rate": counts["own_goal"] / into if into else None,
            "ci95": [lo, hi],
        },
        "by_nearest": nearest_goal_counts(records),
    }


def _start_xy(record) -> dict | None:
    """Every placed entity's x-y at the start of the trial (None: no variant)."""
    variant = record_variant(record)
    if variant is None:
        return None
    return {p.entity.name: np.asarray(p.pos[:2], dtype=float) for p in variant.placements}


def nearest_goal_counts(records: Sequence) -> dict | None:
    """The spatial shortcut, over the releases into a plan goal: split by whether the
    object's own goal was the goal nearest to where the object started, how many went
    into their own goal. A policy that follows the instruction is right in both rows; one
    that drops each object into the nearest receptacle is right when its own is the
    nearest and wrong otherwise. Only goals that are not themselves plan objects count
    (peg's block is both), and only trials with at least two of them whose start
    positions are known (a re-sampled variant); None when no release qualifies."""
    rows = {"nearest": [0, 0], "farther": [0, 0]}  # [own goal, releases]
    for r in records:
        if r.error is not None or not r.cycles:
            continue
        goal_of = {p["object"]: p["goal"] for p in r.plan}
        goals = [g for g in dict.fromkeys(goal_of.values()) if g not in goal_of]
        xy = _start_xy(r) if len(goals) >= 2 else None
        if xy is None or not all(g in xy for g in goals):
            continue
        for c in r.cycles:
            obj = c["object"]
            if c.get("t_release") is None or c.get("place") not in goals or obj not in xy:
                continue
            nearest = min(goals, key=lambda g: float(np.linalg.norm(xy[g] - xy[obj])))
            row = rows["nearest" if goal_of.get(obj) == nearest else "farther"]
            row[0] += int(c["place"] == goal_of.get(obj))
            row[1] += 1
    if not any(n for _, n in rows.values()):
        return None
    return {k: {"own_goal": a, "releases": n} for k, (a, n) in rows.items()}
