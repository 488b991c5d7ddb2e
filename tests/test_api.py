"""The Python API (jarfix.api): its docstrings' examples, the README's Python section, and the same output
as the command."""

import doctest
import json
import re
import subprocess
import sys

import numpy as np
import pytest
from conftest import ROOT, coco_video_doc, run_cli

import jarfix
from jarfix import api
from jarfix.errors import InputError

EXAMPLE = ROOT / "examples" / "walk_posetrack18.json"


def test_the_docstring_examples_run(monkeypatch):
    from jarfix.adapters import formats

    monkeypatch.chdir(ROOT)
    for module in (api, formats):
        failed, attempted = doctest.testmod(module, optionflags=doctest.ELLIPSIS)
        assert attempted >= 4 and failed == 0, module


def test_the_readme_python_section_runs_and_writes_what_the_command_writes(tmp_path, capsys):
    blocks = re.findall(r"```python\n(.*?)```", (ROOT / "README.md").read_text(), re.S)
    assert blocks and 8 <= len(blocks[0].strip().splitlines()) <= 14
    (tmp_path / "examples").symlink_to(ROOT / "examples")
    done = subprocess.run([sys.executable, "-c", blocks[0]], cwd=tmp_path, capture_output=True, text=True)
    assert done.returncode == 0, done.stderr
    lines = done.stdout.splitlines()
    assert lines[-1] == "(46, 17, 2) 2" and re.fullmatch(r"\d+ left_wrist outlier \(.*\) \(.*\) 0\.\d+", lines[0])
    assert run_cli(["posetrack", EXAMPLE, tmp_path / "cli.json", "--no-smooth", "--jobs", "1"], capsys)[0] == 0
    assert (tmp_path / "fixed.json").read_bytes() == (tmp_path / "cli.json").read_bytes()


def test_fix_gives_the_commands_output_and_reviews_confidences(tmp_path, capsys):
    fixed = jarfix.fix(jarfix.read(EXAMPLE))
    assert fixed.profile == "annotations" and fixed.corrected == 12 and fixed.smoothed > 0
    assert len(fixed.changes) == fixed.corrected + fixed.smoothed
    jarfix.write(fixed, tmp_path / "api.json")
    assert run_cli(["posetrack", EXAMPLE, tmp_path / "cli.json", "--jobs", "1"], capsys)[0] == 0
    assert (tmp_path / "api.json").read_bytes() == (tmp_path / "cli.json").read_bytes()
    assert fixed.document == json.loads((tmp_path / "cli.json").read_text())
    assert run_cli(["review", EXAMPLE, tmp_path / "rv", "--quiet"], capsys)[0] == 0
    proposals = json.loads((tmp_path / "rv" / "decisions.json").read_text())["proposals"]
    applied = [p for p in proposals if p.get("applied", True)]  # the others are fix mode's suggestions
    reviewed = {(frame, name, p["kind"], p["confidence"]) for p in applied for frame, name, *_ in p["changes"]}
    ours = {(c.frame, c.keypoint, c.reason, c.confidence) for c in fixed.changes if c.reason != "smoothed"}
    assert ours == reviewed and len(reviewed) == 12
    assert all(c.confidence is None for c in fixed.changes if c.reason == "smoothed")


def test_read_detects_the_format_and_refuses_the_other(tmp_path):
    penn = tmp_path / "penn.json"
    penn.write_text(json.dumps(coco_video_doc(num_frames=12)))
    assert jarfix.read(penn).format == "coco" and jarfix.read(EXAMPLE).format == "posetrack"
    with pytest.raises(InputError, match="a COCO-style file, not a PoseTrack file"):
        jarfix.read(penn, "posetrack")
    with pytest.raises(InputError, match="a PoseTrack file, not a COCO-style file"):
        jarfix.read(EXAMPLE, "coco")
    other = tmp_path / "meta.json"
    other.write_text('{"name": "x"}')
    assert jarfix.read(other).tracks == []
    with pytest.raises(InputError, match="not an annotation file"):
        jarfix.read(other, annotations_only=True)


def test_refine_arrays_puts_back_a_wrong_keypoint(tmp_path):
    track = jarfix.read(EXAMPLE).tracks[1]
    xy = np.where(track.mask[..., None], track.xy, np.nan)
    wrist = track.layout.index("right_wrist")
    row = int(np.flatnonzero(track.mask[:, wrist])[len(track) // 2])
    truth = jarfix.refine_arrays(xy, layout="posetrack18", frames=track.frames, smooth=False)
    wrong = xy.copy()
    wrong[row, wrist] += 0.4 * np.max(np.nanmax(xy[row], axis=0) - np.nanmin(xy[row], axis=0))  # 40 % of the size
    out = jarfix.refine_arrays(wrong, layout="posetrack18", frames=track.frames, smooth=False)
    assert out.reason[row, wrist] == "outlier" and out.profile == "annotations"
    assert np.linalg.norm(out.keypoints[row, wrist] - xy[row, wrist]) < 0.1 * np.linalg.norm(
        wrong[row, wrist] - xy[row, wrist]
    )
    assert np.isnan(out.keypoints[~track.mask]).all()  # missing keypoints stay missing
    assert (out.moved.sum() - truth.moved.sum()) >= 1
    conf = np.where(track.mask, 0.9, 0.0)
    assert jarfix.refine_arrays(wrong, confidence=conf, layout="posetrack18", frames=track.frames).profile == "detector"
    for bad, message in ((xy[..., 0], "must be"), (xy[:, :13], "the layout 17")):
        with pytest.raises(InputError, match=message):
            jarfix.refine_arrays(bad, layout="posetrack18")
    with pytest.raises(InputError, match="unknown layout"):
        jarfix.refine_arrays(xy, layout="coco18")
