"""PNGs of throughput: against batch size (``bench belief --batch … --plot PNG``, ``bench planner --actions … --plot
PNG``), log-log, where a single curve comes with the line of perfect batching (a batch of B costing what a batch of
the smallest size costs) for reference; and the speed-up against the number of workers (``bench scaling --plot
PNG``), with the line of perfect scaling.

Drawn with matplotlib's Agg canvas on a private figure (no global backend switch, no window).
"""

from __future__ import annotations

from collections.abc import Mapping
from pathlib import Path

import numpy as np
from matplotlib.backends.backend_agg import FigureCanvasAgg
from matplotlib.figure import Figure
from matplotlib.ticker import NullFormatter

from eos_pomdp.errors import InputError
from eos_pomdp.io import atomic_save_figure


def throughput_plot(path: str | Path, curves: Mapping[str, tuple], title: str = "", unit: str = "beliefs / s") -> Path:
    """Write each of ``curves`` (label -> (batch sizes, items per second)) to ``path`` (PNG, atomically), both axes
    logarithmic; one curve gets the line of perfect batching beside it. Returns the path."""
    if not curves:
        raise InputError("need at least one curve of throughput against batch size")
    fig = Figure(figsize=(5.5, 4), dpi=120)
    FigureCanvasAgg(fig)
    ax = fig.subplots()
    ticks = set()
    for label, (batches, per_second) in curves.items():
        batches, per_second = np.asarray(batches, float), np.asarray(per_second, float)
        if batches.ndim != 1 or batches.shape != per_second.shape or not len(batches):
            raise InputError(f"{label}: need one throughput per batch size, got {batches.shape} sizes and "
                             f"{per_second.shape}")
        order = np.argsort(batches)
        batches, per_second = batches[order], per_second[order]
        if len(curves) == 1:
            ax.plot(batches, per_second[0] * batches / batches[0], color="grey", lw=0.8, ls="--",
                    label="perfect batching (time per batch constant)")
        ax.plot(batches, per_second, marker="o", label=label)
        for b, v in zip(batches, per_second):
            ax.annotate(f"{v:.3g}", (b, v), textcoords="offset points", xytext=(4, -10), fontsize=7)
        ticks.update(batches.tolist())
    ax.set(xscale="log", yscale="log", xlabel="batch size B", ylabel=unit, title=title)
    ax.set_xticks(sorted(ticks), [f"{b:g}" for b in sorted(ticks)])
    ax.xaxis.set_minor_formatter(NullFormatter())
    ax.grid(alpha=0.3, which="both")
    ax.legend(fontsize=7, loc="best")
    fig.tight_layout()
    return atomic_save_figure(path, fig)


def speedup_plot(path: str | Path, workers, speedup, title: str = "", ceilings=None) -> Path:
    """Write the speed-up against the number of workers to ``path`` (PNG, atomically), with the line of perfect
    scaling (speed-up = workers / the fewest workers) and, when given, the machine's ``ceilings`` (label → the
    speed-up of as many independent processes of one kind of work, per count); each point is labelled with its
    speed-up. Returns the path."""
    workers, speedup = np.asarray(workers, float), np.asarray(speedup, float)
    if workers.ndim != 1 or workers.shape != speedup.shape or len(workers) < 2 or workers.min() < 1:
        raise InputError(f"need a speed-up for each of two or more worker counts >= 1, got {workers.shape} counts "
                         f"and {speedup.shape} speed-ups")
    order = np.argsort(workers)
    workers, speedup = workers[order], speedup[order]
    fig = Figure(figsize=(5.5, 4), dpi=120)
    FigureCanvasAgg(fig)
    ax = fig.subplots()
    ax.plot(workers, workers / workers[0], color="grey", lw=0.8, ls="--", label="perfect scaling")
    for (label, ceiling), color in zip((ceilings or {}).items(), ("tab:green", "tab:purple")):
        ax.plot(workers, np.asarray(ceiling, float)[order], color=color, marker="s", ms=3, lw=0.8, label=label)
    ax.plot(workers, speedup, marker="o", label="measured (wall time, start-up included)")
    for w, s in zip(workers, speedup):
        ax.annotate(f"{s:.1f}×", (w, s), textcoords="offset points", xytext=(4, -12), fontsize=7)
    ax.set(xlabel="workers", ylabel=f"speed-up over {workers[0]:g} worker(s)", title=title, xlim=(0, None),
           ylim=(0, None))
    ax.set_xticks(workers, [f"{w:g}" for w in workers])
    ax.grid(alpha=0.3)
    ax.legend(fontsize=7, loc="upper left")
    fig.tight_layout()
    return atomic_save_figure(path, fig)


__all__ = ["speedup_plot", "throughput_plot"]
