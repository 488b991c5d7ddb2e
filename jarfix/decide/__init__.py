"""What is wrong in a track and what to do about it: left/right swaps (swaps), wrong keypoints
(outliers), jitter (jitter), and the order of those decisions per track (fix)."""
