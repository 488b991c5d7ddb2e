"""Where a run may write: no output file overwrites an input file unless ``--in-place`` says so,
and no two jobs share an output. Checked on the resolved output file of every job, against every
input file of the run (links resolved), before anything is read or written."""

from __future__ import annotations

import os
from pathlib import Path

from jarfix.errors import InputError


def _identity(path: Path):
    """What makes two paths the same file: (device, inode) when it exists, else its resolved path."""
    try:
        st = os.stat(path)
        return st.st_dev, st.st_ino
    except OSError:
        return os.path.realpath(path)


def check_jobs(jobs, in_place: bool, reads: dict | None = None) -> None:
    """Refuse a run whose output files overwrite one of its inputs (without ``in_place``: then only
    a job's own input) or another file it reads (``reads``: path -> what it is, e.g. the ``--images``
    ground truth), or where two jobs would write the same file."""
    inputs = {_identity(j.source): j for j in jobs}
    others = {_identity(Path(p)): what for p, what in (reads or {}).items()}
    targets: dict = {}
    for job in jobs:
        target = _identity(job.target)
        if target in others:
            raise InputError(f"output would overwrite {others[target]}, which this run reads", str(job.target))
        if target in targets:
            raise InputError(
                f"two inputs would be written to the same file ({targets[target].name} and {job.name})", str(job.target)
            )
        targets[target] = job
        overwritten = inputs.get(target)
        if overwritten is None or (in_place and overwritten is job):
            continue
        if overwritten is job:
            raise InputError("output is the input: pass --in-place to overwrite it", str(job.target))
        raise InputError(f"output would overwrite another input file ({overwritten.name})", str(job.target))


def check_not_overwritten(outputs, protected) -> None:
    """Refuse where one of the ``outputs`` (paths a command writes besides its jobs' outputs: a report,
    a review page, decisions) would replace one of the ``protected`` paths (its inputs and outputs)."""
    kept = {_identity(Path(p)): Path(p) for p in protected}
    for out in outputs:
        hit = kept.get(_identity(Path(out)))
        if hit is not None:
            raise InputError(f"would overwrite {hit}, which this run reads or writes", str(out))


def check_reads_kept(written: dict, reads) -> None:
    """Refuse where a file a run writes for itself (``written``: path -> what it is, e.g. its manifest)
    is one of the files it reads (``reads``): named like it, or another name of it."""
    kept = {_identity(Path(p)): Path(p) for p in reads}
    for path, what in written.items():
        hit = kept.get(_identity(Path(path)))
        if hit is not None:
            raise InputError(
                f"this run would replace it with its {what} ({Path(path).name}): rename it, or give another output",
                str(hit),
            )
