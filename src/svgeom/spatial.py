"""A bounding-sphere hierarchy over the objects: the light-independent spatial index culling queries.

Culling asks, for every caster, which objects' bounding spheres its volume may meet (``cull.rough_reach``).
Asked pair by pair that is O(objects²) per light — at 2,000 objects, four million tests for a few
thousand hits. The tree answers the same question caster by caster, descending only into nodes whose
sphere the caster's wedge (a cone from a point light, a prism under a directional one) may meet: a node's
sphere holds every sphere below it, so a node the wedge misses holds no object it meets, and the leaves
apply exactly the pair test of the all-pairs form. Built once per scene (``prepared.prepare``).
"""

from dataclasses import dataclass

import numpy as np

#: Objects per leaf: small enough that a leaf's sphere is tight, large enough that the tree stays shallow.
LEAF_SIZE = 4
#: Node spheres are inflated by this fraction (plus the same fraction of the scene scale) so that rounding
#: never leaves a child's sphere poking out of its parent's: a pruned node truly holds no hit.
NODE_SLACK = 1e-9


def object_spheres(boxes: np.ndarray):
    """(centres (O, 3), radii (O,)) of the spheres around (O, 2, 3) boxes: the boxes' centres and half
    diagonals — the spheres every reach test uses."""
    return boxes.mean(axis=1), np.linalg.norm(boxes[:, 1] - boxes[:, 0], axis=1) / 2


@dataclass(frozen=True, eq=False)
class SphereTree:
    """Node n covers the objects ``order[start[n]:stop[n]]`` within the sphere (``centres[n]``,
    ``radii[n]``); its children are ``child[n]`` and ``child[n] + 1``, or it is a leaf (``child[n] = -1``).
    Node 0 is the root (absent for a scene without objects: no nodes)."""

    centres: np.ndarray  # (N, 3)
    radii: np.ndarray  # (N,)
    child: np.ndarray  # (N,) int64
    start: np.ndarray  # (N,) int64
    stop: np.ndarray  # (N,) int64
    order: np.ndarray  # (O,) int64 the objects, leaf by leaf


def sphere_tree(boxes: np.ndarray, leaf_size: int = LEAF_SIZE) -> SphereTree:
    """Split the objects at the median of their centres along the widest axis, node by node, down to
    leaves of at most ``leaf_size``; each node's sphere is centred on its objects' box and reaches past
    the farthest of their spheres."""
    centres, radii = object_spheres(boxes)
    count = len(boxes)
    slack = NODE_SLACK * (1.0 + float(np.abs(boxes).max(initial=0.0)))
    order = np.arange(count, dtype=np.int64)
    nodes = [[0, count, -1]] if count else []
    spheres = []
    n = 0
    while n < len(nodes):
        start, stop, _ = nodes[n]
        members = order[start:stop]
        low, high = boxes[members, 0].min(axis=0), boxes[members, 1].max(axis=0)
        middle = (low + high) / 2
        reach = np.linalg.norm(centres[members] - middle, axis=1) + radii[members]
        spheres.append((middle, float(reach.max()) * (1 + NODE_SLACK) + slack))
        if stop - start > leaf_size:
            axis = int(np.argmax(np.ptp(centres[members], axis=0)))
            half = (stop - start) // 2
            order[start:stop] = members[np.argpartition(centres[members, axis], half)]
            nodes[n][2] = len(nodes)
            nodes += [[start, start + half, -1], [start + half, stop, -1]]
        n += 1
    table = np.array(nodes, np.int64).reshape(-1, 3)
    return SphereTree(np.array([s[0] for s in spheres]).reshape(-1, 3), np.array([s[1] for s in spheres]),
                      table[:, 2].copy(), table[:, 0].copy(), table[:, 1].copy(), order)
