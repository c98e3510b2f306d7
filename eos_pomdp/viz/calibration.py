"""A reliability diagram PNG of the region posteriors (:mod:`eos_pomdp.eval.calibration`): per method, each bin's
fraction of hits against its mean probability, the diagonal of perfect calibration, and the pairs per bin below.

Drawn with matplotlib's Agg canvas on a private figure (no global backend switch, no window).
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
from matplotlib.backends.backend_agg import FigureCanvasAgg
from matplotlib.figure import Figure

from eos_pomdp.errors import InputError
from eos_pomdp.eval.calibration import Reliability
from eos_pomdp.io import atomic_save_figure


def reliability_diagram(path: str | Path, diagrams: dict[str, Reliability], title: str = "") -> Path:
    """Write the reliability diagram of every method in ``diagrams`` (name → :class:`Reliability`, all with the
    same bins) to ``path`` (PNG, atomically); returns the path."""
    if not diagrams:
        raise InputError("no reliability diagram to draw: no method has calibration pairs")
    fig = Figure(figsize=(5, 5.5), dpi=120)
    FigureCanvasAgg(fig)
    top, bottom = fig.subplots(2, 1, sharex=True, gridspec_kw={"height_ratios": [3, 1]})
    top.plot([0, 1], [0, 1], color="grey", lw=0.8, ls="--", label="perfectly calibrated")
    edges = next(iter(diagrams.values())).edges
    centres, width = (edges[:-1] + edges[1:]) / 2, np.diff(edges)
    shift = width / (len(diagrams) + 1)
    for i, (name, rel) in enumerate(diagrams.items()):
        full = rel.count > 0
        top.plot(rel.confidence[full], rel.accuracy[full], marker="o", label=f"{name} (ECE {rel.ece:.3f})")
        bottom.bar(edges[:-1] + (i + 0.5) * shift, rel.count, width=shift, align="edge", label=name)
    top.set(xlim=(0, 1), ylim=(0, 1), ylabel="fraction closest to the ground truth", title=title)
    top.grid(alpha=0.3)
    top.legend(fontsize=7, loc="upper left")
    bottom.set(xlabel="probability of the region's most likely hypothesis", ylabel="pairs")
    bottom.set_xticks(centres, minor=True)
    bottom.grid(alpha=0.3)
    fig.tight_layout()
    return atomic_save_figure(path, fig)


__all__ = ["reliability_diagram"]
