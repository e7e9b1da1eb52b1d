"""Shared test helpers: in-memory meshes, files written to tmp, the shipped mesh list."""

from pathlib import Path
from types import SimpleNamespace

import numpy as np
import pytest

DATA = Path(__file__).resolve().parent.parent / "data"
MESHES = DATA / "meshes"
SHIPPED_MESHES = sorted(p for p in MESHES.iterdir() if p.suffix.lower() in {".obj", ".ply", ".stl", ".glb"})


def soup(vertices, faces):
    """An in-memory mesh that svgeom.bake accepts."""
    return SimpleNamespace(vertices=np.asarray(vertices, float), faces=np.asarray(faces, np.int64))


def write_ply(path: Path, vertices, faces) -> Path:
    import trimesh

    trimesh.Trimesh(np.asarray(vertices, float), np.asarray(faces), process=False).export(str(path))
    return path


TETRA_VERTICES = np.array([[0, 0, 0], [1, 0, 0], [0, 1, 0], [0, 0, 1]], float)
TETRA_FACES = np.array([[0, 2, 1], [0, 1, 3], [0, 3, 2], [1, 2, 3]])  # outward


@pytest.fixture
def tetra():
    return soup(TETRA_VERTICES, TETRA_FACES)


def run_cli(*args):
    """``svkit ARGS`` in this process (click's test runner), each argument as a string."""
    from click.testing import CliRunner

    from svcli.main import cli

    return CliRunner().invoke(cli, [str(a) for a in args])


def assert_one_line_error(result, *fragments):
    """The svkit convention for bad input: exit 2, one line ``svkit: error: ...`` holding ``fragments``."""
    assert result.exit_code == 2, result.output
    lines = [line for line in result.output.splitlines() if line.strip()]
    assert len(lines) == 1 and lines[0].startswith("svkit: error: "), result.output
    for fragment in fragments:
        assert fragment in lines[0], lines[0]
