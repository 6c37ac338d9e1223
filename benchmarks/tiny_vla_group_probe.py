"""Does a tiny_vla vision encoder know fruit from vegetable? A linear probe on its tokens.

Easy sorting asks the policy to carry a fruit to the blue basket and a vegetable to the
red one; docs/tiny_vla.md found the base from random weights does not learn that
binding. This probe asks whether the *features* hold the item's group and category at
all: it runs each encoder on the frames of `hint pretrain-vision` (OUT/frames.npz),
takes the patch tokens whose patch is mostly an item (the receptacles left out), fits
a linear classifier (fruit / vegetable, and the item's category) on the training
episodes' tokens and scores it on the held-out episodes' (vision_config.json's split).

Encoders: a `hint pretrain-vision` OUT (its vision.safetensors), or a tiny_vla policy
folder (its model.safetensors, the `model.` encoder tensors); `random` for an untrained
encoder of the same sizes (seed 0).

    PYTHONPATH=src .venv/bin/python benchmarks/tiny_vla_group_probe.py PRETRAIN_OUT \\
        random checkpoints/tiny_vla_sorting_base checkpoints/vision/sorting ...
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path

import numpy as np
import torch
from safetensors.torch import load_file

from hint.policies.tiny_vla.modeling_tiny_vla import TinyVLA
from hint.policies.tiny_vla.pretrain_vision import (
    ENCODER_PREFIXES,
    GROUP_NONE,
    PretrainConfig,
    encoder_config,
    image_stats,
    patch_shares,
    to_input,
)


def encoder_state(source: str) -> dict | None:
    if source == "random":
        return None
    path = Path(source)
    if (path / "vision.safetensors").exists():
        return load_file(path / "vision.safetensors")
    state = load_file(path / "model.safetensors")
    return {
        k[len("model.") :]: v
        for k, v in state.items()
        if k[len("model.") :].startswith(ENCODER_PREFIXES)
    }


@torch.no_grad()
def tokens(model: TinyVLA, images: np.ndarray, mean, std, batch: int = 64) -> np.ndarray:
    out = [
        model.encode_views(to_input(images[i : i + batch], mean, std))[0]
        for i in range(0, len(images), batch)
    ]
    return torch.cat(out).numpy()  # (N, V*T, d)


def fit_and_score(x_tr, y_tr, x_te, y_te, classes: int, steps: int = 300) -> float:
    """Multinomial logistic regression (standardised features, L2 1e-3, Adam)."""
    mu, sd = x_tr.mean(0), x_tr.std(0) + 1e-6
    xt = torch.from_numpy((x_tr - mu) / sd).float()
    xe = torch.from_numpy((x_te - mu) / sd).float()
    yt = torch.from_numpy(y_tr).long()
    lin = torch.nn.Linear(xt.shape[1], classes)
    opt = torch.optim.Adam(lin.parameters(), lr=1e-2, weight_decay=1e-3)
    for _ in range(steps):
        loss = torch.nn.functional.cross_entropy(lin(xt), yt)
        opt.zero_grad()
        loss.backward()
        opt.step()
    with torch.no_grad():
        return float((lin(xe).argmax(-1).numpy() == y_te).mean())


def main() -> None:
    ap = argparse.ArgumentParser(
        description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter
    )
    ap.add_argument("frames", help="a `hint pretrain-vision` OUT (frames.npz, vision_config.json)")
    ap.add_argument("encoders", nargs="+", help="random, a pretrain OUT, or a policy folder")
    ap.add_argument(
        "--min-share", type=float, default=0.3, help="item share of a probed patch (0.3)"
    )
    args = ap.parse_args()
    torch.set_num_threads(2)
    root = Path(args.frames)
    record = json.loads((root / "vision_config.json").read_text())
    with np.load(root / "frames.npz") as z:
        images, classes, episode = z["images"], z["classes"], z["episode"]
        meta = json.loads(str(z["meta"]))
    cfg = PretrainConfig(**{k: record["config"][k] for k in ("image_size", "patch_size")})
    shares = patch_shares(classes, cfg.grid, len(meta["classes"]))  # (N, V, T, C)
    group_of = np.array(meta["group_of_class"])
    items = [
        c
        for c in range(1, len(meta["classes"]))
        if meta["groups"][group_of[c]] not in (GROUP_NONE,)
    ]
    item_share = shares[..., items]  # (N, V, T, I)
    keep = item_share.sum(-1) >= args.min_share  # (N, V, T)
    label = np.array(items)[item_share.argmax(-1)]  # class index of the patch's main item
    group = group_of[label]
    test = np.isin(episode, record["held_out_episodes"])
    n, v, t = keep.shape
    ep_of = np.broadcast_to(test[:, None, None], keep.shape)
    tr, te = keep & ~ep_of, keep & ep_of
    mean, std = image_stats(images[~test])
    print(
        f"{int(tr.sum())} training / {int(te.sum())} held-out item patches (>= {args.min_share:.0%} item)"
    )
    print("| encoder | fruit / vegetable | category |")
    print("|---|---:|---:|")

    def majority(y: np.ndarray) -> float:
        counts = np.unique(y, return_counts=True)[1]
        return counts.max() / counts.sum()

    print(f"| majority guess | {majority(group[te]):.1%} | {majority(label[te]):.1%} |")
    for source in args.encoders:
        torch.manual_seed(0)
        model = TinyVLA(encoder_config(cfg, meta["views"])).eval()
        state = encoder_state(source)
        if state is not None:
            model.load_state_dict(state, strict=False)
        feats = tokens(model, images, mean, std).reshape(n, v, t, -1)
        g_ids = {g: i for i, g in enumerate(sorted(set(group[keep])))}
        c_ids = {c: i for i, c in enumerate(sorted(set(label[keep])))}
        gy = np.array([g_ids.get(g, -1) for g in group.ravel()]).reshape(group.shape)
        cy = np.array([c_ids.get(c, -1) for c in label.ravel()]).reshape(label.shape)
        acc_g = fit_and_score(feats[tr], gy[tr], feats[te], gy[te], len(g_ids))
        acc_c = fit_and_score(feats[tr], cy[tr], feats[te], cy[te], len(c_ids))
        print(f"| {source} | {acc_g:.1%} | {acc_c:.1%} |")


if __name__ == "__main__":
    main()
