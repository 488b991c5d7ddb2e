"""jarfix apply checks what it is given: every setting a decisions file records (type and range, the command
line's limits where it has an option), --min-confidence, and which input the decisions were made for (one
file by its SHA-256 whatever its name; a folder by its files' relative names and SHA-256)."""

import dataclasses
import json
import shutil

import pytest
from conftest import ROOT

from jarfix import cli
from jarfix.cli import main
from jarfix.review import decisions, review
from jarfix.settings import MAX_WINDOW, MIN_FPS, Settings

EXAMPLE = ROOT / "examples" / "walk_posetrack18.json"


def run(argv, capsys):
    code = main([str(a) for a in argv])
    out, err = capsys.readouterr()
    return code, out, err


def one_error_line(err: str) -> str:
    lines = [line for line in err.splitlines() if line.startswith("jarfix: error:")]
    assert len(lines) == 1 and "Traceback" not in err, err
    return lines[0]


@pytest.fixture(scope="module")
def reviewed(tmp_path_factory):
    """The example's decisions.json, as jarfix review writes it."""
    out = tmp_path_factory.mktemp("review")
    assert main(["review", str(EXAMPLE), str(out), "--quiet"]) == 0
    return json.loads((out / "decisions.json").read_text())


BAD_VALUES = [  # (where, setting, value, what the one line must say)
    ("settings", "min_poses", "4", "settings.min_poses: must be an integer"),
    ("settings", "min_poses", 4.5, "settings.min_poses: must be an integer"),
    ("settings", "min_poses", -1, "settings.min_poses: -1 must be at least 0"),
    ("settings", "fps", "x", "settings.fps: must be a number"),
    ("settings", "fps", -1, "settings.fps: -1 must be at least 0.01"),
    ("settings", "fps", 0, "settings.fps: 0 must be at least 0.01"),
    ("settings", "fps", 1e999, "settings.fps: 'inf' is not a finite number"),  # JSON 1e999 reads as inf
    ("settings", "window", 99999999999999999999, "settings.window: 99999999999999999999 must be at most"),
    ("settings", "window", 1, "settings.window: 1 must be at least 2"),
    ("settings", "window", True, "settings.window: must be an integer or null, got true"),
    ("settings", "stride", 0, "settings.stride: 0 must be at least 1"),
    ("settings", "temporal_window", 0, "settings.temporal_window: 0 must be at least 1"),
    ("settings", "skeleton_gap", -2, "settings.skeleton_gap: -2 must be at least 0"),
    ("settings", "angle_kind", "bogus", "settings.angle_kind: must be 'absolute' or 'relative'"),
    ("settings", "root", [1], "settings.root: must be null, a keypoint name or a keypoint index"),
    ("settings", "root", "bogus", "settings.root: no keypoint named 'bogus'"),
    ("settings", "root", 99, "settings.root: root index 99 out of range"),
    ("settings", "final_smoothing", "x", "settings.final_smoothing: must be a number or null"),
    ("settings", "final_smoothing", 1e300, "settings.final_smoothing: 1e+300 must be at most 1.0 (or 0: off)"),
    ("settings", "final_smoothing", 1e-30, "settings.final_smoothing: 1e-30 must be at least 1e-05 (or 0: off)"),
    ("settings", "confidence_floor", 2, "settings.confidence_floor: 2 must be at most 1.0"),
    ("settings", "prediction_weight", -0.5, "settings.prediction_weight: -0.5 must be at least 0"),
    ("settings", "refiner_weights", "../../x", "settings.refiner_weights: must name a refiner shipped"),
    ("settings", "refiner_weights", "nope", "settings.refiner_weights: must name a refiner shipped"),
    ("settings", "method", "savgol", "settings.method: must be 'jar'"),
    ("settings", "mode", "smooth", "settings.mode: must be 'fix'"),
    ("settings", "profile", "bogus", "settings.profile: must be"),
    ("settings", "device", "cuda", "settings.device: 'device' is not recorded"),
    ("settings", "outlier_threshold", None, "settings.outlier_threshold: must be a number, got null"),
    ("settings", "accept_ratio", -0.1, "settings.accept_ratio: -0.1 must be at least 0"),
    ("explicit", "outlier_threshold", "x", "explicit.outlier_threshold: must be a number"),
    ("explicit", "fps", 0, "explicit.fps: 0 must be at least 0.01"),
    ("explicit", "window", 99999999999999999999, "explicit.window: 99999999999999999999 must be at most"),
    ("explicit", "root", "bogus", "explicit.root: no keypoint named 'bogus'"),
    ("explicit", "profile", "detector", "explicit.profile: cannot be given on top of the profile"),
    ("explicit", "method", "savgol", "explicit.method: cannot be given on top of the profile"),
    ("explicit", "refiner", 1, "explicit.refiner: 'refiner' is not recorded"),
    ("explicit", "device", "cuda", "explicit.device: 'device' is not recorded"),
    ("explicit", "magic", 1, "explicit: unknown setting 'magic'"),
]


@pytest.mark.parametrize(
    "where, name, value, expected", BAD_VALUES, ids=[f"{w}.{n}={v!r}"[:60] for w, n, v, _ in BAD_VALUES]
)
def test_a_bad_setting_gets_one_line_naming_the_file_and_the_path(
    tmp_path, capsys, reviewed, where, name, value, expected
):
    doc = json.loads(json.dumps(reviewed))
    doc[where][name] = value
    (tmp_path / "d.json").write_text(json.dumps(doc).replace("Infinity", "1e999"))  # JSON has no Infinity
    code, _, err = run(["apply", EXAMPLE, tmp_path / "d.json", tmp_path / "out.json", "--accept-all"], capsys)
    line = one_error_line(err)
    assert code == 2 and f"d.json: {expected}" in line, line
    assert not (tmp_path / "out.json").exists()


def test_every_recorded_setting_is_checked():
    recorded = {f.name for f in dataclasses.fields(Settings)} - set(decisions.NOT_RECORDED)
    assert set(decisions.SETTING_CHECKS) == recorded


def _cli_accepts(option: str, text: str) -> bool:
    try:
        cli.build_parser().parse_args(["review", "in.json", "out", f"--{option.replace('_', '-')}={text}"])
    except SystemExit:
        return False
    return True


def _decisions_accept(name: str, value) -> bool:
    try:
        decisions.check_setting(name, value, "d.json", "settings")
    except Exception as e:  # noqa: BLE001 (anything else than InputError is a failure of the test)
        assert type(e).__name__ == "InputError", e
        return False
    return True


@pytest.mark.parametrize("option", ["fps", "window", "stride", *cli.FIX_OPTIONS])
def test_the_decisions_file_has_the_command_lines_limits(option, capsys):
    """Where a setting has an option, a recorded value is refused exactly where the option refuses it
    (up to 2^53 for the counts of frames, beyond which the option's values do not work either)."""
    for text in ("-1", "-0.5", "0", "0.5", "1", "1.5", "2", "3", "1000000000", "1e308"):
        value = json.loads(text)
        assert _cli_accepts(option, text) == _decisions_accept(option, value), (option, text)
    capsys.readouterr()


def test_valid_extremes_review_and_apply(tmp_path, capsys):
    """Values at the edges of what is allowed work: review writes them, apply takes them (no traceback)."""
    settings = Settings(
        window=MAX_WINDOW,
        stride=MAX_WINDOW,
        temporal_window=1,
        skeleton_gap=0,
        min_poses=0,
        fps=MIN_FPS,
        adaptive=1e300,
        angle_kind="relative",
        root="torso",
    )
    explicit = {"final_smoothing": 1e-5, "prediction_weight": 1000.0, "confidence_floor": 1.0, "temporal_window": 2}
    for i, (s, e) in enumerate(((settings, {}), (Settings(), explicit), (Settings(root=0), {"final_smoothing": 1.0}))):
        review(EXAMPLE, tmp_path / f"r{i}", "posetrack", s, explicit=e)
        code, _, err = run(
            [
                "apply",
                EXAMPLE,
                tmp_path / f"r{i}" / "decisions.json",
                tmp_path / f"o{i}.json",
                "--accept-all",
                "--quiet",
            ],
            capsys,
        )
        assert code == 0 and not err, err


@pytest.mark.parametrize("value", ["nan", "inf", "-inf", "-1", "7", "1.5", "-0.01", "1.0001"])
def test_min_confidence_outside_0_to_1_is_refused(tmp_path, capsys, reviewed, value):
    decisions.write(reviewed, tmp_path / "d.json")
    code, _, err = run(
        ["apply", EXAMPLE, tmp_path / "d.json", tmp_path / "out.json", f"--min-confidence={value}"], capsys
    )
    assert code == 2 and f"--min-confidence {value}: give a number from 0 to 1" in one_error_line(err)
    assert not (tmp_path / "out.json").exists()


@pytest.mark.parametrize("value", ["0", "1", "0.9"])
def test_min_confidence_from_0_to_1_is_taken(tmp_path, capsys, reviewed, value):
    decisions.write(reviewed, tmp_path / "d.json")
    code, out, err = run(
        ["apply", EXAMPLE, tmp_path / "d.json", tmp_path / "out.json", f"--min-confidence={value}"], capsys
    )
    want = sum(p["confidence"] >= float(value) for p in reviewed["proposals"])
    assert code == 0 and f"{want} of 8 proposal(s) applied" in out, err


def test_a_renamed_copy_of_the_reviewed_file_is_the_same_input(tmp_path, capsys, reviewed):
    decisions.write(reviewed, tmp_path / "d.json")
    copy = tmp_path / "walk.json"
    shutil.copy(EXAMPLE, copy)
    assert run(["posetrack", EXAMPLE, tmp_path / "fix.json", "--quiet"], capsys)[0] == 0
    code, out, err = run(["apply", copy, tmp_path / "d.json", tmp_path / "out.json", "--accept-all"], capsys)
    applied = sum(p["applied"] for p in reviewed["proposals"])  # what fix mode applies; the rest are suggestions
    assert code == 0 and f"{applied} of 8 proposal(s) applied" in out, err
    assert (tmp_path / "out.json").read_bytes() == (tmp_path / "fix.json").read_bytes()
    # the same name, other bytes: refused, saying which file and both hashes
    (tmp_path / "walk_posetrack18.json").write_bytes(EXAMPLE.read_bytes() + b" ")
    code, _, err = run(["apply", tmp_path / "walk_posetrack18.json", tmp_path / "d.json", tmp_path / "o2.json"], capsys)
    line = one_error_line(err)
    assert code == 2 and "made for another input" in line and "walk_posetrack18.json has sha256" in line, line
    assert "made for walk_posetrack18.json with sha256" in line and not (tmp_path / "o2.json").exists()


def test_file_and_folder_decisions_are_not_mixed_up(tmp_path, capsys):
    src = tmp_path / "in"
    (src / "b").mkdir(parents=True)
    shutil.copy(EXAMPLE, src / "a.json")
    shutil.copy(EXAMPLE, src / "b" / "c.json")
    assert run(["review", src, tmp_path / "rf", "--quiet"], capsys)[0] == 0
    assert run(["review", EXAMPLE, tmp_path / "r1", "--quiet"], capsys)[0] == 0
    folder_dec, file_dec = tmp_path / "rf" / "decisions.json", tmp_path / "r1" / "decisions.json"
    # one file against a folder's decisions: refused, though its bytes are those of the folder's files
    code, _, err = run(["apply", src / "a.json", folder_dec, tmp_path / "o.json"], capsys)
    line = one_error_line(err)
    assert code == 2 and "made for a folder of 2 files (in), not for one file (this file is its a.json" in line, line
    # a folder against one file's decisions
    code, _, err = run(["apply", src, file_dec, tmp_path / "o"], capsys)
    line = one_error_line(err)
    assert code == 2 and "made for one file (walk_posetrack18.json), not for a folder" in line, line
    # a folder keeps matching by relative names: a file renamed is one missing and one not covered
    (src / "b" / "c.json").rename(src / "b" / "d.json")
    code, _, err = run(["apply", src, folder_dec, tmp_path / "o"], capsys)
    line = one_error_line(err)
    assert code == 2 and "1 of its 2 file(s) are not in the input (first b/c.json)" in line, line
    assert "the input has 1 file(s) it does not cover (first b/d.json)" in line, line
    (src / "b" / "d.json").rename(src / "b" / "c.json")
    (src / "a.json").write_bytes(EXAMPLE.read_bytes() + b"\n")
    (src / "b" / "c.json").write_bytes(EXAMPLE.read_bytes() + b"\n")
    code, _, err = run(["apply", src, folder_dec, tmp_path / "o"], capsys)
    line = one_error_line(err)
    assert code == 2 and "a.json has sha256" in line and "(2 of its 2 files differ)" in line, line
    assert not (tmp_path / "o").exists() and not (tmp_path / "o.json").exists()
