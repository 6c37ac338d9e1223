"""Evaluation: per-trial records, the paper's metrics with Wilson intervals, first-cause
failures, routing and latency accounting, reports (results.json, report.md, plots), videos."""

from hint.eval.latency import (
    frame_costs,
    latency_summary,
    module_stats,
    paper_comparison,
    step_latency_table,
)
from hint.eval.metrics import (
    CAUSES,
    EventCount,
    first_cause,
    format_ci,
    full_sr,
    intention_score,
    record_switch_events,
    records_switch_sr,
    subtask_sr,
    transitions_from_dicts,
    trial_pattern_sr,
    trial_switch_sr,
    wilson_interval,
)
from hint.eval.records import STEP_KINDS, TIMING_KEYS, StepTiming, TrialRecord
from hint.eval.report import aggregate, load_results, rereport, write_report
from hint.eval.rerun_log import RerunLog
from hint.eval.video import EpisodeVideo

__all__ = [
    "CAUSES",
    "STEP_KINDS",
    "TIMING_KEYS",
    "EpisodeVideo",
    "EventCount",
    "RerunLog",
    "StepTiming",
    "TrialRecord",
    "aggregate",
    "first_cause",
    "format_ci",
    "frame_costs",
    "full_sr",
    "intention_score",
    "latency_summary",
    "load_results",
    "module_stats",
    "paper_comparison",
    "record_switch_events",
    "records_switch_sr",
    "rereport",
    "step_latency_table",
    "subtask_sr",
    "transitions_from_dicts",
    "trial_pattern_sr",
    "trial_switch_sr",
    "wilson_interval",
    "write_report",
]
