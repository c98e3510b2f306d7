"""Sensor noise of the simulated RGB-D camera: a pure function of the exact images and a numpy Generator."""

from __future__ import annotations

import numpy as np
from scipy import ndimage

from eos_pomdp.camera import Intrinsics, pixel_grid_points
from eos_pomdp.sim.config import NoiseConfig


def _edge_mask(depth: np.ndarray, jump: float, width: int) -> np.ndarray:
    """Pixels within ``width`` of a depth discontinuity larger than ``jump`` metres (or of missing depth)."""
    d = np.where(depth > 0, depth, np.inf)
    edge = np.zeros(depth.shape, bool)
    for axis in (0, 1):
        with np.errstate(invalid="ignore"):
            diff = np.abs(np.diff(d, axis=axis))
        big = ~(diff <= jump)  # inf - inf is nan: a missing pixel next to a valid one is an edge too
        both = np.zeros(depth.shape, bool)
        sl_a = [slice(None)] * 2
        sl_b = [slice(None)] * 2
        sl_a[axis], sl_b[axis] = slice(0, -1), slice(1, None)
        both[tuple(sl_a)] |= big
        both[tuple(sl_b)] |= big
        edge |= both
    edge &= depth > 0
    return ndimage.binary_dilation(edge, iterations=width) if width > 1 else edge


def _smooth_side_difference(p: np.ndarray, axis: int) -> np.ndarray:
    """Per pixel, the forward or backward difference of ``p`` (H×W×3) along ``axis``, whichever changes depth
    least: across a discontinuity this is the difference on the pixel's own surface."""
    d = np.diff(p, axis=axis)
    pad_first = [(0, 0)] * 3
    pad_last = [(0, 0)] * 3
    pad_first[axis], pad_last[axis] = (1, 0), (0, 1)
    backward = np.pad(d, pad_first, mode="edge")
    forward = np.pad(d, pad_last, mode="edge")
    return np.where(np.abs(forward[..., 2:3]) < np.abs(backward[..., 2:3]), forward, backward)


def _grazing_mask(depth: np.ndarray, K: Intrinsics, max_deg: float) -> np.ndarray:
    """Pixels whose surface normal (from the depth's local gradient) is more than ``max_deg`` from the view ray."""
    p = pixel_grid_points(depth, K)
    n = np.cross(_smooth_side_difference(p, 1), _smooth_side_difference(p, 0))
    cos = np.abs(np.einsum("hwc,hwc->hw", n, p)) / (np.linalg.norm(n, axis=-1) * np.linalg.norm(p, axis=-1) + 1e-12)
    return (depth > 0) & (cos < np.cos(np.radians(max_deg)))


def correlated_field(shape: tuple[int, int], sigma_px: float, rng: np.random.Generator) -> np.ndarray:
    """A zero-mean, unit-variance Gaussian random field of ``shape``: white noise smoothed by a Gaussian of
    ``sigma_px`` pixels (its autocorrelation at lag l is about exp(−l²/4σ²)), rescaled by the kernel's norm."""
    white = rng.standard_normal(shape)
    if sigma_px <= 0:
        return white
    radius = int(3.0 * sigma_px + 0.5)  # three standard deviations
    field = ndimage.gaussian_filter(white, sigma_px, mode="reflect", radius=radius)
    # the filter is separable, so the field's standard deviation is Σ k_i², k its 1-D kernel (the filtered impulse)
    k = ndimage.gaussian_filter1d(np.eye(1, 2 * radius + 1, radius)[0], sigma_px, mode="constant", radius=radius)
    return field / float((k ** 2).sum())


def flying_pixels(depth: np.ndarray, px: int, share: float, reach: float, rng: np.random.Generator) -> np.ndarray:
    """``depth`` (H×W metres, 0 = missing) with a real sensor's flying pixels: a pixel without depth within ``px``
    pixels of one with depth takes, with probability ``share``, a depth behind the nearest surface in that window
    by ``u²·reach``, ``u`` uniform: points that hang in the air beside an object's outline."""
    if px <= 0 or share <= 0:
        return depth
    near = ndimage.minimum_filter(np.where(depth > 0, depth, np.inf), size=2 * px + 1, mode="nearest")
    hit = (depth <= 0) & np.isfinite(near) & (rng.uniform(size=depth.shape) < share)
    behind = reach * rng.uniform(size=depth.shape) ** 2
    return np.where(hit, near + behind, depth).astype(depth.dtype)


def skirts(depth: np.ndarray, px: int, jump: float) -> np.ndarray:
    """``depth`` (H×W metres, 0 = missing) with a stereo matcher's skirts: the ``px`` pixels beside a surface more
    than ``jump`` metres nearer, holes included, take depths that ramp from that surface's to their own over the
    band (a hole's own is 5 cm behind it), so that an outline slopes down to what lies behind it."""
    if px <= 0:
        return depth
    d = depth.astype(np.float64)
    own = np.where(d > 0, d, np.inf)
    out, done, near = d.copy(), np.zeros(d.shape, bool), own
    for j in range(1, px + 1):
        near = ndimage.minimum_filter(near, size=3, mode="nearest")  # the nearest depth within j pixels
        ring = np.isfinite(near) & (near < own - jump) & ~done
        base = np.where(ring, near, 0.0)
        far = np.where(d > 0, d, base + 0.05)
        out = np.where(ring, base + (far - base) * j / (px + 1), out)
        done |= ring
    return out.astype(depth.dtype)


def _quantised(depth: np.ndarray, step: float) -> np.ndarray:
    """``depth`` (metres) rounded to the sensor's ``step`` (unchanged for a step of 0)."""
    return np.round(depth / step) * step if step > 0 else depth


def apply_depth_noise(depth: np.ndarray, K: Intrinsics, config: NoiseConfig, rng: np.random.Generator,
                      field_rng: np.random.Generator | None = None) -> np.ndarray:
    """A noisy copy of exact ``depth`` (H×W float32 metres, 0 = missing): drop-outs, Gaussian noise (partly
    spatially correlated, ``config.correlated_fraction``), quantisation. The sensor's last step, once every hole is
    made, is :func:`apply_outline_artefacts`.

    Drop-outs are decided on the exact depth (where a real sensor's matcher fails), then the noise is added. The
    correlated field is drawn from ``field_rng`` (default ``rng``); white noise alone draws nothing from it.
    """
    if not config.enabled:
        return depth
    z = depth.astype(np.float64)
    valid = (z >= config.min_range) & (z <= config.max_range)
    z = np.where(valid, z, 0.0)
    edge = _edge_mask(z, config.edge_jump, config.edge_width_px)
    drop = edge & (rng.uniform(size=z.shape) < config.edge_dropout)
    drop |= _grazing_mask(z, K, config.grazing_deg)
    drop |= rng.uniform(size=z.shape) < config.random_dropout
    sigma = config.sigma_base + config.sigma_quadratic * z ** 2
    unit = rng.standard_normal(z.shape)
    if config.correlated_fraction > 0:
        rho = config.correlated_fraction
        field = correlated_field(z.shape, config.correlation_angle * K.fx, rng if field_rng is None else field_rng)
        unit = np.sqrt(1.0 - rho) * unit + np.sqrt(rho) * field
    noisy = _quantised(z + sigma * unit, config.quantisation)
    return np.where(valid & ~drop & (noisy > 0), noisy, 0.0).astype(np.float32)


def apply_outline_artefacts(depth: np.ndarray, config: NoiseConfig, rng: np.random.Generator) -> np.ndarray:
    """The sensor's last step, on the finished ``depth`` with all its holes: :func:`skirts`, then
    :func:`flying_pixels` in the holes left, the new depths quantised as the rest (nothing is drawn without
    flying pixels)."""
    if not config.enabled or (config.skirt_px <= 0 and (config.flying_px <= 0 or config.flying_share <= 0)):
        return depth
    out = skirts(depth, config.skirt_px, config.edge_jump)
    out = flying_pixels(out, config.flying_px, config.flying_share, config.flying_reach, rng)
    return np.where(out == depth, depth, _quantised(out.astype(np.float64), config.quantisation)).astype(np.float32)


def apply_rgb_noise(rgb: np.ndarray, config: NoiseConfig, rng: np.random.Generator) -> np.ndarray:
    """``rgb`` (H×W×3 uint8) with Gaussian sensor noise of ``config.rgb_sigma`` grey levels."""
    if not config.enabled or config.rgb_sigma <= 0:
        return rgb
    return np.clip(rgb + config.rgb_sigma * rng.standard_normal(rgb.shape), 0, 255).round().astype(np.uint8)
