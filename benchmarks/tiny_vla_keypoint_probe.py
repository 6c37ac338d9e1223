"""Capacity probe: can tiny_vla's keypoint CNN alone find the current target in one view?

Train the keypoint branch (the policy's own module, 16 keypoints, spatial softmax) plus a
linear head to regress the target's box centre (``hint.box.<view>``) in one view from the
images of a frame cache, then report the median error in pixels on a second cache
(scenes it never saw) and on the training one. ``--position-bias`` adds the learned
logit map of ``--keypoint-position-bias``. Raw images: a ``.prior`` render's cache;
highlighted: a ``.hint`` one.

    PYTHONPATH=src .venv/bin/python benchmarks/tiny_vla_keypoint_probe.py \
        RUN/cache/0 RUN/cache/4 --steps 2500 [--position-bias]
"""

from __future__ import annotations

import argparse
import time
from pathlib import Path

import numpy as np
import torch
from torch import nn


def keypoint_branch(image_size: int, keypoints: int, channels: int, position_bias: bool):
    """The policy's keypoint CNN (and its bias map, for one view), built from its config."""
    from lerobot.configs.types import FeatureType, PolicyFeature

    from hint.policies.tiny_vla import TinyVLAConfig
    from hint.policies.tiny_vla.modeling_tiny_vla import TinyVLA

    feats = {
        "observation.images.view": PolicyFeature(FeatureType.VISUAL, (3, image_size, image_size)),
        "observation.state": PolicyFeature(FeatureType.STATE, (1,)),
    }
    cfg = TinyVLAConfig(
        input_features=feats,
        output_features={"action": PolicyFeature(FeatureType.ACTION, (1,))},
        image_size=image_size,
        keypoints=keypoints,
        stem_channels=channels,
        keypoint_position_bias=position_bias,
        device="cpu",
    )
    model = TinyVLA(cfg)  # one view: its bias map is (1, K, h, w), broadcast over the batch
    return model.keypoint_maps, model.keypoint_bias


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawTextHelpFormatter)
    ap.add_argument("train_cache", type=Path, help="frame cache to train on (RUN/cache/K)")
    ap.add_argument("test_cache", type=Path, help="frame cache of scenes not trained on")
    ap.add_argument("--view", type=int, default=0, help="view index in the cache (0: global)")
    ap.add_argument("--steps", type=int, default=2500)
    ap.add_argument("--batch", type=int, default=32)
    ap.add_argument("--lr", type=float, default=3e-4, help="the policy's (3e-4)")
    ap.add_argument("--keypoints", type=int, default=16)
    ap.add_argument("--channels", type=int, default=32, help="stem_channels (32)")
    ap.add_argument("--position-bias", action="store_true")
    ap.add_argument("--frames", type=int, default=400, help="frames scored per cache (400)")
    ap.add_argument("--seed", type=int, default=0)
    args = ap.parse_args()
    torch.set_num_threads(1)
    torch.manual_seed(args.seed)

    from hint.policies.tiny_vla.data import FrameCache
    from hint.policies.tiny_vla.modeling_tiny_vla import KEYPOINT_BIAS_GAIN, spatial_softmax

    def load(path: Path):
        cache = FrameCache(path)
        if cache.target_xy is None:
            raise SystemExit(f"{path} holds no target boxes")
        xy = np.asarray(cache.target_xy[:, args.view], np.float32)
        return cache, xy, np.flatnonzero(~np.isnan(xy).any(1))

    train, test = load(args.train_cache), load(args.test_cache)
    size = train[0].images.shape[-1]
    maps, bias = keypoint_branch(size, args.keypoints, args.channels, args.position_bias)
    head = nn.Linear(2 * args.keypoints, 2)
    params = [*maps.parameters(), *head.parameters(), *([bias] if bias is not None else [])]
    opt = torch.optim.AdamW(params, lr=args.lr, weight_decay=1e-4)

    def predict(cache, idx):
        im = np.ascontiguousarray(cache.images[np.sort(idx), args.view])
        logits = maps(torch.from_numpy(im).float().div(255.0) - 0.5)
        if bias is not None:
            logits = logits + KEYPOINT_BIAS_GAIN * bias
        return head(spatial_softmax(logits).flatten(1))

    rng = np.random.default_rng(args.seed)
    t0 = time.perf_counter()
    for _ in range(args.steps):
        idx = np.sort(rng.choice(train[2], args.batch))
        loss = (predict(train[0], idx) - torch.from_numpy(train[1][idx])).abs().mean()
        opt.zero_grad()
        loss.backward()
        opt.step()
    print(
        f"keypoint CNN ({args.keypoints} keypoints, position bias {args.position_bias}), "
        f"{args.steps} steps in {time.perf_counter() - t0:.0f} s; target centre error, px at "
        f"{size} px (view {args.view}):"
    )
    with torch.no_grad():
        for name, (cache, xy, ok) in (("unseen", test), ("training", train)):
            idx = np.sort(np.random.default_rng(1).choice(ok, min(args.frames, len(ok)), False))
            err = np.linalg.norm(predict(cache, idx).numpy() - xy[idx], axis=1) * size / 2
            print(f"  {name} scenes: median {np.median(err):.1f}, p90 {np.percentile(err, 90):.1f}")


if __name__ == "__main__":
    main()
