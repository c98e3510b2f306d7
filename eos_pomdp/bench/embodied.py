"""The embodied benchmark (the paper's Table II): F and F_n of each method's answer before and after each push on
simulated scenes that contain ambiguity, with depth noise on.

Every method runs on the same scene with the same seed (a fresh simulator per method); ground truth at each step
comes from the simulator after the push (read for scoring only). ``random`` and ``final_frame`` push alike (the
same random policy and key), so they share one run and differ only in the answer. Episodes can be recorded
(``record_dir``) and replayed through another update configuration (:func:`replay_episodes`), push for push.
With ``task="target"`` every scene gets a target object and each method's ``target_F``
(:mod:`eos_pomdp.bench.target`); the ``eos_task`` policy plans for it.
"""

from __future__ import annotations

import dataclasses
import functools
import json
import time
import zipfile
from pathlib import Path
from types import SimpleNamespace

import numpy as np

from eos_pomdp.belief import BeliefConfig
from eos_pomdp.bench.compiles import CompileCounter
from eos_pomdp.bench.distributed import map_scenes
from eos_pomdp.belief.reading_confidence import FITTED_BY_SEGMENTER, shipped
from eos_pomdp.bench.results import SceneLog, failed, read_rows, report, succeeded
from eos_pomdp.bench.target import pick_target, target_f, target_task
from eos_pomdp.errors import ConfigError, EmptySceneError, InputError
from eos_pomdp.eval.calibration import FIGURES, calibrated_figures, region_posterior_pairs
from eos_pomdp.eval.metrics import segmentation_metrics
from eos_pomdp.io import atomic_path
from eos_pomdp.loop import EOS, get_policy, run_episode
from eos_pomdp.perception.base import DEFAULT_SEGMENTER, backend_label
from eos_pomdp.posterior import UpdateConfig

#: Scene tags that make a scene ambiguous (see :mod:`eos_pomdp.sim.spec`).
AMBIGUOUS = ("flush", "stack", "two_part")


def ambiguous_scenes(count: int, seed: int, *, max_tries: int = 50, camera=None):
    """The first ``count`` scenes ``generate_scene(seed + j)`` (j = 0, 1, …) tagged flush, stack or two_part:
    a list of (j, spec)."""
    from eos_pomdp.sim import CameraConfig, generate_scene

    camera = camera or CameraConfig()
    out, j = [], 0
    while len(out) < count and j < max_tries * count:
        try:
            spec = generate_scene(seed + j, camera=camera)
        except EmptySceneError:
            spec = None
        if spec is not None and set(spec.tags) & set(AMBIGUOUS):
            out.append((j, spec))
        j += 1
    return out


def _summary(rows: list[dict], steps: int) -> dict:
    F = np.array([r["F"] for r in rows]) * 100
    Fn = np.array([r["F_n"] for r in rows]) * 100
    n = len(rows)
    se = lambda x: float(np.std(x, ddof=1) / np.sqrt(n)) if n > 1 else 0.0  # noqa: E731
    dF, dFn = F[:, -1] - F[:, 0], Fn[:, -1] - Fn[:, 0]
    out = {"F": F.mean(axis=0).round(2).tolist(), "F_n": Fn.mean(axis=0).round(2).tolist(),
           "dF_mean": float(dF.mean()), "dF_se": se(dF), "dF_n_mean": float(dFn.mean()), "dF_n_se": se(dFn),
           "seconds_per_step": float(np.mean([s for r in rows for s in r["seconds"]])) if steps else 0.0,
           "scenes": n, "scene_ids": [r["scene"] for r in rows], "F_n_per_scene": Fn.round(2).tolist()}
    targeted = [r["target_F"] for r in rows if r.get("target_F") is not None]
    if targeted:  # scenes with a target; a step whose target is out of view counts for nothing
        T = np.array([[np.nan if x is None else x for x in r] for r in targeted]) * 100
        out |= {"target_F": np.nanmean(T, axis=0).round(2).tolist(), "target_scenes": len(targeted),
                "target_F_per_scene": np.where(np.isnan(T), None, T.round(2)).tolist()}
    return out


def posterior_calibration(episode) -> dict:
    """``{"step", "p", "hit"}``: one entry per uncertain region at every step t = 0..K of ``episode`` — the
    probability of the region's most likely hypothesis and whether it is the one closest to the ground truth
    (:func:`~eos_pomdp.eval.calibration.region_posterior_pairs`; the ground truth is read for scoring only)."""
    out = {"step": [], "p": [], "hit": []}
    for t, (b, gt) in enumerate(zip(episode.beliefs, episode.gt)):
        for p, hit in region_posterior_pairs(b, gt):
            out["step"].append(t)
            out["p"].append(p)
            out["hit"].append(hit)
    return out


def _calibration_summary(rows: list[dict], segmenter: str = DEFAULT_SEGMENTER) -> dict:
    """ECE (10 bins), Brier score, the number of (region, step) pairs and the reliability diagram, pooled over the
    steps and scenes of ``rows``, of the weights and (``*_calibrated``) of the weights through the shipped
    :class:`~eos_pomdp.belief.reading_confidence.ReadingCalibration` of the run's ``segmenter`` (its run-line label),
    which the belief reports (None where a method has no belief answer or no uncertain region; ``*_calibrated`` None
    where no map is shipped for the segmenter)."""
    p = [v for r in rows if "calibration" in r for v in r["calibration"]["p"]]
    hit = [v for r in rows if "calibration" in r for v in r["calibration"]["hit"]]
    if not p:
        none = dict.fromkeys(FIGURES)
        return {"calibration_pairs": 0, **none, **{f"{k}_calibrated": v for k, v in none.items()}}
    return calibrated_figures(p, hit, shipped(segmenter) if segmenter in FITTED_BY_SEGMENTER else None)


def calibration_pairs(paths, methods: tuple[str, ...] = ("eos", "random")
                      ) -> tuple[np.ndarray, np.ndarray, np.ndarray, list, str]:
    """(p, hit, method, scenes, segmenter): the region posteriors' (p, hit) pairs of ``methods`` in the per-scene
    files ``paths`` of ``bench embodied`` runs (every step, every scene that ran), each pair's method (N,) str, the
    scenes they come from, ``[run seed, scene]`` (the scene of a merged file of shards is ``[seed, scene]`` already),
    and the segmenter of the runs (their run lines' label). Raises :class:`InputError` for a file that is not a
    ``bench embodied`` run's, for runs of different segmenters, or where no pair is found."""
    p, hit, method, scenes, segmenters = [], [], [], [], set()
    for path in paths:
        run, rows, _ = read_rows(path)
        if run.get("benchmark") != "embodied" or not all(isinstance(r.get("methods"), dict) for r in succeeded(rows)):
            raise InputError(f"{path} is not the per-scene file of a bench embodied run (benchmark "
                             f"{run.get('benchmark')!r}, or rows without their methods)")
        segmenters.add(run_segmenter(run))
        for row in succeeded(rows):
            for m in methods:
                pairs = row["methods"].get(m, {}).get("calibration")
                if pairs:
                    p += pairs["p"]
                    hit += pairs["hit"]
                    method += [m] * len(pairs["p"])
            scenes.append(row["scene"] if isinstance(row["scene"], list) else [run.get("seed"), row["scene"]])
    if len(segmenters) > 1:
        raise InputError(f"{', '.join(map(str, paths))} are runs of different segmenters "
                         f"({', '.join(sorted(segmenters))}); a calibration is fitted for one")
    if not p:
        raise InputError(f"no calibration pairs of {', '.join(methods)} in {', '.join(map(str, paths))}")
    return np.asarray(p, np.float64), np.asarray(hit, np.float64), np.asarray(method, str), scenes, segmenters.pop()


def _shown(value, spec: str) -> str:
    return "-" if value is None else format(value, spec)


def format_table(result: dict) -> str:
    """The benchmark's table as text."""
    lines = [f"embodied benchmark: {result['scenes']} scenes ({len(result.get('failed', []))} failed), "
             f"{result['steps']} pushes, "
             f"observation={result.get('observation')}",
             f"{'method':<12} {'F (per step)':<30} {'F_n (per step)':<30} {'ΔF':>12} {'ΔF_n':>12} {'s/step':>7} "
             f"{'ECE':>6} {'Brier':>6} {'ECEcal':>6}"]
    for name, m in result["methods"].items():
        f = " ".join(f"{v:.1f}" for v in m["F"])
        fn = " ".join(f"{v:.1f}" for v in m["F_n"])
        lines.append(f"{name:<12} {f:<30} {fn:<30} {m['dF_mean']:+6.1f}±{m['dF_se']:<4.1f} "
                     f"{m['dF_n_mean']:+6.1f}±{m['dF_n_se']:<4.1f} {m['seconds_per_step']:7.2f} "
                     f"{_shown(m.get('ece'), '6.3f'):>6} {_shown(m.get('brier'), '6.3f'):>6} "
                     f"{_shown(m.get('ece_calibrated'), '6.3f'):>6}")
    for name, m in result["methods"].items():
        if "target_F" in m:
            lines.append(f"{name:<12} target F (per step, {m['target_scenes']} scenes with a target): "
                         + " ".join(f"{v:.1f}" for v in m["target_F"]))
    comp = result.get("compilations")
    if comp:
        per = " ".join(f"{n}{'*' if new else ''}" for n, new in zip(comp["per_scene"], comp["new_bucket"]))
        lines.append(f"JAX compilations per scene (* a new shape bucket): {per}; total {comp['total']} "
                     f"({comp['seconds']:.1f} s), {comp['in_seen_buckets']} in scenes of buckets seen before")
    for f in result.get("failed", []):
        lines.append(f"failed: scene {f['scene']}: {f['error']}")
    return "\n".join(lines)


def _save_panels(episode, scene: int, method: str, panels_dir: Path) -> None:
    from eos_pomdp.viz.embodied import step_panel
    from eos_pomdp.viz.segmentation import save_png

    for t, (rgb, b, pred, gt) in enumerate(zip(episode.rgb, episode.beliefs, episode.labels, episode.gt)):
        push = episode.pushes[t] if t < len(episode.pushes) else None
        f = segmentation_metrics(pred, gt)
        img = step_panel(rgb, b, pred, gt, push=push, title=f"scene {scene} {method} t={t} F_n={100 * f.F_n:.0f}")
        save_png(panels_dir / f"scene{scene:03d}_{method}_t{t}.png", img)


def save_episode(episode, path: str | Path, seed: int) -> None:
    """Write an episode's frames (rgb, depth, ground truth at t = 0..steps), intrinsics, pushes and seed to ``path``
    (.npz), for :func:`replay_episodes`."""
    b = episode.beliefs
    pushes = [p.to_dict() if p is not None else None for p in episode.pushes]
    with atomic_path(path) as tmp:
        np.savez_compressed(tmp, rgb=np.stack([np.asarray(x.rgb) for x in b]),
                            depth=np.stack([np.asarray(x.depth) for x in b]), label=np.stack(episode.gt),
                            K=np.array(json.dumps(b[0].camera().to_dict())), pushes=np.array(json.dumps(pushes)),
                            seed=np.array(seed))


class _RecordedEpisode:
    """A saved episode as an environment for :func:`~eos_pomdp.loop.run_episode`: the first ``observe()`` gives
    frame 0, every later call (``push`` or ``observe``) the next recorded frame — the push was made when recording."""

    def __init__(self, path: Path):
        from eos_pomdp.camera import Intrinsics
        from eos_pomdp.push import Push

        if not zipfile.is_zipfile(path):
            raise InputError(f"{path} is not a recorded episode: not an .npz archive (bench embodied --record)")
        try:
            with np.load(path) as z:
                self.rgb, self.depth, self.label = z["rgb"], z["depth"], z["label"]
                self.K = Intrinsics.from_dict(json.loads(str(z["K"])))
                self.pushes = tuple(Push.from_dict(p) if p is not None else None
                                    for p in json.loads(str(z["pushes"])))
                self.seed = int(z["seed"])
        except (OSError, ValueError, KeyError, TypeError, zipfile.BadZipFile) as e:
            raise InputError(f"{path} is not a recorded episode (bench embodied --record): {e}") from None
        frames = {len(self.rgb), len(self.depth), len(self.label)}
        if len(frames) != 1 or frames.pop() != len(self.pushes) + 1:
            raise InputError(f"{path} is not a whole recorded episode: {len(self.pushes)} pushes want "
                             f"{len(self.pushes) + 1} frames of colour, depth and label, it holds {len(self.rgb)}, "
                             f"{len(self.depth)} and {len(self.label)}")
        self._next = 0

    def observe(self) -> SimpleNamespace:
        t, self._next = self._next, self._next + 1
        return SimpleNamespace(rgb=self.rgb[t], depth=self.depth[t], K=self.K, label=self.label[t])

    def push(self, push) -> SimpleNamespace:
        return self.observe()


def replay_episodes(frames_dir: str | Path, *, update: UpdateConfig | None = None, belief: BeliefConfig | None = None,
                    json_out: str | Path | None = None, progress: bool = True) -> dict:
    """Replay recorded episodes (:func:`save_episode`, ``bench embodied --record DIR``) through the update alone: the
    same frames and pushes, the belief's answer scored at every step. A closed-loop comparison of two update
    configurations is noisy (a different belief chooses a different push and the episode goes elsewhere); this one
    is paired push for push. Returns ``{"episodes", "F_n" (per step, %), "dF_n_mean", "dF_n_se", "scene_ids",
    "F_n_per_scene"}`` and writes it to ``json_out``."""
    from tqdm import tqdm

    files = sorted(Path(frames_dir).glob("*.npz"))
    if not files:
        raise InputError(f"no recorded episodes (*.npz) in {frames_dir}")
    kwargs = {"update": update or UpdateConfig()} | ({"belief": belief} if belief is not None else {})
    rows = []
    for f in tqdm(files, desc="replay", unit="episode", disable=not progress):
        env = _RecordedEpisode(f)
        ep = run_episode(env, "eos", seed=env.seed, eos=EOS(seed=env.seed, **kwargs), pushes=env.pushes)
        rows.append([segmentation_metrics(p, g).F_n for p, g in zip(ep.labels, ep.gt)])
    Fn = np.array(rows) * 100
    d = Fn[:, -1] - Fn[:, 0]
    result = {"episodes": len(rows), "F_n": Fn.mean(axis=0).round(2).tolist(), "dF_n_mean": float(d.mean()),
              "dF_n_se": float(d.std(ddof=1) / np.sqrt(len(d))) if len(d) > 1 else 0.0,
              "scene_ids": [f.stem for f in files], "F_n_per_scene": Fn.round(2).tolist()}
    return report(result, f"replay of {len(rows)} episodes: F_n {' '.join(f'{v:.1f}' for v in result['F_n'])}, "
                  f"ΔF_n {result['dF_n_mean']:+.1f}±{result['dF_n_se']:.1f}", json_out)


def run_segmenter(run: dict) -> str:
    """The segmenter label a run line names (:func:`perception_run_line`), the default's where it names none."""
    return run.get("segmenter", DEFAULT_SEGMENTER)


def perception_run_line(segmenter, topdown) -> dict:
    """What a run line says of UncOS's backends: nothing for the default (so that its runs resume and merge with
    earlier files), else their :func:`~eos_pomdp.perception.base.backend_label`."""
    if (segmenter, topdown) == (DEFAULT_SEGMENTER, DEFAULT_SEGMENTER):
        return {}
    return {"segmenter": backend_label(segmenter), "topdown": backend_label(topdown)}


def run_bench_embodied(scenes: int = 40, seed: int = 0, steps: int = 3,
                       methods: tuple[str, ...] = ("eos", "random", "final_frame"), json_out: str | Path | None = None,
                       observation: str = "rigidity", panels_dir: str | Path | None = None, panels: int = 3,
                       progress: bool = True, width: int = 320, height: int = 240,
                       update: UpdateConfig | None = None, belief: BeliefConfig | None = None,
                       record_dir: str | Path | None = None, resume: bool = False, task: str | None = None,
                       workers: int = 0, address: str | None = None, segmenter=DEFAULT_SEGMENTER,
                       topdown=DEFAULT_SEGMENTER) -> dict:
    """Run the benchmark on ``scenes`` ambiguous scenes (``seed``: the first scene's generator seed and every
    episode's seed offset) at ``width``×``height`` with depth noise on; ``observation``: the update's observation
    model ("rigidity", "likelihood", "both"); ``update``: the whole update config instead (its ``observation``
    wins); ``belief``: the belief config (default :class:`EOS`'s). Prints the table; writes ``json_out``; saves
    per-step PNG panels of the first ``panels`` scenes under ``panels_dir``; ``record_dir``: every episode of the
    first method is saved there (:func:`save_episode`, for :func:`replay_episodes`). Each scene's figures are one
    row of ``json_out``'s ``.jsonl`` as it finishes (:mod:`eos_pomdp.bench.results`; ``resume``: scenes already
    there are not run again), and the summary is computed from the rows; a scene that fails is a row with its
    error. ``task="target"``: each scene's target (:func:`~eos_pomdp.bench.target.pick_target` on the first
    frame's belief) is pointed at in every frame, ``eos_task`` plans for it, and each method gets ``target_F`` (per
    step, %, over the ``target_scenes`` with a target; per scene ``target_F_per_scene``, None where it was out of
    view). Each row also holds the scene's JAX ``compilations``, ``compile_seconds``
    (:class:`~eos_pomdp.bench.compiles.CompileCounter`), the shape ``buckets`` its episodes ran with, and when it
    began (``start_time``, seconds since the epoch on its worker's clock) and how long it took (``scene_seconds``).
    ``workers`` / ``address``: the scenes run on Ray workers (:func:`~eos_pomdp.bench.distributed.map_scenes`),
    with the same rows; the summary is :func:`embodied_result`'s. ``segmenter`` / ``topdown``: UncOS's backends in
    every method (names or instances, as for :class:`~eos_pomdp.loop.EOS`; the run line names them when they are not
    the default). Returns
    ``{"scenes" (that ran to the end), "steps", "observation", "image", "failed" ([{"scene", "error"}]),
    "compilations" (:func:`compilations_summary`), "methods": {name: {"F", "F_n" (per step, %), "dF_mean", "dF_se",
    "dF_n_mean", "dF_n_se" (%, step 0 → last, mean and standard error over scenes), "seconds_per_step", "scenes",
    "scene_ids", "F_n_per_scene" (per scene, per step: for paired comparisons of methods or configurations), "ece",
    "brier", "calibration_pairs", "reliability" (the region posteriors' calibration pooled over steps and scenes, see
    :func:`posterior_calibration`; None for a method that answers without the belief), "ece_calibrated",
    "brier_calibrated", "reliability_calibrated" (the same of the recalibrated weights, :func:`_calibration_summary`)
    }}}``."""
    from eos_pomdp.jax_cache import enable_compilation_cache
    from eos_pomdp.sim import CameraConfig

    enable_compilation_cache()
    for m in methods:
        if get_policy(m).task and task is None:
            raise ConfigError(f"method {m!r} plans for a task: run the benchmark with task='target'")
    if task not in (None, "target"):
        raise ConfigError(f"the embodied benchmark's task is None or 'target', got {task!r}")
    if steps < 1 or scenes < 1:
        raise ConfigError("the embodied benchmark needs scenes >= 1 and steps >= 1")
    camera = CameraConfig(width, height)
    update = UpdateConfig.for_observation(observation) if update is None else update
    run = {"benchmark": "embodied", "scenes": scenes, "seed": seed, "steps": steps, "methods": list(methods),
           "image": f"{width}x{height}", "observation": update.observation, "update": repr(update),
           "belief": repr(BeliefConfig() if belief is None else belief)} | ({"task": task} if task is not None else {})
    log = SceneLog(json_out, run | perception_run_line(segmenter, topdown), resume=resume)
    episodes = _Episodes(tuple(methods), steps, seed, camera, update, belief,
                         None if record_dir is None else Path(record_dir),
                         None if panels_dir is None else Path(panels_dir), panels, task, segmenter, topdown)
    scene_list = ambiguous_scenes(scenes, seed, camera=camera)
    rows = map_scenes(episodes, [(j, (n, j, spec)) for n, (j, spec) in enumerate(scene_list)], log,
                      workers=workers, address=address, progress="embodied" if progress else None)
    result = embodied_result(log.run, rows)
    return report(result, format_table(result), json_out)


@dataclasses.dataclass(frozen=True)
class _Episodes:
    """One scene's episodes, a method group at a time (methods that push alike share one), scored: the scene's row
    of :func:`run_bench_embodied`. Plain fields, so that it travels to Ray workers
    (:func:`~eos_pomdp.bench.distributed.map_scenes`)."""

    methods: tuple[str, ...]
    steps: int
    seed: int
    camera: object  # eos_pomdp.sim.CameraConfig (imported where the simulator runs)
    update: UpdateConfig
    belief: BeliefConfig | None
    record_dir: Path | None
    panels_dir: Path | None
    panels: int
    task: str | None = None
    segmenter: object = DEFAULT_SEGMENTER  # UncOS's backends: names, or instances that travel to the workers
    topdown: object = DEFAULT_SEGMENTER

    def __call__(self, scene: tuple[int, int, object]) -> dict:
        """``scene``: (its place n in the run, its offset j from the seed, its spec)."""
        from eos_pomdp.sim import NoiseConfig, TabletopSim

        n, j, spec = scene
        start_time = time.time()
        by_push: dict[tuple, list[str]] = {}
        for m in self.methods:
            by_push.setdefault(get_policy(m).chooser, []).append(m)
        eos_options = ({} if self.belief is None else {"belief": self.belief}) | {"segmenter": self.segmenter,
                                                                                   "topdown": self.topdown}
        results = {}
        with CompileCounter() as counter:
            target = pointing = None
            if self.task == "target":  # the target from the method's first look; the user points at it in every frame
                with TabletopSim(spec, camera=self.camera, noise=NoiseConfig(), seed=self.seed + j) as sim:
                    obs = sim.observe()
                loop = EOS(update=self.update, seed=self.seed + j, **eos_options)
                first_look = loop.observe(obs.rgb, obs.depth, obs.K)
                target = pick_target(first_look, obs.label)
                pointing = functools.partial(_pointing, target)  # no target: the user points at nothing
            for group in by_push.values():
                answers = tuple(get_policy(m).answer for m in group)
                with TabletopSim(spec, camera=self.camera, noise=NoiseConfig(), seed=self.seed + j) as sim:
                    eps = run_episode(sim, get_policy(group[0]), self.steps, self.seed + j,
                                      eos=EOS(update=self.update, seed=self.seed + j, **eos_options), answers=answers,
                                      task=pointing)
                for m in group:
                    results[m] = eps[get_policy(m).answer]
                if self.record_dir is not None and group[0] == self.methods[0]:
                    save_episode(results[group[0]], self.record_dir / f"scene{j:03d}.npz", self.seed + j)
            out = {}
            for m, ep in results.items():
                f = [segmentation_metrics(p, g) for p, g in zip(ep.labels, ep.gt)]
                out[m] = {"F": [x.F for x in f], "F_n": [x.F_n for x in f], "seconds": list(ep.seconds)}
                if target is not None:
                    scores = (target_f(p, g, k, target) for p, g, k in zip(ep.labels, ep.gt, ep.tasks))
                    out[m]["target_F"] = [None if np.isnan(x) else x for x in scores]
                if get_policy(m).answer == "belief":
                    out[m]["calibration"] = posterior_calibration(ep)
                if self.panels_dir is not None and n < self.panels:
                    _save_panels(ep, j, m, self.panels_dir)
        buckets = sorted({b for ep in results.values() for b in ep.buckets})
        return {"methods": out, "compilations": counter.count, "compile_seconds": round(counter.seconds, 2),
                "buckets": [list(b) for b in buckets], "start_time": start_time,
                "scene_seconds": round(time.time() - start_time, 3)}


def _pointing(target, frame):
    """The task of one frame: the target's pixel (:func:`~eos_pomdp.bench.target.target_task`); None in a scene
    without a target (the first look found no object mostly inside an uncertain region), where ``eos_task`` plans as
    with a target out of view and the scene counts in no ``target_F``."""
    return None if target is None else target_task(frame.label, target)


def embodied_result(run: dict, rows: list[dict]) -> dict:
    """The summary of :func:`run_bench_embodied` (its return value) from its ``run`` line and scene rows, in scene
    order (also :func:`~eos_pomdp.bench.merge.merge_results`' of merged runs)."""
    ok = succeeded(rows)
    by_method = {m: [{"scene": r["scene"]} | r["methods"][m] for r in ok] for m in run["methods"]}
    steps = run["steps"]
    result = {"scenes": len(ok), "steps": steps, "observation": run["observation"], "image": run["image"],
              "failed": failed(rows),
              "methods": {m: _summary(r, steps) | _calibration_summary(r, run_segmenter(run))
                          for m, r in by_method.items() if r}}
    result["compilations"] = compilations_summary(ok)
    return result


def compilations_summary(rows: list[dict]) -> dict:
    """The JAX compilations of scene rows in run order: ``per_scene``, ``scene_ids``, ``new_bucket`` (per scene:
    it used a shape bucket no earlier scene had), ``total``, ``seconds``, and ``in_seen_buckets`` — the
    compilations of scenes whose buckets had all been seen (the target: 0)."""
    ran = [r for r in rows if "compilations" in r]
    seen, new = set(), []
    for r in ran:
        buckets = {tuple(b) for b in r.get("buckets", [])}
        new.append(bool(buckets - seen) or not buckets)
        seen |= buckets
    return {"per_scene": [r["compilations"] for r in ran], "scene_ids": [r["scene"] for r in ran],
            "new_bucket": new, "total": sum(r["compilations"] for r in ran),
            "seconds": round(sum(r["compile_seconds"] for r in ran), 2),
            "in_seen_buckets": sum(r["compilations"] for r, n in zip(ran, new) if not n)}


__all__ = ["AMBIGUOUS", "ambiguous_scenes", "calibration_pairs", "compilations_summary", "embodied_result",
           "format_table", "posterior_calibration", "replay_episodes", "run_bench_embodied", "run_segmenter",
           "save_episode"]
