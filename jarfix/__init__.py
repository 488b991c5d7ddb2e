"""jarfix: joint-angle-based refinement of keypoint annotations in video datasets."""
from jarfix.tracks import AnnotationSet, Layout, Track

__all__ = ["AnnotationSet", "Layout", "Track"]
__version__ = "0.1.0"
