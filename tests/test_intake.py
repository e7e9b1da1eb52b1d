"""Mesh intake: formats, scene flattening, welding, degenerate triangles, errors."""

import numpy as np
import pytest
import trimesh

from conftest import MESHES, write_ply
from svgeom.errors import BadInput
from svgeom.intake import load_scene


def test_gltf_scene_is_flattened_with_node_transforms(tmp_path):
    box = trimesh.creation.box()
    scene = trimesh.Scene()
    scene.add_geometry(box, node_name="left", transform=trimesh.transformations.translation_matrix([-3, 0, 0]))
    scene.add_geometry(box, node_name="right", transform=trimesh.transformations.translation_matrix([3, 0, 0]))
    path = tmp_path / "two.glb"
    path.write_bytes(scene.export(file_type="glb"))
    loaded = load_scene([path])
    assert loaded.report.objects == 2 and len(loaded.faces) == 24
    for name, x in (("two.glb:left", -3), ("two.glb:right", 3)):
        object_id = loaded.object_names.index(name)
        corners = loaded.vertices[loaded.faces[loaded.object_ids == object_id]].reshape(-1, 3)
        assert np.allclose(corners[:, 0].mean(), x)


def test_each_file_is_an_object_and_welding_stays_inside_objects(tmp_path):
    quad = [[0, 0, 0], [1, 0, 0], [1, 1, 0], [0, 1, 0]]
    a = write_ply(tmp_path / "a.ply", quad, [[0, 1, 2], [0, 2, 3]])
    b = write_ply(tmp_path / "b.ply", quad, [[0, 1, 2]])  # coincides with a's vertices
    loaded = load_scene([a, b])
    assert loaded.report.objects == 2 and loaded.report.welded_vertices == 4 + 3
    assert set(loaded.faces[loaded.object_ids == 1].ravel()) == {4, 5, 6}


def test_weld_tolerance_is_relative_to_the_diagonal(tmp_path):
    vertices = [[0, 0, 0], [1, 0, 0], [0, 1, 0], [1e-7, 0, 0], [1, 1e-7, 0], [0, 1, 1]]
    path = write_ply(tmp_path / "t.ply", vertices, [[0, 1, 2], [3, 4, 5]])
    assert load_scene([path]).report.welded_vertices == 4  # 1e-7 apart, tolerance 1e-6 * 1.73
    assert load_scene([path], weld_tol=1e-9).report.welded_vertices == 6


def test_collapsed_and_zero_area_triangles_are_dropped_and_counted(tmp_path):
    vertices = [[0, 0, 0], [1, 0, 0], [0, 1, 0], [2, 0, 0], [1e-9, 0, 0]]
    faces = [[0, 1, 2], [0, 1, 3], [0, 4, 2]]  # ok; collinear (zero area); collapses when welded
    loaded = load_scene([write_ply(tmp_path / "d.ply", vertices, faces)], weld_tol=1e-6)
    assert loaded.report.zero_area_triangles == 1 and loaded.report.collapsed_triangles == 1
    assert len(loaded.faces) == 1 and loaded.report.triangles_in == 3


def test_duplicates_are_kept_and_counted():
    loaded = load_scene([MESHES / "bunny.ply"])
    assert loaded.report.duplicate_triangles == 87


def test_spider_soup_welds(tmp_path):
    loaded = load_scene([MESHES / "Spider_binary.stl"])
    assert loaded.report.vertices_in == 4104 and loaded.report.welded_vertices == 722
    assert loaded.report.collapsed_triangles == 56


def test_nan_coordinates_are_an_error(tmp_path):
    path = tmp_path / "nan.obj"
    path.write_text("v 0 0 0\nv 1 0 0\nv 0 nan 0\nf 1 2 3\n")
    with pytest.raises(BadInput, match=r"nan\.obj: .*NaN or Inf"):
        load_scene([path])


def test_empty_mesh_is_an_error(tmp_path):
    path = tmp_path / "empty.obj"
    path.write_text("# nothing here\n")
    with pytest.raises(BadInput, match=r"empty\.obj: .*no triangles"):
        load_scene([path])


def test_unreadable_file_is_an_error(tmp_path):
    path = tmp_path / "junk.ply"
    path.write_bytes(b"ply\nformat nonsense\n\x00\x01")
    with pytest.raises(BadInput, match=r"junk\.ply: "):
        load_scene([path])


def test_missing_file_is_an_error(tmp_path):
    with pytest.raises(BadInput, match="no such file"):
        load_scene([tmp_path / "nope.stl"])


def test_all_degenerate_is_an_error(tmp_path):
    path = write_ply(tmp_path / "flat.ply", [[0, 0, 0], [1, 0, 0], [2, 0, 0]], [[0, 1, 2]])
    with pytest.raises(BadInput, match="degenerate"):
        load_scene([path])
