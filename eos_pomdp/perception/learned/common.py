"""What the learned backends share: optional imports with a clear error, device choice, checkpoint reading, and the
promptable-segmenter adapter over a SAM-family predictor / automatic mask generator pair.

Nothing here imports ``torch`` at module import time; :func:`require` does, inside the factories, so
``import eos_pomdp`` stays light and a missing package raises :class:`BackendUnavailableError` naming the extra.
Nothing is fetched from the network: checkpoints come from local paths only.
"""

from __future__ import annotations

import dataclasses
import importlib
from pathlib import Path

import numpy as np

from eos_pomdp.camera import validate_rgbd
from eos_pomdp.errors import BackendUnavailableError, CheckpointError, ConfigError
from eos_pomdp.perception.base import image_key
from eos_pomdp.perception.masks import iou_matrix
from eos_pomdp.perception.table import TableConfig, TablePlane, foreground_mask

INSTALL_HINT = "pip install 'eos_pomdp[learned]'"


def require(module: str, backend: str):
    """Import ``module`` for ``backend`` or raise :class:`BackendUnavailableError` saying what to install."""
    try:
        return importlib.import_module(module)
    except ImportError as exc:
        raise BackendUnavailableError(
            f"the {backend!r} backend needs the Python package {module.split('.')[0]!r} ({exc}); "
            f"install the learned extra: {INSTALL_HINT}"
        ) from exc


def choose_device(device: str = "auto") -> str:
    """``"auto"``: CUDA when torch sees a GPU, else CPU; otherwise the torch device string as given."""
    torch = require("torch", "learned")
    if device == "auto":
        return "cuda" if torch.cuda.is_available() else "cpu"
    if device.startswith("cuda") and not torch.cuda.is_available():
        raise ConfigError(f"device {device!r} asked for but torch sees no CUDA GPU; pass device='cpu' or 'auto'")
    try:
        torch.device(device)
    except RuntimeError as exc:
        raise ConfigError(f"unknown torch device {device!r}: {exc}") from exc
    return device


def check_file(path, what: str, flag: str) -> Path:
    """``path`` as a :class:`Path` if it is an existing file, else :class:`CheckpointError` naming ``flag``."""
    if path is None or str(path) == "":
        raise CheckpointError(f"the {what} is required: pass {flag} PATH (weights are never downloaded)")
    p = Path(path).expanduser()
    if not p.is_file():
        raise CheckpointError(f"{what} {str(p)!r} does not exist or is not a file (pass {flag} PATH)")
    return p


def load_state_dict(path: Path) -> dict:
    """The tensors of a ``torch.save``'d checkpoint: a plain state dict, or one stored under ``"model"`` (SAM 2)."""
    torch = require("torch", "learned")
    try:
        obj = torch.load(path, map_location="cpu", weights_only=True)
    except Exception as exc:  # pickle, zip and torch errors all mean "not a readable checkpoint"
        raise CheckpointError(f"cannot read checkpoint {str(path)!r} as a torch state dict: {exc}") from exc
    if isinstance(obj, dict) and isinstance(obj.get("model"), dict):
        obj = obj["model"]
    if not isinstance(obj, dict) or not obj:
        raise CheckpointError(f"checkpoint {str(path)!r} holds no state dict")
    return obj


def load_weights(model, state: dict, path: Path, config_name: str):
    """Load ``state`` into ``model`` strictly; a mismatch is a :class:`CheckpointError` that names the config."""
    own = model.state_dict()
    missing = sorted(set(own) - set(state))
    unexpected = sorted(set(state) - set(own))
    shape = sorted(k for k in set(own) & set(state) if tuple(own[k].shape) != tuple(state[k].shape))
    if missing or unexpected or shape:
        def few(keys):
            return ", ".join(keys[:3]) + (" ..." if len(keys) > 3 else "")
        raise CheckpointError(
            f"checkpoint {str(path)!r} does not match the model config {config_name!r}: "
            f"{len(missing)} missing keys ({few(missing)}), {len(unexpected)} unexpected ({few(unexpected)}), "
            f"{len(shape)} of another shape ({few(shape)}); pass the config the checkpoint was trained with"
        )
    model.load_state_dict(state, strict=True)
    return model.eval()


@dataclasses.dataclass(frozen=True)
class GeneratorConfig:
    """Automatic-mask-generator settings (the arguments of SAM's ``SamAutomaticMaskGenerator``, same defaults).

    ``points_per_side``: the prompt grid; ``points_per_batch``: prompts per decoder pass (memory, not results);
    ``pred_iou_thresh`` / ``stability_score_thresh``: masks whose predicted IoU / stability score (both in [0, 1])
    lie below are dropped; ``box_nms_thresh``: box NMS of the generator; ``min_mask_region_area``: holes and islands
    smaller than this many pixels are removed (0: off). ``crop_n_layers``: SAM's multi-crop levels (0: whole image).
    """

    points_per_side: int = 32
    points_per_batch: int = 64
    pred_iou_thresh: float = 0.88
    stability_score_thresh: float = 0.95
    box_nms_thresh: float = 0.7
    min_mask_region_area: int = 0
    crop_n_layers: int = 0

    def __post_init__(self):
        if self.points_per_side < 1 or self.points_per_batch < 1:
            raise ConfigError("GeneratorConfig.points_per_side and points_per_batch must be >= 1")
        for name in ("pred_iou_thresh", "stability_score_thresh", "box_nms_thresh"):
            if not 0 <= getattr(self, name) <= 1:
                raise ConfigError(f"GeneratorConfig.{name} must lie in [0, 1], got {getattr(self, name)}")
        if self.min_mask_region_area < 0 or self.crop_n_layers < 0:
            raise ConfigError("GeneratorConfig.min_mask_region_area and crop_n_layers must be >= 0")

    def kwargs(self) -> dict:
        return dataclasses.asdict(self)


@dataclasses.dataclass(frozen=True)
class PromptConfig:
    """How point answers are post-processed, for every SAM-family adapter.

    ``max_background_fraction``: when ``set_image`` is given the table plane, answers with more than this share of
    their pixels off the foreground (the table, the room) are dropped, so a prompt on the table gets k = 0 as the
    interface asks. ``duplicate_iou``: of two answers to one prompt overlapping more than this, the better scored
    one is kept (SAM's three outputs often coincide). ``table``: the foreground height band above the plane.
    """

    max_background_fraction: float = 0.5
    duplicate_iou: float = 0.95
    table: TableConfig = TableConfig()

    def __post_init__(self):
        for name in ("max_background_fraction", "duplicate_iou"):
            if not 0 < getattr(self, name) <= 1:
                raise ConfigError(f"PromptConfig.{name} must lie in (0, 1], got {getattr(self, name)}")


def on_foreground(masks: np.ndarray, foreground: np.ndarray | None, max_background_fraction: float) -> np.ndarray:
    """(M,) bool: masks (M×H×W) with at most ``max_background_fraction`` of their pixels off ``foreground``
    (all True when ``foreground`` is None); empty masks are never kept."""
    area = masks.reshape(len(masks), -1).sum(1)
    if foreground is None:
        return area > 0
    off = (masks & ~foreground[None]).reshape(len(masks), -1).sum(1)
    return (area > 0) & (off <= max_background_fraction * area)


class SamFamilySegmenter:
    """A :class:`~eos_pomdp.perception.base.PromptableSegmenter` over a SAM-style ``predictor`` (``set_image(rgb)``,
    ``predict(point_coords, point_labels, box, multimask_output)``) and automatic ``generator``
    (``generate(rgb) -> [{"segmentation", "predicted_iou", "stability_score"}]``). Subclasses build the two from a
    checkpoint. The image embedding is computed once per distinct image (cached by content). Not thread-safe."""

    name = "sam-family"

    def __init__(self, predictor, generator, prompt: PromptConfig, device: str):
        self._predictor = predictor
        self._generator = generator
        self.prompt = prompt
        self.device = device
        self._key = None
        self._rgb = None
        self._foreground = None

    @property
    def _torch(self):
        return require("torch", self.name)

    def set_image(self, rgb, depth, K, *, table: TablePlane | None = None) -> None:
        """Embed ``rgb`` (H×W×3 uint8; ``depth`` H×W metres and ``K`` are validated and, with ``table``, give the
        foreground used to drop background answers)."""
        rgb, depth, K = validate_rgbd(rgb, depth, K)
        key = image_key(rgb, depth, K)
        foreground = None if table is None else foreground_mask(depth, K, table, self.prompt.table)
        if key == self._key:
            self._foreground = foreground if foreground is not None else self._foreground
            return
        with self._torch.inference_mode():
            self._predictor.set_image(np.ascontiguousarray(rgb))
        self._key, self._rgb, self._foreground = key, rgb, foreground

    def _require_image(self):
        if self._rgb is None:
            raise ConfigError("call set_image before prompting the segmenter")

    def _predict(self, **prompt) -> tuple[np.ndarray, np.ndarray]:
        with self._torch.inference_mode():
            masks, scores, _ = self._predictor.predict(**prompt)
        return np.asarray(masks) > 0.5, np.clip(np.asarray(scores, np.float64), 0.0, 1.0)

    def predict_point(self, xy) -> tuple[np.ndarray, np.ndarray]:
        """Up to three masks containing pixel ``xy`` = (x, y): k×H×W bool, smallest first (SAM's granularities,
        sorted by area, near-duplicates and background answers dropped), and their predicted IoUs (k,) in [0, 1]."""
        self._require_image()
        H, W = self._rgb.shape[:2]
        x, y = float(xy[0]), float(xy[1])
        masks, scores = self._predict(point_coords=np.array([[x, y]], np.float32), point_labels=np.array([1]),
                                      multimask_output=True)
        keep = on_foreground(masks, self._foreground, self.prompt.max_background_fraction)
        masks, scores = masks[keep], scores[keep]
        if not len(masks):
            return np.zeros((0, H, W), bool), np.zeros(0)
        best_first = np.argsort(-scores, kind="stable")
        chosen: list[int] = []
        iou = iou_matrix(masks, masks)
        for i in best_first:
            if all(iou[i, j] <= self.prompt.duplicate_iou for j in chosen):
                chosen.append(int(i))
        order = sorted(chosen, key=lambda i: (int(masks[i].sum()), i))
        return masks[order], scores[order]

    def predict_box(self, box) -> tuple[np.ndarray, float]:
        """The single best mask (H×W bool) for an ``xyxy`` pixel box and its predicted IoU in [0, 1]."""
        self._require_image()
        masks, scores = self._predict(point_coords=None, point_labels=None,
                                      box=np.asarray(box, np.float32).reshape(4), multimask_output=False)
        return masks[0], float(scores[0])

    def generate(self) -> tuple[np.ndarray, np.ndarray]:
        """The automatic generator's masks (M×H×W bool) and predicted IoUs (M,) in [0, 1], best first; background
        masks dropped as in :meth:`predict_point`. Ties keep the generator's order."""
        self._require_image()
        H, W = self._rgb.shape[:2]
        with self._torch.inference_mode():
            records = self._generator.generate(np.ascontiguousarray(self._rgb))
        if not records:
            return np.zeros((0, H, W), bool), np.zeros(0)
        masks = np.stack([np.asarray(r["segmentation"], bool) for r in records])
        scores = np.clip(np.array([float(r["predicted_iou"]) for r in records]), 0.0, 1.0)
        keep = on_foreground(masks, self._foreground, self.prompt.max_background_fraction)
        masks, scores = masks[keep], scores[keep]
        order = np.argsort(-scores, kind="stable")
        return masks[order], scores[order]


def with_options(cls, config, options: dict):
    """``config`` (default ``cls()``) with ``options`` applied to it or to its ``generator`` / ``prompt``."""
    config = cls() if config is None else config
    sub = {"generator": {}, "prompt": {}, "top": {}}
    for key, value in options.items():
        for part in ("generator", "prompt"):
            if key in {f.name for f in dataclasses.fields(getattr(config, part))}:
                sub[part][key] = value
                break
        else:
            if key not in {f.name for f in dataclasses.fields(config)}:
                raise ConfigError(f"unknown option {key!r} for {cls.__name__}")
            sub["top"][key] = value
    return dataclasses.replace(
        config, generator=dataclasses.replace(config.generator, **sub["generator"]),
        prompt=dataclasses.replace(config.prompt, **sub["prompt"]), **sub["top"],
    )


__all__ = ["GeneratorConfig", "PromptConfig", "SamFamilySegmenter", "check_file", "choose_device", "load_state_dict",
           "load_weights", "on_foreground", "require", "with_options", "INSTALL_HINT"]
