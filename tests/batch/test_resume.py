"""--resume: a run killed part-way (SIGINT, SIGKILL), resumed, writes what one clean run writes and
redoes only the files it had not finished; a changed input, setting or output redoes that file."""

import json
import os
import re
import signal
import subprocess
import sys
import time
import zipfile

import pytest
from conftest import ROOT, file_tree, make_example, run_cli, write_videos

import jarfix
from jarfix.batch import resume

FILES = 96  # 3 batches of 32 in one process: a kill after the first leaves two to resume
CMD = [sys.executable, "-m", "jarfix.cli", "posetrack"]


def entries(manifest):
    return len(resume.read_entries(manifest)) if manifest.exists() else 0


def resume_counts(stdout):
    """(skipped, done now, redone) from the summary."""
    m = re.search(r"^resume: (\d+) file\(s\) skipped .*?, (\d+) done now \((\d+) of them redone", stdout, re.M)
    return tuple(int(g) for g in m.groups())


@pytest.fixture(scope="module")
def folder(tmp_path_factory):
    """A synthetic folder (in/) and one clean run of it (clean/)."""
    base = tmp_path_factory.mktemp("resume")
    src = base / "in"
    for seed in range(FILES):
        path = src / f"part{seed % 3}" / f"video{seed:03d}.json"
        path.parent.mkdir(parents=True, exist_ok=True)
        path.write_text(json.dumps(make_example.make_document(seed=seed, num_frames=20, sparse=False)))
    subprocess.run(CMD + [str(src), str(base / "clean"), "--jobs", "1", "--quiet"], check=True, env=_env())
    return base


def _env():
    return {**os.environ, "OMP_NUM_THREADS": "1", "PYTHONPATH": str(ROOT)}


def _default_sigint():
    signal.signal(signal.SIGINT, signal.SIG_DFL)  # a job started in the background inherits SIGINT ignored


def _interrupt(src, out, sig, jobs):
    """Start a run, and send ``sig`` once the manifest records a first finished file; return how many
    files it had recorded when it ended."""
    manifest = resume.sidecar_path(out)
    proc = subprocess.Popen(
        CMD + [str(src), str(out), "--jobs", str(jobs), "--quiet"],
        env=_env(),
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        start_new_session=True,
        preexec_fn=_default_sigint,
    )
    deadline = time.monotonic() + 300
    while entries(manifest) == 0 and proc.poll() is None and time.monotonic() < deadline:
        time.sleep(0.01)
    if sig == signal.SIGKILL:
        os.killpg(proc.pid, sig)  # the job and its workers, as a batch system kills a job
    else:
        proc.send_signal(sig)  # Ctrl-C
    _, stderr = proc.communicate(timeout=120)
    assert proc.returncode == (-9 if sig == signal.SIGKILL else 130), stderr
    return entries(manifest)


@pytest.mark.parametrize("sig, jobs", [(signal.SIGINT, 1), (signal.SIGKILL, 2)], ids=["SIGINT", "SIGKILL"])
def test_interrupted_run_resumed_gives_the_clean_output(folder, capsys, sig, jobs):
    out = folder / f"out_{sig.name}"
    finished = _interrupt(folder / "in", out, sig, jobs)
    assert 0 < finished < FILES, "the run should have been stopped part-way"
    code, stdout, _ = run_cli(["posetrack", folder / "in", out, "--resume", "--jobs", jobs], capsys)
    assert code == 0
    assert resume_counts(stdout) == (finished, FILES - finished, 0)
    assert f"{FILES} file(s)" in stdout
    assert file_tree(out) == file_tree(folder / "clean")  # byte for byte, and no temporary file left behind
    # and once more: everything is skipped
    code, stdout, _ = run_cli(["posetrack", folder / "in", out, "--resume"], capsys)
    assert resume_counts(stdout) == (FILES, 0, 0)


@pytest.fixture
def small(tmp_path):
    return write_videos(tmp_path / "in", 3)


def test_changed_input_setting_output_or_version_redo_their_files(small, tmp_path, capsys, monkeypatch):
    out = tmp_path / "out"
    assert run_cli(["posetrack", small, out, "--jobs", "1"], capsys)[0] == 0

    doc = json.loads((small / "v1.json").read_text())
    doc["annotations"][3]["keypoints"][0] += 40.0  # a new wrong keypoint
    (small / "v1.json").write_text(json.dumps(doc))
    code, stdout, _ = run_cli(["posetrack", small, out, "--jobs", "1", "--resume"], capsys)
    assert resume_counts(stdout) == (2, 1, 1)
    clean = tmp_path / "clean"
    run_cli(["posetrack", small, clean, "--jobs", "1"], capsys)
    assert file_tree(out) == file_tree(clean)

    (out / "v0.json").write_text("{}")  # an output modified since
    (out / "v2.json").unlink()  # and one gone
    code, stdout, _ = run_cli(["posetrack", small, out, "--jobs", "1", "--resume"], capsys)
    assert resume_counts(stdout) == (1, 2, 2) and file_tree(out) == file_tree(clean)

    code, stdout, _ = run_cli(["posetrack", small, out, "--jobs", "1", "--resume", "--smooth-cap", "0.05"], capsys)
    assert resume_counts(stdout) == (0, 3, 3)
    code, stdout, _ = run_cli(["posetrack", small, out, "--jobs", "1", "--resume", "--smooth-cap", "0.05"], capsys)
    assert resume_counts(stdout) == (3, 0, 0)

    code, stdout, _ = run_cli(
        ["posetrack", small, out, "--jobs", "1", "--resume", "--smooth-cap", "0.05", "--profile", "detector"], capsys
    )
    assert resume_counts(stdout) == (0, 3, 3)
    code, stdout, _ = run_cli(["posetrack", small, out, "--jobs", "1", "--resume", "--smooth-cap", "0.05"], capsys)
    assert resume_counts(stdout) == (0, 3, 3)  # back to the profile chosen from the files

    monkeypatch.setattr(jarfix, "__version__", "99.0")
    code, stdout, _ = run_cli(["posetrack", small, out, "--jobs", "1", "--resume", "--smooth-cap", "0.05"], capsys)
    assert resume_counts(stdout) == (0, 3, 3)


def test_summary_of_a_resumed_run_is_the_clean_one(small, tmp_path, capsys):
    out = tmp_path / "out"
    _, clean, _ = run_cli(["posetrack", small, out, "--jobs", "1"], capsys)
    (out / "v1.json").unlink()
    _, resumed, _ = run_cli(["posetrack", small, out, "--jobs", "1", "--resume"], capsys)
    assert [line for line in resumed.splitlines() if not line.startswith("resume:")] == clean.splitlines()


def test_torn_manifest_line_is_ignored_and_that_file_redone(small, tmp_path, capsys):
    out = tmp_path / "out"
    run_cli(["posetrack", small, out, "--jobs", "1"], capsys)
    manifest = resume.sidecar_path(out)
    lines = manifest.read_text().splitlines(keepends=True)
    manifest.write_text("".join(lines[:2]) + lines[2][:40])  # killed while writing the third entry
    code, stdout, _ = run_cli(["posetrack", small, out, "--jobs", "1", "--resume"], capsys)
    assert resume_counts(stdout) == (2, 1, 0)
    assert len(manifest.read_text().splitlines()) == 3  # rewritten whole, no torn line kept


def test_single_file_resumes_with_a_sidecar_and_failures_leave_nothing(example_file, tmp_path, capsys):
    out = tmp_path / "o" / "video.json"
    run_cli(["posetrack", example_file, out], capsys)
    sidecar = out.parent / ".video.json.jarfix-manifest.jsonl"
    assert sorted(p.name for p in out.parent.iterdir()) == [sidecar.name, "video.json"]
    code, stdout, _ = run_cli(["posetrack", example_file, out, "--resume"], capsys)
    assert code == 0 and resume_counts(stdout) == (1, 0, 0)
    bad = tmp_path / "bad.json"
    bad.write_text("{")
    code, _, _ = run_cli(["posetrack", bad, tmp_path / "b" / "bad.json", "--resume"], capsys)
    assert code == 2 and not (tmp_path / "b").exists()


def test_archive_keeps_finished_members_until_it_is_written(tmp_path, capsys, example_doc):
    members = {f"v/m{i}.json": json.dumps(make_example.make_document(seed=i, num_frames=30)) for i in range(4)}
    members["README.txt"] = "kept"

    def archive(path, broken):
        with zipfile.ZipFile(path, "w") as z:
            for name, text in members.items():
                z.writestr(name, "{" if name == broken else text)

    src, out = tmp_path / "in.zip", tmp_path / "out.zip"
    archive(src, broken="v/m2.json")
    code, _, stderr = run_cli(["posetrack", src, out], capsys)
    assert code == 2 and "m2.json" in stderr and not out.exists()
    work = tmp_path / "out.zip.partial"
    assert sorted(p.relative_to(work / "out").as_posix() for p in (work / "out").rglob("*.json")) == [
        "v/m0.json",
        "v/m1.json",
        "v/m3.json",
    ]

    archive(src, broken=None)  # the member fixed
    code, stdout, _ = run_cli(["posetrack", src, out, "--resume"], capsys)
    assert code == 0 and resume_counts(stdout) == (3, 1, 0)
    assert not work.exists()
    clean = tmp_path / "clean.zip"
    run_cli(["posetrack", src, clean], capsys)
    with zipfile.ZipFile(out) as a, zipfile.ZipFile(clean) as b:
        assert sorted(a.namelist()) == sorted(b.namelist()) == sorted(members)
        assert all(a.read(n) == b.read(n) for n in a.namelist())

    code, stdout, _ = run_cli(["posetrack", src, out, "--resume"], capsys)  # the archive itself is done
    assert code == 0 and resume_counts(stdout) == (4, 0, 0) and not work.exists()


@pytest.mark.parametrize(
    "extra, expected",
    [
        (["--in-place"], "--resume needs an output apart from the input"),
        (["--report", "rep"], "--resume cannot write --report"),
    ],
)
def test_resume_refuses_what_it_cannot_keep(small, tmp_path, capsys, extra, expected):
    out = [] if "--in-place" in extra else [tmp_path / "out"]
    code, _, stderr = run_cli(["posetrack", small, *out, "--resume", *extra], capsys)
    assert code == 2 and expected in stderr and "Traceback" not in stderr


def test_a_file_is_recorded_as_soon_as_it_is_done_whatever_order_the_batches_finish_in(tmp_path, capsys, monkeypatch):
    from jarfix.batch import runner, runs

    src = tmp_path / "in"
    src.mkdir()
    for seed, frames in enumerate([8, 30, 12, 16]):  # video1 is the largest: a worker takes it first
        (src / f"video{seed}.json").write_text(
            json.dumps(make_example.make_document(seed=seed, num_frames=frames, sparse=False))
        )

    class StoppedAfterTheFirstBatch:
        """A pool of two workers that finishes the first batch it hands out, then is stopped (Ctrl-C)."""

        workers = 2

        def imap(self, fn, batches):
            yield fn(next(iter(batches)))
            raise KeyboardInterrupt

    monkeypatch.setattr(
        runs,
        "_engine",
        lambda jobs, options, args: runner.run(jobs, options, pool=StoppedAfterTheFirstBatch(), progress=False),
    )
    out = tmp_path / "out"
    code, _, _ = run_cli(["posetrack", src, out, "--quiet"], capsys)
    assert code == 130
    assert list(resume.read_entries(resume.sidecar_path(out))) == ["video1.json"]
    monkeypatch.undo()
    code, stdout, _ = run_cli(["posetrack", src, out, "--jobs", "1", "--resume"], capsys)
    assert code == 0 and resume_counts(stdout)[:2] == (1, 3)
