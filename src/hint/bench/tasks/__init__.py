"""HINT-Bench tasks by name."""

from hint.bench.tasks.sorting import SortingTask
from hint.bench.tasks.spelling import SpellingTask

TASKS = {"sorting": SortingTask, "spelling": SpellingTask}

__all__ = ["TASKS", "SortingTask", "SpellingTask"]
