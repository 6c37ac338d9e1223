"""How far from the demonstrated grasp point a trained tiny_vla puts the gripper, open loop.

On the policy's own training frames (its run's frame cache), at the 3 frames before each
demonstrated grasp closes (the arm already above the object), compare the chunk's 4th
action (the grasp) with the demonstration's, in x-y. ``ee`` runs only. This is the probe
behind docs/tiny_vla.md "Acting relative to the end effector":

    .venv/bin/python benchmarks/tiny_vla_grasp_error.py OUT/runs/sorting_hint
"""

from __future__ import annotations

import argparse
import contextlib
import json
from pathlib import Path

import numpy as np
import torch

from hint.bench.ik import EE_DIM_PER_ARM
from hint.data.schema import TARGET_XY_KEY

LEAD = 3  # frames before the gripper command drops below half open


def grasp_frames(action: np.ndarray, episode_end: np.ndarray, limit: int) -> list[tuple[int, int]]:
    """(frame, arm) pairs LEAD frames before a demonstrated grasp (ee layout: 5 per arm)."""
    out = []
    for t in range(len(action) - LEAD):
        for arm, col in enumerate(range(EE_DIM_PER_ARM - 1, action.shape[1], EE_DIM_PER_ARM)):
            if action[t, col] > 0.5 > action[t + LEAD, col] and t + LEAD < episode_end[t]:
                out.append((t, arm))
    return out[:limit]


class OpenLoop:
    """A trained run's policy on its own frame cache: ``predict(idx)`` gives the predicted
    and demonstrated action chunks (absolute ee actions, (n, chunk, A)) of frames ``idx``."""

    def __init__(self, run: Path, cache: Path | None = None):
        from lerobot.policies.factory import make_pre_post_processors

        from hint.injection.adapters.tiny_vla import TinyVLAInjector
        from hint.policies.tiny_vla import TinyVLAPolicy
        from hint.policies.tiny_vla.data import WITH_PRIOR, FrameCache

        ckpt = run / "checkpoints" / "last" / "pretrained_model"
        self.policy = TinyVLAPolicy.from_pretrained(ckpt).eval()
        if self.policy.config.action_space != "ee":
            raise SystemExit(
                f"{ckpt} acts in {self.policy.config.action_space} space; this probe is for ee"
            )
        self.pre, self.post = make_pre_post_processors(
            self.policy.config, pretrained_path=str(ckpt)
        )
        self.cache = cache or next(
            p for p in (run / "cache", run / "cache" / "0") if (p / "cache.json").is_file()
        )
        self.frames = FrameCache(self.cache)
        # the text the run trained on: the episode's instruction or each frame's subtask
        # prompt (`--prompt subtask`; the cache must have them, as its training wrote)
        self.prompt = getattr(self.policy.config, "prompt", "episode")
        variant = json.loads((run / "train_config.json").read_text())["variant"]
        self.with_prior = self.frames.prior is not None and WITH_PRIOR[variant]
        self.injector = (
            TinyVLAInjector(self.policy, None, None, alpha=1.0, skip_zero=True)
            if self.with_prior
            else None
        )

    def predict(self, idx: np.ndarray, batch: int = 24) -> tuple[np.ndarray, np.ndarray]:
        out = self.outputs(idx, batch)
        return out["pred"], out["true"]

    def outputs(self, idx: np.ndarray, batch: int = 24, edit_task=None) -> dict[str, np.ndarray]:
        """Frames ``idx`` (sorted, as FrameCache.batch returns them) through the policy:
        ``pred`` / ``true`` absolute action chunks (n, chunk, A), ``queries`` the action-query
        outputs (n, chunk, d), ``keypoint0`` keypoint 0 of every view (n, V, 2; with
        keypoints on) and, when the cache has them, ``target_xy`` (n, V, 2).
        ``edit_task(text) -> text`` changes each frame's prompt first (a counterfactual)."""
        policy = self.policy
        idx = np.sort(np.asarray(idx))
        parts: dict[str, list] = {
            k: [] for k in ("pred", "true", "queries", "keypoint0", "target_xy")
        }
        for i in range(0, len(idx), batch):
            raw, priors = self.frames.batch(
                idx[i : i + batch], policy.config.chunk_size, self.with_prior, prompt=self.prompt
            )
            if edit_task is not None:
                raw["task"] = [edit_task(t) for t in raw["task"]]
            xy = raw.pop(TARGET_XY_KEY, None)  # a training-only input
            with torch.inference_mode(), self.prior_applied(priors):
                inputs = policy._inputs(self.pre(raw))
                prefix = policy.model.prefix(*inputs)  # the vision stack once
                if policy.config.action_head == "flow":  # a sample, from fixed noise
                    act = policy.model.integrate(prefix, torch.Generator().manual_seed(i))
                    # the query outputs at the end of the integration (t = 1)
                    queries = policy.model.decode(prefix, act, torch.ones(len(act)))[1]
                else:
                    act, queries = policy.model.decode(prefix)
                parts["pred"].append(self.post(act).numpy())
                if prefix[4] is not None:
                    parts["keypoint0"].append(prefix[4].numpy())
            parts["queries"].append(queries.numpy())
            parts["true"].append(raw["action"].numpy())
            if xy is not None:
                parts["target_xy"].append(xy.numpy())
        return {k: np.concatenate(v) for k, v in parts.items() if v}

    def chunk(self, raw: dict, priors: dict) -> np.ndarray:
        """The absolute action chunks (n, chunk, A) for a FrameCache batch (its inputs may
        be edited first), with the prior when the run's variant takes one."""
        raw = {k: v for k, v in raw.items() if k != TARGET_XY_KEY}  # a training-only input
        with torch.inference_mode(), self.prior_applied(priors):
            chunk = self.policy.predict_action_chunk(self.pre(raw))
        return self.post(chunk).numpy()

    @contextlib.contextmanager
    def prior_applied(self, priors: dict):
        """The run's prior on every forward inside (a no-op for base / highlight runs)."""
        if self.injector is None:
            yield
            return
        with self.injector, self.injector.step(priors):
            yield


def ee_probe(args: argparse.Namespace) -> OpenLoop:
    """The probe of ``run_parser``'s arguments, on a cache that has the measured ee pose."""
    torch.set_num_threads(args.threads)
    probe = OpenLoop(args.run, args.cache)
    if probe.frames.ee_pose is None:
        raise SystemExit(f"{probe.cache} has no observation.ee_pose (collect with hint bench)")
    return probe


def run_parser(doc: str) -> argparse.ArgumentParser:
    """The open-loop probes' shared arguments: RUN, --cache, --threads."""
    ap = argparse.ArgumentParser(description=doc, formatter_class=argparse.RawTextHelpFormatter)
    ap.add_argument("run", type=Path, help="a `hint train-policy --policy tiny_vla` run folder")
    ap.add_argument(
        "--cache", type=Path, default=None, help="frame cache (RUN/cache or RUN/cache/0)"
    )
    ap.add_argument("--threads", type=int, default=1)
    return ap


def sampling_probe(doc: str, frames: int) -> tuple[argparse.Namespace, OpenLoop]:
    """The command line of a probe that scores a random sample of a run's cached frames
    (RUN, --cache, --threads, --frames, --seed), parsed, and the run's OpenLoop."""
    ap = run_parser(doc)
    ap.add_argument("--frames", type=int, default=frames, help=f"frames to sample ({frames})")
    ap.add_argument("--seed", type=int, default=0)
    args = ap.parse_args()
    torch.set_num_threads(args.threads)
    return args, OpenLoop(args.run, args.cache)


def sample_frames(pool: np.ndarray, args: argparse.Namespace) -> np.ndarray:
    """``args.frames`` of ``pool`` (frame indices), drawn with ``args.seed``, sorted."""
    rng = np.random.default_rng(args.seed)
    return np.sort(rng.choice(pool, min(args.frames, len(pool)), replace=False))


def main() -> None:
    ap = run_parser(__doc__)
    ap.add_argument("--frames", type=int, default=120, help="grasps to probe (120)")
    ap.add_argument(
        "--band",
        type=float,
        nargs=2,
        default=None,
        metavar=("LO", "HI"),
        help="also split the grasps by where they are: |x| of the demonstrated grasp point "
        "within [LO, HI] m (e.g. 0.155 0.24, the middle of a sorting item region) or not",
    )
    args = ap.parse_args()
    torch.set_num_threads(args.threads)
    probe = OpenLoop(args.run, args.cache)
    frames = probe.frames
    picks = grasp_frames(np.asarray(frames.action), np.asarray(frames.episode_end), args.frames)
    arm_of = dict(picks)
    idx = np.array(sorted(arm_of))
    pred, true = probe.predict(idx)
    errors = []
    for j, t in enumerate(idx):
        o = EE_DIM_PER_ARM * arm_of[int(t)]
        errors.append(np.linalg.norm(pred[j, LEAD, o : o + 2] - true[j, LEAD, o : o + 2]))
    e = np.array(errors) * 1000
    print(
        f"{args.run}: {len(e)} grasps, x-y error of the grasp point: median {np.median(e):.1f} mm, "
        f"90th percentile {np.percentile(e, 90):.1f} mm, within 1 cm {np.mean(e < 10):.0%}"
    )
    if args.band:
        lo, hi = sorted(abs(b) for b in args.band)
        x = np.array(
            [abs(true[j, LEAD, EE_DIM_PER_ARM * arm_of[int(t)]]) for j, t in enumerate(idx)]
        )
        for name, sel in (("inside", (x >= lo) & (x <= hi)), ("outside", (x < lo) | (x > hi))):
            if sel.any():
                print(
                    f"  |x| {name} [{lo}, {hi}] m: {sel.sum()} grasps, median "
                    f"{np.median(e[sel]):.1f} mm, within 1 cm {np.mean(e[sel] < 10):.0%}"
                )


if __name__ == "__main__":
    main()
