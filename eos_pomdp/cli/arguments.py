"""Typed values of the command line's options: a value out of range is a usage error (argparse's one message
naming the option, exit code 2), before any work."""

from __future__ import annotations

import argparse

#: The image sides the commands accept (pixels), as ``--image WxH`` does; depth cameras give 1280 at most.
MIN_IMAGE_SIDE = 48
MAX_IMAGE_SIDE = 4096


def whole(minimum: int):
    """An argparse ``type``: an int >= ``minimum`` (a seed: 0; a count: 1)."""

    def parse(text: str) -> int:
        try:
            value = int(text)
        except ValueError:
            raise argparse.ArgumentTypeError(f"want a whole number >= {minimum}, got {text!r}") from None
        if value < minimum:
            raise argparse.ArgumentTypeError(f"want a whole number >= {minimum}, got {value}")
        return value

    return parse


def add_ray_options(p: argparse.ArgumentParser, tasks: str = "the scenes", when: str = "", note: str = "") -> None:
    """``--workers N`` and ``--address ADDR``: where ``tasks`` run (Ray, :mod:`eos_pomdp.bench.distributed`);
    ``when`` prefixes both helps (``"with --train: "``), ``note`` ends the address's."""
    p.add_argument("--workers", type=whole(0), default=0, metavar="N",
                   help=f"{when}run {tasks} on N Ray worker processes (default 0: one after the other in this "
                        "process; needs eos_pomdp[distributed])")
    p.add_argument("--address", default=None, metavar="ADDR",
                   help=f"{when}run {tasks} on the Ray cluster at ADDR (auto, or HOST:PORT of `ray start --head`); "
                        f"its CPUs are the workers unless --workers says how many{note}")


def add_weighting_option(p: argparse.ArgumentParser) -> None:
    """``--weighting W``: how UncOS weighs a region's readings (:class:`~eos_pomdp.perception.uncos.UncOSConfig`)."""
    from eos_pomdp.perception.uncos import WEIGHTINGS

    p.add_argument("--weighting", choices=WEIGHTINGS, default="scored",
                   help="how UncOS weighs a region's readings: a sample counts by the mean of its parts' scores "
                        "(scored, the default), by their product (product: fewer pieces, docs/segmenter.md) or "
                        "once (counted, the paper)")


__all__ = ["MAX_IMAGE_SIDE", "MIN_IMAGE_SIDE", "add_ray_options", "add_weighting_option", "whole"]
