"""jarfix: joint-angle-based refinement of keypoint annotations in video datasets.

The Python API (:mod:`jarfix.api`): :func:`read`, :func:`fix` (or :func:`fix_all` for several documents),
:func:`write`, and :func:`refine_arrays` for keypoints held in numpy arrays.
"""

__version__ = "0.1.0"  # the one place the version is written (pyproject.toml and the command read it)

_TRACKS = ("AnnotationSet", "Layout", "Track")
_API = (
    "FORMATS",
    "LAYOUTS",
    "Change",
    "Fixed",
    "Refined",
    "detect_format",
    "fix",
    "fix_all",
    "read",
    "refine_arrays",
    "write",
)
__all__ = [*_TRACKS, *_API]


def __getattr__(name: str):
    # imported on first use, so that importing the command (jarfix.cli) loads numpy only after it
    # has set the BLAS thread count
    if name in _TRACKS:
        from jarfix import tracks

        return getattr(tracks, name)
    if name in _API:
        from jarfix import api

        return getattr(api, name)
    raise AttributeError(f"module 'jarfix' has no attribute {name!r}")


def __dir__() -> list[str]:
    return sorted([*globals(), *__all__])
