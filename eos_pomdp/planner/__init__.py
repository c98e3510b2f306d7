"""eos_pomdp.planner: candidate pushes, the expected depth discrepancy across worlds, greedy ``plan``, push
constraints (workspace, table edge, clearance), the stopping rule, and the random-push baseline. What ``plan`` reads
from a belief before its physics, :func:`plan_inputs`, is traceable and vmaps over a batch of beliefs."""

from eos_pomdp.planner.candidates import CandidateConfig, Candidates, sample_candidates
from eos_pomdp.planner.constraints import Feasibility, InfeasiblePushError, PushConstraints, Workspace, table_hull
from eos_pomdp.planner.inputs import PlanInputs, plan_inputs
from eos_pomdp.planner.plan import (PlannerConfig, PlanResult, PlanTimings, depth_discrepancy, plan, plan_on_models,
                                    random_push)
from eos_pomdp.planner.stopping import MIN_ENTROPY_NATS, MIN_GAIN_M

__all__ = ["CandidateConfig", "Candidates", "Feasibility", "InfeasiblePushError", "MIN_ENTROPY_NATS", "MIN_GAIN_M",
           "PlanInputs", "PlanResult", "PlanTimings", "PlannerConfig", "PushConstraints", "Workspace",
           "depth_discrepancy", "plan", "plan_inputs", "plan_on_models", "random_push", "sample_candidates",
           "table_hull"]
