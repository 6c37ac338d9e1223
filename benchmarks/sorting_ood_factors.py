"""Which part of sorting's OOD split a policy fails on: the unseen items or the layouts.

Sorting's OOD split changes three things at once (hint.bench.tasks.sorting): the item
categories (peach, kiwi, ... never in ID), the layouts (receptacles on a diagonal or
further apart) and, in ``mixed``, plates of other colours for the baskets. OOD ``easy``
keeps the blue and red baskets, so it changes only the first two. This runs the first
item's pick closed loop (``hint eval``, router, oracle perception) in three conditions
on the same seeds and counts, as the report's "Reaching the first item" table, how often
the arm got above the item, down to grasp height, and grasped it:

- ``id``: the ID split (ID items, ID layout; the training distribution);
- ``id-layout+ood-items``: the ID scene with the OOD categories in place of the ID ones
  (the scene sampler's category lists swapped in this process; not a bench split);
- ``ood``: the OOD split (OOD items, OOD layouts).

An ``id`` row near the report's and an ``id-layout+ood-items`` row as bad as ``ood``
says the items, not the layouts, are what the policy does not carry over.

    MUJOCO_GL=egl PYTHONPATH=src .venv/bin/python benchmarks/sorting_ood_factors.py \\
        checkpoints/tiny_vla_sorting_hint --seed 10000 --episodes 10
"""

from __future__ import annotations

import argparse
import contextlib
import tempfile
from collections.abc import Iterator
from pathlib import Path

CONDITIONS = ("id", "id-layout+ood-items", "ood")


@contextlib.contextmanager
def ood_items_in_id_scenes() -> Iterator[None]:
    """The sorting sampler draws the OOD categories where it would draw the ID ones (the
    lists are read at sampling time, so swapping the module's names is enough; it holds
    only in this process, hence ``hint eval --workers 1``)."""
    import hint.bench.tasks.sorting as sorting

    saved = sorting.FRUITS_ID, sorting.VEGETABLES_ID
    sorting.FRUITS_ID, sorting.VEGETABLES_ID = sorting.FRUITS_OOD, sorting.VEGETABLES_OOD
    try:
        yield
    finally:
        sorting.FRUITS_ID, sorting.VEGETABLES_ID = saved


def run_condition(condition: str, args, out: Path) -> dict:
    from hint.cli import main as hint_main
    from hint.eval.cli import load_trials
    from hint.eval.reach import reach_funnel

    split = "ood" if condition == "ood" else "id"
    argv = ["eval", "--task", "sorting", "--split", split, "--setting", "easy"]
    argv += ["--episodes", str(args.episodes), "--seed", str(args.seed)]
    argv += ["--policy", args.policy, "--router", args.router, "--image-size", "96"]
    argv += ["--max-steps", str(args.steps), "--workers", "1", "--no-video", "--out", str(out)]
    argv += ["--no-hint"] if args.no_hint else []
    swap = (
        ood_items_in_id_scenes() if condition == "id-layout+ood-items" else contextlib.nullcontext()
    )
    with swap:
        rc = hint_main(argv)
    if rc:
        raise SystemExit(f"hint eval failed ({rc}) for condition {condition}")
    funnel = reach_funnel(load_trials(out))
    if funnel is None:
        raise SystemExit(f"no reach records in {out}: did every episode crash?")
    return funnel


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawTextHelpFormatter)
    ap.add_argument("policy", help="a pretrained_model folder")
    ap.add_argument("--seed", type=int, default=10000, help="first seed (10000)")
    ap.add_argument("--episodes", type=int, default=10, help="seeds per condition (10)")
    ap.add_argument("--steps", type=int, default=200, help="control steps per episode (200)")
    ap.add_argument("--no-hint", action="store_true", help="the base row (no highlight/prior)")
    ap.add_argument("--router", default="checkpoints/router")
    ap.add_argument(
        "--conditions",
        nargs="+",
        choices=CONDITIONS,
        default=list(CONDITIONS),
        help="which conditions to run (all three)",
    )
    args = ap.parse_args()
    if args.episodes < 1 or args.steps < 1:
        ap.error("--episodes and --steps must be at least 1")

    rows = []
    with tempfile.TemporaryDirectory() as tmp:
        for cond in args.conditions:
            rows.append((cond, run_condition(cond, args, Path(tmp) / cond)))
    print(
        f"\nfirst item, {args.episodes} seeds from {args.seed}, {args.steps} steps, "
        f"{'base' if args.no_hint else 'hint'}: {args.policy}"
    )
    print("| condition | above | descended | grasped | closest x-y (median mm) |")
    print("| --- | ---: | ---: | ---: | ---: |")
    for cond, f in rows:
        n = f["trials"]
        xy = f["median_min_xy_mm"]
        print(
            f"| {cond} | {f['above']}/{n} | {f['descended']}/{n} | {f['grasped']}/{n} | "
            f"{'--' if xy is None else f'{xy:.0f}'} |"
        )


if __name__ == "__main__":
    main()
