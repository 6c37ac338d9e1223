"""HINT-Bench tasks by name."""

from hint.bench.tasks.peg import PegInsertionTask
from hint.bench.tasks.sorting import SortingTask
from hint.bench.tasks.spelling import SpellingTask

TASKS = {"sorting": SortingTask, "spelling": SpellingTask, "peg": PegInsertionTask}

__all__ = ["TASKS", "PegInsertionTask", "SortingTask", "SpellingTask"]
