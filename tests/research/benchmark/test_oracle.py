import copy
import json

import numpy as np

from jarfix.adapters import posetrack
from jarfix.research.benchmark.example import make_document
from jarfix.research.benchmark.oracle import replacement_oracle
from jarfix.settings import Settings
from jarfix.tracks import track_size


def test_replacement_oracle_changes_only_the_corrupted_keypoints_and_restores_them(tmp_path):
    path = tmp_path / "clean.json"
    path.write_text(json.dumps(make_document(seed=1, sparse=False, errors=False)))
    tracks = posetrack.read(path).tracks
    wrist = tracks[0].layout.names.index("left_wrist")
    corrupted, bad = [], []
    for t in tracks:
        c = np.zeros(t.mask.shape, bool)
        c[-4:, wrist] = True  # the wrist wrong in the track's last 4 frames (all annotated)
        corrupted.append(c)
        b = copy.copy(t)
        b.keypoints = t.keypoints.copy()
        b.keypoints[-4:, wrist, :2] += [70.0, -50.0]
        bad.append(b)
    for settings in (Settings(), Settings(skeleton_gap=0)):
        outs = replacement_oracle(bad, corrupted, settings)
        for t, b, c, out in zip(tracks, bad, corrupted, outs):
            np.testing.assert_array_equal(out[~c], b.xy[~c])
            error = np.linalg.norm(out[c] - t.xy[c], axis=-1) / track_size(t)
            assert error.max() < (0.05 if settings.skeleton_gap else 0.15)  # corrupted by 0.3-0.4 of the size
    # the wrist goes on with its elbow: nearer than the keypoint held at its offset from the torso
    skeleton = replacement_oracle(bad, corrupted, Settings())[0][-4:, wrist]
    held = replacement_oracle(bad, corrupted, Settings(skeleton_gap=0))[0][-4:, wrist]
    truth = tracks[0].xy[-4:, wrist]
    assert np.linalg.norm(skeleton - truth, axis=-1).mean() < np.linalg.norm(held - truth, axis=-1).mean()
