"""eos_pomdp.embodied — the belief update after each push (a chain of named steps)."""

from eos_pomdp.embodied.update import (OBSERVATIONS, UpdateChain, UpdateConfig, UpdateContext, UpdateStep, chain,
                                       coherence_step, copresent, coverage_step, forget_step, fresh_log_likelihoods,
                                       fresh_object_probabilities, fresh_step, fuse_step, join_step,
                                       joined_readings, likelihood_step, make_update, merge_step, perceive_step,
                                       refresh_step, register_step, reveal_step, same_reading, split_step, track_step,
                                       wholeness_step)

__all__ = [
    "OBSERVATIONS", "UpdateChain", "UpdateConfig", "UpdateContext", "UpdateStep", "chain", "make_update",
    "track_step", "register_step", "split_step", "join_step", "joined_readings", "wholeness_step", "coherence_step",
    "fuse_step", "likelihood_step",
    "perceive_step", "copresent", "refresh_step", "same_reading", "merge_step", "fresh_object_probabilities",
    "fresh_log_likelihoods", "fresh_step", "coverage_step", "forget_step", "reveal_step",
]
