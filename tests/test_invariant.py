"""The invariant, exactly: winding number of the bake = triangles crossed toward the light; > 0 ⇔ shadowed.

On every shipped mesh and on hypothesis-generated soups, for point lights outside the mesh, inside its
bounding box and nearly in a triangle's plane, and for directional lights; the closedness certificate too.
"""

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

import svgeom
from conftest import SHIPPED_MESHES, soup
from svgeom.intake import load_scene
from svgeom.verify import all_agree, verify_bake


def lights_for(vertices, faces):
    """Outside, inside the bounding box, nearly in a triangle's plane, and directional."""
    low, high = vertices.min(axis=0), vertices.max(axis=0)
    centre, diagonal = (low + high) / 2, float(np.linalg.norm(high - low))
    a, b, c = (vertices[faces[len(faces) // 3, k]] for k in range(3))
    normal = np.cross(b - a, c - a)
    normal /= np.linalg.norm(normal)
    in_plane = (b - a) / np.linalg.norm(b - a)
    grazing = (a + b + c) / 3 + in_plane * 0.4 * diagonal + normal * 1e-7 * diagonal
    return [
        (*(centre + np.array([0.6, 1.1, 0.4]) * diagonal), 1.0),
        (*(low + (high - low) * np.array([0.3, 0.7, 0.45])), 1.0),
        (*grazing, 1.0),
        (0.3, 1.0, 0.2, 0.0),
    ]


@pytest.mark.parametrize("path", SHIPPED_MESHES, ids=lambda p: p.name)
def test_invariant_on_shipped_mesh(path):
    scene = load_scene([path])
    result = svgeom.bake(scene, lights_for(scene.vertices, scene.faces))
    reports = verify_bake(result, scene, points=500, seed=7)
    assert all_agree(reports), reports
    assert reports[0]["shadowed"] > 0  # the sampling really reaches shadowed points
    # Points floating point cannot decide (behind a triangle seen nearly edge-on: light 2) are decided in
    # rational arithmetic, not dropped; only points exactly on a boundary are drawn again.
    assert all(r["resampled"] < 0.05 * r["points"] for r in reports)


@pytest.mark.parametrize("path", [p for p in SHIPPED_MESHES if p.stat().st_size < 1_500_000], ids=lambda p: p.name)
def test_invariant_with_general_scheme_everywhere(path):
    scene = load_scene([path])
    result = svgeom.bake(scene, lights_for(scene.vertices, scene.faces)[:2], general=True)
    assert all(v.stats["schemes"]["one_sided_components"] == 0 for v in result.volumes)
    assert all_agree(verify_bake(result, scene, points=500, seed=8))


coordinates = st.floats(-2.0, 2.0, allow_nan=False, allow_infinity=False, width=32)


@st.composite
def soups(draw):
    """Random triangle soups, with shared vertices, fins, flips and some exact duplicates."""
    n_vertices = draw(st.integers(3, 12))
    vertices = np.array(draw(st.lists(st.tuples(coordinates, coordinates, coordinates),
                                      min_size=n_vertices, max_size=n_vertices)), float)
    n_faces = draw(st.integers(1, 24))
    faces = np.array(draw(st.lists(st.lists(st.integers(0, n_vertices - 1), min_size=3, max_size=3, unique=True),
                                   min_size=n_faces, max_size=n_faces)))
    return vertices, faces


@st.composite
def homogeneous_lights(draw):
    directional = draw(st.booleans())
    xyz = np.array(draw(st.tuples(coordinates, coordinates, coordinates)), float) * 2.0
    if directional and not np.any(xyz):
        xyz = np.array([0.0, 0.0, 1.0])
    return (*xyz, 0.0 if directional else 1.0)


@settings(max_examples=60, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(soups(), homogeneous_lights(), st.booleans())
def test_invariant_on_random_soups(mesh, light, general):
    vertices, faces = mesh
    area = np.linalg.norm(np.cross(vertices[faces[:, 1]] - vertices[faces[:, 0]],
                                   vertices[faces[:, 2]] - vertices[faces[:, 0]]), axis=1)
    if not (area > 1e-3).any():
        return  # every triangle degenerate: intake rightly refuses it (tested elsewhere)
    scene = load_scene([soup(vertices, faces)])
    if np.min(np.linalg.norm(scene.vertices - np.array(light[:3]), axis=1)) < 1e-3 and light[3] == 1.0:
        return  # a point light on a vertex has no extrusion direction there
    result = svgeom.bake(scene, [light], general=general)
    reports = verify_bake(result, scene, points=500, seed=0)
    assert all_agree(reports), reports
