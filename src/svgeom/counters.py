"""Per-light facing signs and the per-edge counter c_e.

Every triangle is oriented toward the light: one whose front faces away is used with reversed winding, so
that each triangle's own shadow volume counts +1 inside. The counter of an edge is then the signed sum, over
its incident triangles, of the direction in which each *oriented* triangle traverses it. Interior edges of
consistently facing regions cancel (c_e = 0); an open silhouette edge gives ±1, a closed one ±2, a fin any
integer.

Edge-on triangles (the light in their plane, to a relative 1e-12: the cosine between the triangle's normal
and the direction to the light) cast nothing. Any fixed rule — +1, -1 or
0 — keeps the volumes closed, because each triangle's own volume (light cap, three sides, dark cap) is a
closed surface whichever way it is wound, and the total is a sum of closed surfaces. An edge-on triangle's
volume is flat, so no rule changes any point's count; weight 0 is chosen because it emits nothing that has
no area (a flat dark cap would be a degenerate spherical triangle whose solid angle is ill-defined).
"""

import math
from collections.abc import Sequence

import numpy as np

from .edges import EdgeTable
from .lights import as_vector

EDGE_ON_COSINE = 1e-12


def facing(vertices: np.ndarray, faces: np.ndarray, light) -> np.ndarray:
    """Cosine between each triangle's normal and the direction to the light: > 0 where its front (CCW)
    side sees the light. Normalised so one relative threshold decides which triangles are edge-on."""
    light = as_vector(light)
    a, b, c = (vertices[faces[:, k]] for k in range(3))
    normal = np.cross(b - a, c - a)
    to_light = light[:3] - a * light[3]
    scale = np.linalg.norm(normal, axis=1) * np.linalg.norm(to_light, axis=1)
    # the dot product summed x, y, z in turn, as ``kernels.cast_weights`` sums it: einsum's order rounds
    # otherwise, and near the edge-on threshold one ulp decides whether a triangle casts
    dot = normal[:, 0] * to_light[:, 0] + normal[:, 1] * to_light[:, 1] + normal[:, 2] * to_light[:, 2]
    with np.errstate(divide="ignore", invalid="ignore"):
        return np.where(scale > 0, dot / scale, 0.0)


def facing_certainty(low: Sequence[float], high: Sequence[float], light) -> float:
    """The coefficient K of the plane shortcut of ``kernels.cast_weights`` for a scene inside the box
    ``low``-``high``: a triangle of normal n and first corner a whose n · L - w (n · a), however rounded,
    exceeds K |n|₁ faces the light with that sign in ``facing`` too, far from edge-on. Why: that rounding
    and ``facing``'s each err by less than 1e-15 |n|₁ (|L|∞ + |w| R), R the scene's largest coordinate
    (allowed for a hundred times over), and the edge-on threshold EDGE_ON_COSINE |n| |L - w a| is below
    EDGE_ON_COSINE |n|₁ times the box's farthest point from the light (allowed for twice over). The
    kernel also leaves to the reference's arithmetic every normal whose squares could under- or overflow."""
    x, y, z, w = (float(value) for value in as_vector(light))  # floats: a few microseconds a light, not 50
    farthest = math.hypot(*(max(abs(p - w * a), abs(p - w * b)) for p, a, b in zip((x, y, z), low, high)))
    if not 1e-140 < farthest < 1e150:
        # the reference's squared distances to the light could underflow or overflow (it then calls the
        # triangle edge-on), where the bound assumes neither: no shortcut (the kernel compares with inf)
        return math.inf
    largest = max(abs(value) for value in (*low, *high))
    return 2 * EDGE_ON_COSINE * farthest + 1e-13 * (max(abs(x), abs(y), abs(z)) + abs(w) * largest)


def facing_signs(facing_values: np.ndarray) -> np.ndarray:
    """+1 / -1 per triangle facing toward / away from the light, 0 for edge-on triangles."""
    signs = np.sign(facing_values).astype(np.int8)
    signs[np.abs(facing_values) <= EDGE_ON_COSINE] = 0
    return signs


def edge_counters(table: EdgeTable, weights: np.ndarray) -> np.ndarray:
    """c_e for every edge, given each triangle's signed weight (its orientation sign, or 0 if it casts none)."""
    halfedge_weight = table.halfedge_direction * np.repeat(weights.astype(np.int64), 3)
    summed = np.bincount(table.halfedge_edge, weights=halfedge_weight, minlength=len(table.edges))
    return np.rint(summed).astype(np.int64)
