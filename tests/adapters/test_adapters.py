import json

import numpy as np
import pytest
from conftest import coco_video_doc

from jarfix.adapters import coco, posetrack
from jarfix.errors import InputError


def test_posetrack_read_builds_tracks(example_file):
    s = posetrack.read(example_file)
    assert s.format == "posetrack"
    assert len(s.tracks) == 2
    for t in s.tracks:
        assert t.keypoints.shape == (len(t), 17, 3)
        assert np.all(np.diff(t.frames) > 0)
        assert not t.mask[:, 3:5].any()  # ears are never annotated
        # PoseTrack labelling: a dense block and every 4th frame elsewhere; gaps are kept
        assert set(np.diff(t.frames)) == {1, 4} or set(np.diff(t.frames)) <= {1, 2, 3, 4}
    assert s.num_poses == len(json.loads(example_file.read_text())["annotations"])


def test_roundtrip_is_lossless(example_file, tmp_path):
    s = posetrack.read(example_file)
    out = tmp_path / "out.json"
    assert posetrack.write(s, out) == 0
    assert json.loads(out.read_text()) == json.loads(example_file.read_text())
    assert out.read_text() == example_file.read_text()  # layout (indent 2) kept too


def test_write_changes_only_moved_keypoints(example_file, tmp_path):
    before = json.loads(example_file.read_text())
    s = posetrack.read(example_file)
    t = s.tracks[0]
    t.keypoints[5, 9, :2] += [10.0, -4.0]  # one wrist
    t.keypoints[6, 3, :2] = [50.0, 50.0]  # an unannotated ear: must stay unannotated and untouched
    t.keypoints[7, 0, :2] += 1e-9  # below write precision: no change
    out = tmp_path / "out.json"
    assert posetrack.write(s, out) == 1
    after = json.loads(out.read_text())
    i = int(t.annotations[5])
    diffs = [
        (a, k) for a, (x, y) in enumerate(zip(before["annotations"], after["annotations"])) for k in x if x[k] != y[k]
    ]
    assert diffs == [(i, "keypoints")]
    kb, ka = before["annotations"][i]["keypoints"], after["annotations"][i]["keypoints"]
    changed = [j for j in range(len(kb)) if kb[j] != ka[j]]
    assert changed == [27, 28]
    assert ka[27] == pytest.approx(kb[27] + 10, abs=1e-3)
    assert {k: v for k, v in before.items() if k != "annotations"} == {
        k: v for k, v in after.items() if k != "annotations"
    }


def test_recompute_bbox_only_when_asked(example_file, tmp_path):
    s = posetrack.read(example_file)
    t = s.tracks[0]
    t.keypoints[2, :, :2] += 5.0
    i = int(t.annotations[2])
    box = json.loads(example_file.read_text())["annotations"][i]["bbox"]
    posetrack.write(s, tmp_path / "a.json")
    assert json.loads((tmp_path / "a.json").read_text())["annotations"][i]["bbox"] == box
    s = posetrack.read(example_file)
    s.tracks[0].keypoints[2, :, :2] += 5.0
    posetrack.write(s, tmp_path / "b.json", recompute_bbox=True)
    new_box = json.loads((tmp_path / "b.json").read_text())["annotations"][i]["bbox"]
    assert new_box == pytest.approx([box[0] + 5, box[1] + 5, box[2], box[3]], abs=0.02)


def test_coco_video_layout_and_unknown_fields(tmp_path):
    doc = coco_video_doc()
    path = tmp_path / "c.json"
    path.write_text(json.dumps(doc))
    s = coco.read(path)
    assert s.layout.names[0] == "head" and s.layout.num_keypoints == 13
    assert (0, 1) in s.layout.skeleton  # 1-based skeleton read as 0-based
    coco.write(s, tmp_path / "o.json")
    assert json.loads((tmp_path / "o.json").read_text()) == doc


def test_coco_frames_fall_back_to_file_name_order(tmp_path):
    doc = coco_video_doc(num_frames=12)
    for img in doc["images"]:
        del img["frame_id"], img["video_id"]
    doc["images"].reverse()  # list order is not frame order; file names are
    path = tmp_path / "c.json"
    path.write_text(json.dumps(doc))
    (t,) = coco.read(path).tracks
    assert t.frames.tolist() == list(range(len(t)))
    assert t.keypoints[0, 0, 0] == doc["annotations"][0]["keypoints"][0]


def test_tracks_linked_when_ids_are_missing(tmp_path, example_doc):
    truth = {}
    for a in example_doc["annotations"]:
        truth[a["id"]] = a.pop("track_id")
    path = tmp_path / "p.json"
    path.write_text(json.dumps(example_doc))
    s = posetrack.read(path)
    assert len(s.tracks) == 2 and all(t.linked for t in s.tracks)
    assert any("linked" in n for n in s.notes)
    for t in s.tracks:  # every linked track is one true person
        ids = {truth[example_doc["annotations"][i]["id"]] for i in t.annotations}
        assert len(ids) == 1
    posetrack.write(s, tmp_path / "o.json")
    assert json.loads((tmp_path / "o.json").read_text()) == example_doc  # no track ids written


def test_results_list_needs_images(tmp_path):
    doc = coco_video_doc()
    results = [
        {"image_id": a["image_id"], "category_id": 1, "keypoints": a["keypoints"], "score": 0.9}
        for a in doc["annotations"]
    ]
    (tmp_path / "gt.json").write_text(json.dumps(doc))
    (tmp_path / "r.json").write_text(json.dumps(results))
    with pytest.raises(InputError, match="--images"):
        coco.read(tmp_path / "r.json")
    s = coco.read(tmp_path / "r.json", images=tmp_path / "gt.json")
    assert len(s.tracks) == 1 and len(s.tracks[0]) == len(results)
    s.tracks[0].keypoints[3, 2, 0] += 7
    assert coco.write(s, tmp_path / "o.json") == 1
    out = json.loads((tmp_path / "o.json").read_text())
    assert out[3]["keypoints"][6] == pytest.approx(results[3]["keypoints"][6] + 7, abs=1e-3)


def _all_shared_json(root):
    skip = {"gait_normative"}
    files = (p for p in root.rglob("*.json") if not set(p.relative_to(root).parts) & skip)
    # NAME_images.json beside a results list NAME.json holds only its frames: not an annotation file
    return sorted(
        p
        for p in files
        if not (p.stem.endswith("_images") and p.with_name(p.stem[: -len("_images")] + ".json").exists())
    )


@pytest.mark.parametrize("adapter", [posetrack, coco])
def test_roundtrip_on_shared_data(shared_data, tmp_path, adapter):
    files = _all_shared_json(shared_data)
    assert len(files) > 300
    for f in files:
        # A COCO results list (pose2sim_multi/detections) gets its frames from the images file beside it.
        images = f.with_name(f.stem + "_images.json")
        s = adapter.read(f, images=images if images.exists() else None)
        out = tmp_path / "o.json"
        adapter.write(s, out)
        assert json.loads(out.read_text()) == json.loads(f.read_text()), f


def test_shared_tracks_keep_every_annotation(shared_data):
    for f in sorted((shared_data / "bonn_posetrack18" / "sparse").glob("*.json")):
        s = posetrack.read(f)
        doc = json.loads(f.read_text())
        assert s.num_poses == len(doc["annotations"])
        assert sorted(np.concatenate([t.annotations for t in s.tracks]).tolist()) == list(range(s.num_poses))


def test_posetrack21_person_ids_roundtrip(tmp_path, example_doc):
    doc = example_doc
    for a in doc["annotations"]:
        a["person_id"] = 1000 + a["track_id"]  # PoseTrack21: identity across videos, kept as it is
    doc["images"][0]["mot_id"] = "x"
    path = tmp_path / "pt21.json"
    path.write_text(json.dumps(doc))
    s = posetrack.read(path)
    assert {t.track_id for t in s.tracks} == {0, 1}
    s.tracks[0].keypoints[4, 5, :2] += 3.0
    posetrack.write(s, tmp_path / "o.json")
    out = json.loads((tmp_path / "o.json").read_text())
    assert [a["person_id"] for a in out["annotations"]] == [a["person_id"] for a in doc["annotations"]]
    assert out["images"] == doc["images"]


def test_changed_coordinates_are_written_into_whole_and_partly_changed_poses_alike():
    from jarfix.adapters.writeback import _write_changed

    rng = np.random.default_rng(0)
    t, k = 6, 4
    annotations = [{"keypoints": [v for j in range(k) for v in (10 * j, 20 * j + 1, 2)]} for _ in range(t)]
    annotations[3]["keypoints"].append(0)  # a list longer than 3 K: taken keypoint by keypoint
    expected = json.loads(json.dumps(annotations))
    new_xy = rng.uniform(0, 100, (t, k, 2)).round(3)
    changed = rng.random((t, k, 2)) < 0.5  # an x or a y on its own
    changed[[1, 3]] = True  # every coordinate of two poses
    changed[4] = False
    rows_of = np.array([5, 4, 3, 2, 1, 0])  # row r of the track is annotation rows_of[r]
    for r, j, c in zip(*np.nonzero(changed)):
        expected[rows_of[r]]["keypoints"][3 * j + c] = float(new_xy[r, j, c])
    _write_changed(annotations, rows_of, new_xy, changed)
    assert annotations == expected
    assert json.dumps(annotations) == json.dumps(expected)  # ints that did not change stay ints


@pytest.mark.parametrize(
    "value, bools", [("null", False), ('"3"', False), ("[1]", False), ("{}", False), ("true", True), ("false", True)]
)
def test_a_keypoint_value_that_is_no_number_is_refused_with_or_without_booleans_in_the_file(tmp_path, value, bools):
    doc = coco_video_doc()
    assert "true" not in json.dumps(doc) and "false" not in json.dumps(doc)
    doc["annotations"][0]["keypoints"][0] = "VALUE"  # the list keeps its length: only the value is wrong
    text = json.dumps(doc).replace('"VALUE"', value, 1)
    path = tmp_path / "a.json"
    path.write_text(text)
    from jarfix.adapters.jsonio import load_json

    assert load_json(path)[1]["booleans"] is bools  # without any, the values' types are not checked one by one
    with pytest.raises(InputError) as e:
        coco.read(path)
    assert "annotations[0].keypoints" in str(e.value)
