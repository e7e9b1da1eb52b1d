"""The web viewer against svkit and against ray casting: headless Chromium (WebGL2 on SwiftShader) draws
the shadow mask of the demo scene and of the renderer's hard cases through svkit-three.js, and it must
equal ray casting outside the 1-px boundary band, and svkit's own render there."""

from pathlib import Path

import numpy as np
import pytest
from click.testing import CliRunner

import svgeom
from svcli.main import cli
from svrender import Camera
from svrender.renderer import render
from svrender.verify import compare, ground_truth
from svrender.webviewer import browser_mask, chromium_path, viewer_summary, write_viewer
from test_render_cases import CASES

DATA = Path(__file__).resolve().parents[1] / "data"
BROWSER_CASES = ["open_bunny", "fins_spider", "soup_multibody", "eye_inside_volume", "directional"]


@pytest.fixture(scope="module")
def demo_bake(tmp_path_factory):
    return svgeom.bake([DATA / "meshes" / "spot.obj", DATA / "meshes" / "floor.ply"], [(1.6, 2.4, 1.2, 1.0)])


def check_in_browser(bake, camera, folder, light=0):
    write_viewer(bake, folder, camera)
    mask, info = browser_mask(folder, camera, light)
    truth = ground_truth(bake, camera, light)
    report = compare(mask, truth)
    assert info["stencilBits"] == 8
    assert report["compared"] > 0 and report["shadowed"] > 20, report
    assert report["mismatches"] == 0, report
    svkit = render(bake, camera, "zfail", lights=[light]).mask
    assert np.array_equal(svkit[~truth.band], mask[~truth.band])
    return report


def test_chromium_is_there():
    assert Path(chromium_path()).exists()


def test_demo_scene_in_the_browser(demo_bake, tmp_path):
    camera = Camera((1.2, 1.5, -3.2), (-0.4, -0.4, -0.2), (0, 1, 0), 40, 160, 90)
    check_in_browser(demo_bake, camera, tmp_path / "viewer")


@pytest.mark.parametrize("name", BROWSER_CASES)
def test_hard_cases_in_the_browser(name, tmp_path):
    build, lights, camera, _ = CASES[name]
    folder = tmp_path / name
    folder.mkdir()
    bake = svgeom.bake([str(p) for p in build(folder)], lights)
    check_in_browser(bake, camera, tmp_path / f"{name}-viewer")  # the renderer suite's own view, 160×120


def test_web_writes_a_self_contained_viewer(demo_bake, tmp_path):
    bake_path = tmp_path / "demo.svb"
    demo_bake.save(bake_path)
    out = tmp_path / "site"
    result = CliRunner().invoke(cli, ["web", str(bake_path), "-o", str(out)])
    assert result.exit_code == 0, result.output
    files = viewer_summary(out)["files"]
    for needed in ("index.html", "viewer.js", "svkit-three.js", "scene.glb", "vendor/three/LICENSE",
                   "vendor/three/build/three.module.js", "vendor/three/examples/jsm/loaders/GLTFLoader.js"):
        assert needed in files
    assert "MIT" in (out / "vendor" / "three" / "LICENSE").read_text()
    again = CliRunner().invoke(cli, ["web", str(bake_path), "-o", str(out)])
    assert again.exit_code == 2 and "not an empty directory" in again.output  # nothing is overwritten


def test_web_check_writes_the_mask_and_passes(demo_bake, tmp_path):
    bake_path = tmp_path / "demo.svb"
    demo_bake.save(bake_path)
    mask = tmp_path / "mask.npy"
    result = CliRunner().invoke(cli, ["web-check", str(bake_path), "--size", "80x60", "--mask", str(mask)])
    assert result.exit_code == 0 and "OK" in result.output, result.output
    loaded = np.load(mask)
    assert loaded.shape == (60, 80) and set(np.unique(loaded)) <= {0, 1, 255} and (loaded == 1).any()


def test_the_vendored_three_is_the_pinned_npm_package():
    """The viewer's three.js files are byte for byte those of npm ``three`` at the version web/package.json
    pins (``make vendor-three`` copies them)."""
    import json

    root = Path(__file__).resolve().parents[1]
    package = root / "web" / "node_modules" / "three"
    pinned = json.loads((root / "web" / "package.json").read_text())["dependencies"]["three"]
    assert json.loads((package / "package.json").read_text())["version"] == pinned
    vendor = root / "src" / "svrender" / "web" / "vendor" / "three"
    files = [p.relative_to(vendor) for p in vendor.rglob("*") if p.is_file()]
    assert len(files) == 7
    for name in files:
        assert (vendor / name).read_bytes() == (package / name).read_bytes(), name
