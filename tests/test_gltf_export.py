"""svkit's glTF layout (svrender.gltf_export): the Khronos validator finds nothing wrong, and a reader that
knows only docs/FORMAT.md rebuilds exactly the volume svrender draws — positions, points at infinity,
multiplicities, light-cap order — and the lights."""

import json
import struct
import subprocess
from pathlib import Path

import numpy as np
import pytest
import trimesh
from click.testing import CliRunner

import svgeom
from svcli.main import cli
from svgeom.lights import Light
from svrender.drawlist import build_drawlist
from svrender.gltf_export import export_gltf

ROOT = Path(__file__).resolve().parents[1]
MESHES = ROOT / "data" / "meshes"
VALIDATOR = ROOT / "web" / "validate-gltf.mjs"


def validate(path) -> dict:
    """The Khronos glTF validator's issues for ``path`` (npm gltf-validator, installed by ``make test``)."""
    if not (ROOT / "web" / "node_modules" / "gltf-validator").is_dir():
        pytest.fail("npm gltf-validator is missing: run `make web-deps` (make test does)")
    done = subprocess.run(["node", str(VALIDATOR), str(path)], capture_output=True, text=True, timeout=120)
    assert done.returncode == 0, done.stderr
    return json.loads(done.stdout)


def read_glb(path):
    data = Path(path).read_bytes()
    length = struct.unpack_from("<I", data, 12)[0]
    document = json.loads(data[20:20 + length])
    binary = data[20 + length + 8:]
    return document, binary


def accessor(document, binary, index):
    entry = document["accessors"][index]
    view = document["bufferViews"][entry["bufferView"]]
    dtype = np.float32 if entry["componentType"] == 5126 else np.uint32
    width = {"SCALAR": 1, "VEC3": 3}[entry["type"]]
    array = np.frombuffer(binary, dtype, entry["count"] * width, view["byteOffset"])
    return array.reshape(entry["count"], width) if width > 1 else array


def box(path, size, centre):
    mesh = trimesh.creation.box(size)
    mesh.apply_translation(centre)
    mesh.export(path)
    return str(path)


@pytest.fixture(scope="module")
def bakes(tmp_path_factory):
    """A closed mesh with a point and a directional light, an open mesh with a spot, and a caster-only
    cube over a receiver floor (clamped, with a near plane)."""
    folder = tmp_path_factory.mktemp("gltf")
    cube, floor = box(folder / "cube.ply", (0.6, 0.6, 0.6), (0.2, 1.6, 0.1)), box(folder / "floor.ply",
                                                                                    (4, 0.1, 4), (0, -0.05, 0))
    return {
        "spot": svgeom.bake([MESHES / "spot.obj", MESHES / "floor.ply"], [(1.6, 2.4, 1.2, 1), (0.2, 1, 0.1, 0)]),
        "bunny": svgeom.bake([MESHES / "bunny.ply"], [Light.spot((0.1, 0.4, 0.1), (0, -1, 0), 0.6, 0.3)]),
        "near": svgeom.bake([cube, floor], [(0.3, 4.0, 0.2, 1)], roles=["caster", "receiver"]),
    }


@pytest.mark.parametrize("name", ["spot", "bunny", "near"])
def test_the_khronos_validator_reports_nothing(bakes, tmp_path, name):
    for suffix in (".glb", ".gltf"):
        out = tmp_path / f"{name}{suffix}"
        export_gltf(bakes[name], out)
        issues = validate(out)
        assert issues["numErrors"] == 0 and issues["numWarnings"] == 0, issues["messages"][:5]


def _canonical(rows: np.ndarray) -> list[tuple]:
    """Triangles as index triples rotated to start at their smallest index (orientation kept)."""
    rows = np.asarray(rows, np.int64)
    shift = np.argmin(rows, axis=1)
    rotated = np.stack([rows[np.arange(len(rows)), (shift + k) % 3] for k in range(3)], axis=1)
    return sorted(map(tuple, rotated.tolist()))


@pytest.mark.parametrize("name", ["spot", "bunny", "near"])
def test_a_reader_of_the_docs_rebuilds_the_drawn_volume(bakes, tmp_path, name):
    bake = bakes[name]
    out = tmp_path / f"{name}.glb"
    export_gltf(bake, out)
    document, binary = read_glb(out)
    volumes = [m for m in document["meshes"] if m["name"].endswith("volume")]
    assert len(volumes) == len(bake.volumes)
    for index, (mesh, volume) in enumerate(zip(volumes, bake.volumes)):
        extras = mesh["extras"]["svkit"]
        assert extras["vector"] == volume.light.homogeneous.tolist() and extras["kind"] == volume.light.kind
        assert extras["methods"]["zfail"] == ["dark_cap", "light_cap", "side"]
        assert extras["methods"]["zpass"] == ["side"]
        attributes = mesh["primitives"][0]["attributes"]
        position = accessor(document, binary, attributes["POSITION"])
        extrude = accessor(document, binary, attributes["_EXTRUDE"])
        # the docs' vertex rule: finite where _EXTRUDE = 0, else (p · L.w − L.xyz, 0)
        light = np.array(extras["vector"])
        rebuilt = np.where(extrude[:, None] > 0.5, position * light[3] - light[:3], position)
        expected = volume.extended_vertices()
        assert np.array_equal(extrude > 0.5, expected[:, 3] == 0)
        assert np.allclose(rebuilt, expected[:, :3],
                           rtol=1e-6, atol=1e-6 * np.abs(bake.vertices).max())
        drawn = build_drawlist(volume, bake.faces, fans=False)  # the file carries the bake's own caps
        for multiplicity in {r.multiplicity for r in drawn.ranges}:
            mine = []
            for primitive in mesh["primitives"]:
                info = primitive["extras"]["svkit"]
                if info["multiplicity"] != multiplicity:
                    continue
                rows = accessor(document, binary, primitive["indices"]).reshape(-1, 3)
                mine += _canonical(rows[:, [0, 2, 1]] if info["front_face"] == "cw" else rows)
            theirs = []
            for r in drawn.ranges:
                if r.multiplicity == multiplicity:
                    rows = drawn.indices[r.start:r.start + r.count]
                    theirs += _canonical(rows[:, [0, 2, 1]] if r.clockwise else rows)
            assert sorted(mine) == sorted(theirs), (index, multiplicity)
        if name == "near":
            floating = [p for p in mesh["primitives"] if p["extras"]["svkit"]["role"] == "side"]
            assert sum(document["accessors"][p["indices"]]["count"] for p in floating) > 3 * 2 * len(
                volume.side_edges)  # the near plane's floating caps are drawn with the sides


def test_lights_are_khr_lights_punctual(bakes, tmp_path):
    out = tmp_path / "bunny.glb"
    export_gltf(bakes["bunny"], out)
    document, _ = read_glb(out)
    (light,) = document["extensions"]["KHR_lights_punctual"]["lights"]
    assert light["type"] == "spot" and light["spot"] == {"innerConeAngle": 0.3, "outerConeAngle": 0.6}
    out = tmp_path / "again.gltf"
    export_gltf(bakes["bunny"], out)
    from svgeom.gltf_scene import punctual_lights

    (read,) = punctual_lights(out)  # svkit's own glTF reader finds the spot where it was
    assert np.allclose(read.position, [0.1, 0.4, 0.1]) and np.allclose(read.spot_axis, [0, -1, 0], atol=1e-12)
    assert read.outer_cone == 0.6 and read.inner_cone == 0.3


def test_cli_export_is_indexed_by_default_and_finite_on_request(bakes, tmp_path):
    bake_path = tmp_path / "spot.svb"
    bakes["spot"].save(bake_path)
    runner = CliRunner()
    result = runner.invoke(cli, ["export", str(bake_path), "-o", str(tmp_path / "v.glb")])
    assert result.exit_code == 0 and "points at infinity kept" in result.output, result.output
    document, _ = read_glb(tmp_path / "v.glb")
    assert any("_EXTRUDE" in p["attributes"] for m in document["meshes"] for p in m["primitives"])
    finite = runner.invoke(cli, ["export", str(bake_path), "-o", str(tmp_path / "f.glb"), "--finite", "5"])
    assert finite.exit_code == 0, finite.output
    document, _ = read_glb(tmp_path / "f.glb")
    assert not any("_EXTRUDE" in p["attributes"] for m in document["meshes"] for p in m["primitives"])
