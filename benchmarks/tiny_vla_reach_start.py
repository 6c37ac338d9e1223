"""Open loop at the start of the first reach: does the predicted motion follow the item?

On a frame cache, at every episode's first frame (the arm parked: the same pose in every
episode, so only the cameras tell where to go) and 5 frames into the episode's first
``free_move`` run, compare the predicted and the demonstrated offset of the left arm
1 s ahead (the chunk's last action minus the measured end effector), per axis: spread
across episodes, correlation, median error. Then, 5 frames into the reach, each frame's
images with the proprio (state and ee pose) of another episode's frame: does the offset
follow the item in the images (demonstrated destination of the images' episode minus the
given pose) or the path the given pose lies on (that of the proprio's episode)? ``ee``
runs with ``observation.ee_pose`` only. The probe behind docs/tiny_vla.md "The reach
ignores x":

    PYTHONPATH=src:benchmarks .venv/bin/python benchmarks/tiny_vla_reach_start.py RUN
"""

from __future__ import annotations

import numpy as np

from hint.data.schema import EE_POSE_KEY, STATE_KEY
from tiny_vla_action_error import pattern_labels
from tiny_vla_grasp_error import ee_probe, run_parser

FREE_MOVE = 1  # hint.patterns.vocabulary.BIMANUAL
INTO_REACH = 5  # frames into the first free_move run


def reach_frames(episode_end: np.ndarray, labels: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Each episode's first frame, and the frame INTO_REACH into its first free_move run."""
    starts = np.flatnonzero(np.r_[True, episode_end[1:] != episode_end[:-1]])
    into = []
    for s in starts:
        run = np.flatnonzero(labels[s : episode_end[s]] == FREE_MOVE)
        if len(run) > INTO_REACH:
            into.append(s + run[0] + INTO_REACH)
    return starts, np.array(into, dtype=np.int64)


def main() -> None:
    ap = run_parser(__doc__)
    args = ap.parse_args()
    probe = ee_probe(args)
    ends = np.asarray(probe.frames.episode_end)
    starts, into = reach_frames(ends, pattern_labels(probe.cache))
    print(f"{args.run} on {probe.cache}: left arm, offset 1 s ahead (mm)")
    print("| frames | n | axis | demo spread | predicted spread | correlation | median error |")
    print("|---|---:|---|---:|---:|---:|---:|")
    for name, idx in (("episode start", starts), (f"{INTO_REACH} frames into the reach", into)):
        pred, true = probe.predict(idx)
        ee = np.asarray(probe.frames.ee_pose)[np.sort(idx), :2]
        d_pred, d_true = pred[:, -1, :2] - ee, true[:, -1, :2] - ee
        for k, axis in enumerate("xy"):
            corr = np.corrcoef(d_pred[:, k], d_true[:, k])[0, 1]
            err = np.median(np.abs(d_pred[:, k] - d_true[:, k]))
            print(
                f"| {name} | {len(idx)} | {axis} | {d_true[:, k].std() * 1000:.0f} | "
                f"{d_pred[:, k].std() * 1000:.0f} | {corr:.2f} | {err * 1000:.0f} |"
            )

    # images of frame i, proprio of frame perm[i] (both 5 frames into their reach)
    raw, priors = probe.frames.batch(into, probe.policy.config.chunk_size, probe.with_prior)
    perm = np.random.default_rng(0).permutation(len(into))
    for key in (STATE_KEY, EE_POSE_KEY):
        raw[key] = raw[key][perm]
    pred = probe.chunk(raw, priors)[:, -1, :2]
    dest = raw["action"].numpy()[:, -1, :2]  # demonstrated, absolute, per images' episode
    pose = raw[EE_POSE_KEY].numpy()[:, :2]  # the pose the policy was given
    print(f"\n{INTO_REACH} frames into the reach, proprio of another episode (correlation of the")
    print("predicted offset with: the images' item minus the given pose | the given pose's path)")
    for k, axis in enumerate("xy"):
        offset = pred[:, k] - pose[:, k]
        to_item = np.corrcoef(offset, dest[:, k] - pose[:, k])[0, 1]
        on_path = np.corrcoef(offset, dest[perm, k] - pose[:, k])[0, 1]
        print(f"  {axis}: {to_item:.2f} | {on_path:.2f}")


if __name__ == "__main__":
    main()
