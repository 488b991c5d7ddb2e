"""The progress bar of a run over many files: files and poses done, poses per second and the time
left. The estimate is by input bytes, so that a few large files among many small ones do not throw
it off. Shown on a terminal only (tqdm's ``disable=None``), never with ``enabled=False`` (--quiet)."""

from __future__ import annotations

import os
import sys
import time

from tqdm import tqdm

BAR_FORMAT = "{desc}: {percentage:3.0f}%|{bar}| {counts} [{elapsed}<{remaining}]"


class _Bar(tqdm):
    """tqdm with the run's own counts in its line."""

    def __init__(self, *args, counts: str = "", **kwargs):
        self.counts = counts
        super().__init__(*args, **kwargs)

    @property
    def format_dict(self):
        return {**super().format_dict, "counts": self.counts}


class FilesBar:
    def __init__(self, sources: list[os.PathLike], enabled: bool = True):
        self.files_total = len(sources)
        self.files = self.poses = 0
        self._start = time.monotonic()
        # one byte more per file: empty files still move the bar
        self._bar = _Bar(
            total=sum(_size(p) + 1 for p in sources),
            desc="files",
            bar_format=BAR_FORMAT,
            disable=True if not enabled else None,
            file=sys.stderr,
            counts=self._counts(),
        )

    def update(self, sources: list[os.PathLike], poses: int) -> None:
        """``sources``: the input files just finished (done or failed); ``poses``: theirs."""
        self.files += len(sources)
        self.poses += poses
        self._bar.counts = self._counts()
        self._bar.update(sum(_size(p) + 1 for p in sources))

    def _counts(self) -> str:
        rate = self.poses / max(time.monotonic() - self._start, 1e-9)
        return f"{self.files}/{self.files_total} files, {self.poses:,} poses, {rate:,.0f} poses/s"

    def close(self) -> None:
        self._bar.close()


def _size(path: os.PathLike) -> int:
    try:
        return os.path.getsize(path)
    except OSError:
        return 0
