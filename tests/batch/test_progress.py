"""The progress bar of a run over many files: files, poses, rate and time left, on a terminal only."""

import io
import sys

import pytest
from conftest import write_videos

from jarfix import pipeline
from jarfix.batch import files, runner
from jarfix.cli import main


class Terminal(io.StringIO):
    def isatty(self):
        return True


@pytest.fixture
def folder(tmp_path):
    return write_videos(tmp_path / "in", 3, num_frames=20)


def test_bar_shows_files_poses_and_time_left(folder, tmp_path, monkeypatch):
    terminal = Terminal()
    monkeypatch.setattr(sys, "stderr", terminal)
    jobs = files.plan_jobs(folder, tmp_path / "out")
    options = runner.RunOptions("posetrack", pipeline.Settings(method="none"))
    poses = sum(o.counts.poses for o in runner.run(jobs, options, workers=1, progress=True))
    last = terminal.getvalue().replace("\r", "\n").strip().splitlines()[-1]
    assert last.startswith("files: 100%|") and f"3/3 files, {poses:,} poses" in last and "poses/s" in last
    assert last.endswith("<00:00]")  # elapsed<remaining


@pytest.mark.parametrize("terminal, quiet", [(False, False), (True, True)], ids=["not a terminal", "--quiet"])
def test_bar_is_quiet_off_a_terminal_and_under_quiet(folder, tmp_path, monkeypatch, capsys, terminal, quiet):
    stream = Terminal() if terminal else io.StringIO()
    monkeypatch.setattr(sys, "stderr", stream)
    code = main(
        ["posetrack", str(folder), str(tmp_path / "out"), "--method", "none", "--jobs", "1"]
        + (["--quiet"] if quiet else [])
    )
    assert code == 0 and stream.getvalue() == ""
