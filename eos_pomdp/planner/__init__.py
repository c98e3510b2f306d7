"""eos_pomdp.planner: candidate pushes, the expected depth discrepancy across worlds, ``plan`` (greedy, or looking
two pushes ahead: :mod:`~eos_pomdp.planner.lookahead`; for a target pixel: :class:`Task`), push constraints
(workspace, table edge, clearance), the stopping rule, and the random-push baseline. What ``plan`` reads from a
belief before its physics, :func:`plan_inputs`, is traceable and vmaps over a batch of beliefs."""

from eos_pomdp.planner.candidates import CandidateConfig, Candidates, sample_candidates
from eos_pomdp.planner.constraints import Feasibility, InfeasiblePushError, PushConstraints, Workspace, table_hull
from eos_pomdp.planner.inputs import PlanInputs, plan_inputs
from eos_pomdp.planner.lookahead import LookaheadConfig, LookaheadInfo
from eos_pomdp.planner.plan import (PlannerConfig, PlanResult, PlanTimings, depth_discrepancy, plan, plan_on_models,
                                    random_push)
from eos_pomdp.planner.stopping import MIN_ENTROPY_NATS, MIN_GAIN_M
from eos_pomdp.planner.task import Task

__all__ = ["CandidateConfig", "Candidates", "Feasibility", "InfeasiblePushError", "LookaheadConfig", "LookaheadInfo",
           "MIN_ENTROPY_NATS", "MIN_GAIN_M", "PlanInputs", "PlanResult", "PlanTimings", "PlannerConfig",
           "PushConstraints", "Task", "Workspace",
           "depth_discrepancy", "plan", "plan_inputs", "plan_on_models", "random_push", "sample_candidates",
           "table_hull"]
