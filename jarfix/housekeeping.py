"""What a run leaves behind when it is stopped: nothing.

SIGTERM (kill, timeout, Slurm, docker stop) is handled like Ctrl-C: it raises :class:`Stopped`
(a KeyboardInterrupt) in the main process, so every temporary file and folder is removed on the
way out and the exit status is 128 + the signal (143). Worker processes are killed by SIGTERM when
their parent stops them or dies, even by SIGKILL (Linux: PR_SET_PDEATHSIG); a stopping parent
removes the temporary files they were writing. Temporary folders
are named ``jarfix-tmp-<pid>-XXXXXXXX``: one whose process is gone (a SIGKILL) is removed by the next run.
"""
from __future__ import annotations

import ctypes
import os
import re
import shutil
import signal
import sys
import tempfile
import threading
from contextlib import contextmanager
from pathlib import Path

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
    """Remove the temporary files that jarfix.jsonio.write_text_atomic leaves beside ``targets``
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
            if entry.name.startswith(".") and entry.name.endswith(".tmp") \
                    and entry.name[1:-4].rsplit(".", 1)[0] in names:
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
