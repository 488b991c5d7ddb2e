"""Strict JSON reading and atomic, style-preserving JSON writing."""
from __future__ import annotations

import glob
import json
import os
import re
import tempfile
from contextlib import contextmanager
from pathlib import Path
from typing import Any, Iterator

from jarfix.errors import InputError


def _reject_constant(name: str):
    raise ValueError(f"{name} is not a valid JSON number")


def load_json(path: str | os.PathLike) -> tuple[Any, dict]:
    """Parse a JSON file strictly (no NaN/Infinity) and return (document, style).

    The style records how the file was laid out, so that :func:`dump_json` writes it back alike.
    """
    path = str(path)
    try:
        with open(path, "rb") as f:
            raw = f.read()
    except OSError as e:
        raise InputError(f"cannot read file ({e.strerror})", path) from None
    try:
        text = raw.decode("utf-8-sig")
    except UnicodeDecodeError:
        raise InputError("not UTF-8 text", path) from None
    if not text.strip():
        raise InputError("file is empty", path)
    try:
        doc = json.loads(text, parse_constant=_reject_constant)
    except json.JSONDecodeError as e:
        raise InputError(f"invalid JSON at line {e.lineno} column {e.colno}: {e.msg}", path) from None
    except ValueError as e:  # NaN / Infinity
        raise InputError(str(e), path) from None
    return doc, detect_style(text)


def detect_style(text: str) -> dict:
    head = text[:4096]
    m = re.match(r"\s*[\[{]\s*?\n([ \t]+)\S", head)
    indent = None if m is None else (m.group(1) if "\t" in m.group(1) else len(m.group(1)))
    if indent is not None:
        separators = (",", ": ")
    else:  # the spacing after the first key tells json.dumps' compact layout from its default one
        m = re.match(r'\s*[\[{]\s*(?:\{\s*)?"(?:[^"\\]|\\.)*"(\s*):', head)
        separators = (", ", ": ") if m is None or head[m.end():m.end() + 1] == " " else (",", ":")
    return {
        "indent": indent,
        "separators": separators,
        "ensure_ascii": text.isascii(),
        "trailing_newline": text.endswith("\n"),
    }


def dump_json(doc: Any, path: str | os.PathLike, style: dict | None = None) -> None:
    """Write ``doc`` to ``path`` atomically: a temporary file in the same folder, then a rename."""
    style = style or {"indent": None, "separators": (",", ":"), "ensure_ascii": True}
    text = json.dumps(
        doc,
        indent=style.get("indent"),
        separators=tuple(style.get("separators", (",", ":"))),
        ensure_ascii=style.get("ensure_ascii", True),
        allow_nan=False,
    )
    if style.get("trailing_newline"):
        text += "\n"
    write_text_atomic(path, text)


def _umask() -> int:
    mask = os.umask(0)
    os.umask(mask)
    return mask


TEMP_SUFFIX = ".tmp"


def remove_stale_temp_files(path: Path) -> None:
    """Remove what a killed run left of its temporary files for ``path`` (see atomic_target)."""
    for tmp in path.parent.glob(f"{glob.escape('.' + path.name)}.*{TEMP_SUFFIX}"):
        tmp.unlink(missing_ok=True)


def write_text_atomic(path: str | os.PathLike, text: str) -> None:
    with atomic_target(Path(path)) as tmp:
        with open(tmp, "w", encoding="utf-8") as f:
            f.write(text)


@contextmanager
def atomic_target(path: Path) -> Iterator[str]:
    """A temporary file next to ``path`` to write into: renamed onto ``path`` when the block succeeds,
    removed when it fails (an interrupted run leaves no half-written file)."""
    path.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp = tempfile.mkstemp(prefix=f".{path.name}.", suffix=TEMP_SUFFIX, dir=path.parent)
    os.close(fd)
    try:
        yield tmp
        os.chmod(tmp, 0o666 & ~_umask())  # mkstemp makes the file private; an output file is not
        os.replace(tmp, path)
    except BaseException:
        if os.path.exists(tmp):
            os.unlink(tmp)
        raise
