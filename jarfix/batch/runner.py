"""Running a command's jobs: read, refine and write a batch of files at a time, in worker processes
(one per core, forked, Linux).

Files are batched because the refiner is many times faster on one large batch of tracks than on
many small ones. With enough batches, workers take whole batches (reading, refining and writing
their files), so the cores share all of the work, not only the refiner's; with fewer (one large
file), the main process reads and writes and the workers share out the tracks. Either way a
track's result does not depend on how the work was split (jarfix.decide.fix.padded_length).
"""

from __future__ import annotations

import ctypes
import gc
import math
import multiprocessing
import multiprocessing.pool
import os
import sys
from collections.abc import Iterator
from dataclasses import dataclass, field, replace
from functools import partial

import numpy as np
from tqdm import tqdm

from jarfix import pipeline, profiles
from jarfix.batch import files, housekeeping
from jarfix.batch import progress as progress_bar
from jarfix.errors import InputError

FILES_PER_BATCH = 32  # files whose tracks go through the refiner together
# a large file's chunks per worker: with 4, one worker ran the last chunk alone for 2 s of a
# 100,000-pose file's 10 (docs/speed.md)
CHUNKS_PER_WORKER = 8


@dataclass(frozen=True)
class RunOptions:
    """What a worker needs to process a batch (picklable)."""

    fmt: str  # "posetrack" or "coco"
    settings: pipeline.Settings  # before the profile (jarfix.profiles) of each file is applied
    profile: str = profiles.AUTO  # or a profile's name for every file
    explicit: tuple = ()  # (setting, value) pairs the user set: they override the profile's
    images: str | None = None  # ground-truth file giving the frames of a results list
    recompute_bbox: bool = False
    apply: bool = True  # False (flag mode): write the input unchanged
    report: bool = False  # send each file's AnnotationSet back for the report
    named_file: bool = False  # the one file named on the command line: refused if it is no annotation file


@dataclass
class FileOutcome:
    name: str
    error: str | None = None  # one line for the user: the file was not written
    counts: pipeline.Counts = field(default_factory=pipeline.Counts)
    notes: list[str] = field(default_factory=list)
    profile: str = ""  # the profile the file was refined with (jarfix.profiles)
    profile_reason: str = ""
    report_entry: tuple | None = None  # (name, AnnotationSet, excluded tracks) with RunOptions.report
    input_sha256: str | None = None  # of the input as read and the output as written (jarfix.batch.resume)
    output_sha256: str | None = None


def _user_error(job: files.Job, e: Exception) -> str:
    if isinstance(e, InputError):
        e.file = job.shown(e.file)
        return str(e)
    return f"{job.shown(e.filename)}: {e.strerror or e}"


def _refine_chunk(tracks: list, settings: pipeline.Settings, suggestions: bool = True):
    """A worker's chunk: its results and, per track, what refinement changed (the x and y of the
    keypoints, the reasons, and the suggestions if asked for), not the tracks themselves."""
    results = pipeline.refine_tracks(tracks, settings)
    return results, [_changed(t, suggestions) for t in tracks]


def _changed(track, suggestions: bool) -> tuple:
    kept = (track.suggested, track.suggested_reason, track.trust) if suggestions else (None, None, None)
    return track.keypoints[..., :2], track.reason, *kept


def _chunks(tracks: list, parts: int) -> list[np.ndarray]:
    """The tracks' indices in ``parts`` runs of about equal numbers of poses (fewer where tracks are long)."""
    poses = np.cumsum([len(t) for t in tracks])
    bounds = np.searchsorted(poses, np.linspace(0, poses[-1], parts + 1)[1:-1], side="right")
    return [c for c in np.split(np.arange(len(tracks)), bounds) if len(c)]


def refine_in_chunks(
    tracks: list,
    settings: pipeline.Settings,
    pool=None,
    workers: int = 1,
    progress: bool = False,
    suggestions: bool = True,
) -> list[pipeline.TrackResult]:
    """pipeline.refine_tracks on chunks of tracks of about equal numbers of poses (at most about
    CHUNK_POSES, and at least CHUNKS_PER_WORKER per worker): shared out to the pool's workers or one
    after the other, with a progress bar over the poses. A worker's chunk comes back as what changed,
    written into ``tracks`` as it arrives. ``suggestions=False``: the tracks keep none (their
    results still count them), which a caller that only writes the file does not need (about 0.4 kB a
    pose). A track's result does not depend on its chunk (jarfix.decide.fix.padded_length)."""
    total = sum(len(t) for t in tracks)
    parts = max(1, math.ceil(total / CHUNK_POSES))
    chunks = _chunks(tracks, max(parts, CHUNKS_PER_WORKER * workers) if pool is not None else parts)
    if pool is not None:
        shared = partial(_refine_chunk, settings=replace(settings, threads=1), suggestions=suggestions)
        done = pool.imap(shared, ([tracks[i] for i in c] for c in chunks))
    else:
        done = (_refine_chunk([tracks[i] for i in c], settings, suggestions) for c in chunks)
    results = []
    with tqdm(total=total, desc="poses", unit="pose", disable=True if not progress else None, file=sys.stderr) as bar:
        for chunk, (chunk_results, arrays) in zip(chunks, done):
            for i, (xy, reason, *kept) in zip(chunk, arrays):
                track = tracks[i]
                if not np.may_share_memory(xy, track.keypoints):  # from a worker: into the track's own array
                    track.keypoints[..., :2] = xy
                track.reason, (track.suggested, track.suggested_reason, track.trust) = reason, kept
            results.extend(chunk_results)
            bar.update(sum(len(tracks[i]) for i in chunk))
            del chunk_results, arrays
    return results


CHUNK_MIN_POSES = 4000  # a batch with fewer poses is refined in one go (no sharing out, no progress bar)
CHUNK_POSES = 4_000  # poses per chunk: a progress step every second or two, and a worker's memory bounded


def refine(
    tracks: list,
    settings: pipeline.Settings,
    pool=None,
    workers: int = 1,
    progress: bool = False,
    suggestions: bool = True,
) -> list[pipeline.TrackResult]:
    """pipeline.refine_tracks, a large batch in chunks (shared out to ``pool`` if given, with a
    progress bar over the poses if ``progress``), so that its temporaries are those of a chunk (about
    11 kB a pose); the result is the same either way. ``suggestions``: as refine_in_chunks'."""
    if len(tracks) >= 2 and sum(len(t) for t in tracks) >= CHUNK_MIN_POSES:
        return refine_in_chunks(tracks, settings, pool, workers, progress, suggestions)
    results = pipeline.refine_tracks(tracks, settings)
    if not suggestions:
        for track in tracks:
            track.suggested = track.suggested_reason = track.trust = None
    return results


def refine_files(
    annsets: list,
    settings: pipeline.Settings,
    profile: str = profiles.AUTO,
    explicit: tuple = (),
    pool=None,
    workers: int = 1,
    progress: bool = False,
    suggestions: bool = True,
) -> list[tuple[str, str, list]]:
    """Refine the tracks of each file with its profile's settings (jarfix.profiles: chosen per file unless
    ``profile`` names one, ``explicit`` settings on top), the files of one profile together. Per file:
    (profile, why, its tracks' TrackResults). jarfix.api.fix_all is this for the Python API.
    ``suggestions``: as refine_in_chunks'."""
    chosen = [profiles.choose(annset, profile) for annset in annsets]
    results_of = {}
    for name in dict.fromkeys(p for p, _ in chosen):  # the files of one profile together
        tracks = [t for annset, (p, _) in zip(annsets, chosen) if p == name for t in annset.tracks]
        results_of.update(
            zip(
                map(id, tracks),
                refine(
                    tracks,
                    profiles.settings_for(settings, name, dict(explicit)),
                    pool,
                    workers,
                    progress,
                    suggestions,
                ),
            )
        )
    return [(p, why, [results_of[id(t)] for t in annset.tracks]) for annset, (p, why) in zip(annsets, chosen)]


def moved_by_reason(tracks: list) -> tuple[int, int]:
    """The keypoints the tracks' refinement moved as corrections (outliers, swaps), and by smoothing only."""
    from jarfix.tracks import OUTLIER, SMOOTHED, SWAP

    return (
        sum(int(np.isin(t.reason, (OUTLIER, SWAP)).sum()) for t in tracks),
        sum(int((t.reason == SMOOTHED).sum()) for t in tracks),
    )


def process_batch(
    batch: list[files.Job], options: RunOptions, pool=None, workers: int = 1, progress: bool = False
) -> list[FileOutcome]:
    """Read the batch's files, refine all their tracks together (a large batch in chunks: shared out
    to ``pool`` if given, with a progress bar over the poses if ``progress``), write each file back.
    A file that cannot be read or written gets an error and is not written; the others go on."""
    from jarfix.adapters.formats import read
    from jarfix.adapters.writeback import write_set

    outcomes, loaded = [], []
    for job in batch:
        try:
            digest = files.file_sha256(job.source)  # before reading: an input changed meanwhile is redone on resume
        except OSError:
            digest = None  # unreadable: the read says so
        try:
            loaded.append(
                (
                    job,
                    read(
                        job.source,
                        options.fmt,
                        images=options.images,
                        annotations_only=options.named_file,
                        large=not (options.report or options.recompute_bbox),
                    ),
                    digest,
                )
            )
        except (InputError, OSError) as e:
            outcomes.append(FileOutcome(job.name, error=_user_error(job, e)))
    refined = refine_files(
        [annset for _, annset, _ in loaded],
        options.settings,
        options.profile,
        options.explicit,
        pool,
        workers,
        progress,
        suggestions=options.report,  # only the report shows them
    )
    for (job, annset, digest), (profile, why, mine) in zip(loaded, refined):
        annset.notes.append(f"profile {profile}: {why}")
        suggested = sum(r.suggestions for r in mine)
        if suggested:
            annset.notes.append(
                f"{suggested} keypoint(s) of corrections below the confidence threshold "
                "(--apply-threshold) left as labelled: suggestions, shown by jarfix review"
            )
        try:
            changed = write_set(annset, job.target, recompute_bbox=options.recompute_bbox, apply=options.apply)
            annset.style.pop("raw", None)  # the file's bytes, kept for the write: not sent on with the report
            written = files.file_sha256(job.target)
        except (InputError, OSError) as e:
            outcomes.append(FileOutcome(job.name, error=_user_error(job, e)))
            continue
        entry = None
        if options.report:
            from jarfix.report.builder import excluded_from_results

            entry = (job.name, annset, excluded_from_results(mine))
        outcomes.append(
            FileOutcome(
                job.name,
                None,
                pipeline.Counts(len(annset.tracks), annset.num_poses, changed, *moved_by_reason(annset.tracks)),
                list(annset.notes),
                profile,
                why,
                entry,
                digest,
                written,
            )
        )
    return outcomes


ALLOCATOR_TOP_PAD = 64 << 20  # bytes; 16 and 32 MB gave more page faults than 64 (docs/speed.md)
_M_TOP_PAD = -2  # glibc's mallopt parameter


def pad_the_heap(top_pad: int = ALLOCATOR_TOP_PAD) -> None:
    """glibc's malloc grows the heap by ``top_pad`` bytes beyond each request and keeps that much free
    at its top, instead of 128 kB. Without it, the heap was trimmed and grown again all through a
    run, each time page-faulting its memory back in: twice the page faults and 0.1-0.2 s more system
    time on the Penn Action folder (docs/speed.md). Linux only; a
    MALLOC_TOP_PAD_ the user set is left alone."""
    if not sys.platform.startswith("linux") or "MALLOC_TOP_PAD_" in os.environ or top_pad <= 0:
        return
    try:
        ctypes.CDLL(None).mallopt(_M_TOP_PAD, top_pad)
    except (OSError, AttributeError):  # a C library without mallopt
        pass


MAX_DEFAULT_WORKERS = 8  # each worker holds its batch and ~150 MB of libraries: bound the default on big machines


def available_cores() -> int:
    """The cores this process may use (its CPU affinity)."""
    try:
        return len(os.sched_getaffinity(0))
    except AttributeError:  # not on Linux
        return os.cpu_count() or 1


def default_workers() -> int:
    """One worker per core this process may use, at most MAX_DEFAULT_WORKERS."""
    return max(1, min(available_cores(), MAX_DEFAULT_WORKERS))


def largest_first(batches: list[list[files.Job]]) -> list[int]:
    """The order in which workers take the batches: the largest input first (ties in file order), so
    that the last ones, run while the other workers finish theirs, are short (longest processing
    time first: on the Penn Action folder one worker waited 0.17 s of 2.9 for the other)."""
    sizes = []
    for batch in batches:
        size = 0
        for job in batch:
            try:
                size += os.stat(job.source).st_size
            except OSError:  # its read will say why
                pass
        sizes.append(size)
    return sorted(range(len(batches)), key=lambda i: -sizes[i])


def stop_pool(pool) -> None:
    """Terminate a fork pool whose workers may have been killed (a SIGTERM to the process group, as
    ``timeout`` sends): Pool.terminate() takes its queues' locks, and a worker killed while holding
    one (an idle worker waits for a task holding the task queue's) never releases it, so the run
    waited on it forever. The workers are killed first, no new ones are started, and the queues get
    fresh locks."""
    pool._worker_handler._state = multiprocessing.pool.TERMINATE  # not replaced behind our back
    # the handler thread replaces dead workers every 0.1 s: once it has stopped no new one appears (one
    # forked after the kill below kept the run's SIGTERM handler and could block before running it)
    pool._worker_handler.join(timeout=1)
    for worker in list(pool._pool):
        if worker.exitcode is None:
            worker.kill()
    for worker in list(pool._pool):
        worker.join(timeout=5)
    context = multiprocessing.get_context("fork")
    for queue, name in ((pool._inqueue, "_rlock"), (pool._inqueue, "_wlock"), (pool._outqueue, "_wlock")):
        if getattr(queue, name, None) is not None:
            setattr(queue, name, context.Lock())
    pool.terminate()


def run(
    jobs: list[files.Job], options: RunOptions, workers: int | None = None, progress: bool = True, pool=None
) -> Iterator[FileOutcome]:
    """Process ``jobs`` and yield one outcome per file as its batch finishes (the batches' order is not
    the jobs': a caller that needs their order keeps it, as jarfix.batch.runs.run_jobs does), with a progress
    bar over the files. ``workers``: processes (default: one
    per core; 1: all in this process). With at least as many batches as workers, each worker takes
    whole batches, the largest first (:func:`largest_first`); with fewer (one large file, say),
    this process reads and writes and the workers share out the tracks. Workers are only used on
    CPU (a GPU refiner does not share) and on Linux (they are forked). ``pool``: an engine's pool
    instead (``imap`` and ``workers``, as jarfix.batch.dask_engine's)."""
    if pool is not None:
        workers = pool.workers
    else:
        workers = default_workers() if workers is None else max(1, workers)
        if options.settings.device != "cpu" or not sys.platform.startswith("linux"):
            workers = 1  # fork is safe on Linux only (macOS system libraries are not fork-safe)
    per_batch = FILES_PER_BATCH if workers == 1 else max(1, min(FILES_PER_BATCH, math.ceil(len(jobs) / (2 * workers))))
    batches = [jobs[i : i + per_batch] for i in range(0, len(jobs), per_batch)]
    own_pool = None
    bar = None
    finished = False
    # the objects alive now (the libraries, mostly) out of the garbage collector's full passes for the
    # run, here and in the forked workers, whose passes would also copy the pages they touch: 2-3 % of
    # the CPU time (docs/speed.md)
    gc.freeze()
    pad_the_heap()
    try:
        if pool is None and workers > 1:  # before the progress bar: fork no process that runs threads
            pool = own_pool = multiprocessing.get_context("fork").Pool(workers, initializer=housekeeping.worker_init)
        if pool is not None and len(batches) >= workers:
            single = replace(options, settings=replace(options.settings, threads=1))
            order = largest_first(batches)
            arrivals = zip(order, pool.imap(partial(process_batch, options=single), [batches[i] for i in order]))
        else:  # this process does the files; a single file gets a progress bar over its poses
            arrivals = enumerate(
                process_batch(b, options, pool, workers, progress=progress and len(jobs) == 1) for b in batches
            )
        bar = progress_bar.FilesBar([j.source for j in jobs], enabled=progress and len(jobs) >= 2)
        for i, outcomes in arrivals:
            bar.update([j.source for j in batches[i]], sum(o.counts.poses for o in outcomes))
            yield from outcomes
        finished = True
    finally:
        gc.unfreeze()
        if bar is not None:
            bar.close()
        if own_pool is not None:
            if finished:  # the workers leave when told: a SIGTERM that reaches a worker just forked, before
                own_pool.close()  # Python's after-fork set-up, is lost, and terminate() then waits on it forever
            else:
                stop_pool(own_pool)
            own_pool.join()
            if not finished:  # stopped: a killed worker may have been writing
                housekeeping.remove_temporaries(j.target for j in jobs)
