"""``make demo`` / ``eos-pomdp demo``: one simulated ambiguous scene, UncOS, then EOS pushes, with pictures.

Writes to ``out_dir``: ``step_K.png`` per step (image with the chosen push as an arrow, confident masks, each
uncertain region's hypotheses and weights, the most likely segmentation against ground truth), ``belief_K.png``
(regions, hypotheses and their scores), ``final.png`` (most likely segmentation against ground truth with F and
F_n per step), ``f_n.png`` (F_n over steps) and ``summary.json``. The simulator stands in for the robot: the loop
reads only rgb, depth and intrinsics, and pushes in the camera frame; ground truth is used only for the scores.
"""

from __future__ import annotations

import time
from pathlib import Path

import jax
import numpy as np
from tqdm import tqdm

from eos_pomdp.bench.embodied import ambiguous_scenes
from eos_pomdp.errors import EmptySceneError
from eos_pomdp.eval.metrics import segmentation_metrics
from eos_pomdp.io import atomic_save_figure, atomic_write_json, atomic_write_png
from eos_pomdp.jax_cache import enable_compilation_cache
from eos_pomdp.loop import EOS
from eos_pomdp.sim import CameraConfig, NoiseConfig, TabletopSim
from eos_pomdp.viz.belief import render_belief
from eos_pomdp.viz.embodied import step_panel
from eos_pomdp.viz.segmentation import overlay_masks


def _masks(label: np.ndarray) -> list[np.ndarray]:
    return [label == i for i in np.unique(label) if i != 0]


def _final_panel(rgb: np.ndarray, pred: np.ndarray, gt: np.ndarray, scores: list[dict]) -> np.ndarray:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, axes = plt.subplots(1, 2, figsize=(10, 4), dpi=100)
    for ax, label, title in ((axes[0], pred, "most likely after the last push"), (axes[1], gt, "ground truth")):
        ax.imshow(overlay_masks(rgb, _masks(label)))
        ax.set_title(title)
        ax.axis("off")
    rows = "   ".join(f"step {t}: F={s['F']:.1f} F_n={s['F_n']:.1f}" for t, s in enumerate(scores))
    fig.suptitle(rows, fontsize=9)
    fig.tight_layout()
    fig.canvas.draw()
    img = np.asarray(fig.canvas.buffer_rgba())[..., :3].copy()
    plt.close(fig)
    return img


def _f_n_plot(path: Path, scores: list[dict]) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, ax = plt.subplots(figsize=(4, 3), dpi=100)
    steps = np.arange(len(scores))
    ax.plot(steps, [s["F_n"] for s in scores], "o-", label="F_n")
    ax.plot(steps, [s["F"] for s in scores], "s--", label="F")
    ax.set_xlabel("pushes")
    ax.set_ylabel("score (%)")
    ax.set_xticks(steps)
    ax.set_ylim(0, 100)
    ax.grid(alpha=0.3)
    ax.legend()
    fig.tight_layout()
    atomic_save_figure(path, fig)
    plt.close(fig)


def run_demo(out_dir: str | Path = "out/demo", *, seed: int = 0, steps: int = 3, width: int = 640,
             height: int = 480, progress: bool = True) -> dict:
    """Run the demo and return its summary (also written to ``out_dir/summary.json``). ``seed`` picks the scene
    (the first ambiguous one from generator seed ``seed``) and seeds UncOS and the planner."""
    enable_compilation_cache()
    out = Path(out_dir)
    camera = CameraConfig(width=width, height=height)
    (index, spec), = ambiguous_scenes(1, seed, camera=camera)
    t_start = time.perf_counter()
    scores, pushes, seconds = [], [], []
    bar = tqdm(total=steps + 1, desc="demo", unit="step", disable=not progress)
    with TabletopSim(spec, camera=camera, noise=NoiseConfig(), seed=seed) as sim:
        obs = sim.observe()
        eos = EOS(seed=seed)
        eos.observe(obs.rgb, obs.depth, obs.K)
        key = jax.random.key(seed)
        for t in range(steps + 1):
            pred = eos.most_likely()
            m = segmentation_metrics(pred, obs.label)
            scores.append({"F": 100 * m.F, "F_n": 100 * m.F_n, "objects_predicted": m.num_pred,
                           "objects_true": m.num_gt})
            push, t0 = None, time.perf_counter()
            if t < steps:
                try:
                    push = eos.plan(jax.random.fold_in(key, t)).push_camera
                except EmptySceneError:  # nothing left to push: the belief holds no uncertain region
                    push = None
            title = f"step {t}: F={m.F * 100:.1f} F_n={m.F_n * 100:.1f}"
            atomic_write_png(out / f"step_{t}.png",
                             step_panel(obs.rgb, eos.belief, pred, obs.label, push=push, title=title))
            render_belief(eos.belief, obs.rgb, out / f"belief_{t}.png")
            bar.update()
            if t == steps or push is None:
                break
            obs = sim.push(push)
            eos.update(push, obs.rgb, obs.depth)
            seconds.append(time.perf_counter() - t0)
            pushes.append(push.to_dict())
    bar.close()
    atomic_write_png(out / "final.png", _final_panel(obs.rgb, eos.most_likely(), obs.label, scores))
    _f_n_plot(out / "f_n.png", scores)
    summary = {"scene_seed": seed + index, "tags": list(spec.tags), "objects": len(spec.objects),
               "image": [width, height], "steps": scores, "pushes_camera_frame": pushes,
               "seconds_per_step": seconds, "seconds_total": round(time.perf_counter() - t_start, 1),
               "out": str(out)}
    atomic_write_json(out / "summary.json", summary)
    return summary


def format_summary(summary: dict) -> str:
    lines = [f"scene (generator seed {summary['scene_seed']}): {summary['objects']} objects, "
             f"ambiguity: {', '.join(summary['tags'])}"]
    for t, s in enumerate(summary["steps"]):
        lines.append(f"  step {t}: F = {s['F']:5.1f}  F_n = {s['F_n']:5.1f}  "
                     f"({s['objects_predicted']} objects predicted, {s['objects_true']} true)")
    per_step = summary["seconds_per_step"]
    if per_step:
        lines.append(f"  one EOS step (plan + push + update): {np.mean(per_step):.1f} s on average")
    lines.append(f"  total {summary['seconds_total']} s; pictures in {summary['out']}/")
    return "\n".join(lines)


__all__ = ["run_demo", "format_summary"]
