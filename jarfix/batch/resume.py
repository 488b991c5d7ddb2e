"""Resumable runs: a manifest beside the output records, for every file written, the input's and the
output's sha256, the settings that shape the output and the jarfix version, so that ``--resume``
skips the files an earlier run finished and redoes the rest.

Why it is consistent whatever moment a run is killed: an entry is appended only after its output
was renamed into place (jarfix.adapters.jsonio writes atomically), one ``os.write`` per entry (a SIGKILL
keeps what was written; a torn last line is ignored), fsync'd once a second has passed since the
last time and at the end (for a crash of the machine). A file is skipped only if its entry's settings and version
are this
run's and both hashes still match the files on disk, so a missing, modified or half-written output
is redone, never trusted. Files are refined independently (jarfix.refine.batching.padded_length), so the
files a resumed run redoes come out as they would have in one clean run.

Where the manifest lives: a hidden sidecar ``.NAME.jarfix-manifest.jsonl`` beside the output
folder, file or archive NAME (the output itself holds nothing but the output); the members of an
archive are finished in ``NAME.partial/`` (members/, manifest.jsonl) until the archive is written.
A manifest is written only once a file is done, and rewritten at the start of a run into the same
output with the entries still valid.
"""

from __future__ import annotations

import json
import os
import shutil
import time
from concurrent.futures import ThreadPoolExecutor
from dataclasses import asdict, dataclass, field, fields
from pathlib import Path

import jarfix
from jarfix.batch.files import Job, file_sha256
from jarfix.batch.housekeeping import remove_temporaries
from jarfix.batch.runner import FileOutcome, RunOptions
from jarfix.errors import InputError
from jarfix.pipeline import Counts

SIDECAR_SUFFIX = ".jarfix-manifest.jsonl"
WORK_SUFFIX = ".partial"  # OUT.partial/: an archive's finished members until the archive is written
FSYNC_EVERY_S = 1.0
HASH_THREADS = 4  # hashlib releases the GIL: checking the outputs of an earlier run reads files in parallel
NOT_OUTPUT_SETTINGS = ("threads",)  # Settings fields that change the speed but not the output


def output_settings(options: RunOptions) -> dict:
    """What shapes a file's output: the format, the refinement settings, the profile asked for and
    the options set explicitly over it, the write options and the frames file of a results list (by
    content)."""
    settings = {k: v for k, v in asdict(options.settings).items() if k not in NOT_OUTPUT_SETTINGS}
    return {
        "format": options.fmt,
        **settings,
        "profile": options.profile,
        "explicit": [list(pair) for pair in options.explicit],
        "recompute_bbox": options.recompute_bbox,
        "apply": options.apply,
        "images_sha256": file_sha256(options.images) if options.images else None,
    }


def sidecar_path(output: Path) -> Path:
    """The manifest of an output folder, file or archive: hidden, beside it."""
    return output.parent / f".{output.name}{SIDECAR_SUFFIX}"


def written_beside(output: Path) -> dict[Path, str]:
    """What a run writes beside its output besides the output and its lock (path -> what it is): the
    manifest and its rewrite."""
    manifest = sidecar_path(output)
    return {manifest: "manifest", manifest.with_name(manifest.name + ".tmp"): "manifest"}


@dataclass
class Entry:  # one manifest line, field for field (its counts flat, as old manifests have them)
    file: str  # the output's path relative to the manifest's root
    input_sha256: str
    output_sha256: str
    settings: dict
    jarfix: str
    tracks: int = 0
    poses: int = 0
    keypoints_changed: int = 0
    notes: list[str] = field(default_factory=list)
    files: int = 1  # an archive's entry: its annotation files
    profiles: list = field(default_factory=list)  # [profile, why, files] (jarfix.profiles), for the summary
    corrected: int = 0  # keypoints moved as outliers or swaps, and by the smoothing only (the summary's split)
    smoothed: int = 0

    @property
    def counts(self) -> Counts:
        return Counts(self.tracks, self.poses, self.keypoints_changed, self.corrected, self.smoothed)


@dataclass
class Plan:
    todo: list[Job]  # to run now
    skipped: list[tuple[Job, Entry]]  # finished by an earlier run with this input and these settings
    redone: int = 0  # of todo: had an entry, but the input, the settings or the output changed since


class Manifest:
    """The append-only record of the files a run into one output finished (see the module docstring).
    ``root``: the folder the entries' file names are relative to."""

    def __init__(self, path: Path, root: Path, settings: dict, resume: bool):
        self.path, self.root, self.settings = path, root, settings
        entries, self._lines = read_entries(path, settings, counted=True)
        self.previous = entries if resume else {}
        # what earlier runs wrote, whatever their settings: an output of theirs whose input now fails is removed
        self.written = {name: entry.output_sha256 for name, entry in entries.items()}
        self._fd: int | None = None
        self._last_sync = 0.0

    def key(self, job: Job) -> str:
        return Path(os.path.relpath(job.target, self.root)).as_posix()

    def plan(self, jobs: list[Job]) -> Plan:
        """Which jobs an earlier run finished (entry, settings, version and both hashes match), and
        starts this run's manifest with their entries (the others are recorded as they finish)."""
        candidates = [(job, self.previous.get(self.key(job))) for job in jobs]
        with ThreadPoolExecutor(HASH_THREADS) as pool:
            finished = list(pool.map(lambda je: je[1] is not None and self._still_valid(*je), candidates))
        plan = Plan([], [])
        for (job, entry), ok in zip(candidates, finished):
            if ok:
                plan.skipped.append((job, entry))
            else:
                plan.todo.append(job)
                plan.redone += entry is not None
                if job.target.parent.is_dir():
                    remove_temporaries([job.target])
        self._restart([entry for _, entry in plan.skipped])
        return plan

    def _still_valid(self, job: Job, entry: Entry) -> bool:
        if entry.settings != self.settings or entry.jarfix != jarfix.__version__:
            return False
        try:
            return file_sha256(job.target) == entry.output_sha256 and file_sha256(job.source) == entry.input_sha256
        except OSError:  # output or input gone
            return False

    def _restart(self, kept: list[Entry]) -> None:
        """Rewrite an existing manifest with ``kept`` alone (a temporary file, then a rename), so that it
        does not grow run after run; none kept: remove it. A manifest that holds ``kept`` and nothing else
        is left as it is (a resumed run with nothing to do writes nothing: a read-only output is fine)."""
        if len(kept) == self._lines:  # kept: entries of the manifest, which holds that many lines
            return
        tmp = self.path.with_name(self.path.name + ".tmp")
        try:
            if not kept:
                self.path.unlink(missing_ok=True)
                return
            with open(tmp, "w", encoding="utf-8") as f:
                f.writelines(_line(e) for e in kept)
                f.flush()
                os.fsync(f.fileno())
            os.replace(tmp, self.path)
        except OSError as e:  # a full disk, say: the manifest as it was stays, and no half-written copy
            try:
                tmp.unlink(missing_ok=True)
            except OSError:  # a read-only folder, where none was written
                pass
            raise OSError(e.errno, f"cannot rewrite the manifest ({e.strerror})", str(self.path)) from None

    def record(self, job: Job, outcome: FileOutcome, files: int = 1, profiles: list | None = None) -> None:
        """Append the entry of a file whose output is in place (one write: a kill leaves whole lines).
        ``files`` and ``profiles``: an archive's, else those of the one file."""
        entry = Entry(
            self.key(job),
            outcome.input_sha256,
            outcome.output_sha256,
            self.settings,
            jarfix.__version__,
            notes=list(outcome.notes),
            files=files,
            profiles=profiles or [[outcome.profile, outcome.profile_reason, 1]],
            **asdict(outcome.counts),
        )
        if self._fd is None:  # the first file done: a run that writes nothing leaves no manifest
            self.path.parent.mkdir(parents=True, exist_ok=True)
            self._fd = os.open(self.path, os.O_WRONLY | os.O_APPEND | os.O_CREAT, 0o666)
        try:
            os.write(self._fd, _line(entry).encode("utf-8"))
            if time.monotonic() - self._last_sync >= FSYNC_EVERY_S:
                os.fsync(self._fd)
                self._last_sync = time.monotonic()
        except OSError as e:  # the output is in place; only --resume would redo it
            raise OSError(e.errno, f"cannot record {job.name} as finished ({e.strerror})", str(self.path)) from None

    def remove_stale_output(self, job: Job, shown: str | None = None) -> str | None:
        """A job that failed: its output, if an earlier run wrote it (its hash is the recorded one), no
        longer stands for its input and is removed; an output jarfix did not write there is left. Returns
        the note that says which (None: no output)."""
        shown = shown or str(job.target)
        if not job.target.is_file():
            return None
        try:
            ours = self.written.get(self.key(job)) == file_sha256(job.target)
            if ours:
                job.target.unlink()
        except OSError:
            ours = False
        if ours:
            return f"{shown}: the output of an earlier run removed (this run failed on it: it would not be current)"
        return f"{shown}: not written by jarfix, left as it was (this run failed on it)"

    def close(self) -> None:
        if self._fd is not None:
            os.fsync(self._fd)
            os.close(self._fd)
            self._fd = None


def _line(entry: Entry) -> str:
    # the fields as they are: asdict would deep-copy the settings of every file's entry
    return json.dumps({f.name: getattr(entry, f.name) for f in fields(entry)}, separators=(",", ":")) + "\n"


def _count(v) -> bool:
    return type(v) is int and v >= 0


def _text(v) -> bool:
    return type(v) is str


FIELD_CHECKS = {  # each Entry field: the type a run writes
    "file": _text,
    "input_sha256": _text,
    "output_sha256": _text,
    "settings": lambda v: type(v) is dict,
    "jarfix": _text,
    "tracks": _count,
    "poses": _count,
    "keypoints_changed": _count,
    "files": _count,
    "corrected": _count,
    "smoothed": _count,
    "notes": lambda v: type(v) is list and all(map(_text, v)),
    "profiles": lambda v: (
        type(v) is list
        and all(type(p) is list and len(p) == 3 and _text(p[0]) and _text(p[1]) and _count(p[2]) for p in v)
    ),
}


def _entry(line: bytes) -> Entry | None:
    """The entry of one manifest line, or None where it is not one a run wrote (torn, or tampered with:
    not UTF-8, not JSON, nested beyond json's depth, a field of another type): such a line is not trusted."""
    try:
        record = json.loads(line.decode("utf-8"))
    except (ValueError, RecursionError):
        return None
    if type(record) is not dict or any(
        name not in FIELD_CHECKS or not FIELD_CHECKS[name](v) for name, v in record.items()
    ):
        return None
    try:
        return Entry(**record)
    except TypeError:  # a field missing
        return None


def read_entries(path: Path, settings: dict | None = None, counted: bool = False):
    """The entries of a manifest by file, the last one of a file winning; lines that are not a run's
    entry (the torn last line of a killed run, or a line tampered with) are left out: their files are
    redone. Entries with ``settings`` share that one dict (a manifest of a million files would otherwise
    hold a million copies). ``counted``: also the number of lines of the file, (entries, lines)."""
    entries = {}
    try:
        text = path.read_bytes()
    except FileNotFoundError:
        return (entries, 0) if counted else entries
    lines = text.splitlines()
    for line in lines:
        entry = _entry(line)
        if entry is None:
            continue
        if entry.settings == settings:
            entry.settings = settings
        entries[entry.file] = entry
    return (entries, len(lines)) if counted else entries


def outcome_of(job: Job, entry: Entry) -> FileOutcome:
    """A skipped file's outcome, as the run that finished it reported it (for the summary)."""
    profile, why, _ = entry.profiles[0] if entry.profiles else ("", "", 1)
    return FileOutcome(
        job.name,
        None,
        entry.counts,
        list(entry.notes),
        profile,
        why,
        input_sha256=entry.input_sha256,
        output_sha256=entry.output_sha256,
    )


class ArchiveWork:
    """The work folder of an archive output, ``OUT.partial/``: ``in/`` (the input's JSON members
    unpacked, next to the output rather than in /tmp, so that the workers of a cluster see them too),
    ``out/`` (the refined members, as they finish) and ``manifest.jsonl`` (theirs); kept until the
    archive is written (jarfix.batch.archives)."""

    def __init__(self, archive: Path):
        self.folder = archive.with_name(archive.name + WORK_SUFFIX)
        self.members = self.folder / "out"
        self.manifest = self.folder / "manifest.jsonl"

    def open(self, resume: bool, source: Path, reads=()) -> Path:
        """The work folder, emptied unless resuming (what a killed run left in ``in/`` is always removed).
        Refused where emptying it could remove what jarfix did not write there: a link, a folder that
        holds other files, a folder the input ``source`` or another file the run ``reads`` lies in."""
        if self.folder.is_symlink() or (self.folder.exists() and not self.folder.is_dir()):
            raise InputError(
                "is in the way of the archive's work folder (a link or a file): move it away", str(self.folder)
            )
        for path in (source, *reads):
            if Path(os.path.realpath(path)).is_relative_to(os.path.realpath(self.folder)):
                what = "the input lies" if path == source else "lies"
                raise InputError(f"{what} in the output's work folder, which the run empties: move it away", str(path))
        if self.folder.exists():
            ours = ("in", "out", self.manifest.name, self.manifest.name + ".tmp")  # .tmp: a rewrite that was killed
            others = sorted(p.name for p in self.folder.iterdir() if p.name not in ours)
            if others:
                raise InputError(
                    f"the archive's work folder holds files jarfix did not write ({others[0]}): move them away",
                    str(self.folder),
                )
        if not resume:
            shutil.rmtree(self.folder, ignore_errors=True)
        shutil.rmtree(self.folder / "in", ignore_errors=True)
        self.folder.mkdir(parents=True, exist_ok=True)
        return self.folder

    def remove(self) -> None:
        shutil.rmtree(self.folder, ignore_errors=True)

    def remove_if_empty(self) -> None:
        """Remove the work folder if no file lies below it (no member was finished)."""
        if self.folder.is_dir() and not any(p.is_file() for p in self.folder.rglob("*")):
            self.remove()
