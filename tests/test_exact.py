"""Rational decisions for the pairs floating point cannot decide: ties found, near points decided right
(against an independent exact formula), and the invariant exact on points one ulp from the volume's
boundaries, where float comparisons alone do not hold."""

import numpy as np
import pytest

import svgeom
from conftest import TETRA_FACES, TETRA_VERTICES, soup
from svgeom.exact import rational, segment_crosses
from svgeom.reference import segment_crossings, volume_crossings, winding_numbers

TRIANGLE = np.array([[0.0, 0.0, 0.0], [1.0, 0.0, 0.0], [0.0, 1.0, 0.0]])
LIGHT = np.array([0.25, 0.25, 1.0, 1.0])
# The light cone's face over the edge y = 0 is the plane y = z / 4: at z = -1 its boundary is y = -0.25.
ON_BOUNDARY = np.array([0.3, -0.25, -1.0])


def crossed_by_cramer(point, light, corners) -> int:
    """An independent exact definition: solve p + t (L - p) = a + u (b - a) + v (c - a) by Cramer's rule
    (point light) and test 0 < t < 1, u > 0, v > 0, u + v < 1 (ties excluded by the callers)."""
    p, q = rational(point), rational(light[:3])
    a, b, c = (rational(x) for x in corners)
    columns = [[q[k] - p[k] for k in range(3)], [a[k] - b[k] for k in range(3)], [a[k] - c[k] for k in range(3)]]
    rhs = [a[k] - p[k] for k in range(3)]

    def det(m):  # columns
        return (m[0][0] * (m[1][1] * m[2][2] - m[1][2] * m[2][1]) - m[1][0] * (m[0][1] * m[2][2] - m[0][2] * m[2][1])
                + m[2][0] * (m[0][1] * m[1][2] - m[0][2] * m[1][1]))

    d = det(columns)
    if d == 0:
        return 0
    t, u, v = (det(columns[:i] + [rhs] + columns[i + 1:]) / d for i in range(3))
    return int(0 < t < 1 and u > 0 and v > 0 and u + v < 1)


def test_a_point_exactly_on_the_cone_boundary_is_a_tie():
    assert segment_crosses(ON_BOUNDARY, LIGHT, TRIANGLE) is None
    result = segment_crossings(ON_BOUNDARY[None], LIGHT, TRIANGLE, np.array([[0, 1, 2]]), exact=True)
    assert result.ties[0] and result.decided[0]


@pytest.mark.parametrize("ulps", [1, 3, 100])
def test_points_ulps_off_the_boundary_are_decided_exactly(ulps):
    inside = ON_BOUNDARY + [0, ulps * np.spacing(0.25), 0]
    outside = ON_BOUNDARY - [0, ulps * np.spacing(0.25), 0]
    points = np.array([inside, outside])
    result = segment_crossings(points, LIGHT, TRIANGLE, np.array([[0, 1, 2]]), exact=True)
    assert list(result.values) == [1, 0] and not result.ties.any() and result.decided.all()
    assert [crossed_by_cramer(p, LIGHT, TRIANGLE) for p in points] == [1, 0]


def test_exact_verdicts_agree_with_cramer_on_near_degenerate_pairs():
    rng = np.random.default_rng(5)
    for _ in range(300):
        corners = rng.normal(size=(3, 3))
        light = np.append(rng.normal(size=3) * 4, 1.0)
        # A point close to the cone over an edge: the edge's point pushed beyond the triangle, nudged by ulps.
        w = rng.uniform(0.05, 0.95)
        edge_point = corners[0] * w + corners[1] * (1 - w)
        point = edge_point + rng.uniform(0.5, 3) * (edge_point - light[:3])
        point = point + rng.integers(-4, 5, 3) * np.spacing(np.abs(point))
        verdict = segment_crosses(point, light, corners)
        if verdict is not None:
            assert verdict == crossed_by_cramer(point, light, corners)


def test_without_exact_nothing_is_flagged_and_clear_points_are_unchanged():
    rng = np.random.default_rng(2)
    points = rng.uniform(-2, 2, (200, 3))
    faces = np.array([[0, 1, 2]])
    plain = segment_crossings(points, LIGHT, TRIANGLE, faces)
    exact = segment_crossings(points, LIGHT, TRIANGLE, faces, exact=True)
    assert np.array_equal(plain, exact.values) and not exact.decided.any()


def boundary_points(volume, count: int, rng) -> np.ndarray:
    """Points a few ulps from the volume's side surfaces: on the extrusion of a silhouette edge's point."""
    edges = volume.side_edges[rng.integers(0, len(volume.side_edges), count)]
    w = rng.uniform(0.1, 0.9, (count, 1))
    on_edge = volume.vertices[edges[:, 0]] * w + volume.vertices[edges[:, 1]] * (1 - w)
    away = -volume.light.toward(on_edge)
    points = on_edge + rng.uniform(0.2, 2.0, (count, 1)) * away
    return points + rng.integers(-3, 4, (count, 3)) * np.spacing(np.abs(points))


@pytest.mark.parametrize("light", [(0.3, 0.2, 3.0, 1.0), (0.2, 0.3, 1.0, 0.0)], ids=["point", "directional"])
def test_the_invariant_holds_exactly_a_few_ulps_from_the_sides(light):
    result = svgeom.bake([soup(TETRA_VERTICES, TETRA_FACES)], [light], cull=False, clamp=False)
    volume = result.volumes[0]
    points = boundary_points(volume, 150, np.random.default_rng(11))
    winding = winding_numbers(points, volume, exact=True)
    expected = volume_crossings(points, volume, exact=True)
    assert winding.decided.sum() > 50 and expected.decided.sum() > 50  # the points really are on the edge
    defined = ~(winding.ties | expected.ties)
    assert defined.sum() > 100
    assert np.array_equal(winding.values[defined], expected.values[defined])
    # Floating point alone gets some of these points wrong (this seed: 10-12 of them): the check has teeth.
    assert (winding_numbers(points, volume) != volume_crossings(points, volume)).any()


def test_clamped_volume_decided_exactly_on_its_clamp_plane():
    """Points one ulp either side of a clamp plane: the exact count follows the plane, and the winding
    number of the clamped volume (its far cap on the plane, computed exactly) agrees."""
    caster = soup(TETRA_VERTICES * 0.5 + [0, 0, 1], TETRA_FACES)
    floor = soup([[-3, -3, 0], [3, -3, 0], [3, 3, 0], [-3, 3, 0]], [[0, 1, 2], [0, 2, 3]])
    result = svgeom.bake([caster, floor], [(0.1, 0.1, 4.0, 1.0)])
    volume = result.volumes[0]
    assert volume.clamp_planes is not None
    plane = volume.clamp_planes[np.flatnonzero(np.any(volume.clamp_planes[:, :3] != 0, axis=1))[0]]
    normal, offset = plane[:3], plane[3]
    rng = np.random.default_rng(4)
    base = rng.uniform(-0.05, 0.05, (80, 3)) + [0.15, 0.15, 0]
    base -= ((base @ normal - offset) / (normal @ normal))[:, None] * normal  # near the plane
    points = base + rng.integers(-2, 3, (80, 3)) * np.spacing(np.abs(base) + 1.0)
    winding = winding_numbers(points, volume, exact=True)
    expected = volume_crossings(points, volume, exact=True)
    defined = ~(winding.ties | expected.ties)
    assert defined.sum() > 40 and winding.decided.any()
    assert np.array_equal(winding.values[defined], expected.values[defined])
