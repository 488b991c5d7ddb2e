"""User-facing input errors: one line that names the file and, where it helps, the JSON path."""
from __future__ import annotations


class InputError(Exception):
    """Bad input from the user. The CLI prints it as one line and exits with status 2."""

    def __init__(self, message: str, file: str | None = None, path: str | None = None):
        super().__init__(message)
        self.message = message
        self.file = file
        self.path = path

    def __str__(self) -> str:
        where = ": ".join(p for p in (self.file, self.path) if p)
        return f"{where}: {self.message}" if where else self.message


class ResultsNeedImages(InputError):
    """A COCO results list read without the ground truth that gives its frames (``--images``)."""
