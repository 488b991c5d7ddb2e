"""The command line's options: one parser for the commands, their help on one screen (docs/options.md has them all)."""

from __future__ import annotations

import argparse

from jarfix import __version__, argtypes, pipeline, profiles
from jarfix.batch import archives
from jarfix.cli.commands import EXIT_USER_ERROR, FIX_OPTIONS, MAXIMUM
from jarfix.settings import MAX_WINDOW, MIN_FPS

DESCRIPTION = """\
Correct the keypoint annotations of people in video datasets (PoseTrack18/21, COCO-style JSON):
wrong keypoints and left/right swaps are fixed, jitter is smoothed, and everything else in the
files is kept as it was."""

FIX_EPILOG = """\
more options (docs/options.md): the thresholds --outlier-threshold, --temporal-threshold,
  --outlier-threshold-alone, --temporal-threshold-alone, --swap-margin, --accept-ratio,
  --swap-accept-ratio, --adaptive, --smooth-cap, --min-poses, --apply-threshold; --window, --stride, --device,
  --max-member-mb, --max-ratio, --max-unpacked-mb, --max-members

examples:
  jarfix posetrack video.json fixed.json --report report/
  jarfix posetrack video.json fixed.json --no-smooth     fix the errors only
  jarfix coco results.json fixed.json --images gt.json   a COCO results list and its frames
  jarfix coco dataset.zip fixed.zip --mode flag          an archive: report only, change nothing"""

EXAMPLES = """\
examples:
  jarfix posetrack video.json fixed.json                 one PoseTrack file
  jarfix posetrack annotations/ fixed/ --report report/  a folder, with a quality report
  jarfix coco dataset.zip fixed.zip --mode flag          an archive: report only, change nothing
  jarfix coco results.json fixed.json --images gt.json   a COCO results list and its frames
  jarfix coco corpus/ fixed/ --resume                    go on with an interrupted run
  jarfix coco corpus/ fixed/ --dask tcp://host:8786      on a Dask cluster (pip install "jarfix[dask]")
  jarfix report before.json after.json --out report/     what changed between two files
  jarfix review annotations/ review/                     propose the corrections; decide them in review/review.html
  jarfix apply annotations/ decisions.json fixed/        then write exactly the accepted ones"""


def _Formatter(prog: str) -> argparse.HelpFormatter:  # noqa: N802 (argparse calls it like a class)
    return argparse.RawDescriptionHelpFormatter(prog, max_help_position=30)


class _Parser(argparse.ArgumentParser):
    def __init__(self, *args, **kwargs):  # an abbreviated option is another option's: review --images was --images-root
        super().__init__(*args, **{"allow_abbrev": False, **kwargs})

    def error(self, message):  # one line (argparse's usage runs over twenty): exit status 2
        self.exit(EXIT_USER_ERROR, f"jarfix: error: {message} (usage: {self.prog} -h)\n")


HIDDEN = argparse.SUPPRESS  # options left out of --help (one screen): docs/options.md describes them all


def _add_fix_options(p: argparse.ArgumentParser) -> None:
    """The refiner's settings, the profile and fix mode's decisions (jarfix.settings, jarfix.profiles)."""
    p.add_argument(
        "--profile",
        default=profiles.AUTO,
        choices=profiles.CHOICES,
        metavar="P",
        help="auto (default), annotations (people's labels) or detector (model output)",
    )
    p.add_argument("--no-smooth", action="store_true", help="fix the errors only, smooth nothing")
    p.add_argument(
        "--fps", type=argtypes.at_least(MIN_FPS, float), help=f"frame rate (default: 30; at least {MIN_FPS})"
    )
    p.add_argument("--window", type=argtypes.at_least(2, maximum=MAX_WINDOW), help=HIDDEN)
    p.add_argument("--stride", type=argtypes.at_least(1, maximum=MAX_WINDOW), help=HIDDEN)
    for name in FIX_OPTIONS:
        default = getattr(pipeline.Settings, name)
        p.add_argument(
            "--" + name.replace("_", "-"),
            type=argtypes.at_least(type(default)(0), type(default), maximum=MAXIMUM.get(name)),
            default=None,
            help=HIDDEN,
        )


def fix_options_help() -> str:
    """The fix-mode options with their defaults, as docs/options.md lists them (tests compare the two)."""
    rows = []
    for name, text in FIX_OPTIONS.items():
        default = getattr(pipeline.Settings, name)
        detector = profiles.PROFILES["detector"].get(name, default)
        rows.append(
            f"| `--{name.replace('_', '-')}` | {text} | {default} | {detector if detector != default else 'the same'} |"
        )
    return "\n".join(rows)


def build_parser() -> argparse.ArgumentParser:
    parser = _Parser(prog="jarfix", description=DESCRIPTION, epilog=EXAMPLES, formatter_class=_Formatter)
    parser.add_argument("--version", action="version", version=f"%(prog)s {__version__}")
    sub = parser.add_subparsers(dest="command", required=True, parser_class=_Parser)
    for fmt, what in (("posetrack", "PoseTrack18/21 files"), ("coco", "COCO-style keypoint files")):
        p = sub.add_parser(
            fmt,
            help=f"refine {what}",
            description=f"Refine the keypoints of {what}.",
            epilog=FIX_EPILOG,
            formatter_class=_Formatter,
            usage="%(prog)s IN [OUT] [options]",
        )
        p.add_argument("input", metavar="IN", help="a JSON file, a folder or an archive")
        p.add_argument("output", metavar="OUT", nargs="?", help="where the corrected one goes")
        p.add_argument(
            "--method",
            default=pipeline.Settings.method,
            choices=pipeline.METHODS,
            metavar="M",
            help="jar (default), a classic filter (savgol, ...) or none",
        )
        p.add_argument(
            "--mode",
            default=pipeline.Settings.mode,
            choices=pipeline.MODES,
            metavar="M",
            help="fix (default): wrong keypoints and jitter; smooth: all; flag: report only",
        )
        _add_fix_options(p)
        p.add_argument("--images", metavar="GT.json", help="the ground truth giving a results list's frames")
        p.add_argument("--report", metavar="DIR", help="write a quality report into DIR")
        p.add_argument("--images-root", metavar="DIR", help="the report shows crops of the images there")
        p.add_argument("--recompute-bbox", action="store_true", help="move bbox/area with changed keypoints")
        p.add_argument("--in-place", action="store_true", help="allow OUT to be IN (OUT may be left out)")
        p.add_argument(
            "--jobs",
            type=argtypes.at_least(1),
            default=None,
            metavar="N",
            help="worker processes (default: one per core, up to 8)",
        )
        p.add_argument("--resume", action="store_true", help="skip the files an earlier run into OUT finished")
        p.add_argument("--dask", metavar="SCHEDULER", help="run on a Dask cluster: tcp://HOST:PORT or local")
        p.add_argument("--device", default=pipeline.Settings.device, type=argtypes.device, help=HIDDEN)
        p.add_argument("--max-member-mb", type=argtypes.at_least(1), default=archives.MAX_MEMBER_MB, help=HIDDEN)
        p.add_argument("--max-ratio", type=argtypes.at_least(1.0, float), default=archives.MAX_RATIO, help=HIDDEN)
        p.add_argument("--max-unpacked-mb", type=argtypes.at_least(1), default=None, help=HIDDEN)
        p.add_argument("--max-members", type=argtypes.at_least(1), default=archives.MAX_MEMBERS, help=HIDDEN)
        p.add_argument("--quiet", action="store_true", help="no progress bar and no summary")
    r = sub.add_parser(
        "report",
        help="compare two annotation files (or folders) and report what changed",
        description="Report what changed between BEFORE and AFTER (files, folders or archives).",
    )
    r.add_argument("before")
    r.add_argument("after")
    r.add_argument("--out", required=True, metavar="DIR", help="folder for the report")
    r.add_argument("--format", choices=("posetrack", "coco"), help="the files' format (default: detected)")
    r.add_argument("--images", help="ground-truth JSON giving the frames of a results list")
    r.add_argument("--images-root", metavar="DIR", help="folder the images' file_name resolve against")
    r.add_argument(
        "--max-plots",
        type=argtypes.at_least(0),
        default=12,
        help="tracks plotted in report.html (default: %(default)s)",
    )
    r.add_argument("--quiet", action="store_true", help="no closing line")
    _add_review_commands(sub)
    return parser


def _add_review_commands(sub) -> None:
    v = sub.add_parser(
        "review",
        help="propose fix mode's corrections for review in the browser",
        formatter_class=_Formatter,
        description="Write OUT_DIR/review.html (accept or reject each proposed correction) and "
        "OUT_DIR/decisions.json (every proposal undecided) for an annotation file or "
        "a folder of them.",
    )
    v.add_argument("input", help="a JSON file or a folder (every *.json below it)")
    v.add_argument("out_dir", help="folder for review.html and decisions.json")
    v.add_argument("--format", choices=("posetrack", "coco"), help="the files' format (default: detected)")
    v.add_argument("--images", metavar="GT.json", help="the ground truth giving a results list's frames")
    v.add_argument(
        "--images-root",
        metavar="DIR",
        help="folder the images' file_name resolve against: the page then draws the skeletons over the frames",
    )
    _add_fix_options(v)
    v.add_argument("--quiet", action="store_true", help="no progress bar and no summary")
    a = sub.add_parser(
        "apply",
        help="write an input with exactly the accepted corrections",
        formatter_class=_Formatter,
        description="Write IN with the corrections that DECISIONS.json (from jarfix review) accepts; "
        "the options below decide instead of the file.",
    )
    a.add_argument("input", help="the file or folder given to jarfix review")
    a.add_argument("decisions", metavar="DECISIONS.json")
    a.add_argument("output", help="where the file (or the folder, mirrored) goes")
    which = a.add_mutually_exclusive_group()
    which.add_argument(
        "--accept-all",
        action="store_true",
        help="accept every proposal fix mode applies, not its suggestions (and apply the smoothing)",
    )
    which.add_argument("--reject-all", action="store_true", help="reject every proposal (and skip the smoothing)")
    a.add_argument(
        "--accept", metavar="KINDS", help="accept the proposals of these kinds (outliers,swaps), reject the others"
    )
    a.add_argument(
        "--min-confidence",
        type=float,
        metavar="X",
        help="accept the proposals at least this confident, reject the others (with --accept: both must hold)",
    )
    a.add_argument(
        "--smoothing",
        choices=("apply", "skip"),
        help="write the smoothing of the other keypoints or "
        "not (default: the decisions file's; apply with --accept-all, skip with --reject-all)",
    )
    a.add_argument(
        "--images",
        metavar="GT.json",
        help="the results list's ground truth (default: the one review was given, as the decisions file records it)",
    )
    a.add_argument("--recompute-bbox", action="store_true", help="move bbox/area with changed keypoints")
    a.add_argument("--quiet", action="store_true", help="no progress bar and no summary")
