"""jarfix: joint-angle-based refinement of keypoint annotations in video datasets."""
__all__ = ["AnnotationSet", "Layout", "Track"]
__version__ = "0.1.0"


def __getattr__(name: str):
    # imported on first use, so that importing the command (jarfix.cli) loads numpy only after it
    # has set the BLAS thread count
    if name in __all__:
        from jarfix import tracks

        return getattr(tracks, name)
    raise AttributeError(f"module 'jarfix' has no attribute {name!r}")


def __dir__() -> list[str]:
    return sorted([*globals(), *__all__])
