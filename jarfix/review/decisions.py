"""The decisions file (decisions.json): what `jarfix review` proposed for one input, and what a person
(the review page) or a script (`jarfix apply --accept-all`, ...) decided.

    {"format": "jarfix-decisions", "version": 1, "jarfix": "0.1.0",
     "input": {"path": "IN.json", "format": "posetrack",     # IN: one file, or a folder of them
               "files": [{"name": "IN.json", "sha256": "...", "profile": "annotations"}],  # relative names
               "images": {"path": "GT.json", "sha256": "..."}},  # a results list's ground truth (only then)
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

import argparse
import dataclasses
import json
import os
import re
from importlib import resources
from pathlib import Path

from jarfix import __version__, argtypes, profiles
from jarfix.adapters.jsonio import load_json, surrogates_escaped, write_text_atomic
from jarfix.angles import decomposition
from jarfix.batch import files
from jarfix.errors import InputError
from jarfix.settings import DEFAULT_WINDOW, MAX_WINDOW, MIN_FPS, Settings

FORMAT = "jarfix-decisions"
VERSION = 1
DECISIONS = ("accept", "reject", None)
SMOOTHING = ("apply", "skip")
NOT_RECORDED = ("device", "threads", "refiner")  # how to compute (on CPU, with the shipped refiner), not what


def settings_record(settings: Settings) -> dict:
    if settings.refiner is not None or settings.device != "cpu":
        raise InputError("proposals for review are made on CPU with the shipped refiner")
    return {k: v for k, v in dataclasses.asdict(settings).items() if k not in NOT_RECORDED}


# Every recorded setting's check: its type and range, the command line's own limits where it has an option
# (--fps, --window, --stride and the fix options of jarfix.cli: argtypes.at_least), else the values that
# jarfix computes with. A value outside them is refused, naming the decisions file and its JSON path.
MAX_FRAMES = 2**53  # a count of frames (a running median's, the skeleton gap): no frame number is beyond 2^53


def _choice(*allowed):
    def check(value):
        if isinstance(value, str) and value in allowed:
            return value
        raise ValueError(f"must be {' or '.join(map(repr, allowed))}, got {_shown(value)}")

    return check


def _number(kind, minimum, exclusive: bool = False, maximum=None, optional: bool = False, off=None):
    """A JSON number of ``kind`` (an integer for int; not true/false) from ``minimum`` (above it with
    ``exclusive``: argtypes.at_least, the options' own check) to ``maximum``; ``optional``: null allowed;
    ``off``: a value allowed besides the range."""
    in_range = argtypes.at_least(minimum, kind, exclusive, maximum)

    def check(value):
        if value is None and optional:
            return None
        if isinstance(value, bool) or not isinstance(value, (int, float)) or (kind is int and isinstance(value, float)):
            what = "an integer" if kind is int else "a number"
            raise ValueError(f"must be {what}{' or null' if optional else ''}, got {_shown(value)}")
        if off is not None and value == off:
            return kind(value)
        try:
            checked = in_range(repr(value))
        except argparse.ArgumentTypeError as e:
            raise ValueError(f"{e}{f' (or {off}: off)' if off is not None else ''}") from None
        return checked

    return check


def _root(value):
    """null, or a keypoint (name or index) or a virtual root of jarfix.angles.skeleton; checked against each
    file's keypoints when the files are read (check_root)."""
    if (
        value is None
        or isinstance(value, str)
        or (isinstance(value, int) and not isinstance(value, bool) and value >= 0)
    ):
        return value
    raise ValueError(f"must be null, a keypoint name or a keypoint index, got {_shown(value)}")


def _weights(value):
    """The name of a refiner shipped in jarfix/weights (<name>.npz)."""
    if (
        isinstance(value, str)
        and re.fullmatch(r"[A-Za-z0-9_]+", value)
        and resources.files("jarfix").joinpath("weights", value + ".npz").is_file()
    ):
        return value
    raise ValueError(f"must name a refiner shipped in jarfix/weights, got {_shown(value)}")


def _shown(value) -> str:
    try:
        text = json.dumps(value, ensure_ascii=False)
    except RecursionError:
        return "a value nested too deeply to show"
    return text if len(text) <= 40 else text[:37] + "..."


_AT_LEAST_0 = _number(float, 0.0)  # the fix options' limit on the command line (jarfix.cli, _add_fix_options)
SETTING_CHECKS = {  # each recorded Settings field (all but NOT_RECORDED)
    "method": _choice("jar"),  # review proposes fix mode's corrections of the jar method only
    "mode": _choice("fix"),
    "fps": _number(float, MIN_FPS, optional=True),  # --fps
    "window": _number(int, 2, maximum=MAX_WINDOW, optional=True),  # --window
    "stride": _number(int, 1, maximum=MAX_WINDOW, optional=True),  # --stride
    "angle_kind": _choice(*decomposition.KINDS),
    "root": _root,
    "min_poses": _number(int, 0),  # --min-poses
    "outlier_threshold": _AT_LEAST_0,
    "outlier_threshold_alone": _AT_LEAST_0,
    "temporal_threshold": _AT_LEAST_0,
    "temporal_threshold_alone": _AT_LEAST_0,
    "accept_ratio": _AT_LEAST_0,
    "swap_accept_ratio": _AT_LEAST_0,
    "adaptive": _AT_LEAST_0,
    "swap_margin": _AT_LEAST_0,
    "smooth_cap": _AT_LEAST_0,
    "temporal_window": _number(int, 1, maximum=MAX_FRAMES),  # frames of a running median
    "skeleton_gap": _number(int, 0, maximum=MAX_FRAMES),  # frames; 0: never
    "profile": _choice(*profiles.PROFILES),
    # the detector's final smoothing: 0 or null off; below 1e-5 its banded solve is not reliably regular
    "final_smoothing": _number(float, 1e-5, maximum=1.0, optional=True, off=0),
    "confidence_floor": _number(float, 0.0, maximum=1.0),  # a detector confidence, 0 to 1
    "prediction_weight": _number(float, 0.0, maximum=1000.0),  # against confidences of at most 1
    "refiner_weights": _weights,
    "apply_threshold": _number(float, 0.0, maximum=1.0),  # a correction's confidence, 0 to 1
}
NOT_EXPLICIT = ("method", "mode", "profile")  # not given on top of a profile: the profile is "profile"


def check_setting(name: str, value, source: str, where: str):
    """``value`` of the setting ``name`` as SETTING_CHECKS allows it, else InputError at ``where``.``name``."""
    try:
        return SETTING_CHECKS[name](value)
    except ValueError as e:
        raise InputError(str(e), source, f"{where}.{name}") from None


def _unknown(name: str, source: str, where: str) -> InputError:
    if name in NOT_RECORDED:
        return InputError(
            f"{name!r} is not recorded: proposals are made on CPU with the shipped refiner", source, f"{where}.{name}"
        )
    return InputError(f"unknown setting {name!r} (made by another jarfix version?)", source, where)


def settings_from_record(record, source: str) -> Settings:
    if not isinstance(record, dict):
        raise InputError("must be an object", source, "settings")
    unknown = sorted(set(record) - set(SETTING_CHECKS))
    if unknown:
        raise _unknown(unknown[0], source, "settings")
    settings = Settings(**{name: check_setting(name, value, source, "settings") for name, value in record.items()})
    _check_stride(settings.window, settings.stride, source, "settings.stride")
    return settings


def _check_stride(window, stride, source: str, where: str) -> None:
    """A stride of at most the window, as jarfix.cli refuses it (or frames go unrefined)."""
    if stride and stride > (window or DEFAULT_WINDOW):
        raise InputError(f"stride {stride} is more than the window ({window or DEFAULT_WINDOW} frames)", source, where)


def explicit_from_record(record, source: str) -> dict:
    """The settings given on top of the profile, each checked as in ``settings``."""
    if not isinstance(record, dict):
        raise InputError("must be an object of settings", source, "explicit")
    for name in record:
        if name in NOT_EXPLICIT:
            raise InputError(
                f'cannot be given on top of the profile (the decisions file\'s "{name}" is '
                f"{'at the top level' if name == 'profile' else 'in settings'})",
                source,
                f"explicit.{name}",
            )
        if name not in SETTING_CHECKS:
            raise _unknown(name, source, "explicit")
    return {name: check_setting(name, value, source, "explicit") for name, value in record.items()}


def check_root(doc: dict, annsets: list, source: str) -> None:
    """The recorded base point (``root``) must be one of every file's keypoints (or a virtual root they have)."""
    from jarfix.angles.skeleton import build_tree

    where = "explicit" if "root" in doc["explicit"] else "settings"
    root = doc[where].get("root")
    if root is None:
        return
    for annset in annsets:
        try:
            build_tree(annset.layout, root=root)
        except ValueError as e:
            raise InputError(f"{e} (in {annset.source})", source, f"{where}.root") from None


def input_files(src: Path) -> list[files.Job]:
    """The annotation files of IN (one file, or every *.json below a folder), named as decisions.json
    names them: by their path relative to the folder, a single file by its own name."""
    if not src.exists():
        raise InputError("no such file or folder", str(src))
    if files.archive_kind(src) and not src.is_dir():
        raise InputError("review an archive's files unpacked, as a folder", str(src))
    jobs = files.plan_jobs(src, src)
    return jobs if src.is_dir() else [files.Job(src, src, src.name)]


def new_document(
    src: Path,
    jobs: list[files.Job],
    fmt: str,
    settings: Settings,
    profile: str,
    explicit: dict,
    chosen: list[str],
    proposals: list[dict],
    smoothing_keypoints: int,
    images=None,
) -> dict:
    """``settings``: before the profiles; ``profile``: as asked (auto: chosen per file, ``chosen``);
    ``explicit``: the settings given on top of the profile; ``images``: the ground truth of results lists."""
    inp = {
        "path": src.name,
        "format": fmt,
        "files": [{"name": j.name, "sha256": files.file_sha256(j.source), "profile": c} for j, c in zip(jobs, chosen)],
    }
    if images is not None:
        inp["images"] = {"path": str(images), "sha256": files.file_sha256(images)}
    return {
        "format": FORMAT,
        "version": VERSION,
        "jarfix": __version__,
        "input": inp,
        "settings": settings_record(settings),
        "profile": profile,
        "explicit": dict(explicit),
        "smoothing": "skip",
        "smoothing_keypoints": int(smoothing_keypoints),
        "proposals": proposals,
    }


def write(doc: dict, path: str | os.PathLike) -> None:
    """Indented, one proposal a line (easy to read and to diff)."""
    head = json.dumps({k: v for k, v in doc.items() if k != "proposals"}, indent=1, ensure_ascii=False, allow_nan=False)
    rows = ",\n  ".join(json.dumps(p, ensure_ascii=False, allow_nan=False) for p in doc["proposals"])
    write_text_atomic(
        path, surrogates_escaped(head[:-2] + ',\n "proposals": [' + (f"\n  {rows}\n " if rows else "") + "]\n}\n")
    )


def read(path: str | os.PathLike) -> dict:
    """Read and validate a decisions file; InputError (naming the file and the JSON path) if it is not one."""
    source = str(path)
    doc, _ = load_json(path)
    if not isinstance(doc, dict) or doc.get("format") != FORMAT:
        raise InputError(f'not a jarfix decisions file (no "format": "{FORMAT}")', source)
    if doc.get("version") != VERSION:
        raise InputError(
            f"version {_shown(doc.get('version'))}: this jarfix reads version {VERSION}", source, "version"
        )
    inp = doc.get("input")
    listed = inp.get("files") if isinstance(inp, dict) else None
    if (
        not isinstance(listed, list)
        or inp.get("format") not in ("posetrack", "coco")
        or not all(
            isinstance(f, dict) and isinstance(f.get("name"), str) and isinstance(f.get("sha256"), str) for f in listed
        )
    ):
        raise InputError(
            "must be an object with 'format' (posetrack or coco) and 'files' ([{name, sha256}])", source, "input"
        )
    gt = inp.get("images")
    if gt is not None and not (
        isinstance(gt, dict) and isinstance(gt.get("path"), str) and isinstance(gt.get("sha256"), str)
    ):
        raise InputError("must be an object with 'path' and 'sha256'", source, "input.images")
    if doc.get("smoothing") not in SMOOTHING:
        raise InputError(f'must be "apply" or "skip", got {_shown(doc.get("smoothing"))}', source, "smoothing")
    proposals = doc.get("proposals")
    if not isinstance(proposals, list):
        raise InputError("must be a list", source, "proposals")
    for i, p in enumerate(proposals):
        if not isinstance(p, dict) or not all(k in p for k in ("id", "kind", "confidence", "changes")):
            raise InputError("must be an object with id, kind, confidence, changes", source, f"proposals[{i}]")
        if p.get("decision") not in DECISIONS:
            raise InputError(
                f'must be "accept", "reject" or null, got {_shown(p.get("decision"))}',
                source,
                f"proposals[{i}].decision",
            )
    settings = settings_from_record(doc.get("settings"), source)
    if doc.get("profile") not in profiles.CHOICES:
        raise InputError(
            f"must be one of {', '.join(profiles.CHOICES)}, got {_shown(doc.get('profile'))}", source, "profile"
        )
    doc["explicit"] = explicit = explicit_from_record(doc.get("explicit"), source)
    _check_stride(
        explicit.get("window", settings.window),
        explicit.get("stride", settings.stride),
        source,
        next((f"explicit.{k}" for k in ("stride", "window") if k in explicit), "settings.stride"),
    )
    return doc


def _short(digest: str) -> str:
    return f"{digest[:12]}..."


def check_input(doc: dict, jobs: list[files.Job], decisions_path: str | os.PathLike, folder: bool) -> list[str]:
    """Refuse decisions made for another input (another file, another version of it, other files); the
    names the decisions give the input's files, in ``jobs``' order. One file (not ``folder``) is matched by
    its SHA-256 whatever its name (a renamed copy is the same input); a folder's files by their relative
    names and their SHA-256."""
    source = str(decisions_path)
    listed = doc["input"]["files"]
    recorded = {f["name"]: f["sha256"] for f in listed}
    made_for = doc["input"].get("path")
    single = len(listed) == 1 and listed[0]["name"] == made_for  # review's record of one file (not a folder)
    if not folder:
        job = jobs[0]
        got = files.file_sha256(job.source)
        if len(listed) != 1:
            which = next((name for name, digest in recorded.items() if digest == got), None)
            raise InputError(
                f"made for a folder of {len(listed)} files ({made_for}), not for one file"
                + (f" (this file is its {which}: apply to the folder)" if which else ""),
                source,
            )
        ((name, digest),) = recorded.items()
        if got != digest:
            raise InputError(
                f"made for another input: {job.source} has sha256 {_short(got)}, the decisions were "
                f"made for {name} with sha256 {_short(digest)} (another file, or another version of "
                "it)",
                source,
            )
        return [name]
    here = {j.name: j for j in jobs}
    missing, extra = sorted(set(recorded) - set(here)), sorted(set(here) - set(recorded))
    if single and missing:
        raise InputError(f"made for one file ({made_for}), not for a folder", source)
    if missing or extra:
        what = (
            [f"{len(missing)} of its {len(recorded)} file(s) are not in the input (first {missing[0]})"]
            if missing
            else []
        ) + ([f"the input has {len(extra)} file(s) it does not cover (first {extra[0]})"] if extra else [])
        raise InputError(f"made for another input ({made_for}): {'; '.join(what)}", source)
    differ = [(name, files.file_sha256(here[name].source), digest) for name, digest in recorded.items()]
    differ = [d for d in differ if d[1] != d[2]]
    if differ:
        name, got, digest = differ[0]
        more = f" ({len(differ)} of its {len(recorded)} files differ)" if len(differ) > 1 else ""
        raise InputError(
            f"made for another input: {here[name].source} has sha256 {_short(got)}, the decisions "
            f"were made for {name} with sha256 {_short(digest)}{more}",
            source,
        )
    return [j.name for j in jobs]


def images_file(doc: dict, given: str | os.PathLike | None, decisions_path) -> str | None:
    """The ground truth of results lists the decisions were made with: ``given`` (apply's --images) or the
    recorded path; refused if its SHA-256 is not the recorded one."""
    gt = doc["input"].get("images")
    if gt is None:
        return None if given is None else str(given)
    path = str(given) if given is not None else gt["path"]
    if not Path(path).is_file():
        raise InputError(
            f"the ground truth {path} the decisions were made with is not there: give it with --images",
            str(decisions_path),
            "input.images",
        )
    got = files.file_sha256(path)
    if got != gt["sha256"]:
        raise InputError(
            f"made with another ground truth: {path} has sha256 {_short(got)}, the decisions were made "
            f"with sha256 {_short(gt['sha256'])}",
            str(decisions_path),
            "input.images",
        )
    return path
