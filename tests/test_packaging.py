"""What an installed svkit needs besides its code: the demo scene as package data, and a warning (once)
where ray casting has to run without Embree."""

import subprocess
import sys
from importlib.resources import files

from svgeom import reference


def test_the_demo_scene_is_package_data():
    scene = files("svkit_data") / "scenes" / "demo.toml"
    assert scene.is_file()
    for mesh in ("spot.obj", "floor.ply"):
        assert (files("svkit_data") / "meshes" / mesh).is_file()
    from svcli.demo_cmd import DEFAULT_SCENE

    assert DEFAULT_SCENE.is_file() and DEFAULT_SCENE.name == "demo.toml"


def test_slow_ray_casting_warns_once(capsys, monkeypatch):
    monkeypatch.setattr(reference, "_warned_slow_rays", [])
    reference.warn_slow_rays()
    reference.warn_slow_rays()
    err = capsys.readouterr().err
    assert len(err.splitlines()) == 1 and "embreex" in err and err.endswith("\n")


def test_without_embree_first_hits_still_answers_and_warns():
    """In a fresh interpreter where embreex cannot be imported: the numpy path gives the same hit, and says
    so once on stderr."""
    code = ("import sys; sys.modules['embreex'] = None; sys.modules['trimesh.ray.ray_pyembree'] = None\n"
            "import numpy as np\nfrom svgeom.reference import first_hits\n"
            "v = np.array([[0, 0, 0], [1, 0, 0], [0, 1, 0]], float); f = np.array([[0, 1, 2]])\n"
            "for _ in range(2): t, face = first_hits([[0.2, 0.2, 1]], [[0, 0, -1]], v, f)\n"
            "print(float(t[0]), int(face[0]))\n")
    done = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=120)
    assert done.returncode == 0, done.stderr
    assert done.stdout.split() == ["1.0", "0"]
    assert len(done.stderr.splitlines()) == 1 and "embreex" in done.stderr
