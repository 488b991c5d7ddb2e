"""Pool the restored shares of several scripts/bench.py runs (one per corruption seed) per set and method.

    python scripts/bench.py --methods jar --sets penn,bonn-dense,bonn-sparse --sections outliers --seed S \
        --markdown out/sS.md
    python scripts/pool_seeds.py out/s0.md out/s3.md out/s4.md [--method jar]

A single seed puts 50-60 corrupted frames at the track ends of a Bonn set, so one frame is about 2
points there. Pooled over the seeds, each figure comes with its 95 % Wilson interval and the
range over the seeds. Read from each file's breakdown table (the corrupted frames per column, and
the method's restored % per column) and its outliers table (damage %).
"""

from __future__ import annotations

import argparse
import re
from pathlib import Path

import numpy as np
from scipy.stats import norm

COLUMNS = ("all", "run 3+", "track end", "middle", "displace", "swap", "snap")


def tables(text: str) -> dict[str, list[dict[str, str]]]:
    """The markdown tables of a bench.py output, by section title (``### name``), as rows of cells."""
    out, title, header = {}, None, None
    for line in text.splitlines():
        if line.startswith("### "):
            title, header = line[4:].strip(), None
        elif line.startswith("|") and title is not None:
            cells = [c.strip() for c in line.strip().strip("|").split("|")]
            if header is None:
                header = cells
            elif not re.fullmatch(r"-+", cells[0]):
                out.setdefault(title, []).append(dict(zip(header, cells)))
        else:
            header = None
    return out


def wilson(successes: float, n: float, level: float = 0.95) -> tuple[float, float]:
    """The Wilson score interval of a binomial proportion, in %."""
    if n == 0:
        return float("nan"), float("nan")
    z = norm.ppf(0.5 + level / 2)
    p = successes / n
    centre = (p + z * z / (2 * n)) / (1 + z * z / n)
    half = z / (1 + z * z / n) * np.sqrt(p * (1 - p) / n + z * z / (4 * n * n))
    return 100 * (centre - half), 100 * (centre + half)


def counts(breakdown: list[dict], outliers: list[dict], method: str) -> dict[str, dict[str, tuple]]:
    """Per set: (restored frames, corrupted frames) per column, and the damage %."""
    out = {}
    for row in breakdown:
        if row["method"] != "(corrupted frames)":
            continue
        name = row["set"]
        mine = next((r for r in breakdown if r["set"] == name and r["method"] == method), None)
        if mine is None:
            continue
        n = {c: float(row[c]) for c in COLUMNS if c in row}
        n["all"] = n["track end"] + n["middle"]
        share = {c: float(mine[c]) for c in COLUMNS if c in mine}
        share["all"] = next(float(r["restored_%"]) for r in outliers if r["set"] == name and r["method"] == method)
        damage = next(float(r["damage_%"]) for r in outliers if r["set"] == name and r["method"] == method)
        out[name] = {c: (round(share[c] * n[c] / 100), n[c]) for c in COLUMNS} | {"damage": damage, "share": share}
    return out


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("files", nargs="+", type=Path, help="bench.py --markdown outputs, one per seed")
    parser.add_argument("--method", default="jar", help="the method's name in the tables (default: jar)")
    args = parser.parse_args()
    per_seed = []
    for path in args.files:
        t = tables(path.read_text())
        per_seed.append(counts(t.get("breakdown", []), t.get("outliers", []), args.method))
    sets = list(dict.fromkeys(name for seed in per_seed for name in seed))
    print(
        f"{args.method}, pooled over {len(per_seed)} seeds ({', '.join(p.stem for p in args.files)}): restored % "
        "[95 % Wilson interval] (lowest-highest seed; corrupted frames)\n"
    )
    print("| set | " + " | ".join(COLUMNS) + " | damage % |\n|---|" + "---|" * (len(COLUMNS) + 1))
    for name in sets:
        seeds = [s[name] for s in per_seed if name in s]
        cells = []
        for c in COLUMNS:
            ok, n = sum(s[c][0] for s in seeds), sum(s[c][1] for s in seeds)
            lo, hi = wilson(ok, n)
            shares = [s["share"][c] for s in seeds]
            cells.append(f"{100 * ok / n:.1f} [{lo:.1f}, {hi:.1f}] ({min(shares):.1f}-{max(shares):.1f}; {n:.0f})")
        damage = [s["damage"] for s in seeds]
        print(f"| {name} | " + " | ".join(cells) + f" | {min(damage):.2f}-{max(damage):.2f} |")


if __name__ == "__main__":
    main()
