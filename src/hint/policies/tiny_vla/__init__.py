"""``tiny_vla``: HINT's small reference VLA, a LeRobot policy plugin.

Importing this package registers the ``"tiny_vla"`` config type with LeRobot;
``lerobot.policies.factory.get_policy_class("tiny_vla")`` and
``make_pre_post_processors(cfg)`` then find ``TinyVLAPolicy`` and
``make_tiny_vla_pre_post_processors`` by LeRobot's own naming convention (the
sibling ``modeling_*`` / ``processor_*`` modules), with no patching.
"""

from hint.policies.tiny_vla.configuration_tiny_vla import TinyVLAConfig
from hint.policies.tiny_vla.modeling_tiny_vla import TinyVLAPolicy, capture_attention
from hint.policies.tiny_vla.processor_tiny_vla import make_tiny_vla_pre_post_processors

__all__ = [
    "TinyVLAConfig",
    "TinyVLAPolicy",
    "capture_attention",
    "make_tiny_vla_pre_post_processors",
]
