"""The jarfix command: jarfix posetrack|coco IN OUT on files, folders and archives; jarfix report;
jarfix review and jarfix apply (jarfix.review)."""
from __future__ import annotations

import os

# One BLAS thread for the command, set before numpy and scipy load their OpenBLAS: each starts a
# thread per core as it loads, and those threads spin on the other cores for a while, 0.2-0.4
# CPU-seconds of a run (docs/speed.md). The command's matrices are small
# and already run under a one-thread limit (jarfix.decide.fix), so nothing it computes changes.
os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")

import argparse
import sys
from pathlib import Path

from jarfix import __version__, archives, argtypes, files, housekeeping, jsonio, outputs, pipeline, profiles, resume, runner, runs
from jarfix.errors import LINE_CHARS, InputError, shown
from jarfix.settings import DEFAULT_WINDOW, MAX_WINDOW, MIN_FPS

EXIT_USER_ERROR = 2


FIX_OPTIONS = {  # Settings field: help
    "min_poses": "tracks with fewer annotated poses are left unchanged",
    "outlier_threshold": "a keypoint this far (fraction of the person's size) from its joint-angle prediction...",
    "temporal_threshold": "...and this far from its own running median is a candidate outlier",
    "outlier_threshold_alone": "this far from its joint-angle prediction alone is a candidate outlier",
    "temporal_threshold_alone": "this far from its own running median alone is a candidate outlier",
    "swap_margin": "a left/right swap must explain the pose better by this fraction of the size per pair",
    "accept_ratio": "a correction is kept only if its trajectory's roughness falls below this fraction",
    "swap_accept_ratio": "a swap back is kept only if the pair's roughness falls below this fraction",
    "adaptive": "thresholds rise to this many times a keypoint's median distance in its track (0: off)",
    "smooth_cap": "the annotations profile moves other keypoints by at most this fraction of the size "
                  "(the detector profile smooths every keypoint instead)",
}


def _settings(args) -> pipeline.Settings:
    if args.device.startswith("cuda"):
        import torch

        if not torch.cuda.is_available():
            raise InputError(f"--device {args.device}: CUDA is not available on this machine")
    window = args.window or DEFAULT_WINDOW
    if args.stride is not None and args.stride > window:
        raise InputError(f"--stride {args.stride}: at most the window ({window} frames), or frames go unrefined")
    # flag: refine as fix does, so that the report lists every proposed change, but write nothing changed
    mode = "fix" if args.mode == "flag" else args.mode
    return pipeline.Settings(method=args.method, mode=mode, fps=args.fps, window=args.window,
                             stride=args.stride, device=args.device)


def _explicit(args) -> tuple:
    """The fix options the user gave: they override the profile's values (--no-smooth: api.NO_SMOOTHING)."""
    given = tuple((name, getattr(args, name)) for name in FIX_OPTIONS if getattr(args, name) is not None)
    if not args.no_smooth:
        return given
    if args.smooth_cap is not None:
        raise InputError(f"--no-smooth is --smooth-cap 0: leave out --smooth-cap {args.smooth_cap:g}")
    from jarfix.api import NO_SMOOTHING

    return given + tuple(NO_SMOOTHING.items())


def _check_images_root(args) -> None:
    root = getattr(args, "images_root", None)
    if root is not None and not Path(root).is_dir():
        raise InputError("--images-root: no such folder" if not Path(root).exists() else "--images-root: not a folder",
                         root)


def refine_command(args) -> int:
    if args.jobs is not None and args.dask in (None, "local") and args.jobs > runner.available_cores():
        raise InputError(f"--jobs {args.jobs}: this process may use {runner.available_cores()} core(s); "
                         "give at most that many worker processes")
    src = Path(args.input)
    if args.output is None and not args.in_place:
        raise InputError("give an output path, or --in-place to overwrite the input")
    dst = Path(args.output) if args.output is not None else src
    files.check_paths(src, dst, args.in_place)
    _check_images_root(args)
    # a file named alone must be an annotation file (in a folder or an archive, other JSON is copied)
    args.named_file = not src.is_dir() and not files.archive_kind(src)
    runs.check_bulk_options(args, in_place=files.same_path(src, dst))
    args.settings, args.explicit = _settings(args), _explicit(args)
    totals = runs.RunTotals()
    reads = [Path(args.images)] if args.images else []  # files the run reads besides its inputs: never written
    builder = None
    if args.report:
        from jarfix.report.builder import ReportBuilder

        builder = ReportBuilder(mode=args.mode)
    if files.archive_kind(src) and not src.is_dir():
        if not files.archive_kind(dst) or dst.is_dir():
            raise InputError("output of an archive must be an archive too (.zip, .tar.gz, ...)", str(dst))
        if (files.archive_kind(dst) == ".zip") != (files.archive_kind(src) == ".zip"):  # tar packs any compression
            raise InputError("output of a zip archive must be a .zip, of a tar archive a tar archive (.tar, .tar.gz, "
                             "...)", str(dst))
        if args.report:
            _check_report_folder("--report", args.report, [src, dst], args.images)
        outputs.check_reads_kept({dst: "output", **resume.written_beside(dst)}, [src, *reads])
        with housekeeping.output_lock(dst, [src, *reads]):  # before the first write (the manifest, the work folder)
            runs.refine_archive(src, dst, args, totals, builder)
    else:
        hidden: list = []
        jobs = files.plan_jobs(src, dst, hidden)
        if hidden:
            totals.notes.append(f"{len(hidden)} hidden file(s) or folder(s) below {src} left out (names starting "
                                f"with '.'; first: {hidden[0].relative_to(src)})")
        outputs.check_jobs(jobs, args.in_place, {p: "the --images ground truth" for p in reads})
        if args.report:
            _check_report_folder("--report", args.report, [p for j in jobs for p in (j.source, j.target)], args.images)
        output = dst if src.is_dir() else jobs[0].target
        read = [*(j.source for j in jobs), *reads]
        outputs.check_reads_kept(resume.written_beside(output), read)
        with housekeeping.output_lock(output, read):  # before the first write: the manifest's
            manifest = None
            if not files.same_path(src, dst):  # in place, an input cannot tell whether it was refined already
                manifest = resume.Manifest(resume.sidecar_path(output), dst if src.is_dir() else output.parent,
                                           resume.output_settings(runs.run_options(args)), args.resume)
            runs.run_jobs(jobs, args, totals, builder, manifest)
    if builder is not None:
        if totals.failed:  # the report covers the files written: it says which are not among them
            builder.notes.append(f"{len(totals.failed)} file(s) failed and are not in this report: "
                                 + "; ".join(totals.failed[:5]) + (" ..." if len(totals.failed) > 5 else ""))
        builder.write(args.report, images_root=args.images_root)
        totals.notes.append(f"report: {Path(args.report) / 'report.html'}")
    _print_summary(totals, args)
    return EXIT_USER_ERROR if totals.failed else 0


def _check_report_folder(option: str, folder, protected: list, images: str | None = None) -> None:
    """A report's folder (``option``: --report or --out): a folder, or none yet, whose files replace none
    of the run's inputs and outputs (``protected``) nor the ``--images`` ground truth."""
    from jarfix.report.builder import REPORT_FILES

    folder = Path(folder)
    if folder.exists() and not folder.is_dir():
        raise InputError(f"{option} must name a folder", str(folder))
    outputs.check_not_overwritten([folder / name for name in REPORT_FILES],
                                  list(protected) + ([Path(images)] if images else []))
    jsonio.check_writable_folder(folder)  # before the work, not after it


def _print_summary(totals: runs.RunTotals, args) -> None:
    if args.quiet:
        return
    what = "flagged (nothing changed in the output)" if args.mode == "flag" else "changed"
    _say(f"{totals.files} file(s), {totals.tracks} track(s), {totals.poses} pose(s), "
          f"{totals.keypoints_changed} keypoint(s) {what} (method {args.method}, mode {args.mode})")
    if args.method == "jar" and args.mode != "smooth" and totals.files:
        print(f"of them: {totals.corrected} corrected (outliers, swaps), {totals.smoothed} smoothed"
              + (" (--no-smooth: none)" if args.no_smooth else " (--no-smooth leaves these unchanged)"))
    if args.resume:
        _say(f"resume: {totals.skipped} file(s) skipped (finished earlier, same input and settings), "
              f"{totals.files - totals.skipped} done now ({totals.redone} of them redone: input, settings or output "
              "changed)")
    for (profile, why), count in totals.profiles.items():
        _say(f"profile {profile}: {count} file(s) ({why})")
    for note in totals.notes:
        _say(f"note: {note}")
    if totals.failed:
        _say(f"{len(totals.failed)} file(s) failed:", file=sys.stderr)
        for f in totals.failed:
            _say(f"  {f}", file=sys.stderr)


def _say(text: str, file=None) -> None:
    """A line of the command's output: the names in it from the input printed escaped (errors.shown)."""
    print(shown(text, LINE_CHARS), file=file)


DESCRIPTION = """\
Correct the keypoint annotations of people in video datasets (PoseTrack18/21, COCO-style JSON):
wrong keypoints and left/right swaps are fixed, jitter is smoothed, and everything else in the
files is kept as it was."""

FIX_EPILOG = """\
more options (docs/options.md): the thresholds --outlier-threshold, --temporal-threshold,
  --outlier-threshold-alone, --temporal-threshold-alone, --swap-margin, --accept-ratio,
  --swap-accept-ratio, --adaptive, --smooth-cap, --min-poses; --window, --stride, --device,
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
    p.add_argument("--profile", default=profiles.AUTO, choices=profiles.CHOICES, metavar="P",
                   help="auto (default), annotations (people's labels) or detector (model output)")
    p.add_argument("--no-smooth", action="store_true", help="fix the errors only, smooth nothing")
    p.add_argument("--fps", type=argtypes.at_least(MIN_FPS, float), help=f"frame rate (default: 30; at least {MIN_FPS})")
    p.add_argument("--window", type=argtypes.at_least(2, maximum=MAX_WINDOW), help=HIDDEN)
    p.add_argument("--stride", type=argtypes.at_least(1, maximum=MAX_WINDOW), help=HIDDEN)
    for name in FIX_OPTIONS:
        default = getattr(pipeline.Settings, name)
        p.add_argument("--" + name.replace("_", "-"), type=argtypes.at_least(type(default)(0), type(default)),
                       default=None, help=HIDDEN)


def fix_options_help() -> str:
    """The fix-mode options with their defaults, as docs/options.md lists them (tests compare the two)."""
    rows = []
    for name, text in FIX_OPTIONS.items():
        default = getattr(pipeline.Settings, name)
        detector = profiles.PROFILES["detector"].get(name, default)
        rows.append(f"| `--{name.replace('_', '-')}` | {text} | {default} | "
                    f"{detector if detector != default else 'the same'} |")
    return "\n".join(rows)


def build_parser() -> argparse.ArgumentParser:
    parser = _Parser(prog="jarfix", description=DESCRIPTION, epilog=EXAMPLES,
                     formatter_class=_Formatter)
    parser.add_argument("--version", action="version", version=f"%(prog)s {__version__}")
    sub = parser.add_subparsers(dest="command", required=True, parser_class=_Parser)
    for fmt, what in (("posetrack", "PoseTrack18/21 files"), ("coco", "COCO-style keypoint files")):
        p = sub.add_parser(fmt, help=f"refine {what}", description=f"Refine the keypoints of {what}.",
                           epilog=FIX_EPILOG, formatter_class=_Formatter, usage=f"%(prog)s IN [OUT] [options]")
        p.add_argument("input", metavar="IN", help="a JSON file, a folder or an archive")
        p.add_argument("output", metavar="OUT", nargs="?", help="where the corrected one goes")
        p.add_argument("--method", default=pipeline.Settings.method, choices=pipeline.METHODS, metavar="M",
                       help="jar (default), a classic filter (savgol, ...) or none")
        p.add_argument("--mode", default=pipeline.Settings.mode, choices=pipeline.MODES, metavar="M",
                       help="fix (default): wrong keypoints and jitter; smooth: all; flag: report only")
        _add_fix_options(p)
        p.add_argument("--images", metavar="GT.json", help="the ground truth giving a results list's frames")
        p.add_argument("--report", metavar="DIR", help="write a quality report into DIR")
        p.add_argument("--images-root", metavar="DIR", help="the report shows crops of the images there")
        p.add_argument("--recompute-bbox", action="store_true", help="move bbox/area with changed keypoints")
        p.add_argument("--in-place", action="store_true", help="allow OUT to be IN (OUT may be left out)")
        p.add_argument("--jobs", type=argtypes.at_least(1), default=None, metavar="N",
                       help="worker processes (default: one per core, up to 8)")
        p.add_argument("--resume", action="store_true", help="skip the files an earlier run into OUT finished")
        p.add_argument("--dask", metavar="SCHEDULER", help="run on a Dask cluster: tcp://HOST:PORT or local")
        p.add_argument("--device", default=pipeline.Settings.device, type=argtypes.device, help=HIDDEN)
        p.add_argument("--max-member-mb", type=argtypes.at_least(1), default=archives.MAX_MEMBER_MB, help=HIDDEN)
        p.add_argument("--max-ratio", type=argtypes.at_least(1.0, float), default=archives.MAX_RATIO, help=HIDDEN)
        p.add_argument("--max-unpacked-mb", type=argtypes.at_least(1), default=None, help=HIDDEN)
        p.add_argument("--max-members", type=argtypes.at_least(1), default=archives.MAX_MEMBERS, help=HIDDEN)
        p.add_argument("--quiet", action="store_true", help="no progress bar and no summary")
    r = sub.add_parser("report", help="compare two annotation files (or folders) and report what changed",
                       description="Report what changed between BEFORE and AFTER (files, folders or archives).")
    r.add_argument("before")
    r.add_argument("after")
    r.add_argument("--out", required=True, metavar="DIR", help="folder for the report")
    r.add_argument("--format", choices=("posetrack", "coco"), help="the files' format (default: detected)")
    r.add_argument("--images", help="ground-truth JSON giving the frames of a results list")
    r.add_argument("--images-root", metavar="DIR", help="folder the images' file_name resolve against")
    r.add_argument("--max-plots", type=argtypes.at_least(0), default=12, help="tracks plotted in report.html (default: %(default)s)")
    r.add_argument("--quiet", action="store_true", help="no closing line")
    _add_review_commands(sub)
    return parser


def _add_review_commands(sub) -> None:
    v = sub.add_parser("review", help="propose fix mode's corrections for review in the browser",
                       formatter_class=_Formatter, description="Write OUT_DIR/review.html (accept or reject each proposed correction) and "
                                   "OUT_DIR/decisions.json (every proposal undecided) for an annotation file or "
                                   "a folder of them.")
    v.add_argument("input", help="a JSON file or a folder (every *.json below it)")
    v.add_argument("out_dir", help="folder for review.html and decisions.json")
    v.add_argument("--format", choices=("posetrack", "coco"), help="the files' format (default: detected)")
    v.add_argument("--images", metavar="GT.json", help="the ground truth giving a results list's frames")
    v.add_argument("--images-root", metavar="DIR", help="folder the images' file_name resolve against: the page "
                   "then draws the skeletons over the frames")
    _add_fix_options(v)
    v.add_argument("--quiet", action="store_true", help="no progress bar and no summary")
    a = sub.add_parser("apply", help="write an input with exactly the accepted corrections",
                       formatter_class=_Formatter, description="Write IN with the corrections that DECISIONS.json (from jarfix review) accepts; "
                                   "the options below decide instead of the file.")
    a.add_argument("input", help="the file or folder given to jarfix review")
    a.add_argument("decisions", metavar="DECISIONS.json")
    a.add_argument("output", help="where the file (or the folder, mirrored) goes")
    which = a.add_mutually_exclusive_group()
    which.add_argument("--accept-all", action="store_true", help="accept every proposal (and apply the smoothing)")
    which.add_argument("--reject-all", action="store_true", help="reject every proposal (and skip the smoothing)")
    a.add_argument("--accept", metavar="KINDS", help="accept the proposals of these kinds (outliers,swaps), "
                   "reject the others")
    a.add_argument("--min-confidence", type=float, metavar="X", help="accept the proposals at least this confident, "
                   "reject the others (with --accept: both must hold)")
    a.add_argument("--smoothing", choices=("apply", "skip"), help="write the smoothing of the other keypoints or "
                   "not (default: the decisions file's; apply with --accept-all, skip with --reject-all)")
    a.add_argument("--images", metavar="GT.json", help="the results list's ground truth (default: the one "
                   "review was given, as the decisions file records it)")
    a.add_argument("--recompute-bbox", action="store_true", help="move bbox/area with changed keypoints")
    a.add_argument("--quiet", action="store_true", help="no progress bar and no summary")


def review_command(args) -> int:
    from jarfix.review import review

    args.mode, args.method, args.device = "fix", "jar", "cpu"
    _check_images_root(args)
    from jarfix.formats import detect_file

    done = review(args.input, args.out_dir, args.format or detect_file(args.input, args.images) or "posetrack",
                  _settings(args), args.profile, dict(_explicit(args)), images_root=args.images_root,
                  progress=not args.quiet, images=args.images)
    if not args.quiet:
        doc = done["decisions"]
        kinds = [p["kind"] for p in doc["proposals"]]
        _say(f"{len(kinds)} proposal(s) ({kinds.count('outlier')} outlier(s), {kinds.count('swap')} swap(s)) and "
              f"{doc['smoothing_keypoints']} smoothed keypoint(s); open {Path(args.out_dir) / 'review.html'}, "
              f"then: jarfix apply {args.input} DECISIONS.json OUT")
        if args.images_root is not None:
            _say(f"note: {done['frames_found']} of the proposals' {done['frames']} frame(s) found below "
                 f"{args.images_root}")
            if done["frames_outside"]:
                _say(f"note: {len(done['frames_outside'])} frame(s) named outside {args.images_root} (an absolute "
                     f"path, or one that climbs out with ..) not shown (first: {done['frames_outside'][0]})")
    return 0


def apply_command(args) -> int:
    from jarfix.review.apply import Choice, apply_decisions
    from jarfix.review.proposals import KINDS

    if (args.accept_all or args.reject_all) and (args.accept or args.min_confidence is not None):
        raise InputError("--accept-all/--reject-all decide everything: leave out --accept and --min-confidence")
    kinds = None
    if args.accept is not None:
        kinds = tuple(k.strip().removesuffix("s") for k in args.accept.split(",") if k.strip())
        bad = [k for k in kinds if k not in KINDS]
        if bad or not kinds:
            raise InputError(f"--accept {args.accept}: give outliers, swaps or both (comma-separated)")
    src, dst = Path(args.input), Path(args.output)
    files.check_paths(src, dst, in_place=False)
    choice = Choice(args.accept_all, args.reject_all, kinds, args.min_confidence, args.smoothing)
    read = [Path(args.decisions), *(files.json_files(src).files if src.is_dir() else [src])]
    read += [Path(args.images)] if args.images else []
    with housekeeping.output_lock(dst, read):
        done = apply_decisions(src, args.decisions, dst, choice, recompute_bbox=args.recompute_bbox,
                               progress=not args.quiet, images=args.images)
    if not args.quiet:
        decided_here = args.accept_all or args.reject_all or kinds is not None or args.min_confidence is not None
        left_out = f" ({done['undecided']} undecided: left out)" if done["undecided"] and not decided_here else ""
        _say(f"{done['files']} file(s): {done['accepted']} of {done['proposals']} proposal(s) applied{left_out}, "
              f"smoothing {'applied' if done['smoothing'] else 'skipped'}: {done['keypoints_changed']} keypoint(s) "
              f"changed in {dst}")
    return 0


def report_command(args) -> int:
    from jarfix.report.compare import run_report

    folder = Path(args.out)
    _check_images_root(args)
    compared = [p for side in (Path(args.before), Path(args.after))
                for p in (files.json_files(side).files if side.is_dir() else [side])]
    _check_report_folder("--out", folder, compared, args.images)
    with housekeeping.output_lock(folder, compared + ([Path(args.images)] if args.images else [])):
        summary = run_report(args.before, args.after, args.format, args.out, images_root=args.images_root,
                             images=args.images, max_plotted_tracks=args.max_plots)
    if not args.quiet:
        for entry in summary["files"]:  # how two labellings were paired, and how far apart they are
            for note in entry.get("notes", []):
                if note.startswith("annotation ids differ: "):
                    _say(f"{entry.get('file')}: {note}")
        _say(f"{summary['run']['keypoints_changed']} keypoint(s) changed; report: {folder / 'report.html'}")
    return 0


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
        print("jarfix: interrupted" if not isinstance(e, housekeeping.Stopped) else f"jarfix: stopped ({e})",
              file=sys.stderr)
        return housekeeping.exit_status(e)


if __name__ == "__main__":
    sys.exit(main())
