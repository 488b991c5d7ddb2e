import numpy as np
import pytest

from jarfix.angles.skeleton import build_tree
from jarfix.tracks import COCO17, Layout

PAPER13 = Layout(("nose",) + COCO17[5:])
POSETRACK18 = Layout.from_category(
    {
        "keypoints": [
            "nose",
            "head_bottom",
            "head_top",
            "left_ear",
            "right_ear",
            "left_shoulder",
            "right_shoulder",
            "left_elbow",
            "right_elbow",
            "left_wrist",
            "right_wrist",
            "left_hip",
            "right_hip",
            "left_knee",
            "right_knee",
            "left_ankle",
            "right_ankle",
        ],
        "skeleton": [
            [16, 14],
            [14, 12],
            [17, 15],
            [15, 13],
            [12, 13],
            [6, 12],
            [7, 13],
            [6, 7],
            [6, 8],
            [7, 9],
            [8, 10],
            [9, 11],
            [2, 3],
            [1, 2],
            [1, 3],
            [2, 4],
            [3, 5],
            [4, 6],
            [5, 7],
        ],
    }
)
PENN13 = Layout.from_category(
    {
        "keypoints": [
            "head",
            "left_shoulder",
            "right_shoulder",
            "left_elbow",
            "right_elbow",
            "left_wrist",
            "right_wrist",
            "left_hip",
            "right_hip",
            "left_knee",
            "right_knee",
            "left_ankle",
            "right_ankle",
        ],
        "skeleton": [
            [1, 2],
            [1, 3],
            [2, 4],
            [4, 6],
            [3, 5],
            [5, 7],
            [2, 8],
            [3, 9],
            [8, 9],
            [8, 10],
            [10, 12],
            [9, 11],
            [11, 13],
            [2, 3],
        ],
    }
)


def limb_set(tree):
    return {(tree.names[p], tree.names[c]) for p, c in tree.limbs}


def check_is_tree(tree):
    """Every node but the root has exactly one limb, and parents come before their children."""
    assert tree.num_limbs == tree.num_nodes - 1
    placed = {tree.root}
    for p, c in tree.limbs:
        assert p in placed and c not in placed
        placed.add(c)
        assert tree.parent[c] == p
    assert placed == set(range(tree.num_nodes))
    assert tree.parent[tree.root] == -1


def test_paper_layout_has_12_limbs_rooted_at_the_nose():
    tree = build_tree(PAPER13)
    check_is_tree(tree)
    assert tree.root_name == "nose" and tree.num_limbs == 12
    expected = {("nose", "left_shoulder"), ("nose", "right_shoulder")}
    for s in ("left_", "right_"):
        expected |= {
            (s + "shoulder", s + "elbow"),
            (s + "elbow", s + "wrist"),
            (s + "shoulder", s + "hip"),
            (s + "hip", s + "knee"),
            (s + "knee", s + "ankle"),
        }
    assert limb_set(tree) == expected


def test_penn_action_head_is_the_paper_root():
    tree = build_tree(PENN13)
    check_is_tree(tree)
    assert tree.root_name == "head"
    assert limb_set(tree) == {(a.replace("nose", "head"), b) for a, b in limb_set(build_tree(PAPER13))}


def test_coco_eyes_and_ears_are_leaves_of_the_face():
    tree = build_tree(Layout(COCO17))
    check_is_tree(tree)
    assert {
        ("nose", "left_eye"),
        ("left_eye", "left_ear"),
        ("nose", "right_eye"),
        ("right_eye", "right_ear"),
    } <= limb_set(tree)
    assert tree.depth[tree.names.index("left_ankle")] == 4  # nose, shoulder, hip, knee, ankle


def test_posetrack18_shoulders_hang_from_the_neck_not_the_ears():
    tree = build_tree(POSETRACK18)
    check_is_tree(tree)
    assert tree.root_name == "nose"
    limbs = limb_set(tree)
    assert {("head_bottom", "left_shoulder"), ("head_bottom", "right_shoulder"), ("nose", "head_bottom")} <= limbs
    ears = [tree.names.index(n) for n in ("left_ear", "right_ear")]
    assert not np.isin(ears, tree.limbs[:, 0]).any()  # leaves


def test_missing_nose_falls_back_to_the_torso_centre():
    bonn_mask = np.ones((40, 17), dtype=bool)
    bonn_mask[:, [0, 3, 4]] = False  # Bonn files: no nose, no ears
    tree = build_tree(POSETRACK18, annotated=bonn_mask)
    check_is_tree(tree)
    assert tree.virtual and tree.root == 17 and tree.root_name == "torso"
    assert [tree.names[m] for m in tree.virtual_members] == ["left_shoulder", "right_shoulder", "left_hip", "right_hip"]
    assert {("torso", "left_shoulder"), ("torso", "left_hip"), ("torso", "head_bottom")} <= limb_set(tree)
    # A nose annotated in most frames is kept as the root.
    bonn_mask[:30, 0] = True
    assert build_tree(POSETRACK18, annotated=bonn_mask).root_name == "nose"


def test_explicit_roots():
    assert build_tree(PAPER13, root="left_hip").root_name == "left_hip"
    assert build_tree(PAPER13, root=3).root == 3
    mid = build_tree(Layout(COCO17), root="mid_shoulder")
    check_is_tree(mid)
    assert {("mid_shoulder", "nose"), ("mid_shoulder", "left_shoulder"), ("left_shoulder", "left_hip")} <= limb_set(mid)
    with pytest.raises(ValueError):
        build_tree(PAPER13, root="tail")
    with pytest.raises(ValueError):
        build_tree(Layout(("a", "b")), root="torso")


def test_unknown_names_follow_the_skeleton_breadth_first():
    names = tuple(f"p{i}" for i in range(8))
    edges = ((0, 1), (1, 2), (2, 3), (0, 4), (4, 5), (5, 6), (6, 3), (6, 7))  # a cycle 0-1-2-3-6-5-4-0
    tree = build_tree(Layout(names, edges), root=0)
    check_is_tree(tree)
    for p, c in tree.limbs:
        assert (p, c) in edges or (c, p) in edges
    assert tree.depth[3] == 3 and tree.depth[7] == 4


def test_unconnected_keypoints_hang_from_the_head_or_the_root():
    names = ("nose", *COCO17[5:], "left_mouth", "tail", "tail_tip")
    layout = Layout(names, ((14, 15),))  # tail -> tail_tip is a separate component
    tree = build_tree(layout)
    check_is_tree(tree)
    assert ("nose", "left_mouth") in limb_set(tree)
    assert ("nose", "tail") in limb_set(tree) and ("tail", "tail_tip") in limb_set(tree)


def test_helpers_are_consistent():
    tree = build_tree(POSETRACK18, root="torso")
    for l, (p, c) in enumerate(tree.limbs):
        assert tree.limb_of[c] == l
        pl = tree.parent_limb[l]
        assert (pl == -1) == (p == tree.root)
        if pl >= 0:
            assert tree.limbs[pl, 1] == p
        assert tree.depth[c] == tree.depth[p] + 1
    mask = np.ones((3, 17), dtype=bool)
    mask[1, 11] = False
    assert tree.node_mask(mask)[:, -1].tolist() == [True, False, True]
