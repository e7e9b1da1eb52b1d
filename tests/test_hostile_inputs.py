"""Hostile inputs get one line and exit 2: a binary STL with a wrong count, a glTF buffer that is a FIFO,
a GLB that instances one mesh past --max-triangles, and no warning noise before the line."""

import json
import os

import numpy as np
import trimesh

from conftest import MESHES
from test_cli import assert_one_line_error, run


def test_binary_stl_with_a_wrong_count_says_so(tmp_path):
    data = (MESHES / "Spider_binary.stl").read_bytes()
    broken = tmp_path / "broken.stl"
    broken.write_bytes(data[:80] + np.uint32(10**6).tobytes() + data[84:])
    assert_one_line_error(run("bake", broken, "--light", "1,2,3,1", "-o", tmp_path / "b.svb"),
                          "declares 1000000 triangles")


def test_gltf_buffer_that_is_a_fifo_is_refused_without_reading(tmp_path):
    os.mkfifo(tmp_path / "data.bin")
    document = {"asset": {"version": "2.0"}, "buffers": [{"uri": "data.bin", "byteLength": 36}]}
    (tmp_path / "scene.gltf").write_text(json.dumps(document))
    assert_one_line_error(run("bake", tmp_path / "scene.gltf", "--light", "1,2,3,1", "-o", tmp_path / "b.svb"),
                          "not a regular file")


def test_instancing_past_the_triangle_limit_is_refused_before_expanding(tmp_path):
    scene = trimesh.Scene()
    box = trimesh.creation.box()
    for k in range(300):
        scene.add_geometry(box, node_name=f"n{k}", geom_name="box",
                           transform=trimesh.transformations.translation_matrix([2.0 * k, 0, 0]))
    scene.export(tmp_path / "many.glb")
    result = run("bake", tmp_path / "many.glb", "--light", "1,2,3,1", "-o", tmp_path / "b.svb",
                 "--max-triangles", "1000")
    assert_one_line_error(result, "expand to 3600 triangles", "--max-triangles")
    assert run("bake", tmp_path / "many.glb", "--light", "1,2,3,1", "-o", tmp_path / "b.svb").exit_code == 0


def test_no_warning_noise_before_the_error(tmp_path):
    box = trimesh.creation.box()
    vertices = np.array(box.vertices) * 1e60
    path = tmp_path / "huge.obj"
    path.write_text("".join(f"v {x:.6e} {y:.6e} {z:.6e}\n" for x, y, z in vertices)
                    + "".join(f"f {a + 1} {b + 1} {c + 1}\n" for a, b, c in box.faces))
    assert_one_line_error(run("bake", path, "--light", "1,2,3,1", "-o", tmp_path / "b.svb"), "larger than")


def test_polygons_split_into_fans_are_reported(tmp_path):
    """A non-convex pentagon and a quad in an OBJ: both are fan-triangulated by the reader; the bake table
    says how many polygons were."""
    path = tmp_path / "polygons.obj"
    path.write_text("v 0 0 0\nv 2 0 0\nv 2 2 0\nv 1 0.5 0\nv 0 2 0\nv 3 0 1\nv 4 0 1\nv 4 1 1\nv 3 1 1\n"
                    "f 1 2 3 4 5\nf 6 7 8 9\nf 1 2 6\n")
    result = run("bake", path, "--light", "1,2,3,1", "-o", tmp_path / "p.svb")
    assert result.exit_code == 0, result.output
    line = next(row for row in result.output.splitlines() if row.startswith("polygons of 4+ corners"))
    assert line.split()[-2:] == ["2", "(1)"]  # the pentagon (a reflex corner at vertex 4) is the non-convex one
