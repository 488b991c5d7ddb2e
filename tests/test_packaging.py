"""The package as users install it: the wheel and the sdist built (python -m build), the wheel installed with
its dependencies into a fresh venv without torch, and the command run there on the README's example, a
results list (auto picks the detector profile), --profile detector, review and apply; twine check on both.
Its outputs are those of this checkout's jarfix, byte for byte.

Slow (a minute or two: the build and pip install numpy, scipy, pandas, ...): -m 'not packaging' leaves it out."""

import json
import os
import re
import shlex
import shutil
import subprocess
import sys
import venv
from pathlib import Path

import numpy as np
import pytest
from conftest import ROOT, coco_video_doc, results_list, run_cli

import jarfix

pytestmark = pytest.mark.packaging


def _run(args, cwd=None, env=None, check=True) -> subprocess.CompletedProcess:
    done = subprocess.run([str(a) for a in args], cwd=cwd, env=env, capture_output=True, text=True)
    if check and done.returncode != 0:
        pytest.fail(
            f"{' '.join(map(str, args))} exited {done.returncode}:\n{done.stdout[-2000:]}\n{done.stderr[-4000:]}"
        )
    return done


@pytest.fixture(scope="module")
def installed(tmp_path_factory):
    """(dist folder, venv's bin folder, a clean environment for it): built and installed once."""
    pytest.importorskip("build")
    pytest.importorskip("twine")
    top = tmp_path_factory.mktemp("packaging")
    dist = top / "dist"
    _run([sys.executable, "-m", "build", "--outdir", dist, ROOT])
    env = {k: v for k, v in os.environ.items() if k not in ("PYTHONPATH", "VIRTUAL_ENV", "PYTHONHOME")}
    venv.EnvBuilder(with_pip=True, clear=True).create(top / "venv")
    bin_dir = top / "venv" / ("Scripts" if os.name == "nt" else "bin")
    (wheel,) = dist.glob("jarfix-*.whl")
    _run([bin_dir / "python", "-m", "pip", "install", "-q", wheel], env=env)
    return dist, bin_dir, env


def test_twine_check_passes_on_the_wheel_and_the_sdist(installed):
    dist, _, _ = installed
    built = sorted(p.name for p in dist.iterdir())
    assert len(built) == 2 and built[0].endswith(".whl") and built[1].endswith(".tar.gz")
    done = _run([sys.executable, "-m", "twine", "check", "--strict", *sorted(dist.iterdir())])
    assert done.stdout.count("PASSED") == 2


def test_the_installed_package_has_no_torch_and_its_version(installed, tmp_path):
    _, bin_dir, env = installed
    done = _run(
        [
            bin_dir / "python",
            "-c",
            "import importlib.util, jarfix; print(importlib.util.find_spec('torch'), "
            "jarfix.__version__, jarfix.__file__)",
        ],
        cwd=tmp_path,
        env=env,
    )
    spec, version, where = done.stdout.split()
    assert spec == "None" and version == jarfix.__version__ and str(ROOT) not in where
    assert _run([bin_dir / "jarfix", "--version"], env=env).stdout == f"jarfix {jarfix.__version__}\n"
    done = _run(
        [
            bin_dir / "python",
            "-c",
            "import importlib.metadata as m; d = m.metadata('jarfix'); "
            "print(d['License-Expression'], d['License-File'])",
        ],
        cwd=tmp_path,
        env=env,
    )
    assert done.stdout.split() == ["MIT", "LICENSE"]


def _readme_setup_command() -> list[str]:
    """The jarfix command of the README's set-up line (after its pip install)."""
    text = (ROOT / "README.md").read_text()
    line = re.search(r"## Set-up on a fresh machine.*?```bash\n(.*?)\n```", text, re.S).group(1)
    assert "torch" not in line  # the main job needs no torch
    command = line.split("&&")[-1].strip()
    assert command.startswith(".venv/bin/jarfix ")
    return shlex.split(command)[1:]


def test_the_readme_examples_run_in_the_installed_package(installed, tmp_path, capsys):
    _, bin_dir, env = installed
    args = _readme_setup_command()
    (tmp_path / "wheel").mkdir()
    shutil.copytree(ROOT / "examples", tmp_path / "wheel" / "examples")
    shutil.copytree(ROOT / "examples", tmp_path / "examples")
    _run([bin_dir / "jarfix", *args], cwd=tmp_path / "wheel", env=env)
    cwd = Path.cwd()
    os.chdir(tmp_path)
    try:
        assert run_cli(args + ["--jobs", "1"], capsys)[0] == 0
    finally:
        os.chdir(cwd)
    out = next(a for a in args if a.endswith(".json") and not a.startswith("examples/"))
    assert (tmp_path / "wheel" / out).read_bytes() == (tmp_path / out).read_bytes()
    assert (tmp_path / "wheel" / "out" / "report" / "report.html").is_file()
    # the Python section
    block = re.findall(r"```python\n(.*?)```", (ROOT / "README.md").read_text(), re.S)[0]
    done = _run([bin_dir / "python", "-c", block], cwd=tmp_path / "wheel", env=env)
    assert done.stdout.splitlines()[-1] == "(46, 17, 2) 2"


def _inputs(folder: Path) -> dict:
    """A results list and its ground truth, a COCO file with keypoint_scores, a PoseTrack file (the example)."""
    folder.mkdir()
    doc = coco_video_doc(num_frames=40)
    results = results_list(doc, np.random.default_rng(5))
    results[20]["keypoints"][15:17] = [v + 60 for v in results[20]["keypoints"][15:17]]
    scored = json.loads(json.dumps(doc))
    rng = np.random.default_rng(6)
    for a in scored["annotations"]:
        a["keypoint_scores"] = np.round(rng.uniform(0.2, 1.0, 13), 3).tolist()
    paths = {"results": results, "gt": {k: doc[k] for k in ("images", "videos", "categories")}, "scored": scored}
    for name, value in paths.items():
        (folder / f"{name}.json").write_text(json.dumps(value))
    shutil.copy(ROOT / "examples" / "walk_posetrack18.json", folder / "walk.json")
    return {name: folder / f"{name}.json" for name in (*paths, "walk")}


def test_results_list_detector_profile_review_and_apply_in_the_installed_package(installed, tmp_path, capsys):
    _, bin_dir, env = installed
    f = _inputs(tmp_path / "in")
    runs = {  # output name: the command's arguments (OUT last where there is one)
        "auto.json": ["coco", f["results"], "--images", f["gt"]],
        "detector.json": ["coco", f["scored"], "--profile", "detector"],
        "walk_detector.json": ["posetrack", f["walk"], "--profile", "detector"],
    }
    for side in ("wheel", "here"):
        (tmp_path / side).mkdir()
        for name, args in runs.items():
            full = args[:2] + [tmp_path / side / name] + args[2:] + ["--jobs", "1"]
            if side == "wheel":
                done = _run([bin_dir / "jarfix", *full], env=env)
                if name == "auto.json":
                    assert "profile detector: 1 file(s) (a COCO results list)" in done.stdout
            else:
                assert run_cli(full, capsys)[0] == 0
        review = ["review", f["results"], tmp_path / side / "rv", "--images", f["gt"], "--quiet"]
        apply = [
            "apply",
            f["results"],
            tmp_path / side / "rv" / "decisions.json",
            tmp_path / side / "applied.json",
            "--accept-all",
            "--quiet",
        ]
        if side == "wheel":
            _run([bin_dir / "jarfix", *review], env=env)
            _run([bin_dir / "jarfix", *apply], env=env)
        else:
            assert run_cli(review, capsys)[0] == 0 and run_cli(apply, capsys)[0] == 0
    for name in (*runs, "applied.json"):
        assert (tmp_path / "wheel" / name).read_bytes() == (tmp_path / "here" / name).read_bytes(), name
    assert (tmp_path / "wheel" / "applied.json").read_bytes() == (tmp_path / "wheel" / "auto.json").read_bytes()
    assert json.loads((tmp_path / "wheel" / "rv" / "decisions.json").read_text())["proposals"]
