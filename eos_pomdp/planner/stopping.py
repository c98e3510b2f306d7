"""The stopping rule: whether a push is still worth making.

:func:`~eos_pomdp.planner.plan` maximises the expected depth discrepancy between the likely worlds; its value for the
chosen push is the expected gain (``PlanResult.gain``, metres). Two things make a push not worth making: the worlds
it would tell apart barely differ in what the camera would see (gain ≤ ``PlannerConfig.min_gain``), or there is
little uncertainty left (every region's hypothesis weights have entropy ≤ ``PlannerConfig.min_entropy``). The
second is needed because the depth discrepancy weighs the likely worlds alike: a region 99 % sure of one reading
still has two worlds that differ.
"""

from __future__ import annotations

import jax
import jax.numpy as jnp
import numpy as np

from eos_pomdp.belief.scoring import entropy

#: Default threshold on the expected gain, a depth discrepancy (m, a mean over the rendered pixels and the worlds):
#: 1e-5 m is worlds that disagree by 1 cm over 0.1 % of the rendered image (about 5 pixels at 80×60), less than
#: one small object's edge shifting by a pixel; a belief without an uncertain region gives 0. Measured with the
#: default configuration: 0.2–0.4 mm for the chosen push on two flush boxes
#: (``bench.planner.flush_boxes_belief``), 5–11 mm on the two real images of ``real_ucn_dev`` at 320×240.
MIN_GAIN_M = 1e-5

#: Default threshold on the uncertainty left, the largest entropy (nats) of a region's hypothesis weights:
#: 0.199 nats is a region 95 % sure of one of two readings.
MIN_ENTROPY_NATS = float(-(0.95 * np.log(0.95) + 0.05 * np.log(0.05)))


def largest_entropy(belief) -> jax.Array:
    """[] float32: the largest entropy (nats) of a valid region's hypothesis weights of ``belief``; 0 without a
    region. Traceable (part of :func:`~eos_pomdp.planner.inputs.plan_inputs`)."""
    log_w = jnp.where(belief.hyp_valid & belief.region_valid[:, None], belief.log_weight, -jnp.inf)
    return jnp.max(jnp.where(belief.region_valid, entropy(log_w), 0.0), initial=0.0)


__all__ = ["MIN_ENTROPY_NATS", "MIN_GAIN_M", "largest_entropy"]
