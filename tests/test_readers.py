"""The numpy PLY reader against trimesh, which it stands in front of: identical vertices and triangles on
every shipped PLY and on each encoding, and the files it must leave to trimesh (polygons) left to it."""

import numpy as np
import pytest
import trimesh
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from conftest import MESHES
from svgeom.errors import BadInput
from svgeom.intake import load_objects
from svgeom.readers import read_ply


def trimesh_arrays(path):
    mesh = trimesh.load(str(path), process=False)
    return np.asarray(mesh.vertices, np.float64), np.asarray(mesh.faces)


@pytest.mark.parametrize("name", ["bunny.ply", "cycloidal.ply", "floor.ply"])
def test_shipped_ply_files_read_as_trimesh_reads_them(name):
    [(label, vertices, faces)] = read_ply(MESHES / name)
    expected_vertices, expected_faces = trimesh_arrays(MESHES / name)
    assert label == name and vertices.dtype == np.float64 and faces.dtype == np.int64
    assert np.array_equal(vertices, expected_vertices) and np.array_equal(faces, expected_faces)


@pytest.mark.parametrize("encoding", ["binary", "ascii"])
def test_every_encoding_reads_as_trimesh_reads_it(tmp_path, encoding):
    mesh = trimesh.creation.icosphere(3)
    mesh.vertices += np.random.default_rng(1).normal(0, 1e-3, mesh.vertices.shape)
    path = tmp_path / f"sphere-{encoding}.ply"
    path.write_bytes(trimesh.exchange.ply.export_ply(mesh, encoding=encoding))
    [(_, vertices, faces)] = read_ply(path)
    expected_vertices, expected_faces = trimesh_arrays(path)
    assert np.array_equal(vertices, expected_vertices) and np.array_equal(faces, expected_faces)


def test_big_endian_with_extra_properties(tmp_path):
    header = (b"ply\nformat binary_big_endian 1.0\nelement vertex 3\nproperty double x\nproperty double y\n"
              b"property double z\nproperty uchar red\nelement face 1\nproperty list uchar uint vertex_indices\n"
              b"property float quality\nend_header\n")
    vertex = np.array([(0, 0, 0, 1), (1, 0, 0, 2), (0, 1, 0.5, 3)],
                      dtype=[("x", ">f8"), ("y", ">f8"), ("z", ">f8"), ("red", "u1")])
    face = np.array([(3, (0, 1, 2), 0.5)], dtype=[("n", "u1"), ("i", ">u4", (3,)), ("q", ">f4")])
    path = tmp_path / "big.ply"
    path.write_bytes(header + vertex.tobytes() + face.tobytes())
    [(_, vertices, faces)] = read_ply(path)
    assert np.array_equal(vertices, [[0, 0, 0], [1, 0, 0], [0, 1, 0.5]]) and faces.tolist() == [[0, 1, 2]]
    assert np.array_equal(vertices, trimesh_arrays(path)[0])


def test_polygons_are_left_to_trimesh():
    """plane.ply is one quad: trimesh triangulates it and intake counts it; the reader declines."""
    assert read_ply(MESHES / "plane.ply") is None
    [obj] = load_objects(MESHES / "plane.ply")
    assert len(obj.faces) == 2


def test_a_truncated_binary_file_is_one_clear_error(tmp_path):
    path = tmp_path / "cut.ply"
    path.write_bytes((MESHES / "cycloidal.ply").read_bytes()[:5000])
    with pytest.raises(BadInput, match=r"cut\.ply: cannot read mesh \(the file ends inside its vertex element\)"):
        load_objects(path)
    ascii_path = tmp_path / "cut-ascii.ply"  # an ASCII body cut among the vertices says so too
    ascii_path.write_bytes((MESHES / "bunny.ply").read_bytes()[:3000])
    with pytest.raises(BadInput, match=r"cut-ascii\.ply: cannot read mesh \(the file ends inside its vertex element\)"):
        load_objects(ascii_path)


def handmade_ply(path, vertices, faces, encoding: str, extras: int, face_extras: int):
    """A PLY file written here, not by trimesh: float vertices with ``extras`` float properties after x, y,
    z, and triangles with ``face_extras`` uchar properties after their index list."""
    header = ["ply", f"format {encoding} 1.0", f"element vertex {len(vertices)}", "property float x",
              "property float y", "property float z", *[f"property float extra{k}" for k in range(extras)],
              f"element face {len(faces)}", "property list uchar int vertex_indices",
              *[f"property uchar flag{k}" for k in range(face_extras)], "end_header"]
    vertex = np.zeros(len(vertices), [(n, "<f4") for n in ("x", "y", "z", *[f"e{k}" for k in range(extras)])])
    vertex["x"], vertex["y"], vertex["z"] = vertices.T
    face = np.zeros(len(faces), [("n", "u1"), ("i", "<i4", (3,)), *[(f"f{k}", "u1") for k in range(face_extras)]])
    face["n"], face["i"] = 3, faces
    if encoding == "ascii":
        rows = [" ".join(repr(float(v)) for v in row) for row in vertex.tolist()]
        rows += [" ".join(str(int(v)) for v in (3, *row["i"], *[row[f"f{k}"] for k in range(face_extras)]))
                 for row in face]
        body = ("\n".join(rows) + "\n").encode()
    else:
        body = vertex.tobytes() + face.tobytes()
    path.write_bytes(("\n".join(header) + "\n").encode() + body)
    return path


@settings(max_examples=25, deadline=None, suppress_health_check=[HealthCheck.function_scoped_fixture])
@given(seed=st.integers(0, 2**31), encoding=st.sampled_from(["binary_little_endian", "ascii"]),
       extras=st.integers(0, 2), face_extras=st.integers(0, 2))
def test_random_triangle_soups_read_as_trimesh_reads_them(tmp_path, seed, encoding, extras, face_extras):
    """Random vertices (any sign and magnitude) and triangles, with extra vertex and face properties, in
    either encoding: the numpy reader's arrays are trimesh's."""
    rng = np.random.default_rng(seed)
    vertices = rng.normal(0, 10.0 ** rng.integers(-3, 4), (int(rng.integers(3, 60)), 3)).astype(np.float32)
    faces = rng.integers(0, len(vertices), (int(rng.integers(1, 80)), 3))
    path = handmade_ply(tmp_path / f"soup-{seed}-{encoding}.ply", vertices, faces, encoding, extras, face_extras)
    [(_, read_vertices, read_faces)] = read_ply(path)
    expected_vertices, expected_faces = trimesh_arrays(path)
    assert np.array_equal(read_vertices, expected_vertices) and np.array_equal(read_faces, expected_faces)
    assert np.array_equal(read_vertices, vertices.astype(np.float64)) and np.array_equal(read_faces, faces)


@pytest.mark.parametrize("case", ["cut ascii", "two-corner ascii face", "comment naming end_header",
                                  "duplicate property", "scalar named count", "empty element"])
def test_layouts_the_reader_declines_go_to_trimesh(tmp_path, case):
    """Files the numpy reader must not misread (found in review): it declines them (None) or, for a comment
    that names end_header, reads past it correctly — never a crash."""
    head = "ply\nformat ascii 1.0\n"
    vertex = "element vertex 3\nproperty float x\nproperty float y\nproperty float z\n"
    face = "element face 1\nproperty list uchar int vertex_indices\n"
    body = "0 0 0\n1 0 0\n0 1 0\n3 0 1 2\n"
    text = {
        "cut ascii": head + vertex + face + "end_header\n0 0 0\n1 0 0\n0 1 0\n3 0 1",
        "two-corner ascii face": head + vertex + face + "end_header\n0 0 0\n1 0 0\n0 1 0\n2 0 1\n",
        "comment naming end_header": "ply\nformat ascii 1.0\ncomment the end_header line follows\n" + vertex + face
                                     + "end_header\n" + body,
        "duplicate property": head + vertex + "property float x\n" + face + "end_header\n" + body,
        "scalar named count": head + vertex + face + "property uchar count\nend_header\n"
                              + "0 0 0\n1 0 0\n0 1 0\n3 0 1 2 7\n",
    }.get(case)
    path = tmp_path / "case.ply"
    if case == "empty element":  # binary: a record of no bytes
        path.write_bytes(("ply\nformat binary_little_endian 1.0\n" + vertex + "element nothing 2\n" + face
                          + "end_header\n").encode() + np.array([0, 0, 0, 1, 0, 0, 0, 1, 0], "<f4").tobytes()
                         + bytes([3]) + np.array([0, 1, 2], "<i4").tobytes())
    else:
        path.write_text(text)
    read = read_ply(path)
    if case == "empty element":
        assert read is None or [r.tolist() for r in read[0][1:]] == [[[0, 0, 0], [1, 0, 0], [0, 1, 0]], [[0, 1, 2]]]
    elif case == "comment naming end_header":
        [(_, vertices, faces)] = read
        assert vertices.tolist() == [[0, 0, 0], [1, 0, 0], [0, 1, 0]] and faces.tolist() == [[0, 1, 2]]
    else:
        assert read is None
