"""Bulk runs of the CLI on a real folder (docs/speed.md, "Large runs"):

- ``resume``: one clean run; then, for SIGINT and SIGKILL, a run stopped in the middle (once
  --stop-at output files exist, so mostly while a batch is being written) and resumed with
  --resume: byte-identical to the clean run? how many files did it skip and redo?
- ``speed``: --jobs 1, --jobs 2 and --dask local with 1, 2 and 4 workers on the same folder, in
  rounds whose order rotates (the machine is shared: compare within a round), each output checked
  byte for byte against --jobs 1.
- ``million``: one run over a large folder (scripts/make_bulk_folder.py) to the end, with the peak
  memory (RSS) of all its processes together, polled.

Usage: python scripts/bench_bulk.py resume|speed|million [--folder DIR] [--work DIR] [--rounds N]
(needs psutil, which jarfix[dask] brings).
"""

from __future__ import annotations

import argparse
import json
import os
import shutil
import signal
import statistics
import subprocess
import sys
import threading
import time
from pathlib import Path

import psutil

from jarfix.batch import resume

ROOT = Path(__file__).resolve().parents[1]
PENN = ROOT.parent / "shared/data/penn_action/dev"
CLI = [sys.executable, "-m", "jarfix.cli", "coco"]
ENV = {**os.environ, "OMP_NUM_THREADS": "1", "PYTHONPATH": str(ROOT)}
ENGINES = {
    "--jobs 1": ["--jobs", "1"],
    "--jobs 2": ["--jobs", "2"],
    "--dask local --jobs 1": ["--dask", "local", "--jobs", "1"],
    "--dask local --jobs 2": ["--dask", "local", "--jobs", "2"],
    "--dask local --jobs 4": ["--dask", "local", "--jobs", "4"],
}


class MemoryPoll:
    """The peak over time of the summed RSS of a process and all its descendants (polled), and the
    largest single process."""

    def __init__(self, pid: int, every_s: float = 0.2):
        self.root, self.every_s = psutil.Process(pid), every_s
        self.peak_total = self.peak_single = 0
        self.processes = 0
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._poll, daemon=True)
        self._thread.start()

    def _poll(self) -> None:
        while not self._stop.is_set():
            try:
                procs = [self.root] + self.root.children(recursive=True)
            except psutil.NoSuchProcess:
                return
            rss = []
            for p in procs:
                try:
                    rss.append(p.memory_info().rss)
                except psutil.NoSuchProcess:
                    pass
            self.peak_total = max(self.peak_total, sum(rss))
            self.peak_single = max(self.peak_single, max(rss, default=0))
            self.processes = max(self.processes, len(rss))
            self._stop.wait(self.every_s)

    def stop(self) -> dict:
        self._stop.set()
        self._thread.join()
        return {
            "peak_all_processes_MB": self.peak_total / 2**20,
            "peak_one_process_MB": self.peak_single / 2**20,
            "processes": self.processes,
        }


def cli(src: Path, out: Path, extra: list[str]) -> dict:
    t0 = time.perf_counter()
    proc = subprocess.Popen(
        CLI + [str(src), str(out), *extra], env=ENV, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True
    )
    poll = MemoryPoll(proc.pid)
    stdout, stderr = proc.communicate()
    return {
        "seconds": time.perf_counter() - t0,
        "exit": proc.returncode,
        "stdout": stdout,
        "stderr": stderr,
        **poll.stop(),
    }


def tree(folder: Path) -> dict[str, bytes]:
    return {p.relative_to(folder).as_posix(): p.read_bytes() for p in sorted(folder.rglob("*")) if p.is_file()}


def recorded(out: Path) -> int:
    path = resume.sidecar_path(out)
    return len(resume.read_entries(path)) if path.exists() else 0


def outputs_present(out: Path) -> int:
    return sum(1 for _ in out.rglob("*.json")) if out.exists() else 0


def _default_sigint():
    signal.signal(signal.SIGINT, signal.SIG_DFL)  # a job started in the background inherits SIGINT ignored


def stopped_run(src: Path, out: Path, sig: signal.Signals, stop_at: int, extra: list[str]) -> dict:
    """A run sent ``sig`` once ``stop_at`` of its output files exist (SIGKILL: to its whole process
    group, as a batch system kills a job)."""
    t0 = time.perf_counter()
    proc = subprocess.Popen(
        CLI + [str(src), str(out), "--quiet", *extra],
        env=ENV,
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        start_new_session=True,
        preexec_fn=_default_sigint,
    )
    while outputs_present(out) < stop_at and proc.poll() is None:
        time.sleep(0.005)
    os.killpg(proc.pid, sig) if sig == signal.SIGKILL else proc.send_signal(sig)
    proc.communicate()
    return {
        "exit": proc.returncode,
        "seconds_before_stop": time.perf_counter() - t0,
        "recorded": recorded(out),
        "outputs_present": outputs_present(out),
    }


def resume_bench(args) -> list[dict]:
    src, work = Path(args.folder), Path(args.work)
    clean = work / "clean"
    shutil.rmtree(work, ignore_errors=True)
    work.mkdir(parents=True)
    files = len(list(src.rglob("*.json")))
    ref = cli(src, clean, ["--jobs", str(args.jobs)])
    print(f"clean run: {ref['seconds']:.1f} s, {ref['stdout'].splitlines()[0]}", flush=True)
    rows = []
    for sig in (signal.SIGINT, signal.SIGKILL):
        out = work / sig.name
        stop = stopped_run(src, out, sig, args.stop_at or files // 2, ["--jobs", str(args.jobs)])
        again = cli(src, out, ["--jobs", str(args.jobs), "--resume"])
        summary = next(line for line in again["stdout"].splitlines() if line.startswith("resume:"))
        row = {
            "signal": sig.name,
            "files": files,
            **stop,
            "resumed_seconds": again["seconds"],
            "resume_summary": summary,
            "summary_as_clean": again["stdout"].splitlines()[0] == ref["stdout"].splitlines()[0],
            "byte_identical": tree(out) == tree(clean),
            "exit_resumed": again["exit"],
        }
        rows.append(row)
        print(json.dumps(row), flush=True)
    return rows


def speed_bench(args) -> list[dict]:
    src, work = Path(args.folder), Path(args.work)
    shutil.rmtree(work, ignore_errors=True)
    work.mkdir(parents=True)
    names = list(ENGINES)
    times = {n: [] for n in names}
    reference = None
    for r in range(args.rounds):
        order = names[r % len(names) :] + names[: r % len(names)]
        for name in order:
            out = work / name.replace(" ", "_").replace("-", "")
            shutil.rmtree(out, ignore_errors=True)
            run = cli(src, out, ENGINES[name] + ["--quiet"])
            assert run["exit"] == 0, run["stderr"]
            got = {k: v for k, v in tree(out).items()}
            if reference is None and name == "--jobs 1":
                reference = got
            same = None if reference is None else got == reference
            times[name].append(run["seconds"])
            print(
                f"round {r} {name}: {run['seconds']:.2f} s, peak all processes {run['peak_all_processes_MB']:.0f} MB, "
                f"identical to --jobs 1: {same}",
                flush=True,
            )
    rows = [{"engine": n, "seconds": times[n], "median_s": statistics.median(times[n])} for n in names]
    for row in rows:
        print(json.dumps(row), flush=True)
    return rows


def million_bench(args) -> dict:
    src, out = Path(args.folder), Path(args.work) / "out"
    shutil.rmtree(out, ignore_errors=True)
    run = cli(src, out, ["--jobs", str(args.jobs)])
    row = {k: v for k, v in run.items() if k != "stderr"}
    row["stderr_tail"] = run["stderr"][-500:]
    print(json.dumps(row), flush=True)
    return row


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("what", choices=("resume", "speed", "million"))
    parser.add_argument("--folder", default=str(PENN))
    parser.add_argument("--work", default="/tmp/jarfix-bench-bulk", help="where the outputs go (outside the repo)")
    parser.add_argument("--jobs", type=int, default=2)
    parser.add_argument("--stop-at", type=int, help="resume: stop once this many files are recorded (default: half)")
    parser.add_argument("--rounds", type=int, default=3)
    parser.add_argument("--json", help="write the rows here")
    args = parser.parse_args()
    rows = {"resume": resume_bench, "speed": speed_bench, "million": million_bench}[args.what](args)
    if args.json:
        Path(args.json).write_text(json.dumps(rows, indent=1))


if __name__ == "__main__":
    main()
