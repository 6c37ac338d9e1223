"""tiny_vla on this CPU: parameters, inference forward, training step, dataset decode.

    PYTHONPATH=src .venv/bin/python benchmarks/tiny_vla_speed.py [--dataset DIR] [--threads 1]

Prints one JSON object (with /proc/loadavg before and after). With ``--dataset``
(a HINT-Bench dataset, raw or rendered with ``--grid 8``) it also times decoding
it into the frame cache and a short real training run through ``train_tiny_vla``
(data, preprocessor, EMA and all).
"""

from __future__ import annotations

import argparse
import json
import statistics
import tempfile
import time
from pathlib import Path

import numpy as np
import torch


def loadavg() -> str:
    try:
        return Path("/proc/loadavg").read_text().strip()
    except OSError:
        return "n/a"


def default_policy(action_dim: int):
    from lerobot.configs.types import FeatureType, PolicyFeature

    from hint.policies.tiny_vla import TinyVLAConfig, TinyVLAPolicy

    cams = ("global", "left_wrist", "right_wrist")
    feats = {
        f"observation.images.{c}": PolicyFeature(FeatureType.VISUAL, (3, 96, 96)) for c in cams
    }
    feats["observation.state"] = PolicyFeature(FeatureType.STATE, (14,))
    out = {"action": PolicyFeature(FeatureType.ACTION, (action_dim,))}
    cfg = TinyVLAConfig(input_features=feats, output_features=out, device="cpu")
    return TinyVLAPolicy(cfg)


def batch(policy, b: int) -> dict:
    cfg = policy.config
    x = {k: torch.rand(b, 3, 96, 96) for k in cfg.image_features}
    x["observation.state"] = torch.randn(b, 14)
    x["action"] = torch.randn(b, cfg.chunk_size, cfg.action_feature.shape[0])
    x["action_is_pad"] = torch.zeros(b, cfg.chunk_size, dtype=torch.bool)
    x["task"] = ["put the red cube in the left bin"] * b
    return x


def timed(fn, n: int, warmup: int) -> list[float]:
    for _ in range(warmup):
        fn()
    out = []
    for _ in range(n):
        t = time.perf_counter()
        fn()
        out.append(time.perf_counter() - t)
    return out


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--threads", type=int, default=1)
    ap.add_argument("--batch", type=int, default=32)
    ap.add_argument("--dataset", default=None)
    ap.add_argument("--variant", default="base")
    ap.add_argument("--train-steps", type=int, default=60)
    args = ap.parse_args()
    torch.set_num_threads(args.threads)
    res: dict = {"threads": args.threads, "loadavg_before": loadavg(), "torch": torch.__version__}

    from hint.injection.adapters.tiny_vla import TinyVLAInjector

    torch.manual_seed(0)
    for dim in (14, 10):
        res[f"parameters_action{dim}"] = sum(p.numel() for p in default_policy(dim).parameters())
    policy = default_policy(14).eval()
    one = batch(policy, 1)
    inj = TinyVLAInjector(policy)
    prior = {"global": np.random.default_rng(0).random(64).astype(np.float32)}
    with torch.inference_mode():
        t = timed(lambda: policy.predict_action_chunk(one), 50, 5)
        res["forward_ms_b1_median"] = round(1e3 * statistics.median(t), 2)
        with inj:

            def biased():
                with inj.step(prior):
                    policy.predict_action_chunk(one)

            t = timed(biased, 50, 5)
        res["forward_ms_b1_with_prior_median"] = round(1e3 * statistics.median(t), 2)

    policy.train()
    big = batch(policy, args.batch)
    opt = torch.optim.AdamW(policy.parameters(), lr=3e-4)

    def step():
        loss, _ = policy.forward(big)
        opt.zero_grad()
        loss.backward()
        opt.step()

    t = timed(step, 15, 3)
    res[f"train_step_s_b{args.batch}_median"] = round(statistics.median(t), 3)
    with inj:

        def biased_step():
            with inj.step({"global": torch.rand(args.batch, 64)}):
                step()

        t = timed(biased_step, 15, 3)
    res[f"train_step_s_b{args.batch}_with_prior_median"] = round(statistics.median(t), 3)

    if args.dataset:
        from hint.policies.tiny_vla.data import build_cache, inspect_dataset
        from hint.policies.tiny_vla.train import TrainConfig, train_tiny_vla

        info = inspect_dataset(args.dataset)
        with tempfile.TemporaryDirectory() as tmp:
            t0 = time.perf_counter()
            cache = build_cache(info, Path(tmp) / "cache", 96, progress=False)
            dt = time.perf_counter() - t0
            res["decode"] = {
                "frames": len(cache),
                "seconds": round(dt, 2),
                "frames_per_s": round(len(cache) / dt, 1),
            }
            tc = TrainConfig(
                variant=args.variant,
                steps=args.train_steps,
                batch_size=args.batch,
                save_every=10**9,
            )
            m = train_tiny_vla(
                args.dataset, Path(tmp) / "run", tc, cache=Path(tmp) / "cache", progress=False
            )
            res["train_run"] = {
                k: m[k] for k in ("variant", "steps", "steps_per_s", "train_s", "final_loss")
            }
    res["loadavg_after"] = loadavg()
    print(json.dumps(res, indent=1))


if __name__ == "__main__":
    main()
