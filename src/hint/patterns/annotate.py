"""Auto-annotation of pattern segments from gripper, effort and speed signals.

The paper labels patterns by hand and names that as a limitation. The
annotation is anchored to observable events (stable grasp, release,
sustained fixture contact, final approach), and each of those has a
proprioceptive signature, so we propose segments from them:

- grasp force on a gripper above a threshold          -> holding (transport)
- holding + arm effort above a second threshold       -> dexterous contact
- the final approach before a grasp starts at the last
  end-effector speed minimum before the grasp onset    -> pre-contact
- everything else                                     -> free move

Thresholds are calibrated per dataset with a two-class (Otsu) split of each
signal, so no units need to be known; a split whose classes are not well
separated means "this dataset has no such phase". The proposals come with an
agreement report against manual labels (frame accuracy, boundary error in
frames) so they can be checked before training.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass, field

import numpy as np

from hint.patterns.labels import boundaries, labels_to_segments
from hint.patterns.vocabulary import BIMANUAL, Vocabulary


@dataclass(frozen=True)
class StateLayout:
    """Where each arm's joints and gripper are in state/effort vectors."""

    arm_joints: tuple[tuple[int, ...], ...] = ((0, 1, 2, 3, 4, 5), (7, 8, 9, 10, 11, 12))
    grippers: tuple[int, ...] = (6, 13)

    def __post_init__(self) -> None:
        if len(self.arm_joints) != len(self.grippers):
            raise ValueError("one gripper index per arm is needed")

    @property
    def arms(self) -> int:
        return len(self.grippers)

    @classmethod
    def aloha(cls) -> StateLayout:
        """LeRobot's ALOHA convention: [left 6 joints, left gripper, right 6, right gripper]."""
        return cls()

    @classmethod
    def single_arm(cls, joints: int = 6) -> StateLayout:
        return cls(arm_joints=(tuple(range(joints)),), grippers=(joints,))


@dataclass
class Signals:
    """Per-arm signals of one episode, each (T, arms)."""

    aperture: np.ndarray
    grip_force: np.ndarray
    arm_effort: np.ndarray
    speed: np.ndarray

    def __len__(self) -> int:
        return len(self.speed)


def extract_signals(
    state: np.ndarray, effort: np.ndarray, fps: float, layout: StateLayout | None = None
) -> Signals:
    """Signals from ALOHA-style state/effort; speed is the arm's joint-speed norm,
    a proxy for end-effector speed that needs no kinematic model."""
    layout = layout or StateLayout.aloha()
    state, effort = np.asarray(state, np.float64), np.asarray(effort, np.float64)
    width = max(max(j) for j in layout.arm_joints) + 1
    for name, arr in (("state", state), ("effort", effort)):
        if arr.ndim != 2 or arr.shape[1] < max(width, max(layout.grippers) + 1):
            raise ValueError(f"{name} of shape {arr.shape} does not fit layout {layout}")
    vel = np.gradient(state, 1.0 / fps, axis=0) if len(state) > 1 else np.zeros_like(state)
    speed = np.stack([np.linalg.norm(vel[:, list(j)], axis=1) for j in layout.arm_joints], 1)
    arm_eff = np.stack([np.linalg.norm(effort[:, list(j)], axis=1) for j in layout.arm_joints], 1)
    g = list(layout.grippers)
    return Signals(
        aperture=state[:, g],
        grip_force=np.abs(effort[:, g]),
        arm_effort=arm_eff,
        speed=_smooth(speed, 3),
    )


def _smooth(x: np.ndarray, width: int) -> np.ndarray:
    if width <= 1 or len(x) < width:
        return x
    kernel = np.ones(width) / width
    pad = width // 2
    xp = np.pad(x, ((pad, width - 1 - pad), (0, 0)), mode="edge")
    return np.stack([np.convolve(xp[:, a], kernel, mode="valid") for a in range(x.shape[1])], 1)


def otsu_threshold(values: np.ndarray, min_separation: float = 3.5) -> float | None:
    """Threshold of the best two-class split, or None if the classes overlap.

    ``min_separation`` is the required gap between class means in units of
    the pooled within-class standard deviation.
    """
    v = np.sort(np.asarray(values, np.float64).ravel())
    v = v[np.isfinite(v)]
    if len(v) < 4 or v[0] == v[-1]:
        return None
    n = len(v)
    csum = np.cumsum(v)
    csq = np.cumsum(v * v)
    k = np.arange(1, n)  # split after k items
    m0, m1 = csum[:-1] / k, (csum[-1] - csum[:-1]) / (n - k)
    between = k * (n - k) * (m0 - m1) ** 2
    i = int(np.argmax(between))
    var0 = csq[i] / k[i] - m0[i] ** 2
    var1 = (csq[-1] - csq[i]) / (n - k[i]) - m1[i] ** 2
    pooled = np.sqrt(max((k[i] * var0 + (n - k[i]) * var1) / n, 1e-12))
    if (m1[i] - m0[i]) / pooled < min_separation:
        return None
    return float((v[i] + v[i + 1]) / 2)


@dataclass(frozen=True)
class AnnotatorConfig:
    max_pre_contact_s: float = 2.0  # how far back the final approach may start
    min_pre_contact_frames: int = 2
    min_hold_frames: int = 2
    min_dexterous_frames: int = 3
    min_segment_frames: int = 2  # shorter runs are merged into their predecessor
    # Otsu class separation in pooled std to accept a phase; a unimodal Gaussian
    # splits at 2.65, so 3.5 means "clearly two levels".
    separation: float = 3.5


@dataclass
class Calibration:
    grip: float | None  # grasp-force threshold (None: no grasps detected)
    dexterous: float | None  # arm-effort threshold while holding (None: no such phase)
    notes: list[str] = field(default_factory=list)


def calibrate(signals: Sequence[Signals], cfg: AnnotatorConfig = AnnotatorConfig()) -> Calibration:
    """Dataset-level thresholds from all episodes at once."""
    grip = otsu_threshold(np.concatenate([s.grip_force.ravel() for s in signals]), cfg.separation)
    notes = []
    if grip is None:
        notes.append("grasp force shows no two-level structure: no holding phases proposed")
        return Calibration(None, None, notes)
    held = np.concatenate([s.arm_effort[s.grip_force > grip] for s in signals])
    dex = otsu_threshold(held, cfg.separation) if held.size else None
    if dex is None:
        notes.append("arm effort while holding is unimodal: no dexterous-contact phases proposed")
    return Calibration(grip, dex, notes)


def _runs(mask: np.ndarray) -> list[tuple[int, int]]:
    """Inclusive (start, end) of True runs."""
    m = np.concatenate([[False], mask.astype(bool), [False]])
    d = np.diff(m.astype(np.int8))
    return list(zip(np.flatnonzero(d == 1), np.flatnonzero(d == -1) - 1, strict=True))


def _drop_short(mask: np.ndarray, min_len: int) -> np.ndarray:
    out = mask.copy()
    for s, e in _runs(mask):
        if e - s + 1 < min_len:
            out[s : e + 1] = False
    return out


def _label_ids(vocab: Vocabulary, arms: int) -> dict[str, list[int]]:
    """Which vocabulary ids mean pre-contact / dexterous per arm, and transport."""
    by = {"pre_contact": [], "dexterous_contact": [], "transport_contact": []}
    for p in vocab.patterns:
        if p.family.slug in by:
            by[p.family.slug].append(p.id)
    if len(by["pre_contact"]) != arms:
        raise ValueError(
            f"vocabulary '{vocab.name}' has {len(by['pre_contact'])} wrist sides, "
            f"the state layout {arms} arms"
        )
    return by


def annotate_episode(
    sig: Signals,
    fps: float,
    cal: Calibration,
    vocab: Vocabulary = BIMANUAL,
    cfg: AnnotatorConfig = AnnotatorConfig(),
) -> np.ndarray:
    """Proposed per-frame labels for one episode."""
    T, arms = sig.speed.shape
    ids = _label_ids(vocab, arms)
    labels = np.ones(T, dtype=np.int64)  # free move by default
    if cal.grip is None:
        return labels
    max_pre = max(round(cfg.max_pre_contact_s * fps), cfg.min_pre_contact_frames)
    holding_any = np.zeros(T, bool)
    holds = []
    for a in range(arms):
        held = _drop_short(sig.grip_force[:, a] > cal.grip, cfg.min_hold_frames)
        holding_any |= held
        holds += [(s, e, a) for s, e in _runs(held)]
    for s, e, a in sorted(holds):
        labels[s : e + 1] = ids["transport_contact"][0]
        if cal.dexterous is not None:
            dex = sig.arm_effort[s : e + 1, a] > cal.dexterous
            dex = _drop_short(dex, cfg.min_dexterous_frames)
            labels[s : e + 1][dex] = ids["dexterous_contact"][a]
        # Final approach: back from the grasp onset to the last speed minimum.
        lo = max(0, s - max_pre)
        while lo < s and holding_any[lo:s].any():  # do not reach into an earlier hold
            lo += 1
        v = sig.speed[:, a]
        start = lo
        for t in range(s - cfg.min_pre_contact_frames, lo, -1):
            if v[t] <= v[t - 1] and v[t] <= v[t + 1]:  # the latest speed minimum
                start = t + 1  # the minimum ends the free move; the approach follows
                break
        start = max(lo, min(start, s - cfg.min_pre_contact_frames))
        labels[start:s][~holding_any[start:s]] = ids["pre_contact"][a]
    return _merge_short(labels, cfg.min_segment_frames, vocab)


def _merge_short(labels: np.ndarray, min_len: int, vocab: Vocabulary) -> np.ndarray:
    out = labels.copy()
    segs = labels_to_segments(out, vocab)
    for i, seg in enumerate(segs):
        if seg.length < min_len and i > 0:
            out[seg.start : seg.end + 1] = out[seg.start - 1]
    return out


def agreement(
    proposed: Sequence[np.ndarray], reference: Sequence[np.ndarray], vocab: Vocabulary = BIMANUAL
) -> dict:
    """Frame accuracy and boundary error (frames) of proposals vs manual labels.

    Each reference boundary is matched to the nearest proposed boundary that
    enters the same label; unmatched reference boundaries are "missed",
    unmatched proposed ones "extra".
    """
    if len(proposed) != len(reference):
        raise ValueError(f"{len(proposed)} proposed vs {len(reference)} reference episodes")
    correct = total = 0
    errors: list[int] = []
    missed = extra = 0
    per_label = np.zeros((vocab.num_labels, 2), np.int64)  # correct, support
    for p, r in zip(proposed, reference, strict=True):
        if len(p) != len(r):
            raise ValueError(f"episode lengths differ: {len(p)} proposed vs {len(r)} reference")
        correct += int((p == r).sum())
        total += len(r)
        for lab in range(1, vocab.num_labels + 1):
            m = r == lab
            per_label[lab - 1] += [int((p[m] == lab).sum()), int(m.sum())]
        pb, rb = boundaries(p), boundaries(r)
        used = set()
        for t, _, to in rb:
            cands = [
                (abs(pt - t), i) for i, (pt, _, pto) in enumerate(pb) if pto == to and i not in used
            ]
            if cands:
                d, i = min(cands)
                used.add(i)
                errors.append(d)
            else:
                missed += 1
        extra += len(pb) - len(used)
    return {
        "episodes": len(reference),
        "frames": total,
        "frame_accuracy": correct / max(total, 1),
        "per_label_accuracy": {
            vocab.pattern(i + 1).name: (float(c / n) if n else None)
            for i, (c, n) in enumerate(per_label)
        },
        "boundaries": len(errors) + missed,
        "matched_boundaries": len(errors),
        "mean_boundary_error_frames": float(np.mean(errors)) if errors else float("nan"),
        "median_boundary_error_frames": float(np.median(errors)) if errors else float("nan"),
        "missed_boundaries": missed,
        "extra_boundaries": extra,
    }


def annotate_dataset(
    episodes,
    fps: float,
    vocab: Vocabulary = BIMANUAL,
    layout: StateLayout | None = None,
    cfg: AnnotatorConfig = AnnotatorConfig(),
) -> tuple[list[np.ndarray], Calibration]:
    """Proposals for every ``EpisodeArrays`` (needs state and effort)."""
    layout = layout or (
        StateLayout.aloha() if vocab.name == "bimanual" else StateLayout.single_arm()
    )
    signals = []
    for ep in episodes:
        if ep.effort is None:
            raise ValueError("auto-annotation needs observation.effort (grasp force, contact)")
        signals.append(extract_signals(ep.state, ep.effort, fps, layout))
    cal = calibrate(signals, cfg)
    return [annotate_episode(s, fps, cal, vocab, cfg) for s in signals], cal
