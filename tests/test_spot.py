"""Spot lights end to end: the Light type's cone, culling by the cone, the invariant inside it, renders of
every technique against ray casting (shadows inside the cone, no light outside it), the v2 file."""

import json
import math
import zlib
from functools import cache

import numpy as np
import pytest
import trimesh
from click.testing import CliRunner

import svgeom
from svcli.main import cli
from svgeom import bakefile
from svgeom.errors import BadInput
from svgeom.intake import load_scene
from svgeom.lights import Light
from svgeom.verify import all_agree, verify_bake
from svrender import Camera
from svrender.compare import render_technique
from svrender.renderer import Renderer
from svrender.shadowmap import plan_views
from svrender.verify import LIT, OUTSIDE_CONE, SHADOWED, compare, ground_truth, verify_render

SPOT = Light.spot((0.0, 4.0, 0.0), (0.0, -1.0, 0.1), math.radians(20), math.radians(12))
CAMERA = Camera((2.5, 4.5, 3.5), (0.0, 0.0, 0.0), (0, 1, 0), 55, 72, 60)


def scene_files(directory):
    """A floor, a box under the spot and a box far outside its cone."""
    floor = trimesh.creation.box((8, 0.1, 8))
    floor.apply_translation((0, -0.05, 0))
    near = trimesh.creation.box((0.6, 0.6, 0.6))
    near.apply_translation((0.1, 1.0, 0.0))
    far = trimesh.creation.box((0.6, 0.6, 0.6))
    far.apply_translation((3.0, 1.0, 3.0))
    paths = []
    for name, mesh in (("floor", floor), ("near", near), ("far", far)):
        mesh.export(directory / f"{name}.ply")
        paths.append(str(directory / f"{name}.ply"))
    return paths


@pytest.fixture(scope="module")
def paths(tmp_path_factory):
    return scene_files(tmp_path_factory.mktemp("spot"))


@cache
def _bake(paths, light=SPOT, **options):
    return svgeom.bake(list(paths), [light], **options)


def test_spot_strings_and_bad_cones():
    spot = Light.parse_spot("0,4,0,0,-2,0,30,10")
    assert spot.kind == "spot" and np.allclose(spot.spot_axis, [0, -1, 0])
    assert spot.outer_cone == pytest.approx(math.radians(30)) and spot.inner_cone == pytest.approx(math.radians(10))
    assert Light.parse_spot("0,4,0,0,-1,0,30").inner_cone == 0.0
    for text, message in (("0,4,0,0,-1,0", "expected X,Y,Z"), ("0,4,0,0,0,0,30", "must not be zero"),
                          ("0,4,0,0,-1,0,95", "outer cone angle"), ("0,4,0,0,-1,0,0", "outer cone angle"),
                          ("0,4,0,0,-1,0,20,20", "inner cone angle"), ("0,4,0,0,-1,0,20,-1", "inner cone angle")):
        with pytest.raises(BadInput, match=message):
            Light.parse_spot(text)
    with pytest.raises(BadInput, match="needs a position"):
        Light((0, 1, 0, 0), spot_axis=(0, -1, 0), outer_cone=0.3)


def test_cone_factor_is_khr_lights_punctual_falloff():
    """1 inside the inner cone, 0 outside the outer one, and KHR's smoothstep-free square in between."""
    spot = Light.spot((0, 0, 0), (0, 0, -1), 0.5, 0.25)
    angles = np.array([0.0, 0.2, 0.3, 0.4, 0.49, 0.51, 1.0])
    points = np.stack([np.sin(angles), np.zeros_like(angles), -np.cos(angles)], axis=1) * 3.0
    scale = 1 / (math.cos(0.25) - math.cos(0.5))
    expected = np.clip(np.cos(angles) * scale - math.cos(0.5) * scale, 0, 1) ** 2
    assert np.allclose(spot.cone_factor(points), expected)
    assert spot.cone_factor(points)[0] == 1.0 and spot.cone_factor(points)[-1] == 0.0
    assert list(spot.in_cone(points)) == [True] * 5 + [False] * 2
    assert np.all(Light((1, 2, 3, 1)).cone_factor(points) == 1.0)


def test_box_cone_test_is_conservative():
    """No box holding a point inside the cone is ever said to miss it; boxes well outside are culled."""
    rng = np.random.default_rng(4)
    spot = Light.spot((0.2, 0.0, -0.1), (0.3, 0.2, 1.0), 0.4)
    low = rng.uniform(-4, 4, (400, 3))
    boxes = np.stack([low, low + rng.uniform(0.05, 1.5, (400, 3))], axis=1)
    meets = spot.boxes_meet_cone(boxes)
    for box, verdict in zip(boxes, meets):
        samples = box[0] + rng.random((300, 3)) * (box[1] - box[0])
        if spot.in_cone(samples).any():
            assert verdict, box
    assert 0 < meets.sum() < len(boxes)
    behind = np.array([[[-0.5, -0.5, -3.0], [0.5, 0.5, -2.0]]])
    assert not spot.boxes_meet_cone(behind)[0]
    around_apex = np.array([[[-0.1, -0.1, -0.3], [0.5, 0.5, 0.1]]])
    assert spot.boxes_meet_cone(around_apex)[0]


def test_a_spot_culls_the_caster_its_cone_misses(paths):
    bake = _bake(tuple(paths))
    volume = bake.volumes[0]
    assert volume.stats["reduction"]["culled_by_cone"] == 1
    far_object = bake.object_names.index(next(n for n in bake.object_names if "far" in n))
    assert not volume.casting[bake.object_ids == far_object].any()
    as_point = _bake(tuple(paths), Light.point(SPOT.position))
    assert as_point.volumes[0].casting[as_point.object_ids == far_object].any()
    plain = _bake(tuple(paths), cull=False, clamp=False)
    assert plain.volumes[0].casting[plain.object_ids == far_object].any()  # --no-cull: the point light's volume


@pytest.mark.parametrize("reduced", [True, False])
def test_spot_invariant_inside_the_cone(paths, reduced):
    bake = _bake(tuple(paths), cull=reduced, clamp=reduced)
    reports = verify_bake(bake, load_scene(paths, weld_tol=bake.parameters["weld_tol"]), points=400)
    assert all_agree(reports) and reports[0]["shadowed"] > 0 and reports[0]["compared"] > 100


@pytest.mark.parametrize("method,backend", [("zpass", "stencil"), ("zfail", "stencil"),
                                            ("zpass-offset", "stencil"), ("zfail", "counter"),
                                            ("auto", "counter")])
def test_spot_renders_agree_with_ray_casting(paths, method, backend):
    report = verify_render(_bake(tuple(paths)), CAMERA, method, backend)
    entry = report["lights"][0]
    assert report["ok"], entry
    assert entry["shadowed"] > 0 and entry["outside_cone"] > 0 and entry["lit_outside_cone"] == 0


def test_light_outside_the_cone_is_caught(paths, monkeypatch):
    """A lit pass that ignored the cone would light the whole floor: verify-render must fail then."""
    monkeypatch.setattr(Light, "cone_uniforms", lambda self: (0.0, 0.0, 1.0, 0.0, 1.0))
    report = verify_render(_bake(tuple(paths)), CAMERA, "zfail")
    assert not report["ok"] and report["lights"][0]["lit_outside_cone"] > 0


def _outside_unlit_and_inside_right(bake, result, tolerance):
    truth = ground_truth(bake, CAMERA)
    outside = (truth.classes == OUTSIDE_CONE) & ~truth.band
    with Renderer(bake) as renderer:
        ambient = renderer.render(CAMERA, lights=[], measure=False).image
    assert outside.sum() > 0 and not np.any(result.image[outside] != ambient[outside])
    report = compare(result.mask, truth)
    inside = ((truth.classes == LIT) | (truth.classes == SHADOWED)) & ~truth.band
    assert report["compared"] == inside.sum() > 0 and report["shadowed"] > 0
    assert report["mismatches"] <= tolerance * report["compared"], report


def test_spot_shadow_maps_cover_the_cone(paths):
    bake = _bake(tuple(paths))
    plan = plan_views(bake.vertices, np.asarray(bake.faces), bake.volumes[0].light, 512)
    assert plan["kind"] == "perspective" and np.allclose(plan["views"][0]["axis"], SPOT.spot_axis)
    with Renderer(bake) as renderer:
        result = render_technique(renderer, CAMERA, "shadowmap", size=512)
    _outside_unlit_and_inside_right(bake, result, 0.03)


def test_spot_planar_shadows(paths):
    bake = _bake(tuple(paths))
    with Renderer(bake) as renderer:
        result = render_technique(renderer, CAMERA, "planar", plane=(0.0, 1.0, 0.0, 0.0))
    _outside_unlit_and_inside_right(bake, result, 0.05)


def _as_format_1(path):
    """Rewrite a bake file as format 1 wrote it: version 1, lights as bare 4-vectors."""
    data = path.read_bytes()
    length = int(np.frombuffer(data, "<u8", 1, 12)[0])
    header = json.loads(data[24:24 + length])
    header["version"] = 1
    header["lights"] = [{k: v for k, v in entry.items() if k in ("light", "has_caps", "side_runs", "groups",
                                                                  "statistics")} for entry in header["lights"]]
    encoded = json.dumps(header, separators=(",", ":")).encode()
    encoded += b" " * ((-(len(encoded) + 24)) % 8)
    preamble = (bakefile.MAGIC + np.uint32(1).astype("<u4").tobytes() + np.uint64(len(encoded)).astype("<u8").tobytes()
                + np.uint32(zlib.crc32(encoded)).astype("<u4").tobytes())
    path.write_bytes(preamble + encoded + data[24 + length:])


def test_format_2_keeps_the_cone_and_format_1_still_loads(paths, tmp_path):
    bake = svgeom.bake(paths, [SPOT, (0.5, 5.0, 0.5, 1.0)])
    bake.save(tmp_path / "v2.svb")
    loaded = svgeom.load_bake(tmp_path / "v2.svb")
    assert loaded.lights == bake.lights and loaded.lights[0].kind == "spot"
    assert loaded.lights[0].outer_cone == SPOT.outer_cone
    point_only = svgeom.bake(paths, [(0.5, 5.0, 0.5, 1.0), (0.0, 1.0, 0.2, 0.0)])
    point_only.save(tmp_path / "v1.svb")
    _as_format_1(tmp_path / "v1.svb")
    old = svgeom.load_bake(tmp_path / "v1.svb")
    assert [light.kind for light in old.lights] == ["point", "directional"]
    assert all(np.array_equal(a.side_edges, b.side_edges) for a, b in zip(old.volumes, point_only.volumes))


def test_cli_bakes_and_shows_spots(paths, tmp_path):
    out = tmp_path / "s.svb"
    runner = CliRunner()
    result = runner.invoke(cli, ["bake", *paths, "--spot", "0,4,0,0,-1,0.1,20,12", "-o", str(out)])
    assert result.exit_code == 0, result.output
    assert "spot 0,4,0,1" in result.output and "outside the spot's cone" in result.output
    shown = runner.invoke(cli, ["inspect", str(out)])
    assert shown.exit_code == 0 and "(spot)" in shown.output
    bad = runner.invoke(cli, ["bake", *paths, "--spot", "0,4,0,0,-1,0,120", "-o", str(tmp_path / "x.svb")])
    assert bad.exit_code == 2 and "outer cone angle" in bad.output and "Traceback" not in bad.output
    assert not (tmp_path / "x.svb").exists()
