"""eos_pomdp.posterior — the belief update after a push (belief → posterior) as a chain of small named steps.

Each step is a pure function ``(ctx, config, ...) -> (ctx, info)`` over an :class:`UpdateContext`, with its own
frozen config and a frozen info record of what it did; :func:`make_update` composes them from an
:class:`UpdateConfig` (a tree of the per-step configs, ``None`` switching a step off), and the chain returns the
final context with every step's info by name. The public entry point is :func:`eos_pomdp.update`.
"""

from eos_pomdp.posterior.build import make_update
from eos_pomdp.posterior.config import (OBSERVATIONS, CoherenceConfig, CoMotionConfig, CoverageConfig, ForgetConfig,
                                        FreshConfig, FuseConfig, JoinConfig, LikelihoodStepConfig, MergeConfig,
                                        PerceiveConfig, RebaseConfig, RefreshConfig, RegisterConfig, RevealConfig,
                                        SplitConfig, UpdateConfig, WholenessConfig)
from eos_pomdp.posterior.context import Skipped, UpdateChain, UpdateContext, UpdateInfo, UpdateStep, chain
from eos_pomdp.posterior.evidence import (EvidenceInfo, FuseInfo, WorldEvidence, coherence, coherence_log_likelihoods,
                                          coverage, coverage_log_likelihoods, fresh, fresh_log_likelihoods,
                                          fresh_object_probabilities, fuse, likelihood, world_evidence)
from eos_pomdp.posterior.motion import RegisterInfo, TrackInfo, register, track, track_layers
from eos_pomdp.posterior.rebase import RebaseInfo, rebase, rebase_log_likelihoods
from eos_pomdp.posterior.resegment import (ForgetInfo, PerceiveInfo, RefreshInfo, RevealInfo, copresent, forget,
                                           foreground_pixels, perceive, refresh, reveal)
from eos_pomdp.posterior.structure import (JoinInfo, MergeInfo, SplitInfo, convex_share, join, joined_readings,
                                           merge, same_reading, split, wholeness)

__all__ = [
    "make_update", "chain", "UpdateChain", "UpdateStep", "UpdateContext", "UpdateInfo", "Skipped",
    "OBSERVATIONS", "UpdateConfig", "RegisterConfig", "CoMotionConfig", "SplitConfig", "JoinConfig", "WholenessConfig",
    "FuseConfig", "CoherenceConfig", "LikelihoodStepConfig", "PerceiveConfig", "RefreshConfig", "MergeConfig",
    "FreshConfig", "CoverageConfig", "ForgetConfig", "RevealConfig", "RebaseConfig",
    "track", "register", "split", "join", "wholeness", "fuse", "coherence", "likelihood", "perceive", "refresh",
    "merge", "fresh", "coverage", "forget", "reveal", "rebase",
    "TrackInfo", "RegisterInfo", "SplitInfo", "JoinInfo", "FuseInfo", "EvidenceInfo", "PerceiveInfo", "RefreshInfo",
    "MergeInfo", "ForgetInfo", "RevealInfo", "RebaseInfo",
    "track_layers", "joined_readings", "convex_share", "same_reading", "coherence_log_likelihoods",
    "fresh_object_probabilities", "fresh_log_likelihoods", "coverage_log_likelihoods", "copresent",
    "foreground_pixels", "WorldEvidence", "world_evidence", "rebase_log_likelihoods",
]
