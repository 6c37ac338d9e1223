"""Which part of a task's OOD split a policy fails on: the unseen items or the layout.

An OOD split changes several things at once (hint.bench.tasks):

- sorting: the item categories (peach, kiwi, ... never in ID), the layouts (receptacles
  on a diagonal or further apart) and, in ``mixed``, plates of other colours. OOD
  ``easy`` keeps the blue and red baskets; this script uses ``easy``.
- spelling: the words, letters and block colours (``*_OOD`` in hint.bench.tasks.spelling)
  and the layout (blocks nearer the robot, slots at the back instead of the front).
- peg: the block colours and their shapes, the instructions (by relation instead of by
  colour) and the layout (fixture at the back, blocks in a front row or a side column).

This runs the first item's pick closed loop (``hint eval``, router, oracle perception) in
each condition on the same seeds and counts, as the report's "Reaching the first item"
table, how often the arm got above the item, down to grasp height, and grasped it:

- ``id``: the ID split (the training distribution);
- ``id-layout+ood-items``: the ID scene with the OOD items (sorting: categories;
  spelling: words, letters and colours; peg: colours, named by colour, with the ID
  colours' shapes) drawn where the ID ones would be;
- ``ood-layout+id-items`` (spelling, peg): the OOD layout with the ID words, letters
  and colours (peg: the ID colours, with the OOD relational instructions and shapes);
- ``ood``: the OOD split.

The swaps replace the sampler's module-level lists in this process only (they are read at
sampling time), hence ``hint eval --workers 1``; they are not bench splits. An ``id`` row
near the report's and a swapped row as bad as ``ood`` says which factor the policy does
not carry over.

    MUJOCO_GL=egl PYTHONPATH=src .venv/bin/python benchmarks/ood_factors.py \\
        checkpoints/tiny_vla_sorting_hint --task sorting --seed 10000 --episodes 10
"""

from __future__ import annotations

import argparse
import contextlib
import tempfile
from collections.abc import Iterator
from pathlib import Path

# per task: condition -> (bench split, {module list: the module list it takes the values
# of, or the values themselves})
SWAPS = {
    "sorting": {
        "id": ("id", {}),
        "id-layout+ood-items": (
            "id",
            {"FRUITS_ID": "FRUITS_OOD", "VEGETABLES_ID": "VEGETABLES_OOD"},
        ),
        "ood": ("ood", {}),
    },
    "spelling": {
        "id": ("id", {}),
        "id-layout+ood-items": (
            "id",
            {"WORDS_ID": "WORDS_OOD", "LETTERS_ID": "LETTERS_OOD", "COLOURS_ID": "COLOURS_OOD"},
        ),
        "ood-layout+id-items": (
            "ood",
            {"WORDS_OOD": "WORDS_ID", "LETTERS_OOD": "LETTERS_ID", "COLOURS_OOD": "COLOURS_ID"},
        ),
        "ood": ("ood", {}),
    },
    "peg": {
        "id": ("id", {}),
        "id-layout+ood-items": (
            "id",
            {
                "COLOURS_ID": "COLOURS_OOD",
                # the OOD colours with the ID shapes in order, so that only the look changes
                "SHAPE_OF_ID": {
                    "yellow": "circular",
                    "purple": "rectangular",
                    "orange": "l_shaped",
                },
            },
        ),
        "ood-layout+id-items": ("ood", {"COLOURS_OOD": "COLOURS_ID"}),
        "ood": ("ood", {}),
    },
}
SETTING = {"sorting": "easy", "spelling": None, "peg": None}


@contextlib.contextmanager
def swapped_lists(task: str, names: dict[str, str]) -> Iterator[None]:
    """Point the task module's lists ``names`` keys at the values' lists, then restore."""
    import importlib

    module = importlib.import_module(f"hint.bench.tasks.{task}")
    saved = {k: getattr(module, k) for k in names}
    values = {k: getattr(module, v) if isinstance(v, str) else v for k, v in names.items()}
    try:
        for k, v in values.items():
            setattr(module, k, v)
        yield
    finally:
        for k, v in saved.items():
            setattr(module, k, v)


def run_condition(task: str, condition: str, args, out: Path) -> dict:
    from hint.cli import main as hint_main
    from hint.eval.cli import load_trials
    from hint.eval.reach import reach_funnel

    split, names = SWAPS[task][condition]
    argv = ["eval", "--task", task, "--split", split]
    argv += ["--setting", SETTING[task]] if SETTING[task] else []
    argv += ["--episodes", str(args.episodes), "--seed", str(args.seed)]
    argv += ["--policy", args.policy, "--router", args.router, "--image-size", "96"]
    argv += ["--max-steps", str(args.steps), "--workers", "1", "--no-video", "--out", str(out)]
    argv += ["--no-hint"] if args.no_hint else []
    with swapped_lists(task, names):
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
    ap.add_argument("--task", choices=sorted(SWAPS), default="sorting", help="(sorting)")
    ap.add_argument("--seed", type=int, default=10000, help="first seed (10000)")
    ap.add_argument("--episodes", type=int, default=10, help="seeds per condition (10)")
    ap.add_argument("--steps", type=int, default=200, help="control steps per episode (200)")
    ap.add_argument("--no-hint", action="store_true", help="the base row (no highlight/prior)")
    ap.add_argument("--router", default="checkpoints/router")
    ap.add_argument(
        "--conditions",
        nargs="+",
        help="which conditions to run (default: all of the task's; sorting: "
        f"{' '.join(SWAPS['sorting'])}; spelling and peg: {' '.join(SWAPS['spelling'])})",
    )
    args = ap.parse_args()
    if args.episodes < 1 or args.steps < 1:
        ap.error("--episodes and --steps must be at least 1")
    conditions = args.conditions or list(SWAPS[args.task])
    unknown = [c for c in conditions if c not in SWAPS[args.task]]
    if unknown:
        ap.error(f"{args.task} has no condition {unknown}; choose from {list(SWAPS[args.task])}")

    rows = []
    with tempfile.TemporaryDirectory() as tmp:
        for cond in conditions:
            rows.append((cond, run_condition(args.task, cond, args, Path(tmp) / cond)))
    print(
        f"\n{args.task}, first item, {args.episodes} seeds from {args.seed}, {args.steps} "
        f"steps, {'base' if args.no_hint else 'hint'}: {args.policy}"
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
