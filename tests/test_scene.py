"""Scene files (svgeom.scene, docs/SCENES.md): round trip, one-line errors per malformed key, transforms,
and the commands that read them (bake --scene, verify --scene, render --scene, demo)."""

import math
import shutil
from pathlib import Path

import numpy as np
import pytest
import trimesh

import svgeom
from conftest import assert_one_line_error
from conftest import run_cli as run
from svgeom.errors import BadInput
from svgeom.scene import read_scene, write_scene

DATA = Path(__file__).resolve().parents[1] / "data"

FULL_SCENE = """
description = "a cow, a box and three lights"

[bake]
cull = false
weld_tol = 1e-5

[render]
size = [64, 48]
camera = "side"
method = "zfail"
backend = "counter"

[[meshes]]
path = "spot.obj"
name = "cow"
translate = [0.0, 0.1, 0.0]
rotate_deg = [0.0, 30.0, 0.0]
scale = 0.8

[[meshes]]
path = "floor.ply"
role = "receiver"
matrix = [1, 0, 0, 0,  0, 1, 0, -0.05,  0, 0, 1, 0,  0, 0, 0, 1]

[[lights]]
kind = "point"
position = [1.6, 2.4, 1.2]
name = "key"

[[lights]]
kind = "directional"
toward = [0.2, 1.0, 0.1]
color = [1.0, 0.9, 0.8]
intensity = 2.5

[[lights]]
kind = "spot"
position = [0.0, 3.0, 0.0]
direction = [0.0, -1.0, 0.1]
outer_cone_deg = 30
inner_cone_deg = 20
range = 20.0

[[cameras]]
name = "front"
eye = [0.0, 1.0, -3.0]
target = [0.0, 0.3, 0.0]

[[cameras]]
name = "side"
eye = [2.5, 1.8, -2.5]
target = [0.0, 0.2, 0.0]
up = [0.0, 1.0, 0.0]
fov = 40
near = 0.05
"""


@pytest.fixture()
def scene_dir(tmp_path):
    for name in ("spot.obj", "floor.ply"):
        shutil.copy(DATA / "meshes" / name, tmp_path / name)
    (tmp_path / "scene.toml").write_text(FULL_SCENE)
    return tmp_path






def test_everything_is_read(scene_dir):
    scene = read_scene(scene_dir / "scene.toml")
    assert [m.role for m in scene.meshes] == ["both", "receiver"] and scene.meshes[0].name == "cow"
    assert Path(scene.meshes[0].path) == scene_dir / "spot.obj"  # relative to the file
    assert [light.kind for light in scene.lights] == ["point", "directional", "spot"]
    assert scene.lights[0].name == "key" and scene.lights[1].intensity == 2.5
    assert scene.lights[2].outer_cone == pytest.approx(math.radians(30)) and scene.lights[2].range == 20.0
    assert scene.camera().name == "side" and scene.camera("0").name == "front" and scene.camera().near == 0.05
    assert scene.render.size == (64, 48) and scene.render.backend == "counter"
    assert scene.options.cull is False and scene.options.clamp is True and scene.options.weld_tol == 1e-5


def test_the_scene_file_round_trips(scene_dir, tmp_path):
    scene = read_scene(scene_dir / "scene.toml")
    write_scene(scene, tmp_path / "again.toml")
    again = read_scene(tmp_path / "again.toml")
    assert again == scene
    assert again.to_toml() == scene.to_toml()


def test_transforms_move_meshes_as_trimesh_does(scene_dir):
    scene = read_scene(scene_dir / "scene.toml")
    loaded = scene.load()
    cow = trimesh.load(scene_dir / "spot.obj", process=False)
    expected = trimesh.transformations.compose_matrix(scale=[0.8] * 3, angles=np.radians([0, 30, 0]),
                                                      translate=[0, 0.1, 0])
    cow.apply_transform(expected)
    mine = loaded.vertices[np.unique(loaded.faces[loaded.object_ids == 0])]
    assert np.allclose([mine.min(axis=0), mine.max(axis=0)], cow.bounds, atol=1e-9)
    assert np.allclose(scene.meshes[0].world, expected)
    floor = loaded.vertices[np.unique(loaded.faces[loaded.object_ids == 1])]
    assert floor[:, 1].max() == pytest.approx(trimesh.load(scene_dir / "floor.ply").vertices[:, 1].max() - 0.05)
    assert loaded.object_names == ["cow", "floor.ply"] and loaded.sources[-1].role == "scene"


BAD_KEYS = [
    ("meshes = []", "", "meshes: the scene needs at least one"),
    ("", "[[meshes]]\nrole = 'both'\n", "meshes[0].path: missing"),
    ("", "[[meshes]]\npath = 'spot.obj'\nrole = 'wall'\n", "meshes[0].role: expected one of"),
    ("", "[[meshes]]\npath = 'spot.obj'\ncolour = 1\n", "meshes[0].colour: unknown key"),
    ("", "[[meshes]]\npath = 'spot.obj'\ntranslate = [1, 2]\n", "meshes[0].translate: expected 3 numbers"),
    ("", "[[meshes]]\npath = 'spot.obj'\nscale = 0\n", "meshes[0].scale: must be finite and non-zero"),
    ("", "[[meshes]]\npath = 'spot.obj'\nmatrix = [1, 0, 0]\n", "meshes[0].matrix: expected 16 numbers"),
    ("", "[[meshes]]\npath = 'spot.obj'\nscale = 2\nmatrix = [1,0,0,0, 0,1,0,0, 0,0,1,0, 0,0,0,1]\n",
     "meshes[0].matrix: give either"),
    ("", "[[meshes]]\npath = 'spot.obj'\n[[lights]]\nkind = 'area'\n", "lights[0].kind: expected one of"),
    ("", "[[meshes]]\npath = 'spot.obj'\n[[lights]]\nkind = 'point'\n", "lights[0].position: missing"),
    ("", "[[meshes]]\npath = 'spot.obj'\n[[lights]]\nkind = 'point'\nposition = [0, 'a', 0]\n",
     "lights[0].position: expected 3 numbers"),
    ("", "[[meshes]]\npath = 'spot.obj'\n[[lights]]\nkind = 'directional'\ntoward = [0, 0, 0]\n",
     "lights[0].toward: must not be zero"),
    ("", "[[meshes]]\npath = 'spot.obj'\n[[lights]]\nkind = 'spot'\nposition = [0, 3, 0]\n"
         "direction = [0, -1, 0]\nouter_cone_deg = 120\n", "lights[0].outer_cone_deg: must be in (0, 90]"),
    ("", "[[meshes]]\npath = 'spot.obj'\n[[lights]]\nkind = 'spot'\nposition = [0, 3, 0]\n"
         "direction = [0, -1, 0]\nouter_cone_deg = 20\ninner_cone_deg = 25\n", "lights[0].inner_cone_deg"),
    ("", "[[meshes]]\npath = 'spot.obj'\n[[lights]]\nkind = 'point'\nposition = [0, 3, 0]\nintensity = -1\n",
     "lights[0].intensity: must be >= 0"),
    ("", "[[meshes]]\npath = 'spot.obj'\n[[cameras]]\neye = [0, 1, 3]\n", "cameras[0].target: missing"),
    ("", "[[meshes]]\npath = 'spot.obj'\n[[cameras]]\neye = [0, 1, 3]\ntarget = [0, 0, 0]\nfov = 200\n",
     "cameras[0].fov: must be in (0, 180)"),
    ("[render]\nsize = [640]\n", "[[meshes]]\npath = 'spot.obj'\n", "render.size: expected [width, height]"),
    ("[render]\ncamera = 'nope'\n", "[[meshes]]\npath = 'spot.obj'\n", "no camera 'nope'"),
    ("[render]\nzoom = 2\n", "[[meshes]]\npath = 'spot.obj'\n", "render.zoom: unknown key"),
    ("[bake]\ncull = 'yes'\n", "[[meshes]]\npath = 'spot.obj'\n", "bake.cull: expected true or false"),
    ("[bake]\nweld_tol = -1.0\n", "[[meshes]]\npath = 'spot.obj'\n", "bake: weld tolerance -1.0"),
    ("lights = 3\n", "[[meshes]]\npath = 'spot.obj'\n", "lights: expected a list"),
    ("title = 'x'\n", "[[meshes]]\npath = 'spot.obj'\n", "title: unknown key"),
    ("meshes = [", "", "not valid TOML"),
]


@pytest.mark.parametrize("head, body, message", BAD_KEYS)
def test_each_malformed_key_is_one_line(scene_dir, head, body, message):
    path = scene_dir / "bad.toml"
    path.write_text(head + "\n" + body)
    with pytest.raises(BadInput) as error:
        read_scene(path)
    assert str(error.value).startswith(f"{path}: ") and message in str(error.value)
    assert "\n" not in str(error.value)


def test_commands_refuse_malformed_scenes_in_one_line(scene_dir, tmp_path):
    bad = scene_dir / "bad.toml"
    bad.write_text("[[meshes]]\npath = 'spot.obj'\n[[lights]]\nkind = 'point'\nposition = [0, 1]\n")
    for args in (("bake", "--scene", bad, "-o", tmp_path / "x.svb"), ("render", "--scene", bad, "-o",
                 tmp_path / "x.png"), ("demo", "--scene", bad, "--out", tmp_path / "out")):
        assert_one_line_error(run(*args), str(bad), "lights[0].position")
    assert not (tmp_path / "x.svb").exists() and not (tmp_path / "x.png").exists()
    assert not (tmp_path / "out").exists()
    assert_one_line_error(run("demo", "--scene", scene_dir / "none.toml"), "no such scene file")


def test_bake_verify_and_render_from_a_scene(scene_dir, tmp_path):
    scene_file = scene_dir / "scene.toml"
    out = tmp_path / "scene.svb"
    result = run("bake", "--scene", scene_file, "--clamp", "--cull", "-o", out)
    assert result.exit_code == 0, result.output
    bake = svgeom.load_bake(out)
    assert len(bake.volumes) == 3 and [light.kind for light in bake.lights] == ["point", "directional", "spot"]
    assert bake.parameters["weld_tol"] == 1e-5  # from the scene's [bake]
    assert bake.parameters["cull"] is True  # the command line overrides it
    assert bake.object_names == ["cow", "floor.ply"] and bake.object_roles.tolist() == [3, 2]
    verified = run("verify", "--bake", out, "--scene", scene_file, "--points", "200")
    assert verified.exit_code == 0, verified.output
    from_file, in_memory = tmp_path / "a.png", tmp_path / "b.png"
    assert run("render", out, "--scene", scene_file, "-o", from_file, "--quiet").exit_code == 0
    rendered = run("render", "--scene", scene_file, "-o", in_memory)  # baked in memory, as the file says
    assert rendered.exit_code == 0, rendered.output
    assert "zfail" in rendered.output and "counter" not in rendered.output.split("frame:")[0]
    from PIL import Image

    for image in (from_file, in_memory):
        assert np.asarray(Image.open(image)).shape[:2] == (48, 64)  # [render].size
    changed = scene_file.read_text().replace("position = [1.6, 2.4, 1.2]", "position = [1.6, 2.5, 1.2]")
    scene_file.write_text(changed)
    assert_one_line_error(run("render", out, "-o", from_file), "changed since it was baked")


def test_render_flags_override_the_scene(scene_dir, tmp_path):
    out = tmp_path / "s.svb"
    assert run("bake", "--scene", scene_dir / "scene.toml", "-o", out).exit_code == 0
    stats = tmp_path / "stats.json"
    result = run("render", out, "--scene", scene_dir / "scene.toml", "--size", "40x30", "--method", "zpass-offset",
                 "--backend", "stencil", "--camera", "front", "-o", tmp_path / "r.png", "--stats", stats)
    assert result.exit_code == 0, result.output
    import json

    data = json.loads(stats.read_text())
    assert data["size"] == [40, 30] and data["backend"] == "stencil"
    assert {light["method"] for light in data["lights"]} == {"zpass-offset"}


def test_the_demo_scene_is_a_scene_file():
    scene = read_scene(DATA / "scenes" / "demo.toml")
    assert [m.role for m in scene.meshes] == ["both", "receiver"] and scene.camera().name == "demo"
    assert np.allclose(scene.lights[0].homogeneous, [1.6, 2.4, 1.2, 1.0])


def test_a_trimesh_scene_bakes_like_its_glb(tmp_path):
    """``bake(trimesh.Scene)`` equals ``bake(path)`` of the same GLB: the same objects (node names kept,
    prefixed by where they came from), the same welded geometry, identical volumes."""
    box = trimesh.creation.box([1, 1, 1])
    scene = trimesh.Scene()
    scene.add_geometry(box, node_name="high", transform=trimesh.transformations.translation_matrix([0.2, 2, 0]))
    scene.add_geometry(trimesh.creation.box([6, 0.1, 6]), node_name="floor")
    scene.export(tmp_path / "scene.glb")
    light = (0.3, 6.0, 0.2, 1.0)
    in_memory = svgeom.bake([trimesh.load(tmp_path / "scene.glb", process=False)], [light])
    from_file = svgeom.bake([tmp_path / "scene.glb"], [light])
    assert [n.split(":", 1)[1] for n in in_memory.object_names] == [n.split(":", 1)[1] for n in from_file.object_names]
    assert sorted(n.split(":", 1)[1] for n in from_file.object_names) == ["floor", "high"]
    assert np.array_equal(in_memory.vertices, from_file.vertices)
    assert np.array_equal(in_memory.faces, from_file.faces)
    a, b = in_memory.volumes[0], from_file.volumes[0]
    assert np.array_equal(a.side_edges, b.side_edges) and np.array_equal(a.casting, b.casting)
    assert a.stats["silhouette_edges"] > 0


def test_bake_takes_a_scene_object(scene_dir):
    """``svgeom.bake(read_scene(...))``: the scene's lights and options, the same bake as the CLI's."""
    scene = read_scene(scene_dir / "scene.toml")
    bake = svgeom.bake(scene, [(0.0, 5.0, 0.0, 1.0)])
    assert [light.kind for light in bake.lights] == ["point", "directional", "spot", "point"]
    assert bake.parameters["cull"] is False and bake.parameters["weld_tol"] == 1e-5
    assert svgeom.bake(scene, cull=True).parameters["cull"] is True
