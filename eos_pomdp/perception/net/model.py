"""The RGB-D segmentation network: a small UNet that, for every pixel, says whether it belongs to an object on the
table and where that object's centre is.

Inputs (:func:`input_features`, 8 channels, computed from what a calibrated robot has: ``rgb``, ``depth``, the
intrinsics and the fitted table plane): colour, camera-frame coordinates of the back-projected point (depth
centred on the image's median), the height above the table, and whether the pixel has a depth reading.

Outputs (4 channels): a foreground logit and the 3-D offset (camera frame, in units of ``offset_scale`` metres)
from the pixel's point to the centroid of the visible points of its object, as UOIS-Net-3D's centre votes. The
votes of one object gather at one point, so objects are found by clustering votes in metres
(:mod:`eos_pomdp.perception.net.cluster`), with a bandwidth that has a physical meaning.

The network is an Equinox module: a pure function of its parameters, jit-compiled by its caller.
"""

from __future__ import annotations

import dataclasses
import json

import equinox as eqx
import jax
import jax.numpy as jnp

from eos_pomdp.errors import ConfigError

IN_CHANNELS = 8
OUT_CHANNELS = 4


@dataclasses.dataclass(frozen=True)
class NetConfig:
    """Architecture: ``widths`` per level (each level halves the resolution), GroupNorm ``groups``,
    ``offset_scale`` (m): the unit of the centre-offset outputs."""

    widths: tuple[int, ...] = (16, 32, 64, 128, 192)
    groups: int = 8
    offset_scale: float = 0.1

    def __post_init__(self):
        object.__setattr__(self, "widths", tuple(int(w) for w in self.widths))
        if len(self.widths) < 2 or any(w < 1 or w % self.groups for w in self.widths):
            raise ConfigError(f"NetConfig.widths must be >= 2 levels of multiples of groups={self.groups}, "
                              f"got {self.widths}")
        if self.offset_scale <= 0:
            raise ConfigError(f"NetConfig.offset_scale must be positive, got {self.offset_scale}")

    def to_json(self) -> str:
        return json.dumps(dataclasses.asdict(self), sort_keys=True)

    @classmethod
    def from_json(cls, text: str) -> "NetConfig":
        return cls(**json.loads(text))


class _Block(eqx.Module):
    conv1: eqx.nn.Conv2d
    norm1: eqx.nn.GroupNorm
    conv2: eqx.nn.Conv2d
    norm2: eqx.nn.GroupNorm

    def __init__(self, c_in: int, c_out: int, groups: int, key):
        k1, k2 = jax.random.split(key)
        self.conv1 = eqx.nn.Conv2d(c_in, c_out, 3, padding=1, key=k1)
        self.norm1 = eqx.nn.GroupNorm(groups, c_out)
        self.conv2 = eqx.nn.Conv2d(c_out, c_out, 3, padding=1, key=k2)
        self.norm2 = eqx.nn.GroupNorm(groups, c_out)

    def __call__(self, x):
        x = jax.nn.relu(self.norm1(self.conv1(x)))
        return jax.nn.relu(self.norm2(self.conv2(x)))


class SegNet(eqx.Module):
    """``SegNet(config, key)(x)``: x IN_CHANNELS×H×W -> OUT_CHANNELS×H×W (one image; vmap for a batch)."""

    down: list
    up: list
    head: eqx.nn.Conv2d

    def __init__(self, config: NetConfig, key):
        w, g = config.widths, config.groups
        keys = jax.random.split(key, 2 * len(w))
        self.down = [_Block(IN_CHANNELS if i == 0 else w[i - 1], w[i], g, keys[i]) for i in range(len(w))]
        self.up = [_Block(w[i + 1] + w[i], w[i], g, keys[len(w) + i]) for i in reversed(range(len(w) - 1))]
        self.head = eqx.nn.Conv2d(w[0], OUT_CHANNELS, 1, key=keys[-1])

    def __call__(self, x):
        skips = []
        for i, block in enumerate(self.down):
            if i:
                x = _pool(x)
            x = block(x)
            skips.append(x)
        for block, skip in zip(self.up, reversed(skips[:-1])):
            x = jax.image.resize(x, (x.shape[0], *skip.shape[1:]), "bilinear")
            x = block(jnp.concatenate([x, skip], axis=0))
        return self.head(x)


def _pool(x):
    c, h, w = x.shape
    x = x[:, : h - h % 2, : w - w % 2]
    return x.reshape(c, h // 2, 2, w // 2, 2).max(axis=(2, 4))


def backproject(depth, K):
    """depth H×W (m) and K (4,) = (fx, fy, cx, cy) -> H×W×3 camera-frame points (0 where depth is 0)."""
    h, w = depth.shape
    v, u = jnp.mgrid[0:h, 0:w]
    fx, fy, cx, cy = K[0], K[1], K[2], K[3]
    return jnp.stack([(u - cx) / fx * depth, (v - cy) / fy * depth, depth], axis=-1)


def input_features(rgb, depth, K, plane):
    """The network's input, IN_CHANNELS×H×W float32, from ``rgb`` H×W×3 (0..255), ``depth`` H×W metres
    (0 = missing), ``K`` (4,) and the table ``plane`` (4,) ``n·p + d = 0`` with n towards the camera."""
    valid = depth > 0
    xyz = backproject(depth, K)
    z_ref = jnp.nanmedian(jnp.where(valid, depth, jnp.nan))
    z_ref = jnp.where(jnp.isfinite(z_ref), z_ref, 0.0)
    rel = xyz - jnp.array([0.0, 0.0, 1.0]) * z_ref
    height = jnp.clip(xyz @ plane[:3] + plane[3], -0.1, 0.5)
    geo = jnp.concatenate([rel * 4.0, height[..., None] * 5.0], axis=-1) * valid[..., None]
    colour = rgb.astype(jnp.float32) / 127.5 - 1.0
    x = jnp.concatenate([colour, geo, valid[..., None].astype(jnp.float32)], axis=-1)
    return jnp.moveaxis(x, -1, 0)


__all__ = ["NetConfig", "SegNet", "IN_CHANNELS", "OUT_CHANNELS", "backproject", "input_features"]
