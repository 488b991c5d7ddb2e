"""What a run leaves behind when it is stopped: nothing.

SIGTERM (kill, timeout, Slurm, docker stop) is handled like Ctrl-C: it raises :class:`Stopped`
(a KeyboardInterrupt) in the main process, so every temporary file and folder is removed on the
way out and the exit status is 128 + the signal (143). Worker processes are killed by SIGTERM when
their parent stops them or dies, even by SIGKILL (Linux: PR_SET_PDEATHSIG); a stopping parent
removes the temporary files they were writing. Temporary folders
are named ``jarfix-tmp-<pid>-XXXXXXXX``: one whose process is gone (a SIGKILL) is removed by the next run.

One run at a time writes an output: :func:`output_lock` holds an flock on ``.NAME.jarfix-lock`` beside
it for the run (the kernel drops it when the process dies, however it dies: a lock file left by a killed
run blocks nothing).
"""

from __future__ import annotations

import ctypes
import errno
import fcntl
import os
import re
import shutil
import signal
import sys
import tempfile
import threading
from contextlib import contextmanager
from pathlib import Path

from jarfix.errors import InputError

PREFIX = "jarfix-tmp-"
_OWNED = re.compile(re.escape(PREFIX) + r"(\d+)-[a-z0-9_]{8}")  # tempfile.mkdtemp's 8 random characters
PR_SET_PDEATHSIG = 1


class Stopped(KeyboardInterrupt):
    """The run was stopped by a signal."""

    def __init__(self, signum: int):
        super().__init__(signal.Signals(signum).name)
        self.signum = signum


def _raise_stopped(signum, frame):
    signal.signal(signum, signal.SIG_IGN)  # once: a second signal must not cut the clean-up short
    raise Stopped(signum)


@contextmanager
def sigterm_stops():
    """In the main process: SIGTERM stops the run as Ctrl-C does (the handler before is restored)."""
    if threading.current_thread() is not threading.main_thread():
        yield
        return
    previous = signal.signal(signal.SIGTERM, _raise_stopped)
    try:
        yield
    finally:
        signal.signal(signal.SIGTERM, previous)


def exit_status(interrupt: KeyboardInterrupt) -> int:
    return 128 + (interrupt.signum if isinstance(interrupt, Stopped) else signal.SIGINT)


def worker_init() -> None:
    """In a worker: Ctrl-C is the parent's to handle; SIGTERM (from the pool, or from the kernel when
    the parent dies) kills it at once, as by default. Not a Python handler: a worker with threads
    (BLAS) may take the signal on another thread and never run it. The parent removes what a killed
    worker was writing (:func:`remove_temporaries`)."""
    parent = os.getppid()
    signal.signal(signal.SIGINT, signal.SIG_IGN)
    signal.signal(signal.SIGTERM, signal.SIG_DFL)
    if sys.platform.startswith("linux"):
        try:
            ctypes.CDLL(None, use_errno=True).prctl(PR_SET_PDEATHSIG, signal.SIGTERM)
        except (OSError, AttributeError):
            pass
    if os.getppid() != parent:  # the parent died before the death signal was set up
        os._exit(128 + signal.SIGTERM)


def remove_temporaries(targets) -> None:
    """Remove the temporary files that jarfix.adapters.jsonio.write_text_atomic leaves beside ``targets``
    (``.NAME.XXXXXXXX.tmp``) when its process is killed in the middle of a write."""
    by_folder: dict[Path, set[str]] = {}
    for target in targets:
        by_folder.setdefault(Path(target).parent, set()).add(Path(target).name)
    for folder, names in by_folder.items():
        try:
            entries = list(os.scandir(folder))
        except OSError:
            continue
        for entry in entries:
            if (
                entry.name.startswith(".")
                and entry.name.endswith(".tmp")
                and entry.name[1:-4].rsplit(".", 1)[0] in names
            ):
                try:
                    os.unlink(entry.path)
                except OSError:
                    pass


def temp_folder() -> Path:
    """A new private temporary folder of this run; stale ones of dead runs are removed first."""
    remove_stale()
    return Path(tempfile.mkdtemp(prefix=f"{PREFIX}{os.getpid()}-"))


def _alive(pid: int) -> bool:
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    except PermissionError:  # someone else's process
        return True
    return True


def remove_stale(root: str | None = None) -> list[Path]:
    """Remove this user's jarfix temporary folders whose process is gone; returns them."""
    root = Path(root or tempfile.gettempdir())
    removed = []
    try:
        entries = list(os.scandir(root))
    except OSError:
        return removed
    for entry in entries:
        m = _OWNED.fullmatch(entry.name)
        if m is None or int(m.group(1)) == os.getpid():
            continue
        try:
            if not entry.is_dir(follow_symlinks=False) or entry.stat(follow_symlinks=False).st_uid != os.getuid():
                continue
        except OSError:
            continue
        if not _alive(int(m.group(1))):
            shutil.rmtree(entry.path, ignore_errors=True)
            removed.append(Path(entry.path))
    return removed


LOCK_SUFFIX = ".jarfix-lock"
# a folder where no lock file can be made (read-only, full) is one no run can write into either: the run
# goes on unlocked, and a write it needs fails naming its output
_UNLOCKABLE = (errno.EACCES, errno.EPERM, errno.EROFS, errno.ENOSPC, errno.EDQUOT)


def lock_path(output: Path) -> Path:
    """The lock of an output folder, file or archive: hidden, beside it (an archive's ``OUT.partial/`` too),
    links resolved (two names of one output share its lock; ``.`` is locked in its parent folder)."""
    output = Path(os.path.realpath(output))
    return output.parent / f".{output.name}{LOCK_SUFFIX}"


def _holder(path: Path) -> str:
    try:
        pid = path.read_text(encoding="ascii").strip()
    except (OSError, UnicodeDecodeError):
        return ""
    return f" (pid {pid})" if pid.isdigit() else ""


def _missing_folders(folder: Path) -> list[Path]:
    """``folder`` and those above it that do not exist yet, deepest first."""
    missing = []
    while not folder.exists() and folder != folder.parent:
        missing.append(folder)
        folder = folder.parent
    return missing


def _acquire(path: Path, output: Path) -> int | None:
    """An open ``path`` holding its flock; None where no lock can be had (a folder no run can write
    into, a file system without locks). Refused (InputError) while another process holds it."""
    while True:
        try:
            path.parent.mkdir(parents=True, exist_ok=True)
            fd = os.open(path, os.O_RDWR | os.O_CREAT | os.O_NOFOLLOW, 0o666)  # a link there: refused
        except OSError as e:
            if e.errno in _UNLOCKABLE:
                return None
            if e.errno == errno.ELOOP:
                raise InputError(f"a link is in the way of its lock ({path.name}): move it away", str(output)) from None
            raise OSError(e.errno, f"cannot lock the output ({e.strerror})", str(output)) from None
        try:
            fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
        except BlockingIOError:
            os.close(fd)
            raise InputError(
                f"another jarfix run{_holder(path)} is writing this output: wait for it to end, or give another output",
                str(output),
            ) from None
        except OSError:  # a file system without locks (some network ones): nothing to hold
            os.close(fd)
            path.unlink(missing_ok=True)
            return None
        try:
            if os.path.samestat(os.fstat(fd), os.stat(path)):
                return fd
        except FileNotFoundError:  # removed by the run that held it, after this one opened it
            pass
        os.close(fd)  # that run removed it: try again with the file there now


@contextmanager
def output_lock(output: Path, reads=()):
    """Hold the lock of ``output`` for the block, or refuse (InputError) while another process holds it,
    or where the lock file would be one of the files the run ``reads``. The lock file records the
    holder's pid for that message and is removed on the way out (Ctrl-C and SIGTERM included), while
    still held: a run that opened it meanwhile sees another file and tries again. Folders made for the
    lock are removed again if the run left them empty."""
    from jarfix.batch.outputs import check_reads_kept

    path = lock_path(Path(output))
    check_reads_kept({path: "lock"}, reads)
    made = _missing_folders(path.parent)
    fd = None
    try:
        fd = _acquire(path, Path(output))
        if fd is not None:
            try:
                os.ftruncate(fd, 0)
                os.write(fd, f"{os.getpid()}\n".encode("ascii"))
            except OSError:  # the pid only helps the message of a run refused meanwhile
                pass
        yield None if fd is None else path
    finally:
        if fd is not None:  # removed while held
            try:
                path.unlink()
            except OSError:
                pass
            os.close(fd)  # releases the flock
        for folder in made:
            try:
                folder.rmdir()
            except OSError:  # the run wrote into it (or another did)
                break
