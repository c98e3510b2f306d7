"""The robust depth likelihood of each world's predicted outcome, and depth pooling to the render size."""

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from eos_pomdp.camera import Intrinsics, project
from eos_pomdp.errors import ConfigError, InputError
from eos_pomdp.tracking import LikelihoodConfig, depth_log_likelihood, downsample_depth, world_log_likelihoods
from eos_pomdp.tracking import likelihood as likelihood_module


def _world_depth(box_u0: int, h: int = 60, w: int = 80) -> np.ndarray:
    """A table plane at 0.8 m with a 20×20-pixel box top at 0.7 m whose left edge is at column ``box_u0``."""
    depth = np.full((h, w), 0.8, np.float32)
    depth[20:40, box_u0:box_u0 + 20] = 0.7
    return depth


def _observed(rng, outlier_fraction: float) -> np.ndarray:
    obs = _world_depth(30) + rng.normal(0, 0.002, (60, 80)).astype(np.float32)
    bad = rng.random(obs.shape) < outlier_fraction
    obs[bad] = rng.uniform(0.2, 2.5, bad.sum())
    obs[rng.random(obs.shape) < 0.02] = 0.0  # missing readings
    return obs


#: A sharper model than the fitted defaults (1 cm, 10 % outliers, temperature 0.1), where margins are large.
SHARP = LikelihoodConfig(sigma=0.01, outlier_prob=0.1, temperature=0.1)


def test_prefers_the_matching_world_and_is_robust_to_outliers():
    rng = np.random.default_rng(0)
    worlds = np.stack([_world_depth(24), _world_depth(30), _world_depth(36)])  # the box 6 px left, true, right
    for fraction in (0.0, 0.1):
        obs = _observed(rng, fraction)
        ll = world_log_likelihoods(obs, worlds, config=SHARP)
        assert ll.shape == (3,) and np.isfinite(ll).all()
        assert np.argmax(ll) == 1 and ll[1] - max(ll[0], ll[2]) > 5.0, ll
        fitted = world_log_likelihoods(obs, worlds)  # the fitted defaults: the same order, a milder margin
        assert np.argmax(fitted) == 1 and 0 < fitted[1] - max(fitted[0], fitted[2]) < 5.0, fitted
    # Each outlier pixel costs a bounded amount (a Gaussian alone would pay its squared error) ...
    clean = _observed(np.random.default_rng(5), 0.0)
    dirty = clean.copy()
    bad = np.random.default_rng(6).random(clean.shape) < 0.1
    dirty[bad] = np.random.default_rng(7).uniform(0.2, 2.5, bad.sum())
    cfg = SHARP
    drop = (world_log_likelihoods(clean, worlds, config=cfg)[1]
            - world_log_likelihoods(dirty, worlds, config=cfg)[1])
    peak = np.log(1 - cfg.outlier_prob) - np.log(cfg.sigma) - 0.5 * np.log(2 * np.pi)
    assert 0 < drop <= bad.sum() * cfg.temperature * (peak - np.log(cfg.outlier_prob / cfg.max_range))
    # ... so the evidence between worlds survives: the margin keeps most of its clean value.
    margin = lambda ll: ll[1] - max(ll[0], ll[2])  # noqa: E731
    assert (margin(world_log_likelihoods(dirty, worlds, config=cfg))
            > 0.7 * margin(world_log_likelihoods(clean, worlds, config=cfg)))


def test_pixel_model_values_and_scored_pixels():
    obs = np.array([[0.7, 0.0], [0.9, 0.5]], np.float32)
    pred = np.array([[[0.7, 0.7], [0.0, 0.5]]], np.float32)
    sigma, eps, rng_, tau = 0.01, 0.1, 3.0, 0.5
    gauss = np.log(0.9) - np.log(sigma) - 0.5 * np.log(2 * np.pi)
    mix = np.logaddexp(gauss, np.log(eps / rng_))
    expected = tau * (2 * mix + np.log(eps / rng_))  # two exact hits, one predicted-missing pixel, one obs missing
    got = depth_log_likelihood(obs, pred, sigma=sigma, outlier_prob=eps, max_range=rng_, temperature=tau)
    np.testing.assert_allclose(np.asarray(got), [expected], rtol=1e-5)
    valid = np.array([[True, True], [False, True]])
    got_valid = depth_log_likelihood(obs, pred, valid, sigma=sigma, outlier_prob=eps, max_range=rng_, temperature=tau)
    np.testing.assert_allclose(np.asarray(got_valid), [tau * 2 * mix], rtol=1e-5)


def test_compiles_once_and_vmaps():
    rng = np.random.default_rng(1)
    worlds = jnp.stack([_world_depth(24), _world_depth(30)])
    obs = jnp.stack([_observed(rng, 0.05) for _ in range(3)])
    f = jax.jit(depth_log_likelihood)
    before = f._cache_size()  # jit objects of one function share their cache
    for sigma in (0.005, 0.01, 0.02):
        out = f(obs[0][:50], worlds[:, :50], sigma=sigma, outlier_prob=0.1, max_range=3.0, temperature=0.1)
        out.block_until_ready()
    assert f._cache_size() - before == 1
    batched = jax.vmap(lambda o: depth_log_likelihood(o, worlds))(obs)
    loop = jnp.stack([depth_log_likelihood(o, worlds) for o in obs])
    np.testing.assert_allclose(np.asarray(batched), np.asarray(loop), rtol=1e-5)
    before = likelihood_module._depth_log_likelihood_jit._cache_size()
    for tau in (0.1, 0.2):
        world_log_likelihoods(np.asarray(obs[0]), np.asarray(worlds), config=LikelihoodConfig(temperature=tau))
    assert likelihood_module._depth_log_likelihood_jit._cache_size() - before <= 1


def test_downsample_depth_keeps_missing_and_matches_projection():
    K = Intrinsics(600.0, 600.0, 319.5, 239.5, 640, 480)
    depth = np.full((480, 640), 0.9, np.float32)
    depth[:8, :8] = 0.0  # one whole block missing
    depth[8:16, 0:8] = 0.0
    depth[10, 3] = 0.6  # one valid reading in an otherwise missing block
    depth[96:104, 200:208] = np.linspace(0.5, 0.7, 64).reshape(8, 8)
    small, Ks = downsample_depth(depth, K, (60, 80))
    assert small.shape == (60, 80) and (Ks.width, Ks.height) == (80, 60)
    assert small[0, 0] == 0.0 and small[1, 0] == pytest.approx(0.6) and small[12, 25] == pytest.approx(0.5)
    med, _ = downsample_depth(depth, K, (60, 80), mode="median")
    assert med[12, 25] == pytest.approx(0.6, abs=0.01)
    # A point seen at the centre of block (12, 25) projects there in the pooled camera.
    u, v = 25 * 8 + 3.5, 12 * 8 + 3.5
    p = np.array([[(u - K.cx) * 0.6 / K.fx, (v - K.cy) * 0.6 / K.fy, 0.6]])
    np.testing.assert_allclose(project(p, Ks)[0], [25.0, 12.0], atol=1e-9)
    with pytest.raises(InputError):
        downsample_depth(depth, K, (70, 80))
    with pytest.raises(ConfigError):
        downsample_depth(depth, K, (60, 80), mode="mean")


def test_config_and_shape_errors():
    with pytest.raises(ConfigError):
        LikelihoodConfig(outlier_prob=0.0)
    with pytest.raises(ConfigError):
        LikelihoodConfig(sigma=-0.01)
    with pytest.raises(InputError):
        world_log_likelihoods(np.zeros((6, 8)), np.zeros((2, 6, 7)))
