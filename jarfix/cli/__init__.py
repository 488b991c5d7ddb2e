"""The jarfix command: jarfix posetrack|coco IN OUT on files, folders and archives; jarfix report;
jarfix review and jarfix apply (jarfix.review). ``parser``: the options; ``commands``: what each command does."""

from __future__ import annotations

import os

# One BLAS thread for the command, set before numpy and scipy load their OpenBLAS: each starts a
# thread per core as it loads, and those threads spin on the other cores for a while, 0.2-0.4
# CPU-seconds of a run (docs/speed.md). The command's matrices are small
# and already run under a one-thread limit (jarfix.decide.fix), so nothing it computes changes.
os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")

import sys

from jarfix.batch import housekeeping
from jarfix.cli.commands import (
    EXIT_USER_ERROR,
    FIX_OPTIONS,
    _say,
    apply_command,
    refine_command,
    report_command,
    review_command,
)
from jarfix.cli.parser import build_parser, fix_options_help
from jarfix.errors import InputError

__all__ = ["EXIT_USER_ERROR", "FIX_OPTIONS", "build_parser", "fix_options_help", "main"]


def main(argv: list[str] | None = None) -> int:
    args = build_parser().parse_args(argv)
    try:
        command = {"report": report_command, "review": review_command, "apply": apply_command}
        with housekeeping.sigterm_stops():
            return command.get(args.command, refine_command)(args)
    except InputError as e:
        _say(f"jarfix: error: {e}", file=sys.stderr)
        return EXIT_USER_ERROR
    except OSError as e:
        where = f"{e.filename}: " if e.filename else ""
        _say(f"jarfix: error: {where}{e.strerror or e}", file=sys.stderr)
        return EXIT_USER_ERROR
    except KeyboardInterrupt as e:
        print(
            "jarfix: interrupted" if not isinstance(e, housekeeping.Stopped) else f"jarfix: stopped ({e})",
            file=sys.stderr,
        )
        return housekeeping.exit_status(e)
