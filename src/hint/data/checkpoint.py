"""Checkpoints for long LeRobot writes: finalise now and then, roll back after a kill.

LeRobot's ``LeRobotDataset.resume`` re-reads the metadata of every episode, so a
writer that finalises and resumes after each episode is quadratic in its episodes
(half the time of an 80-episode render went to it at episode 40). The writers here
(``hint data render``, ``hint bench collect``) instead keep one dataset open across
episodes and finalise every ``FINALIZE_EVERY_S``. What they write between two
finalises is not readable, so after each finalise the dataset's files are recorded
in a checkpoint in ``meta/``: the list of files, plus the bytes of the few files a
resumed writer rewrites in place. ``roll_back`` returns a dataset to that state
(files written after it are removed, rewritten ones restored), whatever killed the
writer, SIGKILL included.
"""

from __future__ import annotations

import base64
import json
import os
from pathlib import Path

# seconds between finalises: short enough that a kill loses little, long enough that
# LeRobot's resume (which grows with the episodes written) stays a small share
FINALIZE_EVERY_S = 120.0
# what a resumed LeRobot writer rewrites in place; everything else it adds as new files
LEROBOT_REWRITTEN = ("meta/info.json", "meta/stats.json", "meta/tasks.parquet")


def dataset_files(root: str | Path) -> list[str]:
    """Every file under ``root``, as sorted posix paths relative to it."""
    root = Path(root)
    return sorted(p.relative_to(root).as_posix() for p in root.rglob("*") if p.is_file())


def write_checkpoint(
    root: str | Path, name: str, episodes: int, rewritten: tuple[str, ...] = ()
) -> None:
    """Record the finalised dataset at ``root`` as ``meta/<name>``: its files and the
    bytes of LeRobot's rewritten files plus ``rewritten`` (the writer's own logs that
    grow in place). ``episodes`` is what the writer resumes after."""
    root = Path(root)
    state = {
        "episodes": episodes,
        "files": [f for f in dataset_files(root) if f != f"meta/{name}"],
        "rewritten": {
            f: base64.b64encode((root / f).read_bytes()).decode()
            for f in (*LEROBOT_REWRITTEN, *rewritten)
            if (root / f).is_file()
        },
    }
    tmp = root / "meta" / (name + ".tmp")
    tmp.write_text(json.dumps(state))
    os.replace(tmp, root / "meta" / name)  # atomic: a kill leaves the old one or the new


def roll_back(root: str | Path, name: str, keep: tuple[str, ...] = ()) -> int | None:
    """Return the dataset at ``root`` to its checkpoint ``meta/<name>``; returns the
    episodes it then holds, or None when there is no checkpoint (nothing is touched).
    Files listed in ``keep`` (relative paths) are left as they are."""
    root = Path(root)
    ck = root / "meta" / name
    if not ck.is_file():
        return None
    state = json.loads(ck.read_text())
    kept = set(state["files"]) | {f"meta/{name}", *keep}
    for f in dataset_files(root):
        if f not in kept:
            (root / f).unlink()
    for f, data in state.get("rewritten", {}).items():
        (root / f).write_bytes(base64.b64decode(data))
    for d in sorted((p for p in root.rglob("*") if p.is_dir()), key=lambda p: -len(p.parts)):
        if not any(d.iterdir()):
            d.rmdir()
    return int(state["episodes"])
