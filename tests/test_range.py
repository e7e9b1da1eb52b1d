"""The numeric range svkit is exact in: inputs outside it are refused with one line, inputs inside it at
its extremes bake and verify exactly."""

import numpy as np
import pytest
from hypothesis import HealthCheck, example, given, settings
from hypothesis import strategies as st

import svgeom
from conftest import TETRA_FACES, TETRA_VERTICES, soup
from svgeom.intake import load_scene
from svgeom.verify import all_agree, verify_bake


@pytest.mark.parametrize("scale, offset, message", [
    (1e60, 0.0, r"larger than 1e\+50"),
    (1e-60, 0.0, "across"),
    (1e-3, 1e10, "across"),
], ids=["huge coordinates", "tiny scene", "small scene far from the origin"])
def test_scenes_outside_the_range_are_refused(scale, offset, message):
    with pytest.raises(svgeom.BadInput, match=message):
        load_scene([soup(TETRA_VERTICES * scale + offset, TETRA_FACES)])


@pytest.mark.parametrize("light", [(0, 0, 1e-200, 0), (1e60, 0, 0, 1)], ids=["tiny direction", "far position"])
def test_lights_outside_the_range_are_refused(light):
    with pytest.raises(svgeom.BadInput):
        svgeom.bake([soup(TETRA_VERTICES, TETRA_FACES)], [light])


@settings(max_examples=12, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(scale_exponent=st.floats(-6, 12), distance_exponent=st.floats(2, 6), seed=st.integers(0, 2**16))
@example(scale_exponent=-6.0, distance_exponent=6.0, seed=0)
@example(scale_exponent=12.0, distance_exponent=6.0, seed=0)
@example(scale_exponent=12.0, distance_exponent=2.0, seed=0)
def test_tiny_and_huge_scenes_with_far_lights_verify(scale_exponent, distance_exponent, seed):
    """A tetrahedron over a floor plate at 1e-6 … 1e12 units, lit from 1e2 … 1e6 times its size: the
    bake (culled and clamped) satisfies the invariant at every sampled point, and the check compared
    enough points to mean something."""
    scale, distance = 10.0 ** scale_exponent, 10.0 ** distance_exponent
    rng = np.random.default_rng(seed)
    floor = np.array([[-3, -0.5, -3], [3, -0.5, -3], [3, -0.5, 3], [-3, -0.5, 3]], float)
    meshes = [soup(TETRA_VERTICES * scale, TETRA_FACES), soup(floor * scale, [[0, 2, 1], [0, 3, 2]])]
    direction = np.array([rng.uniform(-0.5, 0.5), 1.0, rng.uniform(-0.5, 0.5)])
    light = (*(direction * distance * scale), 1.0)
    scene = load_scene(meshes)
    result = svgeom.bake(scene, [light, (0.3, 1.0, 0.2, 0.0)])
    assert all(v.stats["silhouette_edges"] > 0 for v in result.volumes)
    reports = verify_bake(result, scene, points=200, seed=5)
    assert all_agree(reports)
    assert all(r["shadowed"] >= 20 and r["resampled"] <= r["points"] // 2 for r in reports), reports  # not vacuous


def test_a_check_that_compares_nothing_fails():
    base = {"light": 0, "open_edges": 0, "points": 100, "resampled": 0, "shadowed": 0, "count_mismatches": 0,
            "shadow_mismatches": 0, "negative": 0}
    assert all_agree([{**base, "compared": 100}])
    assert not all_agree([{**base, "compared": 0}])
    assert not all_agree([])


def test_verify_render_fails_when_no_pixel_is_compared(tmp_path):
    """The eye inside a closed box sees only back faces: nothing to compare, so the check must fail."""
    import trimesh
    from click.testing import CliRunner

    from svcli.main import cli

    trimesh.creation.box((2, 2, 2)).export(tmp_path / "box.ply")
    bake = tmp_path / "box.svb"
    runner = CliRunner()
    assert runner.invoke(cli, ["bake", str(tmp_path / "box.ply"), "--light", "3,4,5,1", "-o", str(bake)]).exit_code == 0
    result = runner.invoke(cli, ["verify-render", str(bake), "--size", "32x24", "--eye", "0,0,0", "--target", "1,0,0"])
    assert result.exit_code == 1 and "no pixel to compare" in result.output


def test_far_point_light_with_clamping_renders_exactly():
    """A light 3·10⁵ scene sizes away: the clamped far vertices come from float64 positions, not from a
    float32 ray-plane intersection on the GPU (which cancelled and put 83 pixels of this view wrong)."""
    from conftest import MESHES
    from svrender import Camera
    from svrender.verify import verify_render

    bake = svgeom.bake([MESHES / "spot.obj", MESHES / "floor.ply"], [(3e5, 6e5, 2e5, 1.0)])
    assert bake.volumes[0].stats["reduction"]["clamped_casters"] >= 1
    camera = Camera((1.2, 1.5, -3.2), (-0.4, -0.4, -0.2), (0, 1, 0), 45, 160, 120)
    report = verify_render(bake, camera, "auto", "stencil")
    assert report["ok"] and report["compared"] > 5000, report


def test_far_lights_raise_no_false_alarms():
    """Lights 10⁴–10⁵·⁵ scene sizes away: the ground truth's light-cone planes are taken at each edge, so
    points near a cone boundary are not put on the wrong side by the long vectors to the light (before,
    several of these bakes — right by exact arithmetic — failed verify)."""
    from conftest import MESHES

    scene = load_scene([MESHES / "spot.obj", MESHES / "floor.ply"])
    rng = np.random.default_rng(0)
    for k in range(4):
        distance = 10 ** rng.uniform(4, 5.5)
        direction = rng.normal(size=3)
        direction[1] = abs(direction[1]) + 0.3
        light = (*(direction / np.linalg.norm(direction) * distance), 1.0)
        result = svgeom.bake(scene, [light], cull=False, clamp=False)
        assert all_agree(verify_bake(result, scene, points=300, seed=k)), light
