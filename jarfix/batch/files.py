"""Which files a run reads and where each one is written: a file, a folder tree or an archive."""

from __future__ import annotations

import hashlib
import os
from dataclasses import dataclass
from pathlib import Path
from typing import NamedTuple

from jarfix.errors import InputError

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


def below(root: str | os.PathLike, name: str) -> Path | None:
    """``root``/``name`` for a name from the input (an image's file_name), or None where the name would
    leave ``root``: an absolute path, or one whose ``..`` climbs above it. The name is judged as written
    (the links the user made below ``root`` are followed as usual)."""
    name = str(name)
    normal = os.path.normpath(name.replace("\\", "/"))  # a Windows path's .. climbs too
    if not name or os.path.isabs(normal) or normal == ".." or normal.startswith("../") or "\0" in name:
        return None
    return Path(root) / name


@dataclass(frozen=True)
class Job:
    source: Path  # the file to read
    target: Path  # where its corrected version goes
    name: str  # how to name it to the user (relative path inside a folder or archive)
    shown_source: str | None = None  # how messages name the source (archive:member), if not by its path
    shown_target: str | None = None  # ... and the target

    def shown(self, path: str | os.PathLike | None) -> str:
        """How a message names ``path``: the source or the target as the user knows them."""
        path = str(path) if path is not None else str(self.source)
        if path == str(self.source):
            return self.shown_source or path
        if path == str(self.target):
            return self.shown_target or path
        return path


class Found(NamedTuple):
    """What :func:`json_files` finds below a folder."""

    files: list[Path]  # the *.json files, in path order
    hidden: list[Path]  # left out: files and folders whose names start with "." (a hidden folder whole)
    links: list[Path]  # the links to folders met on the way


def json_files(folder: Path) -> Found:
    """The *.json files below ``folder``, the hidden ones left out, and the links to folders, which are
    followed, each real folder once."""
    found, hidden, links, seen = [], [], [], set()
    for root, dirs, names in os.walk(folder, followlinks=True):
        st = os.stat(root)
        if (st.st_dev, st.st_ino) in seen:  # a link back up the tree, or a second name of a folder
            dirs[:] = []
            continue
        seen.add((st.st_dev, st.st_ino))
        hidden.extend(Path(root) / d for d in dirs if d.startswith("."))
        dirs[:] = [d for d in dirs if not d.startswith(".")]
        linked = {d for d in dirs if os.path.islink(os.path.join(root, d))}
        links.extend(Path(root) / d for d in sorted(linked))
        # real folders before links: a folder that a link also reaches keeps its own name in the output
        dirs.sort(key=lambda d: (d in linked, d))
        for name in names:
            path = Path(root) / name
            if name.endswith(".json") and (path.is_file() or path.is_symlink()):  # a broken link fails at its read
                (hidden if name.startswith(".") else found).append(path)
    return Found(sorted(found), sorted(hidden), links)


def link_into(folder: Path, target: Path, links: list[Path] | None = None) -> Path | None:
    """A link below ``folder`` (``links``: json_files' of it, if known) that leads into ``target`` or a
    folder in it, where ``folder`` itself is not in ``target``; else None."""
    into = Path(os.path.realpath(target))
    if not folder.is_dir() or Path(os.path.realpath(folder)).is_relative_to(into):
        return None
    links = json_files(folder).links if links is None else links
    return next((link for link in links if Path(os.path.realpath(link)).is_relative_to(into)), None)


def plan_jobs(src: Path, dst: Path, hidden: list | None = None) -> list[Job]:
    """One job per JSON file: a single file, or every *.json below a folder (hidden ones left out, and
    appended to ``hidden`` if given), mirrored under ``dst``."""
    if archive_kind(dst) and not dst.is_dir():
        what = "a folder is written to a folder" if src.is_dir() else "a JSON file is written as a JSON file"
        raise InputError(f"{what}, not into an archive: give a name without {archive_kind(dst)}", str(dst))
    if src.is_dir():
        found = json_files(src)
        files = found.files
        if hidden is not None:
            hidden.extend(found.hidden)
        if not files:
            raise InputError("no *.json files below this folder", str(src))
        link = link_into(src, dst, found.links)
        if link is not None:  # the run (or the next) would read what it writes
            raise InputError(f"a link inside the input leads into the output folder {dst}", str(link))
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
