"""Hand-built and random beliefs for the belief tests (small capacities and images, fixed seeds).

A module of its own name: several test folders have a conftest, so `from conftest import` is ambiguous."""

import dataclasses

import jax.numpy as jnp
import numpy as np
from eos_pomdp.belief import BeliefConfig, make_belief
from eos_pomdp.camera import Intrinsics

SMALL = BeliefConfig(max_objects=12, max_regions=4, max_hypotheses=4, max_parts=3, points_per_object=16, history=4,
                     selection="score", buckets=False)  # the paper's rule, which most tests check; fixed shapes


def box(shape, y0, y1, x0, x1):
    m = np.zeros(shape, bool)
    m[y0:y1, x0:x1] = True
    return m


RANDOM = dataclasses.replace(SMALL, max_objects=40)


def random_belief(seed: int, config: BeliefConfig = RANDOM, shape=(12, 16)):
    """A random scene: 1 confident object and 3 regions, each with 2–4 hypotheses of 1–3 objects; a hypothesis
    may share an object with the region's previous one (as flush neighbours do). Wholeness is randomised."""
    rng = np.random.default_rng(seed)
    H, W = shape
    masks, hyps, weights = [box(shape, 0, 2, 0, 2)], [], []
    for _ in range(3):
        rows = []
        for _ in range(rng.integers(2, config.max_hypotheses + 1)):
            k = int(rng.integers(1, config.max_parts + 1))
            shared = [rows[-1][0]] if rows and k > 1 and rng.random() < 0.5 else []
            fresh = k - len(shared)
            rows.append(shared + list(range(len(masks), len(masks) + fresh)))
            masks += [rng.random(shape) < 0.2 for _ in range(fresh)]
        hyps.append(rows)
        weights.append(list(rng.random(len(rows)) + 0.1))
    points = [rng.normal(size=(int(rng.integers(5, 40)), 3)) for _ in masks]
    K = Intrinsics(20.0, 20.0, W / 2, H / 2, W, H)
    belief = make_belief(config, points=points, masks=np.stack(masks), confident=[True] + [False] * (len(masks) - 1),
                         hypotheses=hyps, weights=weights, intrinsics=K)
    wholeness = np.where(np.asarray(belief.object_valid), rng.uniform(0.1, 0.9, belief.capacity.objects), 0.0)
    return belief.replace(wholeness=jnp.asarray(wholeness, jnp.float32))
