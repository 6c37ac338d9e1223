"""Pattern Router inference latency on CPU at full size.

3 views at 120x160, 12-frame state/effort history, batch 1, eval mode, no
grad. Reports median and p99 over N timed calls after warm-up, and writes
them into benchmarks/README.md (between the ROUTER markers).

    .venv/bin/python benchmarks/router_inference.py [--calls 300] [--threads N]
"""

from __future__ import annotations

import argparse
import os
import time

import numpy as np
import torch

from hint.patterns.router import PatternRouter, RouterConfig, preprocess_images
from readme_table import cpu_name, write_section


def main() -> None:
    ap = argparse.ArgumentParser(
        description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter
    )
    ap.add_argument("--calls", type=int, default=300)
    ap.add_argument("--warmup", type=int, default=20)
    ap.add_argument("--threads", type=int, default=None, help="torch threads (default: torch's)")
    ap.add_argument("--no-write", action="store_true", help="print only")
    args = ap.parse_args()
    if args.threads:
        torch.set_num_threads(args.threads)

    cfg = RouterConfig()
    model = PatternRouter(cfg).eval()
    rng = np.random.default_rng(0)
    frames = torch.from_numpy(rng.integers(0, 256, (3, 3, 224, 224), dtype=np.uint8))
    state = torch.randn(1, cfg.history, cfg.state_dim)
    effort = torch.randn(1, cfg.history, cfg.effort_dim)

    def call(with_preprocess: bool) -> float:
        t = time.perf_counter()
        with torch.inference_mode():
            images = preprocess_images(frames)[None] if with_preprocess else pre
            model(images, state, effort)
        return (time.perf_counter() - t) * 1e3

    pre = preprocess_images(frames)[None]
    rows = {}
    for name, with_pre in (("router forward", False), ("preprocess 224->120x160 + forward", True)):
        for _ in range(args.warmup):
            call(with_pre)
        ms = np.array([call(with_pre) for _ in range(args.calls)])
        rows[name] = (float(np.median(ms)), float(np.percentile(ms, 99)))

    machine = (
        f"{cpu_name()}, {os.cpu_count()} cores, torch {torch.__version__}, "
        f"{torch.get_num_threads()} threads"
    )
    lines = [
        f"Machine: {machine}. {args.calls} calls after {args.warmup} warm-up, batch 1, "
        f"3 views, {cfg.history}-frame history, {time.strftime('%Y-%m-%d')}.",
        "",
        "| what | median ms | p99 ms | median vs 30 ms goal |",
        "|---|---|---|---|",
    ]
    for name, (med, p99) in rows.items():
        lines.append(f"| {name} | {med:.1f} | {p99:.1f} | {med / 30:.2f}x |")
    table = "\n".join(lines)
    print(table)
    if not args.no_write:
        write_section("ROUTER", table)


if __name__ == "__main__":
    main()
