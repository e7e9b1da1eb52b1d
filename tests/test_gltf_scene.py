"""glTF scenes bring their own lights (KHR_lights_punctual): node transforms applied, point, directional and
spot lights baked without --light, --light adding more, lightless scenes refused in one line."""

import json

import numpy as np
import pytest
import trimesh
from click.testing import CliRunner

import svgeom
from svcli.main import cli
from svgeom.errors import BadInput
from svgeom.gltf_scene import punctual_lights
from svgeom.intake import load_scene
from svgeom.verify import all_agree, verify_bake

SQRT_HALF = float(np.sqrt(0.5))


def write_scene(path, lights, light_nodes):
    """A box over a floor plate as a .gltf (buffers embedded), plus punctual ``lights`` placed by
    ``light_nodes`` (glTF node dicts naming them); one light node is the child of a translated parent."""
    box = trimesh.creation.box([1, 1, 1])
    box.apply_translation([0, 1.0, 0])
    floor = trimesh.creation.box([8, 0.1, 8])
    floor.apply_translation([0, -0.05, 0])
    document = json.loads(trimesh.Scene([box, floor]).export(file_type="gltf", embed_buffers=True)["model.gltf"])
    first = len(document["nodes"])
    document["nodes"].extend(light_nodes)
    document["scenes"][0]["nodes"].extend(i for i, n in enumerate(light_nodes, first) if not n.pop("_child", False))
    document["extensions"] = {"KHR_lights_punctual": {"lights": lights}}
    document["extensionsUsed"] = ["KHR_lights_punctual"]
    path.write_text(json.dumps(document))
    return path


def scene_with_point_and_sun(tmp_path):
    lights = [{"type": "point", "name": "lamp"}, {"type": "directional", "name": "sun"}]
    nodes = [
        {"name": "rig", "translation": [0.5, 0.0, 0.0], "children": [0]},  # index fixed up below
        {"_child": True, "translation": [0.0, 4.0, 0.5], "extensions": {"KHR_lights_punctual": {"light": 0}}},
        # rotated -90° about X: its -Z (the direction of travel) points down, so the sun is straight above
        {"rotation": [-SQRT_HALF, 0.0, 0.0, SQRT_HALF], "extensions": {"KHR_lights_punctual": {"light": 1}}},
    ]
    path = write_scene(tmp_path / "scene.gltf", lights, nodes)
    document = json.loads(path.read_text())
    rig = next(i for i, n in enumerate(document["nodes"]) if n.get("name") == "rig")
    document["nodes"][rig]["children"] = [rig + 1]
    path.write_text(json.dumps(document))
    return path


def test_lights_come_with_their_node_transforms(tmp_path):
    lights = punctual_lights(scene_with_point_and_sun(tmp_path))
    assert len(lights) == 2
    assert np.allclose(lights[0].homogeneous, [0.5, 4.0, 0.5, 1.0])  # the parent's translation applies
    assert np.allclose(lights[1].homogeneous, [0.0, 1.0, 0.0, 0.0], atol=1e-12)
    assert [light.kind for light in lights] == ["point", "directional"] and lights[1].name == "sun"


def test_bake_uses_the_scene_lights_and_adds_given_ones(tmp_path):
    path = scene_with_point_and_sun(tmp_path)
    out = tmp_path / "scene.svb"
    result = CliRunner().invoke(cli, ["bake", str(path), "--light", "2,5,1,1", "-o", str(out)])
    assert result.exit_code == 0, result.output
    bake = svgeom.load_bake(out)
    assert np.allclose([light.homogeneous for light in bake.lights],
                       [[0.5, 4.0, 0.5, 1.0], [0.0, 1.0, 0.0, 0.0], [2.0, 5.0, 1.0, 1.0]], atol=1e-12)
    scene = load_scene([path], weld_tol=bake.parameters["weld_tol"])
    reports = verify_bake(bake, scene, points=300)
    assert all_agree(reports) and all(r["shadowed"] > 0 for r in reports)


def test_one_light_of_each_kind_bakes_three_volumes(tmp_path):
    """A hand-written scene with a point, a directional and a spot light (rotated to shine down, cone
    angles given): three volumes with the right kinds, world positions and cone, and the spot's
    invariant holds inside its cone."""
    lights = [{"type": "point"}, {"type": "directional"},
              {"type": "spot", "name": "torch", "color": [1, 0.5, 0.2], "intensity": 3.0,
               "spot": {"innerConeAngle": 0.2, "outerConeAngle": 0.4}}]
    down = [-SQRT_HALF, 0.0, 0.0, SQRT_HALF]  # -90° about X: the node's -Z points down
    nodes = [{"translation": [0.3, 5.0, 0.2], "extensions": {"KHR_lights_punctual": {"light": 0}}},
             {"rotation": down, "extensions": {"KHR_lights_punctual": {"light": 1}}},
             {"translation": [0.0, 4.0, 0.0], "rotation": down, "extensions": {"KHR_lights_punctual": {"light": 2}}}]
    path = write_scene(tmp_path / "three.gltf", lights, nodes)
    out = tmp_path / "three.svb"
    result = CliRunner().invoke(cli, ["bake", str(path), "-o", str(out)])
    assert result.exit_code == 0, result.output
    bake = svgeom.load_bake(out)
    assert [light.kind for light in bake.lights] == ["point", "directional", "spot"]
    point, sun, spot = bake.lights
    assert np.allclose(point.homogeneous, [0.3, 5.0, 0.2, 1.0]) and np.allclose(sun.homogeneous, [0, 1, 0, 0])
    assert np.allclose(spot.position, [0, 4, 0]) and np.allclose(spot.spot_axis, [0, -1, 0], atol=1e-12)
    assert (spot.inner_cone, spot.outer_cone, spot.name, spot.intensity) == (0.2, 0.4, "torch", 3.0)
    assert spot.color == (1.0, 0.5, 0.2)
    reports = verify_bake(bake, load_scene([path], weld_tol=bake.parameters["weld_tol"]), points=300)
    assert all_agree(reports) and all(r["shadowed"] > 0 for r in reports)


def test_lightless_scenes_and_bad_spots_are_one_line_errors(tmp_path):
    bad = write_scene(tmp_path / "bad.gltf", [{"type": "spot", "name": "torch",
                                                "spot": {"innerConeAngle": 0.5, "outerConeAngle": 0.4}}],
                      [{"translation": [0, 3, 0], "extensions": {"KHR_lights_punctual": {"light": 0}}}])
    with pytest.raises(BadInput, match="torch.*inner cone angle"):
        punctual_lights(bad)
    bare = write_scene(tmp_path / "bare.gltf", [], [])
    for path, message in ((bad, "inner cone angle"), (bare, "no light")):
        result = CliRunner().invoke(cli, ["bake", str(path), "-o", str(tmp_path / "x.svb")])
        assert result.exit_code == 2 and message in result.output and "Traceback" not in result.output
        assert not (tmp_path / "x.svb").exists()


def test_glb_scenes_carry_lights_too(tmp_path):
    """The same lights read from a .glb: its JSON chunk re-packed with the extension added."""
    import struct

    box = trimesh.creation.box([1, 1, 1])
    data = trimesh.Scene([box]).export(file_type="glb")
    length = struct.unpack_from("<I", data, 12)[0]
    document = json.loads(data[20:20 + length])
    rest = data[20 + length:]  # the binary chunk, untouched
    (tmp_path / "plain.glb").write_bytes(data)
    assert punctual_lights(tmp_path / "plain.glb") == []
    document["nodes"].append({"translation": [1, 3, 2], "extensions": {"KHR_lights_punctual": {"light": 0}}})
    document["scenes"][0]["nodes"].append(len(document["nodes"]) - 1)
    document["extensions"] = {"KHR_lights_punctual": {"lights": [{"type": "point"}]}}
    chunk = json.dumps(document).encode()
    chunk += b" " * (-len(chunk) % 4)
    body = struct.pack("<II", len(chunk), 0x4E4F534A) + chunk + rest
    (tmp_path / "lit.glb").write_bytes(b"glTF" + struct.pack("<II", 2, 12 + len(body)) + body)
    assert np.allclose([light.homogeneous for light in punctual_lights(tmp_path / "lit.glb")], [[1, 3, 2, 1]])
    assert len(load_scene([tmp_path / "lit.glb"]).faces) == 12  # trimesh still reads the meshes


def test_a_trimesh_scene_bakes_with_its_node_transforms():
    """An in-memory ``trimesh.Scene`` is flattened like a file's scene (one object per node), not an
    AttributeError; something that is not a mesh is one line."""
    box = trimesh.creation.box([1, 1, 1])
    scene = trimesh.Scene()
    scene.add_geometry(box, node_name="high", transform=trimesh.transformations.translation_matrix([0, 2, 0]))
    scene.add_geometry(trimesh.creation.box([6, 0.1, 6]), node_name="floor")
    bake = svgeom.bake([scene], [(0.3, 6.0, 0.2, 1.0)])
    assert len(bake.object_names) == 2 and bake.vertices[:, 1].max() == pytest.approx(2.5)
    assert bake.volumes[0].stats["silhouette_edges"] > 0
    with pytest.raises(BadInput, match="not a mesh"):
        svgeom.bake([42], [(0.3, 6.0, 0.2, 1.0)])


def test_a_rotated_scaled_parent_moves_lights_and_meshes_alike(tmp_path):
    """A light node under a parent rotated 90° about Y and scaled 2×: the light lands where the parent's
    transform puts the child's origin, as trimesh puts a mesh under the same parent."""
    s = SQRT_HALF
    lights = [{"type": "point"}]
    nodes = [{"name": "parent", "rotation": [0.0, s, 0.0, s], "scale": [2, 2, 2], "translation": [1, 0, 0],
              "children": []},
             {"_child": True, "translation": [1.0, 0.5, 0.0], "extensions": {"KHR_lights_punctual": {"light": 0}}}]
    path = write_scene(tmp_path / "rig.gltf", lights, nodes)
    document = json.loads(path.read_text())
    parent = next(i for i, n in enumerate(document["nodes"]) if n.get("name") == "parent")
    document["nodes"][parent]["children"] = [parent + 1, 0]  # the light and the box mesh node
    document["scenes"][0]["nodes"].remove(0)
    path.write_text(json.dumps(document))
    # rotating (1, 0.5, 0) by 90° about +Y gives (0, 0.5, -1); scaled 2× and moved by (1, 0, 0): (1, 1, -2)
    assert np.allclose([light.homogeneous for light in punctual_lights(path)], [[1.0, 1.0, -2.0, 1.0]])
    box = load_scene([path]).vertices[:8]  # the box (centred at (0, 1, 0), unit) under the same parent
    assert np.allclose(box.mean(axis=0), [1.0, 2.0, 0.0]) and np.allclose(np.ptp(box, axis=0), 2.0)


def test_bake_of_a_trimesh_scene_equals_bake_of_its_glb(tmp_path):
    scene = trimesh.Scene()
    scene.add_geometry(trimesh.creation.icosphere(2), node_name="ball",
                       transform=trimesh.transformations.translation_matrix([0, 1.5, 0]))
    scene.add_geometry(trimesh.creation.box([6, 0.1, 6]), node_name="floor")
    (tmp_path / "scene.glb").write_bytes(scene.export(file_type="glb"))
    light = (0.4, 5.0, 0.3, 1.0)
    from_memory, from_file = svgeom.bake([scene], [light]), svgeom.bake([tmp_path / "scene.glb"], [light])

    def triangles(bake):  # the triangles as coordinates, in an order that does not depend on node order
        corners = np.round(bake.vertices[bake.faces], 6)
        return corners[np.lexsort(corners.reshape(len(corners), -1).T[::-1])]

    assert sorted(n.split(":")[-1] for n in from_memory.object_names) == ["ball", "floor"]
    assert np.array_equal(triangles(from_memory), triangles(from_file))
    a, b = from_memory.volumes[0], from_file.volumes[0]
    assert a.stats["silhouette_edges"] == b.stats["silhouette_edges"] > 0
    assert np.array_equal(np.sort(a.side_multiplicity), np.sort(b.side_multiplicity))
    assert a.casting.sum() == b.casting.sum() and a.flipped.sum() == b.flipped.sum()


def test_render_takes_a_gltf_camera(tmp_path):
    """A camera node two units up and five back, looking along its −Z toward the box: ``--camera`` by name
    and by index gives the same image, an unknown name is one line listing the cameras there are."""
    path = scene_with_point_and_sun(tmp_path)
    document = json.loads(path.read_text())
    document["cameras"] = [{"type": "perspective", "name": "front",
                            "perspective": {"yfov": 0.8, "znear": 0.1, "aspectRatio": 1.5}}]
    document["nodes"].append({"camera": 0, "translation": [0.0, 2.0, 5.0]})
    document["scenes"][0]["nodes"].append(len(document["nodes"]) - 1)
    path.write_text(json.dumps(document))
    from svgeom.gltf_scene import scene_cameras

    (camera,) = scene_cameras(path)
    assert np.allclose(camera.eye, [0, 2, 5]) and np.allclose(camera.target, [0, 2, 4])
    assert camera.fov == pytest.approx(np.degrees(0.8)) and camera.near == 0.1
    bake_file = tmp_path / "scene.svb"
    assert CliRunner().invoke(cli, ["bake", str(path), "-o", str(bake_file)]).exit_code == 0
    images = []
    for which in ("front", "0"):
        out = tmp_path / f"{which}.png"
        result = CliRunner().invoke(cli, ["render", str(bake_file), "--camera", which, "--size", "96x64",
                                          "-o", str(out), "--mask", str(tmp_path / f"{which}.npy"), "--quiet"])
        assert result.exit_code == 0, result.output
        images.append(np.load(tmp_path / f"{which}.npy"))
    assert np.array_equal(*images) and (images[0] != 255).sum() > 1000
    result = CliRunner().invoke(cli, ["render", str(bake_file), "--camera", "back", "-o", str(tmp_path / "x.png")])
    assert result.exit_code == 2 and "0: front" in result.output
