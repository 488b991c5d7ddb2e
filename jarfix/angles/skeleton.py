"""The kinematic tree: which keypoint hangs from which, rooted at the base point.

The joint-angle model (paper Section III-A) describes a pose by a base point, one angle and one
length per limb. A limb is a (parent, child) pair of the tree; limbs are listed in topological
order from the root, so a parent's position is always known before its children's.

Known keypoint names (COCO 17, the paper's 13, Penn Action's 13, PoseTrack18's 17 slots) get an
anatomical tree whatever the file's skeleton says (PoseTrack18's skeleton reaches the shoulders
only through the ears, which are never annotated). Unknown names use the layout's skeleton edges.
The root may be a keypoint or a virtual point, the mean of some keypoints (``"torso"``: both
shoulders and hips; ``"mid_shoulder"``), stored as an extra node after the K keypoints.
"""

from __future__ import annotations

from collections import deque
from collections.abc import Sequence
from dataclasses import dataclass
from functools import cached_property, lru_cache

import numpy as np

from jarfix.tracks import Layout

# The paper's base point and its aliases: Penn Action calls it "head".
PAPER_ROOTS = ("nose", "head")
# Virtual roots: the members whose mean they are.
VIRTUAL_ROOTS = {
    "torso": ("left_shoulder", "right_shoulder", "left_hip", "right_hip"),
    "mid_shoulder": ("left_shoulder", "right_shoulder"),
    "mid_hip": ("left_hip", "right_hip"),
}
# Used when the paper's root is not annotated (Bonn PoseTrack has no nose); chosen by measurement on
# real data, see docs/pipeline.md.
FALLBACK_ROOT = "torso"
# The keypoint the head hangs from / the shoulders hang from when it exists: the first one present.
HEAD_HUBS = ("head_bottom", "neck", "upper_neck", "nose", "head")
NECKS = ("head_bottom", "neck", "upper_neck")


def _anatomical_edges(names: Sequence[str]) -> list[tuple[str, str]]:
    """Undirected tree edges between the known keypoint names present in ``names``."""
    have = set(names)
    hub = next((h for h in HEAD_HUBS if h in have), None)
    face = next((h for h in ("nose", "head") if h in have), hub)
    edges = []
    if hub in NECKS:
        edges += [("nose", hub), ("head", hub), ("head_top", hub)]
    else:
        edges += [(face, "head_top")]
    for side in ("left", "right"):
        s = side + "_"
        edges += [(face, s + "eye"), (s + "eye" if s + "eye" in have else face, s + "ear")]
        if hub:
            edges.append((hub, s + "shoulder"))
        edges += [
            (s + "shoulder", s + "elbow"),
            (s + "elbow", s + "wrist"),
            (s + "shoulder", s + "hip"),
            (s + "hip", s + "knee"),
            (s + "knee", s + "ankle"),
        ]
    return [(a, b) for a, b in edges if a in have and b in have]


KNOWN_NAMES = frozenset(
    (
        *HEAD_HUBS,
        "head_top",
        "left_eye",
        "right_eye",
        "left_ear",
        "right_ear",
        *(f"{s}_{p}" for s in ("left", "right") for p in ("shoulder", "elbow", "wrist", "hip", "knee", "ankle")),
    )
)


@dataclass(frozen=True, eq=False)
class KinematicTree:
    """A rooted tree over ``num_keypoints`` keypoints, plus one virtual root node if ``virtual``.

    ``parent[n]`` is the parent node of node n (-1 for the root); ``limbs`` is L x 2 (parent, child)
    in topological order from the root. Node indices below ``num_keypoints`` are keypoints; a
    virtual root has index ``num_keypoints`` and is the mean of the keypoints ``virtual_members``.
    """

    names: tuple[str, ...]  # one per node, the virtual root last
    num_keypoints: int
    root: int
    parent: np.ndarray
    limbs: np.ndarray
    virtual_members: tuple[int, ...] = ()

    def __post_init__(self):
        self.parent.setflags(write=False)
        self.limbs.setflags(write=False)

    @property
    def virtual(self) -> bool:
        return bool(self.virtual_members)

    @property
    def num_nodes(self) -> int:
        return len(self.parent)

    @property
    def num_limbs(self) -> int:
        return len(self.limbs)

    @property
    def root_name(self) -> str:
        return self.names[self.root]

    @cached_property
    def limb_names(self) -> tuple[str, ...]:
        return tuple(f"{self.names[p]}->{self.names[c]}" for p, c in self.limbs)

    @cached_property
    def limb_of(self) -> np.ndarray:
        """For each node, the index of the limb that ends at it (-1 for the root)."""
        out = np.full(self.num_nodes, -1)
        out[self.limbs[:, 1]] = np.arange(self.num_limbs)
        return out

    @cached_property
    def parent_limb(self) -> np.ndarray:
        """For each limb, the index of the limb that ends at its parent (-1 if it starts at the root)."""
        return self.limb_of[self.limbs[:, 0]]

    @cached_property
    def depth(self) -> np.ndarray:
        """Number of limbs between each node and the root."""
        depth = np.zeros(self.num_nodes, dtype=int)
        for p, c in self.limbs:
            depth[c] = depth[p] + 1
        return depth

    @cached_property
    def limb_levels(self) -> tuple[np.ndarray, ...]:
        """The limbs grouped by the depth of their child, from the root down (each level's parents
        and anchors lie in the levels before it)."""
        child_depth = self.depth[self.limbs[:, 1]]
        return tuple(np.flatnonzero(child_depth == d) for d in range(1, int(child_depth.max(initial=0)) + 1))

    def node_mask(self, mask: np.ndarray) -> np.ndarray:
        """(..., K) keypoint mask -> (..., N) node mask: a virtual root exists where all its members do."""
        if not self.virtual:
            return mask
        return np.concatenate([mask, mask[..., list(self.virtual_members)].all(-1, keepdims=True)], axis=-1)

    def nodes(self, xy: np.ndarray, mask: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """(..., K, 2) keypoints and (..., K) mask -> the same for all N nodes, virtual root appended."""
        node_mask = self.node_mask(mask)
        if not self.virtual:
            return xy, node_mask
        v_xy = np.where(node_mask[..., -1:], xy[..., list(self.virtual_members), :].mean(-2), np.nan)
        return np.concatenate([xy, v_xy[..., None, :]], axis=-2), node_mask


def _root_index(layout: Layout, root: str | int | None, annotated: np.ndarray | None, min_fraction: float) -> str | int:
    """Resolve the root: a keypoint index or the name of a virtual root."""
    names = layout.names
    if isinstance(root, (int, np.integer)):
        if not 0 <= root < len(names):
            raise ValueError(f"root index {root} out of range for {len(names)} keypoints")
        return int(root)
    if root is not None:
        if root in VIRTUAL_ROOTS:
            missing = [m for m in VIRTUAL_ROOTS[root] if m not in names]
            if missing:
                raise ValueError(f"virtual root {root!r} needs keypoints {missing}")
            return root
        if root not in names:
            raise ValueError(f"no keypoint named {root!r}")
        return names.index(root)

    fraction = np.ones(len(names)) if annotated is None else _annotated_fraction(annotated, len(names))
    for name in PAPER_ROOTS:
        i = layout.index(name)
        if i is not None and fraction[i] >= min_fraction:
            return i
    if all(m in names for m in VIRTUAL_ROOTS[FALLBACK_ROOT]):
        return FALLBACK_ROOT
    # Unknown layout: the most often annotated keypoint with the most skeleton edges.
    degree = np.zeros(len(names))
    for a, b in layout.skeleton:
        degree[a] += 1
        degree[b] += 1
    return int(np.lexsort((-degree, -fraction))[0])


def _annotated_fraction(annotated: np.ndarray, k: int) -> np.ndarray:
    a = np.asarray(annotated, dtype=float)
    if a.shape[-1] != k:
        raise ValueError(f"annotated has {a.shape[-1]} keypoints, layout has {k}")
    return a.reshape(-1, k).mean(0)


def build_tree(
    layout: Layout, root: str | int | None = None, annotated: np.ndarray | None = None, min_fraction: float = 0.5
) -> KinematicTree:
    """The kinematic tree of ``layout`` rooted at ``root``.

    ``root``: a keypoint name or index, a virtual root name (``"torso"``, ``"mid_shoulder"``,
    ``"mid_hip"``), or None: the paper's nose ("head" in Penn Action) if it is annotated in at least
    ``min_fraction`` of the frames of ``annotated`` (a (..., K) mask or per-keypoint fractions;
    None means "assume annotated"), else the virtual torso centre.
    Keypoints the edges do not reach hang from the head (eyes, ears, head-like names) or the root.
    """
    return _tree(layout, _root_index(layout, root, annotated, min_fraction))


@lru_cache(maxsize=64)
def _tree(layout: Layout, resolved: str | int) -> KinematicTree:
    """The tree of ``layout`` from the resolved root, built once per layout and root (trees are immutable)."""
    names = tuple(layout.names)
    k = len(names)
    node_names = list(names)
    members: tuple[int, ...] = ()
    if isinstance(resolved, str):  # virtual root
        members = tuple(names.index(m) for m in VIRTUAL_ROOTS[resolved])
        node_names.append(resolved)
        root_node = k
    else:
        root_node = resolved
    n = len(node_names)

    # Adjacency in priority order: a virtual root first links to its members and to the head hub.
    adjacency: list[list[int]] = [[] for _ in range(n)]

    def link(a: int, b: int) -> None:
        if b not in adjacency[a]:
            adjacency[a].append(b)
            adjacency[b].append(a)

    if members:
        for m in members:
            link(root_node, m)
        hub = next((names.index(h) for h in HEAD_HUBS if h in names), None)
        if hub is not None and resolved != "mid_hip":
            link(root_node, hub)
    for a, b in _anatomical_edges(names):
        link(names.index(a), names.index(b))
    for a, b in layout.skeleton:  # only edges that reach names the anatomical rules do not know
        if names[a] not in KNOWN_NAMES or names[b] not in KNOWN_NAMES:
            link(a, b)

    parent = np.full(n, -2)  # -2: not reached yet
    order: list[tuple[int, int]] = []

    def grow(start: int) -> None:  # breadth first, so each node hangs from its nearest link
        queue = deque([start])
        while queue:
            a = queue.popleft()
            for b in adjacency[a]:
                if parent[b] == -2:
                    parent[b] = a
                    order.append((a, b))
                    queue.append(b)

    parent[root_node] = -1
    grow(root_node)
    # Keypoints no edge reaches: a head part hangs from the head, anything else from the root;
    # what is linked to it (a separate component of the skeleton) keeps its own structure.
    head = next(
        (
            names.index(h)
            for h in ("nose", "head", "head_bottom", "head_top")
            if h in names and parent[names.index(h)] != -2
        ),
        root_node,
    )
    for i in range(k):
        if parent[i] == -2:
            is_head_part = any(w in names[i] for w in ("eye", "ear", "head", "nose", "mouth"))
            parent[i] = head if is_head_part else root_node
            order.append((int(parent[i]), i))
            grow(i)

    return KinematicTree(
        names=tuple(node_names),
        num_keypoints=k,
        root=root_node,
        parent=parent,
        limbs=np.array(order, dtype=int).reshape(-1, 2),
        virtual_members=members,
    )
