"""Policies shipped with hint (LeRobot ``PreTrainedPolicy`` plugins).

- ``tiny_vla``: the small reference VLA of HINT-Bench (trainable on 2 CPU cores).
"""
