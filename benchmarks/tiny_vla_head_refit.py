"""Can the action queries' features read the item's x at the parked pose? Open loop.

A trained run's policy is frozen; its action-query outputs (the features the linear action
head reads) are taken on ``--frames`` random frames of a frame cache plus every episode's
first frame (the arm parked: only the cameras say where the item is). Three readouts of the
demonstrated x-y-z offsets of both arms (each chunk action minus the measured end effector,
metres) are compared at the episode starts, left arm, 1 s ahead:

- the trained head;
- the best linear head for all frames and phases (least squares, as the trained head is
  one linear map shared by all queries);
- a 2-layer MLP fit on the frames of half the episodes and scored on the other half
  (a nonlinear readout, and whether it generalises);
- with ``--start-weight W`` (default 200), a linear head fit on the same half with the
  episode starts drawn W times as often, and, for runs with a target head, that head plus
  ``gain(q) * A(centres)`` on the target head's standardised estimate (the form of
  ``--target-conditioning``): can one readout of these features read x at the starts of
  unseen scenes when the starts count?

With a target head (``--target-loss``), its estimate of the target's centre in the first
view at the starts is printed too: what the pooled features know of the item's place.
If only the MLP on seen episodes reads x, the features hold x for those scenes but not in
a form one readout shares across phases and scenes: the network itself must change.

    PYTHONPATH=src:benchmarks .venv/bin/python benchmarks/tiny_vla_head_refit.py RUN \
        --cache RUN/cache/0
"""

from __future__ import annotations

import numpy as np
import torch

from hint.bench.ik import EE_DIM_PER_ARM
from hint.policies.tiny_vla.data import episode_positions
from tiny_vla_grasp_error import ee_probe, run_parser


def fit_mlp(x: np.ndarray, y: np.ndarray, steps: int, seed: int) -> torch.nn.Module:
    """A 2-hidden-layer MLP on (rows, d) -> (rows, k), L1 on std-scaled targets."""
    torch.manual_seed(seed)
    xt, yt = torch.from_numpy(x).float(), torch.from_numpy(y).float()
    scale = yt.std(0)
    mlp = torch.nn.Sequential(
        torch.nn.Linear(x.shape[1], 256),
        torch.nn.GELU(),
        torch.nn.Linear(256, 256),
        torch.nn.GELU(),
        torch.nn.Linear(256, y.shape[1]),
    )
    opt = torch.optim.AdamW(mlp.parameters(), 1e-3)
    for _ in range(steps):
        j = torch.randint(0, len(xt), (512,))
        loss = ((mlp(xt[j]) - yt[j]) / scale).abs().mean()
        opt.zero_grad()
        loss.backward()
        opt.step()
    return mlp.eval()


def fit_weighted(
    x: np.ndarray,
    centres: np.ndarray | None,
    y: np.ndarray,
    weight: np.ndarray,
    steps: int,
    seed: int,
):
    """Linear head on (n, chunk, d) features -> (n, chunk, k) offsets, plus ``gain(q) *
    A(c)`` when ``centres`` (n, c) are given; frames drawn in proportion to ``weight``, L1
    on std-scaled targets. Returns the fitted readout as a function of (features, centres)."""
    torch.manual_seed(seed)
    q, yt = torch.from_numpy(x).float(), torch.from_numpy(y).float()
    d, k = q.shape[-1], yt.shape[-1]
    head = torch.nn.Linear(d, k)
    params = list(head.parameters())
    if centres is not None:
        c = torch.from_numpy(centres).float()
        gain, to_action = torch.nn.Linear(d, k), torch.nn.Linear(c.shape[-1], k, bias=False)
        torch.nn.init.zeros_(gain.weight)
        torch.nn.init.zeros_(gain.bias)
        params += [*gain.parameters(), *to_action.parameters()]

    def readout(qq: torch.Tensor, cc: torch.Tensor | None) -> torch.Tensor:
        out = head(qq)
        return out if cc is None else out + gain(qq) * to_action(cc)[:, None]

    opt = torch.optim.Adam(params, 1e-3)
    scale = yt.reshape(-1, k).std(0)
    draw = torch.from_numpy(weight / weight.sum())
    for _ in range(steps):
        j = torch.multinomial(draw, 256, replacement=True)
        loss = ((readout(q[j], None if centres is None else c[j]) - yt[j]) / scale).abs().mean()
        opt.zero_grad()
        loss.backward()
        opt.step()

    def apply(xx: np.ndarray, cc: np.ndarray | None) -> np.ndarray:
        with torch.no_grad():
            qq = torch.from_numpy(xx).float()
            return readout(qq, None if cc is None else torch.from_numpy(cc).float()).numpy()

    return apply


def row(name: str, pred: np.ndarray, true: np.ndarray) -> str:
    """Markdown row: left-arm x and y offset 1 s ahead at the episode starts."""
    cells = []
    for k in (0, 1):
        p, t = pred[:, -1, k], true[:, -1, k]
        err = np.median(np.abs(p - t)) * 1000
        cells.append(f"{np.corrcoef(p, t)[0, 1]:.2f} | {p.std() * 1000:.0f} | {err:.0f}")
    return f"| {name} | {len(pred)} | " + " | ".join(cells) + " |"


def main() -> None:
    ap = run_parser(__doc__)
    ap.add_argument("--frames", type=int, default=2500, help="random frames besides the starts")
    ap.add_argument("--mlp-steps", type=int, default=3000)
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument(
        "--start-weight", type=float, default=200.0, help="draw weight of the starts (200)"
    )
    args = ap.parse_args()
    probe = ee_probe(args)
    ends = np.asarray(probe.frames.episode_end)
    starts = np.flatnonzero(episode_positions(ends) == 0)
    rng = np.random.default_rng(args.seed)
    n = min(args.frames, len(ends))
    idx = np.union1d(rng.choice(len(ends), n, replace=False), starts)
    out = probe.outputs(idx)
    feats, pred, true = out["queries"], out["pred"], out["true"]
    ee = np.asarray(probe.frames.ee_pose)[idx][:, None]
    dims = [
        a * EE_DIM_PER_ARM + k for a in range(true.shape[-1] // EE_DIM_PER_ARM) for k in range(3)
    ]
    off_true, off_pred = (true - ee)[..., dims], (pred - ee)[..., dims]
    n_idx, chunk, d = feats.shape
    x = feats.reshape(-1, d)

    # least squares over every frame and query, the trained head's form (one map, a bias)
    xb = np.c_[x, np.ones(len(x))]
    w = np.linalg.lstsq(xb, off_true.reshape(-1, len(dims)), rcond=None)[0]
    off_lin = (xb @ w).reshape(n_idx, chunk, len(dims))

    # the MLP: trained on the frames of every other episode, scored on the rest
    episode_ends = np.unique(ends[starts])
    held = np.isin(ends[idx], episode_ends[1::2])
    rows_train = np.repeat(~held, chunk)
    mlp = fit_mlp(
        x[rows_train], off_true.reshape(-1, len(dims))[rows_train], args.mlp_steps, args.seed
    )
    with torch.no_grad():
        off_mlp = mlp(torch.from_numpy(x).float()).numpy().reshape(n_idx, chunk, len(dims))

    start = np.isin(idx, starts)
    # the weighted fits: the same held-out half, the starts drawn --start-weight x as often
    weight = np.where(start, args.start_weight, 1.0)[~held]
    weighted = {}
    lin = fit_weighted(feats[~held], None, off_true[~held], weight, args.mlp_steps, args.seed)
    weighted["linear head, starts weighted"] = lin(feats, None)
    model = probe.policy.model
    if model.target_head is not None:
        with torch.inference_mode():
            est = model.target_head(torch.from_numpy(feats).mean(1)).numpy()
        est = (est - est[~held].mean(0)) / est[~held].std(0)
        bil = fit_weighted(feats[~held], est[~held], off_true[~held], weight, args.mlp_steps, 1)
        weighted["+ gain x A(target estimate), starts weighted"] = bil(feats, est)
    print(
        f"{args.run} on {probe.cache}: {n_idx} frames; left arm at the episode starts, offset 1 s ahead"
    )
    print(
        "| readout | starts | x corr | x spread (mm) | x median error (mm) | y corr | y spread | y median error |"
    )
    print("|---|---:|---:|---:|---:|---:|---:|---:|")
    print(
        f"| demonstration spread | {start.sum()} | | {off_true[start, -1, 0].std() * 1000:.0f} | | | {off_true[start, -1, 1].std() * 1000:.0f} | |"
    )
    print(row("trained head", off_pred[start], off_true[start]))
    print(row("least-squares head, all frames", off_lin[start], off_true[start]))
    for name, mask in (
        ("MLP, its training episodes", start & ~held),
        ("MLP, held-out episodes", start & held),
    ):
        print(row(name, off_mlp[mask], off_true[mask]))
    print(row("trained head, held-out episodes", off_pred[start & held], off_true[start & held]))
    for name, off in weighted.items():
        w = f"{args.start_weight:g}"
        print(row(f"{name} {w}x, held-out episodes", off[start & held], off_true[start & held]))
    if probe.policy.model.target_head is not None and probe.frames.target_xy is not None:
        from tiny_vla_target_error import head_centres

        guess, centre, _ = head_centres(probe, starts)  # (n, V, 2) in [-1, 1]; view 0
        half = probe.policy.config.image_size / 2
        for k, axis in enumerate("uv"):
            g, t = guess[:, 0, k] * half, centre[:, 0, k] * half
            print(
                f"target head at the starts, {probe.frames.cameras[0]} {axis}: true spread "
                f"{t.std():.1f} px, correlation {np.corrcoef(g, t)[0, 1]:.2f}, median error "
                f"{np.median(np.abs(g - t)):.1f} px"
            )
    err = lambda o: np.median(np.abs(o - off_true)[held]) * 1000  # noqa: E731
    print(
        f"\nall held-out frames, median |error| over both arms' x y z and the chunk: trained "
        f"head {err(off_pred):.1f} mm, least squares {err(off_lin):.1f} mm, MLP {err(off_mlp):.1f} mm"
        + "".join(f", {name} {err(off):.1f} mm" for name, off in weighted.items())
    )


if __name__ == "__main__":
    main()
