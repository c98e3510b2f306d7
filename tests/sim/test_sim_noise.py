"""The depth-noise model on synthetic depth with known answers, and noise on/off in the simulator."""

import numpy as np
import pytest

from eos_pomdp.camera import Intrinsics
from eos_pomdp.errors import ConfigError
from eos_pomdp.sim import (NoiseConfig, TabletopSim, apply_depth_noise, apply_outline_artefacts, apply_rgb_noise,
                           single_box)
from eos_pomdp.sim.noise import correlated_field, flying_pixels, skirts

from sim_helpers import CLEAN, SMALL

K = Intrinsics(300.0, 300.0, 99.5, 74.5, 200, 150)


def _plane(z):
    return np.full((150, 200), z, np.float32)


def test_noise_off_is_identity_and_on_is_seeded():
    d = _plane(0.7)
    assert apply_depth_noise(d, K, CLEAN, np.random.default_rng(0)) is d
    a = apply_depth_noise(d, K, NoiseConfig(), np.random.default_rng(1))
    b = apply_depth_noise(d, K, NoiseConfig(), np.random.default_rng(1))
    c = apply_depth_noise(d, K, NoiseConfig(), np.random.default_rng(2))
    assert np.array_equal(a, b) and not np.array_equal(a, c)
    assert a.dtype == np.float32


def test_noise_grows_with_distance_like_the_model():
    cfg = NoiseConfig(random_dropout=0.0, quantisation=0.0)
    stds = []
    for z in (0.5, 1.5):
        n = apply_depth_noise(_plane(z), K, cfg, np.random.default_rng(0))
        valid = n > 0
        assert valid.mean() > 0.99
        stds.append(np.std(n[valid] - z))
        assert stds[-1] == pytest.approx(cfg.sigma_base + cfg.sigma_quadratic * z ** 2, rel=0.05)
    assert stds[1] > 3 * stds[0]


def _lag_correlation(a, lag):
    return float(np.corrcoef(a[:, :-lag].ravel(), a[:, lag:].ravel())[0, 1])


def test_correlated_field_has_unit_variance_and_the_gaussian_autocorrelation():
    f = correlated_field((300, 400), 5.0, np.random.default_rng(0))
    assert f.std() == pytest.approx(1.0, abs=0.06)
    for lag in (2, 5, 10):
        assert _lag_correlation(f, lag) == pytest.approx(np.exp(-lag ** 2 / (4 * 5.0 ** 2)), abs=0.05)
    white = correlated_field((300, 400), 0.0, np.random.default_rng(0))
    assert abs(_lag_correlation(white, 2)) < 0.02


def test_correlated_depth_noise_keeps_its_magnitude_and_comes_in_bumps():
    """Part of the noise smoothed over ``correlation_angle``·fx pixels: the same per-pixel spread as white noise,
    but neighbours err alike; with no correlated share nothing more is drawn (the benchmark's views stay the
    same)."""
    z, plain = 0.7, NoiseConfig(random_dropout=0.0, quantisation=0.0)
    bumpy = NoiseConfig(random_dropout=0.0, quantisation=0.0, correlated_fraction=0.9, correlation_angle=0.01)
    a = apply_depth_noise(_plane(z), K, bumpy, np.random.default_rng(0)) - z
    w = apply_depth_noise(_plane(z), K, plain, np.random.default_rng(0)) - z
    sigma = plain.sigma_base + plain.sigma_quadratic * z ** 2
    assert np.std(a) == pytest.approx(sigma, rel=0.1) and np.std(w) == pytest.approx(sigma, rel=0.05)
    assert _lag_correlation(a, 3) > 0.5 > 0.05 > abs(_lag_correlation(w, 3))
    # with a generator of its own the field leaves the main stream as white noise leaves it
    after = []
    for cfg, field_rng in ((plain, None), (bumpy, np.random.default_rng(9))):
        rng = np.random.default_rng(3)
        apply_depth_noise(_plane(z), K, cfg, rng, field_rng)
        after.append(rng.uniform())
    assert after[0] == after[1]
    with pytest.raises(ConfigError, match="correlated_fraction"):
        NoiseConfig(correlated_fraction=1.5)


def test_quantisation_and_range():
    n = apply_depth_noise(_plane(0.8), K, NoiseConfig(), np.random.default_rng(0))
    v = n[n > 0].astype(np.float64)
    np.testing.assert_allclose(v / 1e-3, np.round(v / 1e-3), atol=1e-3)
    far = apply_depth_noise(_plane(3.5), K, NoiseConfig(), np.random.default_rng(0))
    assert not far.any()


def test_missing_pixels_along_depth_edges_and_at_grazing_angles():
    step = _plane(0.8)
    step[:, 100:] = 0.7  # a 10 cm step between columns 99 and 100
    cfg = NoiseConfig(random_dropout=0.0)
    n = apply_depth_noise(step, K, cfg, np.random.default_rng(0))
    edge_missing = (n[:, 99:101] == 0).mean()
    assert edge_missing == pytest.approx(cfg.edge_dropout, abs=0.1)
    assert (n[:, :95] == 0).mean() < 0.01 and (n[:, 105:] == 0).mean() < 0.01
    # a plane seen almost edge-on (85 degrees from its normal) has no depth; one seen at 30 degrees does
    u = np.arange(200) - K.cx
    for angle, expect_missing in ((85.0, True), (30.0, False)):
        # plane through (0, 0, 1) with normal (sin a, 0, -cos a): z(u) = 1 / (1 - tan(a) * u / fx), |u| <= 15 px
        t = np.tan(np.radians(angle))
        z = 1.0 / (1.0 - t * u[None, 85:115] / K.fx) * np.ones((150, 1))
        depth = np.zeros((150, 200), np.float32)
        depth[:, 85:115] = z
        out = apply_depth_noise(depth, K, NoiseConfig(edge_dropout=0.0, random_dropout=0.0), np.random.default_rng(0))
        interior = out[5:-5, 90:110]
        assert ((interior == 0).mean() > 0.9) == expect_missing


def test_rgb_noise_is_small_and_switchable():
    rgb = np.full((10, 10, 3), 128, np.uint8)
    assert apply_rgb_noise(rgb, CLEAN, np.random.default_rng(0)) is rgb
    noisy = apply_rgb_noise(rgb, NoiseConfig(), np.random.default_rng(0))
    assert noisy.dtype == np.uint8 and 0 < np.abs(noisy.astype(int) - 128).mean() < 4


def test_sim_noise_on_and_off():
    with TabletopSim(single_box(), camera=SMALL, noise=CLEAN) as sim:
        clean = sim.observe()
        _, exact, _ = sim.render_clean()
    assert np.array_equal(clean.depth, exact) and (clean.depth > 0).mean() > 0.95
    with TabletopSim(single_box(), camera=SMALL, seed=3) as sim:
        noisy = sim.observe()
    both = (noisy.depth > 0) & (clean.depth > 0)
    diff = np.abs(noisy.depth[both] - clean.depth[both])
    assert 0.0003 < diff.mean() < 0.004
    assert (noisy.depth == 0).sum() > (clean.depth == 0).sum()
    assert np.array_equal(noisy.label, clean.label)


def test_flying_pixels_hang_behind_the_outline_only_in_its_holes():
    depth = np.zeros((150, 200), np.float32)
    depth[:, 100:] = 0.7  # an object's surface; no depth to its left (a hole beside its outline)
    depth[:, :60] = 1.2  # the background, far from the outline
    flying = flying_pixels(depth, 2, 1.0, 0.3, np.random.default_rng(0))
    assert np.array_equal(flying[:, 100:], depth[:, 100:]) and np.array_equal(flying[:, :60], depth[:, :60])
    band = flying[:, 98:100]  # the two pixels beside the outline all fly, behind the surface by at most the reach
    assert (band > 0.7).all() and (band <= 1.0 + 1e-6).all()
    assert (flying[:, 60:62] > 1.2).all()  # beside the background's outline too
    assert not flying[:, 62:98].any()  # farther from any surface than the band: still holes
    half = flying_pixels(depth, 2, 0.5, 0.3, np.random.default_rng(0))
    assert (half[:, 98:100] > 0).mean() == pytest.approx(0.5, abs=0.08)
    assert flying_pixels(depth, 0, 1.0, 0.3, np.random.default_rng(0)) is depth


def test_the_default_sensor_has_no_flying_pixels_and_a_bad_band_is_a_config_error():
    step = _plane(0.8)
    step[:, 100:] = 0.7
    a = apply_depth_noise(step, K, NoiseConfig(), np.random.default_rng(0))
    assert apply_outline_artefacts(a, NoiseConfig(), np.random.default_rng(1)) is a
    b = apply_outline_artefacts(a, NoiseConfig(flying_px=2), np.random.default_rng(1))
    holes = a == 0
    assert (b[~holes] == a[~holes]).all() and (b[holes] > 0).any()  # only holes beside surfaces change
    for bad in (dict(flying_px=-1), dict(flying_share=1.5), dict(flying_reach=-0.1)):
        with pytest.raises(ConfigError):
            NoiseConfig(**bad)


def test_skirts_ramp_from_the_outline_down_to_what_lies_behind():
    depth = np.full((20, 40), 1.0, np.float32)
    depth[:, 20:] = 0.7  # a surface 30 cm nearer than the background, to the right
    out = skirts(depth, 3, 0.015)
    np.testing.assert_array_equal(out[:, 20:], depth[:, 20:])  # the nearer surface keeps its depth
    np.testing.assert_array_equal(out[:, :17], depth[:, :17])  # beyond the band, the background too
    np.testing.assert_allclose(out[5, 17:20], [0.925, 0.85, 0.775], atol=1e-6)  # a ramp down from the outline
    assert skirts(depth, 0, 0.015) is depth
