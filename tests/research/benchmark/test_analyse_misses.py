"""scripts/analyse_misses.py on Bonn sparse (../shared/data): every miss is counted once, by one reason."""

from __future__ import annotations

import re
import sys

from tests.conftest import ROOT, run_script

sys.path.insert(0, str(ROOT / "scripts"))
import analyse_misses as misses  # noqa: E402


def test_side_names_give_the_limb_part():
    assert (
        misses.part("left_knee") == "knee" and misses.part("right_wrist") == "wrist" and misses.part("nose") == "nose"
    )


def test_the_counts_add_up_on_bonn_sparse(shared_data):
    out = run_script("analyse_misses.py", "--set", "bonn-sparse", "--seeds", "1", "--data", shared_data)
    total, missed = map(int, re.search(r"(\d+) corrupted frames, (\d+) missed", out).groups())
    assert 0 < missed < total
    rows = re.findall(
        r"^\| (displace|swap|snap) \| (middle|track end) \| (\d+) \| (\d+) \|((?: \d+ \|){4})$", out, re.M
    )
    assert len(rows) == 6
    assert sum(int(r[2]) for r in rows) == total and sum(int(r[3]) for r in rows) == missed
    for *_, m, reasons in rows:
        assert sum(int(n) for n in reasons.replace("|", " ").split()) == int(m)
    swap_missed = sum(int(r[3]) for r in rows if r[0] == "swap")
    swap_short = sum(int(r[4].replace("|", " ").split()[3]) for r in rows if r[0] == "swap")
    listed = int(re.search(r"missed swaps in tracks long enough to judge, (\d+) frames", out).group(1))
    assert listed == swap_missed - swap_short
