"""``svkit render`` / ``svkit verify-render``: outputs, conventions and every error path (one line, exit 2)."""

import json
from pathlib import Path

import numpy as np
import pytest
import trimesh
from click.testing import CliRunner
from PIL import Image

import svgeom
from svcli.main import cli


@pytest.fixture
def scene(tmp_path):
    box = trimesh.creation.box((1, 1, 1))
    box.apply_translation((0, 0.8, 0))
    box.export(tmp_path / "box.ply")
    floor = np.array([[-4, 0, -4], [4, 0, -4], [4, 0, 4], [-4, 0, 4]], float)
    trimesh.Trimesh(floor, [[0, 2, 1], [0, 3, 2]], process=False).export(tmp_path / "floor.ply")
    bake = svgeom.bake([str(tmp_path / "box.ply"), str(tmp_path / "floor.ply")], [(1, 4, 0.5, 1), (-2, 3, 1, 1)])
    bake.save(tmp_path / "scene.svb")
    return tmp_path


def run(*args):
    return CliRunner().invoke(cli, [str(a) for a in args], catch_exceptions=False)


def test_render_writes_image_mask_counts_and_stats(scene):
    out = scene
    result = run("render", out / "scene.svb", "--eye", "3,3,5", "--target", "0,0,0", "--up", "0,1,0", "--fov", 45,
                 "--size", "96x72", "--near", "0.05", "--method", "zfail", "--backend", "stencil",
                 "-o", out / "img.png", "--mask", out / "mask.npy", "--counts", out / "counts.npy",
                 "--stats", out / "stats.json")
    assert result.exit_code == 0, result.output
    assert Image.open(out / "img.png").size == (96, 72)
    mask, counts = np.load(out / "mask.npy"), np.load(out / "counts.npy")
    assert mask.shape == (72, 96) and mask.dtype == np.uint8 and counts.dtype == np.int32
    assert set(np.unique(mask)) <= {0, 1, 255} and (mask == 255).any() and (mask == 1).any()
    assert mask[0, 0] == 255  # row 0 is the top: the sky above the floor's horizon
    stats = json.loads((out / "stats.json").read_text())
    counts_passes = [p for p in stats["passes"] if p["pass"] == "count"]
    assert len(counts_passes) == 2
    for p in counts_passes:
        assert p["method"] == "zfail" and p["draw_calls"] >= 1 and "gpu_ms" in p
        assert p["fill"]["volume_fragments"] > 0 and p["fill"]["count_updates"] > 0
    assert [light["method"] for light in stats["lights"]] == ["zfail", "zfail"]
    assert not list(out.glob(".*.tmp"))  # atomic writes leave no temporaries


def test_render_default_camera_and_counter(scene):
    result = run("render", scene / "scene.svb", "--size", "64x48", "--backend", "counter", "-o", scene / "d.png")
    assert result.exit_code == 0, result.output
    assert "light 0:" in result.output and Image.open(scene / "d.png").size == (64, 48)


def test_verify_render_passes_and_fails(scene):
    args = ["--eye", "3,3,5", "--target", "0,0,0", "--size", "80x60"]
    ok = run("verify-render", scene / "scene.svb", *args, "--json")
    assert ok.exit_code == 0, ok.output
    report = json.loads(ok.output)
    assert report["ok"] and len(report["lights"]) == 2 and report["lights"][0]["compared"] > 1000
    inside = ["--eye", "-0.1,0.15,0", "--target", "3,0,3", "--near", "0.01", "--size", "80x60", "--light", "0"]
    bad = run("verify-render", scene / "scene.svb", *inside, "--method", "zpass")
    assert bad.exit_code == 1 and "FAIL" in bad.output
    good = run("verify-render", scene / "scene.svb", *inside)
    assert good.exit_code == 0 and "OK" in good.output


@pytest.mark.parametrize("extra, message", [
    (["--size", "12by3"], "--size"),
    (["--eye", "1,2"], "--eye"),
    (["--eye", "0,0,0", "--target", "0,0,0"], "coincide"),
    (["--light", "5"], "light index"),
])
def test_bad_arguments_are_one_line_exit_2(scene, extra, message):
    result = run("render", scene / "scene.svb", *extra, "-o", scene / "x.png")
    assert result.exit_code == 2 and message in result.output
    assert "Traceback" not in result.output


def test_changed_or_missing_inputs_are_refused(scene):
    (scene / "box.ply").write_bytes((scene / "box.ply").read_bytes() + b"\n")
    result = run("render", scene / "scene.svb", "--size", "32x24", "-o", scene / "x.png")
    assert result.exit_code == 2 and "changed" in result.output
    missing = run("render", scene / "nothing.svb", "-o", scene / "x.png")
    assert missing.exit_code == 2 and "nothing.svb" in missing.output


def test_zfail_on_a_capsless_bake_is_refused(scene):
    bake = svgeom.bake([str(scene / "box.ply")], [(1, 4, 0.5, 1)], caps=False)
    bake.save(scene / "nocaps.svb")
    result = run("render", scene / "nocaps.svb", "--size", "32x24", "--method", "zfail", "-o", scene / "x.png")
    assert result.exit_code == 2 and "caps" in result.output


def test_label_writes_a_caption_band_only(tmp_path):
    """--label draws text in a band along the top; the rest of the image is the unlabelled render."""
    import numpy as np
    from click.testing import CliRunner
    from PIL import Image

    from svcli.main import cli

    meshes = Path(__file__).resolve().parents[1] / "data" / "meshes"
    bake = tmp_path / "b.svb"
    runner = CliRunner()
    assert runner.invoke(cli, ["bake", str(meshes / "spot.obj"), str(meshes / "floor.ply"), "--light", "1.6,2.4,1.2,1",
                               "-o", str(bake)]).exit_code == 0
    plain, labelled = tmp_path / "plain.png", tmp_path / "label.png"
    assert runner.invoke(cli, ["render", str(bake), "--size", "320x180", "-o", str(plain), "--quiet"]).exit_code == 0
    result = runner.invoke(cli, ["render", str(bake), "--size", "320x180", "-o", str(labelled), "--quiet",
                                 "--label", "auto"])
    assert result.exit_code == 0, result.output
    a, b = np.asarray(Image.open(plain)), np.asarray(Image.open(labelled))
    differs = np.any(a != b, axis=2)
    assert differs[:20].any() and not differs[20:].any()
