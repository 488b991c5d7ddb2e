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


class _ChunkCountingPool:
    """A fork pool that records the poses of each chunk it is handed."""

    def __init__(self, pool):
        self.pool, self.poses = pool, []

    def imap(self, fn, chunks):
        chunks = list(chunks)
        self.poses = [sum(len(t) for t in chunk) for chunk in chunks]
        return self.pool.imap(fn, chunks)


def _same_suggestions(a, b) -> bool:
    """The same suggestions, and confidences within 1e-6 (the refiner's batch sums them in another order)."""
    if a.trust is None or b.trust is None:
        return a.trust is b.trust is a.suggested is b.suggested is None
    return (
        np.array_equal(a.suggested, b.suggested, equal_nan=True)
        and np.array_equal(a.suggested_reason, b.suggested_reason)
        and np.allclose(a.trust, b.trust, atol=1e-6, equal_nan=True)
    )


@pytest.mark.skipif("fork" not in multiprocessing.get_all_start_methods(), reason="needs fork")
def test_a_file_in_many_small_chunks_shared_out_gives_what_one_process_gives(tracks_file, monkeypatch):
    whole, shared = posetrack.read(tracks_file).tracks, posetrack.read(tracks_file).tracks
    want = pipeline.refine_tracks(whole, pipeline.Settings())
    assert any(t.suggested is not None for t in whole)
    monkeypatch.setattr(runner, "CHUNK_POSES", 200)  # more chunks than CHUNKS_PER_WORKER per worker
    monkeypatch.setattr(runner, "CHUNKS_PER_WORKER", 1)
    arrays = [t.keypoints for t in shared]
    with multiprocessing.get_context("fork").Pool(2) as pool:
        counting = _ChunkCountingPool(pool)
        got = runner.refine_in_chunks(shared, pipeline.Settings(), pool=counting, workers=2)
    assert len(counting.poses) >= 5 and max(counting.poses) <= 2 * 200 and sum(counting.poses) == 900
    assert got == want
    for a, b, array in zip(whole, shared, arrays):
        assert b.keypoints is array  # written into the track's own array
        assert np.array_equal(a.keypoints, b.keypoints) and np.array_equal(a.reason, b.reason)
        assert _same_suggestions(a, b)


@pytest.mark.skipif("fork" not in multiprocessing.get_all_start_methods(), reason="needs fork")
@pytest.mark.parametrize("shared_out", [False, True])
def test_suggestions_left_out_where_not_wanted_change_nothing_else(tracks_file, shared_out):
    whole, lean = posetrack.read(tracks_file).tracks, posetrack.read(tracks_file).tracks
    want = pipeline.refine_tracks(whole, pipeline.Settings())
    with multiprocessing.get_context("fork").Pool(2) as pool:
        got = runner.refine_in_chunks(
            lean, pipeline.Settings(), pool=pool if shared_out else None, workers=2, suggestions=False
        )
    assert got == want and sum(r.suggestions for r in got) > 0  # still counted
    for a, b in zip(whole, lean):
        assert b.suggested is b.suggested_reason is b.trust is None
        assert np.array_equal(a.keypoints, b.keypoints) and np.array_equal(a.reason, b.reason)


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
