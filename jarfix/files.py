"""Which files a run reads and where each one is written: a file, a folder tree or an archive."""
from __future__ import annotations

import hashlib
import os
import shutil
import tarfile
import tempfile
import zipfile
from contextlib import contextmanager
from dataclasses import dataclass
from pathlib import Path
from typing import Iterator

from jarfix.errors import InputError
from jarfix.jsonio import atomic_target

ARCHIVE_SUFFIXES = (".zip", ".tar", ".tar.gz", ".tgz", ".tar.bz2", ".tar.xz")


def file_sha256(path: str | os.PathLike) -> str:
    digest = hashlib.sha256()
    with open(path, "rb") as f:
        while chunk := f.read(1 << 20):
            digest.update(chunk)
    return digest.hexdigest()


def archive_kind(path: str | os.PathLike) -> str | None:
    name = str(path).lower()
    return next((s for s in ARCHIVE_SUFFIXES if name.endswith(s)), None)


@dataclass(frozen=True)
class Job:
    source: Path  # the file to read
    target: Path  # where its corrected version goes
    name: str  # how to name it to the user (relative path inside a folder or archive)


def plan_jobs(src: Path, dst: Path) -> list[Job]:
    """One job per JSON file: a single file, or every *.json below a folder, mirrored under ``dst``."""
    if src.is_dir():
        files = sorted(p for p in src.rglob("*.json") if p.is_file() and not p.name.startswith("."))
        if not files:
            raise InputError("no *.json files below this folder", str(src))
        if dst.exists() and not dst.is_dir():
            raise InputError("output must be a folder when the input is a folder", str(dst))
        return [Job(p, dst / p.relative_to(src), str(p.relative_to(src))) for p in files]
    if not src.exists():
        raise InputError("no such file or folder", str(src))
    if dst.is_dir():
        dst = dst / src.name
    return [Job(src, dst, str(src))]


def same_path(src: Path, dst: Path) -> bool:
    """Whether ``dst`` is ``src`` (the same file or folder, or the same path if it does not exist yet)."""
    return os.path.samefile(src, dst) if dst.exists() else src.resolve() == dst.resolve()


def check_paths(src: Path, dst: Path, in_place: bool) -> None:
    same = same_path(src, dst)
    if same and not in_place:
        raise InputError("output is the input: pass --in-place to overwrite it", str(dst))
    if src.is_dir() and not same and dst.resolve().is_relative_to(src.resolve()):
        raise InputError("output folder lies inside the input folder", str(dst))


@contextmanager
def unpacked(archive: Path, parent: Path | None = None) -> Iterator[Path]:
    """Extract an archive into a temporary folder (in ``parent``, default the system's temporary
    folder; safely: no member may leave it)."""
    if not archive.is_file():
        raise InputError("no such file", str(archive))
    tmp = Path(tempfile.mkdtemp(prefix="jarfix-", dir=parent))
    try:
        try:
            if archive_kind(archive) == ".zip":
                with zipfile.ZipFile(archive) as z:
                    for member in z.namelist():
                        _check_member(tmp, member, archive)
                    z.extractall(tmp)
            else:
                with tarfile.open(archive) as t:
                    t.extractall(tmp, filter="data")
        except (zipfile.BadZipFile, tarfile.TarError, OSError, EOFError) as e:
            raise InputError(f"cannot unpack archive ({e})", str(archive)) from None
        yield tmp
    finally:
        shutil.rmtree(tmp, ignore_errors=True)


def _check_member(root: Path, member: str, archive: Path) -> None:
    if not (root / member).resolve().is_relative_to(root.resolve()):
        raise InputError(f"archive member {member!r} points outside the archive", str(archive))


def pack(folder: Path, archive: Path) -> None:
    """Write ``folder`` as an archive of the kind its name says, atomically."""
    kind = archive_kind(archive)
    with atomic_target(archive) as tmp:
        members = sorted(p for p in folder.rglob("*") if p.is_file())
        if kind == ".zip":
            with zipfile.ZipFile(tmp, "w", zipfile.ZIP_DEFLATED) as z:
                for p in members:
                    z.write(p, p.relative_to(folder).as_posix())
        else:
            mode = {".tar": "w", ".tar.gz": "w:gz", ".tgz": "w:gz", ".tar.bz2": "w:bz2", ".tar.xz": "w:xz"}[kind]
            with tarfile.open(tmp, mode) as t:
                for p in members:
                    t.add(p, p.relative_to(folder).as_posix())
