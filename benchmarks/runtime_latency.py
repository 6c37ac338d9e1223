"""Closed-loop latency on CPU: HINT's own per-step cost, and sync vs async reasoning.

1. HINT overhead on tracking frames, excluding model inference: the agent's
   scheduling, gate, highlight and prior (``overhead`` in the step timings) plus
   the attention-bias construction (the same ACT forward with the prior vs
   without, interleaved). Goal: <= 2 ms.
2. Control-step latency p50/p99 on reasoning vs tracking frames, synchronous
   vs asynchronous reasoning. The grounder is HINT-Bench's oracle made to take
   the paper's Grounding DINO latency (227 ms on an RTX 3090) per call, so the
   comparison isolates the scheduling; the policy is LeRobot's ACT at its
   default size (ResNet-18, 3 views at 224 px), which computes its action chunk
   every step with the prior, while the scripted expert drives the arms so the
   episode has its real pattern transitions.
3. The paper's latency table next to this CPU's, as ratios to the policy step:
   ACT and the router are timed here; Grounding DINO and SAM2 are read from the
   SEMANTICS table (benchmarks/semantics_latency.py, same machine).

    PYTHONPATH=src MUJOCO_GL=egl .venv/bin/python benchmarks/runtime_latency.py [--no-write]
"""

from __future__ import annotations

import argparse
import os
import re
import sys
import time
from pathlib import Path

import numpy as np
import torch

from readme_table import README, cpu_name, write_section

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT / "tests" / "runtime"))  # the ACT checkpoint builder of the tests

PAPER_MS = {"policy": 185, "router": 14, "sam2": 43, "dino": 227, "qwen": 431}
GROUNDER_DELAY_S = PAPER_MS["dino"] / 1e3


class SlowOracleGrounder:
    def __init__(self, inner, delay=GROUNDER_DELAY_S):
        self.inner, self.delay, self.privileged = inner, delay, True

    def ground(self, image, view, commitment):
        time.sleep(self.delay)
        return self.inner.ground(image, view, commitment)


class ActComputesExpertDrives:
    """ACT runs its real forward (with the step's prior) every step; the expert's action
    is what the arms get, so the episode goes through its real pattern transitions."""

    def __init__(self, act, expert):
        self.act_policy, self.expert = act, expert
        self.injector, self.device, self.name = act.injector, "cpu", "act+expert"

    def reset(self):
        self.act_policy.reset()
        self.expert.reset()

    def act(self, inp):
        self.act_policy.policy.reset()  # a fresh chunk every step: the full forward each time
        self.act_policy.act(inp)
        return self.expert.act(inp)

    def close(self):
        self.act_policy.close()


def pct(x, q):
    return float(np.percentile(np.asarray(x, dtype=np.float64), q)) if len(x) else float("nan")


def episode(act_path: str, async_reasoning: bool, seed: int, max_steps: int | None):
    from hint.bench.facts import scene_facts
    from hint.eval.runner import EvalConfig, make_env, make_perception, make_router
    from hint.runtime.agent import AgentConfig, HintAgent
    from hint.runtime.policy import ExpertPolicy, LeRobotPolicy
    from hint.semantics.perception import Perception

    cfg = EvalConfig(
        task="sorting", setting="mixed", planner="oracle", image_size=224, max_steps=max_steps
    )
    env = make_env(cfg)
    obs, _ = env.reset(seed=seed)
    agent_cfg = AgentConfig(async_reasoning=async_reasoning)
    p = make_perception(cfg, env, agent_cfg)
    perception = Perception(p.planner, SlowOracleGrounder(p.grounder), p.tracker)
    policy = ActComputesExpertDrives(LeRobotPolicy.from_pretrained(act_path), ExpertPolicy(env))
    agent = HintAgent(policy, make_router(cfg, env), perception, agent_cfg)
    from hint.runtime.policy import PolicyInput

    warm = PolicyInput({k: obs["pixels"][k] for k in obs["pixels"]}, obs["agent_pos"], "warm-up")
    for _ in range(3):  # the first forwards of a fresh model are slow (allocator, kernels)
        policy.act_policy.policy.reset()
        policy.act_policy.act(warm)
    agent.reset(env.variant.instruction, obs, scene=scene_facts(env.variant))
    recs = []
    for _ in range(env.max_steps):
        action, rec = agent.step(obs)
        recs.append(rec)
        obs, _, term, trunc, _ = env.step(action)
        if term or trunc or policy.expert._expert.finished:
            break
    agent.close()
    env.close()
    return recs


def bias_cost(act_path: str, pairs: int) -> tuple[float, float, float]:
    """ACT forward without / with a non-zero prior (medians, interleaved), and the median
    time spent building the bias in the biased calls (``make_step`` + every ``bias_for``)."""
    from hint.runtime.policy import LeRobotPolicy, PolicyInput

    pol = LeRobotPolicy.from_pretrained(act_path)
    inj = pol.injector
    spent = [0.0]

    def timed(fn):
        def call(*a, **k):
            t0 = time.perf_counter()
            try:
                return fn(*a, **k)
            finally:
                spent[0] += (time.perf_counter() - t0) * 1e3

        return call

    inj.engine.bias_for = timed(inj.engine.bias_for)  # instance attribute: the hooks call it
    inj.make_step = timed(inj.make_step)
    rng = np.random.default_rng(0)
    imgs = {
        v: rng.integers(0, 256, (224, 224, 3), dtype=np.uint8)
        for v in ("global", "left_wrist", "right_wrist")
    }
    mask = np.zeros((224, 224), bool)
    mask[60:120, 80:150] = True
    priors = inj.priors_from_masks(
        {"global": mask, "left_wrist": None, "right_wrist": None}, ["global"], {"global": 1.0}
    )
    plain, biased, build = [], [], []
    for i in range(pairs + 3):
        for with_prior, out in ((False, plain), (True, biased)):
            pol.policy.reset()
            inp = PolicyInput(imgs, np.zeros(14, np.float32), "x", priors if with_prior else None)
            spent[0] = 0.0
            t0 = time.perf_counter()
            pol.act(inp)
            if i >= 3:
                out.append((time.perf_counter() - t0) * 1e3)
                if with_prior:
                    build.append(spent[0])
    pol.close()
    return float(np.median(plain)), float(np.median(biased)), float(np.median(build))


def router_ms(calls: int) -> float:
    """Median ms of the full-size Pattern Router step (3 views at 224 px, gate included)."""
    from hint.patterns.online import OnlinePatternRouter
    from hint.patterns.router import PatternRouter, RouterConfig
    from hint.types import Observation, View

    torch.manual_seed(0)
    online = OnlinePatternRouter(PatternRouter(RouterConfig()))
    rng = np.random.default_rng(0)
    views = (View.GLOBAL, View.LEFT_WRIST, View.RIGHT_WRIST)
    obs = Observation(
        {v: rng.integers(0, 256, (224, 224, 3), dtype=np.uint8) for v in views},
        np.zeros(14, np.float32),
        np.zeros(14, np.float32),
    )
    times = []
    for i in range(calls + 3):
        t0 = time.perf_counter()
        online.step(obs)
        if i >= 3:
            times.append((time.perf_counter() - t0) * 1e3)
    return float(np.median(times))


def paper_table(policy_name: str, pol: float, rt: float, sam2: float, dino: float) -> list[str]:
    """The paper's latency accounting (supplement) with this machine's modules, as markdown
    rows: per module and per frame path, in ms and as ratios to each side's policy step."""
    paper = PAPER_MS
    rows = [
        (policy_name, pol, paper["policy"]),
        ("router", rt, paper["router"]),
        ("tracker (SAM2.1 Hiera-S)", sam2, paper["sam2"]),
        ("grounder (Grounding DINO Swin-T)", dino, paper["dino"]),
        (
            "reasoning frame (policy + router + grounder)",
            pol + rt + dino,
            paper["policy"] + paper["router"] + paper["dino"],
        ),
        (
            "tracking frame (policy + router + tracker)",
            pol + rt + sam2,
            paper["policy"] + paper["router"] + paper["sam2"],
        ),
        ("auxiliary overhead, reasoning frame", rt + dino, paper["router"] + paper["dino"]),
        ("auxiliary overhead, tracking frame", rt + sam2, paper["router"] + paper["sam2"]),
    ]
    out = [
        "| module / frame | CPU ms | x policy step | paper ms (RTX 3090, pi0.5) | x policy step |",
        "|---|---|---|---|---|",
    ]
    for name, cpu, ref in rows:
        out.append(
            f"| {name} | {cpu:.0f} | {cpu / pol:.3f} | {ref} | {ref / paper['policy']:.2f} |"
        )
    return out


def semantics_ms() -> dict[str, float]:
    """Grounding DINO / SAM2 medians from the SEMANTICS table of benchmarks/README.md."""
    text = README.read_text()
    out = {}
    for key, pattern in (
        ("dino", r"\| Grounding DINO[^|]*\|[^|]*\|[^|]*\| (\d+)"),
        ("sam2", r"\| SAM2\.1[^|]*\|[^|]*\|[^|]*\| (\d+)"),
    ):
        m = re.search(pattern, text)
        if m:
            out[key] = float(m.group(1))
    return out


def main() -> None:
    ap = argparse.ArgumentParser(
        description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter
    )
    ap.add_argument("--seed", type=int, default=1)
    ap.add_argument("--max-steps", type=int, default=None)
    ap.add_argument("--pairs", type=int, default=30, help="interleaved ACT calls for the bias cost")
    ap.add_argument("--threads", type=int, default=2)
    ap.add_argument("--no-write", action="store_true")
    args = ap.parse_args()
    torch.set_num_threads(args.threads)
    import tempfile

    from runtime_fixtures import build_act_checkpoint

    tmp = Path(tempfile.mkdtemp())
    act_path = str(build_act_default(tmp / "act", build_act_checkpoint))
    t0 = time.perf_counter()
    runs = {mode: episode(act_path, mode, args.seed, args.max_steps) for mode in (False, True)}
    plain, biased, build = bias_cost(act_path, args.pairs)
    rt_ms = router_ms(args.pairs)
    wall = time.perf_counter() - t0

    tracking = [r for r in runs[False] if r.kind == "tracking"]
    overhead = [r.timings["overhead"] for r in tracking]
    policy = [r.timings["policy"] for r in tracking]
    load = ", ".join(f"{x:.1f}" for x in os.getloadavg())
    lines = [
        f"Machine: {cpu_name()}, `nproc` = {os.cpu_count()}, torch {torch.__version__}, "
        f"{args.threads} threads, load average {load} at the end, {time.strftime('%Y-%m-%d')}; "
        f"one sorting (mixed) episode per mode, seed {args.seed}, 224 px, wall {wall:.0f} s.",
        "",
        "HINT's own cost per tracking frame (model inference excluded; the policy was warmed up "
        "with 3 forwards before each episode):",
        "",
        "| part | median ms | p99 ms |",
        "|---|---|---|",
        f"| agent: scheduling, gate bookkeeping, highlight, prior ({len(overhead)} tracking frames) "
        f"| {pct(overhead, 50):.2f} | {pct(overhead, 99):.2f} |",
        f"| attention-bias construction (make_step + bias_for at every ACT decoder layer, "
        f"timed inside {args.pairs} biased forwards) | {build:.2f} | - |",
        f"| **total** (goal <= 2 ms) | **{pct(overhead, 50) + build:.2f}** | - |",
        "",
        f"For scale, the ACT forward itself: {plain:.1f} ms unbiased, {biased:.1f} ms biased "
        f"(medians of {args.pairs} interleaved pairs, ratio {biased / plain:.3f}).",
        "",
        f"Control-step latency (ms), grounder = oracle + {GROUNDER_DELAY_S * 1e3:.0f} ms per call "
        "(the paper's Grounding DINO on an RTX 3090), ACT forward every step:",
        "",
        "| mode | reasoning frames | p50 | p99 | tracking frames | p50 | p99 |",
        "|---|---|---|---|---|---|---|",
    ]
    for mode, recs in runs.items():
        rz = [r.timings["total"] for r in recs if r.kind == "reasoning"]
        tr = [r.timings["total"] for r in recs if r.kind == "tracking"]
        lines.append(
            f"| {'async' if mode else 'sync'} | {len(rz)} | {pct(rz, 50):.0f} | {pct(rz, 99):.0f} "
            f"| {len(tr)} | {pct(tr, 50):.0f} | {pct(tr, 99):.0f} |"
        )
    sem = semantics_ms()
    pol_ms = pct(policy, 50)
    dino, sam2 = sem.get("dino", float("nan")), sem.get("sam2", float("nan"))
    lines += [
        "",
        "The paper's latency accounting with this CPU's modules (policy = ACT at default size, "
        "timed in the episodes above, the router at full size (ResNet-18 trunk, 3 views) timed "
        f"separately ({args.pairs} calls); SAM2 and DINO from the SEMANTICS table "
        "above, random weights):",
        "",
        *paper_table("policy step", pol_ms, rt_ms, sam2, dino),
    ]
    table = "\n".join(lines)
    print(table)
    if not args.no_write:
        write_section(
            "RUNTIME",
            table,
            intro="## Closed-loop latency (CPU)\n\n"
            "`PYTHONPATH=src MUJOCO_GL=egl .venv/bin/python benchmarks/runtime_latency.py`"
            " (see its docstring for what is timed).\n",
        )


def build_act_default(root: Path, builder) -> Path:
    """LeRobot's ACT at its default size (ResNet-18, dim 512, 4+1 layers) for 3 x 224 px."""
    return builder(root, size=224, default_size=True)


if __name__ == "__main__":
    main()
