"""Reading a LeRobot video dataset episode by episode: ``dataset[i]`` per frame vs
``hint.data.schema.episode_items`` (one forward decode per episode and view).

    PYTHONPATH=src .venv/bin/python benchmarks/episode_decode.py DATASET [--episodes 3]

``hint data render`` and the tiny_vla frame cache read every frame of a dataset once;
they use ``episode_items``. Prints one JSON object (with /proc/loadavg before and after);
the numbers go into benchmarks/README.md by hand.
"""

from __future__ import annotations

import argparse
import json
import time
from pathlib import Path

import numpy as np


def loadavg() -> str:
    try:
        return Path("/proc/loadavg").read_text().strip()
    except OSError:
        return "n/a"


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("dataset", type=Path, help="a LeRobotDataset v3 folder with video columns")
    ap.add_argument("--episodes", type=int, default=3, help="how many episodes to read")
    args = ap.parse_args()

    from hint.data.schema import episode_items, open_dataset
    from hint.machine import machine_info, machine_line

    ds = open_dataset(args.dataset)
    if not ds.meta.video_keys:
        raise SystemExit(f"{args.dataset} stores no videos; nothing to compare")
    episode = np.asarray(ds.hf_dataset.with_format("numpy")["episode_index"])
    picked = np.unique(episode)[: args.episodes]
    before = loadavg()
    per_item = per_episode = 0.0
    frames = 0
    for ep in picked:
        rows = np.flatnonzero(episode == ep)
        frames += len(rows)
        t = time.perf_counter()
        for i in rows:
            ds[int(i)]
        per_item += time.perf_counter() - t
        t = time.perf_counter()
        episode_items(ds, rows)
        per_episode += time.perf_counter() - t
    print(
        json.dumps(
            {
                "machine": machine_line(machine_info()),
                "dataset": str(args.dataset),
                "views": len(ds.meta.video_keys),
                "episodes": len(picked),
                "frames": frames,
                "dataset[i] frames/s": round(frames / per_item, 1),
                "episode_items frames/s": round(frames / per_episode, 1),
                "speed-up": round(per_item / per_episode, 2),
                "loadavg before / after": [before, loadavg()],
            },
            indent=1,
        )
    )


if __name__ == "__main__":
    main()
