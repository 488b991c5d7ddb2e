"""Fuzzing the command line with mutated documents: every run ends with exit status 0
or 2, never a traceback, never a changed input, and ``--method none`` writes back what it read.

The documents are the shipped example, a COCO-video document and a results list, mutated by a seeded generator:
type swaps, deletions, huge and non-finite numbers, deep nesting, odd unicode, truncation."""

import copy
import json
import random
from pathlib import Path

import pytest
from conftest import ROOT, coco_video_doc

from jarfix.cli import main

SEED = 11
PER_FILE = 2000  # documents run one by one with --method none
REFINED = 400  # documents refined together (the default method) in folder runs

SWAPS = [
    None,
    True,
    False,
    0,
    -1,
    1.5,
    2**64,
    -(2**63),
    1e308,
    -1e-320,
    "",
    "x",
    "\u00e9\U0001f600",
    [],
    {},
    [1, 2],
    {"a": None},
    [[[[]]]],
]
TEXT_VALUES = [
    "1e999",
    "-1e400",
    "NaN",
    "Infinity",
    "1" + "0" * 400,
    "1" + "0" * 5000,
    "0.1e-999",
    '"\\ud800"',
    '"\\udfff\\ud800"',
    '"\\u0000"',
    '"\u202e\u00e9"',
    "[" * 3000 + "]" * 3000,
    "[" * 100_000,
    "tru",
    '"\\x"',
    "1.",
    "-",
    "01",
    "{}",
    "[]",
]


def _paths(doc) -> list[list]:
    """Every value's path in ``doc`` (iteratively)."""
    out, stack = [], [(doc, [])]
    while stack:
        value, path = stack.pop()
        out.append(path)
        if isinstance(value, dict):
            stack.extend((v, path + [k]) for k, v in value.items())
        elif isinstance(value, list):
            stack.extend((v, path + [i]) for i, v in enumerate(value))
    return out


def _parent(doc, path):
    for p in path[:-1]:
        doc = doc[p]
    return doc


def _biased_path(rng: random.Random, doc) -> list:
    """A random value's path, half the time within the fields jarfix reads."""
    paths = _paths(doc)
    if rng.random() < 0.5:
        keys = (
            "id",
            "image_id",
            "track_id",
            "vid_id",
            "video_id",
            "frame_id",
            "frame_index",
            "category_id",
            "keypoints",
            "images",
            "annotations",
            "categories",
            "skeleton",
            "file_name",
        )
        hot = [p for p in paths if p and any(str(k) in keys for k in p[-2:])]
        paths = hot or paths
    return rng.choice(paths)


def mutate(rng: random.Random, doc) -> str:
    """One mutated document as JSON text (a few structural mutations, then maybe a textual one)."""
    doc = copy.deepcopy(doc)
    for _ in range(rng.randint(1, 3)):
        path = _biased_path(rng, doc)
        if not path:
            continue
        parent, key = _parent(doc, path), path[-1]
        kind = rng.random()
        if kind < 0.45:  # type swap
            parent[key] = copy.deepcopy(rng.choice(SWAPS))
        elif kind < 0.7:  # deletion
            del parent[key]
        elif kind < 0.8:  # nesting
            value = parent[key]
            for _ in range(rng.choice([1, 5, 50])):
                value = [value]
            parent[key] = value
        elif kind < 0.9 and isinstance(parent, list):  # duplication
            parent.insert(key, copy.deepcopy(parent[key]))
        else:  # a near number
            value = parent[key]
            if type(value) in (int, float):
                parent[key] = rng.choice([value + 10 ** rng.randint(1, 12), -value, value * 1e6, int(value) + 1])
    text = json.dumps(doc, ensure_ascii=rng.random() < 0.5, indent=rng.choice([None, 1, 2]))
    roll = rng.random()
    if roll < 0.15:  # a textual value json.dumps cannot make
        spots = [i for i, c in enumerate(text) if c in ",:["]
        at = rng.choice(spots) + 1
        end = at
        while end < len(text) and text[end] not in ",]}":
            end += 1
        text = text[:at] + rng.choice(TEXT_VALUES) + text[end:]
    elif roll < 0.2:  # truncation
        text = text[: rng.randrange(len(text))]
    return text


def _documents() -> list:
    """The shipped example, a COCO-video document, and a COCO results list of its annotations."""
    example = json.loads((ROOT / "examples" / "walk_posetrack18.json").read_text())
    coco = coco_video_doc(num_frames=12, with_tracks=False)
    results = [
        {"image_id": a["image_id"], "category_id": 1, "keypoints": a["keypoints"], "score": 0.9}
        for a in coco["annotations"]
    ]
    return [example, coco_video_doc(num_frames=12), results]


def _check_run(code: int, err: str, src: Path, text: str) -> None:
    assert code in (0, 2), err
    assert "Traceback" not in err, err
    assert src.read_text(encoding="utf-8", errors="surrogatepass") == text, "input changed"


def _write(path: Path, text: str) -> None:
    path.write_text(text, encoding="utf-8", errors="surrogatepass")


def _same_json(a: str, b: str) -> bool:
    return json.loads(a) == json.loads(b)


def test_mutated_documents_one_by_one(tmp_path, capsys):
    rng = random.Random(SEED)
    docs = _documents()
    images = tmp_path / "images.json"
    images.write_text(json.dumps(coco_video_doc(num_frames=12)))
    accepted = 0
    for n in range(PER_FILE):
        which = n % 3
        fmt = "posetrack" if which == 0 else "coco"
        text = mutate(rng, docs[which])
        src, out = tmp_path / f"in{n}.json", tmp_path / f"out{n}.json"
        _write(src, text)
        extra = ["--images", str(images)] if which == 2 else []
        code = main([fmt, str(src), str(out), "--method", "none", "--quiet", "--jobs", "1", *extra])
        err = capsys.readouterr().err
        _check_run(code, err, src, text)
        if code == 0:
            accepted += 1
            assert _same_json(out.read_text(encoding="utf-8"), text)
            out.unlink()
        else:
            assert not out.exists()
            assert len([line for line in err.splitlines() if line.startswith("jarfix: error:")]) == 1, err
        src.unlink()
    assert 0.1 * PER_FILE < accepted < 0.9 * PER_FILE  # both sides are exercised


@pytest.mark.parametrize("fmt", ["posetrack", "coco"])
def test_mutated_documents_refined_together(tmp_path, capsys, fmt):
    rng = random.Random(SEED + (fmt == "coco"))
    base = _documents()[fmt == "coco"]
    src, out = tmp_path / "in", tmp_path / "out"
    src.mkdir()
    texts = {}
    for n in range(REFINED // 2):
        texts[f"{n:04d}.json"] = text = mutate(rng, base)
        _write(src / f"{n:04d}.json", text)
    for mode in ("fix", "smooth"):
        code = main([fmt, str(src), str(out / mode), "--mode", mode, "--quiet", "--jobs", "1"])
        err = capsys.readouterr().err
        assert code in (0, 2) and "Traceback" not in err, err
        failed = {line.split(": ")[2] for line in err.splitlines() if line.startswith("jarfix: error:")}
        for name, text in texts.items():
            _check_run(code, err, src / name, text)
            written = (out / mode / name).exists()
            assert written != (str(src / name) in failed), name
        assert 0 < len(failed) < len(texts)
