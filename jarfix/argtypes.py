"""Option values the command line accepts: each refuses nonsense with a one-line usage error."""

from __future__ import annotations

import argparse
import math
import re


def _number(kind, text: str):
    try:
        value = kind(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"{text!r} is not {'an integer' if kind is int else 'a number'}") from None
    if not math.isfinite(value):
        raise argparse.ArgumentTypeError(f"{text!r} is not a finite number")
    return value


def at_least(minimum, kind=int, exclusive: bool = False, maximum=None):
    """A type for argparse: a finite ``kind`` >= ``minimum`` (> with ``exclusive``), and at most
    ``maximum`` if given."""

    def parse(text: str):
        value = _number(kind, text)
        if value < minimum or (exclusive and value == minimum):
            raise argparse.ArgumentTypeError(f"{text} must be {'above' if exclusive else 'at least'} {minimum}")
        if maximum is not None and value > maximum:
            raise argparse.ArgumentTypeError(f"{text} must be at most {maximum:,}")
        return value

    parse.__name__ = kind.__name__  # argparse names the type in its messages
    return parse


def device(text: str) -> str:
    if not re.fullmatch(r"cpu|cuda(:\d+)?", text):
        raise argparse.ArgumentTypeError(f"{text!r}: give cpu, cuda or cuda:N")
    return text
