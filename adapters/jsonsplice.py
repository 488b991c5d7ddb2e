"""Changed values written into a JSON file's own bytes, for files that json.dumps would lay out
otherwise (a byte order mark, CRLF line ends, numbers spelt ``1E5`` or ``1e-7``, escapes mixed with
raw text, separators or indents of other writers): every byte but the changed numbers stays as read.

:func:`member_spans` finds, for each element of a list of objects (a document's ``annotations`` or a
top-level results list), where the values of some of its members lie in the bytes; :func:`spliced`
writes new values there. Both read the bytes as JSON tokens (strings and brackets), so a bracket or
a key inside a string is never taken for structure; a duplicate key counts by its last occurrence,
as the parsers do.
"""

from __future__ import annotations

import json
import re
from typing import Any

import orjson

_TOKEN = re.compile(rb'"[^"\\]*(?:\\.[^"\\]*)*"|[\[\]{}]')
_STRING = re.compile(rb'"[^"\\]*(?:\\.[^"\\]*)*"')
_COLON = re.compile(rb"[ \t\r\n]*:[ \t\r\n]*")
_SCALAR = re.compile(rb"[^ \t\r\n,\]}]+")
_OPEN, _QUOTE = frozenset(b"[{"), ord('"')
_TARGET, _ELEMENT = "target", "element"


def _name(token: bytes) -> str:
    return json.loads(token) if b"\\" in token else token[1:-1].decode("utf-8")


def member_spans(raw: bytes, container: str | None, members: tuple[str, ...]) -> list[dict | None] | None:
    """For each element of the list ``raw``'s top-level object holds under ``container`` (or of the
    top-level list, with None): {member: (start, end)} byte spans of the values of its ``members``, or
    None for an element that is a list or a string. A number or a literal element is not seen (the
    tokens are strings and brackets): a caller compares the count with the document's. None if
    ``raw`` has no such list."""
    wanted = set(members)
    inner = 1 if container is None else 2  # containers open inside the list's elements' level
    depth, stack, found, elements, current = 0, [], None, None, None
    top_key = element_key = None
    for m in _TOKEN.finditer(raw):
        start = m.start()
        char = raw[start]
        if char == _QUOTE:
            if elements is not None and depth == inner and stack[-1] is _TARGET:
                elements.append(None)
            elif depth == 1 and container is not None:
                colon = _COLON.match(raw, m.end())
                if colon is not None:
                    top_key = _name(m.group())
            elif depth == inner + 1 and current is not None:
                colon = _COLON.match(raw, m.end())
                if colon is not None:
                    element_key = _name(m.group())
                    if element_key in wanted:
                        v = colon.end()
                        if raw[v] == _QUOTE:
                            current[element_key] = (v, _STRING.match(raw, v).end())
                        elif raw[v] not in _OPEN:
                            current[element_key] = (v, _SCALAR.match(raw, v).end())
            continue
        if char in _OPEN:
            depth += 1
            role = None
            if depth == 1:
                role = _TARGET if container is None and char == ord("[") else None
            elif depth == inner:
                if container is not None and depth == 2 and top_key == container:
                    role = _TARGET if char == ord("[") else "other"
            elif depth == inner + 1 and elements is not None and stack[-1] is _TARGET:
                current = {} if char == ord("{") else None
                elements.append(current)
                role = _ELEMENT
            elif depth == inner + 2 and current is not None and element_key in wanted:
                role = (element_key, start)
            stack.append(role)
            if role is _TARGET:
                elements = []
            elif role == "other":
                found = None  # a later value of the key that is no list: the parser keeps that one
        else:
            role = stack.pop() if stack else None
            depth -= 1
            if role is _TARGET:
                found, elements = elements, None
            elif role is _ELEMENT:
                current = None
            elif isinstance(role, tuple) and current is not None:
                current[role[0]] = (role[1], m.end())
    return found


def _reads_as(text: bytes, value: Any) -> bool:
    """Whether the JSON ``text`` holds ``value``: by orjson, else by json (which reads integers beyond 64
    bits exactly, where orjson makes them floats, and 1e999 as inf, where orjson refuses it)."""
    try:
        if orjson.loads(text) == value:
            return True
    except orjson.JSONDecodeError:
        pass
    return json.loads(text) == value


def _number_text(value: Any) -> bytes:
    return json.dumps(value, allow_nan=False).encode()  # ValueError for inf: no JSON number


def spliced(raw: bytes, edits: list[tuple[int, int, Any, Any]]) -> bytes | None:
    """``raw`` with each (start, end, old, new) edit made: the value that was ``old`` in raw[start:end]
    becomes ``new`` (a number, or a list of numbers, of which only the elements that changed are
    rewritten, each keeping the spaces around it). None where raw[start:end] does not read as ``old``
    (then the caller writes the document another way)."""
    try:
        return _spliced(raw, edits)
    except ValueError:  # raw[start:end] is no JSON, or a new value is none (inf)
        return None


def _spliced(raw: bytes, edits: list[tuple[int, int, Any, Any]]) -> bytes | None:
    pieces, at = [], 0
    for start, end, old, new in sorted(edits, key=lambda e: e[0]):
        text = raw[start:end]
        if not _reads_as(text, old):
            return None
        pieces.append(raw[at:start])
        at = end
        if not isinstance(new, list):
            pieces.append(_number_text(new) if new != old else text)
            continue
        parts = text[1:-1].split(b",")
        if not isinstance(old, list) or len(parts) != len(old) or len(new) != len(old):
            return None
        for k, (was, now) in enumerate(zip(old, new)):
            if now != was:  # an equal value keeps its spelling (481 stays 481, not 481.0)
                part = parts[k]
                lead = len(part) - len(part.lstrip())
                trail = len(part.rstrip())
                parts[k] = part[:lead] + _number_text(now) + part[trail:]
        pieces.append(b"[" + b",".join(parts) + b"]")
    pieces.append(raw[at:])
    return b"".join(pieces)
