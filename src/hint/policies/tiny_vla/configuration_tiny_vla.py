"""``TinyVLAConfig``: the LeRobot config of the small reference policy.

Registered with LeRobot as ``"tiny_vla"``. LeRobot finds the policy class and its
processors by naming convention from this module's path
(``configuration_tiny_vla`` -> ``modeling_tiny_vla.TinyVLAPolicy`` and
``processor_tiny_vla.make_tiny_vla_pre_post_processors``), so importing
``hint.policies.tiny_vla`` is all the registration needed.

The fields are a draccus dataclass like every LeRobot config (LeRobot itself
sets ``device`` after loading, so the class cannot be frozen); treat an instance
as read-only once the policy is built.
"""

from __future__ import annotations

from dataclasses import dataclass, field

from lerobot.configs import NormalizationMode, PreTrainedConfig
from lerobot.optim import AdamWConfig
from lerobot.utils.constants import OBS_STATE

from hint.data.schema import EE_POSE_KEY
from hint.types import check_prompt

MINILM_DIM = 384  # all-MiniLM-L6-v2 sentence embeddings


@PreTrainedConfig.register_subclass("tiny_vla")
@dataclass
class TinyVLAConfig(PreTrainedConfig):
    """Sizes default to ~1 M parameters, 8x8 patches of 12 px on 96 px views."""

    n_obs_steps: int = 1
    chunk_size: int = 10  # 1 s of actions at HINT-Bench's 10 Hz
    n_action_steps: int = 5  # re-plan every 0.5 s

    normalization_mapping: dict[str, NormalizationMode] = field(
        default_factory=lambda: {
            "VISUAL": NormalizationMode.MEAN_STD,
            "STATE": NormalizationMode.MEAN_STD,
            "ACTION": NormalizationMode.MEAN_STD,
        }
    )

    # vision: every view is resized to image_size and cut into (image_size / patch_size)^2
    # patches; the grid must equal the prior grid of the dataset (hint data render --grid)
    image_size: int = 96
    patch_size: int = 12
    stem_channels: int = 32
    dim_model: int = 128
    n_heads: int = 4
    dim_feedforward: int = 256
    n_vision_layers: int = 2  # shared by all views
    n_policy_layers: int = 3
    dropout: float = 0.0
    # False: the proprio token carries no state (a constant), so actions come from the
    # images and the instruction alone (the token stays, so the layout does not change)
    use_state: bool = True
    # spatial-softmax keypoints per view (0: off): the expected image (x, y) of each of K
    # feature maps of a small CNN (quarter resolution), added to the proprio token. It gives
    # the action queries a direct linear path from "where the thing is" to actions.
    keypoints: int = 0
    # keypoints only: a learned logit map per view and keypoint, added before the spatial
    # softmax, so a keypoint can prefer a region of the image. The conv maps see 19 px, so
    # over several alike items a map's softmax lands on their mean; with a position bias it
    # can pick one by where it lies (the plan's order: the front-most item of a side first)
    keypoint_position_bias: bool = False
    # training only: weight of an auxiliary L1 loss in which the pooled action queries predict
    # the current target's box centre in every view (the dataset's hint.box.<view>); it
    # trains the encoder to find the object the actions must reach (0: off, no head)
    target_loss_weight: float = 0.0
    # training only, ee actions: weight of an auxiliary L1 loss in which the pooled action
    # queries predict, per arm, where the gripper next opens or closes (the demonstrated
    # x, y, z there minus the measured end effector, in units of its std): "where the hand
    # is going", in the actions' own metric frame and in every phase (0: off, no head)
    waypoint_loss_weight: float = 0.0
    # with target_loss_weight > 0: the action readout also acts on the target head's own
    # estimate of the target's box centre per view (detached, so the head keeps its
    # supervised meaning), scaled per query and action dim by a gain read from the query
    # (zero at the start): action = head(q) + gain(q) * A(centres). The target head
    # generalises to unseen scenes (1-2 px) where the action head does not read the
    # item's x at all; this hands the actions that estimate directly
    target_conditioning: bool = False
    # training only, with keypoints: weight of an auxiliary L1 loss that puts keypoint 0 of
    # every view (its spatial-softmax expectation) on the current target's box centre in
    # that view. The target loss above reaches the image only through the transformer; this
    # makes one map of the (FiLM-conditioned) keypoint CNN a detector of the named target,
    # supervised at the CNN's own resolution on every frame (0: off)
    keypoint_target_weight: float = 0.0
    # what target_conditioning reads: "head", the target head's estimate, or "keypoint",
    # keypoint 0 of each view (needs keypoint_target_weight > 0); detached either way
    target_source: str = "head"
    # centre the instruction embedding on the training prompts' mean and scale it by one
    # number, their RMS about it (the trainer sets both), before the language projection:
    # MiniLM embeds the prompts a policy is told apart as nearly the same vector (e.g.
    # cosine 0.89 between "put the apple in the blue basket" and "... red basket"), so
    # what tells them apart is a small part of the input until the shared part is removed
    language_norm: bool = False
    # how the instruction enters the policy transformer. 0: one token, the pooled MiniLM
    # sentence embedding. L > 0: L tokens, MiniLM's state of each word piece (unit-norm,
    # zero rows after the last), so the policy can attend to single words: pooling maps a
    # sorting instruction and its colour-swapped twin to cosine 0.996-1.000, the word
    # states at the colour differ (cosine ~0.6). HINT-Bench's longest instruction is 28
    # word pieces; a longer one is refused (language.embed_task_tokens)
    language_tokens: int = 0
    # with keypoints: the instruction vector (pooled, after language_norm if on) scales and
    # shifts each channel of the keypoint CNN's last hidden layer (FiLM, as RT-1's
    # language-conditioned image encoder; zero-initialised, so it starts unconditioned):
    # the keypoints can then follow what the text names (the basket "blue" means), which
    # an encoder that never sees the text cannot
    language_film: bool = False
    # ee actions only: predict every action of the chunk as an offset from the measured end
    # effector (observation.ee_pose, also fed to the proprio token) of the frame it is
    # predicted from; the processors convert (processor_tiny_vla). LeRobot's processors
    # reference the latest observation, so select_action re-plans every step (n_action_steps 1).
    relative_actions: bool = False
    # relative_actions only: how many actions of each chunk hint's runtime (LeRobotPolicy)
    # executes before re-planning, all post-processed against the pose the chunk was planned
    # from. LeRobot's select_action path re-plans every step (n_action_steps 1), and then the
    # policy stalls: the first offset of a chunk is a few mm, and its error pulls it to zero.
    relative_action_steps: int = 5
    # how the action chunk is read out of the action queries. "l1": one chunk, regressed
    # with L1 (a deterministic readout: where the demonstrations disagree, e.g. which of
    # two items comes next or which basket an item goes to, it predicts their median).
    # "flow": flow matching, as pi0 / pi0.5's action expert: each query also gets its noisy
    # action and the time, the head predicts the velocity toward the demonstration, and
    # inference integrates flow_steps Euler steps from Gaussian noise, so the chunk is a
    # sample of one demonstrated behaviour instead of their average
    action_head: str = "l1"
    # ee actions, L1 head: the parallel-jaw gripper grips the same turned half a turn, so
    # each arm's yaw is scored modulo 180 degrees. The expert takes an elongated item at
    # its yaw +90 or -90 degrees, whichever is nearer the approach; where the two are
    # about as near, scenes that look alike are labelled half a turn apart and a plain L1
    # puts the hand between them, 90 degrees off both (benchmarks/README.md)
    symmetric_gripper: bool = False
    flow_steps: int = 10
    # the seed of the noise generator, re-seeded at every reset(): an episode's actions
    # are a function of its observations, as with the L1 head
    flow_seed: int = 0

    # the injection layers tiny_vla's injector uses by default (1-based, as the paper)
    vision_inject_layers: tuple[int, ...] = (2,)
    policy_inject_layers: tuple[int, ...] = (2, 3)

    # which action space the dataset's `action` holds ("joint" or "ee"); eval reads it
    action_space: str = "joint"
    # the highlight style of the training images (HighlightStyle.to_dict()); hint's runtime
    # draws its highlight the same way. None: not trained on highlights, or trained before
    # the style was recorded (then it was the fixed 3 px contour)
    highlight_style: dict | None = None
    # what "task" the policy reads: "episode", the episode's instruction; "subtask", the
    # Task Manager's prompt for the current subtask (hint.bench.prompts). The closed loop
    # must hand it the same kind (hint eval --prompt), which it checks against this
    prompt: str = "episode"

    # 1e-3 since 2026-12-18: at 3e-4 the 2700-step runs learnt the item's y and still not
    # its x when the cosine schedule ended (docs/tiny_vla.md "x is learnt late")
    optimizer_lr: float = 1e-3
    optimizer_weight_decay: float = 1e-4

    def __post_init__(self):
        super().__post_init__()
        if self.image_size % self.patch_size:
            raise ValueError(
                f"image_size {self.image_size} is not a multiple of patch_size {self.patch_size}"
            )
        if self.patch_size % 2:
            raise ValueError("patch_size must be even (the stem's first conv has stride 2)")
        if self.n_action_steps > self.chunk_size:
            raise ValueError(
                f"n_action_steps ({self.n_action_steps}) > chunk_size ({self.chunk_size})"
            )
        if self.n_obs_steps != 1:
            raise ValueError("tiny_vla uses one observation step")
        if not self.target_loss_weight >= 0:
            raise ValueError(f"target_loss_weight must be >= 0, got {self.target_loss_weight}")
        if not self.waypoint_loss_weight >= 0:
            raise ValueError(f"waypoint_loss_weight must be >= 0, got {self.waypoint_loss_weight}")
        if self.waypoint_loss_weight > 0 and self.action_space != "ee":
            raise ValueError("waypoint_loss_weight needs the ee action space (--action-space ee)")
        if self.target_conditioning and not self.target_loss_weight > 0:
            raise ValueError("target_conditioning needs target_loss_weight > 0 (--target-loss W)")
        if not self.keypoint_target_weight >= 0:
            raise ValueError(
                f"keypoint_target_weight must be >= 0, got {self.keypoint_target_weight}"
            )
        if self.keypoint_target_weight > 0 and not self.keypoints:
            raise ValueError("keypoint_target_weight trains keypoint 0: give keypoints > 0")
        if self.target_source not in ("head", "keypoint"):
            raise ValueError(
                f"target_source must be 'head' or 'keypoint', got {self.target_source!r}"
            )
        if self.target_source == "keypoint" and not (
            self.target_conditioning and self.keypoint_target_weight > 0
        ):
            raise ValueError(
                "target_source 'keypoint' is what target_conditioning reads, from the supervised "
                "keypoint 0: it needs target_conditioning and keypoint_target_weight > 0 "
                "(--target-conditioning --keypoint-target-loss W)"
            )
        if self.keypoints < 0:
            raise ValueError(f"keypoints must be >= 0, got {self.keypoints}")
        if self.keypoint_position_bias and not self.keypoints:
            raise ValueError("keypoint_position_bias needs keypoints > 0 (--keypoints K)")
        if self.dim_model % self.n_heads:
            raise ValueError("dim_model must be divisible by n_heads")
        if self.action_space not in ("joint", "ee"):
            raise ValueError(f"action_space must be 'joint' or 'ee', got {self.action_space!r}")
        if self.relative_actions and self.action_space != "ee":
            raise ValueError(
                "relative_actions needs the ee action space (offsets from observation.ee_pose)"
            )
        if self.relative_actions and not 1 <= self.relative_action_steps <= self.chunk_size:
            raise ValueError(
                f"relative_action_steps must be in [1, chunk_size], got {self.relative_action_steps}"
            )
        if self.action_head not in ("l1", "flow"):
            raise ValueError(f"action_head must be 'l1' or 'flow', got {self.action_head!r}")
        if self.symmetric_gripper and (self.action_space != "ee" or self.action_head != "l1"):
            raise ValueError(
                "symmetric_gripper scores the ee yaw actions modulo half a turn: it needs the "
                f"ee action space and the l1 head (got {self.action_space!r}, "
                f"{self.action_head!r})"
            )
        if self.flow_steps < 1:
            raise ValueError(f"flow_steps must be >= 1, got {self.flow_steps}")
        check_prompt(self.prompt)
        if self.language_tokens < 0:
            raise ValueError(f"language_tokens must be >= 0, got {self.language_tokens}")
        if self.language_film and not self.keypoints:
            raise ValueError("language_film conditions the keypoint CNN: give keypoints > 0")
        if self.language_tokens and self.language_norm:
            raise ValueError(
                "language_norm centres the pooled sentence embedding; with language_tokens > 0 "
                "the instruction enters as word-piece states: use one or the other"
            )
        if self.action_head == "flow" and self.target_conditioning:
            raise ValueError(
                "target_conditioning acts on an action readout; with action_head 'flow' the "
                "head predicts a velocity: use one or the other"
            )
        if self.relative_actions and self.n_action_steps != 1:
            raise ValueError(
                f"relative_actions re-plans every step (its offsets are referenced to the "
                f"latest ee pose): set n_action_steps 1, got {self.n_action_steps}"
            )

    @property
    def grid(self) -> int:
        return self.image_size // self.patch_size

    @property
    def tokens_per_view(self) -> int:
        return self.grid * self.grid

    @property
    def prefix_tokens(self) -> int:
        """Tokens before the first view in the policy transformer: language, proprio."""
        return max(self.language_tokens, 1) + 1

    def get_optimizer_preset(self) -> AdamWConfig:
        return AdamWConfig(lr=self.optimizer_lr, weight_decay=self.optimizer_weight_decay)

    def get_scheduler_preset(self) -> None:
        return None

    def validate_features(self) -> None:
        if not self.image_features:
            raise ValueError("tiny_vla needs at least one camera (observation.images.*)")
        if self.robot_state_feature is None:
            raise ValueError("tiny_vla needs observation.state (the proprio token)")
        if self.action_feature is None:
            raise ValueError("tiny_vla needs an action output feature")
        if self.relative_actions and EE_POSE_KEY not in self.input_features:
            raise ValueError(f"relative_actions needs the input feature '{EE_POSE_KEY}'")

    @property
    def proprio_keys(self) -> tuple[str, ...]:
        """The inputs concatenated into the proprio token: the state, then the ee pose."""
        return tuple(k for k in (OBS_STATE, EE_POSE_KEY) if k in self.input_features)

    @property
    def observation_delta_indices(self) -> None:
        return None

    @property
    def action_delta_indices(self) -> list:
        return list(range(self.chunk_size))

    @property
    def reward_delta_indices(self) -> None:
        return None
