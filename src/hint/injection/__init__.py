"""How: make the policy see the intent, without new parameters.

- ``highlight``: pixel-level highlight of the target on routed views.
- ``prior``: patch-level prior (fractional mask coverage), routing rule, token map.
- ``bias``: the attention-bias engine (additive float32 key bias, layer schedules).
- ``adapters``: where each LeRobot policy's image tokens and action queries are.
- ``processor``: highlight as a LeRobot processor step (any policy).
- ``train``: fine-tuning with the prior active (``hint train-policy``).
"""

# (the ``highlight`` function stays in its module: a package attribute of that name
# would shadow the submodule)
from hint.injection.highlight import HighlightStyle, highlight_torch
from hint.injection.prior import letterbox_prior, patch_prior, token_map, view_priors

__all__ = [
    "HighlightStyle",
    "highlight_torch",
    "letterbox_prior",
    "patch_prior",
    "token_map",
    "view_priors",
]
