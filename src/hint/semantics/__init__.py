"""What & where: task manager, VLM clients, grounders, trackers and output parsing.

The runtime uses ``Perception``; everything else is importable from its module
(``hint.semantics.plan``, ``.manager``, ``.planner``, ``.vlm``, ``.parse``,
``.grounder``, ``.tracker``, ``.oracle``). Model libraries (transformers,
sentence-transformers) load only when a model backend is built.
"""

from hint.semantics.manager import StaticPlanner, TaskManager
from hint.semantics.parse import ParseError, parse_bbox_2d
from hint.semantics.perception import Perception
from hint.semantics.plan import ExecutionContext, Plan, SceneFacts, Subtask, TaskFamily

__all__ = [
    "ExecutionContext",
    "ParseError",
    "Perception",
    "Plan",
    "SceneFacts",
    "StaticPlanner",
    "Subtask",
    "TaskFamily",
    "TaskManager",
    "parse_bbox_2d",
]
