import numpy as np
import pytest

from jarfix.research.benchmark import mocap
from jarfix.tracks import COCO17

TINY = """HIERARCHY
ROOT Hips
{
  OFFSET 0 0 0
  CHANNELS 6 Xposition Yposition Zposition Zrotation Yrotation Xrotation
  JOINT Chest
  {
    OFFSET 0 10 0
    CHANNELS 3 Zrotation Yrotation Xrotation
    End Site
    {
      OFFSET 0 5 0
    }
  }
  JOINT Leg
  {
    OFFSET 3 0 0
    CHANNELS 3 Zrotation Xrotation Yrotation
    End Site
    {
      OFFSET 0 -8 0
    }
  }
}
MOTION
Frames: 4
Frame Time: 0.0166667
0 0 0 0 0 0  0 0 0  0 0 0
1 2 3 90 0 0  0 0 0  0 0 0
0 0 0 0 0 0  90 0 0  0 90 0
0 0 0 0 0 0  0 0 0  90 90 0
"""


def test_parse_tiny_bvh():
    b = mocap.parse_bvh(TINY)
    assert b.names == ["Hips", "Chest", "Chest_End", "Leg", "Leg_End"]
    np.testing.assert_array_equal(b.parents, [-1, 0, 1, 0, 3])
    assert b.motion.shape == (4, 12)
    assert b.frame_time == pytest.approx(1 / 60, rel=1e-4)
    assert b.channels[3] == ["Zrotation", "Xrotation", "Yrotation"]


def test_forward_kinematics_on_tiny_bvh():
    p = mocap.forward_kinematics(mocap.parse_bvh(TINY))
    expected = {
        0: [[0, 0, 0], [0, 10, 0], [0, 15, 0], [3, 0, 0], [3, -8, 0]],
        # root moved to (1, 2, 3) and turned 90 degrees about z: x -> y, y -> -x
        1: [[1, 2, 3], [-9, 2, 3], [-14, 2, 3], [1, 5, 3], [9, 5, 3]],
        # chest turned about z (moves only its end), leg turned 90 degrees about x: y -> z
        2: [[0, 0, 0], [0, 10, 0], [-5, 10, 0], [3, 0, 0], [3, 0, -8]],
        # leg channels "Zrotation Xrotation" = Rz @ Rx: x first, then z (leaves z alone)
        3: [[0, 0, 0], [0, 10, 0], [0, 15, 0], [3, 0, 0], [3, 0, -8]],
    }
    for f, pos in expected.items():
        np.testing.assert_allclose(p[f], pos, atol=1e-9)


def test_parse_rejects_truncated_motion():
    with pytest.raises(ValueError):
        mocap.parse_bvh(TINY.rsplit("\n", 2)[0])


def standing_figure(frames=50):
    """A crude 1.6 m person (y up, facing +z) walking along x."""
    pts = np.array(
        [
            [0, 1.55, 0.1],
            [0.03, 1.6, 0.08],
            [-0.03, 1.6, 0.08],
            [0.08, 1.58, 0],
            [-0.08, 1.58, 0],
            [0.2, 1.4, 0],
            [-0.2, 1.4, 0],
            [0.25, 1.1, 0],
            [-0.25, 1.1, 0],
            [0.27, 0.85, 0],
            [-0.27, 0.85, 0],
            [0.1, 0.9, 0],
            [-0.1, 0.9, 0],
            [0.1, 0.5, 0],
            [-0.1, 0.5, 0],
            [0.1, 0.08, 0],
            [-0.1, 0.08, 0],
        ]
    )
    walk = np.linspace(0, 1.0, frames)[:, None, None] * np.array([1.0, 0, 0])
    return pts[None] + walk


def test_camera_is_a_rotation_and_aims_at_the_subject():
    world = standing_figure()
    for seed in range(10):
        cam = mocap.random_camera(world, np.random.default_rng(seed))
        np.testing.assert_allclose(cam.R @ cam.R.T, np.eye(3), atol=1e-12)
        assert np.linalg.det(cam.R) == pytest.approx(1.0)
        centre, _ = mocap.project(world.reshape(-1, 3).mean(axis=0), cam)
        np.testing.assert_allclose(centre, [960, 540], atol=1e-6)
        xy, depth = mocap.project(world, cam)
        assert (depth > 0).all()
        assert (xy >= 0).all() and (xy[..., 0] <= 1920).all() and (xy[..., 1] <= 1080).all()
        height = np.median(np.ptp(xy[..., 1], axis=1))
        assert 150 < height < 650
        # image y grows downwards: the head is above the feet
        assert (xy[:, 1, 1] < xy[:, 15, 1]).all()


def test_detector_noise_is_seeded_and_scaled_per_joint():
    world = standing_figure(400)
    cam = mocap.random_camera(world, np.random.default_rng(0))
    xy, _ = mocap.project(world, cam)
    kp = np.concatenate([xy, np.full((400, 17, 1), 2.0)], axis=-1)
    clean = [mocap.Track("v", 1, np.arange(400), kp, np.full(400, -1), mocap.COCO_LAYOUT)]
    a, ra = mocap.detector_noise(clean, seed=3)
    b, _ = mocap.detector_noise(clean, seed=3)
    np.testing.assert_array_equal(a[0].keypoints, b[0].keypoints)
    assert ra[0].corrupted.any()
    err = np.linalg.norm(a[0].xy - xy, axis=-1)
    good = ~ra[0].corrupted
    eye, hip = COCO17.index("left_eye"), COCO17.index("left_hip")
    ratio = np.median(err[good[:, hip], hip]) / np.median(err[good[:, eye], eye])
    assert ratio == pytest.approx(0.107 / 0.025, rel=0.25)


@pytest.mark.skipif(not (mocap.DATA / "002_01.bvh").exists(), reason="shared mocap data absent")
def test_real_cmu_walk():
    path = mocap.DATA / "002_01.bvh"
    world = mocap.clip_keypoints(path)
    assert world.shape == (170, 17, 3)  # 171 frames less the first
    np.testing.assert_allclose(mocap.up_axis(world), [0, 1, 0])
    assert not mocap.glitches(world).any()
    speed = np.linalg.norm(np.diff(world, axis=0), axis=-1).max() * mocap.FPS / 100  # m/s
    assert speed < 8
    # the face looks where the body does: nose ahead of the ears, left is the person's left
    hips = world[:, 11] - world[:, 12]
    body_forward = np.cross(hips, [0, 1, 0])
    face = world[:, 0] - (world[:, 3] + world[:, 4]) / 2
    assert (np.sum(face * body_forward, axis=1) > 0).mean() > 0.95
    [track] = mocap.mocap_tracks([path], seed=1)
    assert track.layout.names == COCO17 and len(track) == 170 and track.mask.all()
    size = np.median(track.person_size())
    assert 150 < size < 700
