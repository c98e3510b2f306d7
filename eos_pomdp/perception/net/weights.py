"""Network weights on disk: one safetensors file (read with numpy only: no torch) whose metadata holds the format
version, the architecture (:class:`~eos_pomdp.perception.net.model.NetConfig` as JSON), the training record and a
SHA-256 checksum of the tensors, verified at load.

A missing, truncated or mismatched file raises :class:`~eos_pomdp.errors.CheckpointError` naming the path and
what is wrong.
"""

from __future__ import annotations

import hashlib
import json
from importlib import resources
from pathlib import Path

import equinox as eqx
import jax
import numpy as np

from eos_pomdp.errors import CheckpointError, ConfigError
from eos_pomdp.perception.net.model import NetConfig, SegNet

FORMAT = "eos_pomdp.segnet"
FORMAT_VERSION = "1"


def default_weights_path() -> Path:
    """The weights shipped inside the package."""
    return Path(str(resources.files("eos_pomdp.perception.net") / "weights" / "segnet.safetensors"))


def _is_tensor(x) -> bool:
    return eqx.is_array(x) or isinstance(x, jax.ShapeDtypeStruct)


def _named_leaves(model: SegNet) -> list[tuple[str, object]]:
    """The model's tensors (arrays, or the shapes of an abstract model) with their tree paths as names."""
    leaves = jax.tree_util.tree_flatten_with_path(eqx.filter(model, _is_tensor))[0]
    return [(jax.tree_util.keystr(path), leaf) for path, leaf in leaves]


def _checksum(tensors: dict[str, np.ndarray]) -> str:
    h = hashlib.sha256()
    for name in sorted(tensors):
        a = np.ascontiguousarray(tensors[name])
        h.update(name.encode())
        h.update(str(a.dtype).encode() + str(a.shape).encode())
        h.update(a.tobytes())
    return h.hexdigest()


def save_weights(path: str | Path, model: SegNet, config: NetConfig, record: dict | None = None,
                 dtype=np.float16) -> Path:
    """Write ``model`` to ``path`` (tensors as ``dtype``), atomically (a temporary file renamed)."""
    from safetensors.numpy import save_file

    tensors = {name: np.asarray(leaf, dtype=dtype) for name, leaf in _named_leaves(model)}
    meta = {"format": FORMAT, "format_version": FORMAT_VERSION, "config": config.to_json(),
            "record": json.dumps(record or {}, sort_keys=True), "sha256": _checksum(tensors)}
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = path.with_name(path.name + ".part")
    save_file(tensors, str(tmp), metadata=meta)
    tmp.chmod(0o644)
    tmp.replace(path)
    return path


def _read(path: Path, tensors: bool) -> tuple[dict, dict[str, np.ndarray]]:
    """``(metadata, tensors)`` of the safetensors file at ``path`` (``tensors``: False reads the header only)."""
    from safetensors import SafetensorError
    from safetensors.numpy import load_file, safe_open

    if not path.is_file():
        raise CheckpointError(f"segmentation network weights not found at {path}")
    try:
        with safe_open(str(path), framework="numpy") as f:
            meta = f.metadata() or {}
        return meta, load_file(str(path)) if tensors else {}
    except (SafetensorError, OSError, ValueError) as e:
        raise CheckpointError(f"{path} is not a readable safetensors file (truncated or corrupt?): {e}") from None


def weights_checksum(path: str | Path | None = None) -> str:
    """The SHA-256 of the tensors recorded in the weights file at ``path`` (default: the shipped weights), read from
    its metadata (``load_weights`` verifies it against the tensors)."""
    return _read(Path(path) if path is not None else default_weights_path(), tensors=False)[0].get("sha256", "")


def load_weights(path: str | Path | None = None) -> tuple[SegNet, NetConfig, dict]:
    """``(model, config, record)`` from ``path`` (default: the shipped weights), float32 on the default device."""
    path = Path(path) if path is not None else default_weights_path()
    meta, tensors = _read(path, tensors=True)
    if meta.get("format") != FORMAT or meta.get("format_version") != FORMAT_VERSION:
        raise CheckpointError(f"{path} holds format {meta.get('format')!r} version {meta.get('format_version')!r};"
                              f" expected {FORMAT!r} version {FORMAT_VERSION!r}")
    if _checksum(tensors) != meta.get("sha256"):
        raise CheckpointError(f"{path}: the tensors do not match the checksum in the file (corrupt file)")
    try:
        config = NetConfig.from_json(meta["config"])
    except (KeyError, TypeError, ValueError) as e:
        raise CheckpointError(f"{path}: unreadable network configuration: {e}") from None
    # the architecture's shapes without running its random initialisation (eager initialisation compiles an XLA
    # computation per tensor shape: seconds in every fresh process)
    skeleton = eqx.filter_eval_shape(SegNet, config, jax.random.key(0))
    names = _named_leaves(skeleton)
    if sorted(n for n, _ in names) != sorted(tensors):
        raise CheckpointError(f"{path}: its tensors do not match the architecture {config} "
                              f"({len(tensors)} tensors, expected {len(names)})")
    values = []
    for name, leaf in names:
        if tensors[name].shape != leaf.shape:
            raise CheckpointError(f"{path}: tensor {name} has shape {tensors[name].shape}, expected {leaf.shape}")
        if not np.isfinite(tensors[name]).all():
            raise CheckpointError(f"{path}: tensor {name} holds NaN or inf (a training run that diverged)")
        values.append(jax.numpy.asarray(tensors[name], dtype=np.float32))
    params, static = eqx.partition(skeleton, _is_tensor)
    treedef = jax.tree_util.tree_structure(params)
    model = eqx.combine(jax.tree_util.tree_unflatten(treedef, values), static)
    return model, config, json.loads(meta.get("record", "{}"))


def blend_weights(start: str | Path | None, end: str | Path, alpha: float, out: str | Path) -> Path:
    """Write to ``out`` the weights ``(1 - alpha)·start + alpha·end`` of two networks of one architecture
    (``start``: ``None`` for the shipped weights): a fine-tuning blended with its start in weight space, which keeps
    what the start did well (WiSE-FT, Wortsman et al. 2022). The record names both ends by their records and
    checksums."""
    if not 0.0 <= alpha <= 1.0:
        raise ConfigError(f"blend: alpha must lie in [0, 1], got {alpha}")
    a, config, record_a = load_weights(start)
    b, config_b, record_b = load_weights(end)
    if config_b != config:
        raise CheckpointError(f"blend: {end} is a network of another architecture ({config_b} against {config})")
    pa, static = eqx.partition(a, _is_tensor)
    pb, _ = eqx.partition(b, _is_tensor)
    mix = jax.tree_util.tree_map(lambda x, y: (1 - alpha) * x + alpha * y, pa, pb)
    ends = {"start": {"record": record_a, "sha256": weights_checksum(start)},
            "end": {"record": record_b, "sha256": weights_checksum(end)}}
    return save_weights(out, eqx.combine(mix, static), config, {"blend": {"alpha": alpha, **ends}})


__all__ = ["save_weights", "load_weights", "weights_checksum", "default_weights_path", "blend_weights", "FORMAT",
           "FORMAT_VERSION"]
