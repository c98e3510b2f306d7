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


__all__ = ["MAX_IMAGE_SIDE", "MIN_IMAGE_SIDE", "whole"]
