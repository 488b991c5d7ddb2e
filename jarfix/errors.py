"""User-facing input errors: one line that names the file and, where it helps, the JSON path."""

from __future__ import annotations

import re

NAME_CHARS = 300  # a file or a JSON path named in a message: longer ones are cut in the middle
LINE_CHARS = 2000  # a line the command prints: longer ones are cut in the middle


class InputError(Exception):
    """Bad input from the user. The CLI prints it as one line and exits with status 2."""

    def __init__(self, message: str, file: str | None = None, path: str | None = None):
        super().__init__(message)
        self.message = message
        self.file = file
        self.path = path

    def __str__(self) -> str:
        where = ": ".join(middle(p, NAME_CHARS) for p in (self.file, self.path) if p)
        return f"{where}: {self.message}" if where else self.message


class ResultsNeedImages(InputError):
    """A COCO results list read without the ground truth that gives its frames (``--images``)."""


# A name from the input (a file, an archive member, a JSON path, an id) printed on a terminal or written
# into a report's text: C0/C1 control characters, line and paragraph separators and the format characters
# (bidirectional overrides among them) could clear the screen, set the window title or forge a line; a
# file name's undecodable bytes (surrogateescape, U+DC80-U+DCFF) cannot be encoded at all. Each is shown as
# its escape: \x1b, \n, \u202e, and \xff for the byte 0xFF.
_UNSAFE = re.compile(
    r"[\x00-\x1f\x7f-\x9f\u00ad\u061c\u180e\u200b-\u200f\u2028-\u202e\u2060-\u206f\ufeff"
    r"\ufff9-\ufffb\ud800-\udfff]"
)


def _escape(match: re.Match) -> str:
    c = ord(match.group())
    if 0xDC80 <= c <= 0xDCFF:  # os.fsdecode's stand-in for an undecodable byte
        return f"\\x{c - 0xDC00:02x}"
    return {9: "\\t", 10: "\\n", 13: "\\r"}.get(c) or (f"\\x{c:02x}" if c <= 0xFF else f"\\u{c:04x}")


def shown(text, limit: int | None = None) -> str:
    """``text`` (any value: str() of it) safe to print or to write as UTF-8: the characters that could
    act on a terminal, or cannot be encoded, escaped; with ``limit``, at most that many characters (cut
    in the middle)."""
    text = _UNSAFE.sub(_escape, str(text))
    return text if limit is None else middle(text, limit)


def middle(text: str, limit: int) -> str:
    """``text`` of at most ``limit`` characters: a longer one keeps its start and its end."""
    if len(text) <= limit:
        return text
    head = (limit - 3) // 2
    return text[:head] + "..." + text[len(text) - (limit - 3 - head) :]
