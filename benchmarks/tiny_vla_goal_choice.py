"""Where does a trained tiny_vla carry a sorting item: to its own basket or the nearest?

Closed loop, the base policy drops items into the basket nearest to where they started
(`hint eval`'s "Where grasped objects went": own goal the nearest 18/19, farther 8/25
over its easy and mixed trials). This probe asks the same of its predictions on
demonstration frames, open loop, to tell a policy that does not know the goal from one
whose actions do not use what it knows:

- every ``transport_contact`` run of a HINT-Bench sorting dataset carries one item; its
  goal is the basket nearest to the moving hand at the run's last frame (the release);
- on the run's frames where the demonstrated chunk's end (1 s ahead) is at least
  ``--margin`` closer to the goal than to the other basket, the **actions** chose the
  goal if the predicted chunk's end is closer to it too;
- the **target head** (runs trained with ``--target-loss``) chose the goal if its
  overhead-view estimate is nearer the goal's image position than the other basket's
  (each basket's image position: the median true target centre over the frames where it
  is the goal, in the same view);
- both split by whether the goal is the basket nearer to the hand at the run's first
  frame (where the item was picked), the closed loop's shortcut, and by the run's first
  second (the lift, where the basket is chosen: a policy that does not know the goal can
  still follow a carry already under way) against the rest.

``--swap-colours`` runs the frames again with "blue" and "red" exchanged in the prompt
(the episode's instruction, or the subtask prompt of a ``--prompt subtask`` run): a policy
whose carry reads the basket's colour from the text then heads to the other basket, one
that ignores the text to the same one; printed: how often the actions still head to the
demonstration's goal, and the median shift of the chunk's end between the two prompts.

The baskets' positions come from each episode's re-sampled variant (its seed in the
collect log, ``meta/hint_episodes.jsonl``; a rendered copy has no log, so give the raw
dataset with ``--episodes-from``).

    PYTHONPATH=src:benchmarks .venv/bin/python benchmarks/tiny_vla_goal_choice.py RUN \\
        --cache RUN/cache/0 --episodes-from OUT/data/sorting_id_easy
"""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import torch

from hint.bench.ik import EE_DIM_PER_ARM
from hint.patterns.vocabulary import BIMANUAL
from tiny_vla_action_error import pattern_labels
from tiny_vla_grasp_error import OpenLoop, run_parser

TRANSPORT = next(p.id for p in BIMANUAL.patterns if p.name == "transport_contact")
STEPS = 10  # the chunk's last action: 1 s ahead at 10 Hz
EARLY = 10  # a run's first second: the lift, where the choice of basket is made
OVERHEAD = "observation.images.global"  # the view whose target estimate is scored


def episode_variants(root: Path) -> list:
    """The sorting variant of every dataset episode, in dataset order."""
    from hint.bench.collect import read_episode_log
    from hint.bench.tasks import TASKS

    log = [r for r in read_episode_log(root) if r["written"]]
    if not log:
        raise SystemExit(f"{root} has no collect log (meta/hint_episodes.jsonl): --episodes-from")
    info = json.loads((root / "meta" / "info.json").read_text())
    task = TASKS["sorting"]()
    out = []
    for r in sorted(log, key=lambda r: r["episode_index"]):
        if len(r.get("segments", [None])) != 1:
            raise SystemExit(f"{root}: takeover episodes with several segments are not handled")
        v = r["variant"]
        out.append(task.sample(v["seed"], v["split"], v["setting"]))
    if len(out) != info["total_episodes"]:
        raise SystemExit(
            f"{root}: the log has {len(out)} episodes, the dataset {info['total_episodes']}"
        )
    return out


def basket_xy(variant) -> dict[str, np.ndarray]:
    return {
        p.entity.name: np.asarray(p.pos[:2], dtype=float)
        for p in variant.placements
        if p.entity.name.endswith("_basket")
    }


def nearest(baskets: dict[str, np.ndarray], xy: np.ndarray) -> str:
    return min(baskets, key=lambda n: float(np.linalg.norm(baskets[n] - xy)))


def transport_runs(labels: np.ndarray, episode_end: np.ndarray) -> list[np.ndarray]:
    """Frame indices of each contiguous transport run inside one episode."""
    runs, start = [], None
    for i, lab in enumerate(labels):
        boundary = i > 0 and episode_end[i] != episode_end[i - 1]
        if start is not None and (lab != TRANSPORT or boundary):
            runs.append(np.arange(start, i))
            start = None
        if lab == TRANSPORT and start is None:
            start = i
    if start is not None:
        runs.append(np.arange(start, len(labels)))
    return runs


def main() -> None:
    ap = run_parser(__doc__)
    ap.add_argument(
        "--episodes-from", type=Path, default=None, help="raw dataset (its collect log)"
    )
    ap.add_argument("--margin", type=float, default=0.05, help="metres (0.05)")
    ap.add_argument(
        "--swap-colours",
        action="store_true",
        help="also predict with 'blue' and 'red' exchanged in the prompt (does the text move "
        "the carry?)",
    )
    args = ap.parse_args()
    torch.set_num_threads(args.threads)
    probe = OpenLoop(args.run, args.cache)
    frames = probe.frames
    if frames.ee_pose is None:
        raise SystemExit(f"{probe.cache} has no observation.ee_pose (collect with hint bench)")
    root = Path(frames.meta["dataset"])
    variants = episode_variants(args.episodes_from or root)
    labels = frames.pattern if frames.pattern is not None else pattern_labels(probe.cache)
    labels = np.asarray(labels).astype(int)
    ends = np.asarray(frames.episode_end)
    episode_of = np.searchsorted(np.unique(ends), ends)  # frame -> dataset episode
    ee = np.asarray(frames.ee_pose)
    arms = ee.shape[1] // EE_DIM_PER_ARM
    hand = ee.reshape(len(ee), arms, EE_DIM_PER_ARM)[:, :, :2]

    picked, goal_of, near_start, early = [], [], [], []
    for run in transport_runs(labels, ends):
        if len(run) < 3:
            continue
        b = basket_xy(variants[episode_of[run[0]]])
        if len(b) != 2:
            raise SystemExit(f"episode {episode_of[run[0]]} has {len(b)} baskets; this needs 2")
        arm = int(np.linalg.norm(hand[run[-1]] - hand[run[0]], axis=-1).argmax())  # the mover
        goal = nearest(b, hand[run[-1], arm])
        other = next(n for n in b if n != goal)
        for k, i in enumerate(run):
            picked.append((i, arm))
            early.append(k < EARLY)
            goal_of.append((b[goal], b[other]))
            near_start.append(goal == nearest(b, hand[run[0], arm]))
    if not picked:
        raise SystemExit(f"{probe.cache}: no transport_contact runs")
    idx = np.array([i for i, _ in picked])
    arm = np.array([a for _, a in picked])
    out = probe.outputs(idx)
    n = len(idx)
    pred = out["pred"][:, STEPS - 1].reshape(n, arms, EE_DIM_PER_ARM)[np.arange(n), arm, :2]
    true = out["true"][:, STEPS - 1].reshape(n, arms, EE_DIM_PER_ARM)[np.arange(n), arm, :2]
    goal_xy = np.array([g for g, _ in goal_of])
    other_xy = np.array([o for _, o in goal_of])
    d = lambda p, q: np.linalg.norm(p - q, axis=-1)  # noqa: E731
    clear = d(true, other_xy) - d(true, goal_xy) >= args.margin
    act_right = d(pred, goal_xy) < d(pred, other_xy)
    near_start = np.array(near_start)

    head_right = None
    if probe.policy.model.target_head is not None and "target_xy" in out:
        with torch.inference_mode():
            guess = probe.policy.model.target_head(torch.from_numpy(out["queries"]).mean(1))
        cameras = list(probe.policy.model.cameras)
        top = cameras.index(OVERHEAD)
        guess = guess.numpy().reshape(n, len(cameras), 2)[:, top]
        centre = out["target_xy"][:, top]
        # a basket's image position: the median true centre over the frames where the
        # goal stood at that slot (the colours swap between scenes, the slots do not)
        slot = [tuple(np.round(g, 3)) for g in goal_xy]
        img = {k: np.nanmedian(centre[[x == k for x in slot]], axis=0) for k in set(slot)}
        if len(img) == 2:
            gi = np.array([img[k] for k in slot])
            oi = np.array([img[tuple(np.round(o, 3))] for o in other_xy])
            head_right = d(guess, gi) < d(guess, oi)

    print(
        f"{args.run} on {probe.cache}: {n} transport frames of {len(set(episode_of[idx]))} "
        f"episodes; {int(clear.sum())} where the demonstration heads clearly (>= "
        f"{args.margin * 100:.0f} cm) to its goal"
    )
    early = np.array(early)
    print("| goal basket | frames | actions head to the goal | target head nearer the goal |")
    print("|---|---:|---:|---:|")
    for when, w in ((f"first {EARLY} frames", early), ("later frames", ~early)):
        for name, m in (
            ("nearer to where the item was picked", near_start),
            ("farther", ~near_start),
        ):
            mc = m & w & clear
            acts = f"{int(act_right[mc].sum())}/{int(mc.sum())}" if mc.any() else "--"
            head = (
                "--"
                if head_right is None or not mc.any()
                else f"{int(head_right[mc].sum())}/{int(mc.sum())}"
            )
            print(f"| {when}: {name} | {int(mc.sum())} | {acts} | {head} |")
    if args.swap_colours:
        swapped = probe.outputs(idx, edit_task=swap_colours)["pred"][:, STEPS - 1]
        swapped = swapped.reshape(n, arms, EE_DIM_PER_ARM)[np.arange(n), arm, :2]
        still = d(swapped, goal_xy) < d(swapped, other_xy)
        shift = 1000 * d(swapped, pred)
        print(
            f"prompt with blue <-> red ({probe.prompt} prompts): actions head to the "
            f"demonstration's goal {int(still[clear].sum())}/{int(clear.sum())} (true prompt "
            f"{int(act_right[clear].sum())}/{int(clear.sum())}); the chunk's end moves a "
            f"median {np.median(shift[clear]):.0f} mm (p90 {np.percentile(shift[clear], 90):.0f});"
            f" the baskets are {1000 * np.median(d(goal_xy, other_xy)):.0f} mm apart"
        )


def swap_colours(text: str) -> str:
    """The prompt with the words blue and red exchanged."""
    words = {"blue": "red", "red": "blue"}
    return " ".join(words.get(w, w) for w in text.split(" "))


if __name__ == "__main__":
    main()
