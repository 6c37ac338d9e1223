"""How far off the path do recovery demonstrations start their grasps?

For each HINT-Bench ``ee`` dataset given, at the first frame of every grasp descent (a
``pre_contact_left/right`` run that follows a ``free_move`` one) the x-y distance of the
measured hand (``observation.ee_pose``) from the expert's previous clean command
(``action``): the offset its labels must re-centre before the timed close. Clean
collections show only the tracking lag; ``--action-noise`` widens it (docs/bench.md):

    PYTHONPATH=src .venv/bin/python benchmarks/descent_offset.py DATASET [DATASET ...]
"""

from __future__ import annotations

import argparse

import numpy as np

from hint.data.schema import EE_POSE_KEY, open_dataset
from hint.patterns.vocabulary import FREE_MOVE_LABEL

PRE_CONTACT = {2: 0, 3: 1}  # pre_contact_left/right pattern ids (BIMANUAL) -> arm
EE_PER_ARM = 5  # x, y, z, yaw, gripper


def descent_offsets(
    episode: np.ndarray, pattern: np.ndarray, pose: np.ndarray, action: np.ndarray
) -> np.ndarray:
    """(descents,) x-y distances in metres at each free_move -> pre_contact step."""
    starts = (
        (episode[1:] == episode[:-1])
        & (pattern[:-1] == FREE_MOVE_LABEL)
        & np.isin(pattern[1:], list(PRE_CONTACT))
    )
    i = np.flatnonzero(starts) + 1
    arm = np.array([PRE_CONTACT[int(p)] for p in pattern[i]], dtype=int) * EE_PER_ARM
    cols = arm[:, None] + np.arange(2)
    return np.linalg.norm(
        np.take_along_axis(pose[i], cols, 1) - np.take_along_axis(action[i - 1], cols, 1), axis=1
    )


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("datasets", nargs="+", help="HINT-Bench datasets collected with ee actions")
    args = ap.parse_args()
    for root in args.datasets:
        hf = open_dataset(root).hf_dataset.with_format("numpy")
        if EE_POSE_KEY not in hf.column_names:
            raise SystemExit(f"{root} has no {EE_POSE_KEY} column: collect with --action-space ee")
        mm = 1000 * descent_offsets(
            np.asarray(hf["episode_index"]).reshape(-1),
            np.asarray(hf["hint.pattern"]).reshape(-1),
            np.asarray(hf[EE_POSE_KEY]),
            np.asarray(hf["action"]),
        )
        print(
            f"{root}: {mm.size} descents, x-y offset from the clean command median "
            f"{np.median(mm):.1f} mm, p90 {np.percentile(mm, 90):.1f} mm"
        )


if __name__ == "__main__":
    main()
