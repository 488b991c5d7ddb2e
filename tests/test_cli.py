import copy
import json
import os
import subprocess
import sys
import tarfile
import zipfile

import pytest
from conftest import coco_video_doc, make_example

from jarfix.cli import main


def run(args, capsys):
    code = main([str(a) for a in args])
    out = capsys.readouterr()
    return code, out.out, out.err


def _mutations():
    base = coco_video_doc(num_frames=8)

    def m(fn):
        d = copy.deepcopy(base)
        fn(d)
        return d

    def set_kp(d, value):
        d["annotations"][2]["keypoints"][4] = value

    return {
        "empty": ("", "empty"),
        "malformed": ('{"images": [', "invalid JSON at line 1"),
        "top_level_list": ('[1, {"image_id": 1}]', "[0]: a results list must hold objects"),
        "results_without_images": ('[{"image_id": 1, "keypoints": [1, 2, 2]}]', "needs --images GT.json"),
        "top_level_string": ('"x"', "top level must be an object"),
        "no_images": (m(lambda d: d.pop("images")), "missing 'images'"),
        "no_annotations": (m(lambda d: d.pop("annotations")), "missing 'annotations'"),
        "no_keypoint_names": (m(lambda d: d["categories"][0].pop("keypoints")), "no category declares 'keypoints'"),
        "no_keypoints": (m(lambda d: d["annotations"][2].pop("keypoints")), "annotations[2]: missing 'keypoints'"),
        "short_keypoints": (
            m(lambda d: d["annotations"][2]["keypoints"].pop()),
            "annotations[2].keypoints: expected 39 numbers",
        ),
        "string_keypoint": (m(lambda d: set_kp(d, "12")), "annotations[2].keypoints: value 4 is '12'"),
        "null_keypoint": (m(lambda d: set_kp(d, None)), "annotations[2].keypoints: value 4 is None"),
        "nan": (json.dumps(base).replace("100.5", "NaN"), "NaN is not a valid JSON number"),
        "infinity": (json.dumps(base).replace("100.5", "-Infinity"), "-Infinity is not a valid JSON number"),
        "missing_image": (
            m(lambda d: d["annotations"][3].update(image_id=999)),
            "annotations[3].image_id: image_id 999 is not in 'images'",
        ),
        "duplicate_image_id": (m(lambda d: d["images"][4].update(id=1)), "images[4].id: duplicate id 1"),
        "duplicate_annotation_id": (m(lambda d: d["annotations"][5].update(id=1)), "annotations[5].id: duplicate id 1"),
        "same_track_twice_in_frame": (
            m(lambda d: d["annotations"][5].update(image_id=d["annotations"][4]["image_id"])),
            "two annotations in one frame",
        ),
    }


MUTATIONS = _mutations()


@pytest.mark.parametrize("name", sorted(MUTATIONS))
def test_bad_input_exits_2_with_one_line(tmp_path, capsys, name):
    content, expected = MUTATIONS[name]
    text = content if isinstance(content, str) else json.dumps(content)
    src = tmp_path / "bad.json"
    src.write_text(text)
    out = tmp_path / "out.json"
    code, stdout, stderr = run(["coco", src, out], capsys)
    assert code == 2
    lines = [line for line in stderr.splitlines() if line.startswith("jarfix: error:")]
    assert len(lines) == 1, stderr
    assert str(src) in lines[0] and expected in lines[0], lines[0]
    assert "Traceback" not in stderr
    assert not out.exists() and list(tmp_path.iterdir()) == [src]  # nothing written, no temp file left
    assert src.read_text() == text  # input never modified


def test_folder_mode_mirrors_and_continues_past_bad_files(tmp_path, capsys, example_doc):
    src = tmp_path / "in"
    (src / "a" / "b").mkdir(parents=True)
    (src / "a" / "b" / "good.json").write_text(json.dumps(example_doc))
    (src / "top.json").write_text(json.dumps(example_doc, indent=4))
    (src / "a" / "broken.json").write_text("{")
    (src / "notes.txt").write_text("not json")
    out = tmp_path / "out"
    code, stdout, stderr = run(["posetrack", src, out, "--method", "none"], capsys)
    assert code == 2
    assert json.loads((out / "a" / "b" / "good.json").read_text()) == example_doc
    assert (out / "top.json").read_text() == json.dumps(example_doc, indent=4)
    assert not (out / "a" / "broken.json").exists() and not (out / "notes.txt").exists()
    assert "1 file(s) failed" in stderr and "broken.json" in stderr
    assert "2 file(s)" in stdout


def test_output_equal_to_input_is_refused(tmp_path, capsys, example_file):
    before = example_file.read_text()
    code, _, stderr = run(["posetrack", example_file, example_file], capsys)
    assert code == 2 and "--in-place" in stderr
    code, _, _ = run(["posetrack", example_file, example_file, "--in-place", "--method", "none"], capsys)
    assert code == 0 and example_file.read_text() == before


def test_unknown_method_is_a_usage_error(tmp_path, capsys, example_file):
    with pytest.raises(SystemExit) as e:
        main(["posetrack", str(example_file), str(tmp_path / "o.json"), "--method", "magic"])
    assert e.value.code == 2


@pytest.mark.parametrize("suffix", [".zip", ".tar.gz"])
def test_archives_roundtrip_with_all_members(tmp_path, capsys, example_doc, suffix):
    src = tmp_path / f"in{suffix}"
    payload = {
        "v/one.json": json.dumps(example_doc),
        "v/two.json": json.dumps(example_doc, indent=1),
        "README.txt": "kept",
    }
    if suffix == ".zip":
        with zipfile.ZipFile(src, "w") as z:
            for name, text in payload.items():
                z.writestr(name, text)
    else:
        stage = tmp_path / "stage"
        for name, text in payload.items():
            (stage / name).parent.mkdir(parents=True, exist_ok=True)
            (stage / name).write_text(text)
        with tarfile.open(src, "w:gz") as t:
            for name in payload:
                t.add(stage / name, name)
    out = tmp_path / f"out{suffix}"
    code, stdout, _ = run(["posetrack", src, out, "--method", "none"], capsys)
    assert code == 0, stdout
    if suffix == ".zip":
        with zipfile.ZipFile(out) as z:
            got = {n: z.read(n).decode() for n in z.namelist()}
    else:
        with tarfile.open(out) as t:
            got = {m.name: t.extractfile(m).read().decode() for m in t.getmembers() if m.isfile()}
    assert set(got) == set(payload)
    for name, text in payload.items():
        assert (json.loads(got[name]) == json.loads(text)) if name.endswith(".json") else got[name] == text


def test_console_script_has_no_traceback_on_bad_input(tmp_path):
    src = tmp_path / "x.json"
    src.write_text("{nope")
    r = subprocess.run(
        [sys.executable, "-m", "jarfix.cli", "coco", str(src), str(tmp_path / "o.json")], capture_output=True, text=True
    )
    assert r.returncode == 2
    assert r.stderr.strip().splitlines() == [
        f"jarfix: error: {src}: invalid JSON at line 1 column 2: Expecting property name enclosed in double quotes",
        "1 file(s) failed:",
        f"  {src}: invalid JSON at line 1 column 2: Expecting property name enclosed in double quotes",
    ]


def test_cli_roundtrip_on_shared_data(shared_data, tmp_path, capsys):
    for fmt, src in (("posetrack", shared_data / "bonn_posetrack18"), ("coco", shared_data / "pose2sim_multi" / "gt")):
        out = tmp_path / fmt
        code, _, _ = run([fmt, src, out, "--method", "none", "--quiet"], capsys)
        assert code == 0
        for f in src.rglob("*.json"):
            assert json.loads((out / f.relative_to(src)).read_text()) == json.loads(f.read_text())


def test_flag_mode_writes_the_input_and_reports_what_fix_would_change(tmp_path, capsys, example_file):
    out, rep = tmp_path / "out.json", tmp_path / "report"
    code, stdout, _ = run(["posetrack", example_file, out, "--mode", "flag", "--report", rep], capsys)
    assert code == 0 and "flagged (nothing changed in the output)" in stdout
    assert out.read_bytes() == example_file.read_bytes()
    whole = json.loads((rep / "summary.json").read_text())
    assert whole["mode"] == "flag" and whole["applied"] is False
    assert "flagged" in (rep / "tracks.csv").read_text()
    summary = whole["run"]
    fixed, fix_rep = tmp_path / "fixed.json", tmp_path / "fix_report"
    run(["posetrack", example_file, fixed, "--report", fix_rep], capsys)
    assert (
        summary["keypoints_changed"]
        == json.loads((fix_rep / "summary.json").read_text())["run"]["keypoints_changed"]
        > 0
    )
    assert summary["outliers_fixed"] > 0


def test_worker_processes_write_what_one_process_writes(tmp_path, capsys):
    src = tmp_path / "in"
    src.mkdir()
    for seed in range(5):
        (src / f"video{seed}.json").write_text(json.dumps(make_example.make_document(seed=seed)))
    (src / "broken.json").write_text("{")
    outputs = {}
    for jobs in (1, 2):
        out, rep = tmp_path / f"out{jobs}", tmp_path / f"report{jobs}"
        code, stdout, stderr = run(["posetrack", src, out, "--jobs", jobs, "--report", rep], capsys)
        assert code == 2 and "broken.json" in stderr and "Traceback" not in stderr
        notes = json.loads((rep / "summary.json").read_text())["notes"]
        assert any("1 file(s) failed and are not in this report" in n and "broken.json" in n for n in notes), notes
        outputs[jobs] = (
            {p.name: p.read_text() for p in out.iterdir()},
            stdout.replace(str(rep), "REPORT"),
            (rep / "changes.csv").read_text(),
            json.loads((rep / "summary.json").read_text())["run"],
        )
    assert sorted(outputs[1][0]) == [f"video{seed}.json" for seed in range(5)]
    assert outputs[1] == outputs[2]
    assert outputs[1][3]["keypoints_changed"] > 0


def test_help_is_plain_text_with_examples_and_there_is_a_version(capsys):
    import pytest

    with pytest.raises(SystemExit) as e:
        main(["--help"])
    assert e.value.code == 0
    out = capsys.readouterr().out
    assert "``" not in out and "examples:" in out and "jarfix posetrack" in out
    with pytest.raises(SystemExit):
        main(["--version"])
    assert capsys.readouterr().out.startswith("jarfix ")


_BLAS_THREADS = """
import sys
import jarfix
assert "numpy" not in sys.modules, "import jarfix loaded numpy"
import jarfix.cli
from threadpoolctl import threadpool_info
print(sorted({i["num_threads"] for i in threadpool_info() if i["internal_api"] == "openblas"}))
print(jarfix.Track.__name__)
"""


@pytest.mark.parametrize("preset", [None, "2"])
def test_the_command_loads_openblas_with_one_thread_unless_the_user_says(preset):
    # OpenBLAS's threads spin on the other cores as they start (docs/speed.md), and the command only
    # multiplies small matrices under a one-thread limit anyway
    env = {k: v for k, v in os.environ.items() if k not in ("OPENBLAS_NUM_THREADS", "OMP_NUM_THREADS")}
    if preset is not None:
        env["OPENBLAS_NUM_THREADS"] = preset
    out = subprocess.run([sys.executable, "-c", _BLAS_THREADS], capture_output=True, text=True, env=env, check=True)
    threads = 1 if preset is None else min(int(preset), len(os.sched_getaffinity(0)))  # OpenBLAS: at most the cores
    assert out.stdout.split() == [f"[{threads}]", "Track"]


def test_json_files_that_are_no_annotation_files_are_copied_unchanged_and_said_so(tmp_path, capsys, example_file):
    """A dataset folder holds metadata and split files beside its annotations: they are copied, not failed
    (an archive holding them could never be written otherwise); hidden files and folders are left out;
    links to folders are followed."""
    src = tmp_path / "data"
    (src / "train").mkdir(parents=True)
    (src / ".cache").mkdir()
    (src / "train" / "video.json").write_bytes(example_file.read_bytes())
    (src / ".cache" / "video.json").write_bytes(example_file.read_bytes())
    (src / "train" / ".video.json").write_bytes(example_file.read_bytes())
    others = {
        "splits.json": '["video1", "video2"]\n',
        "metadata.json": '{"name": "ours", "version": 2}',
        "boxes.json": '{"images": [{"id": 1}], "annotations": [{"id": 1, "image_id": 1, "bbox": [1, 2, 3, 4]}],'
        ' "categories": [{"id": 1, "name": "person"}]}',
    }
    for name, text in others.items():
        (src / name).write_text(text)
    elsewhere = tmp_path / "elsewhere"
    elsewhere.mkdir()
    (elsewhere / "video.json").write_bytes(example_file.read_bytes())
    (src / "linked").symlink_to(elsewhere)
    (src / "train" / "up").symlink_to(src)  # a loop: walked once
    out = tmp_path / "out"
    code, stdout, stderr = run(["posetrack", src, out], capsys)
    assert code == 0, stderr
    written = sorted(str(p.relative_to(out)) for p in out.rglob("*") if p.is_file())
    assert written == ["boxes.json", "linked/video.json", "metadata.json", "splits.json", "train/video.json"]
    for name, text in others.items():
        assert (out / name).read_text() == text and f"{name}: " in stdout and "copied unchanged" in stdout
    assert "2 hidden file(s) or folder(s)" in stdout
    assert (out / "linked" / "video.json").read_bytes() == (out / "train" / "video.json").read_bytes()
