"""Strict JSON reading and atomic, style-preserving JSON writing.

The documents are parsed and written by orjson where that gives exactly what the standard library's
json gives (3x faster to parse, 7x to write on the Penn Action folder), and by json otherwise:
:func:`load_json` lets json parse any file orjson refuses or might read differently (integers too
large for 64 bits, which orjson turns into floats; NaN, Infinity, lone surrogates, invalid JSON:
json's error messages), and :func:`dump_json` keeps orjson's bytes only where json.dumps would write
the same ones (compact or space-indented layout, no float written in orjson's other notation of
|x| < 1e-4, ASCII without DEL where the file was ASCII, no null more than the input held: orjson writes NaN as null).
"""

from __future__ import annotations

import gc
import json
import math
import os
import re
import stat
import sys
import tempfile
from collections.abc import Iterator
from contextlib import contextmanager
from pathlib import Path
from typing import Any

import orjson

from jarfix.errors import InputError


@contextmanager
def collector_paused() -> Iterator[None]:
    """Python's cyclic garbage collector off for the block (then as it was). A parsed document holds
    no cycles, but its millions of new lists and dicts set off collections that each walk the
    document so far: 0.4 of the 0.7 s that orjson takes on a 47 MB file (docs/speed.md)."""
    was = gc.isenabled()
    gc.disable()
    try:
        yield
    finally:
        if was:
            gc.enable()


MAX_NESTING = 1024  # levels of JSON nesting read: orjson's limit, and json's with the room below


def _loads_nested(text: str, levels: int, **options) -> Any:
    """json.loads(text, **options) reading ``levels`` levels of nesting and no more, as orjson does,
    however deep the caller's stack and whatever recursion limit it set (json takes its recursion
    from Python's limit: about 985 levels here by default). The limit is found by a bisection over
    parses of ``levels`` nested empty lists from this same frame, at the depth of the real parse."""
    was = sys.getrecursionlimit()
    probe = "[" * levels + "]" * levels
    depth, frame = 0, sys._getframe()
    while frame is not None:
        depth, frame = depth + 1, frame.f_back
    low, high = depth + 1, max(was, depth + 4 * levels)  # the probe fails at ``low``, parses at ``high``
    try:
        while high - low > 1:  # the smallest limit at which it parses: one level more then fails
            middle = (low + high) // 2
            sys.setrecursionlimit(middle)
            try:
                json.loads(probe)
                high = middle
            except RecursionError:
                low = middle
        sys.setrecursionlimit(high)
        return json.loads(text, **options)
    finally:
        sys.setrecursionlimit(was)


def _reject_constant(name: str):
    raise ValueError(f"{name} is not a valid JSON number")


_CONSTANT = re.compile(r"(?<=[\[:,\s])-?(NaN|Infinity)(?=[\s,\]}])")


def _where_constant(text: str, message: str) -> str:
    """ " at line L column C" of the first NaN/Infinity outside a string that the parser refused, if found."""
    if "is not a valid JSON number" not in message:
        return ""
    for m in _CONSTANT.finditer(text):
        before = text[: m.start()]
        if before.count('"') - before.count('\\"') & 1:  # inside a string (as far as quotes tell)
            continue
        line = before.count("\n") + 1
        return f" (at line {line} column {m.start() - before.rfind(chr(10))})"
    return ""


# bytes: a larger file is parsed by json, not orjson: orjson holds its own parse of the whole file
# beside the document it builds (for a 200 MB file, 1.58 GB at the peak of the parse against json's 1.19 GB)
LARGE_FILE_BYTES = 64 << 20


def _loads_large(body: bytes) -> Any:
    """The document orjson.loads(body) gives, by json, for a file that is valid UTF-8 (else
    orjson.JSONDecodeError, as orjson): what orjson refuses, json refuses too (NaN, Infinity, more
    nesting than MAX_NESTING) or reads as orjson does not (a lone surrogate escape), and load_json then
    reads it again by json's path, as for any file orjson refuses."""
    try:
        body.decode("utf-8")  # orjson's check, without keeping the text
    except UnicodeDecodeError as e:
        raise orjson.JSONDecodeError(str(e), "", 0) from None
    doc = _loads_nested(body, MAX_NESTING, parse_constant=_reject_constant)
    if body.find(b"\\u") >= 0 and find_value(doc, lambda v: type(v) is str and _LONE_SURROGATE.search(v)) is not None:
        raise orjson.JSONDecodeError("lone surrogate", "", 0)
    return doc


def load_json(path: str | os.PathLike) -> tuple[Any, dict]:
    """Parse a JSON file strictly (no NaN/Infinity) and return (document, style).

    The style records how the file was laid out, so that :func:`dump_json` writes it back alike, and
    holds the file's bytes (``raw``), which a writer can keep where nothing changed
    (jarfix.adapters.writeback.write_set).
    """
    path = str(path)
    try:
        with open(path, "rb") as f:
            raw = f.read()
    except OSError as e:
        raise InputError(f"cannot read file ({e.strerror})", path) from None
    body = raw[3:] if raw.startswith(b"\xef\xbb\xbf") else raw  # without a UTF-8 byte order mark
    if raw.translate(_DIGITS_AS_ZERO).find(b"0" * 19) < 0:  # else an integer orjson could read as a float
        try:
            with collector_paused():
                doc = orjson.loads(body) if len(body) < LARGE_FILE_BYTES else _loads_large(body)
        except (orjson.JSONDecodeError, ValueError, RecursionError):
            pass  # json parses it, or says why not
        else:  # valid UTF-8 (orjson checked): the first 16 kB hold the first 4,096 characters
            head = body[:16384].decode("utf-8", "ignore")
            # "booleans": whether any true/false can be in the document (jarfix.adapters.cocolike then
            # checks every keypoint value's type only where one can)
            return doc, {
                **_style(head, body.isascii(), body.endswith(b"\n")),
                "nulls": raw.count(b"null"),
                "booleans": raw.find(b"true") >= 0 or raw.find(b"false") >= 0,
                "raw": raw,
            }
    try:
        text = raw.decode("utf-8-sig")
    except UnicodeDecodeError:
        raise InputError("not UTF-8 text", path) from None
    if not text.strip():
        raise InputError("file is empty", path)
    try:
        with collector_paused():
            doc = _loads_nested(text, MAX_NESTING, parse_constant=_reject_constant)
    except json.JSONDecodeError as e:
        raise InputError(f"invalid JSON at line {e.lineno} column {e.colno}: {e.msg}", path) from None
    except ValueError as e:  # NaN / Infinity, an integer of more digits than Python reads
        raise InputError(str(e).splitlines()[0] + _where_constant(text, str(e)), path) from None
    except RecursionError:
        raise InputError("invalid JSON: nested too deeply", path) from None
    return doc, {**detect_style(text), "raw": raw}


_DIGITS_AS_ZERO = bytes.maketrans(b"0123456789", b"0" * 10)  # a run of digits found 8x faster than by a regex
# a digit before "e-", found from the literal "e-" (sre's fast literal search) and checked behind:
# 15x faster than rb"[0-9]e-", which tries the class at every byte of a large file
_NEGATIVE_EXPONENT = re.compile(rb"e-(?<=[0-9]e-)")


def _other_notation(out: bytes) -> bool:
    """A float in orjson's output that json.dumps writes otherwise (orjson: 0.00001 and 1e-6, json:
    1e-05 and 1e-06); looked for with bytes.find first, which is 20x faster than a regex."""
    return out.find(b"0.0000") >= 0 or (out.find(b"e-") >= 0 and _NEGATIVE_EXPONENT.search(out) is not None)


_LONE_SURROGATE = re.compile("[\ud800-\udfff]")


def surrogates_escaped(text: str) -> str:
    """JSON text of json.dumps(..., ensure_ascii=False) with its lone surrogates written as \\udcff escapes:
    UTF-8 can encode it, and json reads the same strings back (a file name's undecodable bytes)."""
    return _LONE_SURROGATE.sub(lambda m: f"\\u{ord(m.group()):04x}", text)


def json_path(parts: list) -> str:
    """``annotations[3].keypoints[4]`` from ["annotations", 3, "keypoints", 4]."""
    out = ""
    for p in parts:
        out += f"[{p}]" if isinstance(p, int) else (f".{p}" if out else str(p))
    return out


def find_value(doc: Any, predicate) -> str | None:
    """The JSON path of the first value (or object key) for which ``predicate`` holds, else None.
    Iterative, so any depth json.loads accepted is walked."""
    stack = [(doc, [])]
    while stack:
        value, parts = stack.pop()
        if predicate(value):
            return json_path(parts) or "(top level)"
        if isinstance(value, dict):
            for key in value:
                if predicate(key):
                    return json_path(parts + [key])
            stack.extend((v, parts + [k]) for k, v in reversed(value.items()))
        elif isinstance(value, list):
            stack.extend((v, parts + [i]) for i, v in reversed(list(enumerate(value))))
    return None


def detect_style(text: str) -> dict:
    return _style(text, text.isascii(), text.endswith("\n"))


def _style(head: str, ascii_only: bool, trailing_newline: bool) -> dict:
    """The layout of a file from its first 4,096 characters (``head`` may hold more), whether it is
    ASCII and whether it ends in a newline."""
    head = head[:4096]
    m = re.match(r"\s*[\[{]\s*?\n([ \t]+)\S", head)
    indent = None if m is None else (m.group(1) if "\t" in m.group(1) else len(m.group(1)))
    if indent is not None:
        separators = (",", ": ")
    else:  # the spacing after the first key tells json.dumps' compact layout from its default one
        m = re.match(r'\s*[\[{]\s*(?:\{\s*)?"(?:[^"\\]|\\.)*"(\s*):', head)
        separators = (", ", ": ") if m is None or head[m.end() : m.end() + 1] == " " else (",", ":")
    return {
        "indent": indent,
        "separators": separators,
        "ensure_ascii": ascii_only,
        "trailing_newline": trailing_newline,
    }


def dump_json(doc: Any, path: str | os.PathLike, style: dict | None = None) -> None:
    """Write ``doc`` to ``path`` atomically: a temporary file in the same folder, then a rename."""
    write_text_atomic(path, serialize(doc, style))


def serialize(doc: Any, style: dict | None = None) -> bytes:
    """``doc`` as json.dumps writes it in ``style`` (UTF-8 bytes): the bytes of a file :func:`load_json`
    read, where that file was written so."""
    style = style or {"indent": None, "separators": (",", ":"), "ensure_ascii": True}
    fast = _dumped_by_orjson(doc, style)
    if fast is not None:
        return fast + b"\n" if style.get("trailing_newline") else fast
    try:
        text = json.dumps(
            doc,
            indent=style.get("indent"),
            separators=tuple(style.get("separators", (",", ":"))),
            ensure_ascii=style.get("ensure_ascii", True),
            allow_nan=False,
        )
    except ValueError:  # inf, read from a number too large for a float (1e999): the input's fault
        where = find_value(doc, lambda v: type(v) is float and not math.isfinite(v))
        if where is None:
            raise
        raise InputError("number too large for a 64-bit float", None, where) from None
    except RecursionError:  # json reads deeper nesting than json.dumps writes
        raise InputError("nested too deeply for json.dumps to write", None) from None
    if style.get("trailing_newline"):
        text += "\n"
    try:
        return text.encode("utf-8")
    except UnicodeEncodeError:  # a lone surrogate escape (\ud800) in a file written as UTF-8
        where = find_value(doc, lambda v: type(v) is str and _LONE_SURROGATE.search(v) is not None)
        if where is None:
            raise
        raise InputError("lone UTF-16 surrogate escape: cannot be written back as UTF-8", None, where) from None


def _dumped_by_orjson(doc: Any, style: dict) -> bytes | None:
    """orjson's bytes for ``doc`` in ``style`` where they are exactly json.dumps' (module docstring),
    else None. Only for documents :func:`load_json` read with orjson (their style counts the nulls)."""
    indent, separators = style.get("indent"), tuple(style.get("separators", (",", ":")))
    if "nulls" not in style or isinstance(indent, str) or separators != ((",", ":") if indent is None else (",", ": ")):
        return None
    try:
        out = orjson.dumps(doc, option=0 if indent is None else orjson.OPT_INDENT_2)
    except (TypeError, orjson.JSONEncodeError):  # a big integer, a key json would convert: json decides
        return None
    if (
        (style.get("ensure_ascii", True) and (not out.isascii() or b"\x7f" in out))
        or _other_notation(out)
        or out.count(b"null") > style["nulls"]
    ):
        return None
    if indent is not None and indent != 2:  # orjson indents by 2: every line's leading spaces rescaled
        out = b"\n".join(
            b" " * ((len(line) - len(line.lstrip(b" "))) // 2 * indent) + line.lstrip(b" ") for line in out.split(b"\n")
        )
    return out


def _umask() -> int:
    mask = os.umask(0)
    os.umask(mask)
    return mask


def write_text_atomic(path: str | os.PathLike, text: str | bytes) -> None:
    """``text`` (str: written as UTF-8; bytes: as they are) to ``path``, atomically."""
    with atomic_target(Path(path)) as tmp:
        if isinstance(text, bytes):
            with open(tmp, "wb") as f:
                f.write(text)
        else:
            with open(tmp, "w", encoding="utf-8") as f:
                f.write(text)


def check_writable_folder(folder: str | os.PathLike) -> None:
    """Raise the OSError (naming ``folder``) that writing a file into ``folder`` would meet, before any
    work: a file is created in it and removed, and the folders made for that are removed again."""
    folder = Path(folder)
    made = []
    try:
        missing = folder
        while not missing.exists() and missing.parent != missing:
            made.append(missing)
            missing = missing.parent
        for part in reversed(made):
            part.mkdir()
        fd, probe = tempfile.mkstemp(prefix=".jarfix-write-check.", suffix=".tmp", dir=folder)
        os.close(fd)
        os.unlink(probe)
    except OSError as e:
        raise OSError(e.errno, f"cannot write into this folder ({e.strerror or e})", str(folder)) from None
    finally:
        for part in made:
            try:
                part.rmdir()
            except OSError:
                pass


@contextmanager
def atomic_target(path: Path, mode: int | None = None) -> Iterator[str]:
    """A temporary file next to ``path`` to write into: renamed onto ``path`` when the block succeeds,
    removed when it fails (an interrupted run leaves no half-written file). A link is written
    through (its target is replaced); the file gets ``mode``, else the mode of the file it replaces,
    else the umask's. An error names ``path`` and the cause."""
    shown = str(path)
    path = Path(os.path.realpath(path)) if os.path.islink(path) else path
    tmp = None
    try:
        path.parent.mkdir(parents=True, exist_ok=True)
        if mode is None:
            try:
                mode = stat.S_IMODE(os.stat(path).st_mode)
            except FileNotFoundError:
                mode = 0o666 & ~_umask()  # mkstemp makes the file private; an output file is not
        fd, tmp = tempfile.mkstemp(prefix=f".{path.name}.", suffix=".tmp", dir=path.parent)
        os.close(fd)
        yield tmp
        os.chmod(tmp, mode)
        os.replace(tmp, path)
        tmp = None
    except OSError as e:
        raise OSError(e.errno, f"cannot write ({e.strerror or e})", shown) from None
    finally:
        if tmp is not None and os.path.exists(tmp):
            os.unlink(tmp)
