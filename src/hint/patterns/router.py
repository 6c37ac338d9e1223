"""The Pattern Router: current multi-view frame + 12-frame proprio/effort history
-> routed pattern logits and per-family progress.

Architecture (paper Sec. III-A and supplement "Pattern Router")::

    view v image (3x120x160, [-1,1]) -> residual conv adapter_v -> ImageNet norm
        -> shared ResNet-18 trunk (512) -> view projection_v (128)
    state history (12xS)  -> embed (64) -> GRU (128)
    effort history (12xE) -> embed (64) -> GRU (128)
    5 streams -> softmax-gated fusion (128) -> 6 pattern logits, 4 sigmoid progress

Images go through :func:`preprocess_images` first, the one function shared by
training and inference, so both see identical pixels.
"""

from __future__ import annotations

import json
from dataclasses import asdict, dataclass, field
from pathlib import Path

import numpy as np
import torch
import torch.nn.functional as F
from safetensors.torch import load_file, save_file
from torch import nn
from torchvision.models import resnet18

from hint.patterns.vocabulary import FAMILIES, Vocabulary, get_vocabulary
from hint.types import View

IMAGENET_MEAN = (0.485, 0.456, 0.406)
IMAGENET_STD = (0.229, 0.224, 0.225)
CONFIG_NAME = "config.json"
WEIGHTS_NAME = "model.safetensors"


@dataclass(frozen=True)
class RouterConfig:
    """Sizes of the router; defaults are the paper's."""

    vocabulary: str = "bimanual"
    state_dim: int = 14
    effort_dim: int = 14
    history: int = 12
    image_size: tuple[int, int] = (120, 160)
    adapter_channels: int = 16
    view_dim: int = 128
    embed_dim: int = 64
    gru_dim: int = 128
    fusion_dim: int = 128
    # Local path to torchvision ResNet-18 ImageNet weights (.pth or .safetensors).
    # When set, the stem and layer1-2 are loaded and frozen; otherwise all is trained.
    backbone_weights: str | None = None
    # Free-form provenance written next to the weights (dataset, columns, ...).
    metadata: dict = field(default_factory=dict, compare=False)

    def __post_init__(self) -> None:
        get_vocabulary(self.vocabulary)  # fail early with the list of names
        for name in ("state_dim", "effort_dim", "history", "view_dim", "embed_dim", "gru_dim"):
            if getattr(self, name) <= 0:
                raise ValueError(f"RouterConfig.{name} must be positive, got {getattr(self, name)}")
        size = tuple(int(s) for s in self.image_size)
        # ResNet-18 halves the image five times before its global pool: below 16 px
        # a side, the last stages see a single padded pixel
        if len(size) != 2 or min(size) < 16:
            raise ValueError(
                f"RouterConfig.image_size must be (height, width), each >= 16, got {self.image_size}"
            )
        object.__setattr__(self, "image_size", size)

    @property
    def vocab(self) -> Vocabulary:
        return get_vocabulary(self.vocabulary)

    @property
    def views(self) -> tuple[View, ...]:
        return self.vocab.views

    @property
    def num_labels(self) -> int:
        return self.vocab.num_labels

    def to_json(self) -> dict:
        return asdict(self)

    @classmethod
    def from_json(cls, data: dict) -> RouterConfig:
        known = {f for f in cls.__dataclass_fields__}
        unknown = sorted(set(data) - known)
        if unknown:
            raise ValueError(f"unknown RouterConfig fields {unknown}; is this a router checkpoint?")
        return cls(**data)


def resize_images(images: torch.Tensor | np.ndarray, size: tuple[int, int] = (120, 160)):
    """Camera frames -> uint8 ``(..., 3, *size)``: bilinear antialiased resize.

    Accepts ``(..., 3, H, W)`` uint8 (0..255) or float in [0, 1] (LeRobot's
    decoded frames). Rounding to uint8 here is what lets training cache frames
    at router resolution and still see exactly the pixels inference sees.
    """
    x = torch.as_tensor(images)
    if x.ndim < 3 or x.shape[-3] != 3:
        raise ValueError(
            f"expected channel-first images (..., 3, H, W), got shape {tuple(x.shape)}"
        )
    if x.dtype == torch.uint8:
        x = x.float() / 255.0
    else:
        x = x.float()
        if x.numel() and (x.min() < -1e-3 or x.max() > 1.0 + 1e-3):
            raise ValueError(
                "float images must be in [0, 1] (LeRobot's convention); got range "
                f"[{x.min():.3f}, {x.max():.3f}]. Pass uint8 images or divide by 255."
            )
    lead = x.shape[:-3]
    x = x.reshape(-1, *x.shape[-3:])
    if tuple(x.shape[-2:]) != tuple(size):
        x = F.interpolate(x, size=size, mode="bilinear", antialias=True, align_corners=False)
    return (x * 255.0).round_().clamp_(0, 255).to(torch.uint8).reshape(*lead, 3, *size)


def to_unit_range(images_uint8: torch.Tensor) -> torch.Tensor:
    """uint8 -> float32 in [-1, 1]."""
    return images_uint8.float().mul_(2.0 / 255.0).sub_(1.0)


def preprocess_images(images: torch.Tensor | np.ndarray, size: tuple[int, int] = (120, 160)):
    """Camera frames -> router input (float32 in [-1, 1], ``(..., 3, *size)``).

    The one preprocessing function of training and inference: resize (see
    :func:`resize_images`), then map to [-1, 1]; ImageNet normalisation
    happens inside the router.
    """
    return to_unit_range(resize_images(images, size))


class ResidualAdapter(nn.Module):
    """Per-view two-layer conv adapter, x + conv(relu(conv(x))); identity at init."""

    def __init__(self, channels: int) -> None:
        super().__init__()
        self.conv1 = nn.Conv2d(3, channels, 3, padding=1)
        self.conv2 = nn.Conv2d(channels, 3, 3, padding=1)
        nn.init.zeros_(self.conv2.weight)
        nn.init.zeros_(self.conv2.bias)

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        return x + self.conv2(F.relu(self.conv1(x)))


class SequenceEncoder(nn.Module):
    """Per-frame linear embedding, then a 1-layer GRU; returns the last hidden state."""

    def __init__(self, in_dim: int, embed_dim: int, hidden: int) -> None:
        super().__init__()
        self.embed = nn.Linear(in_dim, embed_dim)
        self.gru = nn.GRU(embed_dim, hidden, num_layers=1, batch_first=True)
        self.norm = nn.LayerNorm(hidden)

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        _, h = self.gru(F.gelu(self.embed(x)))
        return self.norm(h[-1])


class GatedFusion(nn.Module):
    """Project each stream, weight by a softmax gate computed from all of them, sum."""

    def __init__(self, num_streams: int, dim: int, out_dim: int) -> None:
        super().__init__()
        self.proj = nn.ModuleList(nn.Linear(dim, out_dim) for _ in range(num_streams))
        self.gate = nn.Linear(num_streams * dim, num_streams)

    def forward(self, streams: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        # streams: (B, N, dim) -> fused (B, out_dim), weights (B, N)
        weights = torch.softmax(self.gate(streams.flatten(1)), dim=-1)
        projected = torch.stack([p(streams[:, i]) for i, p in enumerate(self.proj)], dim=1)
        return (weights.unsqueeze(-1) * projected).sum(1), weights


class PatternRouter(nn.Module):
    """Predicts the routed pattern label and per-family progress for one frame."""

    def __init__(self, config: RouterConfig | None = None) -> None:
        super().__init__()
        self.config = config = config or RouterConfig()
        num_views = len(config.views)
        self.adapters = nn.ModuleList(
            ResidualAdapter(config.adapter_channels) for _ in range(num_views)
        )
        trunk = resnet18(weights=None)
        trunk.fc = nn.Identity()
        # channels_last lets oneDNN pick faster conv kernels (benchmarks/README.md).
        self.backbone = trunk.to(memory_format=torch.channels_last)
        self.view_proj = nn.ModuleList(
            nn.Sequential(nn.Linear(512, config.view_dim), nn.LayerNorm(config.view_dim))
            for _ in range(num_views)
        )
        self.state_encoder = SequenceEncoder(config.state_dim, config.embed_dim, config.gru_dim)
        self.effort_encoder = SequenceEncoder(config.effort_dim, config.embed_dim, config.gru_dim)
        if config.view_dim != config.gru_dim:
            raise ValueError("view_dim and gru_dim must match: the fusion gates equal-size streams")
        self.fusion = GatedFusion(num_views + 2, config.view_dim, config.fusion_dim)
        self.pattern_head = nn.Linear(config.fusion_dim, config.num_labels)
        self.progress_head = nn.Linear(config.fusion_dim, len(FAMILIES))
        self.register_buffer(
            "_mean", torch.tensor(IMAGENET_MEAN).view(1, 3, 1, 1), persistent=False
        )
        self.register_buffer("_std", torch.tensor(IMAGENET_STD).view(1, 3, 1, 1), persistent=False)
        # Per-dimension standardisation of state/effort, fitted on the training
        # split (set_normalization) and saved with the weights.
        for name, dim in (("state", config.state_dim), ("effort", config.effort_dim)):
            self.register_buffer(f"{name}_mean", torch.zeros(dim))
            self.register_buffer(f"{name}_std", torch.ones(dim))
        self._frozen: list[nn.Module] = []
        if config.backbone_weights:
            self.load_backbone_weights(config.backbone_weights)

    # ------------------------------------------------------------------ weights
    def load_backbone_weights(self, path: str | Path) -> None:
        """Load ImageNet ResNet-18 weights from a local file; freeze stem + layer1-2."""
        path = Path(path)
        if not path.is_file():
            raise FileNotFoundError(
                f"ResNet-18 weights not found at '{path}'. Save torchvision's "
                "ResNet18_Weights.IMAGENET1K_V1 state dict there, or leave backbone_weights "
                "unset to train the backbone from scratch."
            )
        if path.suffix == ".safetensors":
            state = load_file(str(path))
        else:
            state = torch.load(path, map_location="cpu", weights_only=True)
        state = {k: v for k, v in state.items() if not k.startswith("fc.")}
        missing, unexpected = self.backbone.load_state_dict(state, strict=False)
        if missing or unexpected:
            raise ValueError(
                f"'{path}' is not a ResNet-18 state dict (missing {missing[:4]}, "
                f"unexpected {unexpected[:4]})"
            )
        b = self.backbone
        self._frozen = [b.conv1, b.bn1, b.layer1, b.layer2]
        for module in self._frozen:
            module.requires_grad_(False)
        self.train(self.training)

    def set_normalization(self, state: np.ndarray, effort: np.ndarray) -> None:
        """Fit standardisation from (N, S) state and (N, E) effort samples."""
        for name, x in (("state", state), ("effort", effort)):
            x = torch.as_tensor(np.asarray(x), dtype=torch.float32)
            getattr(self, f"{name}_mean").copy_(x.mean(0))
            getattr(self, f"{name}_std").copy_(x.std(0).clamp_min(1e-3))

    def train(self, mode: bool = True) -> PatternRouter:
        super().train(mode)
        for module in self._frozen:  # frozen BN keeps its ImageNet statistics
            module.eval()
        return self

    # ------------------------------------------------------------------ forward
    def _check_inputs(self, images: torch.Tensor, state: torch.Tensor, effort: torch.Tensor):
        c = self.config
        v = len(c.views)
        if images.ndim != 5 or tuple(images.shape[1:]) != (v, 3, *c.image_size):
            raise ValueError(
                f"images must be (B, {v}, 3, {c.image_size[0]}, {c.image_size[1]}) in [-1, 1] "
                f"(views {[str(x) for x in c.views]}); got {tuple(images.shape)}. "
                "Run hint.patterns.router.preprocess_images on the camera frames first."
            )
        batch = images.shape[0]
        for name, x, dim in (("state", state, c.state_dim), ("effort", effort, c.effort_dim)):
            if x.ndim != 3 or tuple(x.shape) != (batch, c.history, dim):
                raise ValueError(
                    f"{name} must be (B={batch}, history={c.history}, {dim}); got {tuple(x.shape)}"
                )
            if not torch.isfinite(x).all():
                where = torch.nonzero(~torch.isfinite(x))[0].tolist()
                raise ValueError(
                    f"{name} contains NaN/inf (first at batch {where[0]}, history frame "
                    f"{where[1]}, dim {where[2]}); fix the sensor stream or drop the frame"
                )
        if not torch.isfinite(images).all():
            raise ValueError("images contain NaN/inf")

    def forward(
        self, images: torch.Tensor, state: torch.Tensor, effort: torch.Tensor
    ) -> tuple[torch.Tensor, torch.Tensor]:
        """(B,V,3,H,W), (B,T,S), (B,T,E) -> logits (B, labels), progress (B, 4) in [0,1]."""
        fused, _ = self.encode(images, state, effort)
        return self.pattern_head(fused), torch.sigmoid(self.progress_head(fused))

    def encode(self, images, state, effort) -> tuple[torch.Tensor, torch.Tensor]:
        """Fused 128-D feature and the softmax fusion weights (B, V+2)."""
        self._check_inputs(images, state, effort)
        b, v = images.shape[:2]
        adapted = torch.stack([a(images[:, i]) for i, a in enumerate(self.adapters)], dim=1)
        x = ((adapted.flatten(0, 1) + 1.0) * 0.5 - self._mean) / self._std
        feats = self.backbone(x.contiguous(memory_format=torch.channels_last)).view(b, v, -1)
        views = [proj(feats[:, i]) for i, proj in enumerate(self.view_proj)]
        state = (state - self.state_mean) / self.state_std
        effort = (effort - self.effort_mean) / self.effort_std
        streams = torch.stack(
            [*views, self.state_encoder(state), self.effort_encoder(effort)], dim=1
        )
        return self.fusion(streams)

    # ------------------------------------------------------------- checkpoints
    def save_pretrained(self, directory: str | Path, dtype: torch.dtype | None = None) -> Path:
        """Write config.json + model.safetensors. ``dtype`` (e.g. ``torch.float16``) stores
        the floating-point tensors in that precision (half the file; loading casts back)."""
        directory = Path(directory)
        directory.mkdir(parents=True, exist_ok=True)
        state = {k: v.detach().contiguous().cpu() for k, v in self.state_dict().items()}
        if dtype is not None:
            state = {k: v.to(dtype) if v.is_floating_point() else v for k, v in state.items()}
        save_file(state, str(directory / WEIGHTS_NAME))
        config = self.config.to_json()
        config["backbone_weights"] = None  # weights are inside the checkpoint now
        (directory / CONFIG_NAME).write_text(json.dumps(config, indent=2))
        return directory

    @classmethod
    def from_pretrained(cls, path: str | Path, map_location: str = "cpu") -> PatternRouter:
        path = Path(path)
        cfg_path, weights_path = path / CONFIG_NAME, path / WEIGHTS_NAME
        if not (cfg_path.is_file() and weights_path.is_file()):
            raise FileNotFoundError(
                f"'{path}' is not a router checkpoint: expected {CONFIG_NAME} and {WEIGHTS_NAME} "
                "(written by `hint router train` or PatternRouter.save_pretrained)"
            )
        config = RouterConfig.from_json(json.loads(cfg_path.read_text()))
        model = cls(config)
        model.load_state_dict(load_file(str(weights_path), device=map_location))
        return model.eval()
