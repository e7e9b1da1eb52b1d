"""Every compiled kernel against the plain-numpy reference it replaces, on every shipped mesh and on
hypothesis soups: identical volumes (sides, multiplicities, bitsets, reach), clamp planes equal to rounding,
the same edge table, weld, components and certificate verdicts."""

from dataclasses import replace

import numpy as np
import pytest
import trimesh
from hypothesis import HealthCheck, assume, given, settings
from hypothesis import strategies as st

from conftest import SHIPPED_MESHES, soup
from svgeom import compiled
from svgeom.bake import bake_light
from svgeom.certificate import compact_open_edges, volume_open_edges
from svgeom.components import classify_components, classify_components_reference
from svgeom.edges import build_edge_table, build_edge_table_reference
from svgeom.errors import BadInput
from svgeom.intake import (
    count_duplicate_triangles,
    count_duplicate_triangles_reference,
    load_objects,
    load_scene,
    weld,
    weld_reference,
)
from svgeom.kernels import triangle_planes
from svgeom.options import BakeOptions
from svgeom.prepared import prepare, triangle_planes_reference
from svgeom.volumes import Volume


@pytest.fixture(autouse=True, scope="module")
def kernels_always():
    """Production runs the kernels only for large inputs; here every step runs them, on small ones too."""
    compiled.policy = "always"
    yield
    compiled.policy = "auto"


TABLE_FIELDS = ("edges", "halfedge_edge", "halfedge_direction", "valence", "edge_offsets", "edge_triangles",
                "fin_edges", "fin_triangles", "vertex_edges")  # valence: derived from the offsets, compared too


def lights_for(vertices):
    """Outside, inside the box, just off a face, directional: the cases the schemes and clamps differ in."""
    low, high = vertices.min(axis=0), vertices.max(axis=0)
    centre, size = (low + high) / 2, np.linalg.norm(high - low)
    return [(*(centre + size * np.array([0.6, 0.9, 0.7])), 1.0), (*(centre + 0.13 * (high - low)), 1.0),
            (0.3, 1.0, 0.2, 0.0), (*(vertices[0] + 1e-3 * size * np.array([0.3, 0.2, 0.1])), 1.0)]


def assert_same_volume(fast: Volume, reference: Volume):
    assert np.array_equal(fast.side_edges, reference.side_edges)
    assert np.array_equal(fast.side_multiplicity, reference.side_multiplicity)
    assert np.array_equal(fast.casting, reference.casting)
    assert np.array_equal(fast.flipped, reference.flipped)
    for name in ("clamp_planes", "near_planes"):
        a, b = getattr(fast, name), getattr(reference, name)
        assert (a is None) == (b is None)
        if a is not None:
            assert np.allclose(a, b, rtol=1e-9, atol=1e-12), name
    assert (fast.reach is None) == (reference.reach is None)
    if fast.reach is not None:
        assert fast.reach.same_as(reference.reach)


@pytest.fixture(scope="module", params=[p.name for p in SHIPPED_MESHES])
def shipped(request):
    path = next(p for p in SHIPPED_MESHES if p.name == request.param)
    return load_scene([path])


@pytest.mark.parametrize("options", [BakeOptions(), BakeOptions(general=True, cull=False, clamp=False)],
                         ids=["default", "general"])
def test_bake_light_matches_the_reference_on_every_shipped_mesh(shipped, options):
    prepared = prepare(shipped, options)
    for light in lights_for(shipped.vertices):
        assert_same_volume(bake_light(prepared, light), bake_light(prepared, light, reference=True))


@pytest.mark.parametrize("spread", [1e-3, 1e-7, 1e-12, 1e-15])
def test_cast_weights_decide_triangles_at_the_edge_on_threshold_as_the_reference(spread):
    """Triangles whose cosine to the light lies within ``spread`` (relative) of ``EDGE_ON_COSINE``, on both
    sides of it and of zero: the kernel's squares (far from the threshold) and its exact cosine (within a
    millionth of it) give the reference's weights, triangle by triangle."""
    from svgeom.bake import casting_weights
    from svgeom.counters import EDGE_ON_COSINE, facing

    tilts = EDGE_ON_COSINE * (1 + spread * np.arange(-30, 31))
    tilts = np.concatenate([tilts, -tilts])
    # (0, 0, 0), (0, 0, 1), (1, -t, 0): normal (t, 1, 0), of length 1 in floats, so its cosine with the
    # sun's +x is t itself
    vertices = np.stack([np.zeros((len(tilts), 3)), np.tile([0.0, 0.0, 1.0], (len(tilts), 1)),
                         np.stack([np.ones_like(tilts), -tilts, np.zeros_like(tilts)], axis=1)], axis=1).reshape(-1, 3)
    faces = np.arange(len(vertices)).reshape(-1, 3)
    light = np.array([1.0, 0.0, 0.0, 0.0])
    labels, modes = np.zeros(len(faces), np.int32), np.zeros(1, np.int8)
    fast = kernel_weights(vertices, faces, light, labels, modes)
    values = facing(vertices, faces, light)
    assert np.array_equal(fast, casting_weights(values, modes, labels))
    near = np.abs(np.abs(values) - EDGE_ON_COSINE) <= 1e-6 * EDGE_ON_COSINE
    assert near.any() and (~near).any() == (spread >= 1e-7)  # the exact path, and the squares' where far
    assert (fast == 0).any() and (fast != 0).any()


def test_cast_weights_match_the_reference_on_random_triangles_near_the_threshold():
    """Triangles at random, each with its cosine to a point light within 1e-16..1e-3 (relative) of the
    edge-on threshold: the reference's cosine sums its dot product in the kernel's order, so one rounding
    no longer decides a triangle differently (with numpy's einsum order, 1,086 of these 20,000 did)."""
    from svgeom.bake import casting_weights
    from svgeom.counters import EDGE_ON_COSINE, facing

    rng = np.random.default_rng(0)
    count = 20000
    corner, across = rng.normal(size=(count, 3)), rng.normal(size=(count, 3))
    light = np.array([*rng.normal(size=3), 1.0])
    toward = light[:3] - corner
    toward /= np.linalg.norm(toward, axis=1, keepdims=True)
    side = np.cross(toward, across)
    side /= np.linalg.norm(side, axis=1, keepdims=True)
    tilt = EDGE_ON_COSINE * (1 + rng.choice([-1, 1], count) * 10.0 ** rng.uniform(-16, -3, count))
    tilt *= rng.choice([-1, 1], count)
    vertices = np.stack([corner, corner + across, corner + toward + tilt[:, None] * side], 1).reshape(-1, 3)
    faces = np.arange(len(vertices)).reshape(-1, 3)
    labels, modes = np.zeros(count, np.int32), np.zeros(1, np.int8)
    fast = kernel_weights(vertices, faces, light, labels, modes)
    reference = casting_weights(facing(vertices, faces, light), modes, labels)
    assert np.array_equal(fast, reference) and (fast == 0).any() and (fast != 0).any()


def kernel_weights(vertices, faces, light, labels, modes):
    """``kernels.cast_weights`` as ``bake.light_weights`` calls it, for triangles made up by a test."""
    from svgeom.counters import facing_certainty
    from svgeom.kernels import cast_weights

    normals, offsets = triangle_planes(vertices, faces)
    certain = facing_certainty(vertices.min(axis=0), vertices.max(axis=0), light)
    return cast_weights(vertices, faces[:, 0].astype(np.int32), normals, offsets, light, certain, labels, modes)


@pytest.mark.parametrize("offset", [0.0, 1e3, 1e6])
@pytest.mark.parametrize("directional", [False, True])
def test_the_plane_shortcut_decides_as_the_reference_either_side_of_its_margin(offset, directional):
    """Triangles at random, ``offset`` from the origin (where n · L - w (n · a) cancels most), with
    cosines to the light spread from 1e-13 to 1e-2 either way: those the plane shortcut decides and those
    it leaves to the reference's arithmetic both get the reference's weights, and both kinds occur."""
    from svgeom.bake import casting_weights
    from svgeom.counters import facing, facing_certainty

    rng = np.random.default_rng(int(offset) + directional)
    count = 20000
    corner, across = offset + rng.normal(size=(count, 3)), rng.normal(size=(count, 3))
    light = np.array([*rng.normal(size=3), 0.0]) if directional else np.array([*(offset + rng.normal(size=3)), 1.0])
    toward = np.broadcast_to(light[:3], (count, 3)) if directional else light[:3] - corner
    toward = toward / np.linalg.norm(toward, axis=1, keepdims=True)
    side = np.cross(toward, across)
    side /= np.linalg.norm(side, axis=1, keepdims=True)
    tilt = rng.choice([-1, 1], count) * 10.0 ** rng.uniform(-13, -2, count)
    vertices = np.stack([corner, corner + across, corner + toward + tilt[:, None] * side], 1).reshape(-1, 3)
    faces = np.arange(len(vertices)).reshape(-1, 3)
    labels, modes = np.zeros(count, np.int32), np.zeros(1, np.int8)
    fast = kernel_weights(vertices, faces, light, labels, modes)
    assert np.array_equal(fast, casting_weights(facing(vertices, faces, light), modes, labels))
    normals, offsets = triangle_planes(vertices, faces)
    planar = normals @ light[:3] - light[3] * offsets
    shortcut = np.abs(planar) > facing_certainty(vertices.min(axis=0), vertices.max(axis=0), light) * np.abs(
        normals).sum(axis=1)
    assert shortcut.any() and (~shortcut).any() and (fast[shortcut] != 0).all()


@pytest.mark.parametrize("scale, light", [(1e-82, [0.3, 0.2, 1.0, 1.0]), (1e78, [0.3, 0.2, 1e78, 1.0]),
                                          (1e78, [0.3, 0.2, 1.0, 0.0]), (1.0, [0.3, 0.2, 1e160, 1.0]),
                                          (1e-170, [0.3, 0.2, 1.0, 1.0])])
def test_the_plane_shortcut_leaves_squares_out_of_range_to_the_reference(scale, light):
    """Normals or distances to the light whose squares underflow or overflow (the reference then calls the
    triangle edge-on): the shortcut does not decide them — found by an independent review, beyond what
    intake and light parsing let through."""
    from svgeom.bake import casting_weights
    from svgeom.counters import facing

    vertices = scale * np.array([[0.0, 0.0, 0.0], [1.0, 0.0, 0.0], [0.0, 1.0, 0.0]])
    faces, light = np.array([[0, 1, 2]]), np.array(light)
    labels, modes = np.zeros(1, np.int32), np.zeros(1, np.int8)
    with np.errstate(over="ignore", under="ignore", invalid="ignore"):
        expected = casting_weights(facing(vertices, faces, light), modes, labels)
    assert np.array_equal(kernel_weights(vertices, faces, light, labels, modes), expected)


def test_a_point_light_at_a_casters_box_centre():
    """A lamp's bulb: the light at the centre of its shade's box, where the wedge's axis has no length. The
    kernels divided by it (ZeroDivisionError); now both take +z there, and the volumes agree."""
    lamp = trimesh.creation.icosphere(2)
    lamp.apply_translation([0, 0, 2.0])
    floor = trimesh.creation.box([8, 8, 0.1])
    prepared = prepare([lamp, floor], BakeOptions())
    light = (*prepared.geometry.boxes[0].mean(axis=0), 1.0)
    assert light[:3] == (0.0, 0.0, 2.0)
    assert_same_volume(bake_light(prepared, light), bake_light(prepared, light, reference=True))


def test_rays_square_to_an_axis_divide_by_nothing():
    """Box faces in the coordinate planes through the light: extrusion rays with a zero component, square to
    an axis normal, which makes that normal unusable; the kernels' 1 / cosine is inf there, as numpy's, and
    the volumes and planes agree with the reference's."""
    boxes = [trimesh.creation.box((1, 1, 1)), trimesh.creation.box((4, 4, 0.2))]
    boxes[0].apply_translation([0.5, 0.5, 1.0])
    boxes[1].apply_translation([0, 0, -0.1])
    prepared = prepare(boxes, BakeOptions())
    for light in [(0.0, 2.0, 0.0, 1.0), (1.0, 3.0, 1.5, 1.0), (0.0, 1.0, 0.0, 0.0)]:
        assert_same_volume(bake_light(prepared, light), bake_light(prepared, light, reference=True))


def test_groups_and_counts_describe_the_index_buffer(shipped):
    """``groups`` and ``triangle_count`` are known without building ``indices``; they must describe it."""
    prepared = prepare(shipped)
    for light in lights_for(shipped.vertices):
        volume = bake_light(prepared, light)
        assert volume.triangle_count == len(volume.indices) == sum(g.count for g in volume.groups)
        starts = [g.start for g in volume.groups]
        assert starts == sorted(starts) and all(g.count > 0 or g.role == 1 for g in volume.groups)


@pytest.mark.parametrize("every", [1, 2, 0], ids=["all clamped", "every other clamped", "none clamped"])
def test_groups_count_a_suns_clamped_and_unclamped_objects(every):
    """Under a directional light an unclamped object's quads are one triangle and its dark cap is not
    emitted: ``groups`` counts that from the objects' planes (with shortcuts when all or none are
    clamped), ``indices`` builds it vertex by vertex; both must agree on a level of 84 objects."""
    from conftest import MESHES
    from svgeom.volumes import DARK_CAP, plane_is_set

    volume = bake_light(prepare([MESHES / "zdm2.obj"]), (0.3, 1.0, 0.2, 0.0))
    planes = volume.clamp_planes.copy()
    assert plane_is_set(planes).all()
    for o in range(len(planes)):
        if not every or o % every:
            planes[o] = 0.0
    variant = replace(volume, clamp_planes=planes)
    assert variant.triangle_count == len(variant.indices)
    dark = [g.count for g in variant.groups if g.role == DARK_CAP]
    expected = int(np.count_nonzero(variant.casting & variant.clamped_vertices[variant.faces[:, 0]]))
    assert sum(dark) == expected and (expected > 0) == (every > 0)


def test_intake_kernels_match_their_references(shipped):
    table = build_edge_table(shipped.faces)
    reference = build_edge_table_reference(shipped.faces)
    for name in TABLE_FIELDS:
        assert np.array_equal(getattr(table, name), getattr(reference, name)), name
    for fast, reference in zip(triangle_planes(shipped.vertices, shipped.faces),
                               triangle_planes_reference(shipped.vertices, shipped.faces)):
        assert np.array_equal(fast, reference)
    assert count_duplicate_triangles(shipped.faces) == count_duplicate_triangles_reference(shipped.faces)
    fast = classify_components(shipped.vertices, shipped.faces, table, 0.01)
    slow = classify_components_reference(shipped.vertices, shipped.faces, table, 0.01)
    for name in ("labels", "closed", "outward", "boxes", "face_order", "face_offsets"):
        assert np.array_equal(getattr(fast, name), getattr(slow, name)), name


def test_edge_table_kernel_on_a_hub_and_shuffled_indices():
    """A vertex at the hub of a 3,000-triangle fan (its bucket sorted by merge sort, not insertion), fins
    on one of its edges, and a mesh whose vertex and triangle order are shuffled: the reference's table."""
    fan = np.array([[0, i, i + 1] for i in range(1, 3000)] + [[0, 5, 9]] * 3 + [[5, 0, 6]])
    rng = np.random.default_rng(3)
    sphere = np.asarray(trimesh.creation.icosphere(4).faces)
    shuffled = rng.permutation(sphere.max() + 1)[sphere][rng.permutation(len(sphere))]
    for faces in (fan, shuffled):
        table, reference = build_edge_table(faces), build_edge_table_reference(faces)
        for name in TABLE_FIELDS:
            assert np.array_equal(getattr(table, name), getattr(reference, name)), name


@pytest.mark.parametrize("builder", [build_edge_table, build_edge_table_reference], ids=["kernel", "reference"])
def test_edge_ids_of_vertex_pairs(builder):
    """``EdgeTable.ids_of`` (a binary search in each lower vertex's row) against a dictionary of the edges:
    edges given either way round, pairs that are no edge, indices out of range, no pairs at all."""
    table = builder(np.asarray(trimesh.creation.icosphere(3).faces))
    rng = np.random.default_rng(0)
    pairs = np.concatenate([table.edges[rng.integers(0, len(table.edges), 500)][:, ::-1],
                            rng.integers(-2, 700, (500, 2)), [[0, 0], [641, 642], [5, 10**9]]])
    ids = {(a, b): i for i, (a, b) in enumerate(table.edges.tolist())}
    expected = [ids.get((min(a, b), max(a, b)), -1) for a, b in pairs.tolist()]
    for lookup in (table.ids_of, table.ids_of_reference):  # the kernel (policy "always" here), its definition
        assert lookup(pairs).tolist() == expected
        assert (lookup(pairs) >= 0).sum() >= 500 and lookup(np.zeros((0, 2), int)).tolist() == []


@pytest.mark.parametrize("path", SHIPPED_MESHES, ids=lambda p: p.name)
def test_grid_weld_matches_the_kd_tree_weld(path):
    for obj in load_objects(path):
        size = float(np.linalg.norm(np.ptp(obj.vertices, axis=0)))
        for tolerance in (0.0, 1e-6 * size, 1e-3 * size):
            fast, slow = weld(obj.vertices, obj.faces, tolerance), weld_reference(obj.vertices, obj.faces, tolerance)
            assert np.array_equal(fast[0], slow[0]) and np.array_equal(fast[1], slow[1])


clouds = st.integers(0, 2**31).map(np.random.default_rng)


@settings(max_examples=40, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(rng=clouds, tolerance=st.sampled_from([0.0, 0.01, 0.05, 0.3]))
def test_grid_weld_matches_on_clustered_clouds(rng, tolerance):
    """Clusters of points around a few centres, at spacings on both sides of the tolerance, with exact
    duplicates and signed zeros: the transitive clusters must be the k-d tree's."""
    centres = rng.uniform(-1, 1, (6, 3))
    points = centres[rng.integers(0, 6, 90)] + rng.normal(0, 0.05, (90, 3)) * rng.choice([0, 0.3, 1, 3], (90, 1))
    points[rng.random(90) < 0.1] = 0.0
    points[rng.random(90) < 0.1] *= -1
    faces = rng.integers(0, 90, (60, 3))
    fast, slow = weld(points, faces, tolerance), weld_reference(points, faces, tolerance)
    assert np.array_equal(fast[0], slow[0]) and np.array_equal(fast[1], slow[1])


soups = st.tuples(st.integers(4, 14), st.integers(1, 24), st.integers(0, 2**31)).map(
    lambda t: (t[0], np.random.default_rng(t[2]).integers(0, t[0], (t[1], 3)), np.random.default_rng(t[2] + 1)))


@settings(max_examples=60, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(case=soups)
def test_kernels_match_the_reference_on_soups(case):
    """Random soups on few vertices: fins of any valence, both windings, duplicates, open edges."""
    count, faces, rng = case
    faces = faces[(faces[:, 0] != faces[:, 1]) & (faces[:, 1] != faces[:, 2]) & (faces[:, 2] != faces[:, 0])]
    assume(len(faces))
    vertices = rng.uniform(-1, 1, (count, 3))
    table, reference = build_edge_table(faces), build_edge_table_reference(faces)
    for name in TABLE_FIELDS:
        assert np.array_equal(getattr(table, name), getattr(reference, name)), name
    try:
        scene = load_scene([soup(vertices, faces)])
    except BadInput:  # every triangle degenerate: nothing to bake
        assume(False)
    for options in (BakeOptions(), BakeOptions(cull=False, clamp=False)):
        prepared = prepare(scene, options)
        for light in [(*rng.uniform(-2, 2, 3), 1.0), (*rng.normal(size=3), 0.0)]:
            assert_same_volume(bake_light(prepared, light), bake_light(prepared, light, reference=True))


def hidden_caster_level() -> list:
    """25 boxes on a floor, and a box hidden behind a wall from ``LEVEL_LIGHTS[0]``."""
    rng = np.random.default_rng(3)
    meshes = [trimesh.creation.box([20, 20, 0.2])]
    for _ in range(25):
        box = trimesh.creation.box(rng.uniform(0.3, 1.5, 3))
        box.apply_translation([*rng.uniform(-8, 8, 2), 0.1 - box.bounds[0, 2]])
        meshes.append(box)
    wall = trimesh.creation.box([0.2, 6, 4])
    wall.apply_translation([2, 0, 2.1])
    hidden = trimesh.creation.box([0.5, 0.5, 0.5])
    hidden.apply_translation([2.5, 0, 1])
    return meshes + [wall, hidden]


LEVEL_LIGHTS = [(-3.0, 0.2, 2.0, 1.0), (-1.0, 0.0, 0.0, 0.0), (4.0, 5.0, 9.0, 1.0)]


def test_one_thread_twins_give_the_threaded_kernels_bits(monkeypatch):
    """What a forked worker runs (``kernels.run_in_one_thread``): every threaded kernel's plain twin, from
    intake to the culled, clamped volume, gives the same bits as the threaded kernel."""
    import svgeom.kernels

    def bake(one_thread):
        monkeypatch.setattr(svgeom.kernels, "_one_thread", one_thread)
        monkeypatch.setattr(svgeom.kernels, "_FEW_ITEMS", 0)  # the threaded builds even for a few items
        prepared = prepare(hidden_caster_level())
        return prepared, [bake_light(prepared, light) for light in LEVEL_LIGHTS]

    (threaded, threaded_volumes), (plain, plain_volumes) = bake(False), bake(True)
    assert svgeom.kernels.cast_weights._plain is not None  # the twins ran: the comparison is not vacuous
    for name in TABLE_FIELDS:
        assert np.array_equal(getattr(threaded.table, name), getattr(plain.table, name)), name
    assert np.array_equal(threaded.normals, plain.normals)
    for a, b in zip(threaded_volumes, plain_volumes):
        assert_same_volume(a, b)
        for name in ("clamp_planes", "near_planes"):
            assert (getattr(a, name) is None) or np.array_equal(getattr(a, name), getattr(b, name)), name


def test_culling_filters_agree_with_exact_tests_on_a_level(monkeypatch):
    """A small level with hidden casters: the corner filter in front of the occlusion test, the verdicts
    from light caps alone and the compiled reach and clamp steps give the reference's volume, with
    candidates decided by the caps and others that the truncated sides must decide."""
    import svgeom.kernels

    decided = []  # per occlusion test: (candidates decided by the caps, candidates)
    decided_by_caps = svgeom.kernels.decided_by_caps

    def recording(order, *arguments):
        first = decided_by_caps(order, *arguments)
        decided.append((first, len(order)))
        return first

    monkeypatch.setattr(svgeom.kernels, "decided_by_caps", recording)
    prepared = prepare(hidden_caster_level())
    culled = 0
    for light in LEVEL_LIGHTS:
        fast = bake_light(prepared, light)
        assert_same_volume(fast, bake_light(prepared, light, reference=True))
        culled += fast.stats["reduction"]["culled_by_occlusion"]
    assert culled >= 1  # the box behind the wall is culled: the comparison is not vacuous
    assert any(first > 0 for first, _ in decided)  # the caps decided some candidates
    assert any(first < count for first, count in decided)  # and the sides had to decide others


def test_occlusion_on_triangles_listed_out_of_object_order():
    """A scene whose objects' triangles are interleaved: occlusion culling walks them through a stored
    object order (``cull.FaceRuns.order``, empty when the file lists objects together) and gives the
    reference's volumes."""
    from conftest import MESHES
    from svgeom.intake import load_scene

    scene = load_scene([MESHES / "zdm2.obj"])
    shuffle = np.random.default_rng(4).permutation(len(scene.faces))
    mixed = replace(scene, faces=scene.faces[shuffle], object_ids=scene.object_ids[shuffle])
    prepared = prepare(mixed)
    assert len(prepared.geometry.runs.order) == len(mixed.faces)
    assert len(prepare(scene).geometry.runs.order) == 0
    for light in [(0.6, 1.2, 0.9, 1.0), (0.3, 1.0, 0.2, 0.0)]:
        fast = bake_light(prepared, light)
        assert fast.stats["reduction"]["occlusion_tests"] > 0
        assert_same_volume(fast, bake_light(prepared, light, reference=True))


@pytest.mark.parametrize("size", [0, 1, 63, 1000, 100_000])
def test_silhouette_sides_match_the_definition(size):
    """Counters with zeros, both signs and multiplicities 1-6 (a fin's), 8 and 32 bits: the compiled
    silhouette lists, orients and orders the sides as the definition's stable argsort does, for edge lists
    shorter and longer than its parts."""
    from svgeom.kernels import silhouette_sides
    from svgeom.volumes import silhouette_reference

    rng = np.random.default_rng(size)
    edges = np.sort(rng.integers(0, 10 * size + 2, (size, 2)), axis=1).astype(np.int32)
    for counters in (rng.choice([0, 0, 0, 1, -1, 2, -2, 3, -6], size), np.zeros(size), np.ones(size)):
        for dtype in (np.int8, np.int32):  # EdgeTable.balance_dtype's smallest and largest
            counters = counters.astype(dtype)
            fast, reference = silhouette_sides(edges, counters), silhouette_reference(edges, counters)
            for a, b in zip(fast, reference):
                assert a.dtype == b.dtype and np.array_equal(a, b)
            assert len(fast[0]) == np.count_nonzero(counters)


@pytest.mark.parametrize("blades", [2, 63, 64, 200])
def test_a_fin_of_many_blades_on_one_edge(blades):
    """``blades`` triangles on one edge (a fin): its valence picks the balance type (8 bits up to 63
    blades, 16 beyond), and the compiled bake — c_e, silhouette, certificate — gives the reference's
    volume under lights from all round."""
    angles = np.linspace(0.1, 1.2, blades)  # a quarter turn: from -y every blade shows the light its back
    tips = np.stack([np.cos(angles), np.sin(angles), np.full(blades, 0.5)], axis=1)
    vertices = np.concatenate([[[0.0, 0.0, 0.0], [0.0, 0.0, 1.0]], tips])
    faces = np.stack([np.zeros(blades, int), np.ones(blades, int), 2 + np.arange(blades)], axis=1)
    prepared = prepare([trimesh.Trimesh(vertices, faces, process=False)], BakeOptions(cull=False, clamp=False))
    assert prepared.table.balance_dtype == (np.int8 if blades <= 63 else np.int16)
    for light in [(0.0, -5.0, 0.5, 1.0), (3.0, 0.5, 0.2, 1.0), (-1.0, 2.0, 0.7, 1.0), (0.3, -0.2, 1.0, 0.0)]:
        fast = bake_light(prepared, light)
        assert_same_volume(fast, bake_light(prepared, light, reference=True))
        if light[1] == -5.0:
            assert fast.side_multiplicity.max() == blades  # the spine: every blade's side on it


def test_pairs_of_reads_listed_rows_and_scans_the_rest():
    """The pairs of a sparse matrix, its rows' True columns listed out of order (as ``tree_reach`` finds
    them) or not listed (-1): the pairs and runs ``np.argwhere`` gives, row by row in column order."""
    from svgeom.kernels import _HITS, pairs_of

    rng = np.random.default_rng(8)
    count = 300
    matrix = rng.random((count, count)) < 0.02
    matrix[:5] = rng.random((5, count)) < 0.5  # rows with more than a list holds
    rows, columns = rng.random(count) < 0.8, rng.random(count) < 0.7
    hits = np.zeros((count, _HITS), np.int32)
    counts = np.full(count, -1)
    for i in range(count):
        found = rng.permutation(np.flatnonzero(matrix[i]))
        if len(found) <= _HITS and rng.random() < 0.9:
            hits[i, :len(found)], counts[i] = found, len(found)
    assert (counts >= 0).sum() > 200 and (counts < 0).sum() >= 5
    pairs, runs = pairs_of(matrix, rows, columns, hits, counts)
    expected = np.argwhere(matrix & rows[:, None] & columns[None, :])
    assert np.array_equal(pairs, expected)
    starts = np.flatnonzero(np.r_[True, expected[1:, 0] != expected[:-1, 0]])
    assert np.array_equal(runs, np.r_[starts, len(expected)])


def test_a_kernel_with_few_items_runs_as_its_one_thread_twin_with_the_same_result(monkeypatch):
    """``pairs_of`` counts its items (rows): with fewer than ``_FEW_ITEMS`` it runs as its plain twin, with
    more threaded, and both builds give the same pairs on either side of the line."""
    from svgeom import kernels

    kernel, used = kernels.pairs_of, []
    threaded, plain = kernel.threaded, kernel.plain
    monkeypatch.setattr(kernel, "threaded", lambda *a: (used.append("threaded"), threaded(*a))[1])
    monkeypatch.setattr(kernel, "_plain", lambda *a: (used.append("plain"), plain(*a))[1])
    rng = np.random.default_rng(3)
    for count in (2, kernels._FEW_ITEMS - 1, kernels._FEW_ITEMS, 40):
        matrix = rng.random((count, count)) < 0.5
        arguments = (matrix, np.ones(count, bool), rng.random(count) < 0.8, np.zeros((count, 1), np.int32),
                     np.full(count, -1))
        pairs, runs = kernel(*arguments)
        assert used.pop() == ("plain" if count < kernels._FEW_ITEMS else "threaded")
        assert np.array_equal(pairs, np.argwhere(matrix & arguments[2][None, :]))
        for a, b in zip(threaded(*arguments), plain(*arguments)):
            assert np.array_equal(a, b)


def test_objects_casting_walks_each_objects_runs_in_either_order():
    """The casting objects found object by object through the face runs (stopping at the first casting
    triangle) are those of the definition, for masks from none to all, with triangles listed object by
    object and interleaved."""
    from conftest import MESHES
    from svgeom.cull import objects_casting_reference
    from svgeom.intake import load_scene
    from svgeom.kernels import objects_casting

    scene = load_scene([MESHES / "zdm2.obj"])
    shuffle = np.random.default_rng(5).permutation(len(scene.faces))
    mixed = replace(scene, faces=scene.faces[shuffle], object_ids=scene.object_ids[shuffle])
    rng = np.random.default_rng(6)
    some = 0
    for prepared in (prepare(scene), prepare(mixed)):
        runs, geometry = prepared.geometry.runs, prepared.geometry
        for density in (0.0, 1e-4, 1e-2, 0.5, 1.0):
            casting = rng.random(len(geometry.face_objects)) < density
            found = objects_casting(casting, runs.order, runs.starts, runs.object_runs)
            expected = objects_casting_reference(casting, geometry.face_objects, len(geometry.roles))
            assert np.array_equal(found, expected) and found.any() == (density > 0)
            some += found.any() and not found.all()
    assert some  # masks where some objects cast and others do not


def test_axis_pairs_ruled_out_by_bounds_are_unusable_and_their_sums_skipped():
    """``cull.axis_pairs_possible`` rules a pair of axis clamp normals out only where the steepest rays the
    vertex pass measures make both unusable (at or under the clamp limit), and it does rule some out: a
    light within the objects' slabs, and beside them at a steep angle. The kernel skips those pairs' sums,
    as the reference does (0 in both), and gives the reference's values elsewhere, to rounding (chunked
    sums; numpy's norm)."""
    from svgeom import kernels
    from svgeom.cull import (
        CLAMP_COSINE,
        RULED_OUT_COSINE,
        axis_pairs_possible,
        wedge_footprints_reference,
        wedge_frames_reference,
        wedge_planes_reference,
    )

    rng = np.random.default_rng(7)
    ruled = possible = on_faces = 0
    for trial in range(40):
        count = 12
        sizes = rng.integers(3, 40, count)
        objects = np.repeat(np.arange(count), sizes)
        centres = rng.uniform(-5, 5, (count, 3))
        vertices = centres[objects] + rng.uniform(-1, 1, (len(objects), 3)) * rng.uniform(0.1, 3, (count, 3))[objects]
        bounds = np.stack([np.array([vertices[objects == o].min(axis=0), vertices[objects == o].max(axis=0)])
                           for o in range(count)])
        light = np.array([*rng.uniform(-6, 6, 3), 1.0 if trial < 30 else 0.0])
        if trial % 3 == 0:  # the light exactly on a face of one box
            k = trial // 3 % 3
            light[k] = bounds[trial % count, trial % 2, k]
        measured = rng.random(count) < 0.8
        axis, origin, e1, e2 = wedge_frames_reference(bounds, light)
        slow = wedge_footprints_reference(vertices, objects, origin, axis, e1, e2, light, measured, bounds,
                                          RULED_OUT_COSINE)
        compiled = kernels.caster_wedges(bounds, vertices, objects, light, measured, bounds, RULED_OUT_COSINE,
                                         CLAMP_COSINE)  # frames from the bounds themselves, as above
        assert np.array_equal(compiled[0], axis) and np.array_equal(compiled[1], origin)
        fast = (compiled[4], None, *compiled[5:])  # widest, (the footprint: in the planes), own, steepest, sums
        assert np.allclose(fast[0], slow[0], rtol=1e-12, atol=0)
        # the planes of the footprints and the usable wedges, as the references make them (to rounding)
        assert np.allclose(compiled[2], wedge_planes_reference(axis, origin, e1, e2, slow[1], light), rtol=1e-9,
                           atol=1e-9)
        assert np.array_equal(compiled[3], slow[0] > CLAMP_COSINE if light[3] else np.ones(count, bool))
        mask = axis_pairs_possible(bounds, light, RULED_OUT_COSINE)
        if not light[3]:  # a directional light's sums are constants a vertex: none is skipped
            mask[:] = True
        out = ~mask & measured[:, None]
        for steepest in (slow[3], fast[3]):
            assert np.all(steepest[:, 1:4][out] <= CLAMP_COSINE) and np.all(steepest[:, 4:7][out] <= CLAMP_COSINE)
        for sums in (fast[4], slow[4]):
            assert np.all(sums[:, 1:4][out] == 0) and np.all(sums[:, 4:7][out] == 0)
        kept = np.concatenate([np.ones((count, 1), bool), mask, mask], axis=1) & measured[:, None]
        assert np.allclose(fast[4][kept], slow[4][kept], rtol=1e-9, atol=0)
        assert np.allclose(fast[3], slow[3], rtol=1e-12, atol=0)
        ruled, possible = ruled + out.sum(), possible + (mask & measured[:, None]).sum()
        on_faces += trial % 3 == 0 and light[3] and measured[trial % count] and out[trial % count].any()
    assert ruled > 50 and possible > 50 and on_faces > 3


@pytest.mark.parametrize("light", [(0.6, 1.2, 0.9, 1.0), (0.3, 1.0, 0.2, 0.0)], ids=["point", "directional"])
def test_reach_and_extents_match_the_programmes_solved_in_full(light):
    """``kernels.reach_extents`` skips the programmes of pairs that are separated by a wedge plane or cannot
    move their caster's extents; on a many-object mesh it still finds exactly the reference's reach (with
    pairs that miss: the separation is exercised) and its extents to rounding; ``kernels.clamp_choice``
    picks the reference's clamp planes from them."""
    from conftest import MESHES
    from svgeom.cull import clamp_planes, reach_and_extents
    from svgeom.volumes import plane_is_set

    prepared = prepare([MESHES / "zdm2.obj"])
    geometry, light = prepared.geometry, np.asarray(light, float)
    measured = np.ones(len(geometry.roles), bool)
    fast = reach_and_extents(prepared.vertices, geometry, light, measured)
    slow = reach_and_extents(prepared.vertices, geometry, light, measured, reference=True)
    assert fast[0].same_as(slow[0]) and np.array_equal(fast[4], slow[4]) and np.array_equal(fast[5], slow[5])
    assert (slow[4] & ~slow[0].matrix() & geometry.receivers[None, :]).sum() > 100  # rough pairs whose wedge misses
    for a, b in zip(fast[1:3], slow[1:3]):
        assert np.array_equal(np.isfinite(a), np.isfinite(b))
        assert np.allclose(a[np.isfinite(b)], b[np.isfinite(b)], rtol=0, atol=1e-9 * geometry.scale)
    # the wedges' frames (bit for bit) and planes (to rounding: numpy's einsum sums in its own order)
    from svgeom.cull import wedge_frames_reference, wedge_planes_reference
    from svgeom.kernels import wedge_frames, wedge_planes

    frames = wedge_frames_reference(geometry.boxes, light)
    assert all(np.array_equal(a, b) for a, b in zip(wedge_frames(geometry.boxes, light), frames))
    bounds = np.random.default_rng(0).normal(size=(len(geometry.boxes), 4))
    assert np.allclose(wedge_planes(*frames, bounds, light), wedge_planes_reference(*frames, bounds, light),
                       rtol=1e-12, atol=1e-12 * geometry.scale)
    # and the clamp planes chosen from them, compiled and in numpy, bit for bit
    _, farthest, nearest, wedges, _, reaching, _ = fast
    alive = np.arange(len(geometry.roles)) % 5 != 0
    planes = clamp_planes(geometry, wedges, reaching, farthest, nearest, alive)
    assert plane_is_set(planes[0]).sum() > 40
    for a, b in zip(planes, clamp_planes(geometry, wedges, reaching, farthest, nearest, alive, reference=True)):
        assert np.array_equal(a, b)


def pair_planes(wedges, boxes, i, j, scale):
    """The 10 pushed-out half-spaces ``kernels.reach_extents`` gives the programme of caster i and box j,
    the wedge planes' margins and the wedge's corners: what its vertex searches take."""
    from svgeom import kernels

    inflate, slack = 1e-9 * scale, 2e-9 * scale
    planes, margins = np.zeros((10, 4)), np.empty(4)
    for k in range(3):
        planes[k, k], planes[k, 3] = 1.0, boxes[j, 1, k] + inflate
        planes[3 + k, k], planes[3 + k, 3] = -1.0, -boxes[j, 0, k] + inflate
    for h in range(4):
        g = wedges.planes[i, h]
        planes[6 + h, :3], planes[6 + h, 3] = g[:3], g[3] + inflate * np.sqrt(g[:3] @ g[:3])
        margins[h] = 4 * slack * np.abs(g[:3]).sum()
    apexes, found = np.empty((4, 3)), np.zeros(4, bool)
    for t, (a, b, c) in enumerate(kernels._WEDGE_TRIPLES):
        found[t], *apexes[t] = kernels._solve3(planes, a, b, c)
    return planes, margins, apexes, found


@pytest.mark.parametrize("width, clippable", [(0.5, True), (1e-3, True), (1e-7, False)])
def test_wedge_lines_refuse_a_thin_wedge_they_cannot_place(width, clippable):
    """A point light's wedge of the given angular width (its opposite planes e ± width / 2 · axis through
    the light): the lines of its planes lie on both their planes within a tenth of the slack, or, where the
    opposite planes are so nearly parallel that their line cannot be placed that well, ``_wedge_lines``
    says so (the caster is then enumerated)."""
    from svgeom import kernels

    scale = 10.0
    slack, light = 2e-9 * scale, np.array([3.0, 4.0, 5.0])
    axis, e1, e2 = np.eye(3)[2], np.eye(3)[0], np.eye(3)[1]
    planes = np.zeros((10, 4))
    for row, (e, sign) in enumerate([(e1, 1), (e1, -1), (e2, 1), (e2, -1)]):
        g = sign * e - width / 2 * axis
        planes[6 + row, :3], planes[6 + row, 3] = g, g @ light + 1e-9 * scale * np.linalg.norm(g)
    lines, limits = np.empty((6, 6)), np.empty((6, 2))
    assert kernels._wedge_lines(planes, lines, limits, slack) == clippable
    if clippable:
        pairs = [(p, q) for p in range(6, 10) for q in range(p + 1, 10)]
        for (p, q), line in zip(pairs, lines):
            for plane in (p, q):
                assert abs(planes[plane, :3] @ line[:3] - planes[plane, 3]) <= 0.1 * slack
        # the pyramid's four edges (adjacent planes) each run to infinity one way, from a corner near the light
        assert all(np.isinf(limits[pair]).sum() == 1 for pair in (1, 2, 3, 4))


def per_clamp_normal(extents):
    """(7, 2) largest and smallest per clamp normal (axis, x, y, z, -x, -y, -z) from a vertex search's
    (2, 4) extents of the axis and x, y, z (``kernels._visit``): the reference's layout."""
    largest, smallest = extents
    return np.stack([np.concatenate([largest, -smallest[1:]]), np.concatenate([smallest, -largest[1:]])], axis=1)


@pytest.mark.parametrize("scene", ["level", "zdm2"])
def test_clipped_vertices_give_the_enumeration_and_the_programmes(scene):
    """A pair's vertex search, pair by pair under several lights, on a level with a floor and on a
    many-object mesh: clipping (``_clipped_vertices``) finds a vertex only where the enumeration of triples
    of planes (``_box_wedge_vertices``) does, and then the same extents to rounding; the enumeration finds
    the pairs that meet and their extents as the reference's numpy programmes (``cull.farthest_extents``)
    do; clipping and the corner shortcut (a box whose best corners are vertices) are both taken. (A pair
    that clipping finds empty and the enumeration does not — a touch within the slack — occurs in neither
    scene; ``reach_extents`` then takes the enumeration's answer.)"""
    from conftest import MESHES
    from svgeom import kernels
    from svgeom.cull import caster_wedges, farthest_extents

    if scene == "level":
        prepared, lights = prepare(hidden_caster_level()), LEVEL_LIGHTS
    else:
        prepared, lights = prepare([MESHES / "zdm2.obj"]), [(0.6, 1.2, 0.9, 1.0), (0.3, 1.0, 0.2, 0.0)]
    geometry = prepared.geometry
    scale, boxes = geometry.scale, geometry.boxes
    slack = 2e-9 * scale
    clipped = settled = 0
    for light in np.asarray(lights, float):
        wedges = caster_wedges(prepared.vertices, geometry, light, np.ones(len(geometry.roles), bool))
        for i in np.flatnonzero(wedges.usable):
            axis, normals = wedges.depth_axis[i:i + 1].copy(), np.ascontiguousarray(wedges.normals[i])
            lines, limits = np.empty((6, 6)), np.empty((6, 2))
            clippable = kernels._wedge_lines(pair_planes(wedges, boxes, i, i, scale)[0], lines, limits, slack)
            for j in range(len(boxes)):
                planes, margins, apexes, apex_found = pair_planes(wedges, boxes, i, j, scale)
                full = np.array([[-np.inf] * 4, [np.inf] * 4])
                met = kernels._box_wedge_vertices(planes, apexes, apex_found, axis, slack, full, np.empty(3),
                                                  np.empty((2, 3)), np.empty((8, 4)), margins, False)
                reference = farthest_extents(wedges, boxes, np.array([i]), np.array([j]), scale)[0]
                assert met == (reference[0, 0] > -np.inf), (i, j)
                if not met:
                    continue
                assert np.allclose(per_clamp_normal(full), reference, rtol=0, atol=1e-9 * scale), (i, j)
                low, high = boxes[j, 0] - 1e-9 * scale, boxes[j, 1] + 1e-9 * scale
                supports = np.array([kernels._box_support(normals, k, low, high) for k in range(7)])
                settled += bool(np.array_equal(per_clamp_normal(full), supports))
                cut = np.array([[-np.inf] * 4, [np.inf] * 4])
                if clippable and kernels._clipped_vertices(planes, apexes, apex_found, lines, limits, axis, slack,
                                                           cut, np.empty(3), np.empty((2, 3)), np.empty((8, 4)),
                                                           margins):
                    clipped += 1
                    assert np.allclose(cut, full, rtol=0, atol=1e-12 * scale), (i, j)
    assert clipped > 20 and settled > 5


@pytest.mark.parametrize("light", [(0.6, 1.2, 0.9, 1.0), (0.3, 1.0, 0.2, 0.0)], ids=["point", "directional"])
def test_occlusion_pieces_match_their_references(light):
    """The truncated volume surface, the run boxes and the centre crossings that occlusion culling is built
    from, on a many-object mesh: the kernels give the numpy definitions' values."""
    from conftest import MESHES
    from svgeom.cull import crossings_by_object_reference, run_boxes_reference, triangle_runs, truncated_surface
    from svgeom.kernels import crossings_by_object, run_boxes
    from svgeom.reference import segment_crossings

    prepared = prepare([MESHES / "zdm2.obj"], BakeOptions(cull=False, clamp=False))
    volume, geometry = bake_light(prepared, light), prepared.geometry
    count = len(geometry.boxes)
    objects = np.arange(count) % 3 != 0
    fast = truncated_surface(volume, geometry, 40.0, objects)
    slow = truncated_surface(volume, geometry, 40.0, objects, reference=True)
    assert len(slow[0]) > 1000
    for a, b in zip(fast, slow):
        assert np.allclose(a, b, rtol=1e-12, atol=1e-12) if a.dtype.kind == "f" else np.array_equal(a, b)
    face_objects = geometry.vertex_objects[volume.faces[:, 0]]
    used = np.flatnonzero(volume.casting)
    used = used[np.argsort(face_objects[used], kind="stable")]
    starts, object_runs = triangle_runs(face_objects[used], count)
    boxes = run_boxes(volume.vertices, volume.faces, used, starts, 1e-6)
    assert np.array_equal(boxes, run_boxes_reference(volume.vertices, volume.faces, used, starts, 1e-6))
    centres = geometry.boxes.mean(axis=1)
    everyone = np.ones(count, bool)
    crossed = crossings_by_object(centres, np.arange(count), np.asarray(light, float), volume.vertices,
                                  volume.faces, volume.casting, volume.flipped, used, starts, object_runs, boxes,
                                  everyone, np.ones((count, count), bool), geometry.boxes)
    per_object = np.zeros((len(used), count))
    per_object[np.arange(len(used)), face_objects[used]] = 1
    expected, ties, decided = segment_crossings(centres, light, volume.vertices, volume.faces[used],
                                                weights=per_object, exact=True)
    expected[np.arange(count), np.arange(count)] = 0  # an object's own triangles are not counted
    # A centre on or next to a triangle's plane or cone boundary (common in a building: walls in line with
    # box centres) is a case the float kernel may decide either way.
    grazing = ties | decided
    assert expected[~grazing].sum() > 0 and (~grazing).sum() >= count // 2
    assert np.array_equal(crossed[~grazing], expected[~grazing])
    # and the numpy definition the compiled count replaces (its sums in numpy's order: the grazing centres
    # may go either way here too)
    signs = np.where(volume.flipped, -1, 1).astype(np.int8) * volume.casting
    definition = crossings_by_object_reference(centres, np.asarray(light, float), volume.vertices,
                                               volume.faces[used], signs[used], face_objects[used], count)
    definition[np.arange(count), np.arange(count)] = 0
    assert np.array_equal(crossed[~grazing], definition[~grazing])


def broken_copies(volume: Volume):
    """Volumes with one fault each: a side dropped, a side reversed, a multiplicity changed (by 1, and by
    256 and 65536: what an 8- or 16-bit balance would wrap round to 0), a cap dropped."""
    sides, multiplicity = volume.side_edges, volume.side_multiplicity
    yield replace(volume, side_edges=sides[1:], side_multiplicity=multiplicity[1:], side_ids=volume.side_ids[1:])
    yield replace(volume, side_edges=np.concatenate([sides[:1, ::-1], sides[1:]]))
    for change in (1, 256, 65536):
        yield replace(volume, side_multiplicity=np.concatenate([multiplicity[:1] + change, multiplicity[1:]]))
    casting = volume.casting.copy()
    casting[np.flatnonzero(casting)[0]] = False
    yield replace(volume, casting=casting)


@pytest.mark.parametrize("light", [(0.3, 0.5, 2.0, 1.0), (0.2, 1.0, 0.1, 0.0)], ids=["point", "directional"])
def test_compact_certificate_agrees_with_the_definition(light):
    from conftest import MESHES

    prepared = prepare([MESHES / "bunny.ply", MESHES / "floor.ply"])
    assert prepared.table.balance_dtype == np.int8  # an ordinary mesh's balances fit 8 bits
    volume = bake_light(prepared, light)
    unknown = replace(volume, side_ids=None)  # as read from a file: each side's edge looked up
    assert volume.side_ids is not None
    assert compact_open_edges(volume, prepared.table) == compact_open_edges(unknown, prepared.table) == 0
    assert volume_open_edges(volume) == 0
    for broken in broken_copies(volume):
        assert compact_open_edges(broken, prepared.table) > 0
        assert compact_open_edges(replace(broken, side_ids=None), prepared.table) > 0
        assert volume_open_edges(broken) > 0
    wrong = volume.side_ids.copy()
    wrong[0] = volume.side_ids[1]  # an id that is not the side's edge is never taken for it
    assert compact_open_edges(replace(volume, side_ids=wrong), prepared.table) > 0
    with pytest.raises(ValueError, match="side ids"):
        replace(volume, side_ids=volume.side_ids[1:])


def test_small_scenes_do_not_load_numba():
    """A small bake in a fresh process never imports numba (its start-up would cost more than it saves)."""
    import subprocess
    import sys

    from conftest import MESHES

    code = ("import sys, svgeom; svgeom.bake([sys.argv[1]], [(1, 2, 3, 1), (0.2, 1, 0.1, 0)]); "
            "print('numba' in sys.modules)")
    out = subprocess.run([sys.executable, "-c", code, str(MESHES / "spot.obj")], capture_output=True, text=True,
                         check=True).stdout.strip()
    assert out == "False"


def test_large_files_start_loading_the_kernels_before_they_are_read():
    """Input files of ``compiled.PREFETCH_BYTES`` or more start loading numba and the weld's kernels in a
    background thread (``compiled.prefetch``) before they are read; the scene is the same either way, and
    smaller files start nothing."""
    import subprocess
    import sys

    from conftest import MESHES

    path = MESHES / "spot.obj"
    code = ("import sys, hashlib, svgeom.compiled as c; c.PREFETCH_BYTES = int(sys.argv[2]); "
            "from svgeom.intake import load_scene; scene = load_scene([sys.argv[1]]); "
            "[t.join() for t in c._prefetching]; "
            "print([t.name for t in c._prefetching], 'svgeom.kernels' in sys.modules, "
            "hashlib.sha256(scene.vertices.tobytes() + scene.faces.tobytes()).hexdigest())")
    outputs = [subprocess.run([sys.executable, "-c", code, str(path), str(threshold)], capture_output=True,
                              text=True, check=True) for threshold in (path.stat().st_size, path.stat().st_size + 1)]
    (started, loaded, scene), (none, unloaded, same) = (out.stdout.split() for out in outputs)
    assert (started, loaded, none, unloaded) == ("['svkit-kernels']", "True", "[]", "False")
    assert scene == same and not outputs[0].stderr and not outputs[1].stderr


def test_a_large_scene_loads_no_scipy_for_its_small_objects_or_numba(tmp_path):
    """A bake from files that runs the kernels, of a large object beside a small one, imports neither
    scipy.linalg (numba's BLAS probe is answered "absent": no kernel uses BLAS) nor scipy.sparse or
    scipy.spatial (the small object is welded by the kernels the large one loads, ``compiled.for_scene``)."""
    import subprocess
    import sys

    floor = trimesh.creation.box((6, 0.1, 6))
    floor.apply_translation((0, -1.5, 0))
    floor.export(tmp_path / "floor.ply")
    trimesh.creation.icosphere(subdivisions=6).export(tmp_path / "sphere.ply")
    code = ("import sys, svgeom; bake = svgeom.bake(sys.argv[1:], [(1, 3, 1, 1)]); "
            "print('numba' in sys.modules, sorted(m for m in ('scipy.linalg', 'scipy.sparse', 'scipy.spatial') "
            "if m in sys.modules), len(bake.volumes[0].side_edges) > 0)")
    out = subprocess.run([sys.executable, "-c", code, str(tmp_path / "floor.ply"), str(tmp_path / "sphere.ply")],
                         capture_output=True, text=True, check=True).stdout.strip()
    assert out == "True [] True"


def test_a_scene_size_makes_its_small_steps_compiled():
    with compiled.for_scene(compiled.MIN_TRIANGLES):
        assert compiled.wanted(12)
        with compiled.for_scene(10):  # nested: the larger size holds
            assert compiled.wanted(12)
    assert not compiled.wanted(12) or compiled.policy == "always"


def test_a_cap_one_ulp_outside_a_box_does_not_meet_it():
    """The caps' test decides as the reference does: a cap whose corners lie one ulp above a candidate's
    box misses it (the separating-axis test alone, in rounded arithmetic, said it met it and kept a caster
    the reference culls). Found by an independent review."""
    from svgeom.intake import load_scene

    floor = trimesh.creation.box([10, 10, 0.2])
    floor.apply_translation([0, 0, -1.5])
    tall = trimesh.creation.box([0.5, 0.5, 6])
    tall.apply_translation([4, 4, 3.1])
    quad = trimesh.Trimesh([[-1.5, -1.5, 2.5], [1.5, -1.5, 2.5], [1.5, 1.5, 2.5], [-1.5, 1.5, 2.5]],
                           [[0, 1, 2], [0, 2, 3]], process=False)
    for height in 2.0 + 1e-4 * np.arange(50):  # a box whose top, one ulp up, rounds to inside in (v - c) <= h
        hidden = trimesh.creation.box([0.6, 0.6, height])
        hidden.apply_translation([0, 0, 0.35])
        scene = load_scene([floor, tall, hidden, quad])
        low, top = prepare(scene).geometry.boxes[2, :, 2]  # the hidden box's padded bottom and top
        if np.nextafter(top, np.inf) - (low + top) / 2 <= (top - low) / 2:
            break
    else:
        pytest.fail("no box height whose top rounds that way")
    vertices = scene.vertices.copy()
    vertices[np.unique(scene.faces[scene.object_ids == 3]), 2] = np.nextafter(top, np.inf)
    prepared = prepare(replace(scene, vertices=vertices))
    assert prepared.geometry.boxes[2, 1, 2] == top
    light = (0.05, 0.03, 5.0, 1.0)
    fast = bake_light(prepared, light)
    assert fast.stats["reduction"]["culled_by_occlusion"] == 1  # the box under the quad is in its shadow
    assert_same_volume(fast, bake_light(prepared, light, reference=True))


def test_wedge_frames_of_directional_lights_bit_for_bit():
    from svgeom.cull import wedge_frames_reference
    from svgeom.kernels import wedge_frames

    boxes = np.random.default_rng(1).normal(size=(5, 2, 3))
    for direction in np.random.default_rng(2).normal(size=(200, 3)):
        light = np.array([*direction, 0.0])
        assert all(np.array_equal(a, b) for a, b in zip(wedge_frames(boxes, light),
                                                        wedge_frames_reference(boxes, light)))
