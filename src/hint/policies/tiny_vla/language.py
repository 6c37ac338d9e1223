"""Frozen instruction embeddings from the packaged all-MiniLM-L6-v2.

The model is not part of the policy (no parameters, not in the checkpoint): it
is loaded once per process, and each distinct task string is encoded once and
cached, so a training run with three instructions encodes three sentences.

Two forms: ``embed_tasks``, one pooled sentence vector per task (the default
language token), and ``embed_task_tokens``, MiniLM's last-layer state of every
word piece ([CLS] and [SEP] included), each unit-norm, zero-padded to a fixed
count (``language_tokens``). The pooled vector averages the words away: two
sorting instructions that differ only by which colour goes with fruits have
cosine 0.996-1.000 there, while their token states at the colour words differ
(cosine about 0.6).
"""

from __future__ import annotations

import threading
from collections.abc import Sequence

import torch

from hint.policies.tiny_vla.configuration_tiny_vla import MINILM_DIM

_LOCK = threading.Lock()
_MODEL = None
_CACHE: dict[str, torch.Tensor] = {}
_TOKEN_CACHE: dict[str, torch.Tensor] = {}


def _model():
    global _MODEL
    if _MODEL is None:
        from hint.semantics.planner import load_minilm

        _MODEL = load_minilm("cpu")
    return _MODEL


def _cached(tasks: Sequence[str] | str, cache: dict, **encode) -> tuple[list, list]:
    """The task strings and their MiniLM outputs (``encode``'s form), each distinct new
    string encoded once into ``cache``, unit-norm along the last axis, float32 on CPU."""
    if isinstance(tasks, str):
        tasks = [tasks]
    tasks = [str(t) for t in tasks]
    with _LOCK:
        new = sorted({t for t in tasks if t not in cache})
        if new:
            with torch.inference_mode():
                out = _model().encode(new, **encode)
            for t, e in zip(new, out, strict=True):
                e = torch.nn.functional.normalize(e.detach().to("cpu", torch.float32), dim=-1)
                cache[t] = e.clone()
        return tasks, [cache[t] for t in tasks]


def embed_tasks(tasks: Sequence[str] | str, device: torch.device | str = "cpu") -> torch.Tensor:
    """(B, 384) float32 unit-norm sentence embeddings, one row per task string."""
    _, rows = _cached(tasks, _CACHE, convert_to_tensor=True, normalize_embeddings=True)
    return torch.stack(rows).to(device)


def embed_task_tokens(
    tasks: Sequence[str] | str, length: int, device: torch.device | str = "cpu"
) -> torch.Tensor:
    """(B, length, 384) float32: each task's word-piece states (unit-norm), then zero rows.

    A task with more word pieces than ``length`` is refused rather than cut, since the
    words past the cut (often the ones that tell two instructions apart) would be lost.
    """
    tasks, states = _cached(tasks, _TOKEN_CACHE, output_value="token_embeddings")
    rows = torch.zeros(len(tasks), length, MINILM_DIM)
    for i, (t, e) in enumerate(zip(tasks, states, strict=True)):
        if e.shape[0] > length:
            raise ValueError(
                f"the instruction {t!r} is {e.shape[0]} MiniLM word pieces, more than this "
                f"policy's {length} language tokens (language_tokens); train with a larger "
                "--language-tokens or shorten the instruction"
            )
        rows[i, : e.shape[0]] = e
    return rows.to(device)


def count_word_pieces(task: str) -> int:
    """How many language tokens ``task`` takes (its word pieces with [CLS] and [SEP]),
    counted on the states ``embed_task_tokens`` reads (and cached for it)."""
    return _cached(task, _TOKEN_CACHE, output_value="token_embeddings")[1][0].shape[0]
