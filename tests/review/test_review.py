"""jarfix review / jarfix apply: proposals, the decisions file, and the apply guarantees
(accept-all = the fix output byte for byte, reject-all = the input byte for byte)."""

import json
import shutil

import numpy as np
import pytest
from conftest import ROOT, SHARED_DATA

from jarfix.batch import files
from jarfix.cli import main
from jarfix.review import decisions

EXAMPLE = ROOT / "examples" / "walk_posetrack18.json"
REAL = "posetrack18_samples/000001_bonn_train.json"
# fix options under which the real (clean, human-made) file gets a few proposals to review
SENSITIVE = ["--outlier-threshold", "0.04", "--temporal-threshold", "0.03", "--accept-ratio", "0.9", "--adaptive", "0"]


def run(argv, capsys):
    code = main([str(a) for a in argv])
    out, err = capsys.readouterr()
    return code, out, err


def changed_keypoints(before_path, after_path) -> dict:
    """{(annotation id, keypoint index): (x, y) after} for every coordinate that differs."""
    before, after = json.loads(open(before_path).read()), json.loads(open(after_path).read())
    out = {}
    for a, b in zip(before["annotations"], after["annotations"]):
        assert a["id"] == b["id"]
        for k in range(len(a.get("keypoints", [])) // 3):
            if a["keypoints"][3 * k : 3 * k + 3] != b["keypoints"][3 * k : 3 * k + 3]:
                out[(a["id"], k)] = (b["keypoints"][3 * k], b["keypoints"][3 * k + 1])
    return out


def expected_changes(src, doc: dict, accepted: set[int]) -> dict:
    """What applying exactly the ``accepted`` proposals (no smoothing) must change."""
    from jarfix.adapters import posetrack

    annset = posetrack.read(src)
    tracks = {(t.video, t.track_id): t for t in annset.tracks}
    out = {}
    for p in doc["proposals"]:
        if p["id"] not in accepted:
            continue
        t = tracks[(p["video"], p["track"])]
        for frame, name, _, _, ax, ay in p["changes"]:
            row = int(np.searchsorted(t.frames, frame))
            assert t.frames[row] == frame
            out[(annset.document["annotations"][t.annotations[row]]["id"], t.layout.names.index(name))] = (ax, ay)
    return out


@pytest.fixture(params=["example", "real", "real-sensitive"])
def case(request, tmp_path):
    if request.param == "example":
        return tmp_path, EXAMPLE, []
    if not (SHARED_DATA / REAL).is_file():
        pytest.skip("../shared/data is not present")
    return tmp_path, SHARED_DATA / REAL, SENSITIVE if request.param == "real-sensitive" else []


def test_accept_all_is_the_fix_output_and_reject_all_the_input(case, capsys):
    tmp, src, options = case
    assert run(["review", src, tmp / "review", "--quiet", *options], capsys)[0] == 0
    assert run(["posetrack", src, tmp / "fix.json", "--quiet", *options], capsys)[0] == 0
    dec = tmp / "review" / "decisions.json"
    assert run(["apply", src, dec, tmp / "all.json", "--accept-all", "--quiet"], capsys)[0] == 0
    assert run(["apply", src, dec, tmp / "none.json", "--reject-all", "--quiet"], capsys)[0] == 0
    assert (tmp / "all.json").read_bytes() == (tmp / "fix.json").read_bytes()
    assert (tmp / "none.json").read_bytes() == open(src, "rb").read()
    doc = json.loads(dec.read_text())
    assert all(p["decision"] is None for p in doc["proposals"]) and doc["smoothing"] == "skip"
    if options or src == EXAMPLE:
        assert doc["proposals"], "the case is meant to have proposals"
    # the file as written by review (every proposal undecided, smoothing skipped) changes nothing
    assert run(["apply", src, dec, tmp / "undecided.json"], capsys)[0] == 0
    assert (tmp / "undecided.json").read_bytes() == open(src, "rb").read()


def test_example_proposals_are_the_outliers_and_swaps_most_confident_first(tmp_path, capsys):
    (tmp_path / "no_images").mkdir()  # a folder without the frames
    code, out, _ = run(["review", EXAMPLE, tmp_path, "--images-root", tmp_path / "no_images"], capsys)
    assert "8 proposal(s) (6 outlier(s), 2 swap(s))" in out and "0 of the proposals' 8 frame(s) found" in out
    doc = json.loads((tmp_path / "decisions.json").read_text())
    kinds = [p["kind"] for p in doc["proposals"]]
    assert kinds.count("swap") == 2 and kinds.count("outlier") >= 5  # the example's two leg swaps and its wrists
    confidence = [p["confidence"] for p in doc["proposals"]]
    assert confidence == sorted(confidence, reverse=True) and all(0 <= c <= 1 for c in confidence)
    swap = next(p for p in doc["proposals"] if p["kind"] == "swap")
    assert {"left_knee", "right_knee"} <= set(swap["keypoints"])  # a swap's two sides go together
    assert [p["id"] for p in doc["proposals"]] == list(range(len(kinds)))
    assert doc["input"]["files"] == [
        {"name": "walk_posetrack18.json", "sha256": files.file_sha256(EXAMPLE), "profile": "annotations"}
    ]
    assert doc["profile"] == "auto" and doc["explicit"] == {}
    page = (tmp_path / "review.html").read_text()
    assert "http://" not in page and "https://" not in page and "<script src" not in page


def test_apply_writes_exactly_the_accepted_proposals(tmp_path, capsys):
    run(["review", EXAMPLE, tmp_path / "r", "--quiet"], capsys)
    doc = json.loads((tmp_path / "r" / "decisions.json").read_text())
    accepted = {0, 3, 5}
    for p in doc["proposals"]:
        p["decision"] = "accept" if p["id"] in accepted else ("reject" if p["id"] % 2 else None)
    decisions.write(doc, tmp_path / "d.json")
    code, out, _ = run(["apply", EXAMPLE, tmp_path / "d.json", tmp_path / "out.json"], capsys)
    assert code == 0 and "3 of 8 proposal(s) applied" in out
    assert changed_keypoints(EXAMPLE, tmp_path / "out.json") == expected_changes(EXAMPLE, doc, accepted)


def test_apply_choices_without_the_browser(tmp_path, capsys):
    run(["review", EXAMPLE, tmp_path / "r", "--quiet"], capsys)
    dec = tmp_path / "r" / "decisions.json"
    doc = json.loads(dec.read_text())
    by_kind = {k: {p["id"] for p in doc["proposals"] if p["kind"] == k} for k in ("outlier", "swap")}
    everything = set.union(*by_kind.values())
    for flag, want in (
        (["--accept", "swaps"], by_kind["swap"]),
        (["--accept", "outliers,swaps"], everything),
        (["--min-confidence", "0.9"], {p["id"] for p in doc["proposals"] if p["confidence"] >= 0.9}),
        (
            ["--accept", "outliers", "--min-confidence", "0.95"],
            {p["id"] for p in doc["proposals"] if p["kind"] == "outlier" and p["confidence"] >= 0.95},
        ),
    ):
        out = tmp_path / "out.json"
        assert run(["apply", EXAMPLE, dec, out, *flag, "--quiet"], capsys)[0] == 0, flag
        assert changed_keypoints(EXAMPLE, out) == expected_changes(EXAMPLE, doc, want), flag
    # the smoothing on top of no proposal: only smoothed keypoints move, and by little
    assert (
        run(["apply", EXAMPLE, dec, tmp_path / "s.json", "--reject-all", "--smoothing", "apply", "--quiet"], capsys)[0]
        == 0
    )
    smoothed = changed_keypoints(EXAMPLE, tmp_path / "s.json")
    assert len(smoothed) == doc["smoothing_keypoints"]
    assert not set(smoothed) & set(expected_changes(EXAMPLE, doc, set.union(*by_kind.values())))


def one_error_line(err: str) -> str:
    lines = [line for line in err.splitlines() if line.startswith("jarfix: error:")]
    assert len(lines) == 1 and "Traceback" not in err, err
    return lines[0]


def test_decisions_for_another_input_are_refused(tmp_path, capsys):
    run(["review", EXAMPLE, tmp_path / "r", "--quiet"], capsys)
    other = tmp_path / "other.json"
    data = json.loads(open(EXAMPLE).read())
    data["info"] = {"note": "another version"}
    other.write_text(json.dumps(data))
    code, _, err = run(["apply", other, tmp_path / "r" / "decisions.json", tmp_path / "out.json"], capsys)
    assert code == 2 and "made for another input" in one_error_line(err)
    assert not (tmp_path / "out.json").exists()


@pytest.mark.parametrize(
    "edit, expected",
    [
        (lambda d: d["proposals"][0].update(decision="yes"), "proposals[0].decision"),
        (lambda d: d.update(smoothing="maybe"), "smoothing"),
        (lambda d: d["settings"].update(magic=1), "unknown setting 'magic'"),
        (lambda d: d["proposals"][2]["changes"][0].__setitem__(4, 1.5), "proposals[2]"),
        (lambda d: d["settings"].update(outlier_threshold=0.5), "other proposals"),
        (lambda d: d.pop("format"), "not a jarfix decisions file"),
    ],
)
def test_bad_decisions_files_get_one_line(tmp_path, capsys, edit, expected):
    run(["review", EXAMPLE, tmp_path / "r", "--quiet"], capsys)
    doc = json.loads((tmp_path / "r" / "decisions.json").read_text())
    edit(doc)
    (tmp_path / "d.json").write_text(json.dumps(doc))
    code, _, err = run(["apply", EXAMPLE, tmp_path / "d.json", tmp_path / "out.json"], capsys)
    line = one_error_line(err)
    assert code == 2 and expected in line and "d.json" in line, line
    assert not (tmp_path / "out.json").exists()


def test_usage_errors(tmp_path, capsys):
    run(["review", EXAMPLE, tmp_path / "r", "--quiet"], capsys)
    dec = tmp_path / "r" / "decisions.json"
    code, _, err = run(["apply", EXAMPLE, dec, tmp_path / "o.json", "--accept", "jitter"], capsys)
    assert code == 2 and "--accept jitter" in one_error_line(err)
    code, _, err = run(["apply", EXAMPLE, dec, tmp_path / "o.json", "--accept-all", "--min-confidence", "0.5"], capsys)
    assert code == 2 and "--accept-all" in one_error_line(err)
    copy = tmp_path / "in.json"
    shutil.copy(EXAMPLE, copy)
    code, _, err = run(["apply", copy, dec, copy, "--accept-all"], capsys)
    assert code == 2 and "output is the input" in one_error_line(err)
    (tmp_path / "in.zip").write_bytes(b"PK")
    code, _, err = run(["review", tmp_path / "in.zip", tmp_path / "r2"], capsys)
    assert code == 2 and "unpacked" in one_error_line(err)
    code, _, err = run(["review", tmp_path / "nothing.json", tmp_path / "r2"], capsys)
    assert code == 2 and "no such file" in one_error_line(err) and not (tmp_path / "r2").exists()


@pytest.mark.parametrize("detector", [False, True], ids=["annotations", "detector-profile"])
def test_coco_files_review_and_apply_alike(tmp_path, capsys, detector):
    from conftest import coco_video_doc

    doc = coco_video_doc(num_frames=40)
    wrist = 3 * 5  # left_wrist of Penn Action's layout
    doc["annotations"][20]["keypoints"][wrist] += 60.0  # one wrong wrist
    if detector:  # per-keypoint confidences: the detector profile is chosen for the file, as by jarfix coco
        for i, ann in enumerate(doc["annotations"]):
            ann["keypoint_scores"] = [0.5 + 0.4 * ((i + k) % 3) / 2 for k in range(13)]
    src = tmp_path / "video.json"
    src.write_text(json.dumps(doc, indent=2))
    assert run(["review", src, tmp_path / "r", "--format", "coco", "--quiet"], capsys)[0] == 0
    dec = json.loads((tmp_path / "r" / "decisions.json").read_text())
    assert dec["input"]["format"] == "coco"
    assert dec["input"]["files"][0]["profile"] == ("detector" if detector else "annotations")
    assert any(p["kind"] == "outlier" and "left_wrist" in p["keypoints"] for p in dec["proposals"])
    assert run(["coco", src, tmp_path / "fix.json", "--quiet"], capsys)[0] == 0
    for flag, same_as in (("--accept-all", tmp_path / "fix.json"), ("--reject-all", src)):
        assert (
            run(["apply", src, tmp_path / "r" / "decisions.json", tmp_path / "out.json", flag, "--quiet"], capsys)[0]
            == 0
        )
        assert (tmp_path / "out.json").read_bytes() == same_as.read_bytes(), flag


FOLDER_FILES = ("a.json", "b/c.json")


def example_folder(root):
    """A folder tree of two files: the example, and a copy moved 7 px to the right (other bytes, same proposals)."""
    src = root / "in"
    (src / "b").mkdir(parents=True)
    shutil.copy(EXAMPLE, src / "a.json")
    data = json.loads(open(EXAMPLE).read())
    for ann in data["annotations"]:
        ann["keypoints"] = [
            v + 7.0 if i % 3 == 0 and ann["keypoints"][i + 2] > 0 else v for i, v in enumerate(ann["keypoints"])
        ]
    (src / "b" / "c.json").write_text(json.dumps(data))
    return src


def folder_changes(src, out, doc: dict, accepted: set[int]) -> None:
    """``out`` (apply's output for the folder ``src``) holds exactly the ``accepted`` proposals of each file."""
    for name in FOLDER_FILES:
        mine = dict(doc, proposals=[p for p in doc["proposals"] if p["file"] == name])
        assert changed_keypoints(src / name, out / name) == expected_changes(src / name, mine, accepted), name


def test_a_folder_reviews_and_applies_as_a_whole(tmp_path, capsys):
    """One review, one decisions file for a folder; apply mirrors it with exactly the accepted proposals."""
    src = example_folder(tmp_path)
    assert run(["review", src, tmp_path / "r", "--quiet"], capsys)[0] == 0
    dec = json.loads((tmp_path / "r" / "decisions.json").read_text())
    assert [f["name"] for f in dec["input"]["files"]] == list(FOLDER_FILES)
    assert {p["file"] for p in dec["proposals"]} == set(FOLDER_FILES)
    assert run(["posetrack", src, tmp_path / "fix", "--quiet"], capsys)[0] == 0
    for flag, same_as in (("--accept-all", tmp_path / "fix"), ("--reject-all", src)):
        out = tmp_path / ("out" + flag)
        assert run(["apply", src, tmp_path / "r" / "decisions.json", out, flag, "--quiet"], capsys)[0] == 0
        for name in FOLDER_FILES:
            assert (out / name).read_bytes() == (same_as / name).read_bytes(), (flag, name)
    accepted = {p["id"] for p in dec["proposals"][::2]}
    for p in dec["proposals"]:
        p["decision"] = "accept" if p["id"] in accepted else "reject"
    decisions.write(dec, tmp_path / "d.json")
    assert run(["apply", src, tmp_path / "d.json", tmp_path / "out", "--quiet"], capsys)[0] == 0
    folder_changes(src, tmp_path / "out", dec, accepted)
    # the folder must be the one reviewed: a file more, or one changed, is refused
    (src / "b" / "extra.json").write_text((src / "a.json").read_text())
    code, _, err = run(["apply", src, tmp_path / "d.json", tmp_path / "out2"], capsys)
    assert code == 2 and "does not cover (first b/extra.json)" in one_error_line(err)
    assert not (tmp_path / "out2").exists()
    (src / "b" / "extra.json").unlink()
    (src / "a.json").write_text((src / "a.json").read_text() + " ")
    code, _, err = run(["apply", src, tmp_path / "d.json", tmp_path / "out2"], capsys)
    assert code == 2 and "a.json" in one_error_line(err) and not (tmp_path / "out2").exists()


def test_suggestions_are_proposals_that_apply_writes_when_accepted(tmp_path, capsys):
    # --apply-threshold 1: fix mode applies nothing, every correction is a suggestion to review
    code, out, _ = run(["review", EXAMPLE, tmp_path / "r", "--apply-threshold", "1"], capsys)
    assert code == 0 and "8 proposal(s) (6 outlier(s), 2 swap(s)), 8 of them suggestions" in out
    dec = tmp_path / "r" / "decisions.json"
    doc = json.loads(dec.read_text())
    assert [p["applied"] for p in doc["proposals"]] == [False] * 8
    page_text, _ = embedded_data((tmp_path / "r" / "review.html").read_text())
    assert all(v["trajectory"]["keypoints"] for v in json.loads(page_text)["views"])  # a suggestion's too
    confidence = [p["confidence"] for p in doc["proposals"]]
    assert confidence == sorted(confidence, reverse=True)  # the most likely first
    # accepting every suggestion writes their corrected coordinates
    assert run(["apply", EXAMPLE, dec, tmp_path / "all.json", "--min-confidence", "0", "--quiet"], capsys)[0] == 0
    assert changed_keypoints(EXAMPLE, tmp_path / "all.json") == expected_changes(EXAMPLE, doc, set(range(8)))
    # --accept-all takes what fix mode applies (here nothing): the fix output
    assert run(["posetrack", EXAMPLE, tmp_path / "fix.json", "--apply-threshold", "1", "--quiet"], capsys)[0] == 0
    assert run(["apply", EXAMPLE, dec, tmp_path / "fixed.json", "--accept-all", "--quiet"], capsys)[0] == 0
    assert (tmp_path / "fixed.json").read_bytes() == (tmp_path / "fix.json").read_bytes()
    # the fix summary names the corrections left as suggestions
    code, out, _ = run(["posetrack", EXAMPLE, tmp_path / "fix2.json", "--apply-threshold", "1"], capsys)
    assert code == 0 and "below the confidence threshold (--apply-threshold) left as labelled" in out


HOSTILE = (
    "<!--<script>",
    "</script>",
    "</script><!--<script>",
)  # each alone once made the page's data swallow its script


def hostile_file(root):
    """The example with a file name, track ids, a video id and keypoint names that would end or comment out
    a <script> element (a file name cannot hold "/")."""
    data = json.loads(open(EXAMPLE).read())
    names = data["categories"][0]["keypoints"]
    names[1], names[2] = HOSTILE[0], HOSTILE[2]
    for ann in data["annotations"]:
        ann["track_id"] = HOSTILE[ann["track_id"] % 2]
    for img in data["images"]:
        img["vid_id"] = HOSTILE[2]
    root.mkdir(parents=True, exist_ok=True)
    (root / f"{HOSTILE[0]}.json").write_text(json.dumps(data))
    return root / f"{HOSTILE[0]}.json"


def embedded_data(page_text: str) -> tuple[str, str]:
    """review.html's data element's text, and what follows the element."""
    start = '<script type="application/json" id="data">'
    i = page_text.index(start) + len(start)
    j = page_text.index("</script>", i)
    return page_text[i:j], page_text[j + len("</script>") :]


def test_no_field_can_end_or_comment_out_the_pages_script(tmp_path, capsys):
    src = hostile_file(tmp_path / "in")
    assert run(["review", src, tmp_path / "r", "--quiet"], capsys)[0] == 0
    text, rest = embedded_data((tmp_path / "r" / "review.html").read_text())
    assert not set("<>&") & set(text)  # \u003c and so on: the HTML parser sees no tag and no comment in it
    data = json.loads(text)  # what JSON.parse reads: the names exactly as in the file
    assert data["decisions"] == json.loads((tmp_path / "r" / "decisions.json").read_text())
    assert {p["track"] for p in data["decisions"]["proposals"]} <= set(HOSTILE[:2])
    assert data["layouts"][0]["names"][1:3] == [HOSTILE[0], HOSTILE[2]]
    assert rest.lstrip().startswith("<script>") and "const DATA = JSON.parse" in rest  # the page's script follows
