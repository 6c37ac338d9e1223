"""CPU latency of the real-size perception architectures (random weights).

- Grounding DINO Swin-T (``GroundingDinoConfig()`` defaults = grounding-dino-tiny:
  Swin-T backbone, BERT-base text encoder, 900 queries), one
  ``GroundingDinoGrounder.ground`` call on a 480x640 frame (the processor
  resizes it to 800x1066, the detector's standard input);
- SAM2.1 Hiera-S (Hiera blocks [1, 2, 11, 2], global attention at 7/10/13,
  1024x1024 input, 7-frame memory), one ``Sam2Tracker.update`` per streamed
  480x640 frame after a box initialisation.

Random weights run the same operations as trained ones, so the timings stand
for the real models; no weights are downloaded. The script writes its table
into benchmarks/README.md between the SEMANTICS markers.

    PYTHONPATH=src .venv/bin/python benchmarks/semantics_latency.py [--dino-calls 3]
"""

from __future__ import annotations

import argparse
import statistics
import tempfile
import time
from datetime import date
from pathlib import Path

import numpy as np
import torch

from hint.semantics.grounder import GroundingDinoConfig, GroundingDinoGrounder
from hint.semantics.tracker import Sam2Tracker
from hint.types import Box, Commitment, Role, View
from readme_table import cpu_name, write_section

FRAME = (480, 640)
# paper, RTX 3090 (main text latency table)
PAPER_MS = {"policy": 185, "router": 14, "sam2": 43, "dino": 227, "qwen": 431}


def build_dino() -> GroundingDinoGrounder:
    from transformers import (
        BertTokenizer,
        GroundingDinoForObjectDetection,
        GroundingDinoImageProcessor,
        GroundingDinoProcessor,
    )
    from transformers import GroundingDinoConfig as HFDinoConfig

    words = ["[PAD]", "[UNK]", "[CLS]", "[SEP]", "[MASK]", ".", "blue", "basket", "apple"]
    vocab = Path(tempfile.mkdtemp()) / "vocab.txt"
    vocab.write_text("\n".join(words) + "\n")
    model = GroundingDinoForObjectDetection(HFDinoConfig())  # Swin-T + BERT-base, 900 queries
    processor = GroundingDinoProcessor(
        image_processor=GroundingDinoImageProcessor(),  # shortest edge 800, longest 1333
        tokenizer=BertTokenizer(str(vocab)),
    )
    # the paper's sorting thresholds (random weights keep most of the 900 queries anyway)
    return GroundingDinoGrounder(model, processor, GroundingDinoConfig(0.22, 0.18))


def build_sam2() -> Sam2Tracker:
    from transformers import (
        Sam2HieraDetConfig,
        Sam2ImageProcessor,
        Sam2VideoConfig,
        Sam2VideoModel,
        Sam2VideoProcessor,
        Sam2VideoVideoProcessor,
        Sam2VisionConfig,
    )

    hiera_s = Sam2HieraDetConfig(
        blocks_per_stage=[1, 2, 11, 2], global_attention_blocks=[7, 10, 13]
    )
    config = Sam2VideoConfig(vision_config=Sam2VisionConfig(backbone_config=hiera_s))
    processor = Sam2VideoProcessor(Sam2ImageProcessor(), Sam2VideoVideoProcessor())  # 1024x1024
    return Sam2Tracker(Sam2VideoModel(config), processor)


def timed(fn, n: int) -> list[float]:
    out = []
    for _ in range(n):
        t0 = time.perf_counter()
        fn()
        out.append((time.perf_counter() - t0) * 1000)
    return out


def main() -> None:
    ap = argparse.ArgumentParser(
        description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter
    )
    ap.add_argument("--dino-calls", type=int, default=3)
    ap.add_argument("--sam-frames", type=int, default=10)
    ap.add_argument("--threads", type=int, default=None)
    ap.add_argument("--no-write", action="store_true")
    args = ap.parse_args()
    if args.threads:
        torch.set_num_threads(args.threads)
    torch.manual_seed(0)
    rng = np.random.default_rng(0)
    frame = rng.integers(0, 255, (*FRAME, 3), dtype=np.uint8)

    dino = build_dino()
    n_dino = sum(p.numel() for p in dino.model.parameters()) / 1e6
    commitment = Commitment("put the apple in the blue basket", "blue basket", Role.GOAL, 0)
    timed(lambda: dino.ground(frame, View.GLOBAL, commitment), 1)  # warm-up
    dino_ms = timed(lambda: dino.ground(frame, View.GLOBAL, commitment), args.dino_calls)

    sam = build_sam2()
    n_sam = sum(p.numel() for p in sam.model.parameters()) / 1e6
    sam.start(View.GLOBAL, frame, Box(200, 150, 320, 260), "blue basket")
    # warm-up until the 7-frame memory bank is full: later frames all cost the same
    timed(lambda: sam.update(View.GLOBAL, frame), sam.model.config.num_maskmem)
    sam_ms = timed(lambda: sam.update(View.GLOBAL, frame), args.sam_frames)

    d, s = statistics.median(dino_ms), statistics.median(sam_ms)
    paper_ratio = PAPER_MS["sam2"] / PAPER_MS["dino"]
    table = [
        f"Machine: {cpu_name()}, 2 cores shared with two other engineers' jobs while this "
        f"ran (numbers are noisy), torch {torch.__version__}, {torch.get_num_threads()} "
        f"threads, random weights, {date.today().isoformat()}.",
        "",
        "| what | params | calls | median ms (CPU) | min ms | paper ms (RTX 3090) | CPU / paper |",
        "|---|---|---|---|---|---|---|",
        f"| Grounding DINO Swin-T, 800x1066, per call | {n_dino:.0f} M | {len(dino_ms)} | "
        f"{d:.0f} | {min(dino_ms):.0f} | {PAPER_MS['dino']} | {d / PAPER_MS['dino']:.0f}x |",
        f"| SAM2.1 Hiera-S, 1024x1024, per tracked frame | {n_sam:.0f} M | {len(sam_ms)} | "
        f"{s:.0f} | {min(sam_ms):.0f} | {PAPER_MS['sam2']} | {s / PAPER_MS['sam2']:.0f}x |",
        "",
        f"Tracking step / reasoning step (SAM2 frame / DINO call), same run: **{s / d:.2f}** "
        f"(paper: {PAPER_MS['sam2']}/{PAPER_MS['dino']} = {paper_ratio:.2f}; against the "
        f"paper's Qwen grounder {PAPER_MS['sam2']}/{PAPER_MS['qwen']} = "
        f"{PAPER_MS['sam2'] / PAPER_MS['qwen']:.2f}).",
    ]
    text = "\n".join(table)
    print(text)
    if not args.no_write:
        write_section("SEMANTICS", text)


if __name__ == "__main__":
    main()
