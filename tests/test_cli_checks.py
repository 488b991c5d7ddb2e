"""The command catches the usual mistakes: the subcommand against the file, a file named alone that is no
annotation file, a missing --images-root; --no-smooth; a results list reviewed; two labellings compared;
--help on one screen; --version."""

import json
from pathlib import Path

import numpy as np
import pytest
from conftest import ROOT, coco_video_doc, results_list, run_cli

import jarfix
from jarfix.cli import build_parser


def _write(path: Path, doc) -> Path:
    path.parent.mkdir(parents=True, exist_ok=True)
    path.write_text(json.dumps(doc))
    return path


def _one_error(stderr: str, name) -> str:
    lines = [line for line in stderr.splitlines() if line.startswith("jarfix: error:")]
    assert len(lines) == 1 and str(name) in lines[0], stderr
    return lines[0]


def test_the_subcommand_must_match_the_file(tmp_path, capsys, example_file):
    coco_file = _write(tmp_path / "penn.json", coco_video_doc(num_frames=12))
    code, _, err = run_cli(["coco", example_file, tmp_path / "o1.json", "--jobs", "1"], capsys)
    assert code == 2 and "a PoseTrack file, not a COCO-style file: use jarfix posetrack" in _one_error(
        err, example_file
    )
    code, _, err = run_cli(["posetrack", coco_file, tmp_path / "o2.json", "--jobs", "1"], capsys)
    assert code == 2 and "a COCO-style file, not a PoseTrack file: use jarfix coco" in _one_error(err, coco_file)
    assert not (tmp_path / "o1.json").exists() and not (tmp_path / "o2.json").exists()
    # a folder: the file of the other format fails, the others are done
    folder = tmp_path / "mixed"
    (folder / "video.json").parent.mkdir()
    (folder / "video.json").write_bytes(example_file.read_bytes())
    (folder / "penn.json").write_bytes(coco_file.read_bytes())
    code, out, err = run_cli(["posetrack", folder, tmp_path / "out", "--jobs", "1"], capsys)
    assert code == 2 and (tmp_path / "out" / "video.json").is_file() and not (tmp_path / "out" / "penn.json").exists()
    assert "penn.json: a COCO-style file" in err
    # a file the format cannot be told from is read as the command says, and its errors are its own
    bad = _write(tmp_path / "bad.json", {"images": [], "annotations": 3})
    code, _, err = run_cli(["coco", bad, tmp_path / "o3.json"], capsys)
    assert code == 2 and "annotations: 'annotations' must be a list, got int" in _one_error(err, bad)


@pytest.mark.parametrize("text", ["[1, 2, 3]\n", '{"foo": 1}\n'])
def test_a_named_file_that_is_no_annotation_file_is_refused(tmp_path, capsys, text):
    src = tmp_path / "x.json"
    src.write_text(text)
    code, _, err = run_cli(["posetrack", src, tmp_path / "o.json", "--jobs", "1"], capsys)
    assert code == 2 and "not an annotation file" in _one_error(err, src)
    assert not (tmp_path / "o.json").exists()
    # in a folder it is copied, as before
    (tmp_path / "f").mkdir()
    (tmp_path / "f" / "x.json").write_text(text)
    code, out, _ = run_cli(["posetrack", tmp_path / "f", tmp_path / "fo", "--jobs", "1"], capsys)
    assert code == 0 and (tmp_path / "fo" / "x.json").read_text() == text and "copied unchanged" in out


def test_a_missing_images_root_is_an_error(tmp_path, capsys, example_file):
    missing = tmp_path / "nowhere"
    for args in (
        ["posetrack", example_file, tmp_path / "o.json", "--report", tmp_path / "r"],
        ["review", example_file, tmp_path / "rv"],
        ["report", example_file, example_file, "--out", tmp_path / "rp"],
    ):
        code, _, err = run_cli(args + ["--images-root", missing], capsys)
        assert code == 2 and "--images-root: no such folder" in _one_error(err, missing), args
    assert not any(p.exists() for p in (tmp_path / "o.json", tmp_path / "r", tmp_path / "rv", tmp_path / "rp"))


def test_no_smooth_is_smooth_cap_0_and_the_summary_splits_the_changes(tmp_path, capsys, example_file):
    code, out, _ = run_cli(["posetrack", example_file, tmp_path / "a.json", "--no-smooth", "--jobs", "1"], capsys)
    assert code == 0 and "of them: 13 corrected (outliers, swaps), 0 smoothed (--no-smooth: none)" in out
    assert run_cli(["posetrack", example_file, tmp_path / "b.json", "--smooth-cap", "0", "--jobs", "1"], capsys)[0] == 0
    assert (tmp_path / "a.json").read_bytes() == (tmp_path / "b.json").read_bytes()
    code, out, _ = run_cli(["posetrack", example_file, tmp_path / "c.json", "--jobs", "1"], capsys)
    counts = out.splitlines()[0].split(", ")[3].split()[0]
    corrected, smoothed = (int(w) for w in out.splitlines()[1].split() if w.isdigit())
    assert corrected == 13 and smoothed > 0 and corrected + smoothed == int(counts)
    code, _, err = run_cli(
        ["posetrack", example_file, tmp_path / "d.json", "--no-smooth", "--smooth-cap", "0.01"], capsys
    )
    assert code == 2 and "--no-smooth is --smooth-cap 0" in err


def test_no_smooth_under_the_detector_profile_moves_only_corrections(tmp_path, capsys):
    doc = coco_video_doc(num_frames=40)
    src = _write(tmp_path / "r.json", results_list(doc, np.random.default_rng(1)))
    gt = _write(tmp_path / "gt.json", {k: doc[k] for k in ("images", "videos", "categories")})
    code, out, _ = run_cli(["coco", src, tmp_path / "o.json", "--images", gt, "--no-smooth", "--jobs", "1"], capsys)
    assert code == 0 and "profile detector" in out and ", 0 smoothed" in out


@pytest.mark.parametrize("command", ["posetrack", "coco", "review"])
def test_help_fits_on_one_screen(command, monkeypatch):
    monkeypatch.setenv("COLUMNS", "80")
    text = build_parser()._subparsers._group_actions[0].choices[command].format_help()
    assert len(text.splitlines()) <= 40, text


def test_every_option_hidden_from_help_is_in_docs_options(monkeypatch):
    from jarfix.cli import fix_options_help

    docs = (ROOT / "docs" / "options.md").read_text()
    parser = build_parser()._subparsers._group_actions[0].choices["posetrack"]
    for action in parser._actions:
        for flag in action.option_strings:
            if flag.startswith("--") and flag != "--help":
                assert f"`{flag}" in docs, flag
    for row in fix_options_help().splitlines():
        assert row in docs, row


def test_version_is_the_package_version(capsys):
    with pytest.raises(SystemExit) as stop:
        build_parser().parse_args(["--version"])
    assert stop.value.code == 0 and capsys.readouterr().out == f"jarfix {jarfix.__version__}\n"
    pyproject = (ROOT / "pyproject.toml").read_text()
    assert 'dynamic = ["version"]' in pyproject and "\nversion =" not in pyproject.split("[tool.setuptools.dynamic]")[0]


def test_review_and_apply_take_a_results_list(tmp_path, capsys):
    doc = coco_video_doc(num_frames=40)
    results = results_list(doc, np.random.default_rng(3))
    results[20]["keypoints"][15:17] = [v + 60 for v in results[20]["keypoints"][15:17]]  # a wrong wrist
    src = _write(tmp_path / "r.json", results)
    gt = _write(tmp_path / "gt.json", {k: doc[k] for k in ("images", "videos", "categories")})
    code, out, err = run_cli(["review", src, tmp_path / "rv", "--images", gt, "--quiet"], capsys)
    assert code == 0, err
    decisions = json.loads((tmp_path / "rv" / "decisions.json").read_text())
    assert decisions["input"]["format"] == "coco" and decisions["input"]["images"]["path"] == str(gt)
    assert decisions["proposals"] and decisions["input"]["files"][0]["profile"] == "detector"
    code, _, err = run_cli(
        ["apply", src, tmp_path / "rv" / "decisions.json", tmp_path / "all.json", "--accept-all", "--quiet"], capsys
    )
    assert code == 0, err
    assert run_cli(["coco", src, tmp_path / "fix.json", "--images", gt, "--quiet", "--jobs", "1"], capsys)[0] == 0
    assert (tmp_path / "all.json").read_bytes() == (tmp_path / "fix.json").read_bytes()
    # without the ground truth it is refused, in one line
    code, _, err = run_cli(["review", src, tmp_path / "rv2", "--format", "coco"], capsys)
    assert code == 2 and "needs --images GT.json" in _one_error(err, src)
    # another ground truth than the one reviewed with is refused
    other = _write(tmp_path / "gt2.json", {**json.loads(gt.read_text()), "info": {}})
    code, _, err = run_cli(
        ["apply", src, tmp_path / "rv" / "decisions.json", tmp_path / "x.json", "--accept-all", "--images", other],
        capsys,
    )
    assert code == 2 and "made with another ground truth" in err and not (tmp_path / "x.json").exists()


def _relabelled(doc: dict) -> dict:
    """Another labelling of the document: other annotation and image ids, the people numbered the other way
    round, each keypoint a little elsewhere (0.5 px right), one annotation left out."""
    other = json.loads(json.dumps(doc))
    new_id = {img["id"]: img["id"] + 7 for img in other["images"]}
    for img in other["images"]:
        img["id"] = new_id[img["id"]]
    tracks = sorted({a["track_id"] for a in other["annotations"]})
    for a in other["annotations"]:
        a["id"] = f"x{a['id']}"
        a["image_id"] = new_id[a["image_id"]]
        a["track_id"] = tracks[::-1][tracks.index(a["track_id"])]
        a["keypoints"] = [
            v + 0.5 if n % 3 == 0 and a["keypoints"][n + 2] > 0 else v for n, v in enumerate(a["keypoints"])
        ]
    other["annotations"] = other["annotations"][1:]
    return other


def test_report_pairs_two_labellings_by_image_and_person(tmp_path, capsys, example_doc):
    before = _write(tmp_path / "a.json", example_doc)
    after = _write(tmp_path / "b.json", _relabelled(example_doc))
    code, out, err = run_cli(["report", before, after, "--out", tmp_path / "r"], capsys)
    assert code == 0, err
    line = next(line for line in out.splitlines() if "annotation ids differ" in line)
    assert "paired by image (file name) and person, matched tracks" in line and "0=1, 1=0" in line
    n = len(example_doc["annotations"])
    assert f"{n - 1} of {n} annotation(s) paired" in line and "0.5 px apart at the median" in line


def test_report_between_the_two_labellings_of_000001(tmp_path, capsys, shared_data):
    published = shared_data / "posetrack18_samples" / "000001_bonn_train.json"
    bonn = shared_data / "bonn_posetrack18" / "sparse" / "000001_bonn_train.json"
    code, out, err = run_cli(["report", published, bonn, "--out", tmp_path / "r"], capsys)
    assert code == 0, err
    line = next(line for line in out.splitlines() if "annotation ids differ" in line)
    median = float(line.split(" px apart at the median")[0].split()[-1])
    assert 7.0 <= median <= 9.5, line  # shared/data/README.md: "a median of about 8 px"
    # the figure the data's README gives, measured here directly: the same keypoints, paired by file name and the
    # nearest pose
    a, b = (json.loads(p.read_text()) for p in (published, bonn))
    names = [{img["id"]: img["file_name"] for img in d["images"]} for d in (a, b)]
    distances = []
    for x in a["annotations"]:
        kx = np.reshape(x["keypoints"], (-1, 3))
        same = [
            np.reshape(y["keypoints"], (-1, 3))
            for y in b["annotations"]
            if names[1][y["image_id"]] == names[0][x["image_id"]]
        ]
        best = []
        for ky in same:
            both = (kx[:, 2] > 0) & (ky[:, 2] > 0)
            if both.any():
                best.append(np.linalg.norm(kx[both, :2] - ky[both, :2], axis=1))
        if best:
            distances.append(min(best, key=np.mean))
    assert median == pytest.approx(np.median(np.concatenate(distances)), abs=0.05)
