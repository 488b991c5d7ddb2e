import numpy as np

from jarfix import pipeline
from jarfix.adapters import posetrack
from jarfix.refine.batching import padded_length


def test_padded_length_depends_on_the_sequence_alone():
    lengths = np.array([1, 7, 8, 9, 57, 100, 101, 150, 1000])
    padded = padded_length(lengths, 100)
    assert (padded >= lengths).all() and (padded <= lengths * 1.125).all()
    assert padded[lengths <= 100].max() <= 100  # a sequence that fits a window stays within it
    assert padded.tolist() == [padded_length(np.array([n]), 100)[0] for n in lengths]


def test_another_refiner_plugs_in_through_the_settings(example_file):
    class Echo:  # a refiner that changes no observed angle
        window = 32

        def __init__(self):
            self.shapes = []

        def __call__(self, angles, observed):
            self.shapes.append(angles.shape)
            return np.where(observed, angles, np.nan)

    echo = Echo()
    shipped, echoed = posetrack.read(example_file), posetrack.read(example_file)
    pipeline.refine_tracks(shipped.tracks, pipeline.Settings(mode="smooth"))
    results = pipeline.refine_tracks(echoed.tracks, pipeline.Settings(mode="smooth", refiner=echo))
    assert echo.shapes and all(str(r.status) == "refined" for r in results)
    # smooth mode rebuilds every keypoint from the refined angles: the echo's rebuild differs
    assert all(np.abs(a.xy - b.xy).max() > 1.0 for a, b in zip(shipped.tracks, echoed.tracks))
