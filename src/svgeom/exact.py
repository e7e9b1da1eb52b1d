"""Exact decisions, in rational arithmetic, for the few (point, triangle) pairs floating point cannot decide.

Every float is a rational number, so the ground-truth tests of ``reference`` — which side of a plane a
point lies on — can be evaluated without rounding on Python ``Fraction``s. That costs tens of microseconds
per test, so the float code decides every pair whose plane values clear a margin and sends only the pairs
inside it here. Each is decided as crossed (1), not crossed (0), or a *tie* (``None``): the point lies
exactly on a boundary, where crossing is not defined (a measure-zero set; the checks resample such points).

The geometry decided is the ideal one the bake describes: the stored floats (scene vertices, light, clamp
and near planes) taken as exact; extrusion directions and the points where extrusion rays meet clamp or
near planes computed without rounding.
"""

from fractions import Fraction

import numpy as np


def rational(values) -> list[Fraction]:
    """Floats as exact fractions (``Fraction(float)`` is exact)."""
    return [Fraction(float(v)) for v in values]


def _sub(u, v):
    return [x - y for x, y in zip(u, v)]


def _dot(u, v):
    return sum(x * y for x, y in zip(u, v))


def _cross(u, v):
    return [u[1] * v[2] - u[2] * v[1], u[2] * v[0] - u[0] * v[2], u[0] * v[1] - u[1] * v[0]]


def _sign(x) -> int:
    return (x > 0) - (x < 0)


def _all_positive(values) -> int | None:
    """1 if every value is > 0, 0 if one is < 0, ``None`` (a tie) otherwise."""
    if any(v < 0 for v in values):
        return 0
    return None if any(v == 0 for v in values) else 1


def segment_crosses(point, light, corners, keep=()) -> int | None:
    """Whether the segment from ``point`` to the (homogeneous) light — the ray toward a directional one —
    crosses the triangle ``corners`` (3, 3): the four tests of ``reference.segment_crossings`` (beyond the
    triangle's plane, inside its light cone), plus the half-spaces ``keep`` ((g, h) rows, g · x <= h; g = 0:
    none) the point must lie in. A triangle whose plane holds the light is never crossed."""
    p, light = rational(point), rational(light)
    a, b, c = (rational(corner) for corner in corners)
    normal = _cross(_sub(b, a), _sub(c, a))
    light_side = _sign(_dot(normal, light[:3]) - _dot(normal, a) * light[3])
    if light_side == 0:
        return 0
    values = [-light_side * (_dot(normal, p) - _dot(normal, a))]
    for u, v, opposite in ((a, b, c), (b, c, a), (c, a, b)):
        toward = light[:3] if light[3] == 0 else _sub(light[:3], u)
        plane = _cross(_sub(v, u), toward)
        orientation = _sign(_dot(plane, _sub(opposite, u)))
        if orientation == 0:
            return 0  # the triangle is seen edge-on from the light: its cone is empty
        values.append(orientation * _dot(plane, _sub(p, u)))
    for row in keep:
        g, h = rational(row[:3]), Fraction(float(row[3]))
        if any(g):
            values.append(h - _dot(g, p))
    return _all_positive(values)


def _minor(rows, skip: int):
    """The 3×3 determinant of three homogeneous rows without column ``skip``."""
    (a, b, c) = ([r[j] for j in range(4) if j != skip] for r in rows)
    return _dot(a, _cross(b, c))


def plane_through(a, b, c) -> list[Fraction]:
    """The plane vector v with v · x = -det[a; b; c; x] (``reference.plane_of``, exactly)."""
    return [(-1) ** (4 + j) * _minor((a, b, c), j) for j in range(4)]


def segment_enters(q, p, corners, multiplicity: int) -> int | None:
    """The signed contribution of one volume triangle (homogeneous exact ``corners``, 3 × 4) to the
    winding number of ``p`` counted from the reference point ``q`` (both (3,) floats): ± ``multiplicity``
    where the segment q → p crosses it, 0 where not, ``None`` for a tie (``reference.winding_numbers``'s
    four tests, exactly)."""
    qh, ph = rational(q) + [Fraction(1)], rational(p) + [Fraction(1)]
    a, b, c = corners
    triangle = plane_through(a, b, c)
    side_of_q = _sign(_dot(triangle, qh))
    if side_of_q == 0:
        return 0
    values = [-side_of_q * _dot(triangle, ph)]
    for u, v, opposite in ((a, b, c), (b, c, a), (c, a, b)):
        plane = plane_through(qh, u, v)
        orientation = _sign(_dot(plane, opposite))
        if orientation == 0:
            return 0
        values.append(orientation * _dot(plane, ph))
    verdict = _all_positive(values)
    return None if verdict is None else verdict * side_of_q * int(multiplicity)


def extended_vertex(volume, index: int) -> list[Fraction]:
    """Vertex ``index`` of ``volumes.extended_vertices`` in exact homogeneous coordinates: a near copy
    (the scene vertex, or where its extrusion ray meets its near plane) for index < N, else a far copy
    (the extrusion direction at w = 0, or where the ray meets its clamp plane)."""
    count = len(volume.vertices)
    vertex, light = rational(volume.vertices[index % count]), rational(volume.light.homogeneous)
    direction = [x * light[3] - offset for x, offset in zip(vertex, light[:3])]
    planes = volume.vertex_near if index < count else volume.vertex_clamp
    if planes is not None and np.any(planes[index % count, :3] != 0):
        normal, offset = rational(planes[index % count, :3]), Fraction(float(planes[index % count, 3]))
        origin = light[:3] if light[3] != 0 else vertex
        t = (offset - _dot(normal, origin)) / _dot(normal, direction)
        return [o + t * d for o, d in zip(origin, direction)] + [Fraction(1)]
    if index < count:
        return vertex + [Fraction(1)]
    return direction + [Fraction(0)]
