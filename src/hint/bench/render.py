"""Pictures of HINT-Bench: the three views side by side, target mask outlined."""

from __future__ import annotations

from pathlib import Path

import numpy as np
from PIL import Image, ImageDraw

from hint.bench.env import HintBenchEnv
from hint.bench.expert import ScriptedExpert
from hint.bench.scene import VIEWS
from hint.injection.highlight import contour


def outline(image: np.ndarray, mask: np.ndarray, color=(255, 255, 0), width: int = 2) -> np.ndarray:
    """Draw the boundary of ``mask`` onto a copy of ``image`` (uint8 HxWx3)."""
    out = image.copy()
    out[contour(mask.astype(bool), width)] = color
    return out


def render_views(
    task: str,
    split: str,
    seed: int,
    setting: str | None = None,
    image_size: int = 224,
    steps: int = 0,
    show_mask: bool = False,
) -> tuple[np.ndarray, dict]:
    """Reset (and optionally run the expert ``steps`` steps); returns the side-by-side image."""
    env = HintBenchEnv(
        task=task, split=split, setting=setting, image_size=image_size, ground_truth=True
    )
    try:
        env.reset(seed=seed)
        expert = ScriptedExpert(env.scene, env.variant, dt=env.dt)
        target = env.variant.plan[0].object
        label = 1
        for _ in range(steps):
            st = expert.step()
            target, label = st.target, st.label
            env.step(st.action)
        obs = env.observe()
        names = env.variant.entity_names()
        panels = []
        for v in VIEWS:
            img = obs["pixels"][str(v)]
            if show_mask and target is not None:
                img = outline(img, env.last_segmentation[v] == names.index(target))
            panels.append(img)
        gap = np.full((image_size, 4, 3), 255, np.uint8)
        strip = np.concatenate([panels[0], gap, panels[1], gap, panels[2]], axis=1)
        info = {"instruction": env.variant.instruction, "target": target, "pattern": label}
        return strip, info
    finally:
        env.close()


def save_render(path: str | Path, strip: np.ndarray, caption: str | None = None) -> Path:
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    img = Image.fromarray(strip)
    if caption:
        canvas = Image.new("RGB", (img.width, img.height + 18), (255, 255, 255))
        canvas.paste(img, (0, 18))
        ImageDraw.Draw(canvas).text((4, 3), caption[:140], fill=(0, 0, 0))
        img = canvas
    img.save(path)
    return path
