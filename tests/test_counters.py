"""Edge-count unit tests with hand-computed c_e."""

import numpy as np
import pytest

import svgeom
from conftest import TETRA_FACES, TETRA_VERTICES, soup
from svgeom.counters import edge_counters, facing, facing_signs
from svgeom.edges import build_edge_table
from svgeom.reference import volume_crossings, winding_numbers
from svgeom.verify import sample_points

ABOVE = (0.3, 0.2, 10.0, 1.0)


def plain_bake(meshes, lights, **options):
    """These tests are about c_e and caps themselves: no culling or clamping."""
    return svgeom.bake(meshes, lights, cull=False, clamp=False, **options)


def side_counters(result, light_index=0):
    """{(u, v) oriented edge: multiplicity} of one light's side quads."""
    volume = result.volumes[light_index]
    return {tuple(map(int, e)): int(m) for e, m in zip(volume.side_edges, volume.side_multiplicity)}


def assert_invariant(result, points=400, seed=1):
    rng = np.random.default_rng(seed)
    for volume in result.volumes:
        samples = sample_points(result.vertices, result.faces, volume.light, points, rng)
        assert np.array_equal(winding_numbers(samples, volume), volume_crossings(samples, volume))


def test_single_triangle_has_three_unit_sides_and_one_cap_pair():
    result = plain_bake([soup([[0, 0, 0], [1, 0, 0], [0, 1, 0]], [[0, 1, 2]])], [ABOVE])
    # The triangle faces the light, so it is used as wound: its edges 0->1, 1->2, 2->0 with c_e = +1.
    assert side_counters(result) == {(0, 1): 1, (1, 2): 1, (2, 0): 1}
    volume = result.volumes[0]
    assert volume.stats["light_cap_triangles"] == 1 and volume.stats["dark_cap_triangles"] == 1
    assert_invariant(result)


def test_triangle_facing_away_is_reversed():
    result = plain_bake([soup([[0, 0, 0], [0, 1, 0], [1, 0, 0]], [[0, 1, 2]])], [ABOVE])
    assert side_counters(result) == {(1, 0): 1, (2, 1): 1, (0, 2): 1}
    assert result.volumes[0].cap_faces.tolist() == [[0, 2, 1]]


def test_coplanar_pair_interior_edge_cancels():
    vertices = [[0, 0, 0], [1, 0, 0], [1, 1, 0], [0, 1, 0]]
    result = plain_bake([soup(vertices, [[0, 1, 2], [0, 2, 3]])], [ABOVE])
    counters = side_counters(result)
    assert (0, 2) not in counters and (2, 0) not in counters  # the shared diagonal: c_e = +1 - 1 = 0
    assert counters == {(0, 1): 1, (1, 2): 1, (2, 3): 1, (3, 0): 1}
    assert_invariant(result)


def test_closed_tetrahedron_general_scheme_silhouette_is_two():
    light = (2.0, 2.0, 2.0, 1.0)  # sees only the face (1,2,3): silhouette = its three edges
    result = plain_bake([soup(TETRA_VERTICES, TETRA_FACES)], [light], general=True)
    assert side_counters(result) == {(1, 2): 2, (2, 3): 2, (3, 1): 2}
    assert result.volumes[0].stats["schemes"]["general_components"] == 1
    assert_invariant(result)


def test_closed_tetrahedron_one_sided_scheme_silhouette_is_one():
    light = (2.0, 2.0, 2.0, 1.0)
    result = plain_bake([soup(TETRA_VERTICES, TETRA_FACES)], [light])
    assert side_counters(result) == {(1, 2): 1, (2, 3): 1, (3, 1): 1}
    assert result.volumes[0].stats["schemes"]["one_sided_components"] == 1
    assert result.volumes[0].stats["light_cap_triangles"] == 1  # half the caps: only the lit face
    assert_invariant(result)


def test_light_inside_closed_component_falls_back_to_general():
    result = plain_bake([soup(TETRA_VERTICES, TETRA_FACES)], [(0.1, 0.1, 0.1, 1.0)])
    stats = result.volumes[0].stats["schemes"]
    assert stats == {"one_sided_components": 0, "general_components": 1, "one_sided_triangles": 0,
                     "general_triangles": 4}
    assert_invariant(result)


FIN_VERTICES = np.array([
    [0, 0, 0], [1, 0, 0],  # the shared edge 0-1
    [0.5, 1, 0.2],  # A: (0,1,a) faces the light, traverses 0->1: +1
    [0.5, -1, 0.3],  # B: (1,0,b) faces the light, traverses 1->0: -1
    [0.5, 0.5, -1],  # C: (0,1,c) faces the light, traverses 0->1: +1
    [0.5, -0.3, -1],  # D: (0,1,d) faces away (reversed to 1->0): -1
    [0.5, 0.8, -0.5],  # E: (0,1,e) faces the light, traverses 0->1: +1
], float)
FIN_LIGHT = (0.5, 0.2, 10.0, 1.0)


@pytest.mark.parametrize("fin, expected", [
    ([[0, 1, 2], [1, 0, 3], [0, 1, 4]], 1),  # A + B + C = +1 - 1 + 1
    ([[0, 1, 2], [1, 0, 3], [0, 1, 4], [0, 1, 5]], 0),  # ... + D = 0: no side quad at all
    ([[0, 1, 2], [1, 0, 3], [0, 1, 4], [0, 1, 6]], 2),  # ... + E = +2: one quad of multiplicity 2
])
def test_fin_edges_sum_signed_traversals(fin, expected):
    faces = np.array(fin)
    signs = facing_signs(facing(FIN_VERTICES, faces, np.array(FIN_LIGHT)))
    table = build_edge_table(faces)
    shared = int(np.flatnonzero((table.edges == [0, 1]).all(axis=1))[0])
    assert table.valence[shared] == len(fin)
    assert edge_counters(table, signs)[shared] == expected
    result = plain_bake([soup(FIN_VERTICES, faces)], [FIN_LIGHT])
    counters = side_counters(result)
    if expected == 0:
        assert (0, 1) not in counters and (1, 0) not in counters
    else:
        assert counters[(0, 1)] == expected
    assert_invariant(result)


@pytest.mark.parametrize("policy", ["always", "never"])
def test_edge_rows_hold_two_signed_triangles_and_list_the_fins(policy):
    """The table's edge-major layout by hand, from the kernel and from the reference: a fin's first two
    triangles in its row (t where the triangle runs the edge min -> max, ~t the other way), its third in
    the fin list; an open edge's second entry is NO_TRIANGLE."""
    from svgeom import compiled
    from svgeom.edges import NO_TRIANGLE

    faces = np.array([[0, 1, 2], [1, 0, 3], [0, 1, 4]])  # 0 -> 1, 1 -> 0, 0 -> 1 along edge (0, 1)
    compiled.policy = policy
    try:
        table = build_edge_table(faces)
    finally:
        compiled.policy = "auto"
    rows = {tuple(map(int, edge)): tuple(map(int, row)) for edge, row in zip(table.edges, table.edge_triangles)}
    shared = int(np.flatnonzero((table.edges == [0, 1]).all(axis=1))[0])
    assert rows[(0, 1)] == (0, ~1)
    assert table.fin_edges.tolist() == [shared] and table.fin_triangles.tolist() == [2]
    assert rows[(1, 2)] == (0, NO_TRIANGLE)  # triangle 0 runs 1 -> 2, and nothing else uses the edge
    assert rows[(0, 3)] == (1, NO_TRIANGLE)  # triangle 1 (1, 0, 3) runs 0 -> 3
    assert rows[(1, 3)] == (~1, NO_TRIANGLE)  # and 3 -> 1


def test_flipped_triangles_give_the_same_volumes_as_the_consistent_twin():
    import trimesh

    mesh = trimesh.creation.icosphere(subdivisions=2)
    keep = mesh.vertices[:, 2] < 0.6  # an open cap: general scheme for both twins
    faces = mesh.faces[keep[mesh.faces].all(axis=1)]
    flipped = faces.copy()
    rng = np.random.default_rng(3)
    chosen = rng.random(len(faces)) < 0.4
    flipped[chosen] = flipped[chosen][:, ::-1]
    lights = [(0.4, 0.3, 3.0, 1.0), (0.2, -0.5, 1.0, 0.0)]
    consistent = plain_bake([soup(mesh.vertices, faces)], lights)
    twisted = plain_bake([soup(mesh.vertices, flipped)], lights)
    for a, b in zip(consistent.volumes, twisted.volumes):
        assert side_counters_of(a) == side_counters_of(b)
        assert sorted_caps(a) == sorted_caps(b)


def side_counters_of(volume):
    return {tuple(map(int, e)): int(m) for e, m in zip(volume.side_edges, volume.side_multiplicity)}


def sorted_caps(volume):
    """Caps as cyclically normalised tuples, so equal oriented triangles compare equal."""
    caps = volume.cap_faces
    rolled = [tuple(np.roll(c, -int(np.argmin(c)))) for c in caps.tolist()]
    return sorted(rolled)


def test_closed_mesh_with_flipped_faces_equals_general_scheme_of_twin():
    flipped = TETRA_FACES.copy()
    flipped[1] = flipped[1][::-1]
    light = (2.0, 2.0, 2.0, 1.0)
    twisted = plain_bake([soup(TETRA_VERTICES, flipped)], [light])
    twin = plain_bake([soup(TETRA_VERTICES, TETRA_FACES)], [light], general=True)
    assert twisted.volumes[0].stats["schemes"]["general_components"] == 1  # no longer consistently wound
    assert side_counters_of(twisted.volumes[0]) == side_counters_of(twin.volumes[0])
    assert sorted_caps(twisted.volumes[0]) == sorted_caps(twin.volumes[0])


def test_directional_light_sides_are_triangles_and_dark_caps_vanish():
    result = plain_bake([soup([[0, 0, 0], [1, 0, 0], [0, 1, 0]], [[0, 1, 2]])], [(0.1, 0.2, 1.0, 0.0)])
    volume = result.volumes[0]
    indices, multiplicity, role = volume.per_triangle()
    assert (role == svgeom.SIDE).sum() == 3  # one triangle (a, inf, b) per silhouette edge
    assert (role == svgeom.DARK_CAP).sum() == 0
    assert (role == svgeom.LIGHT_CAP).sum() == 1
    triangles, _, _ = volume.expand()
    at_infinity = triangles[role == svgeom.SIDE][:, 1]
    assert np.all(at_infinity[:, 3] == 0) and np.allclose(at_infinity[:, :3], [-0.1, -0.2, -1.0])
    assert_invariant(result)


def test_edge_on_triangle_casts_nothing():
    result = plain_bake([soup([[0, 0, 0], [1, 0, 0], [0, 1, 0]], [[0, 1, 2]])], [(3.0, 4.0, 0.0, 1.0)])
    volume = result.volumes[0]
    assert len(volume.side_edges) == 0 and volume.stats["casting_triangles"] == 0


def test_stl_soup_counts_change_correctly_after_welding(tmp_path):
    import trimesh

    rng = np.random.default_rng(0)
    corners = TETRA_VERTICES[TETRA_FACES].reshape(-1, 3)
    corners = corners + rng.normal(scale=1e-9, size=corners.shape)  # float noise: no exact duplicates
    path = tmp_path / "tetra.stl"
    trimesh.Trimesh(corners, np.arange(12).reshape(4, 3), process=False).export(str(path))
    light = (2.0, 2.0, 2.0, 1.0)
    unwelded = plain_bake([path], [light], weld_tol=0.0)
    assert unwelded.statistics["intake"]["welded_vertices"] == 12
    assert unwelded.statistics["edges"]["by_valence"] == {"1": 12, "2": 0, ">=3": 0}
    # Four separate triangles: every edge is open, c_e = ±1 on all 12.
    assert sorted(unwelded.volumes[0].side_multiplicity.tolist()) == [1] * 12
    welded = plain_bake([path], [light])
    assert welded.statistics["intake"]["welded_vertices"] == 4
    assert welded.statistics["edges"]["by_valence"] == {"1": 0, "2": 6, ">=3": 0}
    assert sorted(welded.volumes[0].side_multiplicity.tolist()) == [1, 1, 1]  # one-sided: silhouette 1
    general = plain_bake([path], [light], general=True)
    assert sorted(general.volumes[0].side_multiplicity.tolist()) == [2, 2, 2]
    for result in (unwelded, welded, general):
        assert_invariant(result)


@pytest.mark.parametrize("light", [(0.5, 0.0, 0.0, 1.0), (1.0, 0.0, 0.0, 1.0), (0.2, 0.2, 0.0, 1.0)],
                         ids=["on an edge", "on a vertex", "on a face"])
def test_light_on_a_closed_surface_uses_the_general_scheme(light):
    """On the surface the light's winding number is a fraction (dihedral/2π on an edge, the solid angle at
    a vertex, 1/2 on a face): the one-sided scheme would miss shadows there."""
    result = plain_bake([soup(TETRA_VERTICES, TETRA_FACES)], [light])
    assert result.volumes[0].stats["schemes"]["one_sided_components"] == 0
    assert_invariant(result)
    from svgeom.intake import load_scene
    from svgeom.verify import all_agree, verify_bake

    assert all_agree(verify_bake(result, load_scene([soup(TETRA_VERTICES, TETRA_FACES)]), points=400))


def test_no_caps_bake_emits_no_cap_groups_in_memory():
    result = plain_bake([soup(TETRA_VERTICES, TETRA_FACES)], [(2.0, 2.0, 2.0, 1.0)], caps=False)
    volume = result.volumes[0]
    assert {g.role for g in volume.groups} == {svgeom.SIDE}
    assert volume.stats["light_cap_triangles"] == 0 and volume.stats["dark_cap_triangles"] == 0


def surface_lights(vertices, faces, count, seed):
    """Point lights at the float centroids, first vertices and edge midpoints of random faces."""
    rng = np.random.default_rng(seed)
    chosen = faces[rng.choice(len(faces), count, replace=False)]
    corners = vertices[chosen]
    points = np.concatenate([corners.mean(axis=1), corners[:, 0], (corners[:, 0] + corners[:, 1]) / 2])
    return [(*p, 1.0) for p in points]


@pytest.mark.parametrize("mesh", ["spot.obj", "box"])
def test_lights_on_the_surface_of_closed_meshes_are_exact(mesh):
    """A light at a face's float centroid may be a hair inside or outside; the facing test may call the face
    edge-on while the solid angles call the light outside. One-sided is used only where the light is
    provably off the surface, so every such light's bake must satisfy the invariant."""
    import trimesh

    from conftest import MESHES
    from svgeom.intake import load_scene
    from svgeom.verify import all_agree, verify_bake

    source = [MESHES / "spot.obj"] if mesh == "spot.obj" else [trimesh.creation.box([1.0, 0.7, 0.4])]
    scene = load_scene(source)
    for light in surface_lights(scene.vertices, scene.faces, 4 if mesh == "spot.obj" else 6, seed=7):
        result = plain_bake(scene, [light])
        assert all_agree(verify_bake(result, scene, points=150, seed=3)), light
