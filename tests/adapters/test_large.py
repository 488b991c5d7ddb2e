"""A large file read without its parsed document (jarfix.adapters.jsonlarge) reads, writes and fails as
the whole-document path does: the same tracks, the same output bytes, the same one-line errors."""

import json

import numpy as np
import pytest

import jarfix.settings
from jarfix.adapters import formats, jsonlarge, writeback
from jarfix.research.benchmark import example as make_example
from tests.conftest import coco_video_doc, results_list, run_cli

TRACK_ARRAYS = ("frames", "keypoints", "annotations", "original", "reason", "confidence", "image_size")


@pytest.fixture
def everything_large(monkeypatch):
    """Every file counts as large."""
    monkeypatch.setattr(jarfix.settings, "LARGE_READ_BYTES", 0)


def _assert_same_read(path, fmt=None, images=None):
    whole = formats.read(path, fmt, images=images)
    large = formats.read(path, fmt, images=images, large=True)
    assert (large.format, large.layout, large.notes, large.confidences) == (
        whole.format,
        whole.layout,
        whole.notes,
        whole.confidences,
    )
    assert len(large.tracks) == len(whole.tracks) > 0
    for a, b in zip(whole.tracks, large.tracks):
        assert (a.video, a.track_id, a.linked) == (b.video, b.track_id, b.linked)
        for name in TRACK_ARRAYS:
            x, y = getattr(a, name), getattr(b, name)
            assert (x is None and y is None) or (x.dtype == y.dtype and np.array_equal(x, y, equal_nan=True)), name
    return large


def _layouts(doc) -> dict[str, bytes]:
    text = json.dumps(doc, indent=2)
    return {
        "compact": json.dumps(doc, separators=(",", ":")).encode(),
        "json.dumps' default": json.dumps(doc).encode(),
        "indented, CRLF, byte order mark": b"\xef\xbb\xbf" + text.replace("\n", "\r\n").encode() + b"\r\n",
        "tabs, spaces before colons": json.dumps(doc, indent="\t").replace('": ', '" :  ').encode(),
        "1E5 numbers, integers": text.replace("0.0,", "0E0,").replace('"nframes": 90', '"nframes": 9E1').encode(),
    }


def _variants(example_doc) -> dict[str, tuple[str, dict]]:
    no_frames = coco_video_doc()
    for img in no_frames["images"]:
        del img["frame_id"]
    no_tracks = coco_video_doc(with_tracks=False)
    boxes = coco_video_doc()
    boxes["categories"].append({"id": 2, "name": "ball"})
    boxes["annotations"].append({"id": 99, "image_id": 1, "category_id": 2, "bbox": [1, 2, 3, 4]})
    video_null = coco_video_doc()
    for img in video_null["images"]:
        img["vid_id"], img["video_id"] = 3, None  # COCO's key first: the video is the file names' folder
    scored = coco_video_doc()
    for ann in scored["annotations"]:
        ann["keypoint_scores"] = [0.5] * 13
    return {
        "posetrack": ("posetrack", example_doc),
        "coco": ("coco", coco_video_doc()),
        "coco, frames from file names": ("coco", no_frames),
        "coco, no track ids (linked)": ("coco", no_tracks),
        "coco, box annotations beside": ("coco", boxes),
        "coco, keypoint scores": ("coco", scored),
        "coco, video_id null beside vid_id": ("coco", video_null),
    }


@pytest.mark.parametrize(
    "layout",
    [
        "compact",
        "json.dumps' default",
        "indented, CRLF, byte order mark",
        "tabs, spaces before colons",
        "1E5 numbers, integers",
    ],
)
@pytest.mark.parametrize(
    "variant",
    [
        "posetrack",
        "coco",
        "coco, frames from file names",
        "coco, no track ids (linked)",
        "coco, box annotations beside",
        "coco, keypoint scores",
        "coco, video_id null beside vid_id",
    ],
)
def test_a_large_file_reads_as_the_whole_document_and_is_written_back_alike(
    tmp_path, capsys, monkeypatch, example_doc, layout, variant
):
    fmt, doc = _variants(example_doc)[variant]
    src = tmp_path / "in.json"
    src.write_bytes(_layouts(doc)[layout])
    jsonlarge.load(src)  # read by the large path, not given up
    monkeypatch.setattr(jarfix.settings, "LARGE_READ_BYTES", 0)
    _assert_same_read(src, fmt)
    outputs = []
    for threshold in (1 << 62, 0):
        monkeypatch.setattr(jarfix.settings, "LARGE_READ_BYTES", threshold)
        if threshold == 0:  # written from the file's bytes, not through the whole document
            monkeypatch.setattr(writeback, "load_json", None)
        out = tmp_path / f"out-{threshold}.json"
        outputs.append((run_cli([fmt, src, out, "--jobs", "1"], capsys), out.read_bytes()))
    assert outputs[0] == outputs[1]
    assert outputs[0][1] != src.read_bytes()  # something was written into the bytes


def test_what_the_large_path_does_not_read_is_read_as_a_whole_document(tmp_path, everything_large, example_doc):
    doc = json.loads(json.dumps(example_doc))
    doc["annotations"][0]["note"] = 'a "quoted" word'  # escapes
    odd = {
        "escapes": json.dumps(doc),
        "a results list": json.dumps(results_list(coco_video_doc(), np.random.default_rng(0))),
        "two keypoint layouts": json.dumps(
            {
                **example_doc,
                "annotations": example_doc["annotations"][:-1]
                + [{**example_doc["annotations"][-1], "keypoints": [1, 2, 2]}],
            }
        ),
        "a key given twice": json.dumps(example_doc)[:-1] + ', "annotations": []}',
        "annotations key given twice": json.dumps(example_doc)[:-1] + ', "annotations": [{"id": 1}]}',
    }
    for text in odd.values():
        src = tmp_path / "odd.json"
        src.write_text(text)
        with pytest.raises(jsonlarge.Fallback):
            jsonlarge.load(src)
    src.write_text(odd["escapes"])
    assert "large" not in formats.read(src, large=True).style  # read whole, and the same
    assert formats.read(src, large=True).notes == formats.read(src).notes


def _broken(example_doc) -> dict[str, bytes]:
    text = json.dumps(example_doc)
    ann = json.dumps(example_doc["annotations"][3])

    def edited(change):
        doc = json.loads(text)
        change(doc)
        return json.dumps(doc).encode()

    return {
        "invalid JSON in an annotation": text.replace(ann, ann[:-1] + ",}").encode(),
        "a truncated file": text[: text.index(ann) + 20].encode(),
        "brackets, no strings": b"{[[]]}",
        "an unclosed list": text[: text.index(ann) + len(ann)].encode(),
        "nothing after the list's bracket": text[: text.index('"annotations": [') + 16].encode(),
        "NaN": text.replace(ann, ann.replace('"keypoints": [', '"keypoints": [NaN, ')).encode(),
        "a number between annotations": text.replace(ann, ann + ", 5").encode(),
        "null keypoints": edited(lambda d: d["annotations"][5].update(keypoints=None)),
        "a keypoint true": edited(lambda d: d["annotations"][5]["keypoints"].__setitem__(4, True)),
        "a short keypoints list": edited(lambda d: d["annotations"][5]["keypoints"].pop()),
        "a coordinate beyond 1e7": edited(lambda d: d["annotations"][5]["keypoints"].__setitem__(0, 1e9)),
        "a duplicate id": edited(lambda d: d["annotations"][5].update(id=d["annotations"][2]["id"])),
        "a list for an id": edited(lambda d: d["annotations"][5].update(id=[1])),
        "an unknown image": edited(lambda d: d["annotations"][5].update(image_id=-1)),
        "no image_id": edited(lambda d: d["annotations"][5].pop("image_id")),
        "an image with no id": edited(lambda d: d["images"][7].pop("id")),
        "a frame number 2.5": edited(lambda d: d["images"][7].update(frame_id=2.5)),
        "an image that is a list": edited(lambda d: d["images"].__setitem__(7, [1])),
        "annotations an object": edited(lambda d: d.update(annotations={})),
        "no categories": edited(lambda d: d.pop("categories")),
        "two annotations of a track in one frame": edited(
            lambda d: d["annotations"][5].update(
                image_id=d["annotations"][3]["image_id"], track_id=d["annotations"][3]["track_id"]
            )
        ),
    }


@pytest.mark.parametrize("case", list(_broken(make_example.make_document(seed=1))))
def test_bad_input_read_as_large_gets_the_same_one_line_error(tmp_path, capsys, monkeypatch, example_doc, case):
    src = tmp_path / "bad.json"
    src.write_bytes(_broken(example_doc)[case])
    results = []
    for threshold in (1 << 62, 0):
        monkeypatch.setattr(jarfix.settings, "LARGE_READ_BYTES", threshold)
        results.append(run_cli(["posetrack", src, tmp_path / "out.json"], capsys))
        assert not (tmp_path / "out.json").exists()
    assert results[0] == results[1]
    code, _, err = results[1]
    assert code == 2 and "Traceback" not in err
    assert len([line for line in err.splitlines() if line.startswith("jarfix: error: ")]) == 1


def test_a_file_changed_between_reading_and_writing_is_not_written(tmp_path, everything_large, example_doc, capsys):
    src = tmp_path / "in.json"
    src.write_text(json.dumps(example_doc))
    annset = formats.read(src, "posetrack", large=True)
    annset.tracks[0].keypoints[0, 0, 0] += 5
    src.write_text(json.dumps(example_doc).replace('"nframes": 90', '"nframes": 91'))
    from jarfix.adapters.writeback import write_set
    from jarfix.errors import InputError

    with pytest.raises(InputError, match="changed while it was being refined"):
        write_set(annset, tmp_path / "out.json")
    assert not list(tmp_path.glob("*out*"))


def test_keypoints_that_do_not_hold_what_was_read_are_written_through_the_whole_document(
    tmp_path, everything_large, example_doc
):
    src = tmp_path / "in.json"
    src.write_text(json.dumps(example_doc, indent=1))
    annset = formats.read(src, "posetrack", large=True)
    ordinary = formats.read(src, "posetrack")
    for a, b in ((annset, ordinary),):
        for t, u in zip(a.tracks, b.tracks):
            t.keypoints[:, :, 0] += 1.25
            u.keypoints[:, :, 0] += 1.25
    annset.style["large"]["spans"][:, 0] += 1  # off by a byte: the splice is refused
    from jarfix.adapters.writeback import write_set

    write_set(annset, tmp_path / "large.json")
    write_set(ordinary, tmp_path / "whole.json")
    assert (tmp_path / "large.json").read_bytes() == (tmp_path / "whole.json").read_bytes()


def _many_people(copies: int) -> dict:
    """The example's two people again and again, one pair after the other (as scripts/bench_memory.py)."""
    base = make_example.make_document(seed=3, num_frames=150, sparse=False)
    doc = {**base, "images": [], "annotations": []}
    for c in range(copies):
        doc["images"] += [
            {**img, "id": img["id"] + 150 * c, "frame_id": img["frame_id"] + 150 * c} for img in base["images"]
        ]
        doc["annotations"] += [
            {
                **a,
                "id": len(doc["annotations"]) + n + 1,
                "image_id": a["image_id"] + 150 * c,
                "track_id": a["track_id"] + 2 * c,
            }
            for n, a in enumerate(base["annotations"])
        ]
    return doc


def test_the_annotations_are_read_again_in_pieces_once_the_bytes_are_let_go(tmp_path, everything_large, monkeypatch):
    import tracemalloc

    src = tmp_path / "in.json"
    src.write_text(json.dumps(_many_people(12)))
    monkeypatch.setattr(jsonlarge, "CHUNK", 1 << 16)  # pieces much smaller than the file, as for a large one
    _assert_same_read(src, "posetrack")
    tracemalloc.start()
    try:
        annset = formats.read(src, "posetrack", large=True)
        peak = tracemalloc.get_traced_memory()[1]
    finally:
        tracemalloc.stop()
    assert "large" in annset.style and all(t.original is not t.keypoints for t in annset.tracks)
    # 5.6 times (traced) with its bytes, the members kept, the keypoints' array and the tracks' copies at once
    assert peak < 5 * src.stat().st_size, peak / src.stat().st_size


def test_a_file_changed_while_its_annotations_are_read_again_is_read_as_it_is_then(
    tmp_path, everything_large, example_doc, monkeypatch
):
    src = tmp_path / "in.json"
    src.write_text(json.dumps(example_doc))
    parse = jsonlarge._annotations

    def changed_first(*args):
        src.write_text(json.dumps(example_doc).replace('"nframes": 90', '"nframes": 91'))
        return parse(*args)

    monkeypatch.setattr(jsonlarge, "_annotations", changed_first)
    annset = formats.read(src, "posetrack", large=True)
    assert "large" not in annset.style and b'"nframes": 91' in annset.style["raw"]
