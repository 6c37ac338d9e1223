"""One full-size pi0.5 action step on this CPU, and the paper's latency table around it.

LeRobot's real ``PI05Policy`` at its default size (PaliGemma: SigLIP so400m + Gemma
2B; action expert Gemma 300M), random weights (no download), fp32, 3 views at
224 px, 48 language tokens, chunk 50, 10 denoising steps, batch 1: one
``predict_action_chunk`` after one warm-up call. The router is timed here at full
size too; Grounding DINO and SAM2 are read from the SEMANTICS table. Needs about
14 GB of RAM and several minutes.

    PYTHONPATH=src .venv/bin/python benchmarks/pi05_full_cpu.py [--calls 2] [--no-write]
"""

from __future__ import annotations

import argparse
import os
import sys
import time
from pathlib import Path

import numpy as np
import torch

from injection import two_view_priors
from readme_table import cpu_name, write_section
from runtime_latency import paper_table, router_ms, semantics_ms

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT / "tests" / "injection"))


def build_full_pi05():
    from lerobot.configs.types import FeatureType, PolicyFeature
    from lerobot.policies.pi05.configuration_pi05 import PI05Config
    from lerobot.policies.pi05.modeling_pi05 import PI05Policy

    feats = {
        f"observation.images.{c}": PolicyFeature(FeatureType.VISUAL, (3, 224, 224))
        for c in ("global", "left_wrist", "right_wrist")
    }
    feats["observation.state"] = PolicyFeature(FeatureType.STATE, (14,))
    cfg = PI05Config(
        input_features=feats,
        output_features={"action": PolicyFeature(FeatureType.ACTION, (14,))},
        chunk_size=50,
        n_action_steps=50,
        num_inference_steps=10,
        tokenizer_max_length=48,
        dtype="float32",
        device="cpu",
    )
    torch.manual_seed(0)
    return PI05Policy(cfg).eval()


def main() -> None:
    ap = argparse.ArgumentParser(
        description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter
    )
    ap.add_argument("--calls", type=int, default=2)
    ap.add_argument("--threads", type=int, default=2)
    ap.add_argument("--no-write", action="store_true")
    args = ap.parse_args()
    torch.set_num_threads(args.threads)
    from tiny_policies import count_params, pi05_batch

    t0 = time.perf_counter()
    policy = build_full_pi05()
    build_s = time.perf_counter() - t0
    batch = pi05_batch(policy, batch_size=1)
    batch.pop("action")
    from hint.injection.adapters.pi05 import PI05Injector

    inj = PI05Injector(policy)  # the paper's layers: SigLIP 6,12,14-18,20,24; Gemma 15-18
    priors = two_view_priors(inj)
    times, biased = [], []
    with torch.inference_mode(), inj:
        for i in range(args.calls + 1):
            for which in (0, 1) if i % 2 else (1, 0):  # interleaved, alternating order
                t = time.perf_counter()
                if which:
                    with inj.step(priors):
                        policy.predict_action_chunk(batch)
                else:
                    policy.predict_action_chunk(batch)
                if i:  # the first pair warms up
                    (biased if which else times).append((time.perf_counter() - t) * 1e3)
    pol = float(np.median(times))
    pol_biased = float(np.median(biased))
    params = count_params(policy) / 1e9
    del policy
    rt = router_ms(20)
    sem = semantics_ms()
    dino, sam2 = sem.get("dino", float("nan")), sem.get("sam2", float("nan"))
    load = ", ".join(f"{x:.1f}" for x in os.getloadavg())
    lines = [
        f"Machine: {cpu_name()}, `nproc` = {os.cpu_count()}, torch {torch.__version__}, "
        f"{args.threads} threads, load average {load} at the end, {time.strftime('%Y-%m-%d')}. "
        f"pi0.5: {params:.2f} B parameters, fp32, built in {build_s:.0f} s; "
        f"{len(times)} timed `predict_action_chunk` calls after one warm-up "
        f"({', '.join(f'{t / 1e3:.1f}' for t in times)} s); the same calls with the attention "
        f"prior at the paper's layers, interleaved: {', '.join(f'{t / 1e3:.1f}' for t in biased)} s, "
        f"**bias overhead {pol_biased / pol:.3f}x** (goal <= 1.03).",
        "",
        *paper_table("policy step (pi0.5, full size)", pol, rt, sam2, dino),
    ]
    table = "\n".join(lines)
    print(table)
    if not args.no_write:
        write_section(
            "PI05FULL",
            table,
            intro="### The paper's table with full-size pi0.5 on CPU\n\n"
            "`PYTHONPATH=src .venv/bin/python benchmarks/pi05_full_cpu.py`: LeRobot's real "
            "`PI05Policy` at its default size (random weights), one action step; the "
            "router timed alongside; SAM2 and DINO from the SEMANTICS table.\n",
        )


if __name__ == "__main__":
    main()
