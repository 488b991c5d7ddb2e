"""The quality report: its totals agree with its CSVs and with the real differences between the files."""

import json
import re
import shutil
from pathlib import Path

import numpy as np
import pandas as pd
import pytest
from conftest import coco_video_doc, make_example

from jarfix.adapters import coco, posetrack
from jarfix.errors import InputError
from jarfix.report import builder, compare, statistics
from jarfix.tracks import OUTLIER, SMOOTHED, SWAP

CHROMIUM = Path("/usr/bin/chromium")
EXCLUDED_WHY = "too short (5 poses)"


def _write(path: Path, doc) -> Path:
    path.parent.mkdir(parents=True, exist_ok=True)
    path.write_text(json.dumps(doc))
    return path


def _edit(annset):
    """Move keypoints as a refiner would: an outlier fixed, a leg swap undone, small smoothing moves.
    The second track of every file is left alone and reported as excluded."""
    t = annset.tracks[0]
    m = t.mask
    t.keypoints[3, 9, :2] += (25.0, -40.0)  # left wrist: an outlier put back
    t.reason[3, 9] = OUTLIER
    f = len(t) // 2
    legs = [13, 14, 15, 16]
    t.keypoints[f, legs] = t.keypoints[f, [14, 13, 16, 15]]
    t.reason[f, legs] = SWAP
    rows = np.arange(0, len(t), 3)
    rows = rows[(rows != 3) & (rows != f)]
    t.keypoints[rows, :, :2] += np.where(m[rows, :, None], (0.75, -0.5), 0.0)
    t.reason[rows] = np.where(m[rows], SMOOTHED, t.reason[rows])
    assert not m[1, 3]
    t.keypoints[1, 3, :2] += 5.0  # an ear that was never annotated: the writer keeps it, the report must too
    return {(annset.tracks[1].video, annset.tracks[1].track_id): EXCLUDED_WHY}


def _json_differences(before: Path, after: Path) -> int:
    """Keypoints whose x or y differ between the two JSON files (annotations paired by id)."""
    a = {x["id"]: x["keypoints"] for x in json.loads(before.read_text())["annotations"]}
    b = {x["id"]: x["keypoints"] for x in json.loads(after.read_text())["annotations"]}
    assert a.keys() == b.keys()
    return sum(
        int(np.any(np.reshape(a[i], (-1, 3))[:, :2] != np.reshape(b[i], (-1, 3))[:, :2], axis=1).sum()) for i in a
    )


def _motion_from_json(path: Path):
    """Speeds (px/frame, over the frame gap) and |acceleration| (runs of 3 consecutive frames) of a file."""
    doc = json.loads(path.read_text())
    frame = {img["id"]: img["frame_id"] for img in doc["images"]}
    speed, acc = [], []
    for tid in sorted({a["track_id"] for a in doc["annotations"]}):
        anns = sorted((a for a in doc["annotations"] if a["track_id"] == tid), key=lambda a: frame[a["image_id"]])
        f = np.array([frame[a["image_id"]] for a in anns])
        kp = np.array([a["keypoints"] for a in anns], dtype=float).reshape(len(anns), -1, 3)
        for i in range(1, len(anns)):
            ok = (kp[i, :, 2] > 0) & (kp[i - 1, :, 2] > 0)
            speed += list(np.hypot(*(kp[i, ok, :2] - kp[i - 1, ok, :2]).T) / (f[i] - f[i - 1]))
            if i >= 2 and f[i] - f[i - 2] == 2:
                ok &= kp[i - 2, :, 2] > 0
                acc += list(np.hypot(*(kp[i, ok, :2] - 2 * kp[i - 1, ok, :2] + kp[i - 2, ok, :2]).T))
    return np.array(speed), np.array(acc)


def _write_report(entries, out_dir, images_root=None, max_plotted_tracks=12) -> dict:
    report = builder.ReportBuilder()
    for entry in entries:
        report.add(entry)
    return report.write(out_dir, images_root, max_plotted_tracks)


@pytest.fixture(scope="module")
def run(tmp_path_factory):
    """A folder of two PoseTrack files (sparse and dense), refined by hand, with both kinds of report."""
    root = tmp_path_factory.mktemp("report")
    src, dst = root / "in", root / "out"
    _write(src / "a.json", make_example.make_document(seed=1, num_frames=40, sparse=True))
    _write(src / "sub" / "b.json", make_example.make_document(seed=2, num_frames=30, sparse=False))
    entries, expected = [], {"outliers": 0, "swap_frames": 0, "json_diff": 0}
    for name in ("a.json", "sub/b.json"):
        annset = posetrack.read(src / name)
        excluded = _edit(annset)
        (dst / name).parent.mkdir(parents=True, exist_ok=True)
        written = posetrack.write(annset, dst / name)
        expected["json_diff"] += _json_differences(src / name, dst / name)
        assert written == _json_differences(src / name, dst / name)
        expected["outliers"] += 1
        expected["swap_frames"] += 1
        entries.append(builder.ReportEntry(f"<i>{name}</i>", annset, excluded))
    refined = _write_report(entries, root / "refined", max_plotted_tracks=1)
    compared = compare.run_report(src, dst, "posetrack", root / "compared", max_plotted_tracks=1)
    return root, refined, compared, expected


@pytest.mark.parametrize("kind", ["refined", "compared"])
def test_totals_agree_with_csvs_and_with_the_files(run, kind):
    root, refined, compared, expected = run
    out = root / kind
    summary = json.loads((out / "summary.json").read_text())
    assert summary == json.loads(json.dumps(refined if kind == "refined" else compared, default=str))
    changes = pd.read_csv(out / "changes.csv")
    tracks = pd.read_csv(out / "tracks.csv")
    total = summary["run"]["keypoints_changed"]
    assert expected["json_diff"] > 100
    assert total == len(changes) == expected["json_diff"] == tracks["changed"].sum()
    assert sum(f["keypoints_changed"] for f in summary["files"]) == total
    assert summary["run"]["files"] == 2 and summary["run"]["tracks"] == 4
    assert summary["run"]["poses"] == tracks.groupby(["file", "track"])["poses"].first().sum()
    # every row is a real change, described right, largest first
    moved = np.hypot(changes["after_x"] - changes["before_x"], changes["after_y"] - changes["before_y"])
    assert np.allclose(moved, changes["displacement_px"], atol=2e-3)
    assert (np.diff(changes["displacement_px"]) <= 0).all()
    assert changes["displacement_px"].iloc[0] == pytest.approx(np.hypot(25, 40), abs=1e-3)
    assert changes["keypoint"].iloc[0] == "left_wrist"
    assert (changes["image"].str.match(r"images/example/000000/\d{6}\.jpg")).all()
    first = changes.iloc[0]
    assert first["image"] == f"images/example/000000/{first['frame']:06d}.jpg"
    if kind == "refined":
        run_totals = summary["run"]
        assert run_totals["outliers_fixed"] == expected["outliers"]
        assert run_totals["swaps_fixed"] == expected["swap_frames"]
        assert run_totals["changed_by_reason"]["swap"] == 8  # 4 leg keypoints in one frame of each file
        assert run_totals["changed_by_reason"]["outlier"] == 2
        assert run_totals["tracks_unchanged"] == 2 and run_totals["unchanged_why"] == {EXCLUDED_WHY: 2}
        assert set(tracks.loc[tracks["track"] == 1, "status"]) == {f"unchanged: {EXCLUDED_WHY}"}
        assert (tracks[["changed_smoothed", "changed_outlier", "changed_swap"]].sum(axis=1) == tracks["changed"]).all()
    else:
        assert set(changes["reason"]) == {builder.COMPARED}
        assert summary["run"]["changed_by_reason"] == {builder.COMPARED: total}
    # velocity and acceleration, recomputed from the JSON files themselves
    for when, folder in (("before", root / "in"), ("after", root / "out")):
        speed, acc = map(np.concatenate, zip(*(_motion_from_json(p) for p in sorted(folder.rglob("*.json")))))
        for key, values in (("velocity", speed), ("acceleration", acc)):
            got = summary["run"][key][when]["px"]
            assert got["n"] == len(values) > 100
            assert got["mean"] == pytest.approx(values.mean(), abs=1e-3)
            assert got["max"] == pytest.approx(values.max(), abs=1e-3)
            assert got["p95"] == pytest.approx(np.percentile(values, 95), abs=1e-3)


def test_html_is_self_contained_and_escaped(run):
    root = run[0]
    page = (root / "refined" / "report.html").read_text()
    assert page.count("<img") == 2 and page.count("src='data:image/png;base64,") == 2  # histogram + 1 track
    assert not re.search(r"""(src|href)=['"]?(https?:|//)""", page)
    assert "&lt;i&gt;a.json&lt;/i&gt;" in page and "<i>a.json" not in page
    assert EXCLUDED_WHY in page


def test_motion_uses_frame_gaps_and_consecutive_runs():
    frames = np.array([0, 4, 5, 6, 7])
    x = np.array([0.0, 8.0, 9.0, 11.0, 14.0])
    xy = np.stack([x, np.zeros_like(x)], -1)[:, None, :]
    mask = np.array([True, True, True, True, False])[:, None]
    m = statistics.motion(xy, mask, frames, np.full(5, 50.0))
    assert np.allclose(m["velocity_px"][:, 0], [2.0, 1.0, 2.0, np.nan], equal_nan=True)  # 8 px over 4 frames
    assert np.allclose(m["acceleration_px"][:, 0], [np.nan, 1.0, np.nan], equal_nan=True)  # only 4-5-6 is a run
    assert np.allclose(m["velocity_pct"][:3, 0], [4.0, 2.0, 4.0])


def test_compare_file_with_itself_reports_nothing(tmp_path, example_file):
    summary = compare.run_report(example_file, example_file, "posetrack", tmp_path / "rep")
    assert summary["run"]["keypoints_changed"] == 0 and summary["run"]["tracks"] == 2
    assert len(pd.read_csv(tmp_path / "rep" / "changes.csv")) == 0
    assert summary["run"]["velocity"]["before"] == summary["run"]["velocity"]["after"]
    assert "No keypoint was changed" in (tmp_path / "rep" / "report.html").read_text()


def test_compare_refuses_files_that_do_not_match(tmp_path):
    doc = coco_video_doc(num_frames=6)
    before = _write(tmp_path / "before.json", doc)
    other_ids = json.loads(json.dumps(doc))
    other_ids["annotations"][2]["id"] = 99
    after = _write(tmp_path / "ids.json", other_ids)
    # ids that differ: another labelling, paired by image and person (test_cli_checks.py)
    entry = compare.compare_files(before, after, "coco")
    assert entry.annset.tracks[0].reason.sum() == 0
    assert any(
        n.startswith("annotation ids differ: paired by image (file name) and person") for n in entry.annset.notes
    )

    fewer = json.loads(json.dumps(doc))
    fewer["categories"][0]["keypoints"] = fewer["categories"][0]["keypoints"][:12]
    fewer["categories"][0]["skeleton"] = []
    for a in fewer["annotations"]:
        a["keypoints"] = a["keypoints"][:36]
    after = _write(tmp_path / "fewer.json", fewer)
    with pytest.raises(InputError) as e:
        compare.compare_files(before, after, "coco")
    assert str(e.value).startswith(str(after)) and "12 keypoints" in str(e.value) and "13 keypoints" in str(e.value)

    shutil.copy(before, tmp_path / "same.json")
    assert compare.compare_files(before, tmp_path / "same.json", "coco").annset.tracks[0].reason.sum() == 0
    (tmp_path / "dir").mkdir()
    with pytest.raises(InputError, match="AFTER must be a file"):
        compare.run_report(before, tmp_path / "dir", "coco", tmp_path / "rep")


def test_missing_frame_images_are_skipped(run, tmp_path):
    root = run[0]
    summary = compare.run_report(
        root / "in" / "a.json",
        root / "out" / "a.json",
        "posetrack",
        tmp_path / "rep",
        images_root=tmp_path / "nowhere",
        max_plotted_tracks=1,
    )
    assert summary["run"]["keypoints_changed"] > 0
    assert "No frame image found" in (tmp_path / "rep" / "report.html").read_text()


def test_crops_of_real_frames(shared_data, tmp_path):
    src = shared_data / "posetrack18_samples" / "000001_bonn_train.json"
    annset = posetrack.read(src)
    t = annset.tracks[0]
    t.keypoints[5, t.mask[5], :2] += 12.0
    t.reason[5, t.mask[5]] = OUTLIER
    _write_report(
        [("000001", annset, {})],
        tmp_path / "rep",
        images_root=shared_data / "posetrack18_samples",
        max_plotted_tracks=1,
    )
    page = (tmp_path / "rep" / "report.html").read_text()
    assert "Most-changed frames" in page and page.count("src='data:image/jpeg;base64,") == 1


@pytest.mark.skipif(not CHROMIUM.exists(), reason="needs /usr/bin/chromium")
def test_report_renders_in_chromium_with_plots(run, tmp_path):
    import importlib.util

    from conftest import ROOT
    from PIL import Image

    spec = importlib.util.spec_from_file_location("screenshot_report", ROOT / "scripts" / "screenshot_report.py")
    shot = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(shot)
    png = shot.screenshot(run[0] / "refined" / "report.html", tmp_path / "shot.png", size="1280,4000")
    rgb = np.asarray(Image.open(png).convert("RGB")).astype(int)
    assert rgb.shape[:2] == (4000, 1280)
    green = (np.abs(rgb - (0x2C, 0xA0, 0x2C)).sum(-1) < 60).sum()  # the 'after' colour of the plots
    red = (np.abs(rgb - (0xD6, 0x27, 0x28)).sum(-1) < 60).sum()
    assert green > 2000 and red > 500, (green, red)


def test_coco_round(tmp_path):
    doc = coco_video_doc(num_frames=10)
    before = _write(tmp_path / "c.json", doc)
    annset = coco.read(before)
    annset.tracks[0].keypoints[2, 4, :2] += 3.0
    coco.write(annset, tmp_path / "d.json")
    summary = compare.run_report(before, tmp_path / "d.json", "coco", tmp_path / "rep")
    assert summary["run"]["keypoints_changed"] == 1
    row = pd.read_csv(tmp_path / "rep" / "changes.csv").iloc[0]
    assert row["keypoint"] == "right_elbow" and row["image"] == "v/000002.jpg"
    assert row["displacement_px"] == pytest.approx(np.hypot(3, 3), abs=1e-3)


def test_after_folder_with_extra_files_is_noted(tmp_path):
    doc = make_example.make_document(seed=1, num_frames=12, sparse=False)
    for name in ("a.json",):
        _write(tmp_path / "before" / name, doc)
    for name in ("a.json", "extra.json", "sub/more.json", ".hidden.json"):
        _write(tmp_path / "after" / name, doc)
    summary = compare.run_report(tmp_path / "before", tmp_path / "after", "posetrack", tmp_path / "rep")
    note = "AFTER holds 2 file(s) not in BEFORE, left out (first: extra.json)"
    assert summary["notes"] == [note] and summary["run"]["files"] == 1
    assert json.loads((tmp_path / "rep" / "summary.json").read_text())["notes"] == [note]
    assert note in (tmp_path / "rep" / "report.html").read_text()
    # the same folders the other way round are still refused; files and matching folders get no note
    with pytest.raises(InputError, match="2 file.s. of BEFORE are missing here"):
        compare.run_report(tmp_path / "after", tmp_path / "before", "posetrack", tmp_path / "rep2")
    (tmp_path / "after" / "extra.json").unlink()
    shutil.rmtree(tmp_path / "after" / "sub")
    assert compare.run_report(tmp_path / "before", tmp_path / "after", "posetrack", tmp_path / "rep3")["notes"] == []


def test_compared_tracks_without_changes_read_unchanged(run, tmp_path, example_file):
    same_why = "no keypoint differs (compared files)"
    root = run[0]
    tracks = pd.read_csv(root / "compared" / "tracks.csv")
    changed = tracks.groupby(["file", "track"])["changed"].sum()
    status = tracks.groupby(["file", "track"])["status"].agg(set)
    assert (changed == 0).sum() == 2  # the second track of each file was left alone
    for key in changed.index:
        assert status[key] == ({"refined"} if changed[key] else {f"unchanged: {same_why}"}), key
    summary = json.loads((root / "compared" / "summary.json").read_text())
    assert summary["run"]["tracks_unchanged"] == 2 and summary["run"]["unchanged_why"] == {same_why: 2}
    assert summary["mode"] == "compare" and summary["applied"] is True
    # a file compared with itself: every track unchanged
    same = compare.run_report(example_file, example_file, "posetrack", tmp_path / "rep")
    assert set(pd.read_csv(tmp_path / "rep" / "tracks.csv")["status"]) == {f"unchanged: {same_why}"}
    assert same["run"]["tracks_unchanged"] == same["run"]["tracks"] == 2 and same["run"]["tracks_changed"] == 0


def test_flag_mode_report_says_nothing_was_applied(tmp_path, example_file):
    """What jarfix posetrack IN OUT --mode flag --report DIR does: fix mode's decisions, the input
    written unchanged (apply=False), the builder told the mode."""
    from jarfix import pipeline
    from jarfix.batch import files, runner

    options = runner.RunOptions("posetrack", pipeline.Settings(mode="fix"), apply=False, report=True)  # as cli.py
    [outcome] = runner.process_batch(files.plan_jobs(example_file, tmp_path / "out.json"), options)
    assert (tmp_path / "out.json").read_bytes() == example_file.read_bytes()
    reports = {}
    for mode in ("flag", "fix"):
        report = builder.ReportBuilder(mode=mode)
        report.add(*outcome.report_entry)
        reports[mode] = report.write(tmp_path / mode)
    flag, fix = reports["flag"], reports["fix"]
    assert flag["run"]["keypoints_changed"] == fix["run"]["keypoints_changed"] > 0  # what fix would change
    assert flag["mode"] == "flag" and flag["applied"] is False and flag["notes"][0] == builder.FLAG_NOTE
    assert fix["mode"] == "fix" and fix["applied"] is True and builder.FLAG_NOTE not in fix["notes"]
    assert json.loads((tmp_path / "flag" / "summary.json").read_text())["applied"] is False
    assert set(pd.read_csv(tmp_path / "flag" / "tracks.csv")["status"]) == {"flagged"}
    assert set(pd.read_csv(tmp_path / "fix" / "tracks.csv")["status"]) == {"refined"}
    assert flag["run"]["tracks_unchanged"] == 0 and flag["run"]["unchanged_why"] == {}  # flagged is not left alone
    page = (tmp_path / "flag" / "report.html").read_text()
    assert page.count(builder.FLAG_NOTE) == 1 and "class='banner'" in page
    assert builder.FLAG_NOTE not in (tmp_path / "fix" / "report.html").read_text()
    with pytest.raises(ValueError, match="unknown report mode"):
        builder.ReportBuilder(mode="flagged")


def _drawn(ax) -> bool:
    """Whether the panel shows anything but axes: a marker at a finite point, a line between two
    consecutive finite points, or a text."""
    for line in ax.get_lines():
        if line.get_transform() != ax.transData:
            continue  # the zero line (axhline, in axes coordinates along x) is not data
        finite = np.isfinite(np.asarray(line.get_ydata(), float))
        if line.get_marker() not in (None, "", "None", " ") and finite.any():
            return True
        if line.get_linestyle() not in ("None", "", " ") and (finite[1:] & finite[:-1]).any():
            return True
    return bool(ax.texts)


def test_velocity_panels_are_never_empty():
    """A plotted keypoint with one velocity sample (annotated in two poses, as track 1's right ankle of
    000001_bonn_train.json) gets a marker; one with none says so; the others draw their lines."""
    from jarfix.report import plots

    frames = np.array([0, 1, 2, 3, 4, 8, 9])
    before = np.stack([np.arange(7.0) * 3, np.arange(7.0)], -1)[:, None, :].repeat(3, 1)
    after = before + 0.5
    mask = np.ones((7, 3), bool)
    mask[:5, 1] = False  # keypoint 1: annotated in frames 8 and 9 only: one velocity sample
    mask[[0, 2, 4, 6], 2] = False  # keypoint 2: never in two consecutive poses: no velocity
    fig = plots.track_figure(frames, before, after, mask, mask, ["a", "b", "c"], "t")
    axes = np.array(fig.axes).reshape(3, 4)
    assert all(_drawn(ax) for ax in axes.ravel())
    assert not axes[0, 2].texts and not axes[1, 2].texts and "no velocity" in axes[2, 2].texts[0].get_text()
    lone = [line for line in axes[1, 2].get_lines() if line.get_marker() == "o"]
    assert [len(line.get_xdata()) for line in lone] == [1, 1] and lone[0].get_xdata()[0] == 9


def test_a_results_lists_report_names_each_changed_frames_image_from_its_ground_truth(tmp_path, capsys):
    from jarfix.cli import main

    gt = coco_video_doc(num_frames=30)
    results = [
        {"image_id": a["image_id"], "category_id": 1, "keypoints": list(a["keypoints"]), "score": 0.9}
        for a in gt["annotations"]
    ]
    results[12]["keypoints"][15] += 60.0  # one wrong keypoint
    _write(tmp_path / "gt.json", gt)
    _write(tmp_path / "res.json", results)
    code = main(
        [
            "coco",
            str(tmp_path / "res.json"),
            str(tmp_path / "out.json"),
            "--images",
            str(tmp_path / "gt.json"),
            "--report",
            str(tmp_path / "rep"),
            "--quiet",
        ]
    )
    assert code == 0
    changes = pd.read_csv(tmp_path / "rep" / "changes.csv")
    names = {img["id"]: img["file_name"] for img in gt["images"]}
    assert len(changes) and changes["image"].notna().all()
    assert set(changes["image"]) <= set(names.values())


def test_results_lists_in_another_order_are_paired_by_the_nearest_pose(tmp_path, capsys):
    from jarfix.cli import main

    gt = coco_video_doc(num_frames=12)
    results = []
    for a in gt["annotations"]:  # two people in every frame, told apart by their scores
        for score, shift in ((0.9, 0.0), (0.8, 150.0)):
            kp = [v + shift if i % 3 == 0 else v for i, v in enumerate(a["keypoints"])]
            results.append({"image_id": a["image_id"], "category_id": 1, "keypoints": kp, "score": score})
    _write(tmp_path / "gt.json", gt)
    _write(tmp_path / "before.json", results)
    swapped = list(results)
    swapped[4], swapped[5] = swapped[5], swapped[4]  # the two people of one frame
    _write(tmp_path / "after.json", swapped)
    args = [
        "report",
        str(tmp_path / "before.json"),
        str(tmp_path / "after.json"),
        "--images",
        str(tmp_path / "gt.json"),
        "--out",
        str(tmp_path / "rep"),
        "--quiet",
    ]
    # in another order: paired by image and the nearest pose, so the two people of the frame are not crossed
    assert main(args[:-1]) == 0
    out = capsys.readouterr().out
    assert "paired by image (file name) and person, nearest pose (24)" in out and "0 keypoint(s) changed" in out
    _write(tmp_path / "after.json", results)
    assert main(args) == 0


def test_comparing_a_file_that_is_no_annotation_file_says_whether_the_two_differ(tmp_path, capsys):
    from jarfix.cli import main

    for side, name in (("a", "x"), ("b", "y")):
        (tmp_path / side).mkdir()
        (tmp_path / side / "meta.json").write_text(json.dumps({"name": name}))
        (tmp_path / side / "same.json").write_text(json.dumps({"name": "z"}))
    assert main(["report", str(tmp_path / "a"), str(tmp_path / "b"), "--out", str(tmp_path / "rep"), "--quiet"]) == 0
    text = (tmp_path / "rep" / "summary.json").read_text()
    assert "differs in" in text and "not compared" in text and "copied unchanged" in text  # same.json: the same
