"""Nothing lost: outputs never collide with each other or with any input (the bake's recorded meshes
included), and a write interrupted by SIGTERM or SIGKILL leaves the target intact and no temporary file
behind once the next write has run."""

import os
import shutil
import subprocess
import sys

import pytest

from conftest import MESHES
from svgeom.bakefile import write_atomic
from test_cli import assert_one_line_error, run


@pytest.fixture(scope="module")
def own_bake(tmp_path_factory):
    """A bake of a copy of spot.obj, so that a test that failed to refuse could only clobber the copy."""
    folder = tmp_path_factory.mktemp("outputs")
    mesh = folder / "spot.obj"
    shutil.copy(MESHES / "spot.obj", mesh)
    bake = folder / "spot.svb"
    assert run("bake", mesh, "--light", "1,2,3,1", "-o", bake).exit_code == 0
    return mesh, bake


@pytest.mark.parametrize("arguments", [
    ["render", "{bake}", "--size", "32x24", "-o", "{dir}/x.png", "--stats", "{dir}/x.png"],
    ["render", "{bake}", "--size", "32x24", "-o", "{dir}/y.png", "--mask", "{dir}/a.npy", "--counts", "{dir}/a.npy"],
    ["render", "{bake}", "--size", "32x24", "-o", "{dir}/z.png", "--stats", "{mesh}"],
    ["export", "{bake}", "-o", "{mesh}"],
    ["compare", "{bake}", "-o", "{dir}/s.png", "--stats", "{dir}/s.png"],
], ids=["image and stats", "mask and counts", "stats over the source mesh", "export over the source mesh",
        "sheet and json"])
def test_colliding_outputs_are_refused_before_any_work(own_bake, arguments):
    mesh, bake = own_bake
    before = mesh.read_bytes()
    filled = [a.format(bake=bake, mesh=mesh, dir=bake.parent) for a in arguments]
    assert_one_line_error(run(*filled), "refusing" if str(mesh) in filled[3:] else "two outputs")
    assert mesh.read_bytes() == before
    assert not any(p.name in {"x.png", "a.npy", "s.png"} for p in bake.parent.iterdir())


def dead_pid() -> int:
    child = subprocess.Popen([sys.executable, "-c", "pass"])
    child.wait()
    return child.pid


def test_stale_temporaries_of_a_killed_writer_are_removed_by_the_next_write(tmp_path):
    target = tmp_path / "out.svb"
    target.write_bytes(b"old")
    stale = tmp_path / f".out.svb.{dead_pid()}.abc123.tmp"
    stale.write_bytes(b"partial")
    alive = tmp_path / f".out.svb.{os.getpid()}.def456.tmp"  # a live writer's file is left alone
    alive.write_bytes(b"in progress")
    other = tmp_path / f".other.svb.{dead_pid()}.ghi789.tmp"  # another target's are not ours to judge here
    other.write_bytes(b"x")
    write_atomic(target, b"new")
    assert target.read_bytes() == b"new"
    assert not stale.exists() and alive.exists() and other.exists()


WRITER = """
import os, signal, sys
from svcli.main import _exit_on_terminate
from svgeom.bakefile import write_atomic
signal.signal(signal.SIGTERM, _exit_on_terminate)
def chunks():
    yield b"first half "
    os.kill(os.getpid(), getattr(signal, sys.argv[2]))
    yield b"second half"
write_atomic(sys.argv[1], chunks())
"""


@pytest.mark.parametrize("name", ["SIGTERM", "SIGKILL"])
def test_a_write_killed_midway_leaves_the_target_intact(tmp_path, name):
    target = tmp_path / "out.svb"
    target.write_bytes(b"old")
    result = subprocess.run([sys.executable, "-c", WRITER, str(target), name], capture_output=True)
    assert result.returncode != 0
    assert target.read_bytes() == b"old"
    leftovers = list(tmp_path.glob(".out.svb.*.tmp"))
    if name == "SIGTERM":
        assert not leftovers  # cleaned up on the way out
    else:
        assert leftovers  # SIGKILL cannot be caught: the next write removes it
        write_atomic(target, b"new")
        assert target.read_bytes() == b"new" and not list(tmp_path.glob(".out.svb.*.tmp"))


def test_unwritable_directory_names_the_output(tmp_path, monkeypatch):
    """A read-only directory (simulated: the tests run as root, who may write anywhere) is reported under
    the output's name, not the temporary file's."""
    import errno

    import svgeom.bakefile as bakefile

    def refuse(prefix, suffix, dir):
        raise PermissionError(errno.EACCES, "Permission denied", f"{dir}/{prefix}abc{suffix}")

    monkeypatch.setattr(bakefile.tempfile, "mkstemp", refuse)
    with pytest.raises(svgeom_error(), match=r"out.svb: cannot write \(Permission denied\)"):
        write_atomic(tmp_path / "out.svb", b"x")


def test_full_disk_names_the_output(tmp_path, monkeypatch):
    import errno

    import svgeom.bakefile as bakefile

    real = os.fdopen

    class Full:
        def __init__(self, handle, mode):
            self.file = real(handle, mode)

        def __enter__(self):
            return self

        def __exit__(self, *exc):
            self.file.close()

        def write(self, chunk):
            raise OSError(errno.ENOSPC, "No space left on device")

    monkeypatch.setattr(bakefile.os, "fdopen", Full)
    with pytest.raises(svgeom_error(), match=r"out.svb: cannot write \(No space left on device\)"):
        write_atomic(tmp_path / "out.svb", b"x")
    assert not list(tmp_path.iterdir())  # no temporary left either


def svgeom_error():
    from svgeom.errors import BadInput

    return BadInput
