"""The svkit command end to end: every geometry command and every error path."""

import json
import subprocess
import sys
from dataclasses import replace

import numpy as np
import pytest

import svgeom
from conftest import MESHES, assert_one_line_error
from conftest import run_cli as run

SPOT = str(MESHES / "spot.obj")
PLANE = str(MESHES / "plane.ply")




@pytest.fixture(scope="module")
def spot_bake(tmp_path_factory):
    out = tmp_path_factory.mktemp("bake") / "spot.svb"
    result = run("bake", SPOT, "--light", "1,2,3,1", "--light", "0.2,1,0.1,0", "-o", out)
    assert result.exit_code == 0, result.output
    return out




def test_bake_prints_the_table(spot_bake):
    result = run("bake", SPOT, "--light", "1,2,3,1", "-o", spot_bake.parent / "again.svb")
    for label in ("triangles in", "vertices in / welded", "dropped triangles", "edges (valence 1 / 2 / >=3)",
                  "silhouette edges kept", "side quads", "cap triangles", "multiplicity histogram", "time"):
        assert label in result.output


def test_bake_json(tmp_path):
    result = run("bake", SPOT, "--light", "1,2,3,1", "-o", tmp_path / "s.svb", "--json", "--no-caps")
    data = json.loads(result.output)
    assert data["statistics"]["intake"]["triangles_in"] == 5856
    assert data["lights"][0]["has_caps"] is False


def test_inspect(spot_bake):
    result = run("inspect", spot_bake)
    assert result.exit_code == 0 and "index ranges" in result.output and "dark cap" in result.output
    data = json.loads(run("inspect", spot_bake, "--json").output)
    assert len(data["lights"]) == 2 and data["inputs"][0]["path"] == SPOT


def test_verify_passes_on_a_good_bake(spot_bake):
    result = run("verify", SPOT, "--bake", spot_bake, "--points", 300)
    assert result.exit_code == 0, result.output
    assert "invariant holds" in result.output


def test_verify_fails_with_exit_1_on_a_tampered_bake(spot_bake, tmp_path):
    bake = svgeom.load_bake(spot_bake)
    volume = bake.volumes[0]  # drop one silhouette quad:
    bake.volumes[0] = replace(volume, side_edges=volume.side_edges[1:], side_multiplicity=volume.side_multiplicity[1:])
    tampered = tmp_path / "tampered.svb"
    bake.save(tampered)
    result = run("verify", SPOT, "--bake", tampered, "--points", 300, "--json")
    assert result.exit_code == 1
    reports = json.loads(result.output.split("INVARIANT")[0])
    assert reports[0]["open_edges"] > 0 and reports[1]["open_edges"] == 0


def test_verify_refuses_other_meshes(spot_bake):
    assert_one_line_error(run("verify", PLANE, "--bake", spot_bake), "do not match")


@pytest.mark.parametrize("suffix", [".ply", ".obj", ".glb"])
def test_export_formats(spot_bake, tmp_path, suffix):
    import trimesh

    out = tmp_path / f"vol{suffix}"
    result = run("export", spot_bake, "-o", out, "--finite", 5)
    assert result.exit_code == 0, result.output
    loaded = trimesh.load(str(out), force="mesh", process=False)
    expected = sum(len(v.indices) for v in svgeom.load_bake(spot_bake).volumes)
    assert len(loaded.faces) == expected


def test_export_ply_keeps_multiplicity_and_role(tmp_path):
    bake_path = tmp_path / "bunny.svb"
    run("bake", MESHES / "bunny.ply", "--light", "0.1,0.4,0.2,1", "-o", bake_path)
    out = tmp_path / "vol.ply"
    run("export", bake_path, "-o", out)
    data = out.read_bytes()
    header, body = data.split(b"end_header\n", 1)
    count = int(header.split(b"element face ")[1].split(b"\n")[0])
    vertices = int(header.split(b"element vertex ")[1].split(b"\n")[0])
    faces = np.frombuffer(body[vertices * 24:], dtype=[("n", "u1"), ("v", "<i4", 3), ("m", "<i4"), ("r", "u1"),
                                                       ("l", "<i4")], count=count)
    _, multiplicity, role = svgeom.load_bake(bake_path).volumes[0].expand()
    assert np.array_equal(faces["m"], multiplicity) and np.array_equal(faces["r"], role)


def test_missing_mesh(tmp_path):
    assert_one_line_error(run("bake", tmp_path / "nope.obj", "--light", "0,1,0,1", "-o", tmp_path / "o.svb"),
                          "nope.obj", "no such file")


def test_unreadable_mesh_does_not_clobber_output(tmp_path):
    junk = tmp_path / "junk.stl"
    junk.write_bytes(b"\x00" * 10)
    out = tmp_path / "o.svb"
    out.write_bytes(b"keep me")
    assert_one_line_error(run("bake", junk, "--light", "0,1,0,1", "-o", out), "junk.stl")
    assert out.read_bytes() == b"keep me"


@pytest.mark.parametrize("light, message", [("1,2,3", "four numbers"), ("1,2,3,0.5", "W must be"),
                                            ("0,0,0,0", "must not be zero"), ("a,b,c,d", "four numbers")])
def test_bad_light(tmp_path, light, message):
    assert_one_line_error(run("bake", SPOT, "--light", light, "-o", tmp_path / "o.svb"), message)


def test_output_directory_missing(tmp_path):
    assert_one_line_error(run("bake", SPOT, "--light", "0,1,0,1", "-o", tmp_path / "no" / "o.svb"),
                          "does not exist")


def test_corrupt_and_missing_bake_files(tmp_path):
    bad = tmp_path / "bad.svb"
    bad.write_bytes(b"SVKBAKE\x00garbage")
    assert_one_line_error(run("inspect", bad), "bad.svb")
    assert_one_line_error(run("inspect", tmp_path / "gone.svb"), "gone.svb", "cannot read")
    assert_one_line_error(run("export", bad, "-o", tmp_path / "v.ply"), "bad.svb")


def test_export_unknown_format(spot_bake, tmp_path):
    assert_one_line_error(run("export", spot_bake, "-o", tmp_path / "v.xyz"), "unsupported export format")


def test_weld_tol_must_be_non_negative(tmp_path):
    assert_one_line_error(run("bake", SPOT, "--light", "0,1,0,1", "--weld-tol", "-1", "-o", tmp_path / "o.svb"),
                          "weld tolerance")


def test_real_process_error_has_no_traceback(tmp_path):
    """Through the installed entry point: one line on stderr, exit code 2, nothing on stdout."""
    process = subprocess.run([sys.executable, "-m", "svcli", "bake", str(tmp_path / "x.obj"), "--light", "0,1,0,1",
                              "-o", str(tmp_path / "o.svb")], capture_output=True, text=True)
    assert process.returncode == 2
    assert process.stdout == "" and "Traceback" not in process.stderr
    assert process.stderr.strip().count("\n") == 0 and "x.obj" in process.stderr


def test_verify_catches_a_closed_but_wrong_volume(spot_bake, tmp_path):
    """Volumes for one light relabelled as another's stay closed; the point checks must catch them."""
    bake = svgeom.load_bake(spot_bake)
    bake.volumes[0] = replace(bake.volumes[0], light=np.array([-1.0, 2.5, -2.0, 1.0]))
    wrong = tmp_path / "wrong.svb"
    bake.save(wrong)
    result = run("verify", SPOT, "--bake", wrong, "--points", 300, "--json")
    assert result.exit_code == 1
    reports = json.loads(result.output.split("INVARIANT")[0])
    assert reports[0]["open_edges"] == 0 and reports[0]["count_mismatches"] > 0


def test_output_that_is_an_input_is_refused(tmp_path):
    import shutil

    mesh = tmp_path / "spot.obj"
    shutil.copy(SPOT, mesh)
    before = mesh.read_bytes()
    assert_one_line_error(run("bake", mesh, "--light", "0,5,0,1", "-o", mesh), "is also an input")
    assert mesh.read_bytes() == before


def test_export_of_an_empty_volume_is_an_error(tmp_path):
    bake_path = tmp_path / "receivers.svb"
    assert run("bake", "--receiver", PLANE, "--light", "0,5,0,1", "-o", bake_path).exit_code == 0
    assert_one_line_error(run("export", bake_path, "-o", tmp_path / "v.glb"), "nothing to export")


def test_render_outputs_are_all_or_nothing(spot_bake, tmp_path):
    image = tmp_path / "r.png"
    image.write_bytes(b"old")
    result = run("render", spot_bake, "--size", "32x24", "-o", image, "--mask", tmp_path / "no" / "m.npy")
    assert_one_line_error(result, "does not exist")
    assert image.read_bytes() == b"old"
    assert_one_line_error(run("render", spot_bake, "--size", "32x24", "-o", tmp_path / "r.jpg"), "PNG")
    assert_one_line_error(run("render", spot_bake, "--fov", "0", "-o", image), "--fov")


def test_json_output_is_the_json_alone_and_a_closed_pipe_is_quiet(spot_bake):
    """``verify --json`` writes only JSON to stdout (the verdict goes to stderr), and a reader that stops
    early (``svkit inspect ... | head -1``) ends the command quietly: no error line, SIGPIPE's status."""
    command = [sys.executable, "-m", "svcli", "verify", SPOT, "--bake", str(spot_bake), "--points", "100", "--json"]
    done = subprocess.run(command, capture_output=True, text=True, check=False)
    assert done.returncode == 0 and len(json.loads(done.stdout)) == 2
    assert "invariant holds" in done.stderr
    reader = subprocess.Popen([sys.executable, "-m", "svcli", "inspect", str(spot_bake)], stdout=subprocess.PIPE,
                              stderr=subprocess.PIPE)
    reader.stdout.close()  # the reader is gone before the command (still starting up) writes a line
    _, errors = reader.communicate()
    assert reader.returncode == 141 and b"error" not in errors.lower(), errors


def test_every_command_is_found_in_the_module_that_defines_it():
    """``svkit`` imports a command's module only when the command runs: its table names exactly the
    commands the modules define, and a bake imports no renderer."""
    import importlib

    from svcli.main import COMMAND_MODULES

    defined = {}
    for module in set(COMMAND_MODULES.values()):
        for command in importlib.import_module(f"svcli.{module}").COMMANDS:
            defined[command.name] = module
    assert defined == COMMAND_MODULES
    code = ("import sys; from svcli.main import cli; cli(['bake', '--help'], standalone_mode=False); "
            "print(sorted(m for m in sys.modules if m.startswith('svrender') or m == 'moderngl'))")
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True).stdout
    assert out.strip().splitlines()[-1] == "[]"
