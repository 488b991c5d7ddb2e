"""scripts/analyse_track_ends.py: the reasons for misses, and the script on Bonn sparse (../shared/data)."""

from __future__ import annotations

import re
import sys

import numpy as np

from tests.conftest import ROOT, run_script

sys.path.insert(0, str(ROOT / "scripts"))
import analyse_track_ends as ends  # noqa: E402


def test_a_missed_frame_is_put_down_to_its_still_wrong_keypoints():
    wrong = np.array([True, False])
    assert ends.miss_reason(np.array([2, 0]), np.array([True, False]), wrong) == "replaced, but more than 10 % off"
    assert ends.miss_reason(np.array([1, 2]), np.array([True, True]), wrong) == "a candidate, not replaced"
    assert ends.miss_reason(np.array([1, 2]), np.array([False, True]), wrong) == "never a candidate"


def test_the_counts_add_up_on_bonn_sparse(shared_data):
    out = run_script("analyse_track_ends.py", "--set", "bonn-sparse", "--seeds", "1", "--data", shared_data)
    corrupted, missed = map(int, re.search(r"(\d+) corrupted frames at track ends, (\d+) missed", out).groups())
    assert 0 < missed < corrupted
    rows = re.findall(r"^\| (replaced, but|never a|a candidate)[^|]*\|(.*)\| (\d+) \|$", out, re.M)
    assert sum(int(total) for *_, total in rows) == missed
    replaced = int(re.search(r"(\d+) corrupted keypoint-frames replaced", out).group(1))
    both, jar_only, other_only, neither = map(
        int, re.search(r"both right (\d+), JAR's only (\d+), the other only (\d+), neither (\d+)", out).groups()
    )
    assert both + jar_only + other_only + neither == replaced
    jar_row = float(re.search(r"^\| JAR's \| ([\d.]+) \|", out, re.M).group(1))
    assert jar_row == round(100 * (both + jar_only) / replaced, 1)
