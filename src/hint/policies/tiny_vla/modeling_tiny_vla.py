"""``TinyVLAPolicy``: a small transformer VLA whose patch grid is the prior grid.

Per camera view (resized to ``image_size``), a patchifying conv stem turns each
``patch_size`` patch into one token: a 2x2/stride-2 conv then a
``p/2``/stride-``p/2`` conv, so token j sees exactly patch j (no overlap) and the
patch prior w_j describes exactly what token j is made of. A learned patch
position and camera embedding are added, and a self-attention stack shared by
all views encodes each view on its own (``vision``). The policy transformer
(``policy``) then runs over::

    [lang (L), proprio (1), view_1 (N), ..., view_V (N), action queries (chunk_size)]

with ``N = (image_size / patch_size)^2`` and the views in ``config.image_features``
order (``config.prefix_tokens`` = L + 1 tokens come before the first view); the
action-query outputs are read out as the action chunk. The instruction is the
frozen all-MiniLM-L6-v2 embedding of the task string, projected: one pooled
sentence token (L = 1, the default) or, with ``language_tokens`` L > 0, one token
per word piece (padding rows are zero inputs); the action queries are learned
embeddings plus the instruction (with word pieces: their mean) and proprio
embeddings. All attention is ``nn.MultiheadAttention`` (batch first), which the
HINT bias engine biases through its ``attn_mask`` (``TinyVLAInjector``).

Options (off by default, see docs/tiny_vla.md): ``keypoints`` adds a small CNN per view
whose spatial-softmax keypoints join the proprio token; ``target_loss_weight`` adds a
training-only head that predicts the current target's box centre per view; ``waypoint_loss_weight``
one that predicts where each arm's gripper next changes, relative to the hand;
``target_conditioning`` lets the action readout act on the target head's estimate;
``language_film`` lets the instruction scale and shift the keypoint CNN's features;
``use_state=False`` blanks the proprio input; ``relative_actions`` (ee actions) predicts
offsets from ``observation.ee_pose``, which then joins the proprio input;
``action_head="flow"`` reads the chunk out by flow matching (pi0's action expert in
miniature): the queries also embed their noisy action and the time, the head predicts the
velocity, and ``sample`` integrates it from noise with the vision stack run once.
"""

from __future__ import annotations

import contextlib
from collections import deque

import torch
import torch.nn.functional as F
from lerobot.policies.pretrained import PreTrainedPolicy
from lerobot.utils.constants import ACTION
from torch import Tensor, nn

from hint.data.schema import EE_FIELDS, TARGET_XY_KEY, WAYPOINT_KEY
from hint.policies.tiny_vla.configuration_tiny_vla import MINILM_DIM, TinyVLAConfig
from hint.policies.tiny_vla.language import embed_task_tokens, embed_tasks


class Block(nn.Module):
    """Pre-norm transformer layer. ``capture = True`` keeps the last attention weights
    (B, heads, Q, K) in ``weights`` (tests and inspection; off by default)."""

    def __init__(self, d: int, heads: int, ff: int, dropout: float):
        super().__init__()
        self.norm1 = nn.LayerNorm(d)
        self.attn = nn.MultiheadAttention(d, heads, dropout=dropout, batch_first=True)
        self.norm2 = nn.LayerNorm(d)
        self.mlp = nn.Sequential(nn.Linear(d, ff), nn.GELU(), nn.Linear(ff, d), nn.Dropout(dropout))
        self.capture = False
        self.weights: Tensor | None = None

    def forward(self, x: Tensor) -> Tensor:
        h = self.norm1(x)
        if self.capture:
            a, w = self.attn(h, h, h, need_weights=True, average_attn_weights=False)
            self.weights = w.detach()
        else:
            a, _ = self.attn(h, h, h, need_weights=False)
        x = x + a
        return x + self.mlp(self.norm2(x))


def spatial_softmax(maps: Tensor) -> Tensor:
    """(B, K, H, W) logits -> (B, K, 2) expected (x, y) in [-1, 1] of each softmax map."""
    b, k, h, w = maps.shape
    prob = maps.flatten(2).softmax(-1).reshape(b, k, h, w)
    ys = torch.linspace(-1.0, 1.0, h, dtype=maps.dtype, device=maps.device)
    xs = torch.linspace(-1.0, 1.0, w, dtype=maps.dtype, device=maps.device)
    return torch.stack([(prob.sum(2) * xs).sum(-1), (prob.sum(3) * ys).sum(-1)], dim=-1)


# The position bias is stored divided by this gain, so AdamW (steps of about lr per
# parameter) can grow it to several nats within a CPU budget of ~3000 steps: 0.8 at gain 1,
# too little to choose between two items whose own logits are equal
KEYPOINT_BIAS_GAIN = 10.0


def keypoint_grid(image_size: int) -> int:
    """Side of the keypoint maps: two stride-2, padding-1, 3x3 convs of the keypoint CNN."""
    side = image_size
    for _ in range(2):
        side = (side - 1) // 2 + 1
    return side


def time_features(t: Tensor, dim: int) -> Tensor:
    """(B,) flow times in [0, 1] -> (B, dim) sines and cosines at geometric frequencies
    (periods from 2 pi down to about 2 pi / 1000), so the MLP after it tells nearby
    times apart."""
    half = dim // 2
    top = 6.9  # about ln(1000); kept exact, since trained checkpoints depend on it
    freqs = torch.exp(torch.linspace(0.0, top, half, dtype=t.dtype, device=t.device))
    angles = t[:, None] * freqs
    return torch.cat([angles.sin(), angles.cos()], dim=-1)


def sample_flow_times(n: int) -> Tensor:
    """Training times t in (0, 1), t = 0 being pure noise: 1 - Beta(1.5, 1), which draws
    the noisier times more often (pi0's emphasis, in this module's direction of time)."""
    u = torch.rand(n)
    return (1.0 - u ** (1.0 / 1.5)).clamp(1e-3, 1.0 - 1e-3)  # Beta(1.5, 1)'s inverse CDF


def resize_views(images: Tensor, size: int) -> Tensor:
    """(..., 3, H, W) -> (..., 3, size, size); area resampling (the prior's geometry:
    ``patch_prior`` is an area resize + patch mean), a no-op at the policy size."""
    if images.shape[-2:] == (size, size):
        return images
    lead = images.shape[:-3]
    flat = images.reshape(-1, *images.shape[-3:])
    return F.interpolate(flat, size=(size, size), mode="area").reshape(*lead, 3, size, size)


def periodic_l1(pred: Tensor, target: Tensor, period: Tensor | None) -> Tensor:
    """Elementwise L1 where the dims with ``period > 0`` (normalised units, along the last
    axis) count the distance around their circle: a prediction one period off is exact."""
    diff = pred - target
    if period is not None:
        p = period.to(diff)
        wrapped = diff - p * torch.round(diff / p.clamp_min(1e-12))
        diff = torch.where(p > 0, wrapped, diff)
    return diff.abs()


class TinyVLA(nn.Module):
    def __init__(self, cfg: TinyVLAConfig):
        super().__init__()
        d, half = cfg.dim_model, cfg.patch_size // 2
        self.cfg = cfg
        self.cameras = tuple(cfg.image_features)
        c = cfg.stem_channels
        self.stem = nn.Sequential(
            nn.Conv2d(3, c, 2, stride=2),
            nn.GELU(),
            nn.Conv2d(c, d, half, stride=half),
        )
        self.keypoint_maps = None
        if cfg.keypoints:
            # its own small CNN at quarter resolution: the patch stem sees each 12 px patch
            # alone, and in a capacity probe (regress the target's image position) it barely
            # beat the mean after 400 steps where this branch was within 0.04 of the truth
            h = max(1, c // 2)
            self.keypoint_maps = nn.Sequential(
                nn.Conv2d(3, h, 3, stride=2, padding=1),
                nn.GELU(),
                nn.Conv2d(h, h, 3, padding=1),
                nn.GELU(),
                nn.Conv2d(h, c, 3, stride=2, padding=1),
                nn.GELU(),
                nn.Conv2d(c, c, 3, padding=1),
                nn.GELU(),
                nn.Conv2d(c, cfg.keypoints, 1),
            )
            self.keypoint_proj = nn.Linear(2 * cfg.keypoints * len(self.cameras), d)
            self.keypoint_film = None
            if cfg.language_film:  # (scale, shift) per channel of the maps' last hidden layer
                self.keypoint_film = nn.Linear(MINILM_DIM, 2 * c)
                nn.init.zeros_(self.keypoint_film.weight)  # starts as the unconditioned CNN
                nn.init.zeros_(self.keypoint_film.bias)
            self.keypoint_bias = None
            if cfg.keypoint_position_bias:
                side = keypoint_grid(cfg.image_size)
                # zero: the maps' own softmax at the start; stored / KEYPOINT_BIAS_GAIN (below)
                self.keypoint_bias = nn.Parameter(
                    torch.zeros(len(self.cameras), cfg.keypoints, side, side)
                )
        self.patch_pos = nn.Parameter(torch.randn(cfg.tokens_per_view, d) * 0.02)
        self.camera_embed = nn.Parameter(torch.randn(len(self.cameras), d) * 0.02)
        layer = lambda: Block(d, cfg.n_heads, cfg.dim_feedforward, cfg.dropout)  # noqa: E731
        self.vision = nn.ModuleList(layer() for _ in range(cfg.n_vision_layers))
        self.vision_norm = nn.LayerNorm(d)
        self.lang_proj = nn.Linear(MINILM_DIM, d)
        if cfg.language_norm:  # set by the trainer from its prompts (set_language_stats)
            self.register_buffer("lang_mean", torch.zeros(MINILM_DIM))
            self.register_buffer("lang_scale", torch.ones(()))
        else:
            self.lang_mean = self.lang_scale = None
        proprio = sum(cfg.input_features[k].shape[0] for k in cfg.proprio_keys)
        self.state_proj = nn.Linear(proprio, d)
        self.queries = nn.Parameter(torch.randn(cfg.chunk_size, d) * 0.02)
        self.policy = nn.ModuleList(layer() for _ in range(cfg.n_policy_layers))
        self.out_norm = nn.LayerNorm(d)
        self.action_head = nn.Linear(d, cfg.action_feature.shape[0])  # or the velocity
        self.noisy_action_proj = self.time_mlp = None
        if cfg.action_head == "flow":
            self.noisy_action_proj = nn.Linear(cfg.action_feature.shape[0], d)
            feats = 2 * (d // 2)  # time_features' width
            self.time_mlp = nn.Sequential(nn.Linear(feats, d), nn.GELU(), nn.Linear(d, d))
        self.target_head = None
        if cfg.target_loss_weight > 0:  # a training-only readout unless target_conditioning
            self.target_head = nn.Linear(d, 2 * len(self.cameras))
        self.target_gain = self.target_to_action = None
        if cfg.target_conditioning:
            a = cfg.action_feature.shape[0]
            self.target_to_action = nn.Linear(2 * len(self.cameras), a, bias=False)
            self.target_gain = nn.Linear(d, a)
            nn.init.zeros_(self.target_gain.weight)  # starts as the plain readout
            nn.init.zeros_(self.target_gain.bias)
            # the centres enter standardised (the trainer sets these from its training
            # targets), so A sees unit-scale inputs: across scenes the item's x moves the
            # overhead u by only ~0.1 of the [-1, 1] range
            v = 2 * len(self.cameras)
            self.register_buffer("target_centre_mean", torch.zeros(v))
            self.register_buffer("target_centre_std", torch.ones(v))
        if cfg.symmetric_gripper:  # per action dim, half a turn in normalised units (0: none)
            self.register_buffer("action_period", torch.zeros(cfg.action_feature.shape[0]))
        else:
            self.action_period = None
        self.waypoint_head = None
        if cfg.waypoint_loss_weight > 0:  # training-only readout, x y z per arm
            self.waypoint_head = nn.Linear(d, 3 * (cfg.action_feature.shape[0] // len(EE_FIELDS)))

    def encode_views(
        self, images: Tensor, film: Tensor | None = None
    ) -> tuple[Tensor, Tensor | None, Tensor | None]:
        """(B, V, 3, S, S) -> tokens (B, V * N, d) and, with keypoints on, (B, d) from all
        views' keypoints and the keypoints themselves (B, V, K, 2) in [-1, 1] (else both
        None). The vision stack sees (B * V, N, d), sample-major and camera-minor (the
        injector's layout). ``film`` (B, 384), with ``language_film``: the instruction
        vector that scales and shifts the keypoint CNN's last features."""
        b, v = images.shape[:2]
        flat = images.flatten(0, 1)
        x = self.stem(flat).flatten(2).transpose(1, 2)  # (B*V, N, d)
        x = x + self.patch_pos + self.camera_embed.repeat(b, 1)[:, None]
        for blk in self.vision:
            x = blk(x)
        kp = xy = None
        if self.keypoint_maps is not None:
            if self.keypoint_film is None:
                maps = self.keypoint_maps(flat)  # (B*V, K, h, w), camera-minor
            else:
                if film is None:
                    raise ValueError("language_film needs the instruction vector (film=)")
                feat = self.keypoint_maps[:-1](flat)
                scale, shift = self.keypoint_film(film).repeat_interleave(v, 0).chunk(2, -1)
                feat = feat * (1 + scale[..., None, None]) + shift[..., None, None]
                maps = self.keypoint_maps[-1](feat)
            if self.keypoint_bias is not None:  # (V, K, h, w), broadcast over the batch
                maps = maps.unflatten(0, (b, v)) + KEYPOINT_BIAS_GAIN * self.keypoint_bias
                maps = maps.flatten(0, 1)
            xy = spatial_softmax(maps).unflatten(0, (b, v))  # (B, V, K, 2)
            kp = self.keypoint_proj(xy.reshape(b, -1))
        return self.vision_norm(x).reshape(b, v * x.shape[1], -1), kp, xy

    def forward(self, images: Tensor, state: Tensor, lang: Tensor) -> Tensor:
        """images (B, V, 3, H, W) normalised, state (B, S), lang (B, 384) or, with
        ``language_tokens`` L, (B, L, 384) word-piece states -> (B, chunk, A);
        with the flow head, the chunk integrated from noise drawn from the global RNG."""
        if self.cfg.action_head == "flow":
            return self.sample(images, state, lang)
        return self.run(images, state, lang)[0]

    def prefix(self, images: Tensor, state: Tensor, lang: Tensor) -> tuple[Tensor, ...]:
        """The tokens before the action queries: lang (B, L, d), proprio (B, 1, d) and the
        views (B, V * N, d), plus the instruction's summary for the queries (B, 1, d): the
        lang token itself, or the projected mean of the word-piece states; and keypoint 0
        of every view (B, V, 2), the supervised target keypoint (None without keypoints).
        The vision stack runs here, once per chunk."""
        images = resize_views(images, self.cfg.image_size)
        if not self.cfg.use_state:
            state = torch.zeros_like(state)
        if self.lang_mean is not None:
            lang = (lang - self.lang_mean) / self.lang_scale
        film = None
        if self.cfg.language_film:  # word pieces: their mean (the pooled sentence, unnormed)
            film = lang if lang.dim() == 2 else masked_token_mean(lang)
        views, kp, xy = self.encode_views(images, film)
        state_tok = self.state_proj(state)[:, None]
        if lang.dim() == 2:  # the pooled sentence embedding: one token
            lang_tok = self.lang_proj(lang)[:, None]
            summary = lang_tok
        else:  # word-piece states, zero rows after the last word piece
            lang_tok = self.lang_proj(lang)
            summary = self.lang_proj(masked_token_mean(lang))[:, None]
        if kp is not None:
            state_tok = state_tok + kp[:, None]
        return lang_tok, state_tok, views, summary, None if xy is None else xy[:, :, 0]

    def run(
        self,
        images: Tensor,
        state: Tensor,
        lang: Tensor,
        noisy: Tensor | None = None,
        t: Tensor | None = None,
    ) -> tuple[Tensor, Tensor]:
        """The head's output (the action chunk; with the flow head the velocity at the noisy
        chunk ``noisy`` (B, chunk, A) and times ``t`` (B,)) and the action-query outputs
        (B, chunk, d)."""
        return self.decode(self.prefix(images, state, lang), noisy, t)

    def decode(
        self, prefix: tuple[Tensor, ...], noisy: Tensor | None = None, t: Tensor | None = None
    ) -> tuple[Tensor, Tensor]:
        lang_tok, state_tok, views, summary, target_kp = prefix
        # the queries start from the instruction and proprio embeddings too, so each
        # sample's queries differ from step 0 (without it they only tell samples apart
        # through attention over ~200 keys, and learning state conditioning is slow)
        queries = self.queries + summary + state_tok
        if self.time_mlp is not None:
            if noisy is None or t is None:
                raise ValueError("the flow head needs the noisy chunk and its times")
            tok = self.time_mlp(time_features(t.to(queries.dtype), queries.shape[-1]))
            queries = queries + self.noisy_action_proj(noisy) + tok[:, None]
        seq = torch.cat([lang_tok, state_tok, views, queries], dim=1)
        for blk in self.policy:
            seq = blk(seq)
        out = self.out_norm(seq[:, -self.cfg.chunk_size :])
        actions = self.action_head(out)
        if self.target_gain is not None:
            # the policy's own target estimate (B, 2V), detached: the localiser stays one
            if self.cfg.target_source == "keypoint":
                centres = target_kp.flatten(1).detach()
            else:
                centres = self.target_head(out.mean(1)).detach()
            centres = (centres - self.target_centre_mean) / self.target_centre_std
            actions = actions + self.target_gain(out) * self.target_to_action(centres)[:, None]
        return actions, out

    @torch.no_grad()
    def sample(
        self,
        images: Tensor,
        state: Tensor,
        lang: Tensor,
        generator: torch.Generator | None = None,
        steps: int | None = None,
    ) -> Tensor:
        """Flow head: integrate the predicted velocity from Gaussian noise (t = 0) to the
        chunk (t = 1) in ``steps`` Euler steps (default ``flow_steps``), the vision stack
        run once."""
        return self.integrate(self.prefix(images, state, lang), generator, steps)

    @torch.no_grad()
    def integrate(
        self,
        prefix: tuple[Tensor, ...],
        generator: torch.Generator | None = None,
        steps: int | None = None,
    ) -> Tensor:
        """``sample`` from the tokens ``prefix`` gives (for callers that reuse them)."""
        views = prefix[2]
        b, a = views.shape[0], self.cfg.action_feature.shape[0]
        x = torch.randn(b, self.cfg.chunk_size, a, generator=generator).to(views)
        steps = steps or self.cfg.flow_steps
        for i in range(steps):
            t = torch.full((b,), i / steps, dtype=x.dtype, device=x.device)
            x = x + self.decode(prefix, x, t)[0] / steps
        return x


class TinyVLAPolicy(PreTrainedPolicy):
    """LeRobot policy wrapper: batch dict in, action chunk / queued action out."""

    config_class = TinyVLAConfig
    name = "tiny_vla"

    def __init__(self, config: TinyVLAConfig, **kwargs):
        super().__init__(config)
        config.validate_features()
        self.config = config
        self.model = TinyVLA(config)
        self.reset()

    def get_optim_params(self):
        return self.parameters()

    def reset(self) -> None:
        self._action_queue: deque = deque(maxlen=self.config.n_action_steps)
        # the flow head's noise: the same sequence of draws in every episode
        self._noise = torch.Generator().manual_seed(self.config.flow_seed)

    def _inputs(self, batch: dict) -> tuple[Tensor, Tensor, Tensor]:
        keys = (*self.model.cameras, *self.config.proprio_keys, "task")
        missing = [k for k in keys if k not in batch]
        if missing:
            raise KeyError(f"tiny_vla batch lacks {missing}")
        size = self.config.image_size
        images = torch.stack([resize_views(batch[k], size) for k in self.model.cameras], dim=1)
        state = torch.cat([batch[k] for k in self.config.proprio_keys], dim=-1)
        n = self.config.language_tokens
        tasks = batch["task"]
        lang = embed_task_tokens(tasks, n, state.device) if n else embed_tasks(tasks, state.device)
        return images, state, lang

    @torch.no_grad()
    def predict_action_chunk(self, batch: dict, **kwargs) -> Tensor:
        self.eval()
        if self.config.action_head == "flow":
            return self.model.sample(*self._inputs(batch), generator=self._noise)
        return self.model(*self._inputs(batch))

    @torch.no_grad()
    def select_action(self, batch: dict, **kwargs) -> Tensor:
        self.eval()
        if not self._action_queue:
            chunk = self.predict_action_chunk(batch)[:, : self.config.n_action_steps]
            self._action_queue.extend(chunk.transpose(0, 1))  # (n_action_steps, B, A)
        return self._action_queue.popleft()

    def forward(self, batch: dict) -> tuple[Tensor, dict]:
        """Masked L1 on the normalised action chunk (padding past an episode's end is
        ignored; the flow head: masked MSE on the velocity at a random time), plus
        ``target_loss_weight`` x the target-centre L1 when the batch carries
        ``hint.target_xy`` (training batches of the tiny_vla trainer), and
        ``keypoint_target_weight`` x the L1 between keypoint 0 and that centre."""
        inputs = self._inputs(batch)
        if self.config.action_head == "flow":
            actions = batch[ACTION]
            noise = torch.randn_like(actions)
            t = sample_flow_times(actions.shape[0]).to(actions)
            noisy = (1 - t[:, None, None]) * noise + t[:, None, None] * actions
            prefix = self.model.prefix(*inputs)
            pred, queries = self.model.decode(prefix, noisy, t)
            err, name = F.mse_loss(pred, actions - noise, reduction="none"), "flow_loss"
        else:
            prefix = self.model.prefix(*inputs)
            pred, queries = self.model.decode(prefix)
            err, name = periodic_l1(pred, batch[ACTION], self.model.action_period), "l1_loss"
        pad = batch.get("action_is_pad")
        if pad is None:
            loss = err.mean()
        else:
            valid = (~pad.bool())[..., None].to(err.dtype)
            loss = (err * valid).sum() / (valid.sum() * err.shape[-1]).clamp_min(1)
        info = {name: float(loss.detach())}
        # training-only readouts of the pooled queries: the target's box centre per view
        # (B, V, 2) and each arm's next gripper change (B, arms, 3); NaN: none, masked
        pooled = queries.mean(1)
        for head, key, weight, name in (
            (self.model.target_head, TARGET_XY_KEY, self.config.target_loss_weight, "target_l1"),
            (
                self.model.waypoint_head,
                WAYPOINT_KEY,
                self.config.waypoint_loss_weight,
                "waypoint_l1",
            ),
        ):
            if head is not None and key in batch:
                aux = masked_l1(head(pooled), batch[key].to(pred.dtype))
                info[name] = float(aux.detach())
                loss = loss + weight * aux
        if self.config.keypoint_target_weight > 0 and TARGET_XY_KEY in batch:
            aux = masked_l1(prefix[4], batch[TARGET_XY_KEY].to(pred.dtype))
            info["keypoint_target_l1"] = float(aux.detach())
            loss = loss + self.config.keypoint_target_weight * aux
        return loss, info


def masked_token_mean(lang: Tensor) -> Tensor:
    """(B, L, D) word-piece states with zero rows after the last -> (B, D), their mean."""
    real = (lang.abs().sum(-1, keepdim=True) > 0).to(lang.dtype)
    return (lang * real).sum(1) / real.sum(1).clamp_min(1)


def masked_l1(guess: Tensor, target: Tensor) -> Tensor:
    """Mean L1 between ``guess`` (B, n) and ``target`` (B, ...) where the target is not NaN."""
    guess = guess.reshape(target.shape)
    seen = ~torch.isnan(target)
    return (guess - target.nan_to_num()).abs()[seen].sum() / seen.sum().clamp_min(1)


@contextlib.contextmanager
def capture_attention(policy: TinyVLAPolicy):
    """Keep every block's attention weights while inside: yields
    ``{"vision.i": Block, "policy.i": Block}`` (1-based), read ``block.weights``."""
    blocks = {f"vision.{i + 1}": b for i, b in enumerate(policy.model.vision)}
    blocks |= {f"policy.{i + 1}": b for i, b in enumerate(policy.model.policy)}
    for b in blocks.values():
        b.capture = True
    try:
        yield blocks
    finally:
        for b in blocks.values():
            b.capture, b.weights = False, None
