"""World-model fidelity and identification (``eos-pomdp bench predict``): do the worlds the planner simulates predict
what a push does, and does the observation model tell the right world from the wrong ones?

Each ambiguous scene of the embodied benchmark runs its ``eos`` episode exactly as ``bench embodied`` does (same
scene, seeds, simulator and loop, so the same pushes). After each executed push, the push is simulated again in every
world the planner simulated for it — the top worlds of the belief before the push
(:func:`~eos_pomdp.posterior.world_evidence`: the planner's own prediction of the chosen candidate, which it does not
keep, with each object's rigid motion and the worlds left standing still) — and compared with the frame after it:

- ``depth``: per (push, world), the absolute error of the predicted depth after the push over the pushed region's
  pixels (the target region's area before the push and its ground-truth objects after it, pooled to the render
  size): median, mean, share within 1 cm; ``depth_before``: the same for the world standing still against the frame
  before the push (what reconstruction and rendering alone get wrong).
- ``motion``: per (push, world, object that moved in the prediction or the observation), the predicted rigid motion
  against the one the update's tracking and registration observed, at the object's centroid: translation error
  (cm), rotation error (degrees), how many moved in one only, and the ratio of the predicted to the observed
  displacement where both moved (below 1: the worlds move objects less than the pusher does).
- ``identification``: over pushes whose target region had two or more of its hypotheses among the simulated worlds,
  not all equally close to the ground truth (then there is nothing to identify), the credit
  (:func:`~eos_pomdp.eval.fidelity.first_place_credit`) of each ranking for putting first the hypothesis closest to
  the ground truth (highest mean Hungarian-matched IoU with the region's ground-truth objects, before the push):
  ``likelihood`` (the depth likelihood of the observed frame alone, the best world holding each hypothesis),
  ``likelihood_posterior`` (the belief's selection objective before the push plus the likelihood), ``rigidity``
  (the default update's selection objective after the push), ``prior`` (before the push) and ``chance`` (a ranking
  that ties them all: 1 / the number of hypotheses simulated, without ties for the closest). ``closest`` /
  ``others``: depth and motion of the worlds holding the closest hypothesis and of the rest, on those pushes.

Every figure is also given per scene tag (flush, stack, two_part) and per push (t = 0, 1, …). Ground truth only
scores: the episode never reads it.
"""

from __future__ import annotations

import functools
from pathlib import Path

import numpy as np

from eos_pomdp import belief as B
from eos_pomdp.bench.embodied import AMBIGUOUS
from eos_pomdp.bench.scenes import scene_rows, simulator
from eos_pomdp.bench.results import failed, ran, report
from eos_pomdp.errors import ConfigError, EmptySceneError, InputError
from eos_pomdp.eval.calibration import closest_hypothesis
from eos_pomdp.eval.fidelity import TIE, depth_errors, first_place_credit, motion_errors, pooled_mask
from eos_pomdp.eval.matching import region_object_ids
from eos_pomdp.io import atomic_path, check_output_folder
from eos_pomdp.loop import EOS, run_episode
from eos_pomdp.models.rollout import hypothesis_log_likelihoods
from eos_pomdp.perception.base import DEFAULT_SEGMENTER
from eos_pomdp.planner import PlanResult
from eos_pomdp.posterior import LikelihoodStepConfig, UpdateContext, world_evidence

#: The rankings of the identification, in the order of the table.
RANKINGS = ("likelihood", "likelihood_posterior", "rigidity", "prior")
#: The per-part fields of a push's motion figures (:func:`_motion`) that the summary reads.
MOTION_FIELDS = ("translation_cm", "rotation_deg", "predicted_cm", "observed_cm", "predicted_moved",
                 "observed_moved")


def _num(x) -> float | None:
    """A JSON-able number: None for NaN and ±inf."""
    return float(x) if np.isfinite(x) else None


def _posterior_objective(posterior: B.FactoredBelief, readings: list[list[int]]) -> np.ndarray:
    """(H,) the posterior's selection objective of each reading (object indices of the belief before the update):
    the best valid hypothesis holding all its objects (a join may have made it part of a larger one), +inf when all
    of them became confident (the region was resolved to it), −inf when the update dropped it."""
    objective = np.asarray(B.selection_objective(posterior))
    confident = np.asarray(posterior.confident) & np.asarray(posterior.object_valid)
    held = [(r, j, set(objs)) for r in np.flatnonzero(np.asarray(posterior.region_valid))
            for j, objs in posterior.hypothesis_slots(int(r))]
    out = []
    for objs in readings:
        scores = [objective[r, j] for r, j, members in held if set(objs) <= members]
        out.append(max(scores) if scores else np.inf if confident[objs].all() else -np.inf)
    return np.array(out, np.float64)


def _motion(belief: B.FactoredBelief, ctx: UpdateContext, predicted: np.ndarray, active: np.ndarray,
            min_move: float) -> dict:
    """Predicted against observed motion of every (world, object) where the object's centroid moved by more than
    ``min_move`` m in the prediction or in the observation (the update's registered motion): the errors, both
    displacements of the centroid (cm) and which of the two moved; ``predicted`` (W, O, 4, 4) table frame,
    ``active`` (W, O) bool."""
    C = belief.camera_from_table
    observed = np.linalg.inv(C) @ ctx.transforms[:len(active[0])] @ C  # camera-frame motions in the table frame
    points, valid = np.asarray(belief.points, np.float64), np.asarray(belief.point_valid)
    tracked = np.zeros(active.shape[1], bool)
    tracked[ctx.tracked] = True
    out = {k: [] for k in ("world", "object") + MOTION_FIELDS}
    for w in range(len(active)):
        objs = np.flatnonzero(active[w] & tracked & valid.any(axis=1))
        centroid = np.array([points[o][valid[o]].mean(axis=0) for o in objs]).reshape(-1, 3)
        still = np.tile(np.eye(4), (len(objs), 1, 1))
        shift, _ = motion_errors(predicted[w, objs], still, centroid)
        seen, _ = motion_errors(observed[objs], still, centroid)
        went, saw = shift > min_move, seen > min_move
        moved = went | saw
        trans, rot = motion_errors(predicted[w, objs[moved]], observed[objs[moved]], centroid[moved])
        for k, v in (("world", [w] * int(moved.sum())), ("object", objs[moved].tolist()),
                     ("translation_cm", (100 * trans).tolist()), ("rotation_deg", np.degrees(rot).tolist()),
                     ("predicted_cm", (100 * shift[moved]).tolist()), ("observed_cm", (100 * seen[moved]).tolist()),
                     ("predicted_moved", went[moved].tolist()), ("observed_moved", saw[moved].tolist())):
            out[k] += v
    return out


def _identification(belief: B.FactoredBelief, posterior: B.FactoredBelief, region: int, readings: np.ndarray,
                    table: np.ndarray, gt_before: np.ndarray) -> dict:
    """The rankings' credit for one push whose target ``region`` had the simulated ``readings`` (slots, H ≥ 2);
    ``table`` (R, Hmax) the likelihood of every hypothesis."""
    slots = dict(belief.hypothesis_slots(region))
    objs = [slots[int(j)] for j in readings]
    masks, area = np.asarray(belief.masks), np.asarray(belief.region_area)[region]
    _, closeness = closest_hypothesis([masks[o] for o in objs], gt_before, area)
    prior = np.asarray(B.selection_objective(belief), np.float64)[region, readings]
    likelihood = np.asarray(table, np.float64)[region, readings]
    scores = {"likelihood": likelihood, "likelihood_posterior": prior + belief.config.weight_coef * likelihood,
              "rigidity": _posterior_objective(posterior, objs), "prior": prior}
    return {"readings": readings.tolist(), "closeness": closeness.tolist(),
            "scores": {k: [_num(v) for v in s] for k, s in scores.items()},
            "credit": {k: first_place_credit(closeness, s) for k, s in scores.items()},
            "chance": first_place_credit(closeness, np.zeros(len(readings)))}


def _depth_row(errors) -> dict:
    return {"pixels": errors.pixels.tolist(), "median": [_num(v) for v in errors.median],
            "mean": [_num(v) for v in errors.mean], "within": [_num(v) for v in errors.within]}


def push_row(eos: EOS, belief: B.FactoredBelief, plan: PlanResult, ctx: UpdateContext, gt_before: np.ndarray,
             gt_after: np.ndarray, record=None) -> dict:
    """The figures of one executed push: ``belief`` before it, ``plan`` the planner's result for it (its target
    region and reconstructed worlds), ``ctx`` the update's final context after it (the push, the frame, the observed
    motions and the posterior); ``gt_before`` and ``gt_after`` H×W ground-truth labels of the two frames, for
    scoring. ``record(arrays)``, when given, receives the push's :data:`~eos_pomdp.posterior.fit.FIELDS` where it
    has something to identify (the observation model is fitted on them: :mod:`eos_pomdp.posterior.fit`). Raises
    :class:`EmptySceneError` or :class:`InputError` when the worlds cannot be simulated."""
    ev = world_evidence(belief, ctx.push, np.asarray(belief.depth), ctx.depth, ctx.K, LikelihoodStepConfig(),
                        eos.planner_config.rollout, worlds=plan.belief_worlds)
    pred, region = ev.prediction, plan.region
    masks = np.asarray(belief.masks)
    area = (np.asarray(belief.region_area)[region] if region >= 0
            else masks[np.asarray(belief.object_valid)].any(axis=0))
    pushed = area | np.isin(gt_after, region_object_ids(gt_before, area))
    pixels = pooled_mask(pushed, ev.observed.shape)
    row = {"region": region, "worlds": len(pred.choice),
           "depth": _depth_row(depth_errors(pred.depth, ev.observed, pixels)),
           "depth_before": _depth_row(depth_errors(pred.settled, ev.previous, pixels)),
           "motion": _motion(belief, ctx, pred.transforms, pred.active, eos.update_config.register.min_displacement),
           "identification": None, "closest": None}
    picks = pred.choice[:, region] if region >= 0 else np.full(len(pred.choice), -1)
    row["world_reading"] = picks.tolist()  # each world's hypothesis of the region (slot; -1: none)
    readings = np.unique(picks[picks >= 0])
    if len(readings) >= 2:
        table = hypothesis_log_likelihoods(belief, pred, ev.log_likelihood)
        ident = _identification(belief, ctx.belief, region, readings, table, gt_before)
        closeness = dict(zip(ident["readings"], ident["closeness"]))
        best = max(closeness.values())
        if ident["chance"] < 1.0:  # some hypothesis is closer than another: there is something to identify
            row["identification"] = ident
            row["closest"] = [bool(closeness[int(j)] >= best - TIE) for j in picks]
            if record is not None:
                record({"observed": ev.observed, "predicted": ev.expected,
                        "world_reading": np.where(picks >= 0, np.searchsorted(readings, picks), -1), **{
                            k: np.asarray([np.nan if v is None else v for v in ident["scores"][k]], np.float64)
                            for k in ("prior", "rigidity")},
                        "closeness": np.asarray(ident["closeness"], np.float64),
                        "weight_coef": np.float64(belief.config.weight_coef)})
    return row


def _recorder(folder: str | Path, seed: int, t: int):
    """``record(arrays)`` writing one push's arrays to ``folder/episode{seed}_t{t}.npz``."""
    def record(arrays: dict) -> None:
        with atomic_path(Path(folder) / f"episode{seed}_t{t}.npz") as tmp:
            with open(tmp, "wb") as f:
                np.savez_compressed(f, **arrays)
    return record


def _predict_scene(spec, seed: int, camera, steps: int, record_dir: str | None = None, *,
                   perception: dict) -> dict:
    """One scene's row: its tags, the episode's pushes (camera frame) and the figures of each executed push
    (``record_dir``: each push's arrays, :func:`push_row`, saved there)."""
    eos, kept = EOS(seed=seed, **perception), []

    def keep(t, loop, obs):
        kept.append((t, loop.last_plan, loop.last_update, obs.label.astype(np.int32)))

    with simulator(spec, camera, seed) as sim:
        episode = run_episode(sim, "eos", steps, seed, eos=eos, on_step=keep)
    figures = []
    for t, result, ctx, gt_after in kept:
        if result is None or ctx.push is None:
            continue  # no feasible push: the scene was observed again
        try:
            record = None if record_dir is None else _recorder(record_dir, seed, t)
            figures.append({"t": t} | push_row(eos, episode.beliefs[t], result, ctx, episode.gt[t], gt_after,
                                               record))
        except (EmptySceneError, InputError) as err:
            figures.append({"t": t, "error": f"{type(err).__name__}: {err}"})
    return {"tags": sorted(set(spec.tags) & set(AMBIGUOUS)),
            "pushes": [p.to_dict() if p is not None else None for p in episode.pushes], "steps": figures}


# -- summary ----------------------------------------------------------------------------------------------------
def _depth_summary(entries: list[tuple[float, float, float]]) -> dict:
    """Over (push, world) pairs of (median, mean, within): the median of the medians, the mean of the means and the
    mean share within 1 cm."""
    e = np.array(entries, np.float64).reshape(-1, 3)
    if not len(e):
        return {"median_abs_error_m": None, "mean_abs_error_m": None, "within_1cm": None, "pairs": 0}
    return {"median_abs_error_m": float(np.median(e[:, 0])), "mean_abs_error_m": float(e[:, 1].mean()),
            "within_1cm": float(e[:, 2].mean()), "pairs": len(e)}


def _motion_summary(parts: dict[str, list]) -> dict:
    """Over (push, world, object) triples (``parts``: :func:`_motion`'s fields): median and mean translation (cm)
    and rotation (degrees) errors; how many moved in both, in the prediction only and in the observation only; and
    the median ratio of the predicted to the observed displacement of those that moved in both."""
    n = len(parts["translation_cm"])
    went, saw = np.array(parts["predicted_moved"], bool), np.array(parts["observed_moved"], bool)
    both = went & saw
    ratio = np.array(parts["predicted_cm"])[both] / np.array(parts["observed_cm"])[both] if both.any() else None
    stat = lambda f, k: float(f(parts[k])) if n else None  # noqa: E731
    return {"translation_error_cm": stat(np.median, "translation_cm"),
            "rotation_error_deg": stat(np.median, "rotation_deg"),
            "translation_error_cm_mean": stat(np.mean, "translation_cm"),
            "rotation_error_deg_mean": stat(np.mean, "rotation_deg"), "parts": n, "moved_in_both": int(both.sum()),
            "moved_in_prediction_only": int((went & ~saw).sum()), "moved_in_observation_only": int((saw & ~went).sum()),
            "displacement_ratio": None if ratio is None else float(np.median(ratio))}


def _fidelity(steps: list[dict], keep=lambda step, w: True) -> dict:
    """``depth``, ``depth_before`` and ``motion`` of the (push, world) pairs of ``steps`` that ``keep`` takes."""
    out = {}
    for name in ("depth", "depth_before"):
        out[name] = _depth_summary([(s[name]["median"][w], s[name]["mean"][w], s[name]["within"][w])
                                    for s in steps for w in range(s["worlds"])
                                    if s[name]["pixels"][w] > 0 and keep(s, w)])
    m = [(s["motion"], i) for s in steps for i, w in enumerate(s["motion"]["world"]) if keep(s, w)]
    out["motion"] = _motion_summary({k: [x[k][i] for x, i in m] for k in MOTION_FIELDS})
    return out


def _group(rows: list[dict]) -> dict:
    """The figures of a group of scene rows (see the module docstring)."""
    steps = [s for r in rows for s in r["steps"] if "error" not in s]
    ident = [s for s in steps if s["identification"] is not None]
    n = len(ident)
    counts = {k: float(sum(s["identification"]["credit"][k] for s in ident)) for k in RANKINGS}
    counts["chance"] = float(sum(s["identification"]["chance"] for s in ident))
    out = {"scenes": len(rows), "pushes": len(steps)} | _fidelity(steps)
    out["identification"] = {"pushes": n} | counts | {"rates": {k: v / n if n else None for k, v in counts.items()}}
    out["closest"] = _fidelity(ident, lambda s, w: s["closest"][w])
    out["others"] = _fidelity(ident, lambda s, w: not s["closest"][w])
    return out


def summarize_predict(rows: list[dict]) -> dict:
    """The figures of scene rows (:func:`_predict_scene`) pooled, per scene tag (``by_tag``: scenes that carry the
    tag; a scene with two tags counts in both) and per push (``by_step``: "t=0" the first push, whose prior is
    perception's alone). Raises :class:`InputError` without rows."""
    if not rows:
        raise InputError("no scene to summarize")
    steps = sorted({s["t"] for r in rows for s in r["steps"] if "error" not in s})
    return _group(rows) | {
        "by_tag": {tag: _group([r for r in rows if tag in r["tags"]]) for tag in AMBIGUOUS
                   if any(tag in r["tags"] for r in rows)},
        "by_step": {f"t={t}": _group([r | {"steps": [s for s in r["steps"] if s["t"] == t]} for r in rows])
                    for t in steps}}


def _shown(value, spec: str) -> str:
    return "-" if value is None else format(value, spec)


def _cm(metres: float | None) -> float | None:
    return None if metres is None else 100 * metres


def _percent(rate: float | None) -> str:
    return "-" if rate is None else f"{100 * rate:.0f}%"


def format_predict(result: dict) -> str:
    """The benchmark's table as text: fidelity and identification, pooled, per tag and per push."""
    lines = [f"world-model fidelity: {result['scenes']} scenes ({len(result['failed'])} failed), up to "
             f"{result['steps']} pushes, {result['image']}. Depth error (cm) over the pushed region after the push, "
             f"and standing still; motion error at the centroid, predicted / observed displacement; identification: "
             f"share of pushes",
             f"{'group':<9} {'scenes':>6} {'pushes':>6} {'med cm':>6} {'mean':>5} {'≤1cm':>5} {'still':>5} "
             f"{'≤1cm':>5} {'Δt cm':>5} {'Δr °':>5} {'parts':>5} {'ratio':>5} | {'n':>3} {'lik':>4} {'lik+p':>5} "
             f"{'rigid':>5} {'prior':>5} {'chance':>6}"]
    for name, g in ({"all": result} | result["by_tag"] | result["by_step"]).items():
        d, s, m, i = g["depth"], g["depth_before"], g["motion"], g["identification"]
        rates = " ".join(f"{_percent(i['rates'][k]):>{w}}" for k, w in zip(RANKINGS + ("chance",), (4, 5, 5, 5, 6)))
        lines.append(f"{name:<9} {g['scenes']:>6} {g['pushes']:>6} {_shown(_cm(d['median_abs_error_m']), '6.2f')} "
                     f"{_shown(_cm(d['mean_abs_error_m']), '5.2f')} {_shown(d['within_1cm'], '5.2f')} "
                     f"{_shown(_cm(s['median_abs_error_m']), '5.2f')} {_shown(s['within_1cm'], '5.2f')} "
                     f"{_shown(m['translation_error_cm'], '5.2f')} {_shown(m['rotation_error_deg'], '5.1f')} "
                     f"{m['parts']:>5} {_shown(m['displacement_ratio'], '5.2f')} | {i['pushes']:>3} {rates}")
    c, o = result["closest"]["depth"], result["others"]["depth"]
    lines.append(f"identification pushes, depth median (cm): world of the closest hypothesis "
                 f"{_shown(_cm(c['median_abs_error_m']), '.2f')}, the others "
                 f"{_shown(_cm(o['median_abs_error_m']), '.2f')}")
    lines += [f"failed: scene {f['scene']}: {f['error']}" for f in result["failed"]]
    return "\n".join(lines)


def run_bench_predict(scenes: int = 10, seed: int = 0, steps: int = 3, json_out: str | Path | None = None,
                      progress: bool = True, width: int = 320, height: int = 240, resume: bool = False,
                      workers: int = 0, address: str | None = None, record_dir: str | Path | None = None,
                      segmenter=DEFAULT_SEGMENTER, topdown=DEFAULT_SEGMENTER) -> dict:
    """Run the benchmark on the embodied benchmark's ``scenes`` ambiguous scenes of ``seed`` (its episode seeds),
    ``steps`` eos pushes each, seen at ``width``×``height``. Prints the table; writes ``json_out`` and, scene by
    scene, its ``.jsonl`` (``resume``, ``workers``, ``address``, UncOS's ``segmenter`` / ``topdown``: as in
    :func:`~eos_pomdp.bench.scenes.scene_rows`);
    ``record_dir``: the arrays of every push with something to identify (:func:`push_row`), one ``.npz`` each, for
    ``eos-pomdp fit update``. Returns :func:`predict_result`."""
    if scenes < 1 or steps < 1:
        raise ConfigError("bench predict needs scenes >= 1 and steps >= 1")
    if record_dir is not None:
        check_output_folder(record_dir)
        record_dir = str(record_dir)
    run, rows = scene_rows(scenes, seed, width, height, progress, {"benchmark": "predict", "steps": steps},
                            functools.partial(_predict_scene, steps=steps, record_dir=record_dir), json_out, resume,
                            workers, address, segmenter, topdown)
    result = predict_result(run, rows)
    return report(result, format_predict(result), json_out)


def predict_result(run: dict, rows: list[dict]) -> dict:
    """The result of :func:`run_bench_predict` from its run line and scene rows, in scene order: ``{"scenes",
    "steps", "image", "failed"}`` with :func:`summarize_predict`'s figures and ``"rows"`` (per scene: "scene",
    "tags", "pushes" — the episode's, camera frame — and "steps", the raw figures of each push)."""
    ok = ran(rows)
    result = {"scenes": len(ok), "steps": run["steps"], "image": run["image"], "failed": failed(rows)}
    return result | summarize_predict(ok) | {"rows": ok}


__all__ = ["RANKINGS", "format_predict", "predict_result", "push_row", "run_bench_predict",
           "summarize_predict"]
