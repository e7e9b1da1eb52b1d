"""The sphere tree and the queries that use it: each node's sphere holds its objects' spheres, the leaves
list every object once, and the compiled reach and occlusion filter asked through the tree keep every pair
the all-pairs definitions keep."""

import numpy as np
import pytest

from svgeom import compiled
from svgeom.cull import caster_wedges, object_geometry, rough_reach
from svgeom.spatial import object_spheres, sphere_tree


@pytest.fixture(autouse=True, scope="module")
def kernels_always():
    compiled.policy = "always"
    yield
    compiled.policy = "auto"


def random_boxes(rng, count, spread=20.0):
    low = rng.uniform(-spread, spread, (count, 3))
    size = rng.exponential(1.0, (count, 3)) * rng.choice([0.1, 1, 5], (count, 1))
    return np.stack([low, low + size], axis=1)


@pytest.mark.parametrize("count", [1, 3, 4, 5, 37, 300])
def test_every_node_sphere_holds_its_objects(count):
    boxes = random_boxes(np.random.default_rng(count), count)
    tree = sphere_tree(boxes)
    centres, radii = object_spheres(boxes)
    leaves = tree.child < 0
    assert sorted(np.concatenate([tree.order[a:b] for a, b in zip(tree.start[leaves], tree.stop[leaves])])) == \
        list(range(count))
    for n in range(len(tree.radii)):
        members = tree.order[tree.start[n]:tree.stop[n]]
        reach = np.linalg.norm(centres[members] - tree.centres[n], axis=1) + radii[members]
        assert np.all(reach <= tree.radii[n])
        if tree.child[n] >= 0:
            first, second = tree.child[n], tree.child[n] + 1
            assert tree.start[first] == tree.start[n] and tree.stop[second] == tree.stop[n]
            assert tree.stop[first] == tree.start[second]


def boxes_scene(rng, count):
    """A triangle soup of ``count`` small random boxes (12 triangles each), one object per box."""
    cube = np.array([[x, y, z] for x in (0, 1) for y in (0, 1) for z in (0, 1)], float)
    faces = np.array([[0, 1, 3], [0, 3, 2], [4, 6, 7], [4, 7, 5], [0, 4, 5], [0, 5, 1], [2, 3, 7], [2, 7, 6],
                      [0, 2, 6], [0, 6, 4], [1, 5, 7], [1, 7, 3]])
    boxes = random_boxes(rng, count, spread=10.0)
    vertices = (boxes[:, :1] + cube[None] * (boxes[:, 1:] - boxes[:, :1])).reshape(-1, 3)
    all_faces = (faces[None] + 8 * np.arange(count)[:, None, None]).reshape(-1, 3)
    return vertices, all_faces, np.repeat(np.arange(count), 12)


@pytest.mark.parametrize("seed", range(6))
def test_reach_through_the_tree_keeps_every_pair_of_the_all_pairs_form(seed):
    rng = np.random.default_rng(seed)
    vertices, faces, object_ids = boxes_scene(rng, 120)
    geometry = object_geometry(vertices, faces, object_ids, np.full(120, 3, np.uint8), indexed=True)
    lights = [np.array([*rng.uniform(-12, 12, 3), 1.0]), np.array([*rng.normal(size=3), 0.0])]
    for light in lights:
        measured = np.zeros(120, bool)
        wedges = caster_wedges(vertices, geometry, light, measured, reference=True)
        slow, _ = rough_reach(geometry, light, wedges, reference=True)
        fast, (hits, counts) = rough_reach(geometry, light, wedges)
        assert np.all(fast[slow]), "the tree dropped a pair the definition keeps"
        listed = np.flatnonzero(counts >= 0)
        assert len(listed) > 60  # most casters' few objects come listed, the rest are scanned
        for i in listed:
            assert sorted(hits[i, :counts[i]]) == list(np.flatnonzero(fast[i]))
        assert slow.sum() > 120 and (fast & ~slow).sum() <= 0.01 * slow.sum()  # and adds next to none


@pytest.mark.parametrize("seed", range(3))
def test_rough_reach_keeps_every_box_its_volume_meets(seed):
    """The sphere tests drop only boxes a caster's volume cannot meet: points of each volume — on rays
    from the light through random points of the caster's triangles, beyond them — lie only in boxes the
    rough reach keeps for that caster (compiled and reference), and many such points are inside boxes."""
    rng = np.random.default_rng(10 + seed)
    vertices, faces, object_ids = boxes_scene(rng, 60)
    geometry = object_geometry(vertices, faces, object_ids, np.full(60, 3, np.uint8), indexed=True)
    for light in (np.array([*rng.uniform(-12, 12, 3), 1.0]), np.array([*rng.normal(size=3), 0.0])):
        wedges = caster_wedges(vertices, geometry, light, np.zeros(60, bool), reference=True)
        triangles = rng.integers(len(faces), size=20000)
        weights = rng.dirichlet(np.ones(3), size=len(triangles))
        on_caster = np.einsum("tk,tkd->td", weights, vertices[faces[triangles]])
        ray = on_caster - light[:3] if light[3] else np.broadcast_to(-light[:3], on_caster.shape)
        points = on_caster + rng.uniform(0, 40, (len(triangles), 1)) * ray / np.linalg.norm(ray, axis=1)[:, None]
        low, high = geometry.boxes[None, :, 0], geometry.boxes[None, :, 1]
        inside = np.all((low <= points[:, None]) & (points[:, None] <= high), axis=2)  # (points, boxes)
        hits, boxes = np.nonzero(inside)
        casters = object_ids[triangles[hits]]
        keep = wedges.usable[casters] & (casters != boxes)
        assert keep.sum() > 200
        for reference in (True, False):
            rough, _ = rough_reach(geometry, light, wedges, reference=reference)
            assert rough[casters[keep], boxes[keep]].all()


def test_the_prism_test_keeps_and_drops_spheres_at_its_margin():
    """Spheres a hair (1e-4) either side of where a directional light's prism stops keeping them — past
    each of its four sides by the radius plus the margin, and wholly before its start — are kept and
    dropped exactly so, by the kernel's test and by its reference."""
    from svgeom.cull import prism_may_meet_reference
    from svgeom.kernels import _prism_may_meet

    rng = np.random.default_rng(7)
    away = rng.normal(size=3)
    away /= np.linalg.norm(away)
    e1 = np.cross(away, [1.0, 0.0, 0.0])
    e1 /= np.linalg.norm(e1)
    e2 = np.cross(away, e1)
    centre, low, high, start, margin, hair = rng.normal(size=3), -1.5, 2.0, -0.5, 1e-3, 1e-4
    planes = np.array([[[*e1, high + e1 @ centre], [*-e1, -low - e1 @ centre], [*e2, high + e2 @ centre],
                        [*-e2, -low - e2 @ centre]]])
    nearest = np.array([centre @ away + start])
    centres, radii, expected = [], [], []
    for side in planes[0]:
        g, h = side[:3], side[3]
        on_side = centre + (h - g @ centre) * g  # on the side, between the other two's
        for step, kept in ((-hair, True), (hair, False)):
            radius = rng.uniform(0.1, 1.0)
            centres.append(on_side + (radius + margin + step) * g)
            radii.append(radius)
            expected.append(kept)
    for step, kept in ((hair, True), (-hair, False)):  # the sphere's far side a hair past / short of the start
        radius = rng.uniform(0.1, 1.0)
        centres.append(centre + (start - radius + step) * away)
        radii.append(radius)
        expected.append(kept)
    centres, radii = np.array(centres), np.array(radii)
    compiled_kept = [_prism_may_meet(0, centres, radii, j, planes, away, nearest, margin) for j in range(len(radii))]
    assert compiled_kept == expected
    assert list(prism_may_meet_reference(planes, away, nearest, centres, radii, margin)[0]) == expected


def caster_lists(rough, rng):
    """``tree_reach``'s lists of a reach matrix: each row's True columns (shuffled: the tree's order is its
    own), or -1 for a row of more than ``kernels._HITS``."""
    from svgeom.kernels import _HITS

    hits, counts = np.zeros((len(rough), _HITS), np.int32), np.zeros(len(rough), np.int64)
    for i, row in enumerate(rough):
        columns = rng.permutation(np.flatnonzero(row))
        counts[i] = len(columns) if len(columns) <= _HITS else -1
        hits[i, :max(counts[i], 0)] = columns[:max(counts[i], 0)]
    return hits, counts


@pytest.mark.parametrize("density", [0.03, 0.7], ids=["listed", "through the tree"])
def test_occlusion_filter_matches_the_all_pairs_loop(density):
    """``kernels.occlusion_testable`` reads which casters may reach a box from the casters' lists
    (``tree_reach``'s), or, where many casters have none (a dense reach), asks the tree which boxes a
    corner's segment meets; the plain loop over every caster, written here, must find the same candidates
    testable, and give the keys of the order they are tested in."""
    from svgeom.columns import sum3
    from svgeom.kernels import _segment_meets_box, occlusion_testable

    rng = np.random.default_rng(7)
    vertices, faces, object_ids = boxes_scene(rng, 150)
    geometry = object_geometry(vertices, faces, object_ids, np.full(150, 3, np.uint8), indexed=True)
    boxes, tree = geometry.boxes, geometry.tree
    for light in (np.array([0.5, 0.2, 14.0, 1.0]), np.array([0.1, 0.3, 1.0, 0.0])):
        alive = rng.random(150) < 0.8
        rough = rng.random((150, 150)) < density
        rough[np.arange(150), np.arange(150)] = True  # a caster's volume may meet its own box
        fast, keys = occlusion_testable(boxes, light, alive, rough, *caster_lists(rough, rng), tree.centres,
                                        tree.radii, tree.child, tree.start, tree.stop, tree.order)
        offsets = geometry.spheres[0] - light[:3] * light[3]  # the exact tests' order: farthest centre first
        assert np.array_equal(keys, np.where(fast, -np.sqrt(sum3(offsets * offsets)), 0.0))
        slow = np.zeros(150, bool)
        for o in np.flatnonzero(alive):
            corners = [np.array([boxes[o, i, 0], boxes[o, j, 1], boxes[o, k, 2]]) for i in (0, 1) for j in (0, 1)
                       for k in (0, 1)]
            slow[o] = all(any(j != o and alive[j] and rough[j, o] and _segment_meets_box(c, light, boxes, j)
                              for j in range(150)) for c in corners)
        assert np.array_equal(fast, slow) and 0 < slow.sum()
