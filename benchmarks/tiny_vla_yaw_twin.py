"""Does a ``--symmetric-gripper`` tiny_vla ask for the other gripping yaw?

Its loss scores each yaw action modulo half a turn, and the runtime executes the predicted
offset as it is, so a policy that learnt the demonstration's twin (half a turn away) would
turn the wrist the long way round. Open loop on the run's own training frames: how far
its first STEPS yaw actions of each arm lie from the demonstration's, on the full circle:

    .venv/bin/python benchmarks/tiny_vla_yaw_twin.py OUT/runs/sorting_hint --cache OUT/runs/sorting_hint/cache/0
"""

from __future__ import annotations

import numpy as np

from hint.policies.tiny_vla.processor_tiny_vla import action_names, yaw_dims
from tiny_vla_grasp_error import sample_frames, sampling_probe

STEPS = 5  # the actions hint's runtime executes of each chunk


def yaw_gaps(pred: np.ndarray, true: np.ndarray, dims: list[int]) -> np.ndarray:
    """(n, chunk, A) predicted and demonstrated chunks -> |yaw difference| on the full
    circle (radians, in [0, pi]) of the first STEPS actions, every yaw dim."""
    d = pred[:, :STEPS][..., dims] - true[:, :STEPS][..., dims]
    return np.abs((d + np.pi) % (2 * np.pi) - np.pi)


def main() -> None:
    args, probe = sampling_probe(__doc__, 600)
    idx = sample_frames(np.arange(len(probe.frames.episode_end)), args)
    pred, true = probe.predict(idx)
    gap = np.degrees(yaw_gaps(pred, true, yaw_dims(action_names(probe.policy.config))))
    print(f"{args.run} ({probe.cache}): {len(idx)} frames, first {STEPS} yaw actions per arm")
    print(f"  differ from the demonstration by > 90 deg (its twin): {(gap > 90).mean():.2%}")
    print(f"  by > 45 deg: {(gap > 45).mean():.2%}; median {np.median(gap):.1f} deg")


if __name__ == "__main__":
    main()
