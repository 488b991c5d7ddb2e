import json

import numpy as np
import pytest
from conftest import coco_video_doc
from conftest import results_list as _results_list

from jarfix import pipeline, profiles
from jarfix.adapters import coco
from jarfix.cli import main
from jarfix.decide import detector


def _write(tmp_path, name, doc):
    path = tmp_path / name
    path.write_text(json.dumps(doc))
    return path


def test_profile_is_chosen_from_the_file(tmp_path):
    doc = coco_video_doc(num_frames=12)
    assert profiles.choose(coco.read(_write(tmp_path, "a.json", doc))) == (
        "annotations",
        "annotation flags without detector scores",
    )
    scored = json.loads(json.dumps(doc))
    for a in scored["annotations"]:
        a["keypoint_scores"] = [0.5] * 13
    assert profiles.choose(coco.read(_write(tmp_path, "s.json", scored)))[0] == "detector"
    posed = json.loads(json.dumps(doc))
    for a in posed["annotations"]:
        a["score"] = 0.9
    assert profiles.choose(coco.read(_write(tmp_path, "p.json", posed))) == (
        "detector",
        "detector scores ('score') on the annotations",
    )
    results = _results_list(doc, np.random.default_rng(0))
    images = _write(tmp_path, "images.json", {k: doc[k] for k in ("images", "videos", "categories")})
    name, why = profiles.choose(coco.read(_write(tmp_path, "r.json", results), images=images))
    assert (name, why) == ("detector", "a COCO results list")
    assert profiles.choose(coco.read(_write(tmp_path, "a.json", doc)), "detector") == ("detector", "--profile detector")


def test_confidences_are_read_from_keypoint_scores_or_visibility_values(tmp_path):
    doc = coco_video_doc(num_frames=12)
    for n, a in enumerate(doc["annotations"]):
        a["keypoint_scores"] = [0.01 * n] * 13
    s = coco.read(_write(tmp_path, "s.json", doc))
    assert s.confidences == "keypoint_scores"
    np.testing.assert_allclose(s.tracks[0].confidence[:, 0], 0.01 * np.arange(12))
    doc["annotations"][3]["keypoint_scores"] = [0.5] * 12
    from jarfix.errors import InputError

    with pytest.raises(InputError, match="keypoint_scores"):
        coco.read(_write(tmp_path, "bad.json", doc))


def test_posetracks_per_keypoint_scores_are_confidences_where_every_annotation_has_them(tmp_path):
    doc = coco_video_doc(num_frames=12)
    for n, a in enumerate(doc["annotations"]):
        a["scores"] = [0.02 * n] * 13  # PoseTrack's prediction files
    s = coco.read(_write(tmp_path, "p.json", doc))
    assert "'scores'" in s.confidences and profiles.choose(s)[0] == "detector"
    np.testing.assert_allclose(s.tracks[0].confidence[:, 0], 0.02 * np.arange(12))
    for a in doc["annotations"]:
        a["scores"] = []  # PoseTrack's ground truth: no confidences
    s = coco.read(_write(tmp_path, "gt.json", doc))
    assert s.confidences is None and profiles.choose(s)[0] == "annotations"
    doc["annotations"][0]["scores"] = [0.5] * 13  # some only: not the detector's
    assert coco.read(_write(tmp_path, "mixed.json", doc)).confidences is None


def test_settings_for_applies_the_bundle_then_the_users_options():
    s = profiles.settings_for(pipeline.Settings(fps=25.0), "detector", {"accept_ratio": 0.5})
    assert s.profile == "detector" and s.fps == 25.0 and s.accept_ratio == 0.5
    assert s.final_smoothing == profiles.PROFILES["detector"]["final_smoothing"]
    assert profiles.settings_for(pipeline.Settings(), "annotations") == pipeline.Settings()
    with pytest.raises(ValueError, match="unknown profile"):
        profiles.settings_for(pipeline.Settings(), "other")


def test_annotation_output_is_the_same_under_auto_and_annotations(tmp_path, capsys):
    src = _write(tmp_path, "a.json", coco_video_doc(num_frames=30))
    assert main(["coco", str(src), str(tmp_path / "auto.json"), "--jobs", "1"]) == 0
    assert "profile annotations: 1 file(s) (annotation flags without detector scores)" in capsys.readouterr().out
    assert (
        main(["coco", str(src), str(tmp_path / "ann.json"), "--jobs", "1", "--profile", "annotations", "--quiet"]) == 0
    )
    assert (tmp_path / "auto.json").read_bytes() == (tmp_path / "ann.json").read_bytes()


def test_results_list_runs_the_detector_profile_and_keeps_every_other_field(tmp_path, capsys):
    doc = coco_video_doc(num_frames=40)
    results = _results_list(doc, np.random.default_rng(1))
    for r in results:
        r["extra"] = {"kept": True}
    src = _write(tmp_path, "r.json", results)
    images = _write(tmp_path, "images.json", {k: doc[k] for k in ("images", "videos", "categories")})
    out = tmp_path / "out.json"
    assert (
        main(["coco", str(src), str(out), "--images", str(images), "--jobs", "1", "--report", str(tmp_path / "rep")])
        == 0
    )
    assert "profile detector: 1 file(s) (a COCO results list)" in capsys.readouterr().out
    summary = json.loads((tmp_path / "rep" / "summary.json").read_text())
    assert "profile detector: a COCO results list" in summary["files"][0]["notes"]
    written = json.loads(out.read_text())
    assert len(written) == len(results)
    moved = 0
    for before, after in zip(results, written):
        assert {k: v for k, v in before.items() if k != "keypoints"} == {
            k: v for k, v in after.items() if k != "keypoints"
        }
        b, a = np.reshape(before["keypoints"], (-1, 3)), np.reshape(after["keypoints"], (-1, 3))
        np.testing.assert_array_equal(a[:, 2], b[:, 2])  # confidences unchanged
        moved += int(np.any(np.abs(a[:, :2] - b[:, :2]) > 1e-3))
    assert moved > len(results) // 2  # every keypoint is noisy: most poses are smoothed


def test_whittaker_smooths_noise_and_ignores_zero_weight_samples():
    rng = np.random.default_rng(0)
    t = np.arange(300)
    clean = np.stack([100 + 40 * np.sin(t / 15), 200 + 30 * np.cos(t / 20)], axis=-1)[:, None, :]
    noisy = clean + rng.normal(0, 4, clean.shape)
    noisy[150, 0] += 80  # an outlier, given weight 0
    weight = np.ones((300, 1))
    weight[150] = 0
    np.testing.assert_allclose(detector.noise_level(noisy, weight), 4, rtol=0.15)
    out = detector.final_smoothing(noisy, np.ones((300, 1), bool), weight, size=200.0, strength=4e-4)
    assert np.abs(out - clean).mean() < 0.4 * np.abs(noisy - clean).mean()
    assert np.linalg.norm(out[150, 0] - clean[150, 0]) < 4


def test_difference_penalty_is_dtd():
    d = np.diff(np.eye(9), 3, axis=0)
    dense = d.T @ d
    band = detector.difference_penalty(9, 3)
    for u in range(4):
        np.testing.assert_allclose(band[3 - u, u:], np.diag(dense, u))


def test_weak_evidence_needs_confidences():
    mask = np.ones((4, 2), bool)
    assert not detector.weak_evidence(None, mask, 0.1).any()
    conf = np.array([[0.05, 0.5]] * 4)
    np.testing.assert_array_equal(detector.weak_evidence(conf, mask, 0.1), conf < 0.1)


def test_with_predictions_is_the_weighted_mean():
    xy = np.zeros((3, 2, 2))
    pred = np.ones((3, 2, 2))
    pred[0, 0] = np.nan
    weight = np.array([[1.0, 1.0], [1.0, 0.0], [0.5, 1.0]])
    data, w = detector.with_predictions(xy, weight, pred, 0.5)
    np.testing.assert_allclose(data[:, :, 0], [[0, 1 / 3], [1 / 3, 0], [0.5, 1 / 3]])
    np.testing.assert_allclose(w, [[1.0, 1.5], [1.5, 0.0], [1.0, 1.5]])
    assert detector.with_predictions(xy, weight, pred, 0.0)[0] is xy


def test_a_folder_mixing_both_kinds_gives_each_file_its_profile(tmp_path, capsys):
    doc = coco_video_doc(num_frames=30)
    scored = json.loads(json.dumps(doc))
    for a in scored["annotations"]:
        a["keypoint_scores"] = [0.8] * 13
    folder = tmp_path / "in"
    folder.mkdir()
    _write(folder, "a.json", doc)
    _write(folder, "s.json", scored)
    assert main(["coco", str(folder), str(tmp_path / "out"), "--jobs", "1"]) == 0
    out = capsys.readouterr().out
    assert (
        "profile annotations: 1 file(s)" in out
        and "profile detector: 1 file(s) (per-keypoint confidences (keypoint_scores))" in out
    )
    assert main(["coco", str(folder / "a.json"), str(tmp_path / "alone.json"), "--jobs", "1", "--quiet"]) == 0
    assert (tmp_path / "out" / "a.json").read_bytes() == (tmp_path / "alone.json").read_bytes()
    written = json.loads((tmp_path / "out" / "s.json").read_text())
    assert [a["keypoint_scores"] for a in written["annotations"]] == [
        a["keypoint_scores"] for a in scored["annotations"]
    ]
