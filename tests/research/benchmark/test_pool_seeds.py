"""scripts/pool_seeds.py: bench.py outputs of several seeds pooled per set, with Wilson intervals."""

from __future__ import annotations

import sys

import pytest

from tests.conftest import ROOT, run_script

sys.path.insert(0, str(ROOT / "scripts"))
import pool_seeds  # noqa: E402

HEADER = "| set | method | displace | swap | snap | run 1 | run 2 | run 3-4 | run 5-8 | run 3+ | track end | middle |"


def bench_output(corrupted: list[int], restored: list[float], restored_all: float, damage: float) -> str:
    """A bench.py --markdown output with one set: (corrupted frames) and jar rows of the breakdown."""
    row = lambda method, values: f"| penn | {method} | " + " | ".join(str(v) for v in values) + " |"  # noqa: E731
    return "\n".join(
        [
            "### outliers",
            "",
            "| set | method | restored_% | damage_% |",
            "|---|---|---|---|",
            f"| penn | jar | {restored_all} | {damage} |",
            "| penn | none | 0.0 | 0.0 |",
            "",
            "### breakdown",
            "",
            HEADER,
            "|" + "---|" * 12,
            row("(corrupted frames)", corrupted),
            row("jar", restored),
            "",
        ]
    )


def test_wilson_interval_matches_the_textbook_values():
    lo, hi = pool_seeds.wilson(5, 10)
    assert lo == pytest.approx(23.66, abs=0.01) and hi == pytest.approx(76.34, abs=0.01)
    lo, hi = pool_seeds.wilson(50, 50)
    assert hi == pytest.approx(100.0) and lo == pytest.approx(92.87, abs=0.01)


def test_seeds_are_pooled_by_frames_not_by_averaging_shares(tmp_path):
    # seed A: 10 end frames, 5 restored (50 %); seed B: 90 end frames, 90 restored (100 %): pooled 95 %, not 75 %
    a = bench_output([4, 3, 3, 1, 1, 4, 4, 8, 10, 90], [50, 50, 50, 50, 50, 50, 50, 50, 50, 100], 95.0, 0.2)
    b = bench_output([30, 30, 30, 10, 10, 40, 40, 80, 90, 10], [100] * 10, 100.0, 0.3)
    (tmp_path / "a.md").write_text(a)
    (tmp_path / "b.md").write_text(b)
    out = run_script("pool_seeds.py", tmp_path / "a.md", tmp_path / "b.md")
    row = next(line for line in out.splitlines() if line.startswith("| penn |"))
    cells = [c.strip() for c in row.strip("|").split("|")]
    end = cells[1 + pool_seeds.COLUMNS.index("track end")]
    assert end.startswith("95.0 [") and end.endswith("(50.0-100.0; 100)")
    assert cells[1 + pool_seeds.COLUMNS.index("all")].startswith(f"{100 * (95 + 100) / 200:.1f} [")
    assert cells[-1] == "0.20-0.30"
