"""The Task Manager: one instruction -> a plan at reset, a commitment per transition.

At each accepted pattern transition the routed label's role decides what the
commitment points at (free move / pre-contact: the object; transport /
dexterous contact: its goal). The object-goal binding holds for the whole
subtask; the subtask counts as complete when a goal phase hands back to an
object phase (the pattern cycle closed), and the context moves on. When the
caller passes a ``placed`` check (the paper's Task Manager looks at the frame),
a cycle that closed with the object not at its goal keeps the subtask active,
so the next object phase goes back for the same object; a later subtask whose
object is seen at its goal instead (the policy chose another order) is marked
complete.
"""

from __future__ import annotations

from collections.abc import Callable, Mapping, Sequence
from typing import Protocol

import numpy as np

from hint.patterns.vocabulary import BIMANUAL, Vocabulary
from hint.semantics.plan import ExecutionContext, Plan, SceneFacts, Subtask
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
        self.unplaced = 0  # closed cycles the placed check refused (the subtask was retried)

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
        self.unplaced = 0
        return plan

    def on_transition(
        self,
        pattern_label: int,
        context: ExecutionContext | None = None,
        placed: Callable[[int, Subtask], bool | None] | None = None,
    ) -> Commitment | None:
        """The commitment for the pattern now active; ``None`` once the plan is done.

        ``context`` replaces the manager's own (e.g. restored by the runtime);
        the updated context is then available as ``self.context``. ``placed(index,
        subtask)`` is asked when a goal phase hands back to an object phase: ``False``
        keeps the active subtask active (the other pending ones are then asked too),
        ``True`` or ``None`` (cannot tell) completes it.
        """
        if context is not None:
            self._context = context
        role = self.vocab.role(pattern_label)
        if self._role is Role.GOAL and role is Role.OBJECT and not self.context.done:
            ctx = self.context
            if placed is not None and placed(ctx.active, ctx.subtask) is False:
                self.unplaced += 1
                for i in ctx.pending:
                    if i != ctx.active and placed(i, ctx.plan.subtasks[i]) is True:
                        ctx = ctx.complete(i)
                self._context = ctx
            else:
                self._context = ctx.complete_active()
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

    @property
    def role(self) -> Role | None:
        """The role of the phase now active (None before the first transition)."""
        return self._role

    def reopen(self, index: int) -> Commitment | None:
        """Subtask ``index`` was completed on a guess that a later look refuted (its object
        seen away from its goal): it is pending again, and the commitment is recomputed
        for the phase now active (the reopened object when the loop is heading for one)."""
        if index in self.context.completed:
            self._context = self.context.reopen(index)
            self.unplaced += 1
        return self.current()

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
