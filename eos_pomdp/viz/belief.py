"""A PNG panel of a :class:`~eos_pomdp.belief.FactoredBelief`: the confident objects, the most likely segmentation,
and one row per uncertain region showing each hypothesis's objects annotated with S(h), its weight and |h|.

Drawn with matplotlib's Agg canvas on a private figure (no global backend switch, no window).
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
from matplotlib.backends.backend_agg import FigureCanvasAgg
from matplotlib.figure import Figure

import eos_pomdp.belief as B
from eos_pomdp.errors import InputError
from eos_pomdp.io import atomic_save_figure

# Object i gets colour i of a fixed 20-colour cycle, so a shared object keeps its colour across hypotheses.
_PALETTE = np.array([
    (31, 119, 180), (255, 127, 14), (44, 160, 44), (214, 39, 40), (148, 103, 189), (140, 86, 75), (227, 119, 194),
    (127, 127, 127), (188, 189, 34), (23, 190, 207), (174, 199, 232), (255, 187, 120), (152, 223, 138),
    (255, 152, 150), (197, 176, 213), (196, 156, 148), (247, 182, 210), (199, 199, 199), (219, 219, 141),
    (158, 218, 229)], np.float32)


def _overlay(base: np.ndarray, masks: np.ndarray, indices, alpha: float = 0.55) -> np.ndarray:
    out = base.astype(np.float32).copy()
    for i in indices:
        m = masks[i]
        out[m] = (1 - alpha) * out[m] + alpha * _PALETTE[i % len(_PALETTE)]
    return out.astype(np.uint8)


def _crop(area: np.ndarray, margin: int = 8) -> tuple[slice, slice]:
    ys, xs = np.nonzero(area)
    if not len(ys):
        return slice(None), slice(None)
    h, w = area.shape
    return (slice(max(ys.min() - margin, 0), min(ys.max() + margin + 1, h)),
            slice(max(xs.min() - margin, 0), min(xs.max() + margin + 1, w)))


def render_belief(belief: B.FactoredBelief, rgb: np.ndarray | None = None, path: str | Path | None = None, *,
                  max_hypotheses: int | None = None, dpi: int = 100) -> np.ndarray:
    """Render the belief as an RGB image (uint8, rows × cols of panels) and, given ``path``, save it as PNG.

    ``rgb``: H×W×3 uint8 background (default grey). Top row: the confident objects and the most likely
    segmentation. Then one row per valid region, cropped to its area (outlined), one panel per hypothesis
    (at most ``max_hypotheses``), titled with S(h), the weight w and |h|; the most likely hypothesis is marked ★.
    """
    masks = np.asarray(belief.masks)
    H, W = masks.shape[1:]
    if rgb is None:
        rgb = np.full((H, W, 3), 160, np.uint8)
    rgb = np.asarray(rgb)
    if rgb.shape != (H, W, 3) or rgb.dtype != np.uint8:
        raise InputError(f"rgb must be {H}×{W}×3 uint8 like the belief's masks, got {rgb.shape} {rgb.dtype}")
    S, kappa = np.asarray(B.hypothesis_scores(belief)), np.asarray(B.region_uncertainty(belief))
    world = B.most_likely_world(belief)
    choice, active = np.asarray(world.choice), np.asarray(world.active)
    weights = np.exp(np.asarray(belief.log_weight))
    whole = np.asarray(belief.wholeness)
    regions = [int(r) for r in np.flatnonzero(np.asarray(belief.region_valid))]
    hyps = {r: belief.region_hypotheses(r)[:max_hypotheses] for r in regions}
    cols = max([2] + [len(h) for h in hyps.values()])
    rows = 1 + len(regions)
    panel = 2.6
    fig = Figure(figsize=(cols * panel, rows * panel * max(H / W, 0.5)), dpi=dpi)
    FigureCanvasAgg(fig)
    axes = fig.subplots(rows, cols, squeeze=False)
    for ax in axes.ravel():
        ax.set_axis_off()

    confident = np.flatnonzero(np.asarray(belief.confident) & np.asarray(belief.object_valid))
    axes[0, 0].imshow(_overlay(rgb, masks, confident))
    axes[0, 0].set_title(f"confident C⁺: {len(confident)} objects", fontsize=8)
    axes[0, 1].imshow(_overlay(rgb, masks, np.flatnonzero(active)))
    axes[0, 1].set_title(f"most likely ({belief.config.selection}): {int(active.sum())} objects", fontsize=8)

    for row, r in enumerate(regions, start=1):
        area = np.asarray(belief.region_area[r])
        ys, xs = _crop(area)
        for j, objs in enumerate(hyps[r]):
            ax = axes[row, j]
            ax.imshow(_overlay(rgb, masks, objs)[ys, xs])
            ax.contour(area[ys, xs], levels=[0.5], colors="white", linewidths=0.6)
            star = "★ " if j == choice[r] else ""
            parts = ",".join(f"{whole[i]:.2f}" for i in objs)
            ax.set_title(f"{star}r{r} h{j}: S={S[r, j]:+.2f} w={weights[r, j]:.2f} |h|={len(objs)}\ns=[{parts}]",
                         fontsize=7, color="darkgreen" if star else "black")
        axes[row, 0].text(-0.04, 0.5, f"region {r}\nκ={kappa[r]}", transform=axes[row, 0].transAxes,
                          ha="right", va="center", fontsize=8)
    fig.tight_layout()
    fig.canvas.draw()
    image = np.asarray(fig.canvas.buffer_rgba())[..., :3].copy()
    if path is not None:
        atomic_save_figure(path, fig)
    return image


__all__ = ["render_belief"]
