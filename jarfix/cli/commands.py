"""What each command does with its parsed options: refine, review, apply, report."""

from __future__ import annotations

import sys
from pathlib import Path

from jarfix import pipeline
from jarfix.adapters import jsonio
from jarfix.batch import archives, files, housekeeping, outputs, resume, runner, runs
from jarfix.errors import LINE_CHARS, InputError, shown
from jarfix.settings import DEFAULT_WINDOW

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
    "apply_threshold": "apply a correction (outlier, swap) only at this confidence or above, its probability of "
    "repairing a real error; the others are listed as suggestions (0: apply all, 1: none)",
}
MAXIMUM = {"apply_threshold": 1.0}  # FIX_OPTIONS with an upper bound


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
    return pipeline.Settings(
        method=args.method, mode=mode, fps=args.fps, window=args.window, stride=args.stride, device=args.device
    )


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
        raise InputError(
            "--images-root: no such folder" if not Path(root).exists() else "--images-root: not a folder", root
        )


def refine_command(args) -> int:
    if args.jobs is not None and args.dask in (None, "local") and args.jobs > runner.available_cores():
        raise InputError(
            f"--jobs {args.jobs}: this process may use {runner.available_cores()} core(s); "
            "give at most that many worker processes"
        )
    src = Path(args.input)
    if args.output is None and not args.in_place:
        raise InputError("give an output path, or --in-place to overwrite the input")
    dst = Path(args.output) if args.output is not None else src
    files.check_paths(src, dst, args.in_place)
    _check_images_root(args)
    runs.check_bulk_options(
        resume=args.resume, report=args.report, dask=args.dask, jobs=args.jobs, in_place=files.same_path(src, dst)
    )
    options = _refine_options(args, src)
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
            raise InputError(
                "output of a zip archive must be a .zip, of a tar archive a tar archive (.tar, .tar.gz, ...)", str(dst)
            )
        if args.report:
            _check_report_folder("--report", args.report, [src, dst], args.images)
        outputs.check_reads_kept({dst: "output", **resume.written_beside(dst)}, [src, *reads])
        with housekeeping.output_lock(dst, [src, *reads]):  # before the first write (the manifest, the work folder)
            runs.refine_archive(src, dst, options, totals, builder)
    else:
        hidden: list = []
        jobs = files.plan_jobs(src, dst, hidden)
        if hidden:
            totals.notes.append(
                f"{len(hidden)} hidden file(s) or folder(s) below {src} left out (names starting "
                f"with '.'; first: {hidden[0].relative_to(src)})"
            )
        outputs.check_jobs(jobs, args.in_place, {p: "the --images ground truth" for p in reads})
        if args.report:
            _check_report_folder("--report", args.report, [p for j in jobs for p in (j.source, j.target)], args.images)
        output = dst if src.is_dir() else jobs[0].target
        read = [*(j.source for j in jobs), *reads]
        outputs.check_reads_kept(resume.written_beside(output), read)
        with housekeeping.output_lock(output, read):  # before the first write: the manifest's
            manifest = None
            if not files.same_path(src, dst):  # in place, an input cannot tell whether it was refined already
                manifest = resume.Manifest(
                    resume.sidecar_path(output),
                    dst if src.is_dir() else output.parent,
                    resume.output_settings(runs.run_options(options)),
                    options.resume,
                )
            runs.run_jobs(jobs, options, totals, builder, manifest)
    if builder is not None:
        if totals.failed:  # the report covers the files written: it says which are not among them
            builder.notes.append(
                f"{len(totals.failed)} file(s) failed and are not in this report: "
                + "; ".join(totals.failed[:5])
                + (" ..." if len(totals.failed) > 5 else "")
            )
        builder.write(args.report, images_root=args.images_root)
        totals.notes.append(f"report: {Path(args.report) / 'report.html'}")
    _print_summary(totals, args)
    return EXIT_USER_ERROR if totals.failed else 0


def _refine_options(args, src: Path) -> runs.RefineOptions:
    """The run's options from the command line, once: nothing downstream reads ``args``."""
    return runs.RefineOptions(
        fmt=args.command,
        settings=_settings(args),
        mode=args.mode,
        profile=args.profile,
        explicit=_explicit(args),
        images=args.images,
        recompute_bbox=args.recompute_bbox,
        # a file named alone must be an annotation file (in a folder or an archive, other JSON is copied)
        named_file=not src.is_dir() and not files.archive_kind(src),
        resume=args.resume,
        dask=args.dask,
        jobs=args.jobs,
        quiet=args.quiet,
        limits=archives.Limits(
            args.max_member_mb << 20,
            args.max_ratio,
            None if args.max_unpacked_mb is None else args.max_unpacked_mb << 20,
            args.max_members,
        ),
    )


def _check_report_folder(option: str, folder, protected: list, images: str | None = None) -> None:
    """A report's folder (``option``: --report or --out): a folder, or none yet, whose files replace none
    of the run's inputs and outputs (``protected``) nor the ``--images`` ground truth."""
    from jarfix.report.builder import REPORT_FILES

    folder = Path(folder)
    if folder.exists() and not folder.is_dir():
        raise InputError(f"{option} must name a folder", str(folder))
    outputs.check_not_overwritten(
        [folder / name for name in REPORT_FILES], list(protected) + ([Path(images)] if images else [])
    )
    jsonio.check_writable_folder(folder)  # before the work, not after it


def _print_summary(totals: runs.RunTotals, args) -> None:
    if args.quiet:
        return
    what = "flagged (nothing changed in the output)" if args.mode == "flag" else "changed"
    _say(
        f"{totals.files} file(s), {totals.counts.tracks} track(s), {totals.counts.poses} pose(s), "
        f"{totals.counts.keypoints_changed} keypoint(s) {what} (method {args.method}, mode {args.mode})"
    )
    if args.method == "jar" and args.mode != "smooth" and totals.files:
        print(
            f"of them: {totals.counts.corrected} corrected (outliers, swaps), {totals.counts.smoothed} smoothed"
            + (" (--no-smooth: none)" if args.no_smooth else " (--no-smooth leaves these unchanged)")
        )
    if args.resume:
        _say(
            f"resume: {totals.skipped} file(s) skipped (finished earlier, same input and settings), "
            f"{totals.files - totals.skipped} done now ({totals.redone} of them redone: input, settings or output "
            "changed)"
        )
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


def review_command(args) -> int:
    from jarfix.review import review

    args.mode, args.method, args.device = "fix", "jar", "cpu"
    _check_images_root(args)
    from jarfix.adapters.formats import detect_file

    done = review(
        args.input,
        args.out_dir,
        args.format or detect_file(args.input, args.images) or "posetrack",
        _settings(args),
        args.profile,
        dict(_explicit(args)),
        images_root=args.images_root,
        progress=not args.quiet,
        images=args.images,
    )
    if not args.quiet:
        doc = done["decisions"]
        kinds = [p["kind"] for p in doc["proposals"]]
        suggested = sum(not p.get("applied", True) for p in doc["proposals"])
        _say(
            f"{len(kinds)} proposal(s) ({kinds.count('outlier')} outlier(s), {kinds.count('swap')} swap(s)), "
            f"{suggested} of them suggestions (below the confidence threshold: fix mode leaves them), and "
            f"{doc['smoothing_keypoints']} smoothed keypoint(s); open {Path(args.out_dir) / 'review.html'}, "
            f"then: jarfix apply {args.input} DECISIONS.json OUT"
        )
        if args.images_root is not None:
            _say(
                f"note: {done['frames_found']} of the proposals' {done['frames']} frame(s) found below "
                f"{args.images_root}"
            )
            if done["frames_outside"]:
                _say(
                    f"note: {len(done['frames_outside'])} frame(s) named outside {args.images_root} (an absolute "
                    f"path, or one that climbs out with ..) not shown (first: {done['frames_outside'][0]})"
                )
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
        done = apply_decisions(
            src,
            args.decisions,
            dst,
            choice,
            recompute_bbox=args.recompute_bbox,
            progress=not args.quiet,
            images=args.images,
        )
    if not args.quiet:
        decided_here = args.accept_all or args.reject_all or kinds is not None or args.min_confidence is not None
        left_out = f" ({done['undecided']} undecided: left out)" if done["undecided"] and not decided_here else ""
        _say(
            f"{done['files']} file(s): {done['accepted']} of {done['proposals']} proposal(s) applied{left_out}, "
            f"smoothing {'applied' if done['smoothing'] else 'skipped'}: {done['keypoints_changed']} keypoint(s) "
            f"changed in {dst}"
        )
    return 0


def report_command(args) -> int:
    from jarfix.report.compare import run_report

    folder = Path(args.out)
    _check_images_root(args)
    compared = [
        p
        for side in (Path(args.before), Path(args.after))
        for p in (files.json_files(side).files if side.is_dir() else [side])
    ]
    _check_report_folder("--out", folder, compared, args.images)
    with housekeeping.output_lock(folder, compared + ([Path(args.images)] if args.images else [])):
        summary = run_report(
            args.before,
            args.after,
            args.format,
            args.out,
            images_root=args.images_root,
            images=args.images,
            max_plotted_tracks=args.max_plots,
        )
    if not args.quiet:
        for entry in summary["files"]:  # how two labellings were paired, and how far apart they are
            for note in entry.get("notes", []):
                if note.startswith("annotation ids differ: "):
                    _say(f"{entry.get('file')}: {note}")
        _say(f"{summary['run']['keypoints_changed']} keypoint(s) changed; report: {folder / 'report.html'}")
    return 0
