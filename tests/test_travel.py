"""Bakes that travel: a bake moved together with its meshes finds them beside it (the file records their
paths relative to it); one moved alone finds them with --mesh-dir; the SHA-256 check stays."""

import shutil
from pathlib import Path

import svgeom
from conftest import run_cli as run

DATA = Path(__file__).resolve().parents[1] / "data" / "meshes"




def make_project(folder: Path) -> Path:
    (folder / "meshes").mkdir(parents=True)
    for name in ("spot.obj", "floor.ply"):
        shutil.copy(DATA / name, folder / "meshes" / name)
    result = run("bake", folder / "meshes" / "spot.obj", folder / "meshes" / "floor.ply", "--light", "1.6,2.4,1.2,1",
                 "-o", folder / "scene.svb")
    assert result.exit_code == 0, result.output
    return folder / "scene.svb"


def test_the_file_records_paths_relative_to_itself(tmp_path):
    bake = svgeom.load_bake(make_project(tmp_path / "a"))
    assert [s.relative for s in bake.sources] == ["meshes/spot.obj", "meshes/floor.ply"]


def test_a_bake_moved_with_its_meshes_still_renders(tmp_path):
    make_project(tmp_path / "a")
    shutil.move(tmp_path / "a", tmp_path / "b")  # the old absolute paths are gone
    result = run("render", tmp_path / "b" / "scene.svb", "--size", "32x24", "-o", tmp_path / "r.png", "--quiet")
    assert result.exit_code == 0, result.output


def test_a_bake_moved_alone_needs_mesh_dir(tmp_path):
    bake = make_project(tmp_path / "a")
    (tmp_path / "elsewhere").mkdir()
    moved = tmp_path / "elsewhere" / "scene.svb"
    shutil.move(bake, moved)
    shutil.move(tmp_path / "a" / "meshes", tmp_path / "library")
    missing = run("render", moved, "--size", "32x24", "-o", tmp_path / "r.png")
    assert missing.exit_code == 2 and "--mesh-dir" in missing.output and "Traceback" not in missing.output
    found = run("render", moved, "--size", "32x24", "-o", tmp_path / "r.png", "--mesh-dir", tmp_path / "library")
    assert found.exit_code == 0, found.output
    (tmp_path / "library" / "floor.ply").write_bytes((DATA / "plane.ply").read_bytes())  # a different mesh
    changed = run("render", moved, "--size", "32x24", "-o", tmp_path / "r.png", "--mesh-dir", tmp_path / "library")
    assert changed.exit_code == 2 and "changed since it was baked" in changed.output
