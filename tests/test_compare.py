"""``svkit compare`` writes the contact sheet and the JSON table; ``svkit render --technique`` and
``--mirror`` write masks with the volumes' meaning; bad options are one-line errors (exit 2)."""

import json

import numpy as np
import pytest
import trimesh
from click.testing import CliRunner
from PIL import Image

import svgeom
from svcli.main import cli

CAMERA = ["--eye", "1.6,2.4,2.4", "--target", "-0.6,0.2,-0.7", "--fov", "50", "--size", "160x120"]


@pytest.fixture(scope="module")
def scene(tmp_path_factory):
    folder = tmp_path_factory.mktemp("compare")
    box = trimesh.creation.box((1, 1, 1))
    box.apply_translation((0, 0.8, 0))
    box.export(folder / "box.ply")
    floor = np.array([[-3, 0, -3], [3, 0, -3], [3, 0, 3], [-3, 0, 3]], float)
    trimesh.Trimesh(floor, [[0, 2, 1], [0, 3, 2]], process=False).export(folder / "floor.ply")
    wall = np.array([[-3, 0, -3.2], [3, 0, -3.2], [3, 2.5, -3.2], [-3, 2.5, -3.2]], float)
    trimesh.Trimesh(wall, [[0, 1, 2], [0, 2, 3]], process=False).export(folder / "wall.ply")
    svgeom.bake([str(folder / n) for n in ("box.ply", "floor.ply", "wall.ply")], [(1.8, 2.6, 1.4, 1)]).save(
        folder / "scene.svb")
    return folder


def run(*args):
    return CliRunner().invoke(cli, [str(a) for a in args], catch_exceptions=False)


def test_compare_writes_sheet_and_json(scene):
    result = run("compare", scene / "scene.svb", *CAMERA, "--sizes", "256,1024", "--pcf", "1,3", "--repeats", 1,
                 "-o", scene / "sheet.png", "--stats", scene / "table.json")
    assert result.exit_code == 0, result.output
    assert "| volumes" in result.output
    report = json.loads((scene / "table.json").read_text())
    labels = [row["label"] for row in report["rows"]]
    assert labels[0] == "volumes" and len(labels) == 5
    volumes = report["rows"][0]
    assert volumes["wrong_outside_band"] == 0
    for row in report["rows"]:
        assert {"wrong_outside_band", "wrong_in_band", "wrong_shadowed", "wrong_lit", "frame_ms"} <= set(row)
    small = next(row for row in report["rows"] if row.get("size") == 256 and row.get("pcf") == 1)
    assert small["wrong_outside_band"] + small["wrong_in_band"] > 0  # a 256² map is visibly coarse
    sheet = Image.open(scene / "sheet.png")
    assert sheet.size[0] >= 4 * 160 and sheet.size[1] >= 2 * 2 * 120  # 6 tiles, 4 per row, image + error map


@pytest.mark.parametrize("extra", [["--technique", "shadowmap", "--shadowmap-size", "512", "--pcf", "3"],
                                   ["--technique", "planar", "--plane", "0,1,0,0"],
                                   ["--mirror", "0,0,1,3.2"],
                                   ["--technique", "shadowmap", "--mirror", "0,0,1,3.2", "--mirror-opacity", "0.5"]])
def test_render_techniques_write_masks(scene, extra):
    out = scene / f"r{abs(hash(tuple(extra)))}"
    out.mkdir()
    result = run("render", scene / "scene.svb", *CAMERA, *extra, "-o", out / "img.png", "--mask", out / "m.npy",
                 "--stats", out / "s.json")
    assert result.exit_code == 0, result.output
    mask = np.load(out / "m.npy")
    assert mask.shape == (120, 160) and set(np.unique(mask)) <= {0, 1, 255} and (mask == 1).sum() > 100
    assert Image.open(out / "img.png").size == (160, 120)
    stats = json.loads((out / "s.json").read_text())
    assert ("mirror" in stats) == ("--mirror" in extra)


@pytest.mark.parametrize("extra, message", [
    (["--technique", "planar"], "needs --plane"),
    (["--technique", "planar", "--plane", "0,1,0,-9"], "no scene triangle"),
    (["--plane", "0,1,0,0"], "--plane applies to --technique planar"),
    (["--bias", "2"], "--bias applies to --technique shadowmap"),
    (["--technique", "shadowmap", "--pcf", "4"], "PCF kernel 4"),
    (["--mirror", "1,2"], "expected four numbers"),
])
def test_render_technique_errors(scene, extra, message):
    result = CliRunner().invoke(cli, ["render", str(scene / "scene.svb"), *CAMERA, *extra, "-o",
                                      str(scene / "bad.png")])
    assert result.exit_code == 2, result.output
    assert message in result.output and "Traceback" not in result.output


def test_compare_bad_sizes(scene):
    result = CliRunner().invoke(cli, ["compare", str(scene / "scene.svb"), *CAMERA, "--sizes", "8", "-o",
                                      str(scene / "x.png")])
    assert result.exit_code == 2 and "shadow map size 8" in result.output
