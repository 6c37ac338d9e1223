"""One mp4 per episode: the camera views side by side with the target highlight,
its box, the routed views marked, and a text bar (pattern, subtask/target, step).

    with EpisodeVideo("ep0.mp4", views=("global", "left_wrist", "right_wrist")) as video:
        video.add_frame(images, masks, boxes, label="free_move | pick up the apple | t=12",
                        routed={"global"})

Frames are encoded as they arrive (memory stays flat over any episode length).
H.264 (libx264, yuv420p) through PyAV; when this FFmpeg build has no libx264
the MPEG-4 Part 2 encoder ('mpeg4') is used instead and ``codec`` says so.
Text is drawn with Pillow's built-in default font (no font file needed) and
wrapped to the frame width; views narrower than ``min_tile_width`` are
enlarged by an integer factor (nearest neighbour) so labels and boxes stay
legible on small renders.
"""

from __future__ import annotations

import textwrap
from collections.abc import Collection, Mapping, Sequence
from pathlib import Path

import numpy as np

from hint.injection.highlight import highlight
from hint.types import Box

BAR_PX = 18  # text bar height per line
CHAR_PX = 7  # about one character of the default font at size 12 (for wrapping)
GAP_PX = 4  # gap between tiles
TITLE_PX = 14  # view name strip above each tile
ROUTED_COLOR = (255, 170, 0)  # frame around a routed view
BOX_COLOR = (255, 255, 0)
BOX_PX = 2


def _codec() -> tuple[str, str | None]:
    """(codec name, note): libx264 when this PyAV/FFmpeg has it, else mpeg4."""
    import av

    try:
        av.codec.Codec("libx264", "w")
        return "libx264", None
    except Exception:  # av raises UnknownCodecError (a ValueError subclass in some versions)
        return "mpeg4", "libx264 is not available in this FFmpeg build; wrote MPEG-4 Part 2 instead"


def draw_box(image: np.ndarray, box: Box, color=BOX_COLOR, px: int = BOX_PX) -> None:
    """Outline ``box`` on ``image`` in place (clipped to the image)."""
    h, w = image.shape[:2]
    x1, y1 = max(round(box.x1), 0), max(round(box.y1), 0)
    x2, y2 = min(round(box.x2), w), min(round(box.y2), h)
    if x2 <= x1 or y2 <= y1:
        return
    c = np.asarray(color, dtype=np.uint8)
    image[y1 : min(y1 + px, y2), x1:x2] = c
    image[max(y2 - px, y1) : y2, x1:x2] = c
    image[y1:y2, x1 : min(x1 + px, x2)] = c
    image[y1:y2, max(x2 - px, x1) : x2] = c


def _text(canvas: np.ndarray, xy: tuple[int, int], text: str, fill=(255, 255, 255)) -> None:
    from PIL import Image, ImageDraw, ImageFont

    img = Image.fromarray(canvas)
    ImageDraw.Draw(img).text(xy, text, fill=fill, font=ImageFont.load_default(size=12))
    canvas[...] = np.asarray(img)


class EpisodeVideo:
    """Tiles ``views`` left to right; see the module doc. Use as a context manager."""

    def __init__(
        self,
        path: str | Path,
        views: Sequence[str],
        fps: int = 10,
        bar_lines: int = 3,
        min_tile_width: int = 240,
    ):
        if not views:
            raise ValueError("EpisodeVideo needs at least one view")
        if fps <= 0:
            raise ValueError(f"fps must be > 0, got {fps}")
        self.path = Path(path)
        self.views = [str(v) for v in views]
        self.fps = int(fps)
        self.bar_lines = bar_lines
        self.min_tile_width = min_tile_width  # small renders are enlarged (nearest) to stay legible
        self.codec, self.note = _codec()
        self.frames = 0
        self.size: tuple[int, int] | None = None  # (width, height) of the encoded frames
        self._tile_hw: dict[str, tuple[int, int]] = {}
        self._container = None
        self._stream = None

    # -------------------------------------------------------------- composing

    def compose(
        self,
        images: Mapping[str, np.ndarray],
        masks: Mapping[str, np.ndarray | None] | None = None,
        boxes: Mapping[str, Box | None] | None = None,
        label: str = "",
        routed: Collection[str] = (),
    ) -> np.ndarray:
        """The tiled uint8 HxWx3 frame (what ``add_frame`` encodes)."""
        masks, boxes = dict(masks or {}), dict(boxes or {})
        routed = {str(v) for v in routed}
        missing = [v for v in self.views if v not in {str(k) for k in images}]
        if missing:
            raise KeyError(f"EpisodeVideo: no image for view(s) {missing}; got {list(images)}")
        images = {str(k): v for k, v in images.items()}
        masks = {str(k): v for k, v in masks.items()}
        boxes = {str(k): v for k, v in boxes.items()}
        tiles = []
        for v in self.views:
            img = images[v]
            if (
                not isinstance(img, np.ndarray)
                or img.dtype != np.uint8
                or img.ndim != 3
                or img.shape[2] != 3
            ):
                raise ValueError(
                    f"EpisodeVideo: view {v!r} image must be uint8 HxWx3, got "
                    f"{getattr(img, 'dtype', type(img))} {getattr(img, 'shape', '')}"
                )
            hw = self._tile_hw.setdefault(v, img.shape[:2])
            if img.shape[:2] != hw:
                raise ValueError(
                    f"EpisodeVideo: view {v!r} changed size from {hw} to {img.shape[:2]}"
                )
            m = masks.get(v)
            tile = highlight(img, m) if m is not None else img.copy()
            scale = max(1, -(-self.min_tile_width // tile.shape[1]))  # ceil
            if scale > 1:
                tile = np.repeat(np.repeat(tile, scale, axis=0), scale, axis=1)
            b = boxes.get(v)
            if b is not None:  # drawn after enlarging: a thin outline at any scale
                draw_box(tile, Box(b.x1 * scale, b.y1 * scale, b.x2 * scale, b.y2 * scale))
            if v in routed:  # an orange frame: this view is routed (highlighted for the policy)
                draw_box(tile, Box(0, 0, tile.shape[1], tile.shape[0]), ROUTED_COLOR, 3)
            strip = np.zeros((TITLE_PX, tile.shape[1], 3), np.uint8)
            _text(
                strip,
                (3, 0),
                v + ("  [routed]" if v in routed else ""),
                ROUTED_COLOR if v in routed else (200, 200, 200),
            )
            tiles.append(np.concatenate([strip, tile]))
        height = max(t.shape[0] for t in tiles)
        width = sum(t.shape[1] for t in tiles) + GAP_PX * (len(tiles) - 1)
        bar = BAR_PX * self.bar_lines
        # even sizes: yuv420p halves both chroma dimensions
        full_w, full_h = width + width % 2, height + bar + (height + bar) % 2
        canvas = np.zeros((full_h, full_w, 3), np.uint8)
        x = 0
        for t in tiles:
            canvas[: t.shape[0], x : x + t.shape[1]] = t
            x += t.shape[1] + GAP_PX
        canvas[height:] = 32  # the text bar
        chars = max(10, (full_w - 8) // CHAR_PX)
        lines = [w for line in label.splitlines() for w in textwrap.wrap(line, chars) or [""]]
        for i, line in enumerate(lines[: self.bar_lines]):
            _text(canvas[height:], (4, 3 + BAR_PX * i), line)
        return canvas

    # -------------------------------------------------------------- encoding

    def _open(self, width: int, height: int) -> None:
        import av

        self.path.parent.mkdir(parents=True, exist_ok=True)
        self._container = av.open(str(self.path), mode="w")
        self._stream = self._container.add_stream(self.codec, rate=self.fps)
        self._stream.width, self._stream.height = width, height
        self._stream.pix_fmt = "yuv420p"
        if self.codec == "mpeg4":
            self._stream.bit_rate = 4_000_000
        self.size = (width, height)

    def add_frame(
        self,
        images: Mapping[str, np.ndarray],
        masks: Mapping[str, np.ndarray | None] | None = None,
        boxes: Mapping[str, Box | None] | None = None,
        label: str = "",
        routed: Collection[str] = (),
    ) -> None:
        import av

        frame = self.compose(images, masks, boxes, label, routed)
        if self._container is None:
            self._open(frame.shape[1], frame.shape[0])
        elif (frame.shape[1], frame.shape[0]) != self.size:
            raise ValueError(
                f"EpisodeVideo: frame size {frame.shape[1::-1]} differs from {self.size}"
            )
        for packet in self._stream.encode(av.VideoFrame.from_ndarray(frame, format="rgb24")):
            self._container.mux(packet)
        self.frames += 1

    def close(self) -> Path | None:
        """Flush and close; returns the path, or None when no frame was added (no file)."""
        if self._container is None:
            return None
        for packet in self._stream.encode():
            self._container.mux(packet)
        self._container.close()
        self._container = self._stream = None
        return self.path

    def __enter__(self) -> EpisodeVideo:
        return self

    def __exit__(self, *exc) -> None:
        self.close()


class TrialVideo:
    """``EpisodeVideo`` fed from the runner's loop: ``add_frame(step, obs, env, t)``.

    ``step`` is the agent's ``StepRecord`` (None for a policy run without HINT);
    ``obs`` the HINT-Bench observation (``obs["pixels"][view]``). Views are
    taken from the first observation (global, then the wrists). The label bar
    shows the step, gated pattern (raw in brackets), step kind and transition,
    then the commitment (subtask, instruction, target) and each routed view's
    target source and confidence.
    """

    def __init__(self, path: str | Path, fps: int = 10) -> None:
        self.path = Path(path)
        self.fps = fps
        self._video: EpisodeVideo | None = None
        self.vocab = None

    def _open(self, pixels: Mapping[str, np.ndarray]) -> EpisodeVideo:
        from hint.patterns.vocabulary import BIMANUAL, SINGLE_ARM

        names = [str(v) for v in pixels]
        self.vocab = SINGLE_ARM if "wrist" in names else BIMANUAL
        order = [str(v) for v in self.vocab.views]
        views = [v for v in order if v in names] + sorted(v for v in names if v not in order)
        return EpisodeVideo(self.path, views, fps=self.fps)

    def _pattern(self, label) -> str:
        if label is None or int(label) == 0:
            return "--"
        try:
            return self.vocab.pattern(int(label)).name
        except ValueError:
            return f"label {label}"

    def label(self, step, t: int, instruction: str = "") -> str:
        if step is None:
            return f"t={t}  base policy (no HINT)\n{instruction}"
        line1 = f"t={t}  {self._pattern(step.label)} (raw {self._pattern(step.raw_label)})  [{step.kind}]"
        if getattr(step, "pending", False):
            line1 += "  grounding pending"
        tr = step.transition
        if tr is not None:
            line1 += f"  TRANSITION {self._pattern(tr.from_label)} -> {self._pattern(tr.to_label)}"
        c = step.commitment
        if c is None:
            line2 = "no commitment (plan not started or done)"
        else:
            line2 = f"subtask {c.subtask_index}: {c.instruction} | target '{c.target}' ({c.role})"
        states = [
            f"{v}: {s.source} {s.confidence:.2f}" if s.found else f"{v}: not found"
            for v, s in step.targets.items()
        ]
        if states:
            line2 += " | " + ", ".join(states)
        prompt = getattr(step, "prompt", None)
        if prompt is not None and prompt != instruction:  # subtask prompts
            line2 += f" | policy reads '{prompt}'"
        return f"{line1}\n{line2}"

    def add_frame(self, step, obs: Mapping, env=None, t: int = 0) -> None:
        pixels = obs["pixels"]
        if self._video is None:
            self._video = self._open(pixels)
        images = {str(k): np.asarray(v) for k, v in pixels.items()}
        masks, boxes, routed = {}, {}, ()
        if step is not None:
            for view, state in step.targets.items():
                masks[str(view)] = state.mask
                boxes[str(view)] = state.box
            routed = {str(v) for v in step.routed}
        variant = getattr(env, "variant", None)
        instruction = getattr(variant, "instruction", "") if variant is not None else ""
        self._video.add_frame(images, masks, boxes, self.label(step, t, instruction), routed)

    @property
    def codec(self) -> str | None:
        return self._video.codec if self._video else None

    def close(self) -> Path | None:
        return self._video.close() if self._video else None

    def __enter__(self) -> TrialVideo:
        return self

    def __exit__(self, *exc) -> None:
        self.close()
