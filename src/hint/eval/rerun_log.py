"""Optional: the episode streams as a rerun recording (``hint eval --rerun``).

    with RerunLog("out/episode_0.rrd", app_id="hint-eval") as log:
        log.step(t, images, masks=..., boxes=..., pattern=3, pattern_name="pre_contact_right",
                 commitment="pick up the apple -> apple", routed={"right_wrist"})

Per step, on the ``step`` timeline: each view's image (``<view>/image``), the
target mask as a segmentation image and its box (``<view>/image/target``),
the gated (and raw) pattern id as scalars (``pattern/gated``, ``pattern/raw``)
and, when it changes, the commitment as a text log entry (``commitment``).

``rerun-sdk`` is optional (a large wheel): without it ``RerunLog`` raises an
ImportError that says how to install it. Written against rerun's documented
API (``RecordingStream``, ``set_time(..., sequence=)``, ``Image``,
``SegmentationImage``, ``Boxes2D``, ``Scalars``, ``TextLog``); rerun releases
before ``Scalars``/``set_time`` (0.23) use ``Scalar``/``set_time_sequence``.
"""

from __future__ import annotations

from collections.abc import Collection, Mapping
from pathlib import Path

import numpy as np

from hint.types import Box

INSTALL_HINT = "pip install rerun-sdk"


def import_rerun():
    try:
        import rerun as rr
    except ImportError as e:
        raise ImportError(
            f"--rerun needs the optional rerun SDK, which is not installed ({e}). "
            f"Install it with `{INSTALL_HINT}` (into this environment), or run without --rerun."
        ) from None
    return rr


class RerunLog:
    """One recording stream saved to ``path`` (.rrd); a thin shell over rerun's calls."""

    def __init__(
        self, path: str | Path, app_id: str = "hint-eval", recording_id: str | None = None
    ):
        self.rr = rr = import_rerun()
        self.path = Path(path)
        self.path.parent.mkdir(parents=True, exist_ok=True)
        self.rec = rr.RecordingStream(app_id, recording_id=recording_id)
        self.rec.save(str(self.path))
        self._commitment: str | None = None
        self._pattern_name = ""
        self._closed = False

    def _set_step(self, step: int) -> None:
        if hasattr(self.rr, "set_time"):  # rerun >= 0.23
            self.rr.set_time("step", sequence=int(step), recording=self.rec)
        else:  # pragma: no cover - older rerun
            self.rr.set_time_sequence("step", int(step), recording=self.rec)

    def _scalar(self, value: float):
        cls = getattr(self.rr, "Scalars", None) or self.rr.Scalar
        return cls(float(value))

    def step(
        self,
        step: int,
        images: Mapping[str, np.ndarray],
        masks: Mapping[str, np.ndarray | None] | None = None,
        boxes: Mapping[str, Box | None] | None = None,
        pattern: int | None = None,
        pattern_raw: int | None = None,
        pattern_name: str = "",
        commitment: str | None = None,
        routed: Collection[str] = (),
    ) -> None:
        rr, rec = self.rr, self.rec
        self._set_step(step)
        masks, boxes = dict(masks or {}), dict(boxes or {})
        routed = {str(v) for v in routed}
        for view, image in images.items():
            view = str(view)
            rec.log(f"{view}/image", rr.Image(image))
            mask = masks.get(view)
            if mask is not None:
                rec.log(f"{view}/image/mask", rr.SegmentationImage(mask.astype(np.uint8)))
            box = boxes.get(view)
            label = (commitment or "target") + (" [routed]" if view in routed else "")
            if box is not None:
                rec.log(
                    f"{view}/image/target",
                    rr.Boxes2D(
                        array=np.asarray([box.as_xyxy()], dtype=np.float32),
                        array_format=rr.Box2DFormat.XYXY,
                        labels=[label],
                    ),
                )
            else:  # clear a stale box from the previous step
                rec.log(f"{view}/image/target", rr.Clear(recursive=False))
        if pattern is not None:
            rec.log("pattern/gated", self._scalar(pattern))
        if pattern_raw is not None:
            rec.log("pattern/raw", self._scalar(pattern_raw))
        if pattern_name and pattern_name != self._pattern_name:
            rec.log("pattern/name", rr.TextLog(pattern_name))
            self._pattern_name = pattern_name
        if commitment != self._commitment:
            rec.log(
                "commitment", rr.TextLog(commitment if commitment is not None else "(plan done)")
            )
            self._commitment = commitment

    def add_frame(self, step, obs: Mapping, env=None, t: int = 0) -> None:
        """The runner's call, as ``TrialVideo.add_frame``: ``step`` is the agent's
        ``StepRecord`` (None without HINT), ``obs`` the HINT-Bench observation."""
        from hint.patterns.vocabulary import BIMANUAL, SINGLE_ARM

        images = {str(k): np.asarray(v) for k, v in obs["pixels"].items()}
        if step is None:
            self.step(t, images)
            return
        vocab = SINGLE_ARM if "wrist" in images else BIMANUAL
        name = ""
        if step.label:
            try:
                name = vocab.pattern(int(step.label)).name
            except ValueError:
                name = f"label {step.label}"
        c = step.commitment
        self.step(
            t,
            images,
            masks={str(v): s.mask for v, s in step.targets.items()},
            boxes={str(v): s.box for v, s in step.targets.items()},
            pattern=step.label or None,
            pattern_raw=step.raw_label or None,
            pattern_name=name,
            commitment=None if c is None else f"{c.instruction} -> {c.target}",
            routed={str(v) for v in step.routed},
        )

    def close(self) -> Path:
        if not self._closed:
            self.rec.flush()  # blocks until the file sink has everything (default in every version)
            self.rec.disconnect()
            self._closed = True
        return self.path

    def __enter__(self) -> RerunLog:
        return self

    def __exit__(self, *exc) -> None:
        self.close()
