"""Check that two versions of jarfix write byte-identical output on every JSON file of a data folder.

    python scripts/check_identical.py OLD_REF [--new NEW_REF] [--data ../shared/data] [--methods jar none savgol]

OLD_REF (and NEW_REF, default: this working tree as it is) is checked out into a temporary git
worktree and run from there with its own import path (the installed jarfix is not used, so both
versions share only the venv's third-party packages). Both commands run on the whole data folder
(every ``*.json`` below it; files of the other format fail in both, and their error lines are
compared too), once per method (``jar``: the default settings, with ``--report``);
COCO results lists (``*/detections/camNN.json``) run one by one with their ``camNN_images.json``.
Compared: exit status, stdout (the summary), stderr (its error lines; the progress bars are left out) and every
output file, byte for byte. Exit status 0 when all
are identical, 1 otherwise (the differences are listed).
"""

from __future__ import annotations

import argparse
import filecmp
import os
import re
import subprocess
import sys
import tempfile
import time
from pathlib import Path

REPO = Path(__file__).resolve().parents[1]

# Runs jarfix.cli from the tree given first, as installed: jarfix.adapters is the tree's adapters/.
LAUNCHER = """import sys
tree = sys.argv.pop(1)
sys.path.insert(0, tree)
import jarfix
jarfix.__path__.append(tree)
assert jarfix.__file__.startswith(tree), (jarfix.__file__, tree)
from jarfix.cli import main
sys.exit(main(sys.argv[1:]))
"""


def runs(data: Path, methods: list[str]) -> list[tuple[str, list[str]]]:
    """(name, arguments after the output path's placeholder {out}) of every run."""
    out = []
    for command in ("posetrack", "coco"):
        for method in methods:  # the default settings (jar) with --report: the same output, and the report
            extra = ["--report", "{out}.report"] if method == "jar" else ["--method", method]
            out.append((f"{command}-{method}", [command, str(data), "{out}", *extra]))
    for results in sorted(data.glob("*/detections/*.json")):
        if results.name.endswith("_images.json"):
            continue
        images = results.with_name(results.stem + "_images.json")
        if images.is_file():
            for method in methods:
                extra = [] if method == "jar" else ["--method", method]
                out.append(
                    (
                        f"coco-{method}-{results.parent.parent.name}-{results.stem}",
                        ["coco", str(results), "{out}.json", "--images", str(images), *extra],
                    )
                )
    return out


def run_all(tree: Path, launcher: Path, work: Path, plan) -> dict[str, tuple[int, bytes, bytes]]:
    results = {}
    env = {**os.environ, "PYTHONPATH": "", "OMP_NUM_THREADS": "1"}
    for name, args in plan:
        out = work / name
        argv = [a.replace("{out}", str(out)) for a in args]
        p = subprocess.run([sys.executable, str(launcher), str(tree), *argv], capture_output=True, env=env, cwd=work)
        results[name] = (p.returncode, p.stdout.replace(str(work).encode(), b"<out>"), _messages(p.stderr, work))
    return results


def _messages(stderr: bytes, work: Path) -> bytes:
    """stderr without its progress bars (their timings differ from run to run)."""
    lines = re.split(rb"[\r\n]", stderr.replace(str(work).encode(), b"<out>"))
    return b"\n".join(line for line in lines if line.startswith((b"jarfix", b"  ")) or b"failed" in line)


def differing_files(a: Path, b: Path) -> list[str]:
    """Relative paths that differ (or exist on one side only) below a and b."""
    names = {str(p.relative_to(a)) for p in a.rglob("*") if p.is_file()} | {
        str(p.relative_to(b)) for p in b.rglob("*") if p.is_file()
    }
    return sorted(
        n for n in names if not ((a / n).is_file() and (b / n).is_file() and filecmp.cmp(a / n, b / n, shallow=False))
    )


def checkout(ref: str, where: Path) -> Path:
    subprocess.run(["git", "-C", str(REPO), "worktree", "add", "--detach", "-q", str(where), ref], check=True)
    return where


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("old", help="git ref of the old code")
    parser.add_argument("--new", help="git ref of the new code (default: this working tree)")
    parser.add_argument("--data", type=Path, default=REPO.parent / "shared" / "data")
    parser.add_argument("--methods", nargs="+", default=["jar", "none", "savgol"])
    args = parser.parse_args(argv)
    data = args.data.resolve()
    files = sorted(data.rglob("*.json"))
    plan = runs(data, args.methods)
    print(f"{len(files)} JSON files below {data}; {len(plan)} runs per version", flush=True)
    with tempfile.TemporaryDirectory(prefix="check_identical_") as tmp:
        tmp = Path(tmp)
        launcher = tmp / "launch.py"
        launcher.write_text(LAUNCHER)
        trees = {"old": checkout(args.old, tmp / "old_tree")}
        trees["new"] = checkout(args.new, tmp / "new_tree") if args.new else REPO
        try:
            got = {}
            for side, tree in trees.items():
                start = time.perf_counter()
                (tmp / side).mkdir()
                got[side] = run_all(tree, launcher, tmp / side, plan)
                print(
                    f"{side} ({args.old if side == 'old' else args.new or 'working tree'}): "
                    f"{time.perf_counter() - start:.0f} s",
                    flush=True,
                )
            bad = []
            for name, _ in plan:
                if got["old"][name] != got["new"][name]:
                    bad.append(f"{name}: exit status, stdout or stderr differ")
            bad += [f"output file differs: {n}" for n in differing_files(tmp / "old", tmp / "new")]
            outputs = sum(1 for p in (tmp / "new").rglob("*") if p.is_file())
            for line in bad:
                print(line)
            failed = sum(1 for r in got["new"].values() if r[0] != 0)
            print(
                f"{'IDENTICAL' if not bad else 'DIFFERENT'}: {len(plan)} runs ({failed} with exit status != 0 "
                f"in both, from files of the other format), {outputs} output files compared byte for byte; "
                f"{len(bad)} difference(s)"
            )
            return 1 if bad else 0
        finally:
            for tree in trees.values():
                if tree != REPO:
                    subprocess.run(["git", "-C", str(REPO), "worktree", "remove", "--force", str(tree)], check=False)


if __name__ == "__main__":
    sys.exit(main())
