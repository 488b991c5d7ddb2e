"""File formats, one module each with a ``read``/``write`` pair (installed as ``jarfix.adapters``)."""

from __future__ import annotations


def adapter_for(fmt: str):
    """The adapter module of a format name (posetrack or coco)."""
    if fmt == "posetrack":
        from jarfix.adapters import posetrack as adapter
    elif fmt == "coco":
        from jarfix.adapters import coco as adapter
    else:
        from jarfix.errors import InputError

        raise InputError(f"unknown format {fmt!r} (posetrack or coco)")
    return adapter
