"""Training the segmentation network on simulated views (:mod:`eos_pomdp.sim.randomize` shards), with resume.

Losses per image: binary cross-entropy of the foreground logit (objects on the table against table and
background), and a Huber loss of the predicted centre offsets on the object pixels with depth, each object
weighted alike (so small objects count as much as large ones). Augmentation runs on the device, per image:
a horizontal flip, a global metric scale of the scene (depth, plane and targets together: a scene twice as large
seen from twice as far looks the same), colour jitter, grey-scale, channel shuffles, colour dropout (so that the
network cannot lean on colour alone) and extra depth noise.

Training is resumable: ``train_state.eqx`` in the output folder holds the parameters, the optimiser state, the
step and the key, and is rewritten (atomically) every ``checkpoint_every`` steps and at the end; a run that finds
it continues from it. A run may instead start from trained weights (``init``: fine-tuning on new data, with a
fresh optimiser and schedule). Batches are drawn by a generator seeded with ``(seed, step)`` from the shards present, so
a fixed data folder gives the same run; a folder that is still being written (data generation streaming into
training) is re-read every ``refresh_every`` steps.
"""

from __future__ import annotations

import dataclasses
import functools
import json
import math
import time
import zipfile
from pathlib import Path

import equinox as eqx
import jax
import jax.numpy as jnp
import numpy as np
import optax

from eos_pomdp.errors import ConfigError, InputError
from eos_pomdp.perception.net.model import NetConfig, SegNet, backproject, input_features
from eos_pomdp.perception.net.weights import load_weights, save_weights

MAX_LABELS = 64  # instance ids per image the targets handle (labels are uint8, fewer than 30 in practice)
STATE_FILE = "train_state.eqx"
WEIGHTS_FILE = "segnet.safetensors"
LOG_FILE = "loss.jsonl"


@dataclasses.dataclass(frozen=True)
class TrainConfig:
    """``steps`` in total (a resumed run continues to this count), ``batch`` images a step, AdamW with a linear
    warm-up over ``warmup`` steps then cosine decay from ``lr``; ``centre_weight`` weighs the centre loss
    (``huber_delta`` metres) against the foreground loss; ``scale_range``: the global metric scale;
    ``colour_dropout``: probability that an image's colour is blanked; ``seam_weight``: the extra weight, in the
    centre loss, of an object's pixels within ``seam_px`` pixels of another object's (where touching neighbours'
    votes must part; 0 = every pixel of an object alike); ``snapshot_every``: also write the weights every so many
    steps (``segnet_step{N}.safetensors``, 0 = never), for choosing a step on development data."""

    steps: int = 20000
    batch: int = 16
    lr: float = 2e-3
    weight_decay: float = 1e-4
    warmup: int = 300
    centre_weight: float = 1.0
    huber_delta: float = 0.01
    scale_range: tuple[float, float] = (0.8, 1.8)
    colour_dropout: float = 0.15
    seam_weight: float = 0.0
    seam_px: int = 2
    seed: int = 0
    checkpoint_every: int = 500
    refresh_every: int = 200
    log_every: int = 50
    snapshot_every: int = 0

    def __post_init__(self):
        if self.steps < 1 or self.batch < 1 or self.warmup < 0 or self.snapshot_every < 0 or self.seam_px < 1:
            raise ConfigError("TrainConfig.steps, batch and seam_px must be >= 1, warmup and snapshot_every >= 0")
        if not (math.isfinite(self.seam_weight) and self.seam_weight >= 0):
            raise ConfigError(f"TrainConfig.seam_weight must be finite and >= 0, got {self.seam_weight}")
        finite = all(math.isfinite(v) for v in (self.lr, self.weight_decay, self.huber_delta, *self.scale_range))
        if not finite or self.lr <= 0 or self.huber_delta <= 0 or not 0 < self.scale_range[0] <= self.scale_range[1]:
            raise ConfigError("TrainConfig.lr, huber_delta and scale_range must be finite and positive, got "
                              f"{self.lr}, {self.huber_delta}, {self.scale_range}")


class ShardPool:
    """The training images of every complete ``*.npz`` shard in ``folder`` (re-read by :meth:`refresh`)."""

    def __init__(self, folder: str | Path):
        self.folder = Path(folder)
        if not self.folder.is_dir():
            raise InputError(f"training data folder {self.folder} does not exist")
        self.files: list[str] = []
        self.arrays: dict[str, list[np.ndarray]] = {k: [] for k in ("rgb", "depth", "label", "K", "plane")}
        self.refresh()

    def refresh(self) -> int:
        """Load shards that appeared since the last call; returns the number of images."""
        for path in sorted(self.folder.glob("*.npz")):
            if path.name.endswith(".part.npz") or path.name in self.files:
                continue
            try:
                with np.load(path) as z:
                    shard = {k: z[k] for k in self.arrays}
            except (OSError, ValueError, KeyError, zipfile.BadZipFile) as err:
                raise InputError(f"training shard {path} cannot be read as one of sim-dataset --train's shards "
                                 f"({type(err).__name__}: {err})") from None
            if len(shard["rgb"]):
                for k in self.arrays:
                    self.arrays[k].append(shard[k])
            self.files.append(path.name)
        self._index = np.concatenate([np.stack([np.full(len(a), i), np.arange(len(a))], 1)
                                      for i, a in enumerate(self.arrays["rgb"])]) if self.arrays["rgb"] else \
            np.zeros((0, 2), int)
        return len(self._index)

    def __len__(self) -> int:
        return len(self._index)

    def sample(self, rng: np.random.Generator, n: int) -> dict[str, np.ndarray]:
        if not len(self):
            raise InputError(f"no training images in {self.folder}")
        picks = self._index[rng.integers(0, len(self), n)]
        out = {k: np.stack([v[s][i] for s, i in picks]) for k, v in self.arrays.items()}
        out["depth"] = out["depth"].astype(np.float32) / 1000.0
        return out


# --- targets, augmentation, loss ------------------------------------------------------------------------------

def seam_pixels(label, px: int):
    """Whether each pixel of an object lies within ``px`` pixels (a square window) of another object's pixel."""
    lab = label.astype(jnp.int32)
    window, strides = (2 * px + 1, 2 * px + 1), (1, 1)
    high = jax.lax.reduce_window(lab, jnp.iinfo(jnp.int32).min, jax.lax.max, window, strides, "SAME")
    low = jax.lax.reduce_window(jnp.where(lab > 0, lab, jnp.iinfo(jnp.int32).max), jnp.iinfo(jnp.int32).max,
                                jax.lax.min, window, strides, "SAME")
    return (lab > 0) & ((high != lab) | (low != lab))


def centre_targets(depth, label, K, seam_weight: float = 0.0, seam_px: int = 2):
    """Per pixel, the offset (m) from its point to the centroid of its object's points with depth; and each
    pixel's weight in the centre loss (1 / pixel count of its object, 0 on background or without depth; times
    ``1 + seam_weight`` within ``seam_px`` pixels of another object)."""
    xyz = backproject(depth, K).reshape(-1, 3)
    lab = jnp.clip(label.reshape(-1).astype(jnp.int32), 0, MAX_LABELS - 1)
    valid = (depth.reshape(-1) > 0) & (lab > 0)
    counts = jax.ops.segment_sum(valid.astype(jnp.float32), lab, MAX_LABELS)
    sums = jax.ops.segment_sum(xyz * valid[:, None], lab, MAX_LABELS)
    centroids = sums / jnp.maximum(counts, 1.0)[:, None]
    offset = (centroids[lab] - xyz) * valid[:, None]
    weight = valid / jnp.maximum(counts[lab], 1.0)
    if seam_weight:
        weight = weight * (1.0 + seam_weight * seam_pixels(label, seam_px).reshape(-1))
    h, w = depth.shape
    return offset.reshape(h, w, 3), weight.reshape(h, w)


def augment(key, rgb, depth, label, K, plane, config: TrainConfig):
    """One image's augmentation (see the module docstring): returns the same five arrays."""
    ks = jax.random.split(key, 8)
    w = depth.shape[1]
    flip = jax.random.uniform(ks[0]) < 0.5
    rgb = jnp.where(flip, rgb[:, ::-1], rgb)
    depth = jnp.where(flip, depth[:, ::-1], depth)
    label = jnp.where(flip, label[:, ::-1], label)
    K = jnp.where(flip, K.at[2].set(w - 1 - K[2]), K)
    plane = jnp.where(flip, plane * jnp.array([-1.0, 1.0, 1.0, 1.0]), plane)
    s = jax.random.uniform(ks[1], minval=config.scale_range[0], maxval=config.scale_range[1])
    noise = jax.random.normal(ks[2], depth.shape) * (0.0005 + 0.002 * (depth * s) ** 2) * jax.random.uniform(ks[3])
    depth = jnp.where(depth > 0, depth * s + noise, 0.0)
    plane = plane.at[3].multiply(s)
    c = rgb.astype(jnp.float32)
    gain = jax.random.uniform(ks[4], (3,), minval=0.6, maxval=1.4) * jax.random.uniform(ks[5], minval=0.6,
                                                                                         maxval=1.4)
    c = (c - c.mean()) * jax.random.uniform(ks[6], minval=0.6, maxval=1.4) + c.mean()
    c = c * gain + jax.random.normal(ks[7], c.shape) * 4.0
    u = jax.random.uniform(jax.random.fold_in(key, 1), (3,))
    c = jnp.where(u[0] < 0.2, jnp.broadcast_to(c.mean(-1, keepdims=True), c.shape), c)
    c = jnp.where(u[1] < 0.3, c[..., jax.random.permutation(jax.random.fold_in(key, 2), 3)], c)
    c = jnp.where(u[2] < config.colour_dropout, 127.5, c)
    return jnp.clip(c, 0, 255), depth, label, K, plane


def loss_fn(model: SegNet, batch: dict, key, config: TrainConfig, net: NetConfig):
    keys = jax.random.split(key, batch["rgb"].shape[0])
    rgb, depth, label, K, plane = jax.vmap(lambda k, *a: augment(k, *a, config))(
        keys, batch["rgb"], batch["depth"], batch["label"], batch["K"], batch["plane"])
    x = jax.vmap(input_features)(rgb, depth, K, plane)
    out = jax.vmap(model)(x)
    fg_true = (label > 0).astype(jnp.float32)
    fg_loss = optax.sigmoid_binary_cross_entropy(out[:, 0], fg_true).mean()
    offset, weight = jax.vmap(lambda d, l, k: centre_targets(d, l, k, config.seam_weight, config.seam_px))(
        depth, label, K)
    pred = jnp.moveaxis(out[:, 1:4], 1, -1) * net.offset_scale
    huber = optax.huber_loss(pred, offset, delta=config.huber_delta).sum(-1) / config.huber_delta
    objects = jnp.maximum(jax.vmap(lambda l: jnp.unique(l, size=MAX_LABELS, fill_value=0).astype(bool).sum())(label),
                          1)
    centre_loss = ((huber * weight).sum((1, 2)) / objects).mean()
    total = fg_loss + config.centre_weight * centre_loss
    return total, {"loss": total, "fg": fg_loss, "centre": centre_loss}


def make_optimizer(config: TrainConfig):
    warmup = max(1, min(config.warmup, config.steps // 2))
    schedule = optax.warmup_cosine_decay_schedule(0.0, config.lr, warmup, max(config.steps, warmup + 1),
                                                  config.lr * 0.02)
    return optax.chain(optax.clip_by_global_norm(1.0), optax.adamw(schedule, weight_decay=config.weight_decay))


@functools.lru_cache(maxsize=4)
def make_train_step(config: TrainConfig, net: NetConfig):
    """The jit-compiled step (one per configuration in a process) ``(model, opt_state, batch, key) -> (model, opt_state, metrics)``."""
    optimizer = make_optimizer(config)

    @eqx.filter_jit
    def step(model, opt_state, batch, key):
        (_, metrics), grads = eqx.filter_value_and_grad(loss_fn, has_aux=True)(model, batch, key, config, net)
        updates, opt_state = optimizer.update(grads, opt_state, eqx.filter(model, eqx.is_array))
        return eqx.apply_updates(model, updates), opt_state, metrics

    return step


# --- the run --------------------------------------------------------------------------------------------------

def _initial_state(config: TrainConfig, net: NetConfig, init: str | Path | None = None):
    model = SegNet(net, jax.random.key(config.seed))
    if init is not None:
        model, init_net, _ = load_weights(init)
        if init_net != net:
            raise ConfigError(f"initial weights {init} have the architecture {init_net}, expected {net}")
    opt_state = make_optimizer(config).init(eqx.filter(model, eqx.is_array))
    return model, opt_state, jnp.zeros((), jnp.int32)


def _save_state(path: Path, state) -> None:
    tmp = path.with_name(path.name + ".part")
    eqx.tree_serialise_leaves(tmp, state)
    tmp.replace(path)


def _save_weights_at(path: Path, model, net: NetConfig, config: TrainConfig, step: int, pool: ShardPool,
                     init) -> None:
    record = {"steps": step, "images": len(pool), "shards": len(pool.files), "seed": config.seed,
              "init": None if init is None else Path(init).name,
              "train_config": json.loads(json.dumps(dataclasses.asdict(config)))}
    save_weights(path, model, net, record)


def train(data: str | Path, out: str | Path, config: TrainConfig = TrainConfig(), net: NetConfig = NetConfig(),
          *, init: str | Path | None = None, time_limit_s: float | None = None, stop_after: int | None = None,
          wait_s: float = 0.0, progress: bool = True) -> dict:
    """Train (or resume training) on the shards in ``data``; writes ``out/train_state.eqx``,
    ``out/segnet.safetensors`` and ``out/loss.jsonl``; returns a summary. ``init``: weights to start from (ignored
    when a training state to resume exists). Stops at ``config.steps`` or after
    ``time_limit_s`` seconds or ``stop_after`` steps of this call (then a later call resumes). ``wait_s``: how long to wait for a first shard in a
    folder that is still being written."""
    from tqdm import tqdm

    if time_limit_s is not None and not time_limit_s > 0:
        raise ConfigError(f"the time limit must be > 0 seconds, got {time_limit_s}")
    out = Path(out)
    state_path, log_path = out / STATE_FILE, out / LOG_FILE
    resume = state_path.is_file()
    model, opt_state, step0 = _initial_state(config, net, None if resume else init)
    if resume:
        model, opt_state, step0 = eqx.tree_deserialise_leaves(state_path, (model, opt_state, step0))
    first = int(step0)
    start = time.perf_counter()
    pool = ShardPool(data)
    while not len(pool) and time.perf_counter() - start < wait_s:
        time.sleep(2.0)
        pool.refresh()
    if not len(pool):  # before anything is written: a failed run leaves no folder behind
        raise InputError(f"no training images in {pool.folder} (shards of eos-pomdp sim-dataset --train)")
    out.mkdir(parents=True, exist_ok=True)
    step_fn = make_train_step(config, net)
    metrics, step = {}, first
    bar = tqdm(total=config.steps, initial=first, desc="train segmenter", unit="step", disable=not progress)
    with open(log_path, "a") as log:
        while step < config.steps:
            if time_limit_s is not None and time.perf_counter() - start > time_limit_s:
                break
            if stop_after is not None and step - first >= stop_after:
                break
            if step % config.refresh_every == 0:
                pool.refresh()
            rng = np.random.default_rng([config.seed, step])
            batch = {k: jnp.asarray(v) for k, v in pool.sample(rng, config.batch).items()}
            model, opt_state, metrics = step_fn(model, opt_state, batch, jax.random.key(rng.integers(2 ** 31)))
            step += 1
            bar.update(1)
            if step % config.log_every == 0 or step == config.steps:
                row = {"step": step, "images": len(pool), **{k: float(v) for k, v in metrics.items()}}
                log.write(json.dumps(row) + "\n")
                log.flush()
                bar.set_postfix(loss=f"{row['loss']:.3f}", images=len(pool))
            if step % config.checkpoint_every == 0:
                _save_state(state_path, (model, opt_state, jnp.asarray(step, jnp.int32)))
            if config.snapshot_every and step % config.snapshot_every == 0:
                _save_weights_at(out / f"segnet_step{step:06d}.safetensors", model, net, config, step, pool, init)
    bar.close()
    _save_state(state_path, (model, opt_state, jnp.asarray(step, jnp.int32)))
    _save_weights_at(out / WEIGHTS_FILE, model, net, config, step, pool, init)
    return {"out": str(out), "steps": step, "resumed_from": first, "images": len(pool),
            "seconds": round(time.perf_counter() - start, 1), **{k: float(v) for k, v in metrics.items()}}


__all__ = ["TrainConfig", "ShardPool", "train", "make_train_step", "centre_targets", "seam_pixels", "augment",
           "loss_fn"]
