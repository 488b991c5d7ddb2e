"""The precision benchmark: false corrections on clean real motion, precision at a realistic error rate.

Usage: python scripts/bench_precision.py [--data ../shared/data] [--part validation|tune] [--seeds 5,6,7]
                                         [--methods jar,jar@smooth_cap=0] [--sections mocap,real,clean,check]
                                         [--cameras 4] [--quick] [--json out.json] [--markdown out.md]
                                         [--docs docs/precision.md]

Every set is a part of the fixed split (jarfix/research/benchmark/split.py): tune rules on ``--part tune`` with
seeds 0-2, report ``--part validation`` with seeds 5, 6, 7. Sections (definitions:
jarfix/research/benchmark/precision.py, docs/precision.md):

- mocap: the motion-capture trials of the part, seen by ``--cameras`` seeded cameras per trial and
  seed, labelled with click noise of 1.5 % and 2.5 % of size, densely and every 4th frame, with no
  drawn error and with 1 per 100 labelled poses: false corrections per 1,000 keypoints, precision,
  recall, per trial group (split.MOCAP_GROUPS; the tuning part's trials by their description) and by
  local speed tercile;
- real: Penn Action, Bonn dense and Bonn sparse videos of the part with 1 drawn error per 100 poses:
  the share of moves > 10 % of size (and of proposals) that are the drawn errors;
- clean: the same videos as published: proposals (outlier, swapped keypoints) per 1,000 labelled keypoints;
- calibration (with mocap or real): the proposals' confidence bins against the share that are drawn errors;
- check: video 000001's corrections against its independent labelling (not split: it is one video).

``--quick`` (the inner loop): 2.5 % noise only, 2 cameras, the first seed, every 4th Penn Action
video of the part (60 of validation's 240); about 20 s of CPU time.
"""

from __future__ import annotations

import argparse
import copy
import csv
import json
import sys
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent))
import bench  # noqa: E402  (the sets, the method syntax, the tables)

from jarfix import pipeline  # noqa: E402
from jarfix.adapters import posetrack  # noqa: E402
from jarfix.research.benchmark import corruption, mocap, precision, split  # noqa: E402
from jarfix.review import proposals  # noqa: E402

REAL_SETS = {
    "penn": lambda data, part: split.penn_action(data, part),
    "bonn-dense": lambda data, part: split.bonn(data, "dense", part),
    "bonn-sparse": lambda data, part: split.bonn(data, "sparse", part),
}
DENSITIES = {"dense": 1, "sparse": precision.SPARSE_STEP}
CHECK_FILES = {
    "published": "posetrack18_samples/000001_bonn_train.json",
    "dense": "bonn_posetrack18/dense/000001_bonn_train.json",
    "sparse": "bonn_posetrack18/sparse/000001_bonn_train.json",
}
CHECK_PAIRS = (("published", "dense"), ("dense", "published"), ("sparse", "published"))  # refined, judged against


GROUP_WORDS = ("walk", "punch", "swordplay", "dance")  # a trial's group: the first of these its description names


def trial_groups(data: Path) -> dict[str, list[str]]:
    """split.MOCAP_GROUPS, and the other trials (the tuning part) grouped alike by their description in
    mocap_cmu_bvh/CMU_data.csv (a trial whose description names none of GROUP_WORDS is "other"); only
    the trials with a BVH file in that folder."""
    groups = {g: list(trials) for g, trials in split.MOCAP_GROUPS.items()}
    known = {t for trials in groups.values() for t in trials}
    folder = data / "mocap_cmu_bvh"
    present = {p.stem for p in folder.glob("*.bvh")}
    if (folder / "CMU_data.csv").exists():
        with (folder / "CMU_data.csv").open(newline="") as f:
            for row in csv.DictReader(f):
                trial = f"{int(row['Subject']):03d}_{int(row['Trial #']):02d}"
                if trial in present and trial not in known:
                    words = row["Motion Description"].lower()
                    groups.setdefault(next((w for w in GROUP_WORDS if w in words), "other"), []).append(trial)
    return groups


def refine(tracks, settings, method):
    """Copies of ``tracks`` refined by ``method`` (bench.py's syntax), holding ``original``,
    ``keypoints`` and ``reason``; and the seconds it took."""
    work = bench.copies(tracks)
    t0 = time.perf_counter()
    pipeline.refine_tracks(work, bench._with(settings, method))
    return work, time.perf_counter() - t0


def outcomes_of(clean, given, work, sizes, records):
    """Per track, precision.keypoint_outcomes of the refined ``work`` tracks."""
    return [
        precision.keypoint_outcomes(
            c.xy, g.xy, w.xy, w.reason, c.mask, s, np.zeros(c.mask.shape, bool) if r is None else r.corrupted
        )
        for c, g, w, s, r in zip(clean, given, work, sizes, records)
    ]


def proposal_rows(work, records, published=None):
    """(confidence, real) of every proposal of the refined tracks; with ``published`` (per track, the
    (T, K) keypoints proposed on the labels as published, :func:`proposed_keypoints`), (confidence, real,
    whether most of the keypoints it changes were proposed there too)."""
    out = []
    for p in proposals.find_proposals([work]):
        row = (p.confidence, precision.proposal_is_real(p.changed, records[p.track].corrupted[p.rows]))
        if published is not None:
            row += (precision.proposal_is_real(p.changed, published[p.track][p.rows]),)
        out.append(row)
    return out


def proposed_keypoints(work) -> list[np.ndarray]:
    """Per refined track, (T, K): the keypoints it proposes an outlier or swap correction for, applied
    or suggested."""
    return [
        np.isin(w.reason, precision.CORRECTION_REASONS)
        | (w.suggested_reason is not None and np.isin(w.suggested_reason, precision.CORRECTION_REASONS))
        for w in work
    ]


def refined_as_published(name, ld, settings, method, done: dict):
    """refine() of a set's tracks as published, once per set and method for the sections that share it
    (``done``: what was refined so far)."""
    if (name, method) not in done:
        done[name, method] = refine(ld.tracks, settings, method)
    return done[name, method]


def pooled(rows_by_key: dict, key, counts: dict) -> None:
    rows_by_key[key] = precision.add(rows_by_key.get(key, {}), counts)


def _corrupt(tracks, sizes, seed, rate):
    if rate == 0:
        return tracks, [None] * len(tracks)
    return corruption.corrupt_tracks(tracks, seed=seed, sizes=sizes, rate=rate)


def mocap_section(args, methods, settings):
    """The mocap tables (by group, by speed) and the calibration pairs (confidence, real)."""
    paths = split.mocap(args.data, args.part)
    s = copy.copy(settings)
    s.fps = mocap.FPS / precision.FRAME_STEP
    by_group, by_speed, edges_seen, calib = {}, {}, {}, {m: [] for m in methods}
    groups = trial_groups(args.data)
    for seed in args.seeds:
        truth = mocap.mocap_tracks(paths, seed=seed, cameras=args.cameras)
        for noise in args.noise:
            for density, step in DENSITIES.items():
                lab = precision.labelled_mocap(truth, noise, seed, step, groups=groups)
                edges, tercile = precision.speed_terciles(lab.speed, [t.mask for t in lab.truth])
                edges_seen.setdefault(density, []).append(edges)
                for rate in (0.0, precision.REALISTIC_RATE):
                    given, records = _corrupt(lab.labels, lab.size, seed, rate)
                    for m in methods:
                        work, _ = refine(given, s, m)
                        outs = outcomes_of(lab.labels, given, work, lab.size, records)
                        base = (m, f"{100 * noise:.1f}", density, f"{100 * rate:.0f}")
                        for o, g, tc in zip(outs, lab.group, tercile):
                            counts = precision.tally(o)
                            pooled(by_group, base + (g,), counts)
                            pooled(by_group, base + ("all",), counts)
                            for i, name in enumerate(("slow", "middle", "fast")):
                                pooled(by_speed, base + (name,), precision.tally(o, tc == i))
                        if rate:
                            calib[m] += [
                                (c, r, f"mocap {density} {base[1]} %") for c, r in proposal_rows(work, records)
                            ]
    head = ("method", "noise_%", "labelled", "errors_per_100_poses")
    order = [*groups, "other", "all"]
    groups = _table(
        dict(sorted(by_group.items(), key=lambda kv: (kv[0][:-1], order.index(kv[0][-1])))), head + ("group",)
    )
    speeds = _table(by_speed, head + ("speed",))
    cuts = {d: np.mean(e, axis=0).round(2).tolist() for d, e in edges_seen.items()}
    return groups, speeds, cuts, calib


def _table(counts_by_key: dict, names) -> list[dict]:
    rows = []
    for key, counts in counts_by_key.items():
        rows.append(
            {
                **dict(zip(names, key)),
                "keypoints": counts["keypoints"],
                "drawn": counts["corrupted"],
                **precision.rates(counts),
            }
        )
    return rows


def load_real(args):
    out = {}
    for name in args.sets:
        files = REAL_SETS[name](args.data, args.part)[:: args.penn_every if name == "penn" else 1]
        out[name] = bench.load_set(args.data, name, None, files)
        print(f"# {name} ({args.part}): {len(out[name].sets)} files, {out[name].poses} poses", flush=True)
    return out


def real_section(args, methods, settings, loaded, done):
    """Realistic-rate rows per set (pooled over the seeds) and the calibration pairs."""
    rows, calib = [], {m: [] for m in methods}
    for name, ld in loaded.items():
        for m in methods:
            total = {}
            published = proposed_keypoints(refined_as_published(name, ld, settings, m, done)[0])
            for seed in args.seeds:
                given, records = corruption.corrupt_tracks(
                    ld.tracks, seed=seed, sizes=ld.sizes, rate=precision.REALISTIC_RATE
                )
                work, _ = refine(given, settings, m)
                for o in outcomes_of(ld.tracks, given, work, ld.sizes, records):
                    total = precision.add(total, precision.tally(o))
                calib[m] += [
                    (c, r, "real as published" if p else "real") for c, r, p in proposal_rows(work, records, published)
                ]
            r = precision.rates(total)
            rows.append(
                {
                    "set": name,
                    "method": m,
                    "keypoints": total["keypoints"],
                    "drawn": total["corrupted"],
                    "moved": total["moved"],
                    "moves_drawn_%": r["precision_moved_%"],
                    "proposals_drawn_%": r["precision_proposed_%"],
                    "other_moves_per_1000": r["false_moved_per_1000"],
                    "recall_%": r["recall_%"],
                }
            )
            print(bench._fmt(rows[-1]), flush=True)
    return rows, calib


def clean_section(args, methods, settings, loaded, done):
    """Proposals per 1,000 labelled keypoints on the sets as published, and the poses per second."""
    rows = []
    for name, ld in loaded.items():
        for m in methods:
            work, seconds = refined_as_published(name, ld, settings, m, done)
            n = sum(int(t.mask.sum()) for t in ld.tracks)
            outlier = sum(int(((w.reason == precision.OUTLIER) & t.mask).sum()) for w, t in zip(work, ld.tracks))
            swap = sum(int(((w.reason == precision.SWAP) & t.mask).sum()) for w, t in zip(work, ld.tracks))
            moved = sum(
                int(o["moved"].sum()) for o in outcomes_of(ld.tracks, ld.tracks, work, ld.sizes, [None] * len(work))
            )
            rows.append(
                {
                    "set": name,
                    "method": m,
                    "keypoints": n,
                    "outliers_per_1000": 1000 * outlier / n,
                    "swapped_per_1000": 1000 * swap / n,
                    "moved>10%_per_1000": 1000 * moved / n,
                    "proposals": len(proposals.find_proposals([work])),
                    "poses_per_s": ld.poses / seconds,
                }
            )
            print(bench._fmt(rows[-1]), flush=True)
    return rows


# the real videos' proposals, all of them and those not also made on the labels as published
CALIBRATION_DATA = ("mocap dense", "mocap sparse", "real", "real, not as published")


def _calibration_data(where: str) -> tuple[str, ...]:
    """The CALIBRATION_DATA a proposal counts in: "mocap dense" or "mocap sparse" for a motion-capture
    proposal ("mocap dense 2.5 %"); "real" for every proposal on the real videos, and "real, not as
    published" too unless most of the keypoints it changes are proposed on the labels as published."""
    if where.startswith("mocap"):
        return (" ".join(where.split()[:2]),)
    return ("real",) if where == "real as published" else ("real", "real, not as published")


def calibration_rows(calib: dict) -> list[dict]:
    """The calibration table of each method's (confidence, real, where) proposals, by CALIBRATION_DATA."""
    rows = []
    for m, pairs in calib.items():
        for source in CALIBRATION_DATA:
            mine = [(c, r) for c, r, where in pairs if source in _calibration_data(where)]
            if mine:
                c, r = zip(*mine)
                rows += [{"method": m, "data": source, **row} for row in precision.calibration(c, r)]
    return rows


# outlier + swapped keypoints per 1,000 on the clean sets before the precision work, per part of the split
CLEAN_TODAY = {
    "validation": {"penn": 2.94, "bonn-dense": 4.10, "bonn-sparse": 4.68},
    "tune": {"penn": 1.98, "bonn-dense": 3.37, "bonn-sparse": 3.19},
}


def _pick(rows, **match):
    return [r for r in rows if all(str(r.get(k)) == str(v) for k, v in match.items())]


def headline(tables: dict, methods, part: str) -> list[dict]:
    """The figures the precision work is judged by, next to their goals (docs/precision.md)."""
    out = []

    def row(m, figure, value, goal):
        out.append({"method": m, "figure": figure, "value": value, "goal": goal})

    groups, real = tables.get("mocap by group", []), tables.get("real, 1 drawn error per 100 poses", [])
    clean, calib = tables.get("clean, as published", []), tables.get("calibration", [])
    for m in methods:
        for density, goal in (("dense", 0.3), ("sparse", 1.0)):
            mine = _pick(groups, method=m, **{"noise_%": "2.5", "labelled": density, "errors_per_100_poses": "0"})
            for key, what in (("false_moved_per_1000", "moves > 10 %"), ("false_proposed_per_1000", "proposals")):
                if mine:
                    worst = max((r for r in mine if r["group"] != "all"), key=lambda r: r[key])
                    total = next(r for r in mine if r["group"] == "all")
                    row(
                        m,
                        f"mocap, 2.5 % noise, {density}, no error: false {what} per 1,000",
                        f"{total[key]:.2f} (worst: {worst['group']} {worst[key]:.2f})",
                        f"<= {goal} every group",
                    )
        for density in ("dense", "sparse"):
            mine = _pick(
                groups, method=m, group="all", labelled=density, errors_per_100_poses="1", **{"noise_%": "2.5"}
            )
            for r in mine:
                row(
                    m,
                    f"mocap, 2.5 % noise, {density}, 1 error per 100 poses: precision of moves / proposals, recall",
                    f"{r['precision_moved_%']:.1f} / {r['precision_proposed_%']:.1f} %, recall {r['recall_%']:.1f} %",
                    ">= 90 %",
                )
        for r in _pick(real, method=m):
            row(
                m,
                f"{r['set']} ({part}), 1 error per 100 poses: moves > 10 % that are the drawn errors",
                f"{r['moves_drawn_%']:.1f} %",
                ">= 90 %",
            )
        for r in _pick(clean, method=m):
            n = r["outliers_per_1000"] + r["swapped_per_1000"]
            today = CLEAN_TODAY[part][r["set"]]
            row(
                m,
                f"{r['set']} ({part}) as published: outlier + swapped keypoints per 1,000",
                f"{n:.2f}",
                f"<= {today / 2:.2f} (half of {today:.2f})",
            )
        summary = _pick(tables.get("000001 summary", []), method=m)
        if summary:
            row(
                m,
                "000001: corrections that move a keypoint away from the other labelling",
                f"{sum(r['farther'] for r in summary)} of {sum(r['corrected keypoints'] for r in summary)}",
                "0",
            )
        for data in CALIBRATION_DATA:
            high = [r for r in _pick(calib, method=m, data=data) if float(r["confidence"].split("-")[0]) >= 0.5]
            if high:
                n, k = sum(r["proposals"] for r in high), sum(r["real"] for r in high)
                row(
                    m,
                    f"calibration, {data}: proposals of confidence >= 0.5 that are drawn errors",
                    f"{100 * k / max(n, 1):.1f} % of {n}",
                    ">= 95 %",
                )
    return out


def render(tables: dict, methods, part: str) -> str:
    tables = {"headline": headline(tables, methods, part), **tables}
    return "\n\n".join(f"### {k}\n\n{bench.markdown(v)}" for k, v in tables.items() if v and k != "meta")


def check_000001(data: Path, method: str = "jar") -> list[dict]:
    """Video 000001's outlier and swap corrections, each labelling refined as `jarfix posetrack` does
    (profile chosen per file), judged against the other labelling (CHECK_PAIRS)."""
    settings = bench._with(pipeline.Settings(), method)
    rows = []
    for mine, theirs in CHECK_PAIRS:
        annsets, _ = proposals.run_fix([data / CHECK_FILES[mine]], "posetrack", settings, "auto", {})
        tracks = annsets[0].tracks
        conf = {}
        for p in proposals.find_proposals([tracks]):
            for r, k in zip(*np.nonzero(p.changed)):
                conf[p.track, int(p.rows[r]), int(k)] = p.confidence
        other = posetrack.read(data / CHECK_FILES[theirs]).tracks
        for row in precision.independent_check(tracks, other, conf):
            rows.append({"labelling": mine, "against": theirs, "method": method, **row})
    return rows


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--data", type=Path, default=bench.DEFAULT_DATA)
    parser.add_argument("--part", choices=("tune", "validation"), default="validation")
    parser.add_argument("--seeds", default=None, help="comma-separated (default: 5,6,7 on validation, 0,1,2 on tune)")
    parser.add_argument("--methods", default="jar", help="bench.py's syntax: jar, jar@smooth_cap=0+adaptive=3, ...")
    parser.add_argument("--sections", default="mocap,real,clean,check")
    parser.add_argument("--sets", default="penn,bonn-dense,bonn-sparse")
    parser.add_argument("--cameras", type=int, default=4, help="seeded cameras per motion-capture trial and seed")
    parser.add_argument(
        "--quick",
        action="store_true",
        help="the inner loop: 2.5 %% noise, 2 cameras, one seed, every 4th Penn Action video",
    )
    parser.add_argument("--json", type=Path)
    parser.add_argument("--markdown", type=Path)
    parser.add_argument("--docs", type=Path, help="rewrite the tables section of this file (docs/precision.md)")
    parser.add_argument("--from-json", type=Path, help="only render --markdown / --docs from an earlier --json output")
    args = parser.parse_args()
    if args.from_json:
        tables = json.loads(args.from_json.read_text())
        meta = tables["meta"][0]
        text = render(tables, meta["methods"].split(","), meta["part"])
        _write(args, text, meta["command"], meta["machine"])
        print(text)
        return
    if not args.data.is_dir():
        print(f"{args.data}: no such data folder (give --data, e.g. ../shared/data)", file=sys.stderr)
        sys.exit(2)
    args.seeds = [int(s) for s in (args.seeds or ("5,6,7" if args.part == "validation" else "0,1,2")).split(",")]
    args.noise = precision.CLICK_NOISE
    args.penn_every = 1
    args.sets = args.sets.split(",")
    if args.quick:
        args.seeds, args.noise, args.cameras, args.penn_every = args.seeds[:1], precision.CLICK_NOISE[-1:], 2, 4
    methods = args.methods.split(",")
    sections = args.sections.split(",")
    settings = pipeline.Settings()
    tables: dict[str, list[dict]] = {}
    seconds = {}
    calib = {m: [] for m in methods}
    t0 = time.perf_counter()
    if "mocap" in sections:
        groups, speeds, cuts, c = mocap_section(args, methods, settings)
        tables["mocap by group"], tables["mocap by speed"] = groups, speeds
        tables["mocap speed terciles"] = [
            {"labelled": d, "cut points (% of size per frame)": str(e)} for d, e in cuts.items()
        ]
        for m in methods:
            calib[m] += c[m]
        for r in groups:
            if r["group"] == "all":
                print(bench._fmt(r), flush=True)
        seconds["mocap"] = time.perf_counter() - t0
    if "real" in sections or "clean" in sections:
        loaded, done = load_real(args), {}
        if "real" in sections:
            t1 = time.perf_counter()
            tables["real, 1 drawn error per 100 poses"], c = real_section(args, methods, settings, loaded, done)
            for m in methods:
                calib[m] += c[m]
            seconds["real"] = time.perf_counter() - t1
        if "clean" in sections:
            t1 = time.perf_counter()
            tables["clean, as published"] = clean_section(args, methods, settings, loaded, done)
            seconds["clean"] = time.perf_counter() - t1
    if any(calib.values()):
        tables["calibration"] = calibration_rows(calib)
    if "check" in sections:
        t1 = time.perf_counter()
        rows = [r for m in methods for r in check_000001(args.data, m)]
        tables["000001 against the other labelling"] = rows
        tables["000001 summary"] = [
            {"method": m, "labelling": a, "corrected keypoints": len(mine), "farther": sum(r["farther"] for r in mine)}
            for m in methods
            for a, _ in CHECK_PAIRS
            for mine in [[r for r in rows if r["method"] == m and r["labelling"] == a]]
        ]
        for r in tables["000001 summary"]:
            print(bench._fmt(r), flush=True)
        seconds["check"] = time.perf_counter() - t1
    seconds["total"] = time.perf_counter() - t0
    tables["seconds"] = [{"section": k, "seconds": v} for k, v in seconds.items()]
    tables["seconds"].append({"section": "total, CPU time of this process", "seconds": time.process_time()})
    command = "python scripts/bench_precision.py " + " ".join(sys.argv[1:])
    tables["meta"] = [{"command": command, "machine": bench.machine(), "methods": ",".join(methods), "part": args.part}]
    if args.json:
        args.json.parent.mkdir(parents=True, exist_ok=True)
        args.json.write_text(json.dumps(tables, indent=1, default=str))
    text = render(tables, methods, args.part)
    _write(args, text, command, tables["meta"][0]["machine"])
    print(text)


def _write(args, text: str, command: str, machine: str) -> None:
    if args.markdown:
        args.markdown.parent.mkdir(parents=True, exist_ok=True)
        args.markdown.write_text(text + "\n")
    if args.docs:
        bench.update_docs(args.docs, f"Command: `{command}`\n\nMachine: {machine}\n\n{text}")


if __name__ == "__main__":
    main()
