"""The command line: ``eos-pomdp <command> ...`` (argument parsing only; the work is done in :mod:`eos_pomdp.bench`).
The ``bench`` subcommands are in :mod:`.bench`.

An error of the library (:class:`~eos_pomdp.errors.EOSError`) is one line on stderr, ``error: <ClassName>:
<message>``, and the exit code of its class (:data:`eos_pomdp.errors.EXIT_CODES`); Ctrl-C is ``error: interrupted``
and exit code 130; ``--debug`` shows the traceback instead. Output locations are checked before the work starts,
and every file is written atomically (:mod:`eos_pomdp.io`), so a failed or interrupted run leaves no partial file."""

from __future__ import annotations

import argparse
import dataclasses
import json
import logging
import sys

from eos_pomdp import __version__
from eos_pomdp.cli.arguments import MIN_IMAGE_SIDE, add_ray_options, add_weighting_option, whole
from eos_pomdp.cli.bench import add_bench, run_bench
from eos_pomdp.errors import INTERRUPTED, ConfigError, EOSError, exit_code
from eos_pomdp.io import check_output_file, check_output_folder


# -- commands ------------------------------------------------------------------------------------------------
def _shapes(scene, args):
    """``scene`` with the shares of open containers and flat objects that the command line gives."""
    given = {k: v for k, v in (("p_hollow", args.hollow_share), ("p_flat", args.flat_share)) if v is not None}
    return dataclasses.replace(scene, **given)


def _one_width(args, name: str) -> int:
    """The one width that ``--NAME K K`` gives every view of a ``--randomized`` set (0 without it)."""
    given = getattr(args, name)
    if given is None:
        return 0
    if given[0] != given[1]:
        raise ConfigError(f"--randomized draws one width for every view: give --{name} K K, got {given[0]} {given[1]}")
    return given[0]


def _sim_dataset(args) -> None:
    if args.train:
        from eos_pomdp.bench.sim_dataset import write_training_data
        from eos_pomdp.sim.randomize import TRAINING_SCENES, TrainingDataConfig

        config = TrainingDataConfig(views=args.views, width=args.width or 320, height=args.height or 240,
                                    p_plain=args.plain_share, p_benchmark=args.benchmark_share,
                                    scene=_shapes(TRAINING_SCENES, args),
                                    **({} if args.flying is None else {"flying_px": tuple(args.flying)}),
                                    **({} if args.skirts is None else {"skirt_px": tuple(args.skirts)}),
                                    **({} if args.correlated_share is None
                                       else {"correlated_fraction": tuple(args.correlated_share)}))
        summary = write_training_data(args.out, args.scenes, args.seed, workers=args.workers, address=args.address,
                                      config=config, progress=not args.quiet)
    elif args.randomized:
        from eos_pomdp.bench.sim_dataset import write_randomized_dataset
        from eos_pomdp.sim.randomize import RANDOMIZED_SCENES

        summary = write_randomized_dataset(args.out, scenes=args.scenes, seed=args.seed, width=args.width or 640,
                                           height=args.height or 480, scene=_shapes(RANDOMIZED_SCENES, args),
                                           flying_px=_one_width(args, "flying"),
                                           skirt_px=_one_width(args, "skirts"), progress=not args.quiet)
    else:
        from eos_pomdp.bench.sim_dataset import write_sim_dataset

        summary = write_sim_dataset(args.out, scenes=args.scenes, seed=args.seed, width=args.width or 640,
                                    height=args.height or 480, noise=not args.no_noise, ambiguous=args.ambiguous,
                                    pushes=args.pushes, progress=not args.quiet)
    print(json.dumps(summary, indent=1))


def _add_sim_dataset(p: argparse.ArgumentParser) -> None:
    p.add_argument("--scenes", type=whole(1), default=20, help="number of scenes (default 20)")
    p.add_argument("--seed", type=whole(0), default=0,
                   help="seed of the first scene; scene i uses seed+i (default 0)")
    p.add_argument("--out", required=True, help="output folder (rgb/, depth/, label/, camera.json, scenes.json)")
    p.add_argument("--width", type=whole(MIN_IMAGE_SIDE), default=None,
                   help="image width in pixels (default 640; 320 with --train)")
    p.add_argument("--height", type=whole(MIN_IMAGE_SIDE), default=None,
                   help="image height in pixels (default 480; 240 with --train)")
    p.add_argument("--no-noise", action="store_true", help="render depth without the sensor-noise model")
    kind = p.add_mutually_exclusive_group()
    kind.add_argument("--train", action="store_true",
                      help="domain-randomised training views for the segmentation network, as .npz shards "
                           "(use fitting seeds: docs/seeds.md)")
    kind.add_argument("--randomized", action="store_true",
                      help="one domain-randomised view per scene (the training views' look) in the dataset layout: a "
                           "held-out set closer to real images (use development or report seeds)")
    kind.add_argument("--ambiguous", action="store_true",
                      help="the scenes of bench embodied --seed S (flush, stacked or two-part objects), each its "
                           "episode's first frame (use --width 320 --height 240 for its images)")
    p.add_argument("--pushes", type=whole(0), default=0, metavar="K",
                   help="each scene's frame after K random pushes (the frames a robot sees after pushing; "
                        "default 0)")
    p.add_argument("--views", type=whole(1), default=8,
                   help="with --train: views rendered per settled scene (default 8)")
    add_ray_options(p, "the shards", "with --train: ", "; they write to --out on their machine (a shared folder)")
    p.add_argument("--plain-share", type=float, default=0.0,
                   help="with --train: share of scenes drawn plain, with the benchmark's object sizes on its table "
                        "and nothing beyond it (default 0)")
    p.add_argument("--benchmark-share", type=float, default=0.0, metavar="P",
                   help="with --train: share of scenes drawn and seen as bench embodied draws and sees them (its "
                        "look, not randomised), before and after each of three random pushes (default 0)")
    p.add_argument("--correlated-share", type=float, nargs=2, default=None, metavar=("LO", "HI"),
                   help="with --train: range of the share of each view's depth noise that is spatially correlated, "
                        "as on the real sensor (default: TrainingDataConfig's, 0.8 1; 0 0: white noise, as in the "
                        "benchmark's scenes)")
    p.add_argument("--flying", type=whole(0), nargs=2, default=None, metavar=("LO", "HI"),
                   help="with --train: range of the width in pixels of each view's band of flying pixels, points "
                        "hanging behind an object's outline as on the real sensor (default 0 0: none); with "
                        "--randomized: K K, every view's width")
    p.add_argument("--skirts", type=whole(0), nargs=2, default=None, metavar=("LO", "HI"),
                   help="with --train: range of the width in pixels of each view's skirts, the depth ramping down "
                        "from an object's outline to what lies behind it as on the real sensor (default 0 0: none); "
                        "with --randomized: K K, every view's width")
    p.add_argument("--hollow-share", type=float, default=None, metavar="P",
                   help="with --train or --randomized: probability that a can or bowl is an open container whose "
                        "inside shows (default: 0.5 with --train, 0 with --randomized)")
    p.add_argument("--flat-share", type=float, default=None, metavar="P",
                   help="with --train or --randomized: probability that a single object is thin and flat, 3-12 mm "
                        "at scale 1 (default: 0.08 with --train, 0 with --randomized)")
    p.add_argument("--quiet", action="store_true", help="no progress bar")


def _train(args) -> None:
    from eos_pomdp.perception.net.model import NetConfig
    from eos_pomdp.perception.net.train import TrainConfig, train

    given = {k: getattr(args, k) for k in ("steps", "batch", "lr", "snapshot_every", "seam_weight")
             if getattr(args, k) is not None}
    config = TrainConfig(seed=args.seed, **given)
    limit = None if args.minutes is None else 60.0 * args.minutes
    from pathlib import Path

    from eos_pomdp.viz.training import loss_curves

    summary = train(args.data, args.out, config, NetConfig(), init=args.init, time_limit_s=limit,
                    progress=not args.quiet)
    summary["loss_png"] = str(loss_curves(Path(args.out) / "loss.jsonl", Path(args.out) / "loss.png"))
    print(json.dumps(summary, indent=1))


def _add_train(p: argparse.ArgumentParser) -> None:
    p.add_argument("model", choices=("segmenter",), help="what to train: the RGB-D segmentation network")
    p.add_argument("--data", required=True, help="folder of training shards (eos-pomdp sim-dataset --train)")
    p.add_argument("--out", required=True,
                   help="output folder: segnet.safetensors, loss.jsonl and train_state.eqx (a run resumes from it)")
    p.add_argument("--seed", type=whole(0), default=0, help="initialisation and batch seed (default 0)")
    p.add_argument("--steps", type=whole(1), default=None,
                   help="total optimiser steps (default: TrainConfig's)")
    p.add_argument("--batch", type=whole(1), default=None, help="images per step (default: TrainConfig's)")
    p.add_argument("--lr", type=float, default=None, help="peak learning rate (default: TrainConfig's)")
    p.add_argument("--minutes", type=float, default=None, help="stop after this long (a later run resumes)")
    p.add_argument("--snapshot-every", type=whole(1), default=None, metavar="N",
                   help="also write the weights every N steps (segnet_stepN.safetensors), to choose a step on "
                        "development data")
    p.add_argument("--init", default=None, metavar="WEIGHTS",
                   help="start from these weights (.safetensors: fine-tuning) instead of a random initialisation")
    p.add_argument("--seam-weight", type=float, default=None, metavar="W",
                   help="extra weight in the centre loss of an object's pixels beside another object's "
                        "(default: TrainConfig's, 0)")
    p.add_argument("--quiet", action="store_true", help="no progress bar")


def _blend_weights(args) -> None:
    from eos_pomdp.perception.net.weights import blend_weights, weights_checksum

    check_output_file(args.weights_file, "--out")
    out = blend_weights(args.start, args.end, args.alpha, args.weights_file)
    print(json.dumps({"out": str(out), "alpha": args.alpha, "sha256": weights_checksum(out)}, indent=1))


def _add_blend_weights(p: argparse.ArgumentParser) -> None:
    p.add_argument("--start", default=None, metavar="WEIGHTS",
                   help="the weights a fine-tuning started from (default: the shipped ones)")
    p.add_argument("--end", required=True, metavar="WEIGHTS", help="the fine-tuned weights (.safetensors)")
    p.add_argument("--alpha", type=float, required=True, help="the share of --end: (1 - alpha)·start + alpha·end")
    p.add_argument("--out", dest="weights_file", required=True, help="the blended weights (.safetensors)")


def _fit(args) -> None:
    from eos_pomdp.io import atomic_write_json

    check_output_file(args.fit_file, "--out")
    fits = {"calibration": _fit_calibration, "update": _fit_update, "mask-quality": _fit_mask_quality}
    content = fits[args.model](args)
    atomic_write_json(args.fit_file, content)
    shown = ("likelihood", "calibration", "score", "before", "after", "held_out", "fit")
    print(json.dumps({k: content[k] for k in shown if k in content} | {"out": args.fit_file}, indent=1))


def _fit_update(args) -> dict:
    from eos_pomdp.errors import InputError
    from eos_pomdp.posterior.fit import fit_update

    if not args.episodes or args.run_files:
        raise InputError("fit update takes --episodes DIR (pushes of bench predict --record), not --runs")
    if args.check and len(args.check) > 1:
        raise InputError("fit update checks on one folder of recorded pushes (--check DIR)")
    return fit_update(args.episodes, args.observation, steps=args.steps, lr=args.lr,
                      check=args.check[0] if args.check else None)


def _fit_mask_quality(args) -> dict:
    from eos_pomdp.errors import InputError
    from eos_pomdp.perception.net.quality import fit_mask_quality_on

    if not args.data or args.episodes or args.run_files:
        raise InputError("fit mask-quality takes --data DIR ... (labelled images of fitting seeds)")
    return fit_mask_quality_on(args.data, weights=args.weights, threshold=args.iou, check=args.check,
                               short_votes=args.short_votes, progress=not args.quiet)


def _fit_calibration(args) -> dict:
    from pathlib import Path

    from eos_pomdp.belief.reading_confidence import CALIBRATION_FORMAT_VERSION, fit_reading_calibration
    from eos_pomdp.bench.embodied import calibration_pairs
    from eos_pomdp.errors import InputError
    from eos_pomdp.eval.calibration import calibrated_figures

    if not args.run_files or args.episodes:
        raise InputError("fit calibration takes --runs FILE.jsonl ... (bench embodied rows), not --episodes")
    p, hit, _, scenes, segmenter = calibration_pairs(args.run_files, args.methods)
    calibration, fitted = fit_reading_calibration(p, hit, args.score)

    def figures(p, hit) -> dict:
        out = calibrated_figures(p, hit, calibration)
        return {"pairs": out["calibration_pairs"]} | {k: out[k] for k in ("ece", "brier", "ece_calibrated",
                                                                         "brier_calibrated")}

    content = {"version": CALIBRATION_FORMAT_VERSION,
               "calibration": {"slope": calibration.slope, "offset": calibration.offset},
               "score": fitted["score"], "before": fitted["before"], "after": fitted["after"],
               "fitted_on": {"runs": [Path(r).name for r in args.run_files], "segmenter": segmenter,
                             "methods": list(args.methods), "scenes": scenes} | figures(p, hit)}
    if args.check:
        p_check, hit_check, method, *_ = calibration_pairs(args.check, args.methods)
        # null for a method without pairs in these runs (final_frame keeps no belief)
        by_method = {m: figures(p_check[method == m], hit_check[method == m]) if (method == m).any() else None
                     for m in args.methods}
        content["held_out"] = ({"runs": [Path(r).name for r in args.check]} | figures(p_check, hit_check)
                               | {"by_method": by_method})
    return content


def _add_fit(p: argparse.ArgumentParser) -> None:
    from eos_pomdp.belief.reading_confidence import SCORES
    from eos_pomdp.posterior.fit import BASES

    p.add_argument("model", choices=("update", "calibration", "mask-quality"),
                   help="what to fit: the update's depth observation model (noise scale, outliers, temperature), "
                        "the calibration of the region posteriors' weights (the belief's reading confidence), or "
                        "the network's cluster quality (the probability that a cluster is one whole object)")
    p.add_argument("--data", nargs="+", default=None, metavar="DIR",
                   help="mask-quality: labelled image datasets of fitting seeds (eos-pomdp sim-dataset)")
    p.add_argument("--weights", default=None, metavar="PATH",
                   help="mask-quality: the network's weights (default: the shipped ones)")
    p.add_argument("--iou", type=float, default=None,
                   help="mask-quality: the IoU with its object at which a cluster counts as one (default 0.7)")
    p.add_argument("--short-votes", type=float, nargs=2, default=None, metavar=("GAIN", "CAP"),
                   help="mask-quality: read each image twice, as it is and with the network's centre offsets scaled "
                        "by GAIN and capped at CAP metres, as they fall short on real images (the shipped fit: "
                        "0.85 0.05)")
    p.add_argument("--quiet", action="store_true", help="no progress bar")
    p.add_argument("--episodes", default=None, metavar="DIR",
                   help="update: pushes recorded on fitting seeds by eos-pomdp bench predict --record DIR")
    p.add_argument("--runs", dest="run_files", nargs="+", default=None, metavar="FILE.jsonl",
                   help="calibration: per-scene files of eos-pomdp bench embodied runs on fitting seeds")
    p.add_argument("--methods", type=lambda t: tuple(t.split(",")), default=("eos", "random"),
                   help="calibration: the methods whose region posteriors are fitted (default eos,random)")
    p.add_argument("--out", dest="fit_file", required=True, metavar="FILE", help="the fitted parameters (JSON)")
    p.add_argument("--observation", choices=tuple(BASES), default="likelihood",
                   help="update: the ranking fitted, the likelihood with the prior (default), or with the rigidity "
                        "update (both)")
    p.add_argument("--check", default=None, nargs="+", metavar="PATH",
                   help="development data, scored with the fit too: recorded pushes (update: one DIR), per-scene "
                        "files (calibration) or labelled image datasets (mask-quality)")
    p.add_argument("--score", choices=SCORES, default=SCORES[0],
                   help="calibration: the proper scoring rule the map is fitted by (default brier)")
    p.add_argument("--steps", type=whole(1), default=300,
                   help="update: Adam steps on all pushes at once (default 300)")
    p.add_argument("--lr", type=float, default=0.05, help="update: Adam's learning rate (default 0.05)")


def _segment(args) -> None:
    from eos_pomdp.perception.learned import perception_from_args
    from eos_pomdp.perception.uncos import UncOSConfig
    from eos_pomdp.bench.segment_image import run_segment

    segmenter, topdown = perception_from_args(args)
    summary = run_segment(args.rgb, args.depth, args.camera, args.out, segmenter=segmenter, topdown=topdown,
                          seed=args.seed, config=UncOSConfig(raise_on_empty=True, weighting=args.weighting))
    print(json.dumps(summary, indent=1, default=str))


def _add_segment(p: argparse.ArgumentParser) -> None:
    from eos_pomdp.perception.learned import add_backend_arguments

    p.add_argument("--rgb", required=True, help="colour image (PNG/JPEG, H×W×3)")
    p.add_argument("--depth", required=True, help="depth image: 16-bit PNG in depth units (camera.json depth_scale)")
    p.add_argument("--camera", required=True, help="camera JSON: fx, fy, cx, cy, width, height, depth_scale")
    p.add_argument("--out", default=".", help="output folder for the overlay PNG and the JSON summary (default .)")
    p.add_argument("--seed", type=whole(0), default=0, help="UncOS seed (default 0)")
    add_weighting_option(p)
    add_backend_arguments(p)


def _demo(args) -> None:
    from eos_pomdp.bench.demo import format_summary, run_demo

    print(format_summary(run_demo(args.out, seed=args.seed, steps=args.steps, width=args.width, height=args.height,
                                  progress=not args.quiet)))


def _add_demo(p: argparse.ArgumentParser) -> None:
    p.add_argument("--seed", type=whole(0), default=0, help="scene and planner seed (default 0)")
    p.add_argument("--out", default="out/demo", help="output folder for the pictures (default out/demo)")
    p.add_argument("--steps", type=whole(0), default=3, help="pushes (default 3)")
    p.add_argument("--width", type=whole(MIN_IMAGE_SIDE), default=640, help="image width (default 640)")
    p.add_argument("--height", type=whole(MIN_IMAGE_SIDE), default=480, help="image height (default 480)")
    p.add_argument("--quiet", action="store_true", help="no progress bar")


COMMANDS = {
    "demo": ("the main job: a simulated ambiguous scene, UncOS, then EOS pushes, with pictures",
             _add_demo, _demo),
    "sim-dataset": ("write a simulated tabletop dataset with ground-truth labels", _add_sim_dataset, _sim_dataset),
    "segment": ("segment one RGB-D image with UncOS: overlay PNG and JSON summary", _add_segment, _segment),
    "train": ("train the segmentation network on simulated views (resumable)", _add_train, _train),
    "blend-weights": ("blend a fine-tuned segmentation network with its start in weight space",
                      _add_blend_weights, _blend_weights),
    "fit": ("fit the update's observation model by maximum likelihood on recorded pushes", _add_fit, _fit),
    "bench": ("benchmarks with JSON output", add_bench, run_bench),
}


def build_parser(command: str | None = None) -> argparse.ArgumentParser:
    """The parser; only ``command``'s arguments are defined (building a command's arguments imports what it needs,
    so ``eos-pomdp --help`` stays quick); ``command=None`` defines every command's."""
    parser = argparse.ArgumentParser(
        prog="eos-pomdp",
        description="Embodied uncertainty-aware segmentation of unknown tabletop objects (UncOS + EOS).",
    )
    parser.add_argument("--debug", action="store_true", help="show full tracebacks and debug logging")
    parser.add_argument("--version", action="version", version=f"eos-pomdp {__version__}")
    sub = parser.add_subparsers(dest="command", metavar="COMMAND", required=True)
    for name, (help_text, add_arguments, _) in COMMANDS.items():
        p = sub.add_parser(name, help=help_text, description=help_text)
        if command is None or name == command:
            add_arguments(p)
    return parser


#: Arguments that name what a command writes: folders, and files (checked before the work starts).
OUTPUT_FOLDERS = ("out", "panels", "record", "runs")
OUTPUT_FILES = ("json", "reliability", "plot")


def _check_outputs(args: argparse.Namespace) -> None:
    for names, check in ((OUTPUT_FOLDERS, check_output_folder), (OUTPUT_FILES, check_output_file)):
        for name in names:
            if getattr(args, name, None) is not None:
                check(getattr(args, name), f"--{name}")


def main(argv: list[str] | None = None) -> int:
    """Run ``eos-pomdp`` with ``argv`` (default ``sys.argv[1:]``); returns the exit code (argparse exits with 2 on
    a usage error)."""
    argv = sys.argv[1:] if argv is None else list(argv)
    first = next((a for a in argv if not a.startswith("-")), "")  # the global flags take no values
    debug = "--debug" in argv  # until the arguments are parsed
    try:
        args = build_parser(first if first in COMMANDS else "").parse_args(argv)
        debug = args.debug
        logging.basicConfig(level=logging.DEBUG if debug else logging.WARNING,
                            format="%(levelname)s %(name)s: %(message)s")
        _check_outputs(args)
        COMMANDS[args.command][2](args)
    except EOSError as e:
        if debug:
            raise
        message = " ".join(str(e).split())  # one line
        print(f"error: {type(e).__name__}: {message}", file=sys.stderr)
        return exit_code(e)
    except KeyboardInterrupt:
        if debug:
            raise
        print("error: interrupted", file=sys.stderr)
        return INTERRUPTED
    return 0


if __name__ == "__main__":
    sys.exit(main())
