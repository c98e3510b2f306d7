"""Choosing the perception and tracking backends by name, from keyword options or the command line.

The CLI flags (:func:`add_backend_arguments`) map onto the registries: ``--segmenter net|embedded|sam|sam2`` with
``--checkpoint PATH`` (with ``--mask-quality FILE`` for the network's cluster scores) and ``--model-config CFG``
(``SEGMENTERS[name](checkpoint=..., model_config=...)``),
``--topdown net|embedded|grounded`` with ``--detector PATH`` (``DETECTORS["grounded"](detector=..., segmenter=<the
segmenter above>)``), the generator's ``--points-per-side``, ``--pred-iou-thresh``,
``--stability-score-thresh``, ``--min-mask-region-area`` and ``--max-background-fraction``
(:class:`~.common.GeneratorConfig` / :class:`~.common.PromptConfig` fields),
``--tracker flow|sam2`` (``TRACKERS[name](checkpoint=..., model_config=...)``, reusing ``--checkpoint``), and
``--device auto|cpu|cuda[:N]``. Nothing here imports torch.
"""

from __future__ import annotations

import argparse

from eos_pomdp.errors import ConfigError
from eos_pomdp.perception.base import DEFAULT_SEGMENTER, DETECTORS, SEGMENTERS

LEARNED_SEGMENTERS = ("sam", "sam2")  # from a user's checkpoint
WEIGHT_FREE_OR_SHIPPED = ("net", "embedded")  # the network with the shipped weights, the weight-free segmenter
SETTING_FLAGS = (  # (flag, type, help): fields of GeneratorConfig and PromptConfig
    ("--points-per-side", int, "automatic masks: prompt grid points per image side"),
    ("--pred-iou-thresh", float, "automatic masks: smallest predicted IoU kept"),
    ("--stability-score-thresh", float, "automatic masks: smallest stability score kept"),
    ("--min-mask-region-area", int, "automatic masks: holes / islands below this many pixels removed"),
    ("--max-background-fraction", float, "masks with more of their pixels off the table's objects are dropped"),
)


def make_learned_segmenter(name: str, **options):
    """The learned segmenter ``name`` ("sam" or "sam2") built with ``options`` (``checkpoint``, ``model_config``,
    ``device``, generator and prompt settings)."""
    if name not in LEARNED_SEGMENTERS:
        raise ConfigError(f"a learned segmenter is one of {list(LEARNED_SEGMENTERS)}, got {name!r}")
    return SEGMENTERS[name](**options)


def make_perception(segmenter: str = DEFAULT_SEGMENTER, topdown: str = DEFAULT_SEGMENTER, *, checkpoint=None,
                    model_config=None, detector=None, device: str = "auto", mask_quality=None, short_votes=None,
                    **segmenter_options):
    """The ``(segmenter, topdown)`` pair to hand to :class:`~eos_pomdp.perception.UncOS` (or
    ``run_bench_segment``). "net" and "embedded" stay names (UncOS then shares one embedding between the segmenter
    and the detector of the same name; ``checkpoint`` with "net" builds it from those weights, and ``mask_quality``
    scores its clusters by that fit of ``eos-pomdp fit mask-quality``, made for those weights; ``short_votes``
    ``(gain, cap)`` shortens its votes, a stress test: ``NetSegmenterConfig.short_votes``); a learned
    segmenter is built once and the grounded detector prompts that same instance, so each image is embedded once.
    Raises :class:`ConfigError` for inconsistent choices (a grounded detector without a learned segmenter, a
    checkpoint for the embedded one), and the backends' own errors."""
    if (mask_quality is not None or short_votes is not None) and segmenter != "net":
        raise ConfigError("--mask-quality and --short-votes are for --segmenter net")
    if segmenter in WEIGHT_FREE_OR_SHIPPED:
        if model_config is not None or (checkpoint is not None and segmenter == "embedded"):
            raise ConfigError("--checkpoint / --model-config need --segmenter net (weights), sam or sam2")
        seg = (segmenter if checkpoint is None and mask_quality is None and short_votes is None
               else SEGMENTERS["net"](weights=checkpoint, quality=mask_quality or "shipped", short_votes=short_votes))
    else:
        seg = make_learned_segmenter(segmenter, checkpoint=checkpoint, model_config=model_config, device=device,
                                     **segmenter_options)
    if topdown in WEIGHT_FREE_OR_SHIPPED:
        if detector is not None:
            raise ConfigError("--detector needs --topdown grounded")
        if not isinstance(seg, str) and topdown == getattr(seg, "name", None):
            return seg, seg.paired_detector()
        return seg, topdown
    if topdown != "grounded":
        raise ConfigError(f"--topdown is one of {WEIGHT_FREE_OR_SHIPPED + ('grounded',)}, got {topdown!r}")
    if seg in WEIGHT_FREE_OR_SHIPPED:
        raise ConfigError("--topdown grounded prompts SAM with boxes: pass --segmenter sam|sam2 --checkpoint PATH")
    return seg, DETECTORS["grounded"](detector=detector, segmenter=seg, device=device)


def add_backend_arguments(parser: argparse.ArgumentParser, *, tracker: bool = False) -> None:
    """Add ``--segmenter --checkpoint --mask-quality --model-config --topdown --detector --device`` (and
    ``--tracker`` with ``tracker``) to a subcommand's parser."""
    g = parser.add_argument_group("perception backends (learned ones load local weights only)")
    g.add_argument("--segmenter", choices=WEIGHT_FREE_OR_SHIPPED + LEARNED_SEGMENTERS, default=DEFAULT_SEGMENTER,
                   help=f"promptable segmenter (default {DEFAULT_SEGMENTER}; net: the network with the weights "
                        "shipped in the package, embedded: weight-free)")
    g.add_argument("--checkpoint", default=None, metavar="PATH",
                   help="weights: a .safetensors file for --segmenter net, a SAM .pth or SAM 2 .pt checkpoint for "
                        "--segmenter sam|sam2" + (" and --tracker sam2" if tracker else ""))
    g.add_argument("--mask-quality", default=None, metavar="FILE",
                   help="--segmenter net: score its clusters by this fit (eos-pomdp fit mask-quality), made for the "
                        "--checkpoint weights (default: the shipped fit with the shipped weights, none with others)")
    g.add_argument("--short-votes", type=float, nargs=2, default=None, metavar=("GAIN", "CAP"),
                   help="--segmenter net, a stress test: its centre offsets scaled by GAIN and capped at CAP metres, "
                        "as they fall short on real images (docs/segmenter.md)")
    g.add_argument("--model-config", default=None, metavar="CFG",
                   help="model config when the checkpoint is no official one: SAM preset (vit_h|vit_l|vit_b) or "
                        "JSON; SAM 2 packaged config (configs/sam2.1/sam2.1_hiera_l.yaml) or YAML file")
    g.add_argument("--topdown", choices=WEIGHT_FREE_OR_SHIPPED + ("grounded",), default=DEFAULT_SEGMENTER,
                   help=f"top-down detector (default {DEFAULT_SEGMENTER}; grounded: GroundingDINO boxes prompting "
                        "the segmenter)")
    g.add_argument("--detector", default=None, metavar="PATH",
                   help="GroundingDINO folder (transformers save_pretrained) for --topdown grounded")
    g.add_argument("--device", default="auto", help="torch device of learned backends (default auto: CUDA if present)")
    for flag, kind, what in SETTING_FLAGS:
        g.add_argument(flag, type=kind, default=None, help=f"{what} (default: the backend's)")
    if tracker:
        g.add_argument("--tracker", choices=("flow", "sam2"), default="flow",
                       help="mask tracker between frames (default flow: weight-free; sam2 uses --checkpoint)")


def perception_from_args(args: argparse.Namespace):
    """``(segmenter, topdown)`` from the flags of :func:`add_backend_arguments` (see :func:`make_perception`)."""
    options = {}
    for flag, _, _ in SETTING_FLAGS:
        value = getattr(args, flag[2:].replace("-", "_"))
        if value is not None:
            if args.segmenter in WEIGHT_FREE_OR_SHIPPED:
                raise ConfigError(f"{flag} is a setting of --segmenter sam|sam2")
            options[flag[2:].replace("-", "_")] = value
    return make_perception(args.segmenter, args.topdown, checkpoint=args.checkpoint, model_config=args.model_config,
                           detector=args.detector, device=args.device, mask_quality=args.mask_quality,
                           short_votes=args.short_votes, **options)


def tracker_from_args(args: argparse.Namespace):
    """The mask tracker named by ``--tracker`` (``sam2`` built from ``--checkpoint`` / ``--model-config``)."""
    from eos_pomdp.tracking.tracker import TRACKERS  # here: tracking imports JAX, the parsers must not

    name = getattr(args, "tracker", "flow")
    if name == "sam2":
        return TRACKERS["sam2"](checkpoint=args.checkpoint, model_config=args.model_config, device=args.device)
    return TRACKERS[name]()


__all__ = ["LEARNED_SEGMENTERS", "add_backend_arguments", "make_learned_segmenter", "make_perception",
           "perception_from_args", "tracker_from_args"]
