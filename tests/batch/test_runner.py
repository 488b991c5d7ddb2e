import json
import multiprocessing

import numpy as np
import pytest
from conftest import people_document

from jarfix import pipeline
from jarfix.adapters import posetrack
from jarfix.batch import files, runner


@pytest.fixture
def tracks_file(tmp_path):
    path = tmp_path / "people.json"
    path.write_text(json.dumps(people_document(6, num_frames=150)))
    return path


def test_chunks_give_what_one_go_gives(tracks_file, monkeypatch):
    whole, chunked = posetrack.read(tracks_file).tracks, posetrack.read(tracks_file).tracks
    assert len(whole) == 6
    want = pipeline.refine_tracks(whole, pipeline.Settings())
    monkeypatch.setattr(runner, "CHUNK_POSES", 200)  # about one track per chunk
    got = runner.refine_in_chunks(chunked, pipeline.Settings(), progress=True)
    assert [r.keypoints_changed for r in got] == [r.keypoints_changed for r in want]
    for a, b in zip(whole, chunked):
        np.testing.assert_allclose(a.keypoints, b.keypoints, atol=1e-3)
        assert (a.reason == b.reason).all()


@pytest.mark.skipif("fork" not in multiprocessing.get_all_start_methods(), reason="needs fork")
def test_tracks_shared_out_to_workers_come_back(tracks_file):
    whole, shared = posetrack.read(tracks_file).tracks, posetrack.read(tracks_file).tracks
    want = pipeline.refine_tracks(whole, pipeline.Settings())
    with multiprocessing.get_context("fork").Pool(2) as pool:
        got = runner.refine_in_chunks(shared, pipeline.Settings(), pool=pool, workers=2)
    assert [(r.track_id, r.keypoints_changed) for r in got] == [(r.track_id, r.keypoints_changed) for r in want]
    for a, b in zip(whole, shared):
        np.testing.assert_allclose(a.keypoints, b.keypoints, atol=1e-3)
        assert (a.reason == b.reason).all()


class _RecordingPool:
    """An engine's pool (``imap`` and ``workers``) that runs in this process, in the order given."""

    workers = 2

    def __init__(self):
        self.handed_out = []

    def imap(self, fn, batches):
        for batch in batches:
            self.handed_out.append([job.name for job in batch])
            yield fn(batch)


def test_workers_take_the_largest_batches_first_and_each_outcome_comes_as_its_batch_finishes(tmp_path, monkeypatch):
    folder = tmp_path / "in"
    folder.mkdir()
    for i, frames in enumerate([12, 40, 20, 60, 8, 30]):
        (folder / f"{i}.json").write_text(json.dumps(people_document(2, num_frames=frames)))
    jobs = files.plan_jobs(folder, tmp_path / "out")
    monkeypatch.setattr(runner, "FILES_PER_BATCH", 1)
    pool = _RecordingPool()
    outcomes = list(
        runner.run(jobs, runner.RunOptions("posetrack", pipeline.Settings(method="none")), pool=pool, progress=False)
    )
    assert [o.name for o in outcomes] == [names[0] for names in pool.handed_out]  # as they finished
    assert sorted(o.name for o in outcomes) == sorted(j.name for j in jobs)
    assert all(o.error is None for o in outcomes)
    sizes = [(folder / names[0]).stat().st_size for names in pool.handed_out]
    assert sorted(sizes, reverse=True) == sizes and len(sizes) == 6
