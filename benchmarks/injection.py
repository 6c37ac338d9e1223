"""Intent-injection cost on CPU.

1. Highlight + patch prior for 3 views at 224x224 per frame (numpy path the
   online loop and ``hint data render`` use), against a plain copy of the same
   three images (memory speed). Goal: <= 1 ms a frame.
2. Attention-bias overhead: ``predict_action_chunk`` of one PI05Policy with the
   prior active (SigLIP + Gemma injection at the paper's layers) vs. the same
   policy unbiased, calls interleaved in one run. Goal: <= 3 %. The policy is
   LeRobot's real PI05Policy at reduced width (no weights can be downloaded and
   the CPU has 2 cores), with the paper's depths (SigLIP 27, Gemma 18), 3 views x
   256 tokens, chunk 50, 10 denoising steps; ACT (ResNet-18, 3 views) likewise;
   Wall-X (LeRobot's WallXPolicy loaded from a random checkpoint) at reduced width
   with Qwen2.5-VL-3B's depths (vision 32 blocks, 4 of them full attention; LLM 36
   layers), 3 views x 324 patches / 81 LLM tokens, chunk 32, 10 Euler steps, the
   adapter's default layers.

    PYTHONPATH=src .venv/bin/python benchmarks/injection.py [--no-write]
"""

from __future__ import annotations

import argparse
import os
import sys
import time
from pathlib import Path

import numpy as np
import torch

from hint.injection.highlight import highlight
from hint.injection.prior import patch_prior
from readme_table import cpu_name, write_section

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT / "tests" / "injection"))  # the tiny-policy builders of the tests


def _disk(size, cy, cx, r):
    yy, xx = np.mgrid[:size, :size]
    return (yy - cy) ** 2 + (xx - cx) ** 2 <= r * r


# pi0.5 at the paper's depths and injection layers (18 Gemma, 27 SigLIP layers) but a
# reduced width, so a biased call fits a CPU timing loop; also used by injection_profile
PI05_PAPER_DEPTHS = dict(
    depth=18,
    vision_depth=27,
    width=128,
    vision_hidden=96,
    chunk_size=50,
    lang_len=48,
    num_steps=10,
)


def two_view_priors(inj, seed: int = 0) -> dict[str, np.ndarray]:
    """A step's priors as in deployment: two routed views, ~20 target patches each."""
    rng = np.random.default_rng(seed)
    priors = {}
    for key in inj.camera_keys[:2]:
        p = np.zeros(inj.tokens_per_view, np.float32)
        p[rng.choice(inj.tokens_per_view, min(20, inj.tokens_per_view), replace=False)] = 1
        priors[key] = p
    return priors


def bench_frame(calls: int) -> list[tuple[str, float, float]]:
    rng = np.random.default_rng(0)
    imgs = [rng.integers(0, 256, (224, 224, 3), dtype=np.uint8) for _ in range(3)]
    rows = []
    for label, r in (
        ("object mask (r=30 px, 6% of the view)", 30),
        ("large mask (r=90 px, 50%)", 90),
    ):
        masks = [_disk(224, 100 + 10 * i, 110 - 5 * i, r) for i in range(3)]

        def frame(imgs=imgs, masks=masks):
            for im, m in zip(imgs, masks, strict=True):
                highlight(im, m)
                patch_prior(m, 16)

        rows.append((f"highlight + prior, 3 views, {label}", *_time(frame, calls)))
    out = [np.empty_like(i) for i in imgs]

    def copy():
        for o, i in zip(out, imgs, strict=True):
            np.copyto(o, i)

    rows.append(("copy of the 3 images (memory speed)", *_time(copy, calls)))
    return rows


def _time(fn, calls, warmup=20):
    for _ in range(warmup):
        fn()
    ms = []
    for _ in range(calls):
        t = time.perf_counter()
        fn()
        ms.append((time.perf_counter() - t) * 1e3)
    return float(np.median(ms)), float(np.percentile(ms, 99))


def bench_bias(calls: int) -> list[tuple[str, float, float, float]]:
    import tempfile

    from tiny_policies import (
        act_batch,
        build_act,
        build_pi05,
        build_wall_x,
        pi05_batch,
        wall_x_batch,
    )

    from hint.injection.adapters.act import ACTInjector
    from hint.injection.adapters.pi05 import PI05Injector
    from hint.injection.adapters.wall_x import WallXInjector

    rows = []
    pi05 = build_pi05(**PI05_PAPER_DEPTHS)
    act = build_act(image_hw=(224, 224))
    ckpt = tempfile.TemporaryDirectory()
    wall_x = build_wall_x(
        Path(ckpt.name),
        image_hw=(224, 224),
        chunk_size=32,
        width=128,
        depth=36,
        vision_depth=32,
        vision_hidden=64,
        fullatt=(7, 15, 23, 31),
    )
    wx_batch = wall_x_batch(wall_x, batch_size=1)
    wx_batch.pop("action")
    cases = [
        (
            "pi05 predict_action_chunk (SigLIP 27 x 96, Gemma 18 x 128)",
            pi05,
            PI05Injector(pi05),
            pi05_batch(pi05, batch_size=1),
            pi05.predict_action_chunk,
        ),
        (
            "act predict_action_chunk (ResNet-18, 224 px)",
            act,
            ACTInjector(act),
            act_batch(act, batch_size=1),
            act.predict_action_chunk,
        ),
        (
            "wall_x predict_action_chunk (vision 32 x 64, LLM 36 x 128, bf16)",
            wall_x,
            WallXInjector(wall_x),
            wx_batch,
            wall_x.predict_action_chunk,
        ),
    ]
    for name, _policy, inj, batch, fn in cases:
        priors = two_view_priors(inj)
        plain, biased, cpu_plain, cpu_biased = [], [], [], []
        with inj:
            for i in range(calls + 5):
                for which in (0, 1) if i % 2 else (1, 0):  # alternate the order
                    t, c = time.perf_counter(), time.thread_time()
                    if which:
                        with inj.step(priors):
                            fn(batch)
                    else:
                        fn(batch)
                    (biased if which else plain).append((time.perf_counter() - t) * 1e3)
                    # CPU time of this thread (1 torch thread): not charged while another
                    # job holds the core, so far less noisy than wall time on a shared box
                    (cpu_biased if which else cpu_plain).append((time.thread_time() - c) * 1e3)
        plain, biased = np.array(plain[5:]), np.array(biased[5:])  # drop warm-up
        cpu_plain, cpu_biased = np.array(cpu_plain[5:]), np.array(cpu_biased[5:])
        rows.append(
            (
                name,
                float(np.median(plain)),
                float(np.median(biased)),
                float(np.median(biased) / np.median(plain)),
                float(np.median(cpu_biased / cpu_plain)),  # per-pair CPU-time ratio
            )
        )
    return rows


def main() -> None:
    ap = argparse.ArgumentParser(
        description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter
    )
    ap.add_argument("--frame-calls", type=int, default=500)
    ap.add_argument("--policy-calls", type=int, default=15)
    ap.add_argument("--no-write", action="store_true")
    ap.add_argument(
        "--threads",
        type=int,
        default=1,
        help="torch threads (default 1: on a shared 2-core box OpenMP spin-waits dominate)",
    )
    args = ap.parse_args()
    torch.set_num_threads(args.threads)

    load_before = _loadavg()
    frame = bench_frame(args.frame_calls)
    bias = bench_bias(args.policy_calls)
    load_after = _loadavg()
    lines = [
        f"Machine: {cpu_name()}, `nproc` = {os.cpu_count()}, torch {torch.__version__}, "
        f"{torch.get_num_threads()} threads, {time.strftime('%Y-%m-%d')}. The 2 cores were shared "
        "with two other engineers' jobs while this ran, so absolute numbers are noisy; compare "
        "the ratios, which come from the same run (the policy calls are interleaved). "
        f"Load average (1/5/15 min) before: {load_before}, after: {load_after}.",
        "",
        f"Per frame ({args.frame_calls} calls after 20 warm-up):",
        "",
        "| what | median ms | p99 ms | median vs 1 ms goal |",
        "|---|---|---|---|",
    ]
    lines += [f"| {n} | {m:.3f} | {p:.3f} | {m:.2f}x |" for n, m, p in frame]
    lines += [
        "",
        f"Attention-bias overhead (batch 1, {args.policy_calls} interleaved pairs after 5 warm-up):",
        "",
        "| policy | unbiased median ms | biased median ms | wall ratio | CPU-time ratio, "
        "median of pairs (goal <= 1.03) |",
        "|---|---|---|---|---|",
    ]
    lines += [f"| {n} | {a:.1f} | {b:.1f} | {r:.3f} | {c:.3f} |" for n, a, b, r, c in bias]
    table = "\n".join(lines)
    print(table)
    if not args.no_write:
        write_section("INJECTION", table, intro=INTRO)


def _loadavg() -> str:
    try:
        return " / ".join(Path("/proc/loadavg").read_text().split()[:3])
    except OSError:
        return "n/a"


INTRO = """## Intent injection (CPU)

`PYTHONPATH=src .venv/bin/python benchmarks/injection.py`: highlight + patch prior
per frame (goal <= 1 ms for 3 views at 224 px), and the attention-bias overhead
of a policy forward against the same policy unbiased (goal <= 3 %).

"""


if __name__ == "__main__":
    main()
