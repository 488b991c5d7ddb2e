"""Archives in and out (.zip, .tar, .tar.gz, .tgz, .tar.bz2, .tar.xz), member by member.

Every member is checked before anything is unpacked: a name that leaves the archive, a link out of
it, a device, a name given twice, a member larger than the size limit or compressed more than the
ratio limit (a zip bomb) refuse the whole archive, and so do more members than the count limit, or
JSON members that would unpack to more than the total limit (:class:`Limits`). Only the JSON members are unpacked
(into one
temporary folder named ``jarfix-tmp-<pid>-XXXXXXXX``, removed afterwards, or by the next run if this one was
killed); the output archive streams every other member from the input unchanged, in the input's
order, with the input's times and modes, so the same input gives the same bytes.
"""

from __future__ import annotations

import copy
import gzip
import lzma
import os
import posixpath
import shutil
import stat
import struct
import tarfile
import tempfile
import zipfile
import zlib
from collections.abc import Iterator
from contextlib import contextmanager
from dataclasses import dataclass, field
from pathlib import Path

from jarfix.adapters.jsonio import atomic_target
from jarfix.batch import files, housekeeping
from jarfix.errors import InputError

MAX_MEMBER_MB = 1024  # default --max-member-mb: the largest public keypoint files are a few hundred MB
MAX_RATIO = 100.0  # default --max-ratio: JSON compresses 5-20x; a bomb 1000x and more
RATIO_FLOOR = 1 << 20  # members smaller than this (bytes) are not judged by their ratio
MAX_MEMBERS = 100_000  # default --max-members: a file each in the work folder
UNPACKED_FLOOR = 64 << 20  # bytes: JSON members unpacking to less than this are not judged by the archive's ratio
CHUNK = 1 << 20
TAR_MODES = {".tar": "", ".tar.gz": "gz", ".tgz": "gz", ".tar.bz2": "bz2", ".tar.xz": "xz"}


@dataclass(frozen=True)
class Limits:
    max_member_bytes: int = MAX_MEMBER_MB << 20
    max_ratio: float = MAX_RATIO
    # the JSON members' total (--max-unpacked-mb); None: --max-ratio times the archive's size, and at
    # most half the free space of the disk they are unpacked on (the refined members go there too)
    max_unpacked_bytes: int | None = None
    max_members: int = MAX_MEMBERS


@dataclass
class Member:
    name: str  # as stored
    path: str  # normalised, relative
    size: int
    is_file: bool
    info: object  # zipfile.ZipInfo or tarfile.TarInfo


@dataclass
class Archive:
    """An input archive, its checked members, and its JSON members unpacked under ``folder``."""

    source: Path
    members: list[Member]
    folder: Path
    notes: list[str] = field(default_factory=list)

    @property
    def kind(self) -> str:
        return files.archive_kind(self.source)

    def json_members(self) -> list[Member]:
        return [m for m in self.members if m.is_file and _is_annotation(m.path)]

    def jobs(self, output: Path) -> list[files.Job]:
        """One job per JSON member: read from ``folder/in``, written to ``folder/out``; messages name
        them ``archive:member``."""
        return [
            files.Job(
                self.folder / "in" / m.path,
                self.folder / "out" / m.path,
                m.path,
                shown_source=f"{self.source}:{m.name}",
                shown_target=f"{output}:{m.name}",
            )
            for m in self.json_members()
        ]

    def pack(self, output: Path) -> None:
        """Write the output archive: the refined JSON members from ``folder/out``, every other member
        streamed from the input; atomically, with the input archive's mode."""
        kind = files.archive_kind(output)
        with atomic_target(output, mode=stat.S_IMODE(os.stat(self.source).st_mode)) as tmp, open(tmp, "wb") as raw:
            try:
                if kind == ".zip":
                    self._pack_zip(raw)
                else:
                    self._pack_tar(raw, TAR_MODES[kind])
            except DAMAGED as e:
                # a member streamed from the input (one jarfix did not read: not JSON) is damaged
                raise InputError(f"cannot copy a member: {_one_line(e)}", str(self.source)) from None

    def _refined(self, m: Member) -> Path | None:
        path = self.folder / "out" / m.path
        return path if m.is_file and _is_annotation(m.path) and path.is_file() else None

    def _pack_zip(self, raw) -> None:
        with zipfile.ZipFile(self.source) as zin, zipfile.ZipFile(raw, "w") as zout:
            zout.comment = zin.comment
            for m in self.members:
                info = m.info
                new = zipfile.ZipInfo(m.name, date_time=info.date_time)
                new.external_attr, new.comment, new.create_system = info.external_attr, info.comment, info.create_system
                new.extra = _kept_extra(info.extra)  # the exact times (Info-ZIP's), ids; zipfile writes zip64's
                new.compress_type = info.compress_type
                if info.is_dir():
                    zout.writestr(new, b"")
                    continue
                refined = self._refined(m)
                large = max(m.size, refined.stat().st_size if refined else 0) >= 1 << 31
                with (
                    open(refined, "rb") if refined else zin.open(info) as f,
                    zout.open(new, "w", force_zip64=large) as out,
                ):
                    shutil.copyfileobj(f, out, CHUNK)

    def _pack_tar(self, raw, compression: str) -> None:
        # gzip's header would hold the temporary file's name and the time: neither goes in
        sink = gzip.GzipFile(filename="", mode="wb", fileobj=raw, mtime=0) if compression == "gz" else raw
        mode = "w:" + compression if compression in ("bz2", "xz") else "w"
        try:
            with (
                tarfile.open(self.source, "r:" + TAR_MODES[self.kind]) as tin,
                tarfile.open(fileobj=sink, mode=mode, format=tin.format, pax_headers=tin.pax_headers) as tout,
            ):
                for m in self.members:
                    info = m.info
                    refined = self._refined(m)
                    if refined is not None:
                        new = copy.copy(info)
                        new.size = refined.stat().st_size
                        new.pax_headers = {k: v for k, v in info.pax_headers.items() if k != "size"}
                        with open(refined, "rb") as f:
                            tout.addfile(new, f)
                    else:
                        tout.addfile(info, tin.extractfile(info) if info.isfile() else None)
        finally:
            if sink is not raw:
                sink.close()


def _is_annotation(path: str) -> bool:
    """A JSON member that is no hidden file and in no hidden folder (as jarfix.batch.files.json_files)."""
    return path.endswith(".json") and not any(part.startswith(".") for part in path.split("/"))


def _normalised(name: str, archive: Path) -> str:
    path = posixpath.normpath(name.replace("\\", "/")).lstrip("/") if name else ""
    if path == "." and not os.path.isabs(name):  # the root folder itself ("./", as tar -C DIR . writes it)
        return path
    if not path or path.startswith("../") or path == ".." or os.path.isabs(name):
        raise InputError(f"archive member {name!r} points outside the archive", str(archive))
    return path


def _one_line(e: BaseException) -> str:
    text = str(e).strip().splitlines()
    return text[0] if text else type(e).__name__


# what reading a damaged archive raises (zipfile's, tarfile's, and the decompressors' own errors)
DAMAGED = (zipfile.BadZipFile, tarfile.TarError, EOFError, zlib.error, lzma.LZMAError, gzip.BadGzipFile)
MAX_NAME_BYTES = 255  # a file name's longest part on Linux file systems
MAX_PATH_BYTES = 1024  # a member's whole name: it is unpacked below OUT.partial/in/, and a path has at most 4,096


def read_members(archive: Path, limits: Limits) -> list[Member]:
    """The archive's members, checked (see the module docstring); nothing is unpacked."""
    if not archive.is_file():
        raise InputError("no such file", str(archive))
    kind = files.archive_kind(archive)
    archive_bytes = max(archive.stat().st_size, 1)
    try:
        if kind == ".zip":
            with zipfile.ZipFile(archive) as z:
                _check_count(len(z.infolist()), archive, limits)
                members = [_zip_member(i, archive, z) for i in z.infolist()]
        else:
            with tarfile.open(archive, "r:" + TAR_MODES[kind]) as t:
                members = []
                for info in t:  # counted as they are read: a tar's list is only known at its end
                    _check_count(len(members) + 1, archive, limits)
                    members.append(_tar_member(info, archive))
    except (*DAMAGED, OSError, ValueError, NotImplementedError) as e:
        raise InputError(f"cannot read the archive as {kind} ({_one_line(e)})", str(archive)) from None
    seen: dict[str, str] = {}
    for m in members:
        where = f"{archive}:{m.name}"
        if m.path in seen:
            raise InputError(
                f"member name given twice (also {seen[m.path]!r}): refused, one would hide the other", where
            )
        seen[m.path] = m.name
        if m.path == "." and m.is_file:
            raise InputError("a file member named as the archive's root folder", where)
        if any(len(part.encode("utf-8", "surrogateescape")) > MAX_NAME_BYTES for part in m.path.split("/")):
            raise InputError(
                f"member name with a part longer than {MAX_NAME_BYTES} bytes: it cannot be unpacked", where
            )
        if len(m.path.encode("utf-8", "surrogateescape")) > MAX_PATH_BYTES:
            raise InputError(f"member name longer than {MAX_PATH_BYTES:,} bytes: it cannot be unpacked", where)
        if m.size > limits.max_member_bytes:
            raise InputError(
                f"member of {m.size / 2**20:.0f} MB, more than --max-member-mb {limits.max_member_bytes / 2**20:.0f}",
                where,
            )
        packed = m.info.compress_size if kind == ".zip" else archive_bytes
        if m.size > RATIO_FLOOR and m.size / max(packed, 1) > limits.max_ratio:
            raise InputError(
                f"member compressed {m.size / max(packed, 1):.0f}x, more than --max-ratio "
                f"{limits.max_ratio:g} (a zip bomb?)",
                where,
            )
    folders = {"/".join(parts[:k]) for parts in (m.path.split("/") for m in members) for k in range(1, len(parts))}
    for m in members:  # a file that other members' names put a folder in place of
        if m.is_file and m.path in folders:
            raise InputError(
                "member is a file, and other members' names make it a folder: it cannot be unpacked",
                f"{archive}:{m.name}",
            )
    return members


def _check_count(count: int, archive: Path, limits: Limits) -> None:
    if count > limits.max_members:
        raise InputError(f"more than --max-members {limits.max_members} members", str(archive))


def check_unpacked(archive: Path, members: list[Member], limits: Limits, folder: Path) -> None:
    """Refuse an archive whose JSON members (``members``) unpack to more than the limit (Limits.max_unpacked_bytes)
    into ``folder``, before anything is unpacked."""
    total = sum(m.size for m in members)
    if limits.max_unpacked_bytes is not None:
        if total > limits.max_unpacked_bytes:
            raise InputError(
                f"its JSON members unpack to {_mb(total)}, more than --max-unpacked-mb "
                f"{limits.max_unpacked_bytes >> 20}",
                str(archive),
            )
        return
    packed = max(archive.stat().st_size, 1)
    if total > max(UNPACKED_FLOOR, limits.max_ratio * packed):
        raise InputError(
            f"its JSON members unpack to {_mb(total)}, {total / packed:.0f}x the archive's size, more "
            f"than --max-ratio {limits.max_ratio:g} (a zip bomb? --max-unpacked-mb allows more)",
            str(archive),
        )
    free = shutil.disk_usage(_existing(folder)).free
    if total > free // 2:
        raise InputError(
            f"its JSON members unpack to {_mb(total)}, more than half the free disk space "
            f"({_mb(free)}) where they are unpacked and refined (--max-unpacked-mb allows more)",
            str(archive),
        )


def _mb(size: int) -> str:
    return f"{size / 2**20:.1f} MB"


def _existing(folder: Path) -> Path:
    while not folder.exists() and folder.parent != folder:
        folder = folder.parent
    return folder


MAX_LINK_BYTES = 4096  # a symbolic link member's target (PATH_MAX)
ZIP64_EXTRA = 0x0001  # the extra field zipfile writes itself


def _kept_extra(extra: bytes) -> bytes:
    """A zip member's extra fields without the zip64 one (zipfile adds its own where it needs one)."""
    kept, at = [], 0
    while at + 4 <= len(extra):
        tag, size = struct.unpack("<HH", extra[at : at + 4])
        if tag != ZIP64_EXTRA:
            kept.append(extra[at : at + 4 + size])
        at += 4 + size
    return b"".join(kept)


def _zip_name(info: zipfile.ZipInfo) -> str:
    """The member's name. Info-ZIP on Linux stores UTF-8 names without the UTF-8 flag, which zipfile then
    reads as cp437: those are read back as UTF-8 (written out, the name's bytes are the same)."""
    if info.flag_bits & 0x800 or info.filename.isascii():
        return info.filename
    try:
        return info.filename.encode("cp437").decode("utf-8")
    except (UnicodeEncodeError, UnicodeDecodeError):
        return info.filename


def _zip_member(info: zipfile.ZipInfo, archive: Path, z: zipfile.ZipFile) -> Member:
    name = _zip_name(info)
    path = _normalised(name, archive)
    if info.flag_bits & 0x1:
        raise InputError("member is encrypted", f"{archive}:{name}")
    if stat.S_ISLNK(info.external_attr >> 16):  # a symbolic link (Info-ZIP's zip -y): its data is its target
        target = (
            z.read(info)[: MAX_LINK_BYTES + 1].decode("utf-8", "surrogateescape")
            if info.file_size <= MAX_LINK_BYTES
            else ""
        )
        inside = posixpath.normpath(posixpath.join(posixpath.dirname(path), target))
        if not target or target.startswith("/") or inside == ".." or inside.startswith("../"):
            raise InputError(f"archive member refused (a link to {target!r}, out of the archive)", f"{archive}:{name}")
        return Member(name, path, 0, False, info)  # copied as it is, never read as a file
    folder = info.is_dir() or name.endswith("\\")  # a Windows tool's folder entry ends in a backslash
    return Member(name, path, info.file_size, not folder, info)


def _tar_member(info: tarfile.TarInfo, archive: Path) -> Member:
    path = _normalised(info.name, archive)
    try:
        tarfile.data_filter(info, "/nonexistent-root")  # links out of the tree, devices, absolute names
    except tarfile.FilterError as e:
        raise InputError(f"archive member refused ({_one_line(e)})", f"{archive}:{info.name}") from None
    return Member(info.name, path, info.size if info.isfile() else 0, info.isfile(), info)


def _extract(archive: Path, members: list[Member], folder: Path, kind: str) -> None:
    def copy(src, m: Member) -> None:
        target = folder / m.path
        target.parent.mkdir(parents=True, exist_ok=True)
        written = 0
        try:
            with open(target, "wb") as out:
                while chunk := src.read(CHUNK):
                    written += len(chunk)
                    if written > m.size:  # never more than the header declared (and was checked)
                        raise InputError("member holds more data than its header says", f"{archive}:{m.name}")
                    out.write(chunk)
        except OSError as e:  # the work folder's disk, not the archive (its errors are zipfile's and tarfile's)
            raise OSError(e.errno, f"cannot unpack {archive}:{m.name} ({e.strerror})", str(folder)) from None

    try:
        if kind == ".zip":
            with zipfile.ZipFile(archive) as z:
                for m in members:
                    with z.open(m.info) as src:
                        copy(src, m)
        else:
            with tarfile.open(archive, "r:" + TAR_MODES[kind]) as t:
                for m in members:
                    copy(t.extractfile(m.info), m)
    except (*DAMAGED, ValueError, NotImplementedError, RuntimeError) as e:
        raise InputError(f"cannot unpack the archive ({_one_line(e)})", str(archive)) from None


@contextmanager
def opened(archive: Path, limits: Limits = Limits(), work: Path | None = None) -> Iterator[Archive]:
    """Check the archive's members and unpack its JSON members into a temporary folder, or into
    ``work/in`` (a work folder the caller keeps and removes: ``work/out`` may hold a resumed run's members)."""
    members = read_members(archive, limits)
    wanted = [m for m in members if m.is_file and _is_annotation(m.path)]
    if not wanted:
        raise InputError("no *.json members in this archive", str(archive))
    check_unpacked(archive, wanted, limits, work if work is not None else Path(tempfile.gettempdir()))
    folder = housekeeping.temp_folder() if work is None else work
    try:
        _extract(archive, wanted, folder / "in", files.archive_kind(archive))
        notes = [
            f"{archive}:{m.name}: a nested archive, copied unchanged (its files are not refined)"
            for m in members
            if m.is_file and files.archive_kind(m.path)
        ]
        hidden = [m for m in members if m.is_file and m.path.endswith(".json") and not _is_annotation(m.path)]
        if hidden:
            notes.append(
                f"{archive}: {len(hidden)} hidden JSON member(s) copied unchanged (names starting with "
                f"'.'; first: {hidden[0].name})"
            )
        yield Archive(archive, members, folder, notes)
    finally:
        shutil.rmtree(folder if work is None else folder / "in", ignore_errors=True)


@contextmanager
def unpacked(archive: Path, limits: Limits = Limits()) -> Iterator[Path]:
    """The archive's JSON members unpacked into a temporary folder (for reading only)."""
    with opened(archive, limits) as a:
        yield a.folder / "in"
