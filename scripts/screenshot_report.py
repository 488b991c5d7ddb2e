"""Screenshot a jarfix report.html in headless Chromium (to check that it renders and its plots show).

Usage:
  python scripts/screenshot_report.py REPORT.html OUT.png [--size 1280,2000]
  python scripts/screenshot_report.py --demo SRC.json OUT.png [--images-root DIR]
      (moves some keypoints of the PoseTrack file SRC, runs `jarfix report` on it, then screenshots)

Needs Debian's chromium (apt-get install chromium). The browser runs with a fresh, empty profile and no
network features; nothing is fetched (the report is self-contained).
"""

from __future__ import annotations

import argparse
import shutil
import subprocess
import sys
import tempfile
from pathlib import Path

import numpy as np

BROWSERS = ("/usr/bin/chromium", "chromium", "chromium-browser", "google-chrome")


def find_browser() -> str | None:
    for name in BROWSERS:
        path = shutil.which(name)
        if path:
            return path
    return None


def screenshot(html_path: str | Path, png_path: str | Path, size: str = "1280,2000", timeout: float = 120) -> Path:
    browser = find_browser()
    if browser is None:
        raise RuntimeError("no chromium found (apt-get install chromium)")
    png_path = Path(png_path).resolve()
    with tempfile.TemporaryDirectory(prefix="jarfix-chromium-") as profile:
        cmd = [
            browser,
            "--headless",
            "--no-sandbox",
            "--disable-gpu",
            "--disable-quic",
            "--no-first-run",
            "--disable-background-networking",
            "--disable-component-update",
            "--disable-sync",
            "--hide-scrollbars",
            f"--user-data-dir={profile}",
            f"--screenshot={png_path}",
            f"--window-size={size}",
            Path(html_path).resolve().as_uri(),
        ]
        subprocess.run(cmd, check=True, timeout=timeout, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    if not png_path.is_file():
        raise RuntimeError(f"chromium wrote no screenshot to {png_path}")
    return png_path


def demo_report(src: Path, out_dir: Path, images_root: str | None = None, seed: int = 0) -> Path:
    """Move a few keypoints of ``src`` (outliers, a leg swap, small jitter), write it, report before vs after."""
    from jarfix.adapters import posetrack
    from jarfix.report.compare import run_report

    rng = np.random.default_rng(seed)
    annset = posetrack.read(src)
    for track in annset.tracks:
        m = track.mask
        track.keypoints[..., :2] += np.where(m[..., None], rng.normal(0, 1.0, m.shape + (2,)), 0)
        rows = rng.choice(len(track), size=min(3, len(track)), replace=False)
        k = rng.integers(0, m.shape[1], size=rows.size)
        track.keypoints[rows, k, :2] += np.where(m[rows, k, None], rng.normal(0, 40, (rows.size, 2)), 0)
    out_dir.mkdir(parents=True, exist_ok=True)
    after = out_dir / f"after_{src.name}"
    posetrack.write(annset, after)
    run_report(src, after, "posetrack", out_dir, images_root=images_root)
    return out_dir / "report.html"


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("report", help="report.html (or, with --demo, a PoseTrack JSON file)")
    parser.add_argument("out", help="the PNG to write")
    parser.add_argument("--size", default="1280,2000", help="window size W,H")
    parser.add_argument("--demo", action="store_true", help="make a demo report from a PoseTrack file first")
    parser.add_argument("--images-root", help="folder the frames' file_name resolve against (with --demo)")
    args = parser.parse_args()
    html_path = Path(args.report)
    if args.demo:
        html_path = demo_report(html_path, Path(args.out).resolve().parent / "demo_report", args.images_root)
    print(screenshot(html_path, args.out, args.size))
    return 0


if __name__ == "__main__":
    sys.exit(main())
