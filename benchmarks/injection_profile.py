"""What the attention prior adds to a pi0.5 call, op by op (torch.profiler, CPU).

Wall-clock ratios of biased/unbiased calls scatter by several percent on a
shared 2-core machine, more than the 3 % goal. This script counts instead: it
profiles one unbiased and one biased ``predict_action_chunk`` of the same
reduced-width PI05Policy as benchmarks/injection.py (prior at the paper's
layers on 2 of 3 views), lists the ops whose call counts differ, and prices
the extra calls at the unbiased run's mean time per call of that op.

    PYTHONPATH=src .venv/bin/python benchmarks/injection_profile.py [--no-write]
"""

from __future__ import annotations

import os
import sys
import time
from pathlib import Path

import torch
from torch.profiler import ProfilerActivity, profile

from injection import PI05_PAPER_DEPTHS, two_view_priors
from readme_table import cpu_name, write_section

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "tests" / "injection"))


def ops(fn) -> dict[str, tuple[int, float]]:
    with profile(activities=[ProfilerActivity.CPU]) as prof:
        fn()
    return {e.key: (e.count, e.self_cpu_time_total / 1e3) for e in prof.key_averages()}


def main() -> None:
    from tiny_policies import build_pi05, pi05_batch

    from hint.injection.adapters.pi05 import PI05Injector

    torch.set_num_threads(1)
    pi05 = build_pi05(**PI05_PAPER_DEPTHS)
    batch = pi05_batch(pi05, batch_size=1)
    batch.pop("action")
    inj = PI05Injector(pi05)
    priors = two_view_priors(inj)

    def biased():
        with inj.step(priors):
            pi05.predict_action_chunk(batch)

    with inj, torch.inference_mode():
        for _ in range(2):  # warm-up
            pi05.predict_action_chunk(batch)
            biased()
        plain = ops(lambda: pi05.predict_action_chunk(batch))
        bias = ops(biased)
    total = sum(t for _, t in plain.values())
    extra = 0.0
    lines = [
        f"Machine: {cpu_name()}, 1 thread, load average "
        f"{', '.join(f'{x:.1f}' for x in os.getloadavg())}, {time.strftime('%Y-%m-%d')}. "
        f"Unbiased call: {total:.0f} ms self CPU over all ops.",
        "",
        "| op | calls unbiased | calls biased | extra calls x mean ms per call (unbiased) |",
        "|---|---|---|---|",
    ]
    for name in sorted(set(plain) | set(bias)):
        n0, t0 = plain.get(name, (0, 0.0))
        n1, t1 = bias.get(name, (0, 0.0))
        if n1 == n0:
            continue
        per = t0 / n0 if n0 else t1 / max(n1, 1)
        cost = (n1 - n0) * per
        extra += cost
        lines.append(f"| `{name}` | {n0} | {n1} | {cost:.2f} ms |")
    lines += [
        "",
        f"**Extra work: {extra:.1f} ms = {100 * extra / total:.2f} % of the unbiased call** "
        "(goal <= 3 %). Ops whose call count is the same in both runs (matmuls, softmax, "
        "SDPA) are not counted: the prior adds a mask operand, not calls.",
    ]
    table = "\n".join(lines)
    print(table)
    if "--no-write" not in sys.argv:
        write_section(
            "INJECTION_PROFILE",
            table,
            intro="### Bias overhead by op count (pi0.5)\n\n"
            "`PYTHONPATH=src .venv/bin/python benchmarks/injection_profile.py`: "
            "torch.profiler on one unbiased and one biased reduced-width pi0.5 call; "
            "the extra calls priced at the unbiased mean per call.\n",
        )


if __name__ == "__main__":
    main()
