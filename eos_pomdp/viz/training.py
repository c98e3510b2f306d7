"""Pictures of the segmentation network's training: a grid of training views, and the loss curves."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np

from eos_pomdp.io import atomic_save_figure, atomic_write_png
from eos_pomdp.sim.preview import depth_image, overlay_labels


def training_grid(path: str | Path, seeds, config=None, columns: int = 4, scale: float = 0.5) -> Path:
    """A PNG of the first view of each scene in ``seeds``: per view, colour over depth over ground truth, each
    tile resized by ``scale``."""
    import cv2

    from eos_pomdp.sim.randomize import TrainingDataConfig, training_views

    config = config or TrainingDataConfig(views=1)
    tiles = []
    for seed in seeds:
        v = training_views(int(seed), config)[0]
        tile = np.concatenate([v.rgb, depth_image(v.depth), overlay_labels(v.rgb, v.label)], axis=0)
        tiles.append(cv2.resize(tile, None, fx=scale, fy=scale, interpolation=cv2.INTER_AREA))
    while len(tiles) % columns:
        tiles.append(np.zeros_like(tiles[0]))
    rows = [np.concatenate(tiles[i:i + columns], axis=1) for i in range(0, len(tiles), columns)]
    path = Path(path)
    atomic_write_png(path, np.concatenate(rows, axis=0))
    return path


def loss_curves(log_path: str | Path, png_path: str | Path) -> Path:
    """A PNG of the losses logged in ``loss.jsonl`` (total, foreground, centre) against the step."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    rows = [json.loads(line) for line in Path(log_path).read_text().splitlines() if line.strip()]
    steps = [r["step"] for r in rows]
    fig, ax = plt.subplots(figsize=(6, 3.5), dpi=120)
    for key, label in (("loss", "total"), ("fg", "foreground (BCE)"), ("centre", "centre votes (Huber)")):
        values = np.array([r[key] for r in rows])
        smooth = np.convolve(values, np.ones(5) / 5, mode="valid") if len(values) >= 5 else values
        ax.plot(steps[len(steps) - len(smooth):], smooth, label=label)
    ax.set_xlabel("step")
    ax.set_ylabel("loss (running mean of 5 logs)")
    ax.set_yscale("log")
    ax.grid(alpha=0.3)
    ax.legend()
    fig.tight_layout()
    atomic_save_figure(png_path, fig)
    plt.close(fig)
    return Path(png_path)


__all__ = ["training_grid", "loss_curves"]
