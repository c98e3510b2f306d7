"""The ``eos-pomdp bench BENCHMARK`` subcommands: their arguments, and the call into :mod:`eos_pomdp.bench`."""

from __future__ import annotations

import argparse
import json
from pathlib import Path

from eos_pomdp.cli.arguments import MAX_IMAGE_SIDE, MIN_IMAGE_SIDE, add_ray_options, add_weighting_option, whole


def _report(result: dict, path: str | None, title: str | None = None) -> None:
    """Print ``result`` as a table (unless ``title`` is None: the benchmark printed its own) and write it as JSON to
    ``path`` when given."""
    from eos_pomdp.bench.results import format_figures, write_json

    if title is not None:
        print(format_figures(result, title))
    if path:
        write_json(path, result)
        print(f"wrote {path}")


def _perception(args) -> dict:
    """UncOS's backends from the perception options, as the benchmarks take them."""
    from eos_pomdp.perception.learned import perception_from_args

    segmenter, topdown = perception_from_args(args)
    return {"segmenter": segmenter, "topdown": topdown}


def _bench_segment(args) -> None:
    from eos_pomdp.bench.segment import run_bench_segment
    from eos_pomdp.perception.uncos import UncOSConfig

    run_bench_segment(args.data, limit=args.limit, methods=args.methods, json_out=args.json, seed=args.seed,
                      config=UncOSConfig(weighting=args.weighting), progress=not args.quiet, resume=args.resume,
                      workers=args.workers, address=args.address, **_perception(args))


def _add_bench_segment(p: argparse.ArgumentParser) -> None:
    from eos_pomdp.perception.baselines import METHODS
    from eos_pomdp.perception.learned import add_backend_arguments

    p.add_argument("--data", required=True, help="dataset folder (this project's layout, OCID, or color/depth PNGs)")
    p.add_argument("--limit", type=whole(1), default=None, help="use only the first N images")
    p.add_argument("--methods", type=_csv(METHODS), default=None,
                   help=f"comma-separated methods (default all: {','.join(METHODS)})")
    p.add_argument("--seed", type=whole(0), default=0, help="UncOS seed (default 0)")
    add_weighting_option(p)
    _add_results(p)
    p.add_argument("--quiet", action="store_true", help="no progress bar")
    add_backend_arguments(p)


def _bench_belief(args) -> None:
    from eos_pomdp.bench.belief import DEFAULT_BATCHES, run_bench_belief, run_bench_belief_batch
    from eos_pomdp.errors import InputError

    if args.batch is None:
        if args.plot:
            raise InputError("--plot draws the throughput against the batch size: give --batch too")
        _report(run_bench_belief(repeats=args.repeats or 200, image_shape=args.image), args.json)
        return
    result = run_bench_belief_batch(args.batch or DEFAULT_BATCHES, repeats=args.repeats or 30,
                                    image_shape=args.image)
    _report(result, args.json)
    if args.plot:
        from eos_pomdp.viz.throughput import throughput_plot

        rows = result["batches"]
        curve = ([int(b) for b in rows], [r["beliefs_per_second"] for r in rows.values()])
        png = throughput_plot(args.plot, {"measured": curve}, f"belief step, jit(vmap), {result['device']}")
        print(f"wrote {png}")


def _image_size(text: str) -> tuple[int, int]:
    """``WxH`` (e.g. ``640x480``) as (height, width) in pixels."""
    w, sep, h = text.lower().partition("x")
    if not (sep and w.isdigit() and h.isdigit()
            and MIN_IMAGE_SIDE <= int(w) <= MAX_IMAGE_SIDE and MIN_IMAGE_SIDE <= int(h) <= MAX_IMAGE_SIDE):
        raise argparse.ArgumentTypeError(f"want WIDTHxHEIGHT of {MIN_IMAGE_SIDE} to {MAX_IMAGE_SIDE} pixels a side, "
                                         f"e.g. 640x480, got {text!r}")
    return int(h), int(w)


def _add_bench_belief(p: argparse.ArgumentParser) -> None:
    p.add_argument("--batch", type=whole(1), nargs="*", default=None, metavar="B",
                   help="measure the throughput (beliefs/s) of the step vmapped over batches of B beliefs instead "
                        "(default sizes without values: 1 4 16 64 256)")
    p.add_argument("--repeats", type=whole(1), default=None,
                   help="timed repetitions after compilation (default 200; 30 per batch size with --batch)")
    p.add_argument("--image", type=_image_size, default=(480, 640), metavar="WxH",
                   help="image size of the synthetic belief (default 640x480; a batch holds no image field)")
    p.add_argument("--json", default=None, metavar="OUT", help="write the results as JSON to OUT")
    p.add_argument("--plot", default=None, metavar="PNG", help="with --batch: draw beliefs/s against B (log-log)")


def _bench_planner(args) -> None:
    from eos_pomdp.bench.planner import run_bench_planner, run_bench_planner_sweep, sweep_curves
    from eos_pomdp.errors import InputError

    common = dict(worlds=args.worlds, repeats=args.repeats, seed=args.seed, collision=args.collision,
                  share=not args.no_share)
    if len(args.engine) == 1 and len(args.actions) == 1:
        if args.plot:
            raise InputError("--plot draws throughput against the batch: give several --actions or --engine")
        result = run_bench_planner(engine=args.engine[0], actions=args.actions[0], **common)
        _report(result, args.json, f"planner bench: one plan, {args.worlds} worlds × {args.actions[0]} pushes")
        return
    result = run_bench_planner_sweep(engines=args.engine, actions=args.actions, **common)
    print(f"  faster than every other engine from rows on: {result['faster_from_rows']}")
    _report(result, args.json)
    if args.plot:
        from eos_pomdp.viz.throughput import throughput_plot

        title = f"physics of one plan, {result['worlds']} worlds × pushes, {result['sim_steps']} steps"
        print(f"wrote {throughput_plot(args.plot, sweep_curves(result), title, unit='rollouts / s')}")


#: The physics engines' names (``eos_pomdp.models.ENGINES``' keys; spelled out so that parsing imports no JAX).
ENGINE_NAMES = ("auto", "mjx", "mjx-warp", "native")


def _add_bench_planner(p: argparse.ArgumentParser) -> None:
    p.add_argument("--worlds", type=whole(1), default=16,
                   help="hypothesis worlds simulated per push (default 16)")
    p.add_argument("--actions", type=whole(1), nargs="+", default=[32], metavar="K",
                   help="candidate pushes per plan (default 32); several: one run each, a throughput curve")
    p.add_argument("--engine", nargs="+", choices=ENGINE_NAMES, default=["native"],
                   help="physics engine(s): native MuJoCo (fast on a CPU), mjx (pure JAX), mjx-warp (MuJoCo Warp "
                        "under MJX, fast on a GPU; the gpu extra) or auto (by batch size and hardware); default "
                        "native; several: one run each")
    p.add_argument("--collision", choices=("mesh", "box"), default=None,
                   help="object collision shapes (default: mesh for native alone, box otherwise)")
    p.add_argument("--no-share", action="store_true",
                   help="simulate every (world, push) row, even rows that differ only in objects out of reach")
    p.add_argument("--repeats", type=whole(1), default=5, help="timed plans after warm-up (default 5)")
    p.add_argument("--seed", type=whole(0), default=0, help="seed of the candidate pushes (default 0)")
    p.add_argument("--json", default=None, metavar="OUT", help="write the results as JSON to OUT")
    p.add_argument("--plot", default=None, metavar="PNG",
                   help="with several --actions or --engine: rollouts/s against the batch, one curve per engine")


def _bench_tracking(args) -> None:
    from eos_pomdp.bench.tracking import run_tracking_bench

    result = run_tracking_bench(scenes=args.scenes, seed=args.seed, width=args.width, height=args.height)
    _report(result, args.json, f"tracking bench: {args.scenes} scenes, one push each")


def _add_bench_tracking(p: argparse.ArgumentParser) -> None:
    p.add_argument("--scenes", type=whole(1), default=10,
                   help="simulated scenes, one push each (default 10)")
    p.add_argument("--seed", type=whole(0), default=0, help="seed of the first scene (default 0)")
    p.add_argument("--width", type=whole(MIN_IMAGE_SIDE), default=640, help="image width (default 640)")
    p.add_argument("--height", type=whole(MIN_IMAGE_SIDE), default=480, help="image height (default 480)")
    p.add_argument("--json", default=None, metavar="OUT", help="write the results as JSON to OUT")


def _bench_embodied(args) -> None:
    from eos_pomdp.bench.embodied import run_bench_embodied
    from eos_pomdp.posterior import UpdateConfig

    update = UpdateConfig.for_observation(args.observation).with_settings(dict(args.set)) if args.set else None
    result = run_bench_embodied(scenes=args.scenes, seed=args.seed, steps=args.steps, methods=args.methods,
                                json_out=args.json, observation=args.observation, update=update,
                                panels_dir=args.panels,
                                progress=not args.quiet, width=args.width, height=args.height,
                                record_dir=args.record, resume=args.resume, task=args.task,
                                workers=args.workers, address=args.address, **_perception(args))
    _reliability_png(result, args.reliability or (args.json and Path(args.json).with_suffix(".reliability.png")))


def _reliability_png(result: dict, path) -> None:
    """Draw the region posteriors' reliability diagram of every method that has one to ``path`` (None: nothing)."""
    from eos_pomdp.eval.calibration import Reliability
    from eos_pomdp.viz.calibration import reliability_diagram

    diagrams = {f"{m} {kind}": Reliability.from_dict(r[key]) for m, r in result.get("methods", {}).items()
                for kind, key in (("weights", "reliability"), ("calibrated", "reliability_calibrated")) if r.get(key)}
    if path and diagrams:
        title = f"region posteriors: {result['scenes']} scenes, steps 0..{result['steps']}"
        print(f"wrote {reliability_diagram(path, diagrams, title)}")


def _update_setting(text: str) -> tuple[str, object]:
    """``FIELD=VALUE`` for a dotted field of :class:`~eos_pomdp.posterior.UpdateConfig` (``split.odds``,
    ``likelihood.depth.temperature``); VALUE parsed as JSON (numbers, null, strings, ``{}``)."""
    import dataclasses

    from eos_pomdp.posterior import UpdateConfig

    field, sep, value = text.partition("=")
    names = [f.name for f in dataclasses.fields(UpdateConfig)]
    if not sep or field.split(".")[0] not in names:
        raise argparse.ArgumentTypeError(f"want FIELD=VALUE with FIELD one of {','.join(names)} or a field of one "
                                         f"(step.field), got {text!r}")
    try:
        return field, json.loads(value)
    except json.JSONDecodeError:
        return field, value


def _bench_replay(args) -> None:
    from eos_pomdp.bench.embodied import replay_episodes
    from eos_pomdp.posterior import UpdateConfig

    replay_episodes(args.frames, update=UpdateConfig().with_settings(dict(args.set)), json_out=args.json,
                    progress=not args.quiet)


def _add_bench_replay(p: argparse.ArgumentParser) -> None:
    p.add_argument("--frames", required=True, metavar="DIR", help="episodes recorded by bench embodied --record DIR")
    _add_update_settings(p, "the replay's update config (repeatable, in order)")
    p.add_argument("--json", default=None, metavar="OUT", help="write the results as JSON to OUT")
    p.add_argument("--quiet", action="store_true", help="no progress bar")


def _add_update_settings(p: argparse.ArgumentParser, what: str) -> None:
    p.add_argument("--set", type=_update_setting, action="append", default=[], metavar="FIELD=VALUE",
                   help=f"an UpdateConfig field of {what}, e.g. coherence.rigid_gain=4, forget=null (a step off), "
                        "likelihood={} (a step on, its defaults)")


def _bench_pushes(args) -> None:
    from eos_pomdp.bench.oracle import run_bench_pushes

    run_bench_pushes(scenes=args.scenes, seed=args.seed, step=args.step, randoms=args.randoms, json_out=args.json,
                     progress=not args.quiet, width=args.width, height=args.height, resume=args.resume,
                     workers=args.workers, address=args.address, **_perception(args))


def _add_embodied_scenes(p: argparse.ArgumentParser) -> None:
    """The arguments bench embodied, pushes, oracle and predict share: the embodied benchmark's scenes, image, output
    and UncOS's backends."""
    from eos_pomdp.perception.learned import add_backend_arguments

    p.add_argument("--scenes", type=whole(1), default=40, help="ambiguous simulated scenes (default 40)")
    p.add_argument("--seed", type=whole(0), default=0,
                   help="seed of the first scene and of every episode (default 0)")
    p.add_argument("--width", type=whole(MIN_IMAGE_SIDE), default=320,
                   help="image width in pixels (default 320)")
    p.add_argument("--height", type=whole(MIN_IMAGE_SIDE), default=240,
                   help="image height in pixels (default 240)")
    _add_results(p)
    p.add_argument("--quiet", action="store_true", help="no progress bar")
    add_backend_arguments(p)


def _add_results(p: argparse.ArgumentParser) -> None:
    """``--json OUT`` (the summary; every scene's figures also go to OUT's .jsonl as it finishes), ``--resume``, and
    where the scenes run: ``--workers N`` / ``--address ADDR`` (Ray, :mod:`eos_pomdp.bench.distributed`)."""
    p.add_argument("--json", default=None, metavar="OUT",
                   help="write the results as JSON to OUT, and one line per scene to OUT's .jsonl as it finishes")
    p.add_argument("--resume", action="store_true",
                   help="with --json: keep the scenes already in OUT's .jsonl (same arguments) and run the others")
    add_ray_options(p)


def _bench_merge(args) -> None:
    from eos_pomdp.bench.merge import merge_results

    result = merge_results(args.parts, json_out=args.json, shards=args.shards)
    if args.json:
        print(f"wrote {args.json}")
        _reliability_png(result, Path(args.json).with_suffix(".reliability.png"))


def _add_bench_merge(p: argparse.ArgumentParser) -> None:
    p.add_argument("parts", nargs="+", metavar="PART.jsonl",
                   help="per-scene results of runs with the same arguments (PART.json names the .jsonl beside it)")
    p.add_argument("--json", default=None, metavar="OUT",
                   help="write the merged summary as JSON to OUT and the merged rows to OUT's .jsonl (and, for bench "
                        "embodied, the reliability diagram to OUT's .reliability.png)")
    p.add_argument("--shards", action="store_true",
                   help="pool runs that differ only in --seed and --scenes (e.g. the report shards of Table II); "
                        "scenes are then named [seed, scene]")


def _bench_compare(args) -> None:
    from eos_pomdp.bench.compare import compare, format_comparison

    result = compare(args.a, args.b, tolerance=args.tolerance)
    print(format_comparison(result, args.a, args.b))
    if not result.identical:
        raise SystemExit(1)


def _add_bench_compare(p: argparse.ArgumentParser) -> None:
    p.add_argument("a", metavar="A.json", help="a result file (its per-scene .jsonl beside it is compared too)")
    p.add_argument("b", metavar="B.json", help="the result file to compare it with")
    p.add_argument("--tolerance", type=float, default=0.0,
                   help="numbers closer than this (absolute) count as equal (default 0: exactly equal)")


def _add_bench_pushes(p: argparse.ArgumentParser) -> None:
    _add_embodied_scenes(p)
    p.add_argument("--step", type=whole(0), default=0,
                   help="the push whose choice is judged: eos makes the pushes before it (default 0, the first)")
    p.add_argument("--randoms", type=whole(0), default=8,
                   help="random pushes executed per scene (default 8)")


def _bench_oracle(args) -> None:
    from eos_pomdp.bench.oracle import run_bench_oracle

    run_bench_oracle(scenes=args.scenes, seed=args.seed, steps=args.steps, randoms=args.randoms, json_out=args.json,
                     progress=not args.quiet, width=args.width, height=args.height, resume=args.resume,
                     workers=args.workers, address=args.address, **_perception(args))


def _add_bench_oracle(p: argparse.ArgumentParser) -> None:
    _add_embodied_scenes(p)
    p.add_argument("--steps", type=whole(0), default=3, help="pushes per episode (default 3)")
    p.add_argument("--randoms", type=whole(0), default=0,
                   help="random pushes executed beside the planner's candidates at each push (default 0)")


def _bench_headroom(args) -> None:
    from eos_pomdp.bench.headroom import run_bench_headroom

    run_bench_headroom(scenes=args.scenes, seed=args.seed, json_out=args.json, progress=not args.quiet,
                       width=args.width, height=args.height, resume=args.resume, workers=args.workers,
                       address=args.address, **_perception(args))


def _bench_predict(args) -> None:
    from eos_pomdp.bench.predict import run_bench_predict

    run_bench_predict(scenes=args.scenes, seed=args.seed, steps=args.steps, json_out=args.json,
                      progress=not args.quiet, width=args.width, height=args.height, resume=args.resume,
                      workers=args.workers, address=args.address, record_dir=args.record, **_perception(args))


def _add_bench_predict(p: argparse.ArgumentParser) -> None:
    _add_embodied_scenes(p)
    p.add_argument("--steps", type=whole(0), default=3, help="pushes per episode (default 3)")
    p.add_argument("--record", default=None, metavar="DIR",
                   help="save the arrays of every push with something to identify in DIR, one .npz each, for "
                        "eos-pomdp fit update")


def _add_bench_embodied(p: argparse.ArgumentParser) -> None:
    from eos_pomdp.loop import POLICIES
    from eos_pomdp.posterior import OBSERVATIONS

    _add_embodied_scenes(p)
    p.add_argument("--steps", type=whole(0), default=3, help="pushes per episode (default 3)")
    default = ("eos", "random", "final_frame")
    p.add_argument("--methods", type=_csv(tuple(POLICIES)), default=default,
                   help=f"comma-separated policies of {','.join(POLICIES)} (default {','.join(default)}; eos_task "
                        "needs --task)")
    p.add_argument("--task", choices=("target",), default=None,
                   help="target: a target object per scene (the ground-truth object most inside the first look's "
                        "uncertain regions), pointed at by one pixel in every frame; eos_task plans for it (and "
                        "makes no push its plan says is not worth making), and every method reports target_F, the F "
                        "of the predicted object under the pixel")
    p.add_argument("--observation", choices=tuple(OBSERVATIONS), default="rigidity",
                   help="what the update reads after a push: rigidity scores (default), the depth likelihood, "
                        "or both")
    _add_update_settings(p, "the update's config (repeatable, in order, over --observation's)")
    p.add_argument("--panels", default=None, metavar="DIR", help="save per-step PNG panels of a few scenes in DIR")
    p.add_argument("--record", default=None, metavar="DIR",
                   help="save every episode of the first method in DIR (frames, pushes) for bench replay")
    p.add_argument("--reliability", default=None, metavar="PNG",
                   help="draw the region posteriors' reliability diagram to PNG (default with --json OUT: "
                        "OUT's .reliability.png)")


def _bench_scaling(args) -> None:
    from eos_pomdp.bench.scaling import run_bench_scaling, speedup_curve
    from eos_pomdp.errors import InputError

    if args.plot and len([n for n in args.workers if n >= 1]) < 2:
        raise InputError("--plot draws the speed-up against the workers: give two or more --workers counts >= 1")
    result = run_bench_scaling(tuple(args.workers), scenes=args.scenes, seed=args.seed, steps=args.steps,
                               methods=args.methods, width=args.width, height=args.height,
                               warmup=not args.no_warmup, runs_dir=args.runs, progress=not args.quiet)
    _report(result, args.json)
    if args.plot:
        from eos_pomdp.viz.throughput import speedup_plot

        workers, speedup, ceilings = speedup_curve(result)
        title = f"bench embodied, {result['scenes']} scenes, {result['cpus']} CPUs"
        print(f"wrote {speedup_plot(args.plot, workers, speedup, title, ceilings)}")
    if not result["identical"]:
        raise SystemExit("error: the per-scene rows differ between worker counts (see the JSON's differences)")


def _add_bench_scaling(p: argparse.ArgumentParser) -> None:
    from eos_pomdp.loop import POLICIES

    p.add_argument("--workers", type=whole(0), nargs="+", default=[1, 4, 8, 16], metavar="N",
                   help="Ray worker counts, one timed run each, in this order (0: this process, without Ray; "
                        "default 1 4 8 16); the speed-up is against the fewest")
    p.add_argument("--scenes", type=whole(1), default=32,
                   help="ambiguous simulated scenes per run (default 32)")
    p.add_argument("--seed", type=whole(0), default=0,
                   help="seed of the first scene and of every episode (default 0)")
    p.add_argument("--steps", type=whole(0), default=3, help="pushes per episode (default 3)")
    p.add_argument("--methods", type=_csv(tuple(POLICIES)), default=("eos",),
                   help=f"comma-separated policies of {','.join(POLICIES)} (default eos)")
    p.add_argument("--width", type=whole(MIN_IMAGE_SIDE), default=320,
                   help="image width in pixels (default 320)")
    p.add_argument("--height", type=whole(MIN_IMAGE_SIDE), default=240,
                   help="image height in pixels (default 240)")
    p.add_argument("--no-warmup", action="store_true",
                   help="no warm-up run before the timed ones (the compilation cache may then be cold)")
    p.add_argument("--runs", default=None, metavar="DIR",
                   help="keep each run's result file and per-scene rows in DIR (workersN.json, .jsonl)")
    p.add_argument("--json", default=None, metavar="OUT", help="write the results as JSON to OUT")
    p.add_argument("--plot", default=None, metavar="PNG", help="draw the speed-up against the workers to PNG")
    p.add_argument("--quiet", action="store_true", help="no progress bars")


def _csv(choices):
    def parse(text: str) -> tuple[str, ...]:
        names = tuple(t.strip() for t in text.split(",") if t.strip())
        unknown = [n for n in names if n not in choices]
        if unknown or not names:
            raise argparse.ArgumentTypeError(f"{'unknown ' + str(unknown) if unknown else 'no name'}; choose one or "
                                             f"more of {','.join(choices)}")
        return names

    return parse


BENCHES = {
    "segment": ("single-image segmentation quality (the paper's Table I)", _add_bench_segment, _bench_segment),
    "belief": ("time of belief scoring, most-likely and reweighting; with --batch, beliefs/s over batches",
               _add_bench_belief, _bench_belief),
    "tracking": ("mask tracking accuracy and time between frames around a push", _add_bench_tracking,
                 _bench_tracking),
    "embodied": ("segmentation quality after 0..K pushes: EOS vs random vs final frame (the paper's Table II)",
                 _add_bench_embodied, _bench_embodied),
    "planner": ("time of one plan: every candidate push simulated in every world", _add_bench_planner,
                _bench_planner),
    "replay": ("recorded embodied episodes replayed through an update configuration, push for push",
               _add_bench_replay, _bench_replay),
    "pushes": ("one push choice judged: every candidate the planner weighed, and random pushes, executed",
               _add_bench_pushes, _bench_pushes),
    "oracle": ("a reference, not a policy: at each push the candidate whose executed outcome scores best is kept",
               _add_bench_oracle, _bench_oracle),
    "headroom": ("the most that pushes could gain: the first looks' F_n against that of the scenes read whole",
                 _add_embodied_scenes, _bench_headroom),
    "predict": ("world-model fidelity: every simulated world's predicted depth and motion after each executed push "
                "against the observed ones, and identification of the world closest to the ground truth",
                _add_bench_predict, _bench_predict),
    "scaling": ("wall time of bench embodied against the number of Ray workers: speed-up, identical rows",
                _add_bench_scaling, _bench_scaling),
    "compare": ("the figures of two result files side by side, timings ignored (exit 1 when one differs)",
                _add_bench_compare, _bench_compare),
    "merge": ("partial runs of one benchmark (same arguments, or shards of several seeds) merged into one summary",
              _add_bench_merge, _bench_merge),
}


def add_bench(p: argparse.ArgumentParser) -> None:
    """The ``bench BENCHMARK`` subcommands on ``p``."""
    sub = p.add_subparsers(dest="bench", metavar="BENCHMARK", required=True)
    for name, (help_text, add_arguments, _) in BENCHES.items():
        add_arguments(sub.add_parser(name, help=help_text, description=help_text))


def run_bench(args) -> None:
    """Run the benchmark ``args.bench`` with its parsed arguments."""
    BENCHES[args.bench][2](args)
