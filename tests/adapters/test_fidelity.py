"""The write-back changes the changed numbers and no other byte, whatever wrote the file."""

import json
import re
from pathlib import Path

import numpy as np
import pytest

from jarfix.adapters import posetrack
from jarfix.adapters.jsonsplice import member_spans, spliced
from jarfix.cli import main

EXAMPLE = Path(__file__).resolve().parents[2] / "examples" / "walk_posetrack18.json"
KEYPOINTS = re.compile(rb'"keypoints"\s*:\s*\[([^\]]*)\]')


def _odd_spellings(doc: dict) -> bytes:
    """The example as another writer might have left it: a byte order mark, CRLF line ends, numbers
    spelt 1E5 / 1e-7 / -0 / 20 digits, escapes mixed with raw UTF-8, spaces before colons, keypoint
    lists kept on one line, integer coordinates."""
    doc = json.loads(json.dumps(doc))
    for ann in doc["annotations"][:20]:
        ann["keypoints"] = [int(v) for v in ann["keypoints"]]
    doc["info"] = {"author": "AUTHOR", "n": "NUMBERS", "place": "Zürich"}
    text = json.dumps(doc, indent=2, ensure_ascii=False)
    text = re.sub(
        r'"keypoints": \[([-0-9.,\s]*)\]',
        lambda m: '"keypoints": [' + ", ".join(m.group(1).split()).replace(",,", ",") + "]",
        text,
    )
    text = text.replace('"AUTHOR"', '"J\\u00e9r\\u00f4me \\/ caf\\u00E9"')
    text = text.replace('"NUMBERS"', "[1E5, 0.00001, 1e-7, 2.50, -0, 0.1234567890123456789, 12345678901234567890.0]")
    text = text.replace('"images" :', '"images"  :').replace('"info": {', '"info" : {')
    return b"\xef\xbb\xbf" + text.replace("\n", "\r\n").encode("utf-8") + b"\r\n"


def _layouts(doc: dict) -> dict[str, bytes]:
    return {
        "odd spellings": _odd_spellings(doc),
        "indent 0": json.dumps(doc, indent=0).encode(),
        "separators (',', ': ')": json.dumps(doc, separators=(",", ": ")).encode(),
        "python 2 indent": json.dumps(doc, indent=4).replace(",\n", ", \n").encode(),
    }


def _run(args) -> None:
    assert main([str(a) for a in args] + ["--quiet", "--jobs", "1"]) == 0


def _assert_only_changed_numbers_differ(inp: bytes, out: bytes) -> int:
    """Every byte outside the keypoint lists is the same; inside them, a number keeps its spelling
    unless its value changed. Returns how many numbers changed."""
    a, b = KEYPOINTS.split(inp), KEYPOINTS.split(out)
    assert len(a) == len(b)
    assert a[0::2] == b[0::2]  # all the bytes between keypoint lists
    changed = 0
    for x, y in zip(a[1::2], b[1::2]):
        xs, ys = x.split(b","), y.split(b",")
        assert len(xs) == len(ys)
        for u, v in zip(xs, ys):
            if json.loads(u) == json.loads(v):
                assert u == v
            else:
                changed += 1
                assert v.strip() == json.dumps(json.loads(v)).encode()  # written as json.dumps writes it
                assert len(u) - len(u.lstrip()) == len(v) - len(v.lstrip())  # the spaces kept
    return changed


@pytest.mark.parametrize("layout", ["odd spellings", "indent 0", "separators (',', ': ')", "python 2 indent"])
def test_a_file_json_dumps_would_lay_out_otherwise_keeps_every_byte_but_the_changed_numbers(tmp_path, layout):
    doc = json.loads(EXAMPLE.read_text())
    raw = _layouts(doc)[layout]
    src = tmp_path / "in.json"
    src.write_bytes(raw)
    for extra in (["--mode", "flag"], ["--method", "none"]):
        _run(["posetrack", src, tmp_path / "same.json", *extra])
        assert (tmp_path / "same.json").read_bytes() == raw
    _run(["posetrack", src, tmp_path / "out.json"])
    out = (tmp_path / "out.json").read_bytes()
    assert _assert_only_changed_numbers_differ(raw, out) > 1000
    # the same values as the same document written by json.dumps gets
    canonical = tmp_path / "canonical.json"
    canonical.write_bytes(json.dumps(json.loads(raw.decode("utf-8-sig"))).encode())
    _run(["posetrack", canonical, tmp_path / "canonical_out.json"])
    assert json.loads(out.decode("utf-8-sig")) == json.loads((tmp_path / "canonical_out.json").read_text())


def test_a_coordinate_that_did_not_move_keeps_its_value_and_spelling_when_the_other_one_moved(tmp_path):
    doc = json.loads(EXAMPLE.read_text())
    for ann in doc["annotations"]:
        ann["keypoints"] = [round(v + 0.0001234, 7) if i % 3 < 2 else v for i, v in enumerate(ann["keypoints"])]
    ann0 = doc["annotations"][0]
    ann0["keypoints"][0:2] = [100, 200]
    src = tmp_path / "in.json"
    src.write_text(json.dumps(doc))
    s = posetrack.read(src)
    track, row = next((t, list(t.annotations).index(0)) for t in s.tracks if 0 in t.annotations)
    track.keypoints[row, 0, 0] += 3.0  # x only
    track.keypoints[row, 1, 1] += 0.0004  # below what the file shows
    assert posetrack.write(s, tmp_path / "out.json") == 1
    out = (tmp_path / "out.json").read_text()
    assert '"keypoints": [103.0, 200, ' in out
    assert json.loads(out)["annotations"][0]["keypoints"][3:6] == ann0["keypoints"][3:6]
    assert _assert_only_changed_numbers_differ(src.read_bytes(), out.encode()) == 1


def test_recompute_bbox_keeps_a_box_whose_keypoints_extent_did_not_move(tmp_path):
    doc = json.loads(EXAMPLE.read_text())
    for ann in doc["annotations"]:
        b = ann["bbox"]
        ann["bbox"] = [b[0] + 0.004321, b[1] + 0.004321, int(b[2]), int(b[3])]
    src = tmp_path / "in.json"
    src.write_text(json.dumps(doc))
    s = posetrack.read(src)
    track = s.tracks[0]
    xy = track.keypoints[0, :, :2]
    inner = int(np.argmin(np.abs(xy - np.median(xy[track.mask[0]], axis=0)).sum(axis=1) + 1e9 * ~track.mask[0]))
    track.keypoints[0, inner, :2] += 0.5  # a keypoint inside the extent
    track.keypoints[1, :, :2] += 2.0  # the whole pose: the box moves
    posetrack.write(s, tmp_path / "out.json", recompute_bbox=True)
    out = json.loads((tmp_path / "out.json").read_text())["annotations"]
    first, second = (int(track.annotations[r]) for r in (0, 1))
    assert out[first]["bbox"] == doc["annotations"][first]["bbox"]
    assert out[second]["bbox"][:2] == pytest.approx([v + 2.0 for v in doc["annotations"][second]["bbox"][:2]], abs=0.01)


def test_member_spans_read_structure_not_text():
    raw = (
        b'{"info": {"annotations": [{"keypoints": [9]}], "s": "] } [ {\\"keypoints\\": [8]}"},\r\n'
        b' "annotations" : [ {"keyp\\u006fints" : [1, 2 ,3], "extra": {"keypoints": [7]}, "area": 1E2},'
        b' "x", {"bbox": [0,0,1,1], "keypoints": [4], "keypoints": [5, 6]} ],'
        b' "categories": [{"keypoints": ["nose"]}]}'
    )
    doc = json.loads(raw)
    spans = member_spans(raw, "annotations", ("keypoints", "bbox", "area"))
    assert len(spans) == len(doc["annotations"]) and spans[1] is None
    for span, ann in zip(spans, doc["annotations"]):
        if span is not None:
            assert {m: json.loads(raw[a:b]) for m, (a, b) in span.items()} == {m: ann[m] for m in span}
    assert member_spans(raw, "images", ("keypoints",)) is None
    assert len(member_spans(raw.replace(b'"x"', b"5"), "annotations", ("keypoints",))) == 2  # unseen: counted short
    top = b'[{"keypoints": [1,2]}, {"score": 0.5, "keypoints": [3]}]'
    assert [json.loads(top[a:b]) for a, b in (s["keypoints"] for s in member_spans(top, None, ("keypoints",)))] == [
        [1, 2],
        [3],
    ]


def test_spliced_rewrites_only_what_changed_and_refuses_bytes_that_do_not_match():
    raw = b'{"a": [ 1 ,2.50, 1E1 ], "b": -0}'
    assert spliced(raw, [(6, 22, [1, 2.5, 10.0], [1, 3.25, 10])]) == b'{"a": [ 1 ,3.25, 1E1 ], "b": -0}'
    assert spliced(raw, [(29, 31, 0, 7.5)]) == b'{"a": [ 1 ,2.50, 1E1 ], "b": 7.5}'
    assert spliced(raw, [(6, 22, [1, 2.5, 11.0], [1, 2.5, 12.0])]) is None  # the bytes say otherwise


def _recompute_bbox(tmp_path, doc, separators):
    src = tmp_path / "in.json"
    src.write_text(json.dumps(doc, separators=separators))
    _run(["posetrack", src, tmp_path / "out.json", "--recompute-bbox"])
    return src.read_bytes(), (tmp_path / "out.json").read_bytes()


@pytest.mark.parametrize("separators", [(",", ":"), (",", ": ")])  # written by json.dumps, and spliced
def test_recompute_bbox_keeps_what_does_not_move_and_leaves_a_box_it_cannot_rescale(tmp_path, separators):
    doc = json.loads(EXAMPLE.read_text())
    for a in doc["annotations"]:
        a["bbox"] = [int(round(v)) for v in a["bbox"]]
        a["area"] = 123456789012345678901234567890  # beyond 64 bits: orjson would read a float
    raw, out = _recompute_bbox(tmp_path, doc, separators)
    got = json.loads(out)["annotations"]
    boxes = [(a["bbox"], b["bbox"]) for a, b in zip(doc["annotations"], got)]
    assert any(x != y for x, y in boxes)  # some boxes moved
    for before, after in boxes:  # a value that did not move keeps its type (298 stays 298, not 298.0)
        assert all(type(v) is type(w) for v, w in zip(before, after) if v == w)
    if separators == (",", ": "):  # spliced: every byte outside the numbers of keypoints, bbox and area kept
        pattern = re.compile(rb'("(?:keypoints|bbox)"\s*:\s*\[[^\]]*\]|"area"\s*:\s*[-0-9.eE+]+)')
        assert pattern.split(raw)[0::2] == pattern.split(out)[0::2]


def test_nesting_is_read_to_1024_levels_whichever_parser_reads_the_file(tmp_path):
    text = json.dumps(json.loads(EXAMPLE.read_text()), separators=(",", ":"))[:-1]
    for extra, json_reads_it in ((1023, False), (1023, True), (1024, False), (1024, True)):
        # 19 digits in a row (here in a string) make jarfix.adapters.jsonio hand the file to json rather than orjson
        tail = ',"sha":"1234567890123456789"}' if json_reads_it else "}"
        src = tmp_path / "deep.json"
        src.write_text(text + ',"deep":' + "[" * extra + "]" * extra + tail)
        code = main(["posetrack", str(src), str(tmp_path / "o.json"), "--quiet"])
        assert code == (0 if extra == 1023 else 2), (extra, json_reads_it)


def test_a_box_that_rescaling_would_take_beyond_a_float_is_left_as_it_is():
    from jarfix.adapters.writeback import _rescale_box

    old_xy = np.array([[0.0, 0.0], [10.0, 10.0]])
    for box, area in (([1.0, 1.0, 1.7e308, 5.0], 3.0), ([1.0, 1.0, 5.0, 5.0], 10**400)):
        ann = {"bbox": list(box), "area": area}
        with np.errstate(all="raise"):  # no overflow warning either
            _rescale_box(ann, old_xy, old_xy * 2)
        assert ann == {"bbox": box, "area": area}
    ann = {"bbox": [1, 2, 5, 5], "area": 25}
    _rescale_box(ann, old_xy, old_xy + [0.0, 3.0])  # moved down by 3 px: x, width, height and area keep their spelling
    assert ann == {"bbox": [1, 5.0, 5, 5], "area": 25} and type(ann["bbox"][0]) is int


def test_where_the_changed_numbers_cannot_be_placed_in_the_files_bytes_the_summary_says_so(tmp_path, monkeypatch):
    from jarfix.adapters import writeback

    src = tmp_path / "in.json"
    src.write_bytes(_layouts(json.loads(EXAMPLE.read_text()))["indent 0"])
    s = posetrack.read(src)
    s.tracks[0].keypoints[3, 5, :2] += 3.0
    monkeypatch.setattr(writeback, "member_spans", lambda *args: None)  # as if the bytes did not match
    assert posetrack.write(s, tmp_path / "out.json") == 1
    assert any("json.dumps' layout" in n for n in s.notes)
    out, before = json.loads((tmp_path / "out.json").read_text()), json.loads(src.read_text())
    changed = [
        (i, j)
        for i, (a, b) in enumerate(zip(before["annotations"], out["annotations"]))
        for j, (u, v) in enumerate(zip(a["keypoints"], b["keypoints"]))
        if u != v
    ]
    assert len(changed) == 2 and changed[0][0] == int(s.tracks[0].annotations[3])  # x and y of that keypoint
