"""HINT-Bench tasks by name."""

from hint.bench.tasks.sorting import SortingTask

TASKS = {"sorting": SortingTask}

__all__ = ["TASKS", "SortingTask"]
