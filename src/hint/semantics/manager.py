"""The Task Manager: one instruction -> a plan at reset, a commitment per transition.

At each accepted pattern transition the routed label's role decides what the
commitment points at (free move / pre-contact: the object; transport /
dexterous contact: its goal). The object-goal binding holds for the whole
subtask; the subtask counts as complete when a goal phase hands back to an
object phase (the pattern cycle closed), and the context moves on.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from typing import Protocol

import numpy as np

from hint.patterns.vocabulary import BIMANUAL, Vocabulary
from hint.semantics.plan import ExecutionContext, Plan, SceneFacts
from hint.types import Commitment, Role, View


class Planner(Protocol):
    """Reset-time planning: instruction + scene -> ordered plan."""

    def plan(
        self,
        instruction: str,
        images: Mapping[View, np.ndarray],
        scene: SceneFacts | Sequence[str] | None = None,
    ) -> Plan: ...


class TaskManager:
    """T(l, P_hat_{t_k}, C_k) -> (l_k, o_k*), with C_k kept up to date."""

    def __init__(self, planner: Planner, vocab: Vocabulary = BIMANUAL) -> None:
        self.planner = planner
        self.vocab = vocab
        self._context: ExecutionContext | None = None
        self._role: Role | None = None

    @property
    def context(self) -> ExecutionContext:
        if self._context is None:
            raise RuntimeError("TaskManager.reset(instruction, images) must be called first")
        return self._context

    @property
    def done(self) -> bool:
        return self.context.done

    def reset(
        self,
        instruction: str,
        images: Mapping[View, np.ndarray],
        scene: SceneFacts | Sequence[str] | None = None,
    ) -> Plan:
        plan = self.planner.plan(instruction, images, scene)
        self._context = ExecutionContext(plan)
        self._role = None
        return plan

    def on_transition(
        self, pattern_label: int, context: ExecutionContext | None = None
    ) -> Commitment | None:
        """The commitment for the pattern now active; ``None`` once the plan is done.

        ``context`` replaces the manager's own (e.g. restored by the runtime);
        the updated context is then available as ``self.context``.
        """
        if context is not None:
            self._context = context
        role = self.vocab.role(pattern_label)
        if self._role is Role.GOAL and role is Role.OBJECT:
            self._context = self.context.complete_active()
        self._role = role
        return self.current()

    def current(self) -> Commitment | None:
        ctx = self.context
        if ctx.done or self._role is None:
            return None
        sub = ctx.subtask
        return Commitment(
            sub.instruction(self._role), sub.target(self._role), self._role, ctx.active
        )

    def complete_subtask(self) -> ExecutionContext:
        """Mark the active subtask complete from outside (e.g. a success signal)."""
        self._context = self.context.complete_active()
        self._role = None
        return self._context


class StaticPlanner:
    """A plan known in advance (HINT-Bench ground truth, a saved plan, a test)."""

    def __init__(self, plan: Plan) -> None:
        self._plan = plan

    def plan(
        self,
        instruction: str,
        images: Mapping[View, np.ndarray],
        scene: SceneFacts | Sequence[str] | None = None,
    ) -> Plan:
        return self._plan
