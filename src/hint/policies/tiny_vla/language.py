"""Frozen instruction embeddings from the packaged all-MiniLM-L6-v2.

The model is not part of the policy (no parameters, not in the checkpoint): it
is loaded once per process, and each distinct task string is encoded once and
cached, so a training run with three instructions encodes three sentences.
"""

from __future__ import annotations

import threading
from collections.abc import Sequence

import torch

_LOCK = threading.Lock()
_MODEL = None
_CACHE: dict[str, torch.Tensor] = {}


def _model():
    global _MODEL
    if _MODEL is None:
        from hint.semantics.planner import load_minilm

        _MODEL = load_minilm("cpu")
    return _MODEL


def embed_tasks(tasks: Sequence[str] | str, device: torch.device | str = "cpu") -> torch.Tensor:
    """(B, 384) float32 unit-norm sentence embeddings, one row per task string."""
    if isinstance(tasks, str):
        tasks = [tasks]
    tasks = [str(t) for t in tasks]
    with _LOCK:
        new = sorted({t for t in tasks if t not in _CACHE})
        if new:
            with torch.inference_mode():
                out = _model().encode(new, convert_to_tensor=True, normalize_embeddings=True)
            for t, e in zip(new, out, strict=True):
                _CACHE[t] = e.detach().to("cpu", torch.float32).clone()
        rows = torch.stack([_CACHE[t] for t in tasks])
    return rows.to(device)
