"""The decisions file (decisions.json): what `jarfix review` proposed for one input, and what a person
(the review page) or a script (`jarfix apply --accept-all`, ...) decided.

    {"format": "jarfix-decisions", "version": 1, "jarfix": "0.1.0",
     "input": {"path": "IN.json", "format": "posetrack",     # IN: one file, or a folder of them
               "files": [{"name": "IN.json", "sha256": "...", "profile": "annotations"}]},  # relative names
     "settings": {...},            # the fix settings the proposals were made with, before the profile
     "profile": "auto",            # as asked (auto: chosen per file, each file's "profile" above)
     "explicit": {},               # settings given on top of the profile
     "smoothing": "skip",          # or "apply": also write the smoothing of the other keypoints
     "smoothing_keypoints": 812,   # how many keypoints that smoothing moves
     "proposals": [{"id": 0, "kind": "swap", "file": "IN.json", "video": ..., "track": ..., "frames": [...],
                    "keypoints": [...], "confidence": 0.93,
                    "changes": [[frame, keypoint, before_x, before_y, after_x, after_y], ...],
                    "decision": null}, ...]}    # "accept", "reject" or null (undecided)

`jarfix apply` re-runs fix mode with ``settings`` (deterministic) and requires the proposals it gets
to be exactly those recorded, so that a decision can never land on another change than the one shown.
"""
from __future__ import annotations

import dataclasses
import json
import os
from pathlib import Path

from jarfix import __version__, files, profiles
from jarfix.settings import Settings
from jarfix.errors import InputError
from jarfix.jsonio import load_json, write_text_atomic

FORMAT = "jarfix-decisions"
VERSION = 1
DECISIONS = ("accept", "reject", None)
SMOOTHING = ("apply", "skip")
NOT_RECORDED = ("device", "threads", "refiner")  # how to compute (on CPU, with the shipped refiner), not what


def settings_record(settings: Settings) -> dict:
    if settings.refiner is not None or settings.device != "cpu":
        raise InputError("proposals for review are made on CPU with the shipped refiner")
    return {k: v for k, v in dataclasses.asdict(settings).items() if k not in NOT_RECORDED}


def settings_from_record(record, source: str) -> Settings:
    if not isinstance(record, dict):
        raise InputError("must be an object", source, "settings")
    known = {f.name for f in dataclasses.fields(Settings)} - set(NOT_RECORDED)
    unknown = sorted(set(record) - known)
    if unknown:
        raise InputError(f"unknown setting {unknown[0]!r} (made by another jarfix version?)", source, "settings")
    settings = Settings(**record)
    if settings.method != "jar" or settings.mode != "fix":
        raise InputError("proposals come from method jar, mode fix only", source, "settings")
    return settings


def input_files(src: Path) -> list[files.Job]:
    """The annotation files of IN (one file, or every *.json below a folder), named as decisions.json
    names them: by their path relative to the folder, a single file by its own name."""
    if not src.exists():
        raise InputError("no such file or folder", str(src))
    if files.archive_kind(src) and not src.is_dir():
        raise InputError("review an archive's files unpacked, as a folder", str(src))
    jobs = files.plan_jobs(src, src)
    return jobs if src.is_dir() else [files.Job(src, src, src.name)]


def new_document(src: Path, jobs: list[files.Job], fmt: str, settings: Settings, profile: str, explicit: dict,
                 chosen: list[str], proposals: list[dict], smoothing_keypoints: int) -> dict:
    """``settings``: before the profiles; ``profile``: as asked (auto: chosen per file, ``chosen``);
    ``explicit``: the settings given on top of the profile."""
    return {"format": FORMAT, "version": VERSION, "jarfix": __version__,
            "input": {"path": src.name, "format": fmt,
                      "files": [{"name": j.name, "sha256": files.file_sha256(j.source), "profile": c}
                                for j, c in zip(jobs, chosen)]},
            "settings": settings_record(settings), "profile": profile, "explicit": dict(explicit),
            "smoothing": "skip", "smoothing_keypoints": int(smoothing_keypoints), "proposals": proposals}


def write(doc: dict, path: str | os.PathLike) -> None:
    """Indented, one proposal a line (easy to read and to diff)."""
    head = json.dumps({k: v for k, v in doc.items() if k != "proposals"}, indent=1, ensure_ascii=False,
                      allow_nan=False)
    rows = ",\n  ".join(json.dumps(p, ensure_ascii=False, allow_nan=False) for p in doc["proposals"])
    write_text_atomic(path, head[:-2] + ',\n "proposals": [' + (f"\n  {rows}\n " if rows else "") + "]\n}\n")


def read(path: str | os.PathLike) -> dict:
    """Read and validate a decisions file; InputError (naming the file and the JSON path) if it is not one."""
    source = str(path)
    doc, _ = load_json(path)
    if not isinstance(doc, dict) or doc.get("format") != FORMAT:
        raise InputError(f"not a jarfix decisions file (no \"format\": \"{FORMAT}\")", source)
    if doc.get("version") != VERSION:
        raise InputError(f"version {doc.get('version')!r}: this jarfix reads version {VERSION}", source, "version")
    inp = doc.get("input")
    listed = inp.get("files") if isinstance(inp, dict) else None
    if (not isinstance(listed, list) or inp.get("format") not in ("posetrack", "coco")
            or not all(isinstance(f, dict) and isinstance(f.get("name"), str) and isinstance(f.get("sha256"), str)
                       for f in listed)):
        raise InputError("must be an object with 'format' (posetrack or coco) and 'files' ([{name, sha256}])",
                         source, "input")
    if doc.get("smoothing") not in SMOOTHING:
        raise InputError(f"must be \"apply\" or \"skip\", got {doc.get('smoothing')!r}", source, "smoothing")
    proposals = doc.get("proposals")
    if not isinstance(proposals, list):
        raise InputError("must be a list", source, "proposals")
    for i, p in enumerate(proposals):
        if not isinstance(p, dict) or not all(k in p for k in ("id", "kind", "confidence", "changes")):
            raise InputError("must be an object with id, kind, confidence, changes", source, f"proposals[{i}]")
        if p.get("decision") not in DECISIONS:
            raise InputError(f"must be \"accept\", \"reject\" or null, got {p.get('decision')!r}", source,
                             f"proposals[{i}].decision")
    settings_from_record(doc.get("settings"), source)
    if doc.get("profile") not in profiles.CHOICES:
        raise InputError(f"must be one of {', '.join(profiles.CHOICES)}, got {doc.get('profile')!r}", source, "profile")
    explicit = doc.get("explicit")
    if not isinstance(explicit, dict) or set(explicit) - {f.name for f in dataclasses.fields(Settings)}:
        raise InputError("must be an object of settings", source, "explicit")
    return doc


def check_input(doc: dict, jobs: list[files.Job], decisions_path: str | os.PathLike) -> None:
    """Refuse decisions made for another input (another file, another version of it, other files)."""
    source = str(decisions_path)
    recorded = {f["name"]: f["sha256"] for f in doc["input"]["files"]}
    here = {j.name: j for j in jobs}
    missing, extra = sorted(set(recorded) - set(here)), sorted(set(here) - set(recorded))
    if missing or extra:
        what = f"{len(missing)} of its files are not in the input (first {missing[0]})" if missing else \
            f"the input has {len(extra)} file(s) it does not cover (first {extra[0]})"
        raise InputError(f"made for another input ({doc['input'].get('path')}): {what}", source)
    for name, digest in recorded.items():
        got = files.file_sha256(here[name].source)
        if got != digest:
            raise InputError(f"made for another input: {here[name].source} has sha256 {got[:12]}..., the decisions "
                             f"were made for {name} with sha256 {digest[:12]}...", source)
