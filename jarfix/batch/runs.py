"""A refine run over a file, a folder or an archive: its totals, the engine that runs its files
(jarfix.batch.runner, or jarfix.batch.dask_engine with --dask) and the manifest that lets --resume skip what an
earlier run finished (jarfix.batch.resume)."""

from __future__ import annotations

import sys
from dataclasses import dataclass, field
from pathlib import Path

from tqdm import tqdm

from jarfix.batch import archives, files, housekeeping, resume, runner
from jarfix.errors import LINE_CHARS, InputError, shown
from jarfix.pipeline import Counts, Settings


@dataclass(frozen=True)
class RefineOptions:
    """A refine run's options, built once from the command line (jarfix.cli.commands)."""

    fmt: str  # "posetrack" or "coco"
    settings: Settings  # before the profile (jarfix.profiles) of each file is applied
    mode: str  # "fix", "smooth" or "flag" (flag: refined as fix, the input written unchanged)
    profile: str
    explicit: tuple = ()  # (setting, value) pairs the user set: they override the profile's
    images: str | None = None  # ground-truth file giving the frames of a results list
    recompute_bbox: bool = False
    named_file: bool = False  # the one file named on the command line: refused if it is no annotation file
    resume: bool = False
    dask: str | None = None  # a scheduler's address, or "local"
    jobs: int | None = None  # worker processes (None: one per core)
    quiet: bool = False
    limits: archives.Limits = field(default_factory=archives.Limits)  # an archive input's


@dataclass
class RunTotals:
    files: int = 0
    counts: Counts = field(default_factory=Counts)  # skipped files: as their manifest entries say
    failed: list[str] = field(default_factory=list)
    notes: list[str] = field(default_factory=list)
    profiles: dict = field(default_factory=dict)  # (profile, why) -> files
    skipped: int = 0  # --resume: finished by an earlier run
    redone: int = 0  # --resume: done again, since the input, the settings or the output changed

    def add(self, outcome: runner.FileOutcome) -> None:
        self.files += 1
        self.counts.add(outcome.counts)

    def add_file_notes(self, name: str, outcome: runner.FileOutcome) -> None:
        """The file's profile (counted) and its other notes, in the order of the files."""
        key = (outcome.profile, outcome.profile_reason)
        self.profiles[key] = self.profiles.get(key, 0) + 1
        self.notes.extend(f"{name}: {n}" for n in outcome.notes if not n.startswith("profile "))


def run_options(options: RefineOptions, report: bool = False) -> runner.RunOptions:
    return runner.RunOptions(
        options.fmt,
        options.settings,
        options.profile,
        options.explicit,
        images=options.images,
        recompute_bbox=options.recompute_bbox,
        apply=options.mode != "flag",
        report=report,
        named_file=options.named_file,
    )


def _engine(jobs: list[files.Job], options: runner.RunOptions, run: RefineOptions):
    if not jobs:
        return iter(())
    if run.dask:
        from jarfix.batch import dask_engine

        return dask_engine.run(jobs, options, run.dask, workers=run.jobs, progress=not run.quiet)
    return runner.run(jobs, options, workers=run.jobs, progress=not run.quiet)


def run_jobs(
    jobs: list[files.Job],
    options: RefineOptions,
    totals: RunTotals,
    builder=None,
    manifest: resume.Manifest | None = None,
) -> None:
    """Read, refine and write the jobs (jarfix.batch.runner, or jarfix.batch.dask_engine): a file that fails is
    reported and skipped (nothing written for it); the others go on. With a manifest, the files an
    earlier run finished are skipped (under --resume) and each file done is recorded."""
    order = {job.name: i for i, job in enumerate(jobs)}
    done = {}  # job index: outcome, for the notes and profiles in job order whichever files were skipped
    todo = {job.name: job for job in jobs}
    if manifest is not None:
        plan = manifest.plan(jobs)
        todo = {job.name: job for job in plan.todo}
        totals.skipped += len(plan.skipped)
        totals.redone += plan.redone
        for job, entry in plan.skipped:
            done[order[job.name]] = resume.outcome_of(job, entry)
            totals.add(done[order[job.name]])
    # outcomes arrive as their batches finish: each file is recorded at once (a run stopped now resumes
    # after it), the report gets the files in the jobs' order (held until the ones before them are in)
    queue = list(todo.values())
    position = {job.name: i for i, job in enumerate(queue)}
    held, following, failed, stale = {}, 0, {}, {}
    try:
        for outcome in _engine(queue, run_options(options, report=builder is not None), options):
            if outcome.error is not None:
                failed[order[outcome.name]] = outcome.error
                tqdm.write(shown(f"jarfix: error: {outcome.error}", LINE_CHARS), file=sys.stderr)
                job = todo[outcome.name]
                if manifest is not None and job.shown_target is None:  # an archive's members: its own business
                    stale[order[outcome.name]] = manifest.remove_stale_output(job)
            else:
                if manifest is not None:
                    manifest.record(todo[outcome.name], outcome)
                totals.add(outcome)
                done[order[outcome.name]] = outcome
            if builder is not None:
                held[position[outcome.name]] = outcome
                while following in held:
                    ready = held.pop(following)
                    if ready.error is None:
                        builder.add(*ready.report_entry)
                    following += 1
    finally:
        if manifest is not None:
            manifest.close()
        totals.failed.extend(failed[i] for i in sorted(failed))
        totals.notes.extend(stale[i] for i in sorted(stale) if stale[i] is not None)
    for i in sorted(done):
        totals.add_file_notes(jobs[i].name, done[i])


def refine_archive(src: Path, dst: Path, options: RefineOptions, totals: RunTotals, builder=None) -> None:
    """An archive: its members are refined into the work folder OUT.partial/ (kept, with their
    manifest, until the archive is written), then packed. Written only when every member succeeded."""
    settings = resume.output_settings(run_options(options))
    whole = files.Job(src, dst, str(src))
    sidecar = resume.Manifest(resume.sidecar_path(dst), dst.parent, settings, options.resume)
    try:
        plan = sidecar.plan([whole])
        if plan.skipped:  # the archive itself was finished with this input and these settings
            entry = plan.skipped[0][1]
            totals.files, totals.skipped = entry.files, entry.files
            totals.counts = entry.counts
            totals.notes.extend(entry.notes)
            totals.profiles.update({(profile, why): count for profile, why, count in entry.profiles})
            return
        digest = files.file_sha256(src)
        housekeeping.remove_stale()  # the temporary folders of killed runs (jarfix report unpacks archives there)
        work = resume.ArchiveWork(dst)
        reads = [Path(options.images)] if options.images else []
        folder = work.open(options.resume, src, reads)  # refused before it is touched: nothing of the user's is removed
        try:
            with archives.opened(src, options.limits, work=folder) as archive:
                totals.notes.extend(archive.notes)
                run_jobs(
                    archive.jobs(dst),
                    options,
                    totals,
                    builder,
                    resume.Manifest(work.manifest, work.members, settings, options.resume),
                )
                if totals.failed:
                    totals.notes.append(f"{dst}: not written, since {len(totals.failed)} member(s) failed")
                    stale = sidecar.remove_stale_output(whole)
                    if stale is not None:
                        totals.notes.append(stale)
                    return
                archive.pack(dst)
        except BaseException:  # refused, failed (a full disk) or stopped: a work folder with nothing finished goes
            work.remove_if_empty()
            raise
        sidecar.record(
            whole,
            runner.FileOutcome(
                str(src),
                None,
                totals.counts,
                list(totals.notes),
                input_sha256=digest,
                output_sha256=files.file_sha256(dst),
            ),
            files=totals.files,
            profiles=[[profile, why, count] for (profile, why), count in totals.profiles.items()],
        )
        work.remove()
    finally:
        sidecar.close()


def check_bulk_options(*, resume: bool, report, dask: str | None, jobs: int | None, in_place: bool) -> None:
    """Refuse the options a refine run cannot combine (``report``: the --report folder, or None)."""
    if resume and in_place:
        raise InputError(
            "--resume needs an output apart from the input: a file refined in place cannot tell "
            "whether it was refined already"
        )
    if resume and report:
        raise InputError(
            "--resume cannot write --report (the skipped files were refined by an earlier run): "
            "after the run, compare with: jarfix report IN OUT --out DIR"
        )
    if dask and dask != "local" and jobs is not None:
        raise InputError(
            f"--jobs with --dask {dask}: a cluster has the workers it was started with "
            "(--jobs sets them for --dask local only)"
        )
