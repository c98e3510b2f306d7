"""A PNG of throughput against batch size (``bench belief --batch … --plot PNG``), log-log, with the line of
perfect batching (a batch of B costing what a batch of the smallest size costs) for reference.

Drawn with matplotlib's Agg canvas on a private figure (no global backend switch, no window).
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
from matplotlib.backends.backend_agg import FigureCanvasAgg
from matplotlib.figure import Figure
from matplotlib.ticker import NullFormatter

from eos_pomdp.errors import InputError
from eos_pomdp.io import atomic_save_figure


def throughput_plot(path: str | Path, batches, per_second, title: str = "", unit: str = "beliefs / s") -> Path:
    """Write ``per_second`` (items per second, one per batch size) against ``batches`` to ``path`` (PNG,
    atomically), both axes logarithmic; returns the path."""
    batches, per_second = np.asarray(batches, float), np.asarray(per_second, float)
    if batches.ndim != 1 or batches.shape != per_second.shape or not len(batches):
        raise InputError(f"need one throughput per batch size, got {batches.shape} sizes and {per_second.shape}")
    order = np.argsort(batches)
    batches, per_second = batches[order], per_second[order]
    fig = Figure(figsize=(5, 4), dpi=120)
    FigureCanvasAgg(fig)
    ax = fig.subplots()
    ax.plot(batches, per_second[0] * batches / batches[0], color="grey", lw=0.8, ls="--",
            label="perfect batching (time per batch constant)")
    ax.plot(batches, per_second, marker="o", label="measured")
    for b, v in zip(batches, per_second):
        ax.annotate(f"{v:.3g}", (b, v), textcoords="offset points", xytext=(4, -10), fontsize=7)
    ax.set(xscale="log", yscale="log", xlabel="batch size B", ylabel=unit, title=title)
    ax.set_xticks(batches, [f"{b:g}" for b in batches])
    ax.xaxis.set_minor_formatter(NullFormatter())
    ax.grid(alpha=0.3, which="both")
    ax.legend(fontsize=7, loc="upper left")
    fig.tight_layout()
    return atomic_save_figure(path, fig)


__all__ = ["throughput_plot"]
