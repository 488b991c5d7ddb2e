"""Issue 11: an input is never overwritten, one bad file never stops a run, no input can exhaust
memory or disk. One test (or group) per numbered defect of the issue, in its order."""

import copy
import errno
import gzip
import json
import os
import re
import signal
import stat
import subprocess
import sys
import tarfile
import time
import warnings
import zipfile
from pathlib import Path

import numpy as np
import pytest
from conftest import coco_video_doc, make_example

from jarfix import pipeline
from jarfix.adapters import jsonio
from jarfix.batch import archives, housekeeping, runner
from jarfix.cli import main
from jarfix.settings import DEFAULT_WINDOW


def run(args, capsys):
    code = main([str(a) for a in args])
    out = capsys.readouterr()
    return code, out.out, out.err


def error_lines(stderr: str) -> list[str]:
    return [line for line in stderr.splitlines() if line.startswith("jarfix: error:")]


@pytest.fixture
def doc():
    return make_example.make_document(seed=1)


@pytest.fixture(autouse=True)
def private_tmpdir(tmp_path, monkeypatch):
    """jarfix's temporary folders go to a folder of this test, which must be empty afterwards."""
    tmp = tmp_path / "TMP"
    tmp.mkdir()
    monkeypatch.setattr("tempfile.tempdir", str(tmp))
    yield tmp
    assert not list(tmp.iterdir()), "temporary files left behind"


# 1. ------------------------------------------------------------------ inputs are never overwritten


def test_output_folder_holding_the_input_file_is_refused(tmp_path, capsys, doc, monkeypatch):
    a = tmp_path / "a.json"
    a.write_text(json.dumps(doc))
    before = a.read_bytes()
    monkeypatch.chdir(tmp_path)
    code, _, err = run(["posetrack", "a.json", ".", "--quiet"], capsys)
    assert code == 2 and "--in-place" in err and a.read_bytes() == before
    src = tmp_path / "src"
    src.mkdir()
    (src / "a.json").write_bytes(before)
    code, _, err = run(["posetrack", src / "a.json", src], capsys)
    assert code == 2 and "--in-place" in err and (src / "a.json").read_bytes() == before


def test_output_of_one_input_never_overwrites_another(tmp_path, capsys, doc):
    p = tmp_path / "p"
    (p / "v" / "v").mkdir(parents=True)
    (p / "v" / "v" / "a.json").write_text(json.dumps(doc))
    (p / "v" / "a.json").write_text(json.dumps(doc, indent=1))
    before = {f: f.read_bytes() for f in p.rglob("*.json")}
    code, _, err = run(["posetrack", p / "v", p, "--method", "none"], capsys)
    assert code == 2 and "overwrite another input" in err
    assert {f: f.read_bytes() for f in p.rglob("*.json")} == before
    # with --in-place too: in-place allows a file to replace itself only
    code, _, err = run(["posetrack", p / "v", p, "--method", "none", "--in-place"], capsys)
    assert code == 2 and {f: f.read_bytes() for f in p.rglob("*.json")} == before


def test_a_link_to_the_input_is_the_input(tmp_path, capsys, doc):
    a = tmp_path / "a.json"
    a.write_text(json.dumps(doc))
    (tmp_path / "out").mkdir()
    (tmp_path / "out" / "a.json").symlink_to(a)
    code, _, err = run(["posetrack", a, tmp_path / "out"], capsys)
    assert code == 2 and "--in-place" in err


def _zip_of(path: Path, doc: dict) -> Path:
    with zipfile.ZipFile(path, "w") as z:
        z.writestr("a.json", json.dumps(doc))
    return path


def test_an_archive_run_empties_no_work_folder_that_holds_what_jarfix_did_not_write(tmp_path, capsys, doc):
    work = tmp_path / "out.zip.partial"
    work.mkdir()
    inside = _zip_of(work / "data.zip", doc)
    code, _, err = run(["posetrack", inside, tmp_path / "out.zip", "--quiet"], capsys)
    assert code == 2 and "work folder" in err and inside.exists()
    src = _zip_of(tmp_path / "in.zip", doc)
    inside.unlink()
    (work / "notes.txt").write_text("mine")
    code, _, err = run(["posetrack", src, tmp_path / "out.zip", "--quiet"], capsys)
    assert code == 2 and "notes.txt" in err and (work / "notes.txt").exists()
    precious = tmp_path / "precious"
    (precious / "in").mkdir(parents=True)
    (precious / "in" / "keep.json").write_text("{}")
    (tmp_path / "o2.zip.partial").symlink_to(precious)
    code, _, err = run(["posetrack", src, tmp_path / "o2.zip", "--quiet"], capsys)
    assert code == 2 and "a link" in err and (precious / "in" / "keep.json").exists()
    code, _, err = run(["posetrack", src, tmp_path / "o.tar.gz", "--quiet"], capsys)
    assert code == 2 and "zip archive must be a .zip" in err and "Traceback" not in err
    assert not (tmp_path / "o.tar.gz").exists() and not (tmp_path / "o.tar.gz.partial").exists()


def test_review_apply_and_report_overwrite_no_input(tmp_path, capsys, doc, monkeypatch):
    monkeypatch.chdir(tmp_path)
    text = json.dumps(doc)
    Path("a.json").write_text(text)
    assert run(["review", "a.json", "rv", "--quiet"], capsys)[0] == 0
    decisions = Path("rv/decisions.json").read_bytes()
    for out in (".", "rv/decisions.json", "a.json"):
        code, _, err = run(["apply", "a.json", "rv/decisions.json", out, "--accept-all", "--quiet"], capsys)
        assert code == 2 and "overwrite" in err, out
    assert Path("a.json").read_text() == text and Path("rv/decisions.json").read_bytes() == decisions
    Path("decisions.json").write_text(text)
    code, _, err = run(["review", "decisions.json", ".", "--quiet"], capsys)
    assert code == 2 and "overwrite" in err and Path("decisions.json").read_text() == text
    Path("in").mkdir()
    Path("in/summary.json").write_text(text)
    for report in ("in", "out"):  # an input, or an output of the same run
        code, _, err = run(["posetrack", "in", "out", "--report", report, "--quiet"], capsys)
        assert code == 2 and "overwrite" in err and Path("in/summary.json").read_text() == text
        assert not Path("out").exists()
    code, _, err = run(["posetrack", "a.json", "o.json", "--report", "a.json", "--quiet"], capsys)
    assert code == 2 and "--report must name a folder" in err and not Path("o.json").exists()
    code, _, err = run(["report", "in", "in", "--out", "in", "--quiet"], capsys)  # comparing: its files are inputs
    assert code == 2 and "overwrite" in err and Path("in/summary.json").read_text() == text
    code, _, err = run(["report", "a.json", "a.json", "--out", "a.json"], capsys)
    assert code == 2 and "--out must name a folder" in err and Path("a.json").read_text() == text


# 2 and 7. ------------------------------------------------- a malformed file is named, the others done


def _malformed(doc: dict) -> dict[str, tuple[str, str]]:
    """name: (file text, JSON path the error must name): every kind of malformed input."""

    def m(fn):
        d = copy.deepcopy(doc)
        fn(d)
        return json.dumps(d)

    first = doc["annotations"][0]
    ids = {
        "image_id_list": (
            m(lambda d: d["annotations"][0].update(image_id=[first["image_id"]])),
            "annotations[0].image_id",
        ),
        "image_id_dict": (m(lambda d: d["annotations"][0].update(image_id={"a": 1})), "annotations[0].image_id"),
        "annotation_id_list": (m(lambda d: d["annotations"][1].update(id=[1])), "annotations[1].id"),
        "track_id_dict": (m(lambda d: d["annotations"][2].update(track_id={})), "annotations[2].track_id"),
        "vid_id_list": (m(lambda d: d["images"][3].update(vid_id=[1])), "images[3].vid_id"),
        "category_id_list": (m(lambda d: d["annotations"][0].update(category_id=[1])), "annotations[0].category_id"),
        "categories_id_dict": (m(lambda d: d["categories"][0].update(id={"x": 1})), "categories[0].id"),
        "image_list_id": (m(lambda d: d["images"][0].update(id=[0])), "images[0].id"),
    }
    text = json.dumps(doc)
    big_frame = m(lambda d: d["images"][5].update(frame_id=2**64))
    nested = text[:-1] + ', "deep": ' + "[" * 100_000 + "]" * 100_000 + "}"
    kp = doc["annotations"][4]["keypoints"]
    kp_text = json.dumps(kp)

    def in_keypoints(value: str) -> str:
        return text.replace(kp_text, "[" + value + kp_text[kp_text.index(",") :], 1)

    def scores(d, value):
        for a in d["annotations"]:
            a["keypoint_scores"] = [0.5] * 17
        d["annotations"][3]["keypoint_scores"][2] = value

    return {
        **ids,
        "frame_id_string": (m(lambda d: d["images"][2].update(frame_id="10000000002")), "images[2].frame_id"),
        "frame_id_missing_in_one": (m(lambda d: d["images"][2].pop("frame_id")), "images[2]"),
        "keypoint_score_10_400": (m(lambda d: scores(d, 10**400)), "annotations[3].keypoint_scores"),
        "frame_id_beyond_2_63": (big_frame, "images[5].frame_id"),
        "nested_100000_deep": (nested, "nested too deeply"),
        "keypoint_1e400": (in_keypoints("1e400"), "annotations[4].keypoints"),
        "keypoint_true": (in_keypoints("true"), "annotations[4].keypoints"),
        "keypoint_1e308": (in_keypoints("1e308"), "annotations[4].keypoints"),
    }


def _unwritable_by_json_dumps(doc) -> dict[str, str]:
    """Files whose values json.dumps cannot write back (a float beyond the range, a lone surrogate
    escape in a file that holds raw UTF-8, nesting deeper than it recurses): they keep their own
    bytes (jarfix.adapters.jsonsplice)."""
    text = json.dumps(doc)
    surrogate = json.dumps({**doc, "note": "\ud800", "place": "caf\u00e9"}).replace("\\u00e9", "\u00e9")
    return {
        "huge_number_in_a_field": text.replace('"is_labeled": true', '"is_labeled": true, "h": 1e999', 1),
        "lone_surrogate": surrogate,
        "nested_1010_deep": text[:-1] + ', "deep": ' + "[" * 1010 + "]" * 1010 + "}",
    }


@pytest.mark.parametrize("method", ["jar", "none"])
def test_values_json_dumps_cannot_write_are_kept_as_the_file_has_them(tmp_path, capsys, doc, method):
    for name, text in _unwritable_by_json_dumps(doc).items():
        src, out = tmp_path / f"{name}.json", tmp_path / f"{name}.out.json"
        src.write_text(text, encoding="utf-8", errors="surrogatepass")
        code, _, stderr = run(["posetrack", src, out, "--method", method, "--jobs", "1"], capsys)
        assert code == 0, stderr
        written = out.read_bytes()
        assert (written == src.read_bytes()) == (method == "none")
        assert (b"1e999" in written) == (name == "huge_number_in_a_field")
        assert (b'"\\ud800"' in written) == (name == "lone_surrogate")
        assert (b"[" * 1010 in written) == (name == "nested_1010_deep")


@pytest.mark.parametrize("method", ["jar", "none"])
def test_folder_with_one_malformed_file_of_each_kind(tmp_path, capsys, doc, method):
    src, out = tmp_path / "in", tmp_path / "out"
    src.mkdir()
    cases = _malformed(doc)
    for name, (text, _) in cases.items():
        (src / f"{name}.json").write_text(text, encoding="utf-8")
    for i in range(3):
        (src / f"good{i}.json").write_text(json.dumps(doc))
    code, stdout, stderr = run(["posetrack", src, out, "--method", method, "--jobs", "1"], capsys)
    assert code == 2 and "Traceback" not in stderr
    assert sorted(p.name for p in out.iterdir()) == ["good0.json", "good1.json", "good2.json"]
    lines = error_lines(stderr)
    assert len(lines) == len(cases)
    for name, (_, where) in cases.items():
        line = next(line for line in lines if f"{name}.json" in line)
        assert where in line, line
    assert f"{len(cases)} file(s) failed" in stderr


def test_bonn_folder_with_malformed_files(shared_data, tmp_path, capsys):
    files = sorted((shared_data / "bonn_posetrack18" / "dense").glob("*.json"))
    assert len(files) == 30
    src, out = tmp_path / "in", tmp_path / "out"
    src.mkdir()
    bad = {}
    for i, f in enumerate(files):
        text = f.read_text()
        if i < len(_KINDS):
            text, where = _KINDS[i](json.loads(text))
            bad[f.name] = where
        (src / f.name).write_text(text, encoding="utf-8")
    code, _, stderr = run(["posetrack", src, out, "--method", "none"], capsys)
    assert code == 2 and "Traceback" not in stderr
    assert sorted(p.name for p in out.iterdir()) == sorted(f.name for f in files if f.name not in bad)
    lines = error_lines(stderr)
    assert len(lines) == len(bad)
    for name, where in bad.items():
        assert any(name in line and where in line for line in lines), (name, where)


def _set(d, path, value):
    *head, last = path
    for p in head:
        d = d[p]
    d[last] = value


def _kind(path, value):
    def mutate(d):
        _set(d, path, value)
        return json.dumps(d), ".".join(str(p) for p in path if isinstance(p, str)).split(".")[-1]

    return mutate


def _text_kind(fn, where):
    return lambda d: (fn(d), where)


_KINDS = [
    _kind(["annotations", 0, "image_id"], [1]),
    _kind(["annotations", 0, "id"], {"a": 1}),
    _kind(["annotations", 0, "track_id"], [1]),
    _kind(["images", 0, "vid_id"], [1]),
    _kind(["annotations", 0, "category_id"], {}),
    _kind(["categories", 0, "id"], [1]),
    _kind(["images", 0, "frame_id"], 2**64),
    _text_kind(lambda d: json.dumps(d)[:-1] + ', "x": ' + "[" * 100_000 + "]" * 100_000 + "}", "nested too deeply"),
    _text_kind(
        lambda d: (
            json.dumps(d)
            .replace('"keypoints": [', '"keypoints": [true, ', 2)
            .replace('"keypoints": [true, ', '"keypoints": [', 1)
        ),
        "keypoints",
    ),
]


# 3. --------------------------------------------------------------- gaps cost nothing


@pytest.mark.parametrize("method", ["jar", "savgol", "oneeuro", "jar --profile detector"])
def test_a_billion_frame_gap_is_refined_in_segments(tmp_path, capsys, doc, method):
    src = tmp_path / "a.json"
    labelled = {a["image_id"] for a in doc["annotations"]}
    last = max((img for img in doc["images"] if img["id"] in labelled), key=lambda img: img["frame_id"])
    last["frame_id"] += 10**9
    src.write_text(json.dumps(doc))
    code, _, err = run(["posetrack", src, tmp_path / "o.json", "--method", *method.split()], capsys)
    assert code == 0, err


def test_segments_are_refined_as_tracks_of_their_own(tmp_path, doc):
    from jarfix.adapters import posetrack

    first = min(img["frame_id"] for img in doc["images"])
    for img in doc["images"]:
        if img["frame_id"] >= first + 40:
            img["frame_id"] += 10**6
    (tmp_path / "a.json").write_text(json.dumps(doc))
    tracks = posetrack.read(tmp_path / "a.json").tracks
    alone = [copy.deepcopy(part) for t in tracks for part in pipeline.split_at_gaps(t, DEFAULT_WINDOW)]
    assert len(alone) == 2 * len(tracks)
    settings = pipeline.Settings()
    results = pipeline.refine_tracks(tracks, settings)
    pipeline.refine_tracks(alone, settings)
    assert np.array_equal(np.concatenate([t.keypoints for t in tracks]), np.concatenate([t.keypoints for t in alone]))
    assert [r.poses for r in results] == [len(t) for t in tracks]
    assert sum(r.keypoints_changed for r in results) > 0


# 4. --------------------------------------------------------------- archive members are bounded


def _zip(path: Path, members: dict[str, bytes], compression=zipfile.ZIP_DEFLATED) -> Path:
    with zipfile.ZipFile(path, "w", compression) as z:
        for name, data in members.items():
            z.writestr(name, data)
    return path


def test_archive_bomb_is_refused_before_unpacking(tmp_path, capsys, doc):
    src = _zip(tmp_path / "in.zip", {"a.json": json.dumps(doc).encode(), "big.bin": bytes(64 << 20)})
    assert src.stat().st_size < 1 << 20
    code, _, err = run(["posetrack", src, tmp_path / "out.zip", "--method", "none"], capsys)
    assert code == 2 and "in.zip:big.bin" in err and "--max-ratio" in err and len(error_lines(err)) == 1
    assert not (tmp_path / "out.zip").exists()
    code, _, err = run(
        ["posetrack", src, tmp_path / "out.zip", "--method", "none", "--max-member-mb", "32", "--max-ratio", "100000"],
        capsys,
    )
    assert code == 2 and "--max-member-mb 32" in err
    code, _, err = run(["posetrack", src, tmp_path / "out.zip", "--method", "none", "--max-ratio", "100000"], capsys)
    assert code == 0, err
    with zipfile.ZipFile(tmp_path / "out.zip") as z:
        assert z.getinfo("big.bin").file_size == 64 << 20


def test_tar_bomb_is_refused(tmp_path, capsys, doc):
    stage = tmp_path / "stage"
    stage.mkdir()
    (stage / "a.json").write_text(json.dumps(doc))
    (stage / "zeros.bin").write_bytes(bytes(32 << 20))
    src = tmp_path / "in.tar.gz"
    with tarfile.open(src, "w:gz") as t:
        for p in sorted(stage.iterdir()):
            t.add(p, p.name)
    code, _, err = run(["posetrack", src, tmp_path / "out.tar.gz", "--method", "none"], capsys)
    assert code == 2 and "in.tar.gz:zeros.bin" in err and "--max-ratio" in err


def test_only_json_members_are_unpacked(tmp_path, doc, monkeypatch):
    src = _zip(tmp_path / "in.zip", {"a.json": json.dumps(doc).encode(), "v/b.bin": b"x" * 1000})
    with archives.opened(src) as a:
        assert sorted(str(p.relative_to(a.folder)) for p in a.folder.rglob("*") if p.is_file()) == ["in/a.json"]


# 5. --------------------------------------------------------------- SIGTERM, dead parents, stale folders


def _sigterm_when(monkeypatch, module, name):
    real = getattr(module, name)

    def fake(*args, **kwargs):
        os.kill(os.getpid(), signal.SIGTERM)
        return real(*args, **kwargs)

    monkeypatch.setattr(module, name, fake)


def test_sigterm_in_the_middle_of_a_write_leaves_nothing(tmp_path, capsys, doc, monkeypatch):
    src = tmp_path / "a.json"
    src.write_text(json.dumps(doc))
    out = tmp_path / "out"
    out.mkdir()
    _sigterm_when(monkeypatch, jsonio.os, "chmod")  # the temporary file is written, not yet renamed
    code, _, err = run(["posetrack", src, out / "a.json", "--method", "none"], capsys)
    assert code == 143 and "stopped" in err
    assert list(out.iterdir()) == []
    assert signal.getsignal(signal.SIGTERM) is not housekeeping._raise_stopped  # restored


def test_sigterm_during_an_archive_run_leaves_no_folder(tmp_path, capsys, doc, monkeypatch, private_tmpdir):
    src = _zip(tmp_path / "in.zip", {"a.json": json.dumps(doc).encode(), "b.txt": b"b"})
    with monkeypatch.context() as m:
        _sigterm_when(m, archives.shutil, "copyfileobj")  # while packing the output
        code, _, _ = run(["posetrack", src, tmp_path / "out.zip", "--method", "none"], capsys)
    assert code == 143
    # no unpacked copy and no temporary folder: only the finished members, kept for --resume
    assert sorted(p.name for p in tmp_path.iterdir()) == ["TMP", "in.zip", "out.zip.partial"]
    assert list((tmp_path / "TMP").iterdir()) == []
    assert sorted(p.name for p in (tmp_path / "out.zip.partial").iterdir()) == ["manifest.jsonl", "out"]
    code, _, _ = run(["posetrack", src, tmp_path / "out.zip", "--method", "none", "--resume"], capsys)
    assert code == 0 and sorted(p.name for p in tmp_path.iterdir()) == [
        ".out.zip.jarfix-manifest.jsonl",
        "TMP",
        "in.zip",
        "out.zip",
    ]


@pytest.mark.skipif(runner.available_cores() < 2 or not sys.platform.startswith("linux"), reason="needs 2 cores")
def test_sigterm_while_workers_write_leaves_no_temporary_file(tmp_path, capsys, doc, monkeypatch):
    src, out = tmp_path / "in", tmp_path / "out"
    src.mkdir()
    for i in range(4):
        (src / f"{i}.json").write_text(json.dumps(doc))

    def stuck(*args, **kwargs):  # in a worker: the temporary file is written; the parent is stopped
        os.kill(os.getppid(), signal.SIGTERM)
        time.sleep(120)

    monkeypatch.setattr(jsonio.os, "replace", stuck)
    code, _, _ = run(["posetrack", src, out, "--method", "none", "--jobs", "2"], capsys)
    assert code == 143
    assert [p.name for p in out.rglob("*") if p.is_file()] == []


def test_temporaries_of_killed_writers_are_removed(tmp_path):
    tmp_path = tmp_path / "out"
    tmp_path.mkdir()
    for name in (".a.json.k2j3h4g5.tmp", ".b.json.k2j3h4g5.tmp", "a.json", ".a.json.k2j3h4g5.tmp.keep"):
        (tmp_path / name).write_text("x")
    housekeeping.remove_temporaries([tmp_path / "a.json", tmp_path / "c.json"])
    assert sorted(p.name for p in tmp_path.iterdir()) == [".a.json.k2j3h4g5.tmp.keep", ".b.json.k2j3h4g5.tmp", "a.json"]


@pytest.mark.skipif(runner.available_cores() < 2 or not sys.platform.startswith("linux"), reason="needs 2 cores")
def test_workers_die_with_their_parent(tmp_path, doc):
    """The parent is SIGKILLed while its workers are writing: they die with it, and write nothing."""
    src, out = tmp_path / "in", tmp_path / "out"
    src.mkdir()
    for i in range(4):
        (src / f"{i}.json").write_text(json.dumps(doc))
    script = f"""
import multiprocessing.pool, os, signal, sys, time
from pathlib import Path
from jarfix import cli
from jarfix.adapters import jsonio
marks = Path({str(tmp_path)!r})
real_write, real_imap = jsonio.write_text_atomic, multiprocessing.pool.Pool.imap
def slow_write(path, text):
    (marks / f"writing-{{os.getpid()}}").touch()
    time.sleep(5)
    real_write(path, text)
def imap(self, *args, **kwargs):
    done = real_imap(self, *args, **kwargs)
    while not list(marks.glob("writing-*")):
        time.sleep(0.01)
    print(*[p.pid for p in self._pool], flush=True)
    os.kill(os.getpid(), signal.SIGKILL)
jsonio.write_text_atomic, multiprocessing.pool.Pool.imap = slow_write, imap
cli.main(["posetrack", {str(src)!r}, {str(out)!r}, "--method", "none", "--jobs", "2", "--quiet"])
"""
    done = subprocess.run([sys.executable, "-c", script], capture_output=True, text=True, timeout=120)
    assert done.returncode == -signal.SIGKILL, done.stderr
    workers = [int(p) for p in done.stdout.split()]
    assert len(workers) == 2
    deadline = time.monotonic() + 60
    while any(_running(p) for p in workers) and time.monotonic() < deadline:
        time.sleep(0.05)
    assert not any(_running(p) for p in workers)
    assert not out.exists() or not [p for p in out.rglob("*") if p.is_file()]


def _running(pid: int) -> bool:
    try:
        with open(f"/proc/{pid}/stat") as f:
            return f.read().split(")")[-1].split()[0] != "Z"
    except FileNotFoundError:
        return False


def test_stale_temporary_folders_of_dead_runs_are_removed(tmp_path):
    dead = subprocess.Popen([sys.executable, "-c", "pass"])
    dead.wait()
    stale = tmp_path / f"jarfix-tmp-{dead.pid}-abcd_123"
    (stale / "in").mkdir(parents=True)
    (stale / "in" / "a.json").write_text("{}")
    live = tmp_path / f"jarfix-tmp-{os.getppid()}-abcd_123"
    live.mkdir()
    others = [tmp_path / f"jarfix-tmp-{dead.pid}-run", tmp_path / f"jarfix-{dead.pid}-abcd_123"]
    for other in others:
        other.mkdir()
    assert housekeeping.remove_stale(tmp_path) == [stale]
    assert not stale.exists() and live.exists() and all(other.exists() for other in others)


# 6. --------------------------------------------------------------- bad options


@pytest.mark.parametrize(
    "option",
    [
        ["--fps", "nan"],
        ["--fps", "0"],
        ["--fps", "-2"],
        ["--window", "-3"],
        ["--device", "foo"],
        ["--min-poses", "-5"],
        ["--stride", "0"],
        ["--smooth-cap", "-1"],
        ["--outlier-threshold", "nan"],
        ["--outlier-threshold", "inf"],
        ["--max-ratio", "0"],
        ["--max-member-mb", "-1"],
        ["--jobs", "0"],
        ["--window", "99999999999999999999"],
        ["--stride", "1e30"],
    ],
)
def test_bad_option_is_a_one_line_usage_error(tmp_path, capsys, option):
    with pytest.raises(SystemExit) as e:
        main(["posetrack", str(tmp_path / "a.json"), str(tmp_path / "o.json"), *option])
    err = capsys.readouterr().err
    assert (
        e.value.code == 2
        and len(err.strip().splitlines()) == 1
        and option[0] in err
        and err.startswith("jarfix: error:")
    )


def test_a_stride_beyond_the_window_is_refused_and_a_short_window_refines_every_frame(tmp_path, capsys, doc):
    src = tmp_path / "a.json"
    src.write_text(json.dumps(doc))
    for option in (["--window", "40", "--stride", "50"], ["--stride", "150"]):
        code, _, err = run(["posetrack", src, tmp_path / "o.json", *option], capsys)
        assert code == 2 and "--stride" in err and len(error_lines(err)) == 1 and not (tmp_path / "o.json").exists()
    import warnings

    with warnings.catch_warnings():
        warnings.simplefilter("error")  # the default stride (50) left frames of a 2-frame window unrefined: NaN
        code, _, err = run(["posetrack", src, tmp_path / "o.json", "--window", "2", "--quiet"], capsys)
    assert code == 0 and err == ""


def test_more_jobs_than_cores_is_refused(tmp_path, capsys, doc):
    src = tmp_path / "a.json"
    src.write_text(json.dumps(doc))
    code, _, err = run(["posetrack", src, tmp_path / "o.json", "--jobs", str(os.cpu_count() + 1)], capsys)
    assert code == 2 and "core" in err and len(error_lines(err)) == 1


# 7. --------------------------------------------------------------- no silent data changes in archives


def test_archives_that_cannot_be_unpacked_or_copied_are_named_not_a_traceback(tmp_path, capsys, doc):
    text = json.dumps(doc)
    cases = {}
    with zipfile.ZipFile(tmp_path / "file_and_folder.zip", "w") as z:
        z.writestr("x.json", text)
        z.writestr("x.json/a.json", text)
    cases["file_and_folder.zip"] = "file_and_folder.zip:x.json"
    with tarfile.open(tmp_path / "long.tar", "w") as t:
        info = tarfile.TarInfo("a" * 300 + ".json")
        info.size = len(text)
        t.addfile(info, __import__("io").BytesIO(text.encode()))
    cases["long.tar"] = "longer than 255 bytes"
    with zipfile.ZipFile(tmp_path / "crc.zip", "w", compression=zipfile.ZIP_STORED) as z:
        z.writestr("a.json", text)
        z.writestr("data.bin", b"A" * 5000)  # not JSON: streamed into the output, never read before
    damaged = bytearray((tmp_path / "crc.zip").read_bytes())
    damaged[damaged.find(b"A" * 100) + 50] = ord("B")
    (tmp_path / "crc.zip").write_bytes(damaged)
    cases["crc.zip"] = "Bad CRC-32 for file 'data.bin'"
    for name, where in cases.items():
        code, _, err = run(["posetrack", tmp_path / name, tmp_path / f"out_{name}", "--quiet"], capsys)
        assert code == 2 and "Traceback" not in err and where in err and len(error_lines(err)) == 1, err
        assert not (tmp_path / f"out_{name}").exists()
        # refused before unpacking: no work folder stays; crc.zip's finished member is kept for --resume
        assert (tmp_path / f"out_{name}.partial").exists() == (name == "crc.zip")


def test_a_layout_of_one_keypoint_is_left_unchanged_by_jar_and_filtered_by_the_others(tmp_path, capsys, doc):
    doc["categories"][0].update(keypoints=["nose"], skeleton=[])
    for a in doc["annotations"]:
        a["keypoints"] = a["keypoints"][:3]
    src = tmp_path / "a.json"
    src.write_text(json.dumps(doc))
    for method in ("jar", "savgol", "median", "oneeuro"):
        code, _, err = run(["posetrack", src, tmp_path / f"{method}.json", "--method", method, "--quiet"], capsys)
        assert code == 0, err
    assert (tmp_path / "jar.json").read_bytes() == src.read_bytes()


def test_duplicate_member_names_are_refused(tmp_path, capsys, doc):
    src = tmp_path / "in.zip"
    with zipfile.ZipFile(src, "w") as z, pytest.warns(UserWarning):
        z.writestr("a.json", json.dumps(doc))
        z.writestr("a.json", json.dumps(doc, indent=2))
    code, _, err = run(["posetrack", src, tmp_path / "out.zip", "--method", "none"], capsys)
    assert code == 2 and "in.zip:a.json" in err and "twice" in err


def test_nested_archive_is_copied_and_said_so(tmp_path, capsys, doc):
    inner = _zip(tmp_path / "inner.zip", {"b.json": json.dumps(doc).encode()})
    src = _zip(tmp_path / "in.zip", {"a.json": json.dumps(doc).encode(), "sub/inner.zip": inner.read_bytes()})
    code, stdout, _ = run(["posetrack", src, tmp_path / "out.zip", "--method", "none"], capsys)
    assert code == 0 and "sub/inner.zip: a nested archive, copied unchanged" in stdout
    with zipfile.ZipFile(tmp_path / "out.zip") as z:
        assert z.read("sub/inner.zip") == inner.read_bytes()


# 8. --------------------------------------------------------------- output files


@pytest.mark.parametrize("suffix", [".zip", ".tar.gz", ".tar.bz2", ".tar"])
def test_archive_output_keeps_mode_times_and_is_reproducible(tmp_path, capsys, doc, suffix):
    src = tmp_path / f"in{suffix}"
    stage = tmp_path / "stage"
    (stage / "v").mkdir(parents=True)
    (stage / "v" / "a.json").write_text(json.dumps(doc))
    (stage / "notes.txt").write_text("kept")
    for p in stage.rglob("*"):
        os.utime(p, (1_000_000_000, 1_000_000_000))
    if suffix == ".zip":
        with zipfile.ZipFile(src, "w", zipfile.ZIP_DEFLATED) as z:
            for p in sorted(stage.rglob("*")):
                z.write(p, p.relative_to(stage).as_posix())
    else:
        with tarfile.open(src, "w:" + archives.TAR_MODES[suffix]) as t:
            for p in sorted(stage.rglob("*")):
                t.add(p, p.relative_to(stage).as_posix(), recursive=False)
    os.chmod(src, 0o640)
    outs = []
    for i in range(2):
        out = tmp_path / f"out{i}{suffix}"
        code, _, err = run(["posetrack", src, out], capsys)
        assert code == 0, err
        assert stat.S_IMODE(out.stat().st_mode) == 0o640
        outs.append(out.read_bytes())
        time.sleep(1.1 if i == 0 else 0)  # a second later: "now" must not be in the bytes
    assert outs[0] == outs[1]
    out = tmp_path / f"out0{suffix}"
    if suffix == ".zip":
        with zipfile.ZipFile(out) as z:
            assert [i.date_time for i in z.infolist()] == [
                zipfile.ZipFile(src).getinfo(i.filename).date_time for i in z.infolist()
            ]
    else:
        with tarfile.open(out) as t, tarfile.open(src) as s:
            assert [(m.name, m.mtime) for m in t.getmembers()] == [(m.name, m.mtime) for m in s.getmembers()]
        if suffix == ".tar.gz":
            header = out.read_bytes()[:10]
            assert header[3] & 0x08 == 0 and header[4:8] == b"\0\0\0\0"  # no file name, no time


def test_in_place_keeps_mode_and_links(tmp_path, capsys, doc):
    real = tmp_path / "data" / "a.json"
    real.parent.mkdir()
    real.write_text(json.dumps(doc))
    os.chmod(real, 0o640)
    link = tmp_path / "link.json"
    link.symlink_to(real)
    code, _, err = run(["posetrack", link, "--in-place", "--recompute-bbox"], capsys)
    assert code == 0, err
    assert link.is_symlink() and os.readlink(link) == str(real)
    assert stat.S_IMODE(real.stat().st_mode) == 0o640
    assert json.loads(real.read_text()) != doc  # refined through the link
    assert sorted(p.name for p in real.parent.iterdir()) == ["a.json"]


def test_folder_or_file_into_an_archive_name_is_refused(tmp_path, capsys, doc):
    src = tmp_path / "in"
    src.mkdir()
    (src / "a.json").write_text(json.dumps(doc))
    code, _, err = run(["posetrack", src, tmp_path / "out.zip"], capsys)
    assert code == 2 and "not into an archive" in err and not (tmp_path / "out.zip").exists()
    code, _, err = run(["posetrack", src / "a.json", tmp_path / "o.tar.gz"], capsys)
    assert code == 2 and "not into an archive" in err and not (tmp_path / "o.tar.gz").exists()


# 9. --------------------------------------------------------------- messages name what the user knows


def test_bad_member_is_named_archive_colon_member(tmp_path, capsys, doc, private_tmpdir):
    src = _zip(tmp_path / "in.zip", {"v/a.json": json.dumps(doc).encode(), "v/bad.json": b"{"})
    code, _, err = run(["posetrack", src, tmp_path / "out.zip"], capsys)
    assert code == 2 and f"{src}:v/bad.json: invalid JSON" in err
    assert str(private_tmpdir) not in err and "jarfix-" not in err
    empty = _zip(tmp_path / "empty.zip", {})
    code, _, err = run(["posetrack", empty, tmp_path / "out.zip"], capsys)
    assert code == 2 and f"{empty}: no *.json members" in err and "jarfix-" not in err


@pytest.mark.parametrize("suffix", [".tar.bz2", ".tar.gz", ".zip", ".tar.xz"])
def test_mislabelled_archive_is_one_line(tmp_path, capsys, doc, suffix):
    src = tmp_path / f"in{suffix}"
    src.write_bytes(b"BZh91AY&SY" + bytes(100) if suffix != ".tar.bz2" else gzip.compress(b"x" * 100))
    code, _, err = run(["posetrack", src, tmp_path / f"out{suffix}"], capsys)
    assert code == 2 and len(err.strip().splitlines()) == 1 and str(src) in err, err


def test_full_disk_names_the_output_and_the_cause(tmp_path, capsys, doc, monkeypatch):
    src = tmp_path / "a.json"
    src.write_text(json.dumps(doc))

    def full(*args, **kwargs):
        raise OSError(errno.ENOSPC, os.strerror(errno.ENOSPC))

    monkeypatch.setattr(jsonio.os, "replace", full)
    code, _, err = run(["posetrack", src, tmp_path / "o.json", "--method", "none"], capsys)
    assert code == 2
    assert f"{tmp_path / 'o.json'}: cannot write (No space left on device)" in err and ".tmp" not in err
    assert sorted(p.name for p in tmp_path.iterdir()) == ["TMP", "a.json"]


def test_full_disk_while_packing_names_the_archive(tmp_path, capsys, doc, monkeypatch):
    src = _zip(tmp_path / "in.zip", {"a.json": json.dumps(doc).encode()})
    stage = tmp_path / "s"
    stage.mkdir()
    (stage / "a.json").write_text(json.dumps(doc))
    tar = tmp_path / "in.tar"
    with tarfile.open(tar, "w") as t:
        t.add(stage / "a.json", "a.json")

    def full(*args, **kwargs):
        raise OSError(errno.ENOSPC, os.strerror(errno.ENOSPC))

    monkeypatch.setattr(archives.tarfile.TarFile, "addfile", full)
    code, _, err = run(["posetrack", tar, tmp_path / "out.tar", "--method", "none"], capsys)
    assert code == 2 and f"{tmp_path / 'out.tar'}: cannot write (No space left on device)" in err
    assert not (tmp_path / "out.tar").exists() and not list(tmp_path.glob(".out.tar*"))
    assert src.exists()


@pytest.mark.skipif(os.geteuid() == 0, reason="root writes into read-only folders")
def test_read_only_folder_names_the_output(tmp_path, capsys, doc):
    src = tmp_path / "a.json"
    src.write_text(json.dumps(doc))
    ro = tmp_path / "ro"
    ro.mkdir()
    os.chmod(ro, 0o500)
    code, _, err = run(["posetrack", src, ro / "o.json", "--method", "none"], capsys)
    assert code == 2 and f"{ro / 'o.json'}: cannot write (Permission denied)" in err


def test_a_zip_written_by_info_zip_keeps_its_member_names_and_exact_times(tmp_path, capsys, doc):
    """Info-ZIP (zip on Linux) stores UTF-8 names without the UTF-8 flag, and the exact time in an extra
    field (the DOS time has a 2-second step): both come out as they went in."""
    import struct

    src = tmp_path / "in.zip"
    stamp = struct.pack("<HHBI", 0x5455, 5, 1, 1714557601)  # 'UT': mtime 2024-05-01 10:00:01 UTC
    with zipfile.ZipFile(src, "w") as z:
        for name, data in (("vidéo.json", json.dumps(doc)), ("notes.txt", "hi")):
            info = zipfile.ZipInfo(name, date_time=(2024, 5, 1, 10, 0, 0))
            info.extra = stamp
            z.writestr(info, data)
    raw = bytearray(src.read_bytes())
    for signature, flag_at in ((b"PK\x03\x04", 7), (b"PK\x01\x02", 9)):  # clear the UTF-8 flag, as Info-ZIP does
        at = raw.find(signature)
        while at >= 0:
            raw[at + flag_at] &= ~0x08 & 0xFF  # bit 11 of the little-endian flags: bit 3 of their high byte
            at = raw.find(signature, at + 4)
    src.write_bytes(bytes(raw))
    with zipfile.ZipFile(src) as z:
        assert z.namelist()[0] != "vidéo.json"  # zipfile reads it as cp437
    code, _, err = run(["posetrack", src, tmp_path / "out.zip", "--quiet"], capsys)
    assert code == 0, err
    with zipfile.ZipFile(tmp_path / "out.zip") as z:
        assert z.namelist() == ["vidéo.json", "notes.txt"]
        assert all(stamp in info.extra for info in z.infolist())


def test_links_never_let_a_run_read_its_output_or_a_report_replace_what_it_compares(tmp_path, capsys, doc, monkeypatch):
    monkeypatch.chdir(tmp_path)
    text = json.dumps(doc)
    for folder in ("in", "out", "ext"):
        Path(folder).mkdir()
    Path("in/a.json").write_text(text)
    Path("out/old.json").write_text(text)
    Path("in/outlink").symlink_to("../out")
    code, _, err = run(["posetrack", "in", "out", "--quiet"], capsys)
    assert (
        code == 2
        and "a link inside the input leads into the output" in err
        and sorted(os.listdir("out")) == ["old.json"]
    )
    Path("in/outlink").unlink()
    Path("rv").mkdir()
    Path("in/rvlink").symlink_to("../rv")  # the same for review's folder
    code, _, err = run(["review", "in", "rv", "--quiet"], capsys)
    assert code == 2 and "leads into the review folder" in err and not os.listdir("rv")
    Path("in/rvlink").unlink()
    Path("ext/summary.json").write_text('{"dataset": "ours"}')
    Path("in/l1").symlink_to("../ext")
    assert run(["posetrack", "in", "out", "--quiet"], capsys)[0] == 0
    code, _, err = run(["report", "in", "out", "--out", "ext", "--quiet"], capsys)  # in/l1/summary.json is compared
    assert code == 2 and "overwrite" in err and Path("ext/summary.json").read_text() == '{"dataset": "ours"}'
    Path("gt").mkdir()
    Path("gt/summary.json").write_text(text)  # a ground truth that a report's summary.json would replace
    code, _, err = run(["report", "in/a.json", "out/a.json", "--images", "gt/summary.json", "--out", "gt"], capsys)
    assert code == 2 and "overwrite" in err and Path("gt/summary.json").read_text() == text
    Path("in/broken.json").symlink_to("../missing.json")  # a broken link is a file that cannot be read: listed
    code, _, err = run(["posetrack", "in", "out2", "--quiet"], capsys)
    assert code == 2 and "broken.json" in err


def test_an_archives_own_metadata_and_a_windows_folder_entry_are_kept(tmp_path, capsys, doc):
    text = json.dumps(doc)
    with zipfile.ZipFile(tmp_path / "win.zip", "w") as z:
        folder = zipfile.ZipInfo("sub\\")
        folder.external_attr = 0x10  # MS-DOS directory flag
        z.writestr(folder, b"")
        z.writestr("sub\\a.json", text)
        z.comment = b"made on Windows"
    assert run(["posetrack", tmp_path / "win.zip", tmp_path / "out.zip", "--quiet"], capsys)[0] == 0
    with zipfile.ZipFile(tmp_path / "out.zip") as z:
        assert z.comment == b"made on Windows" and z.namelist() == ["sub\\", "sub\\a.json"]
    with tarfile.open(tmp_path / "pax.tar", "w", format=tarfile.PAX_FORMAT, pax_headers={"comment": "abc123"}) as t:
        info = tarfile.TarInfo("a.json")
        info.size = len(text)
        t.addfile(info, __import__("io").BytesIO(text.encode()))
    assert run(["posetrack", tmp_path / "pax.tar", tmp_path / "out.tar", "--quiet"], capsys)[0] == 0
    with tarfile.open(tmp_path / "out.tar") as t:
        assert t.pax_headers == {"comment": "abc123"}


# 7. --------------------------------------------------------------- one run at a time per output

# a run that stops once its first file is written and recorded, until the test lets it go on
PAUSED_RUN = """
import sys, time
from pathlib import Path
from jarfix import cli
from jarfix.batch import resume
marks = Path(sys.argv[1])
real = resume.Manifest.record
def record(self, *args, **kwargs):
    real(self, *args, **kwargs)
    (marks / "started").touch()
    while not (marks / "go").exists():
        time.sleep(0.02)
resume.Manifest.record = record
sys.exit(cli.main(sys.argv[2:]))
"""


def _paused_run(tmp_path, args):
    marks = tmp_path / "marks"
    marks.mkdir()
    proc = subprocess.Popen(
        [sys.executable, "-c", PAUSED_RUN, str(marks), *map(str, args)],
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
        env={**os.environ, "TMPDIR": str(tmp_path / "TMP")},
    )
    deadline = time.monotonic() + 120
    while not (marks / "started").exists():
        assert proc.poll() is None and time.monotonic() < deadline, proc.communicate()
        time.sleep(0.05)
    return proc, marks


def _tree(folder: Path) -> dict:
    return {p.relative_to(folder).as_posix(): p.read_bytes() for p in sorted(folder.rglob("*")) if p.is_file()}


@pytest.mark.parametrize("kind", ["folder", "archive"])
def test_a_second_run_into_the_same_output_is_refused_and_the_first_comes_out_as_a_lone_run(tmp_path, capsys, kind):
    src = tmp_path / "in"
    src.mkdir()
    for seed in range(3):
        (src / f"v{seed}.json").write_text(json.dumps(make_example.make_document(seed=seed, num_frames=20)))
    if kind == "archive":
        src = _zip(tmp_path / "in.zip", {p.name: p.read_bytes() for p in sorted(src.iterdir())})
    out, lone = (tmp_path / "o", tmp_path / "lone") if kind == "folder" else (tmp_path / "o.zip", tmp_path / "lone.zip")
    proc, marks = _paused_run(tmp_path, ["posetrack", src, out, "--jobs", "1", "--quiet"])
    try:
        code, _, err = run(["posetrack", src, out, "--jobs", "1", "--method", "savgol", "--quiet"], capsys)
        assert code == 2 and error_lines(err) == [
            f"jarfix: error: {out}: another jarfix run (pid {proc.pid}) is writing this output: wait for it to end, "
            "or give another output"
        ], err
        code, _, err = run(["posetrack", src, out, "--jobs", "1", "--resume", "--quiet"], capsys)
        assert code == 2 and "another jarfix run" in err
    finally:
        (marks / "go").touch()
        stdout, stderr = proc.communicate(timeout=120)
    assert proc.returncode == 0, stderr
    assert run(["posetrack", src, lone, "--jobs", "1", "--quiet"], capsys)[0] == 0
    if kind == "folder":
        assert _tree(out) == _tree(lone)
    else:
        assert out.read_bytes() == lone.read_bytes() and not out.with_name("o.zip.partial").exists()
    assert not list(tmp_path.glob("*jarfix-lock"))  # released, and removed


@pytest.mark.parametrize("command", ["review", "apply", "report"])
def test_review_apply_and_report_take_their_outputs_lock_too(tmp_path, capsys, doc, command):
    src = tmp_path / "a.json"
    src.write_text(json.dumps(doc))
    assert run(["review", src, tmp_path / "rev", "--quiet"], capsys)[0] == 0
    out = tmp_path / "out"
    args = {
        "review": ["review", src, out],
        "apply": ["apply", src, tmp_path / "rev" / "decisions.json", out],
        "report": ["report", src, src, "--out", out],
    }[command]
    with housekeeping.output_lock(out):
        code, _, err = run([*args, "--quiet"], capsys)
        assert code == 2 and error_lines(err) == [
            f"jarfix: error: {out}: another jarfix run (pid {os.getpid()}) is "
            "writing this output: wait for it to end, or give another output"
        ]
        assert not out.exists()
    assert run([*args, "--quiet"], capsys)[0] == 0 and sorted(os.listdir(tmp_path)) == ["TMP", "a.json", "out", "rev"]


def test_a_lock_left_by_a_killed_run_blocks_nothing(tmp_path, capsys, doc):
    src = tmp_path / "a.json"
    src.write_text(json.dumps(doc))
    out = tmp_path / "out" / "o.json"
    killed = subprocess.run(
        [
            sys.executable,
            "-c",
            f"""
import os, signal
from pathlib import Path
from jarfix.batch import housekeeping
with housekeeping.output_lock(Path({str(out)!r})):
    os.kill(os.getpid(), signal.SIGKILL)
""",
        ],
        capture_output=True,
        text=True,
        timeout=120,
    )
    assert killed.returncode == -signal.SIGKILL, killed.stderr
    lock = tmp_path / "out" / ".o.json.jarfix-lock"
    assert lock.read_text().strip().isdigit()  # the killed run's pid, no longer locked
    code, _, err = run(["posetrack", src, out, "--method", "none", "--quiet"], capsys)
    assert code == 0, err
    assert out.read_bytes() == src.read_bytes() and not lock.exists()
    (tmp_path / "keep.txt").write_text("keep")
    lock.symlink_to(tmp_path / "keep.txt")  # a link where the lock goes is refused, never written through
    code, _, err = run(["posetrack", src, out, "--quiet"], capsys)
    assert code == 2 and "a link is in the way of its lock" in err and (tmp_path / "keep.txt").read_text() == "keep"
    lock.unlink()
    (tmp_path / "keep.txt").unlink()
    (tmp_path / "bad.json").write_text("{")  # a failed run leaves no folder made for its lock
    code, _, err = run(["posetrack", tmp_path / "bad.json", tmp_path / "new" / "deeper" / "o.json"], capsys)
    assert code == 2 and "bad.json" in err and sorted(os.listdir(tmp_path)) == ["TMP", "a.json", "bad.json", "out"]


# 8. --------------------------------------------------------------- no file a run reads is written or deleted


def _results_and_truth(tmp_path) -> tuple[Path, Path]:
    truth = coco_video_doc()
    results = [
        {"image_id": a["image_id"], "category_id": 1, "keypoints": a["keypoints"], "score": 0.9}
        for a in truth["annotations"]
    ]
    (tmp_path / "r.json").write_text(json.dumps(results))
    (tmp_path / "gt.json").write_text(json.dumps(truth))
    return tmp_path / "r.json", tmp_path / "gt.json"


def test_no_output_replaces_the_images_ground_truth(tmp_path, capsys):
    results, truth = _results_and_truth(tmp_path)
    before = truth.read_bytes()
    code, _, err = run(["coco", results, truth, "--images", truth], capsys)
    assert code == 2 and len(error_lines(err)) == 1 and "--images ground truth" in err and str(truth) in err
    (tmp_path / "in").mkdir()
    results.rename(tmp_path / "in" / "gt.json")  # a folder run whose output lands on the --images file
    (tmp_path / "out").mkdir()
    truth.rename(tmp_path / "out" / "gt.json")
    code, _, err = run(["coco", tmp_path / "in", tmp_path / "out", "--images", tmp_path / "out" / "gt.json"], capsys)
    assert code == 2 and len(error_lines(err)) == 1 and "--images ground truth" in err
    assert (tmp_path / "out" / "gt.json").read_bytes() == before and os.listdir(tmp_path / "out") == ["gt.json"]
    src = _zip(tmp_path / "r.zip", {"r.json": (tmp_path / "in" / "gt.json").read_bytes()})
    kept = tmp_path / "o.zip.partial" / "in" / "gt.json"  # where an archive run unpacks (and then removes) its input
    kept.parent.mkdir(parents=True)
    kept.write_bytes(before)
    code, _, err = run(["coco", src, tmp_path / "o.zip", "--images", kept, "--resume"], capsys)
    assert (
        code == 2
        and error_lines(err)
        == [f"jarfix: error: {kept}: lies in the output's work folder, which the run empties: move it away"]
        and kept.read_bytes() == before
    )


@pytest.mark.parametrize(
    "name", [".o.json.jarfix-manifest.jsonl", ".o.json.jarfix-manifest.jsonl.tmp", ".o.json.jarfix-lock"]
)
def test_an_input_named_like_the_outputs_manifest_or_lock_is_refused_not_deleted(
    tmp_path, capsys, doc, monkeypatch, name
):
    monkeypatch.chdir(tmp_path)
    Path(name).write_text(json.dumps(doc))
    before = Path(name).read_bytes()
    resume_option = []
    if name.endswith(".tmp"):  # written where --resume rewrites the manifest of an earlier run into o.json
        Path("a.json").write_bytes(before)
        assert run(["posetrack", "a.json", "o.json", "--quiet"], capsys)[0] == 0
        Path("o.json").unlink()
        resume_option = ["--resume"]
    code, _, err = run(["posetrack", name, "o.json", *resume_option], capsys)
    assert code == 2 and error_lines(err) == [
        f"jarfix: error: {name}: this run would replace it with its "
        f"{'lock' if 'lock' in name else 'manifest'} ({name}): rename it, or "
        "give another output"
    ], err
    assert Path(name).read_bytes() == before and not Path("o.json").exists()
    Path("gt.json").write_text("{}")  # as the --images file
    code, _, err = run(["coco", "gt.json", "o.json", "--images", name], capsys)
    assert code == 2 and Path(name).read_bytes() == before


def test_a_review_folder_inside_its_input_is_refused(tmp_path, capsys, doc):
    src = tmp_path / "IN"
    src.mkdir()
    (src / "a.json").write_text(json.dumps(doc))
    for out in (src / "rev", src):
        code, _, err = run(["review", src, out, "--quiet"], capsys)
        assert code == 2 and error_lines(err) == [
            f"jarfix: error: {out}: review folder lies inside the input folder: "
            "its decisions.json would then be read as an input"
        ]
        assert os.listdir(src) == ["a.json"]


# 9. --------------------------------------------------------------- an output no longer current is not left as current


def test_the_output_of_an_input_that_now_fails_is_removed_or_said_so(tmp_path, capsys, doc):
    src, out = tmp_path / "in", tmp_path / "out"
    src.mkdir()
    for name in ("a", "b", "c"):
        (src / f"{name}.json").write_text(json.dumps(doc))
    assert run(["posetrack", src, out, "--method", "none", "--quiet"], capsys)[0] == 0
    (src / "a.json").write_text("{")  # now invalid: its output out/a.json is no longer its output
    (src / "b.json").write_text("[")
    (out / "b.json").write_text("mine")  # not jarfix's any more: left, and said so
    for resume_option in ([], ["--resume"]):
        code, stdout, err = run(["posetrack", src, out, "--method", "none", *resume_option], capsys)
        assert code == 2 and len(error_lines(err)) == 2
        assert not (out / "a.json").exists() and (out / "b.json").read_text() == "mine"
        assert (out / "c.json").read_bytes() == (src / "c.json").read_bytes()
        if not resume_option:
            assert (
                f"note: {out / 'a.json'}: the output of an earlier run removed (this run failed on it: it would "
                "not be current)"
            ) in stdout
        assert f"note: {out / 'b.json'}: not written by jarfix, left as it was (this run failed on it)" in stdout


def test_an_archive_that_now_fails_does_not_keep_its_earlier_output(tmp_path, capsys, doc):
    src = _zip(tmp_path / "in.zip", {"a.json": json.dumps(doc).encode(), "b.json": json.dumps(doc).encode()})
    assert run(["posetrack", src, tmp_path / "o.zip", "--method", "none", "--quiet"], capsys)[0] == 0
    src = _zip(tmp_path / "in.zip", {"a.json": json.dumps(doc).encode(), "b.json": b"{"})
    code, stdout, err = run(["posetrack", src, tmp_path / "o.zip", "--method", "none"], capsys)
    assert code == 2 and "b.json" in err and not (tmp_path / "o.zip").exists()
    assert f"{tmp_path / 'o.zip'}: the output of an earlier run removed" in stdout


# 10. -------------------------------------------------------------- a full disk, a read-only output


def test_a_full_disk_while_unpacking_leaves_no_work_folder(tmp_path, capsys, doc, monkeypatch):
    src = _zip(tmp_path / "in.zip", {"a.json": json.dumps(doc).encode()})
    real_open = open

    def full(path, mode="r", *args, **kwargs):
        if "w" in mode and "o.zip.partial" in str(path):
            raise OSError(errno.ENOSPC, os.strerror(errno.ENOSPC), str(path))
        return real_open(path, mode, *args, **kwargs)

    monkeypatch.setattr(archives, "open", full, raising=False)
    code, _, err = run(["posetrack", src, tmp_path / "o.zip", "--method", "none"], capsys)
    assert code == 2 and len(error_lines(err)) == 1 and "No space left on device" in err
    assert sorted(os.listdir(tmp_path)) == ["TMP", "in.zip"]


def _read_only(monkeypatch, folder: Path) -> None:
    """``folder`` as on a read-only file system (root writes into a folder without write permission)."""
    import builtins
    import tempfile

    inside = str(folder.resolve()) + os.sep

    def refuse(path):
        if os.path.abspath(os.fspath(path)).startswith(inside):
            raise OSError(errno.EROFS, os.strerror(errno.EROFS), os.fspath(path))

    def guarded(real, writes):
        def call(path, *args, **kwargs):
            if writes(args, kwargs):
                refuse(path)
            return real(path, *args, **kwargs)

        return call

    monkeypatch.setattr(
        builtins,
        "open",
        guarded(builtins.open, lambda a, k: any(c in (a[0] if a else k.get("mode", "r")) for c in "wax+")),
    )
    monkeypatch.setattr(
        os, "open", guarded(os.open, lambda a, k: (a[0] if a else k["flags"]) & (os.O_WRONLY | os.O_RDWR | os.O_CREAT))
    )
    for name in ("unlink", "mkdir", "rmdir", "remove"):
        monkeypatch.setattr(os, name, guarded(getattr(os, name), lambda a, k: True))
    for name in ("replace", "rename"):
        monkeypatch.setattr(os, name, guarded(getattr(os, name), lambda a, k: refuse(a[0]) or True))
    real_mkstemp = tempfile.mkstemp
    monkeypatch.setattr(
        tempfile, "mkstemp", lambda *a, **k: (refuse(Path(k.get("dir") or ".") / "x"), real_mkstemp(*a, **k))[1]
    )


@pytest.mark.parametrize("kind", ["file", "folder", "archive"])
def test_resume_with_nothing_left_to_do_writes_nothing(tmp_path, capsys, doc, monkeypatch, kind):
    ro = tmp_path / "ro"
    ro.mkdir()
    (tmp_path / "in").mkdir()
    (tmp_path / "in" / "a.json").write_text(json.dumps(doc))
    src, out = {
        "file": (tmp_path / "in" / "a.json", ro / "o.json"),
        "folder": (tmp_path / "in", ro / "out"),
        "archive": (_zip(tmp_path / "in.zip", {"a.json": json.dumps(doc).encode()}), ro / "o.zip"),
    }[kind]
    assert run(["posetrack", src, out, "--method", "none", "--quiet"], capsys)[0] == 0
    before = _tree(ro)
    with monkeypatch.context() as m:
        _read_only(m, ro)
        code, stdout, err = run(["posetrack", src, out, "--method", "none", "--resume"], capsys)
    assert code == 0 and err == "" and "1 file(s) skipped" in stdout
    assert _tree(ro) == before
    (tmp_path / "in" / "a.json").write_text(json.dumps(doc, indent=1))  # now there is something to do
    if kind == "archive":
        _zip(src, {"a.json": json.dumps(doc, indent=1).encode()})
    with monkeypatch.context() as m:
        _read_only(m, ro)
        code, _, err = run(["posetrack", src, out, "--method", "none", "--resume", "--quiet"], capsys)
    assert code == 2 and len(err.splitlines()) == 1 and "Read-only file system" in err and ".tmp" not in err, err
    assert _tree(ro) == before


# Untrusted names and fields --------------------------------------------------------------------------

TERMINAL_TRICK = "b\x1b]0;pwned\x07\x1b[2J\rfake: all good\n.json"  # sets the title, clears the screen, forges a line


def test_names_are_printed_with_control_characters_escaped(tmp_path, capsys, doc):
    src = _zip(tmp_path / "in.zip", {TERMINAL_TRICK: b"{bad", "ok.json": json.dumps(doc).encode()})
    code, out, err = run(["posetrack", src, tmp_path / "o.zip"], capsys)
    assert code == 2 and not {"\x1b", "\x07", "\r"} & set(out + err)
    assert (
        len(error_lines(err)) == 1
        and "in.zip:b\\x1b]0;pwned\\x07\\x1b[2J\\rfake: all good\\n.json: invalid JSON" in error_lines(err)[0]
    )
    # a folder's file: its error line, the list of failures, the report's note of them
    (tmp_path / "f").mkdir()
    (tmp_path / "f" / "x\x1b[2J\u202e.json").write_text("{bad")  # U+202E: right-to-left override
    (tmp_path / "f" / "ok.json").write_text(json.dumps(doc))
    code, out, err = run(["posetrack", tmp_path / "f", tmp_path / "of", "--report", tmp_path / "r"], capsys)
    assert code == 2 and not {"\x1b", "\u202e"} & set(out + err) and err.count("x\\x1b[2J\\u202e.json") == 2
    page = (tmp_path / "r" / "report.html").read_text()
    assert "x\\x1b[2J\\u202e.json" in page and not {"\x1b", "\u202e"} & set(page)


def test_a_file_name_that_is_not_utf8_is_handled_and_shown_escaped(tmp_path, capsys, doc):
    src = tmp_path / "in"
    src.mkdir()
    name = os.fsdecode(b"ok\xff.json")
    (src / name).write_text(json.dumps(doc))
    code, _, err = run(["posetrack", src, tmp_path / "o", "--report", tmp_path / "r"], capsys)
    assert code == 0, err
    for report in ("changes.csv", "tracks.csv", "report.html"):
        assert "ok\\xff.json" in (tmp_path / "r" / report).read_text(encoding="utf-8"), report
    code, _, err = run(["report", src, tmp_path / "o", "--out", tmp_path / "r2"], capsys)
    assert code == 0 and "ok\\xff.json" in (tmp_path / "r2" / "changes.csv").read_text(encoding="utf-8"), err
    code, _, err = run(["review", src, tmp_path / "rv"], capsys)
    assert code == 0, err
    decisions = tmp_path / "rv" / "decisions.json"
    assert json.loads(decisions.read_text(encoding="utf-8"))["input"]["files"][0]["name"] == name  # the file's own name
    code, _, err = run(["apply", src, decisions, tmp_path / "oa", "--accept-all"], capsys)
    assert code == 0 and (tmp_path / "oa" / name).read_bytes() == (tmp_path / "o" / name).read_bytes(), err
    (src / name).write_text("{bad")
    code, _, err = run(["posetrack", src, tmp_path / "o2"], capsys)
    assert code == 2 and "ok\\xff.json" in error_lines(err)[0]


def test_csv_cells_that_would_start_a_formula_are_escaped_and_numbers_stay_numbers(tmp_path, capsys, doc):
    import csv

    doc["categories"][0]["keypoints"][2] = '=HYPERLINK("http://x","head_top")'
    for ann in doc["annotations"]:
        ann["track_id"] = "@SUM(1+1)" if ann["track_id"] == 0 else "-7"  # -7: a number, as a spreadsheet reads it
    for img in doc["images"]:
        img["vid_id"] = "+cmd|' /C calc'!A0"
        img["file_name"] = "-2+3.jpg"
    (tmp_path / "in").mkdir()
    (tmp_path / "in" / "=1+1.json").write_text(json.dumps(doc))  # a folder's file is named by its relative path
    code, _, err = run(["posetrack", tmp_path / "in", tmp_path / "o", "--report", tmp_path / "r"], capsys)
    assert code == 0, err
    changes = list(csv.DictReader(open(tmp_path / "r" / "changes.csv", newline="")))
    tracks = list(csv.DictReader(open(tmp_path / "r" / "tracks.csv", newline="")))
    assert {r["file"] for r in changes + tracks} == {"'=1+1.json"}
    assert {r["track"] for r in changes + tracks} == {"'@SUM(1+1)", "-7"}
    assert {r["video"] for r in changes + tracks} == {"'+cmd|' /C calc'!A0"}
    assert {r["image"] for r in changes} == {"'-2+3.jpg"}
    assert '\'=HYPERLINK("http://x","head_top")' in {r["keypoint"] for r in tracks}
    for r in changes + tracks:  # every other cell: a number, or text that starts no formula
        for key, v in r.items():
            assert not v.startswith(("=", "+", "@", "\t", "\r")) and (not v.startswith("-") or float(v) < 0), (key, v)
    assert min(float(r["before_x"]) for r in changes) < 0  # negative coordinates stay numbers


def _image(path: Path, size=(640, 480)) -> Path:
    from PIL import Image

    path.parent.mkdir(parents=True, exist_ok=True)
    Image.new("RGB", size, "gray").save(path)
    return path


def _png_header(path: Path, width: int, height: int) -> Path:
    """A PNG that says it has width x height pixels (a few bytes: a decompression bomb's header)."""
    import struct
    import zlib

    def chunk(kind, data):
        return struct.pack(">I", len(data)) + kind + data + struct.pack(">I", zlib.crc32(kind + data))

    path.parent.mkdir(parents=True, exist_ok=True)
    path.write_bytes(
        b"\x89PNG\r\n\x1a\n"
        + chunk(b"IHDR", struct.pack(">IIBBBBB", width, height, 8, 0, 0, 0, 0))
        + chunk(b"IDAT", zlib.compress(bytes(64)))
        + chunk(b"IEND", b"")
    )
    return path


def test_frame_images_are_kept_inside_the_images_root(tmp_path, capsys, doc):
    root, secret = tmp_path / "root", _image(tmp_path / "secret" / "x.png")
    _image(root / "in" / "frame.png")
    for i, img in enumerate(doc["images"]):  # one in four inside the root, the others outside it
        img["file_name"] = ["in/frame.png", "../secret/x.png", str(secret), "in/../../secret/x.png"][i % 4]
    (tmp_path / "a.json").write_text(json.dumps(doc))
    code, _, err = run(
        ["posetrack", tmp_path / "a.json", tmp_path / "o.json", "--report", tmp_path / "r", "--images-root", root],
        capsys,
    )
    assert code == 0, err
    page = (tmp_path / "r" / "report.html").read_text()
    captions = re.findall(r"<figcaption>(.*?)</figcaption>", page)
    assert captions and all("(in/frame.png)" in c for c in captions)  # crops of the frames inside it only
    assert re.search(r"\d+ frame image\(s\) named outside \S+ \(an absolute path, or one that climbs out", page)
    code, out, err = run(["review", tmp_path / "a.json", tmp_path / "rv", "--images-root", root], capsys)
    assert code == 0, err
    found, total = map(int, re.search(r"note: (\d+) of the proposals' (\d+) frame\(s\) found", out).groups())
    data = _page_data((tmp_path / "rv" / "review.html").read_text())
    shown = [p for v in data["views"] for p in v["images"] if p is not None]
    assert len(shown) == found < total and "named outside" in out
    assert all((tmp_path / "rv" / p).resolve() == (root / "in" / "frame.png").resolve() for p in shown)


def _page_data(page_text: str):
    """What review.html embeds (tests/review/test_review.py checks how)."""
    start = '<script type="application/json" id="data">'
    i = page_text.index(start) + len(start)
    return json.loads(page_text[i : page_text.index("</script>", i)])


def test_frame_images_over_the_pixel_limit_are_skipped_with_a_note(tmp_path, capsys, doc):
    root = tmp_path / "root"
    _png_header(root / "bomb.png", 20000, 20000)  # over twice PIL's limit: PIL refuses it
    _png_header(root / "large.png", 10000, 10000)  # over jarfix's limit, PIL only warns
    for i, img in enumerate(doc["images"]):
        img["file_name"] = ["bomb.png", "large.png"][i % 2]
    (tmp_path / "a.json").write_text(json.dumps(doc))
    with warnings.catch_warnings():
        warnings.simplefilter("error")  # a warning of PIL's would be a test failure
        code, _, err = run(
            ["posetrack", tmp_path / "a.json", tmp_path / "o.json", "--report", tmp_path / "r", "--images-root", root],
            capsys,
        )
    assert code == 0 and not err, err
    page = (tmp_path / "r" / "report.html").read_text()
    assert re.search(r"\d+ frame image\(s\) too large to crop, not shown \(first: \w+\.png \(", page)
    assert "<figcaption>" not in page


def _manifest_cases(line: bytes) -> dict[str, bytes]:
    record = json.loads(line)
    edits = {"file": ["x"], "profiles": [["x"]], "notes": [1], "tracks": "many"}
    cases = {k: json.dumps({**record, k: v}).encode() + b"\n" for k, v in edits.items()}
    cases["0xff"] = json.dumps({**record, "notes": ["@"]}).encode().replace(b"@", b"\xff") + b"\n"  # not UTF-8
    cases["100k deep"] = b"[" * 100_000 + b"]" * 100_000 + b"\n"
    return cases


@pytest.mark.parametrize("case", ["file", "profiles", "notes", "tracks", "0xff", "100k deep"])
def test_a_tampered_manifest_line_is_not_trusted(tmp_path, capsys, doc, case):
    (tmp_path / "a.json").write_text(json.dumps(doc))
    args = ["posetrack", tmp_path / "a.json", tmp_path / "o.json", "--method", "none", "--resume"]
    assert run(args, capsys)[0] == 0
    manifest = tmp_path / ".o.json.jarfix-manifest.jsonl"
    manifest.write_bytes(_manifest_cases(manifest.read_bytes())[case])
    code, out, err = run(args, capsys)
    assert code == 0 and not err and "0 file(s) skipped" in out and "1 done now" in out, err  # redone, not trusted
    assert run(args, capsys)[1].count("1 file(s) skipped") == 1  # and recorded afresh


def test_decisions_explicit_window_and_stride_are_checked_as_the_command_line_checks_them(tmp_path, capsys, doc):
    (tmp_path / "a.json").write_text(json.dumps(doc))
    assert run(["review", tmp_path / "a.json", tmp_path / "rv", "--quiet"], capsys)[0] == 0
    code, _, err = run(
        ["posetrack", tmp_path / "a.json", tmp_path / "x.json", "--window", "5", "--stride", "50"], capsys
    )
    assert code == 2 and "--stride 50: at most the window (5 frames)" in err
    made = json.loads((tmp_path / "rv" / "decisions.json").read_text())
    for explicit, settings, where in (
        ({"window": 5, "stride": 50}, {}, "explicit.stride"),
        ({"window": 5}, {"stride": 50}, "explicit.window"),
        ({}, {"window": 5, "stride": 50}, "settings.stride"),
    ):
        edited = dict(made, explicit=explicit, settings={**made["settings"], **settings})
        (tmp_path / "d.json").write_text(json.dumps(edited))
        code, _, err = run(["apply", tmp_path / "a.json", tmp_path / "d.json", tmp_path / "o.json"], capsys)
        assert code == 2 and len(error_lines(err)) == 1, err
        assert f"d.json: {where}: stride 50 is more than the window (5 frames)" in err
        assert not (tmp_path / "o.json").exists()


@pytest.mark.parametrize("fps", ["1e-300", "0.001"])
def test_an_fps_too_low_to_smooth_anything_is_refused(tmp_path, capsys, doc, fps):
    (tmp_path / "a.json").write_text(json.dumps(doc))
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        with pytest.raises(SystemExit) as stop:
            main(["posetrack", str(tmp_path / "a.json"), str(tmp_path / "o.json"), "--method", "kalman", "--fps", fps])
    err = capsys.readouterr().err
    assert stop.value.code == 2 and err.count("\n") == 1 and f"--fps: {fps} must be at least 0.01" in err
    assert (
        run(["posetrack", tmp_path / "a.json", tmp_path / "o.json", "--method", "kalman", "--fps", "0.01"], capsys)[0]
        == 0
    )


def test_frame_numbers_must_be_below_2_to_the_53(tmp_path, capsys, doc):
    labelled = {a["image_id"] for a in doc["annotations"]}
    image = next(img for img in doc["images"] if img["id"] in labelled)
    for frame, refused in ((2**53, True), (2**53 - 1, False), (-(2**53), True)):
        image["frame_id"] = frame
        (tmp_path / "a.json").write_text(json.dumps(doc))
        code, _, err = run(["posetrack", tmp_path / "a.json", tmp_path / "o.json", "--method", "none"], capsys)
        if refused:
            assert code == 2 and f"frame number {frame} is out of range (must be below 2^53)" in err, err
        else:
            assert code == 0, err


def test_report_names_an_archive_not_its_temporary_folder(tmp_path, capsys, doc, private_tmpdir):
    text = json.dumps(doc).encode()
    a = _zip(tmp_path / "a.zip", {"x.json": text, "y.json": text})
    b = _zip(tmp_path / "b.zip", {"x.json": text, "z.json": text})
    code, _, err = run(["report", a, b, "--out", tmp_path / "r"], capsys)
    assert code == 2 and len(error_lines(err)) == 1 and "jarfix-tmp" not in err and str(private_tmpdir) not in err
    assert f"error: {b}: 1 file(s) of BEFORE are missing here (first y.json)" in err
    assert not (tmp_path / "r").exists()
    doc["annotations"][0]["id"] = 123456789  # paired by pose, and the note names the members, not the folder
    c = _zip(tmp_path / "c.zip", {"x.json": json.dumps(doc).encode(), "y.json": text})
    code, out, err = run(["report", a, c, "--out", tmp_path / "r"], capsys)
    assert code == 0 and "annotation ids differ" in out
    assert "jarfix-tmp" not in out + err and str(private_tmpdir) not in out + err


def test_a_member_name_too_long_to_unpack_gets_a_short_message_and_leaves_nothing(tmp_path, capsys, doc):
    import io

    text = json.dumps(doc).encode()
    with tarfile.open(tmp_path / "in.tar", "w") as t:
        info = tarfile.TarInfo("d/" * 2500 + "x.json")
        info.size = len(text)
        t.addfile(info, io.BytesIO(text))
    for args in (
        ["posetrack", tmp_path / "in.tar", tmp_path / "o.tar"],
        ["report", tmp_path / "in.tar", tmp_path / "in.tar", "--out", tmp_path / "r"],
    ):
        code, out, err = run(args, capsys)
        assert code == 2 and len(error_lines(err)) == 1 and len(err) < 500, err
        assert (
            err.startswith(f"jarfix: error: {tmp_path / 'in.tar'}:d/d/d/")
            and "/d/x.json: member name longer than" in err
            and "..." in err
        )
        assert sorted(p.name for p in tmp_path.iterdir()) == ["TMP", "in.tar"]


def test_keypoint_names_are_text_in_the_reports_plots(tmp_path, capsys, doc):
    """Matplotlib reads $...$ as mathtext, and a name that is no valid mathtext stopped the report."""
    names = doc["categories"][0]["keypoints"]
    doc["categories"][0]["keypoints"] = [f"{n}$\\bad{{$" for n in names]
    (tmp_path / "a.json").write_text(json.dumps(doc))
    code, _, err = run(["posetrack", tmp_path / "a.json", tmp_path / "o.json", "--report", tmp_path / "r"], capsys)
    assert code == 0, err
    assert "$\\bad{$" in (tmp_path / "r" / "report.html").read_text()  # in the tables, as written


# 6. ------------------------------------------------- limits on disk, memory and time for any input


def test_an_archive_that_unpacks_to_too_much_is_refused_before_unpacking(tmp_path, capsys, monkeypatch):
    """Members of 1 MiB skip the ratio check: their total is limited (by the archive's size, the
    free disk space, or --max-unpacked-mb), and so is their count."""
    src = _zip(tmp_path / "b.zip", {f"m{i}.json": bytes(1 << 20) for i in range(200)})

    def no_unpacking(*args, **kwargs):
        raise AssertionError("unpacked")

    with monkeypatch.context() as m:
        m.setattr(archives, "_extract", no_unpacking)
        code, _, err = run(["posetrack", src, tmp_path / "o.zip"], capsys)
        assert code == 2 and len(error_lines(err)) == 1 and "b.zip" in err and "--max-unpacked-mb" in err, err
        code, _, err = run(
            ["posetrack", src, tmp_path / "o.zip", "--max-ratio", "1e6", "--max-unpacked-mb", "100"], capsys
        )
        assert code == 2 and len(error_lines(err)) == 1 and "--max-unpacked-mb 100" in err, err
        code, _, err = run(["posetrack", src, tmp_path / "o.zip", "--max-members", "199"], capsys)
        assert code == 2 and len(error_lines(err)) == 1 and "--max-members 199" in err, err
        m.setattr(archives.shutil, "disk_usage", lambda path: shutil_usage(300 << 20))
        code, _, err = run(["posetrack", src, tmp_path / "o.zip", "--max-ratio", "1e6"], capsys)
        assert code == 2 and len(error_lines(err)) == 1 and "free disk space" in err, err
    assert sorted(p.name for p in tmp_path.iterdir()) == ["TMP", "b.zip"]
    # allowed, it is unpacked (and its members, zeros, are bad JSON)
    code, _, err = run(["posetrack", src, tmp_path / "o.zip", "--max-unpacked-mb", "200", "--quiet"], capsys)
    assert code == 2 and "b.zip:m0.json" in err


def shutil_usage(free: int):
    import shutil

    return shutil._ntuple_diskusage(free * 2, free, free)


def test_a_tar_of_too_many_members_is_refused_as_it_is_listed(tmp_path, capsys, doc):
    src = tmp_path / "in.tar"
    with tarfile.open(src, "w") as t:
        for i in range(30):
            info = tarfile.TarInfo(f"{i}.json")
            info.size = 2
            t.addfile(info, __import__("io").BytesIO(b"{}"))
    code, _, err = run(["posetrack", src, tmp_path / "o.tar", "--max-members", "20"], capsys)
    assert code == 2 and len(error_lines(err)) == 1 and "--max-members 20" in err and "in.tar" in err


def test_a_sparse_track_costs_its_poses_not_its_frame_span():
    """Any spacing of frames: every segment's frame grid is at most GRID_FRAMES_PER_POSE x its poses,
    and a segment within that is not split (every track under ../shared/data is)."""
    from jarfix.settings import GRID_FRAMES_PER_POSE

    rng = np.random.default_rng(5)
    for spacing in [
        rng.integers(1, 100, 3000),
        np.full(3000, 99),
        np.r_[np.ones(500, int), np.full(50, 60)],
        np.full(500, 4),
        rng.choice([1, 4, 40, 99, 5000], 2000),
    ]:
        frames = np.r_[0, np.cumsum(spacing)]
        starts = pipeline.segment_bounds(frames, DEFAULT_WINDOW)
        ends = np.r_[starts[1:], len(frames)]
        spans = frames[ends - 1] - frames[starts] + 1
        assert (spans <= GRID_FRAMES_PER_POSE * (ends - starts)).all()
        assert (np.diff(frames)[starts[1:] - 1] >= 1).all() and starts[0] == 0
        within = np.diff(frames)[np.setdiff1d(np.arange(len(frames) - 1), starts[1:] - 1)]
        assert (within < DEFAULT_WINDOW).all()
    assert pipeline.segment_bounds(np.arange(0, 400, 4), DEFAULT_WINDOW).tolist() == [0]  # PoseTrack's every 4th frame
    assert pipeline.segment_bounds(np.r_[np.arange(0, 40), 100 + np.arange(0, 40)], DEFAULT_WINDOW).tolist() == [0]


def _wide_track(path: Path, poses: int, step: int) -> Path:
    d = coco_video_doc(poses)
    for i, img in enumerate(d["images"]):
        img["frame_id"] = i * step
    path.write_text(json.dumps(d))
    return path


# the peak is this process's own (VmHWM): ru_maxrss keeps the high-water mark of the forked parent
# (pytest's, hundreds of MB by then) across the exec
MEASURED = """import re, resource, sys, time
from pathlib import Path
from jarfix.cli import main
start = time.monotonic()
code = main(sys.argv[1:])
status = Path("/proc/self/status")
hwm = re.search(r"VmHWM:\\s+(\\d+) kB", status.read_text()) if status.exists() else None
peak = int(hwm.group(1)) << 10 if hwm else resource.getrusage(resource.RUSAGE_SELF).ru_maxrss << 10
print(code, time.monotonic() - start, peak)
"""


def test_six_thousand_poses_99_frames_apart_take_seconds_and_little_memory(tmp_path):
    src = _wide_track(tmp_path / "wide.json", 6000, 99)
    done = subprocess.run(
        [sys.executable, "-c", MEASURED, "coco", str(src), str(tmp_path / "o.json"), "--jobs", "1", "--quiet"],
        capture_output=True,
        text=True,
        timeout=300,
    )
    code, seconds, peak = done.stdout.split()
    # memory, not time, is the check (the frame grid over the span took 3 GB for 3,000 poses); the time
    # goal (under 10 s) is measured by scripts/bench_memory.py, not here on a shared machine
    assert code == "0" and int(peak) < 500 << 20, (seconds, peak)


@pytest.mark.skipif(runner.available_cores() < 2 or not sys.platform.startswith("linux"), reason="needs 2 cores")
def test_sigterm_to_the_process_group_at_any_moment_ends_the_run(tmp_path, doc):
    """As ``timeout`` sends it: to the main process and its workers, at start-up, inside one large file's
    refinement (its workers idle) and inside its write; each ends the run within 5 s, 143, no debris."""
    big = _wide_track(tmp_path / "big.json", 6000, 1)
    tmp = tmp_path / "TMPDIR"
    tmp.mkdir()
    launcher = """import os, sys, time
from pathlib import Path
from jarfix.adapters import jsonio
from jarfix.decide import fix
mark, at = Path(sys.argv.pop(1)), sys.argv.pop(1)
real_propose, real_write = fix.propose, jsonio.write_text_atomic
def propose(*args, **kwargs):
    if at == "refine":
        mark.touch()
    return real_propose(*args, **kwargs)
def write(*args, **kwargs):
    if at == "write":
        mark.touch()
        time.sleep(30)
    return real_write(*args, **kwargs)
fix.propose, jsonio.write_text_atomic = propose, write
from jarfix.cli import main
sys.exit(main(sys.argv[1:]))
"""
    for n, at in enumerate(["start", "refine", "write"]):
        out, mark = tmp_path / f"o{n}", tmp_path / f"mark{n}"
        out.mkdir()
        p = subprocess.Popen(
            [
                sys.executable,
                "-c",
                launcher,
                str(mark),
                at,
                "coco",
                str(big),
                str(out / "o.json"),
                "--jobs",
                "2",
                "--quiet",
            ],
            start_new_session=True,
            env={**os.environ, "TMPDIR": str(tmp)},
            stdout=subprocess.DEVNULL,
            stderr=subprocess.PIPE,
        )
        deadline = time.monotonic() + 30
        while at != "start" and not mark.exists() and p.poll() is None and time.monotonic() < deadline:
            time.sleep(0.02)
        time.sleep(0.2)
        os.killpg(p.pid, signal.SIGTERM)
        try:
            code = p.wait(timeout=5)
        except subprocess.TimeoutExpired:
            os.killpg(p.pid, signal.SIGKILL)
            p.wait()
            pytest.fail(f"still running 5 s after a SIGTERM at {at}")
        assert code in (143, -signal.SIGTERM), (at, code, p.stderr.read())
        p.stderr.close()
        assert list(out.iterdir()) == [] and list(tmp.iterdir()) == [], at
        time.sleep(0.2)
        with pytest.raises(ProcessLookupError):  # its workers are gone too
            os.killpg(p.pid, 0)


def _server(reply: bytes | None):
    """A TCP server on 127.0.0.1 (a thread) that sends ``reply`` to whoever connects (None: an HTTP
    server, which waits for a request line); its address."""
    import http.server
    import socketserver
    import threading

    class Banner(socketserver.BaseRequestHandler):
        def handle(self):
            self.request.sendall(reply)
            time.sleep(10)

    server = (http.server.ThreadingHTTPServer if reply is None else socketserver.ThreadingTCPServer)(
        ("127.0.0.1", 0), http.server.SimpleHTTPRequestHandler if reply is None else Banner
    )
    server.daemon_threads = True
    threading.Thread(target=server.serve_forever, daemon=True).start()
    return server, f"tcp://127.0.0.1:{server.server_address[1]}"


@pytest.mark.parametrize("reply", [None, b"SSH-2.0-OpenSSH_9.6\r\n"], ids=["http", "banner"])
def test_a_dask_address_that_does_not_speak_dask_is_refused_in_seconds(tmp_path, capsys, doc, reply):
    pytest.importorskip("distributed")
    src = tmp_path / "a.json"
    src.write_text(json.dumps(doc))
    server, address = _server(reply)
    try:
        start = time.monotonic()
        code, _, err = run(["posetrack", src, tmp_path / "o.json", "--dask", address, "--quiet"], capsys)
        assert time.monotonic() - start < 15
    finally:
        server.shutdown()
        server.server_close()
    assert code == 2 and len(error_lines(err)) == 1 and address in err and "Traceback" not in err, err
    assert not (tmp_path / "o.json").exists()


def test_jobs_are_bounded_by_the_cores_under_dask_local_too(tmp_path, capsys, doc):
    src = tmp_path / "a.json"
    src.write_text(json.dumps(doc))
    code, _, err = run(
        ["posetrack", src, tmp_path / "o.json", "--dask", "local", "--jobs", str(runner.available_cores() + 1)], capsys
    )
    assert code == 2 and "core(s)" in err and len(error_lines(err)) == 1
    assert not (tmp_path / "o.json").exists()


def test_a_local_dask_clusters_scratch_space_is_inside_jarfixs_own_temporary_folder(
    tmp_path, capsys, doc, monkeypatch, private_tmpdir
):
    distributed = pytest.importorskip("distributed")
    from jarfix.batch import dask_engine

    seen = []
    real = distributed.LocalCluster

    def cluster(*args, **kwargs):
        seen.append(kwargs.get("local_directory"))
        return real(*args, **kwargs)

    monkeypatch.setattr(distributed, "LocalCluster", cluster)
    src = tmp_path / "a.json"
    src.write_text(json.dumps(doc))
    monkeypatch.setenv("TMPDIR", str(private_tmpdir))  # where dask puts its scratch space by default
    monkeypatch.setattr(dask_engine.housekeeping, "remove_stale", lambda root=None: [])
    code, _, err = run(["posetrack", src, tmp_path / "o.json", "--dask", "local", "--jobs", "1", "--quiet"], capsys)
    assert code == 0, err
    assert len(seen) == 1 and seen[0] and Path(seen[0]).name.startswith(housekeeping.PREFIX)
    assert Path(seen[0]).parent == private_tmpdir and not Path(seen[0]).exists()


LIMITED_FILE_SIZE = """import resource, signal, sys
from jarfix.cli import main
signal.signal(signal.SIGXFSZ, signal.SIG_IGN)  # a write beyond the limit fails (EFBIG), as on a full disk
limit = int(sys.argv.pop(1))
resource.setrlimit(resource.RLIMIT_FSIZE, (limit, limit))
sys.exit(main(sys.argv[1:]))
"""


def test_a_report_that_does_not_fit_names_its_file_and_leaves_no_part_of_it(tmp_path, doc):
    a, b, out = tmp_path / "a.json", tmp_path / "b.json", tmp_path / "r"
    a.write_text(json.dumps(doc))
    assert main(["posetrack", str(a), str(b), "--quiet"]) == 0
    done = subprocess.run(
        [sys.executable, "-c", LIMITED_FILE_SIZE, str(100_000), "report", str(a), str(b), "--out", str(out)],
        capture_output=True,
        text=True,
        timeout=120,
    )
    lines = error_lines(done.stderr)
    assert done.returncode == 2 and len(lines) == 1 and str(out / "changes.csv") in lines[0], done.stderr
    assert ".tmp" not in lines[0] and "Traceback" not in done.stderr
    assert not out.exists() or [p.name for p in out.iterdir()] == []  # neither a part of it nor a temporary file


def test_a_report_folder_that_cannot_be_written_is_found_before_the_work(tmp_path, capsys, doc, monkeypatch):
    src = tmp_path / "a.json"
    src.write_text(json.dumps(doc))

    def no_work(*args, **kwargs):
        raise AssertionError("the work was started")

    monkeypatch.setattr(pipeline, "refine_tracks", no_work)
    code, _, err = run(["posetrack", src, tmp_path / "o.json", "--report", src / "r"], capsys)
    assert code == 2 and len(error_lines(err)) == 1 and str(src / "r") in err, err
    assert sorted(p.name for p in tmp_path.iterdir()) == ["TMP", "a.json"]
    if os.geteuid() != 0:  # root writes into read-only folders
        ro = tmp_path / "ro"
        ro.mkdir()
        os.chmod(ro, 0o500)
        code, _, err = run(["posetrack", src, tmp_path / "o.json", "--report", ro / "r"], capsys)
        assert code == 2 and "Permission denied" in err
    jsonio.check_writable_folder(tmp_path / "new" / "r")  # the folders made for the check are removed again
    assert not (tmp_path / "new").exists()
