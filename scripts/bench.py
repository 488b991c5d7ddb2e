"""The benchmark harness: every method through the same pipeline, on the same corrupted copies.

Usage: python scripts/bench.py [--data ../shared/data] [--methods jar,savgol,...] [--seed 0]
                               [--sets penn,bonn-dense,bonn-sparse,mocap] [--limit N]
                               [--protocol labelled|old]
                               [--json out/bench.json] [--markdown out/bench.md] [--speed]

Sections (see docs/accuracy.md for what each figure means):
- outliers: real annotations, 5 % of each track's frames corrupted (jarfix.research.benchmark.corruption,
  ``--protocol``); restored share, damage, mean errors, keypoints lost, OKS AP (pycocotools)
  against the original; and the restored share broken down (table "breakdown") by kind of error,
  by the number of labelled frames the error spans, and by position (track end: a track's first or
  last 2 labelled frames);
- jitter: the uncorrupted real annotations; mean acceleration after/before, mean displacement;
- mocap: CMU motion capture projected by seeded virtual cameras, detector-like noise; MPJPE,
  PCK@0.05/0.1 and acceleration error against the true trajectories;
- speed (--speed): the CLI end to end on a folder, poses per second and peak memory per method.
"""

from __future__ import annotations

import argparse
import copy
import json
import os
import subprocess
import sys
import tempfile
import time
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from jarfix import filters, pipeline, profiles
from jarfix.adapters import coco, posetrack, writeback
from jarfix.research.benchmark import corruption, metrics, mocap
from jarfix.research.benchmark.oracle import replacement_oracle

ROOT = Path(__file__).resolve().parents[1]
DEFAULT_DATA = ROOT.parent / "shared" / "data"
SETS = {  # name: (folder below data, adapter)
    "penn": ("penn_action/dev", coco),
    "bonn-dense": ("bonn_posetrack18/dense", posetrack),
    "bonn-sparse": ("bonn_posetrack18/sparse", posetrack),
}
PEERS = ("none", "savgol", "median", "gaussian", "oneeuro", "hampel", "kalman", "dlc", "anipose", "anipose_savgol")


@dataclass
class Loaded:
    name: str
    sets: list  # AnnotationSets
    tracks: list  # all tracks, in order
    sizes: list  # per track (T,) person size from the annotation boxes
    doc_of: list  # per track, the index of its AnnotationSet

    @property
    def poses(self) -> int:
        return sum(len(t) for t in self.tracks)


def load_set(data: Path, name: str, limit: int | None, files: list[Path] | None = None) -> Loaded:
    """The files of set ``name`` (all of its folder, or ``files``: e.g. a part of
    jarfix.research.benchmark.split), at most ``limit``."""
    folder, adapter = SETS[name]
    files = (sorted((data / folder).glob("*.json")) if files is None else files)[:limit]
    sets, tracks, sizes, doc_of = [], [], [], []
    for f in files:
        s = adapter.read(f)
        sets.append(s)
        for t in s.tracks:
            tracks.append(t)
            sizes.append(corruption.box_sizes(t, s.document["annotations"]))
            doc_of.append(len(sets) - 1)
    return Loaded(name, sets, tracks, sizes, doc_of)


def copies(tracks):
    out = []
    for t in tracks:
        c = copy.copy(t)
        c.keypoints = t.keypoints.copy()
        c.original = t.keypoints.copy()
        c.reason = np.zeros_like(t.reason)
        out.append(c)
    return out


def run_method(method: str, tracks, settings: pipeline.Settings, corrupted=None):
    """Outputs (per track (T, K, 2)) of one method, and the seconds it took."""
    work = copies(tracks)
    t0 = time.perf_counter()
    if method == "oracle":
        outs = [filters.oracle(t.xy, t.mask, t.frames, c.corrupted) for t, c in zip(work, corrupted)]
    elif method.startswith("oracle:"):  # "oracle:jar", "oracle:jar@skeleton_gap=0": JAR's replacement of the true mask
        outs = replacement_oracle(work, [c.corrupted for c in corrupted], _with(settings, method[len("oracle:") :]))
    else:
        pipeline.refine_tracks(work, _with(settings, method))
        outs = [t.xy.copy() for t in work]
    return outs, time.perf_counter() - t0


def _with(settings: pipeline.Settings, method: str) -> pipeline.Settings:
    """Settings for a method name with an optional mode and settings: "jar:smooth" is JAR's smooth
    mode, "jar@accept_ratio=0.9+adaptive=0" JAR's fix mode with those two settings changed."""
    s = copy.copy(settings)
    method, _, changes = method.partition("@")
    s.method, _, mode = method.partition(":")
    s.mode = mode or s.mode
    for change in filter(None, changes.split("+")):
        key, value = change.split("=")
        if key == "profile":  # a profile's whole bundle of settings (jarfix.profiles)
            s = profiles.settings_for(s, value)
        else:
            default = getattr(pipeline.Settings, key)
            setattr(s, key, float(value) if default is None else type(default)(value))
    if s.method == "jar-smoothnet":  # JAR with the SmoothNet-architecture refiner instead of BiGRU-Attention
        from jarfix.research.baselines.smoothnet import SmoothNetRefiner

        s.method, s.refiner = "jar", SmoothNetRefiner()
    return s


def _cat(per_track):
    return np.concatenate([np.asarray(a).reshape(-1, *np.shape(a)[1:]) for a in per_track], axis=0)


RUN_BINS = (("1", 1, 1), ("2", 2, 2), ("3-4", 3, 4), ("5-8", 5, 8), ("3+", 3, None))


def breakdown_groups(records) -> dict[str, np.ndarray]:
    """(frames,) masks over the corrupted rows of all tracks, by kind of error, by the number of
    labelled frames the error spans (:data:`RUN_BINS`) and by position (track end or middle)."""
    kind = _cat([r.kind for r in records])
    length = _cat([r.run_length for r in records])
    end = _cat([r.at_track_end for r in records])
    groups = {k: kind == k for k in corruption.KINDS}
    for name, lo, hi in RUN_BINS:
        groups[f"run {name}"] = (length >= lo) & (length <= (hi or length.max(initial=0)))
    groups["track end"], groups["middle"] = end & (kind != ""), ~end & (kind != "")
    return groups


def breakdown_row(name: str, method: str, restored: np.ndarray, groups: dict[str, np.ndarray]) -> dict:
    """Restored % of the corrupted rows of each group (NaN for an empty group)."""
    row = {"set": name, "method": method}
    for g, which in groups.items():
        row[g] = 100 * float(restored[which].mean()) if which.any() else float("nan")
    return row


def outlier_rows(
    loaded: Loaded, methods, settings, seed: int, protocol: str = corruption.DEFAULT_PROTOCOL
) -> tuple[list[dict], list[dict]]:
    """The outliers table's rows and the breakdown table's rows (the first: frame counts)."""
    clean = loaded.tracks
    bad, records = corruption.corrupt_tracks(clean, seed=seed, sizes=loaded.sizes, protocol=protocol)
    orig = _cat([t.xy for t in clean])
    mask = _cat([t.mask for t in clean])
    corrupted = _cat([r.corrupted for r in records])
    size = np.concatenate(loaded.sizes)
    good = mask & ~corrupted
    groups = breakdown_groups(records)
    rows = []
    parts = [{"set": loaded.name, "method": "(corrupted frames)", **{g: int(w.sum()) for g, w in groups.items()}}]
    for m in methods + ["oracle"]:
        outs, seconds = run_method(m, bad, settings, records)
        out = _cat(outs)
        err = metrics.relative_error(orig, out, size)
        parts.append(breakdown_row(loaded.name, m, metrics.restored_frames(orig, out, corrupted, size), groups))
        rows.append(
            {
                "set": loaded.name,
                "method": m,
                "restored_%": 100 * metrics.restored_share(orig, out, corrupted, size),
                "damage_%": 100 * metrics.damage(orig, out, good, size),
                "err_good_%": 100 * float(err[good].mean()),
                "err_corrupted_%": 100 * float(err[corrupted].mean()),
                "lost": metrics.lost_keypoints(mask, mask & np.isfinite(out).all(-1)),
                "AP": _oks_ap(loaded, outs),
                "poses_per_s": loaded.poses / seconds,
            }
        )
        print(_fmt(rows[-1]), flush=True)
        print(_fmt(parts[-1]), flush=True)
    return rows, parts


def _oks_ap(loaded: Loaded, outs) -> float:
    """OKS AP of the outputs against the original annotations, all files of the set in one COCOeval
    (image ids are unique across the files of each set)."""
    outputs = []
    for t, out in zip(loaded.tracks, outs):
        c = copy.copy(t)
        c.keypoints = t.keypoints.copy()
        c.keypoints[..., :2] = np.where(t.mask[..., None], out, t.xy)
        outputs.append(c)
    gt = {"images": [], "annotations": [], "categories": loaded.sets[0].document["categories"]}
    result = []
    for d, s in enumerate(loaded.sets):
        anns = [dict(a, keypoints=list(a["keypoints"])) if "keypoints" in a else a for a in s.document["annotations"]]
        writeback.apply_tracks(anns, [c for c, di in zip(outputs, loaded.doc_of) if di == d])
        gt["images"] += s.document["images"]
        gt["annotations"] += s.document["annotations"]
        result += anns
    return 100 * metrics.oks_ap(gt, result)["AP"]


def jitter_rows(loaded: Loaded, methods, settings) -> list[dict]:
    rows = []
    size = np.concatenate(loaded.sizes)
    for m in methods:
        outs, seconds = run_method(m, loaded.tracks, settings)
        acc_before, acc_after, n = 0.0, 0.0, 0
        for t, out in zip(loaded.tracks, outs):
            a0, v = metrics.accelerations(t.xy, t.mask, t.frames)
            a1, _ = metrics.accelerations(out, t.mask, t.frames)
            acc_before += np.linalg.norm(a0, axis=-1)[v].sum()
            acc_after += np.linalg.norm(a1, axis=-1)[v].sum()
            n += v.sum()
        orig, out, mask = _cat([t.xy for t in loaded.tracks]), _cat(outs), _cat([t.mask for t in loaded.tracks])
        rows.append(
            {
                "set": loaded.name,
                "method": m,
                "accel_after/before": acc_after / max(acc_before, 1e-9),
                "moved_mean_%": metrics.mean_displacement(orig, out, mask, size),
                "moved>5%_%": 100 * metrics.damage(orig, out, mask, size),
            }
        )
        print(_fmt(rows[-1]), flush=True)
    return rows


def mocap_rows(
    data: Path, methods, settings, seed: int, limit: int | None, protocol: str = corruption.DEFAULT_PROTOCOL
) -> list[dict]:
    paths = mocap.bvh_files(data / "mocap_cmu_bvh")[:limit]
    truth = mocap.mocap_tracks(paths, seed=seed, max_frames=1200)
    noisy, records = mocap.detector_noise(truth, seed=seed, protocol=protocol)
    s = copy.copy(settings)
    s.fps = 60.0
    gt, mask = _cat([t.xy for t in truth]), _cat([t.mask for t in truth])
    size = np.concatenate([t.person_size() for t in truth])
    rows = []
    for m in methods + ["oracle"]:
        outs, seconds = run_method(m, noisy, s, records)
        out = _cat(outs)
        acc = np.mean([metrics.acceleration_error(o, t.xy, t.frames, t.mask) for o, t in zip(outs, truth)])
        rows.append(
            {
                "set": "mocap",
                "method": m,
                "MPJPE_px": metrics.mpjpe(out, gt, mask),
                "PCK@0.05_%": 100 * metrics.pck(out, gt, size[:, None], 0.05, mask),
                "PCK@0.1_%": 100 * metrics.pck(out, gt, size[:, None], 0.1, mask),
                "accel_err_px": float(acc),
                "restored_%": 100 * metrics.restored_share(gt, out, _cat([r.corrupted for r in records]), size),
            }
        )
        print(_fmt(rows[-1]), flush=True)
    return rows


POSE2SIM = "pose2sim_multi"
POSE2SIM_PARTICIPANTS = {2: "real OpenPose (participant 2)", 1: "synthetic (participant 1)"}


@dataclass
class Pose2Sim:
    """The pose2sim_multi set (its README): per camera, the reference, the tracked detections and
    the untracked results list (read through the linking)."""

    cams: list
    gt: dict  # cam -> AnnotationSet
    tracked: dict
    detections: dict


def load_pose2sim(data: Path) -> Pose2Sim:
    folder = data / POSE2SIM
    cams = sorted(f.stem for f in (folder / "gt").glob("cam*.json"))
    return Pose2Sim(
        cams,
        {c: coco.read(folder / "gt" / f"{c}.json") for c in cams},
        {c: coco.read(folder / "tracked" / f"{c}.json") for c in cams},
        {
            c: coco.read(folder / "detections" / f"{c}.json", images=folder / "detections" / f"{c}_images.json")
            for c in cams
        },
    )


def pose2sim_rows(data: Path, methods, settings) -> list[dict]:
    """MPJPE and acceleration error against the triangulated reference: the tracked files per
    participant, and the untracked results lists through the linking (participant 2's rows)."""
    p2s = load_pose2sim(data)
    s = copy.copy(settings)
    s.fps = 60.0
    rows = []
    for m in methods:
        tracked = [t for c in p2s.cams for t in p2s.tracked[c].tracks]
        outs = dict(zip(map(id, tracked), run_method(m, tracked, s)[0]))
        linked = [(c, t) for c in p2s.cams for t in p2s.detections[c].tracks]
        linked_outs = run_method(m, [t for _, t in linked], s)[0]
        by_annotation = {(c, a): o[r] for (c, t), o in zip(linked, linked_outs) for r, a in enumerate(t.annotations)}
        for participant, label in POSE2SIM_PARTICIPANTS.items():
            for source in ("tracked", "results lists, linked") if participant == 2 else ("tracked",):
                preds, gts, masks, frames = [], [], [], []
                for c in p2s.cams:
                    track = next(t for t in p2s.tracked[c].tracks if t.track_id == participant)
                    ref = next(t for t in p2s.gt[c].tracks if t.track_id == participant)
                    at = np.searchsorted(ref.frames, track.frames)
                    if source == "tracked":
                        pred = outs[id(track)]
                    else:
                        pred = np.stack([by_annotation[c, a] for a in _same_detections(p2s, c, track)])
                    preds.append(pred)
                    gts.append(ref.xy[at])
                    masks.append(track.mask & ref.mask[at])
                    frames.append(track.frames)
                acc = np.mean([metrics.acceleration_error(p, g, f, k) for p, g, f, k in zip(preds, gts, frames, masks)])
                rows.append(
                    {
                        "set": f"pose2sim {label}, {source}",
                        "method": m,
                        "MPJPE_px": metrics.mpjpe(_cat(preds), _cat(gts), _cat(masks)),
                        "accel_err_px": float(acc),
                    }
                )
                print(_fmt(rows[-1]), flush=True)
    return rows


def _same_detections(p2s: Pose2Sim, cam: str, track) -> list[int]:
    """Per row of a tracked participant: the index of the same detection in the camera's results
    list (the tracked files hold the detections' own coordinates where the confidence is > 0.1)."""

    def key(image, xy, ok):
        return image, tuple(np.round(np.where(ok[:, None], xy, 0.0), 2).ravel())

    index = {}
    for i, r in enumerate(p2s.detections[cam].document):
        kp = np.reshape(r["keypoints"], (-1, 3))
        index[key(r["image_id"], kp[:, :2], kp[:, 2] > 0.1)] = i
    anns = p2s.tracked[cam].document["annotations"]
    return [
        index[key(anns[a]["image_id"], track.original[r, :, :2], track.original[r, :, 2] > 0)]
        for r, a in enumerate(track.annotations)
    ]


MEASURED_CLI = (
    "import sys, resource; from jarfix.cli import main; code = main(sys.argv[1:]); "
    "peak = [l.split()[1] for l in open('/proc/self/status') if l.startswith('VmHWM')]; "
    "print('peak_kB', *peak, file=sys.stderr); "
    "print('worker_peak_kB', resource.getrusage(resource.RUSAGE_CHILDREN).ru_maxrss, file=sys.stderr); "
    "sys.exit(code)"
)


def run_cli(args: list[str]) -> dict:
    """The CLI in a fresh interpreter (start-up included): seconds, exit code and peak memory: of the
    command's own process (its high-water mark, VmHWM: ru_maxrss would carry this script's size over
    the fork and exec), of its largest worker process (ru_maxrss of its children, pages shared with
    the main process included), and a bound on all of them together (main + one per core x largest)."""
    t0 = time.perf_counter()
    proc = subprocess.run([sys.executable, "-c", MEASURED_CLI, *args], capture_output=True, text=True)
    seconds = time.perf_counter() - t0

    def kb(key):
        found = [line.split()[1] for line in proc.stderr.splitlines() if line.startswith(key + " ")]
        return int(found[-1]) if found else float("nan")

    main_mb, worker_mb = kb("peak_kB") / 1024, kb("worker_peak_kB") / 1024
    workers = (os.cpu_count() or 1) if worker_mb > 0 else 0
    return {
        "seconds": seconds,
        "peak_MB": main_mb,
        "worker_peak_MB": worker_mb,
        "all_processes_MB_at_most": main_mb + workers * worker_mb,
        "exit": proc.returncode,
    }


def speed_rows(data: Path, methods, limit: int | None) -> list[dict]:
    """The CLI end to end (start-up included) on the Penn Action folder: poses/s and peak RSS."""
    folder = data / SETS["penn"][0]
    files = sorted(folder.glob("*.json"))[:limit]
    poses = sum(coco.read(f).num_poses for f in files)
    rows = []
    with tempfile.TemporaryDirectory() as tmp:
        src = Path(tmp) / "in"
        src.mkdir()
        for f in files:
            (src / f.name).symlink_to(f)
        runs = [(m, []) for m in methods if m.partition(":")[0] in pipeline.METHODS and "@" not in m]  # CLI names only
        if any(m == "jar" for m, _ in runs):
            runs.insert(1, ("jar", ["--jobs", "1"]))  # the same in one process, for comparison
        for m, extra in runs:
            method, _, mode = m.partition(":")
            run = run_cli(
                [
                    "coco",
                    str(src),
                    str(Path(tmp) / (m + "".join(extra))),
                    "--method",
                    method,
                    "--mode",
                    mode or "fix",
                    "--quiet",
                    *extra,
                ]
            )
            rows.append(
                {
                    "set": f"penn ({len(files)} files)",
                    "method": " ".join([m, *extra]),
                    "poses": poses,
                    **run,
                    "poses_per_s": poses / run["seconds"],
                }
            )
            print(_fmt(rows[-1]), flush=True)
    return rows


def big_file_row(path: Path, poses: int = 100_000, method: str = "jar") -> dict:
    """A PoseTrack file of ``poses`` poses (the shipped example's generator: people walking, 2,000
    frames each, densely labelled) through the CLI: seconds and peak memory (RSS)."""
    from jarfix.research.benchmark.example import make_document

    doc = None
    people = 0
    while doc is None or len(doc["annotations"]) < poses:
        part = make_document(seed=people, num_frames=2000, sparse=False)
        for a in part["annotations"]:
            a["track_id"] += people
            a["id"] = a["id"] * 1000 + people
        if doc is None:
            doc = part
        else:
            doc["annotations"] += part["annotations"]
        people += 2
    doc["annotations"] = doc["annotations"][:poses]
    path.write_text(json.dumps(doc))
    run = run_cli(["posetrack", str(path), str(path.with_suffix(".out.json")), "--method", method, "--quiet"])
    return {
        "set": f"one file, {poses} poses ({people} people x 2000 frames)",
        "method": method,
        "poses": poses,
        **run,
        "poses_per_s": poses / run["seconds"],
    }


SHORT_NAMES = {"jar@accept_ratio=0.9+adaptive=0": "jar loose", "anipose_savgol": "anipose+sg"}


def plot_outliers(rows: list[dict], path: Path) -> None:
    """Restored share against damage, one column per annotation set, one point per method (top:
    all of them; bottom: the upper part enlarged). The goal is the shaded corner: restored >= 95 %,
    damage <= 1 %. Damage 0 is drawn at 0.01 % (log axis)."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    sets = list(dict.fromkeys(r["set"] for r in rows))
    fig, axes = plt.subplots(
        2, len(sets), figsize=(4.4 * len(sets), 7.6), squeeze=False, gridspec_kw={"height_ratios": [1, 1.3]}
    )
    for col, name in enumerate(sets):
        mine = [r for r in rows if r["set"] == name and r["method"] != "none"]
        for row, (low, labels) in enumerate(((0, False), (80, True))):
            ax = axes[row][col]
            ax.fill_between([0.008, 1.0], 95, 100.5, color="0.9", zorder=0)
            for r in mine:
                x, y = max(r["damage_%"], 0.01), r["restored_%"]
                if y < low:
                    continue
                jar = r["method"].startswith("jar")
                ax.scatter(
                    x,
                    y,
                    s=40 if r["method"] == "jar" else 24,
                    zorder=3,
                    color="tab:red" if r["method"] == "jar" else ("tab:orange" if jar else "tab:blue"),
                )
                if labels or y < 80:
                    ax.annotate(
                        SHORT_NAMES.get(r["method"], r["method"]),
                        (x, y),
                        fontsize=7,
                        xytext=(4, 2),
                        textcoords="offset points",
                    )
            ax.set_xscale("log")
            ax.set_xlim(0.008, 40)
            ax.set_ylim(low, 100.5)
            ax.grid(True, which="major", lw=0.3)
            if row == 0:
                ax.set_title(name)
            else:
                ax.set_xlabel("damage (% of good keypoints moved > 5 % of size)")
            if col == 0:
                ax.set_ylabel("restored (% of corrupted frames)" + (", enlarged" if row else ""))
    fig.tight_layout()
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path, dpi=100)
    plt.close(fig)


def _fmt(row: dict) -> str:
    return "  ".join(f"{k}={v:.2f}" if isinstance(v, float) else f"{k}={v}" for k, v in row.items())


def markdown(rows: list[dict]) -> str:
    if not rows:
        return ""
    keys = list(rows[0])
    lines = ["| " + " | ".join(keys) + " |", "|" + "---|" * len(keys)]
    for r in rows:
        lines.append("| " + " | ".join(f"{r[k]:.2f}" if isinstance(r[k], float) else str(r[k]) for k in keys) + " |")
    return "\n".join(lines)


BEGIN, END = "<!-- bench.py tables: begin -->", "<!-- bench.py tables: end -->"


def machine() -> str:
    import platform

    import torch

    return (
        f"{platform.machine()}, {os.cpu_count()} cores ({platform.processor() or 'cpu'}), Python "
        f"{platform.python_version()}, numpy {np.__version__}, torch {torch.__version__}, "
        f"load average at the end {os.getloadavg()[0]:.1f}"
    )


def update_docs(path: Path, text: str) -> None:
    """Put the tables between the markers of ``path`` (the rest of the document is kept)."""
    doc = path.read_text() if path.exists() else f"{BEGIN}\n{END}\n"
    head, _, rest = doc.partition(BEGIN)
    _, _, tail = rest.partition(END)
    path.write_text(f"{head}{BEGIN}\n{text}\n{END}{tail}")


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--data", type=Path, default=DEFAULT_DATA)
    parser.add_argument("--methods", default="jar,jar:smooth,jar-smoothnet," + ",".join(PEERS))
    parser.add_argument("--sets", default="penn,bonn-dense,bonn-sparse,mocap,pose2sim")
    parser.add_argument("--sections", default="outliers,jitter,mocap,pose2sim")
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument(
        "--protocol",
        choices=corruption.PROTOCOLS,
        default=corruption.DEFAULT_PROTOCOL,
        help="corruption protocol (jarfix/research/benchmark/corruption.py): errors repeated on "
        "neighbouring labelled frames (labelled), or the earlier one (old)",
    )
    parser.add_argument("--limit", type=int, help="at most this many files per set (quick runs)")
    parser.add_argument("--speed", action="store_true", help="also time the CLI end to end per method")
    parser.add_argument("--json", type=Path)
    parser.add_argument("--markdown", type=Path)
    parser.add_argument("--docs", type=Path, help="rewrite the tables section of this file (docs/accuracy.md)")
    parser.add_argument("--plot", type=Path, help="draw restored against damage per set into this PNG")
    parser.add_argument("--plot-from", type=Path, help="only draw --plot from an earlier --json output")
    args = parser.parse_args()
    if args.plot_from:
        plot_outliers(json.loads(args.plot_from.read_text())["outliers"], args.plot)
        return
    methods = args.methods.split(",")
    sets = args.sets.split(",")
    sections = args.sections.split(",")
    settings = pipeline.Settings()
    tables: dict[str, list[dict]] = {
        "outliers": [],
        "breakdown": [],
        "jitter": [],
        "mocap": [],
        "pose2sim": [],
        "speed": [],
    }
    for name in sets:
        if name == "mocap":
            if "mocap" in sections:
                tables["mocap"] += mocap_rows(args.data, methods, settings, args.seed, args.limit, args.protocol)
            continue
        if name == "pose2sim":
            if "pose2sim" in sections:
                tables["pose2sim"] += pose2sim_rows(args.data, methods, settings)
            continue
        loaded = load_set(args.data, name, args.limit)
        print(f"# {name}: {len(loaded.sets)} files, {len(loaded.tracks)} tracks, {loaded.poses} poses", flush=True)
        if "outliers" in sections:
            rows, parts = outlier_rows(loaded, methods, settings, args.seed, args.protocol)
            tables["outliers"] += rows
            tables["breakdown"] += parts
        if "jitter" in sections:
            tables["jitter"] += jitter_rows(loaded, methods, settings)
    if args.speed:
        tables["speed"] = speed_rows(args.data, methods, args.limit)
        with tempfile.TemporaryDirectory() as tmp:
            tables["speed"].append(big_file_row(Path(tmp) / "big.json"))
            print(_fmt(tables["speed"][-1]), flush=True)
    if args.plot and tables["outliers"]:
        plot_outliers(tables["outliers"], args.plot)
    if args.json:
        args.json.parent.mkdir(parents=True, exist_ok=True)
        args.json.write_text(json.dumps(tables, indent=1))
    text = "\n\n".join(f"### {k}\n\n{markdown(v)}" for k, v in tables.items() if v)
    if args.markdown:
        args.markdown.parent.mkdir(parents=True, exist_ok=True)
        args.markdown.write_text(text + "\n")
    if args.docs:
        command = "python scripts/bench.py " + " ".join(sys.argv[1:])
        update_docs(args.docs, f"Command: `{command}`\n\nMachine: {machine()}\n\n{text}")
    print(text)


if __name__ == "__main__":
    main()
