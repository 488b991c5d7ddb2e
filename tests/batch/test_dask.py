"""--dask: the run's tasks on a Dask cluster write what --jobs 1 writes, and report as a local run."""

import json
import subprocess
import sys

import pytest
from conftest import file_tree, people_document, run_cli, write_videos

from jarfix.batch import dask_engine, runner

distributed = pytest.importorskip(
    "distributed", reason="dask's distributed scheduler is not installed (pip install 'jarfix[dask]')"
)


@pytest.fixture(scope="module")
def cluster():
    with distributed.LocalCluster(n_workers=2, threads_per_worker=1, processes=True, dashboard_address=None) as c:
        yield c


def test_local_cluster_writes_what_one_process_writes(tmp_path, capsys):
    src = tmp_path / "in"
    write_videos(src / "sub", 6, num_frames=90)
    (src / "broken.json").write_text("{")
    got = {}
    for engine in (["--jobs", "1"], ["--dask", "local", "--jobs", "2"]):
        out = tmp_path / f"out{len(engine)}"
        code, stdout, stderr = run_cli(["posetrack", src, out, *engine], capsys)
        errors = [line for line in stderr.splitlines() if line.startswith("jarfix: error:")]
        got[len(engine)] = (code, stdout, errors, file_tree(out))
    assert got[2] == got[4]
    code, stdout, errors, written = got[4]
    assert code == 2 and len(errors) == 1 and "broken.json: invalid JSON" in errors[0]
    assert sorted(written) == [f"sub/v{seed}.json" for seed in range(6)] and "6 file(s)" in stdout


def test_cluster_shares_out_the_tracks_of_one_file_and_keeps_the_weights(cluster, tmp_path, capsys, monkeypatch):
    src = tmp_path / "people.json"
    src.write_text(json.dumps(people_document(6, num_frames=150)))
    monkeypatch.setattr(runner, "CHUNK_MIN_POSES", 100)  # this file is large enough to share out
    code, _, _ = run_cli(["posetrack", src, tmp_path / "one.json", "--jobs", "1"], capsys)
    assert code == 0
    address = cluster.scheduler_address
    with distributed.Client(address) as client:
        client.run(_forget_weights)
        code, _, stderr = run_cli(["posetrack", src, tmp_path / "dask.json", "--dask", address], capsys)
        assert code == 0, stderr
        assert (tmp_path / "dask.json").read_bytes() == (tmp_path / "one.json").read_bytes()
        first = client.run(_weights_id)
        assert any(v is not None for v in first.values())  # the workers ran the refiner
        run_cli(["posetrack", src, tmp_path / "again.json", "--dask", address], capsys)
        assert client.run(_weights_id) == first  # loaded once per worker, not once per task or run


def _forget_weights():
    from jarfix.refine import npmodel

    npmodel._DEFAULT.clear()


def _weights_id():
    from jarfix.refine import npmodel

    return {name: id(refiner) for name, refiner in npmodel._DEFAULT.items()} or None


def test_jobs_is_refused_for_a_remote_cluster(example_file, tmp_path, capsys):
    code, _, stderr = run_cli(
        ["posetrack", example_file, tmp_path / "o.json", "--dask", "tcp://127.0.0.1:1", "--jobs", "2"], capsys
    )
    assert code == 2 and "--jobs with --dask tcp://127.0.0.1:1" in stderr


def test_unreachable_scheduler_is_one_line(example_file, tmp_path, capsys, monkeypatch):
    monkeypatch.setattr(dask_engine, "CONNECT_TIMEOUT_S", 1)
    code, _, stderr = run_cli(["posetrack", example_file, tmp_path / "o.json", "--dask", "tcp://127.0.0.1:1"], capsys)
    assert code == 2 and "Traceback" not in stderr
    assert stderr.strip().startswith("jarfix: error: tcp://127.0.0.1:1: cannot reach the Dask scheduler")
    assert not (tmp_path / "o.json").exists()


def test_missing_extra_is_one_line(example_file, tmp_path, capsys, monkeypatch):
    monkeypatch.setitem(sys.modules, "distributed", None)
    code, _, stderr = run_cli(["posetrack", example_file, tmp_path / "o.json", "--dask", "local"], capsys)
    assert code == 2 and "pip install 'jarfix[dask]'" in stderr


def test_dask_is_imported_only_with_the_option(example_file, tmp_path):
    code = (
        "import sys; from jarfix.cli import main; "
        f"main(['posetrack', {str(example_file)!r}, {str(tmp_path / 'o.json')!r}, '--jobs', '1', '--quiet']); "
        "print(sorted(m for m in sys.modules if m.split('.')[0] in ('dask', 'distributed')))"
    )
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True)
    assert out.stdout.strip() == "[]"


def test_cluster_run_is_recorded_for_resume(cluster, tmp_path, capsys):
    src = write_videos(tmp_path / "in", 3)
    out = tmp_path / "out"
    assert run_cli(["posetrack", src, out, "--dask", cluster.scheduler_address], capsys)[0] == 0
    (out / "v1.json").unlink()
    code, stdout, _ = run_cli(["posetrack", src, out, "--resume", "--jobs", "1"], capsys)
    assert code == 0 and "resume: 2 file(s) skipped" in stdout and "1 done now (1 of them redone" in stdout
