import json
import subprocess
import sys
from pathlib import Path

import pytest

from jarfix.api import LAYOUTS, PENN13
from jarfix.research.benchmark import example as make_example  # the shipped example's generator

ROOT = Path(__file__).resolve().parents[1]
SHARED_DATA = ROOT.parent / "shared" / "data"


def pytest_collection_modifyitems(items):
    """The tests that read ../shared/data carry the shared_data marker (``-m "not shared_data"``)."""
    for item in items:
        if "shared_data" in getattr(item, "fixturenames", ()):
            item.add_marker(pytest.mark.shared_data)


@pytest.fixture
def shared_data() -> Path:
    if not SHARED_DATA.is_dir():
        pytest.skip("../shared/data is not present")
    return SHARED_DATA


@pytest.fixture
def example_doc() -> dict:
    return make_example.make_document(seed=1)


@pytest.fixture
def example_file(tmp_path, example_doc) -> Path:
    path = tmp_path / "in" / "video.json"
    path.parent.mkdir()
    path.write_text(json.dumps(example_doc, indent=2))
    return path


def coco_video_doc(num_frames: int = 20, with_tracks: bool = True) -> dict:
    """A small COCO-video document in Penn Action's layout (13 keypoints, 'head' first)."""
    names = list(PENN13)
    skeleton = [[a + 1, b + 1] for a, b in LAYOUTS["penn13"].skeleton]
    doc = make_example.make_document(seed=2, num_frames=num_frames, sparse=False)
    keep = [0, 5, 6, 7, 8, 9, 10, 11, 12, 13, 14, 15, 16]
    images = [
        {
            "id": i + 1,
            "file_name": f"v/{i:06d}.jpg",
            "video_id": 7,
            "frame_id": i,
            "width": 640,
            "height": 360,
            "extra": {"k": [1, 2]},
        }
        for i in range(num_frames)
    ]
    annotations = []
    for n, a in enumerate(a for a in doc["annotations"] if a["track_id"] == 0):
        kp = a["keypoints"]
        new = []
        for k in keep:
            new += kp[3 * k : 3 * k + 2] + [2]
        ann = {
            "id": n + 1,
            "image_id": a["image_id"] - 10000000000 + 1,
            "category_id": 1,
            "keypoints": new,
            "num_keypoints": 13,
            "bbox": a["bbox"],
            "area": 100.5,
            "iscrowd": 0,
        }
        if with_tracks:
            ann["track_id"] = 1
        annotations.append(ann)
    return {
        "info": {"description": "test"},
        "videos": [{"id": 7}],
        "images": images,
        "annotations": annotations,
        "categories": [
            {"id": 1, "name": "person", "supercategory": "person", "keypoints": names, "skeleton": skeleton}
        ],
    }


def results_list(doc: dict, rng) -> list:
    """The document's poses as a detector's COCO results list: noise added, confidences in the visibility slots."""
    import numpy as np

    results = []
    for a in doc["annotations"]:
        kp = np.reshape(a["keypoints"], (-1, 3)).astype(float)
        kp[:, :2] += rng.normal(0, 2, kp[:, :2].shape)
        kp[:, 2] = np.round(rng.uniform(0.05, 1.0, len(kp)), 3)
        results.append(
            {
                "image_id": a["image_id"],
                "category_id": 1,
                "keypoints": kp.ravel().tolist(),
                "score": float(kp[:, 2].mean()),
            }
        )
    return results


def run_script(name: str, *args) -> str:
    """scripts/<name> run as its own process with ``args``; its standard output (it must succeed)."""
    return subprocess.run(
        [sys.executable, str(ROOT / "scripts" / name), *map(str, args)], capture_output=True, text=True, check=True
    ).stdout


def run_cli(args, capsys):
    """The ``jarfix`` command in this process: (exit code, stdout, stderr)."""
    from jarfix.cli import main

    code = main([str(a) for a in args])
    out = capsys.readouterr()
    return code, out.out, out.err


def file_tree(folder: Path) -> dict[str, bytes]:
    """Every file below ``folder`` (hidden ones included) by relative path, with its bytes."""
    return {p.relative_to(folder).as_posix(): p.read_bytes() for p in sorted(folder.rglob("*")) if p.is_file()}


def write_videos(folder: Path, count: int, num_frames: int = 30) -> Path:
    """``count`` synthetic PoseTrack files (the example's generator, seeds 0..count-1) in ``folder``."""
    folder.mkdir(parents=True, exist_ok=True)
    for seed in range(count):
        (folder / f"v{seed}.json").write_text(json.dumps(make_example.make_document(seed=seed, num_frames=num_frames)))
    return folder


def people_document(people: int = 6, num_frames: int = 150) -> dict:
    """One PoseTrack document of ``people`` people (pairs of the example's), densely labelled."""
    doc = None
    for first in range(0, people, 2):
        part = make_example.make_document(seed=first, num_frames=num_frames, sparse=False)
        for a in part["annotations"]:
            a["track_id"] += first
            a["id"] = a["id"] * 1000 + first
        doc = part if doc is None else {**doc, "annotations": doc["annotations"] + part["annotations"]}
    return doc
