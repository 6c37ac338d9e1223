"""Policy adapters: where each LeRobot policy's image tokens and action queries are.

- ``act.ACTInjector``: LeRobot ``ACTPolicy`` (decoder cross-attention).
- ``pi05.PI05Injector``: LeRobot ``PI05Policy`` (SigLIP layers + Gemma action queries).
- ``wall_x.WallXInjector``: LeRobot ``WallXPolicy`` (Qwen2.5-VL vision blocks + ``<|action|>``
  queries in the LLM).
- ``tiny_vla.TinyVLAInjector``: ``hint.policies.tiny_vla`` (vision self-attention + action-query
  rows of the policy transformer).
"""
