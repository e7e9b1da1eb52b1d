"""The renderer's hard-case suite: every case × every method × both backends against ray-cast ground truth.

Each case is baked once and its ground truth (svrender.verify: primary rays through the pixel centres,
shadow rays to the light) computed once per light; every render must then have zero mismatching pixels
outside the boundary band for zfail, zpass-offset and auto, and for zpass wherever z-pass is valid (where
it is not — eye inside a volume, near plane cutting one — the test checks that it does fail and that auto
avoids it). Stencil and counter masks must be identical pixel for pixel.
"""

from functools import cache
from pathlib import Path

import numpy as np
import pytest
import trimesh

import svgeom
from svrender import Camera
from svrender.renderer import Renderer
from svrender.verify import compare, ground_truth

MESHES = Path(__file__).resolve().parent.parent / "data" / "meshes"
METHODS = ("zpass", "zfail", "zpass-offset", "auto")
BACKENDS = ("stencil", "counter")
W, H = 160, 120


def _floor(directory: Path, half=3.0, y=0.0) -> Path:
    v = np.array([[-half, y, -half], [half, y, -half], [half, y, half], [-half, y, half]])
    path = directory / "floor.ply"
    trimesh.Trimesh(v, [[0, 2, 1], [0, 3, 2]], process=False).export(path)  # normal +y
    return path


def _placed(directory: Path, source: Path, name: str, size=1.0, base=0.3, rotate=None) -> Path:
    mesh = trimesh.load(source, force="mesh", process=False)
    if rotate is not None:
        mesh.apply_transform(rotate)
    lo, hi = mesh.bounds
    scale = size / np.max(hi - lo)
    mesh.apply_translation(-(lo + hi) / 2)
    mesh.apply_scale(scale)
    mesh.apply_translation((0, base + (hi - lo)[1] * scale / 2, 0))
    path = directory / name
    mesh.export(path)
    return path


def _box(directory: Path) -> Path:
    mesh = trimesh.creation.box((1, 1, 1))
    mesh.apply_translation((0, 0.8, 0))
    path = directory / "box.ply"
    mesh.export(path)
    return path


def _cup(directory: Path) -> Path:
    """An open box (no top): the light sits inside its bounding box."""
    mesh = trimesh.creation.box((1, 0.6, 1))
    mesh.apply_translation((0, 0.5, 0))
    keep = mesh.face_normals[:, 1] < 0.9
    path = directory / "cup.ply"
    trimesh.Trimesh(mesh.vertices, mesh.faces[keep], process=False).export(path)
    return path


def _fins(directory: Path) -> Path:
    """Four quads on one shared edge (valence-4 edge), with mixed windings."""
    v = [[0, 0.4, -0.6], [0, 0.4, 0.6]]
    faces = []
    for k, angle in enumerate(np.radians([10, 80, 150, 230])):
        d = [0.6 * np.cos(angle), 0.6 * np.sin(angle) * 0.8, 0]
        base = len(v)
        v += [np.add(v[0], d).tolist(), np.add(v[1], d).tolist()]
        quad = [[0, 1, base + 1], [0, base + 1, base]]
        faces += quad if k % 2 else [f[::-1] for f in quad]
    v = np.array(v) + [0, 0.3, 0]
    path = directory / "fins.ply"
    trimesh.Trimesh(v, faces, process=False).export(path)
    return path


def _flipped_soup(directory: Path) -> Path:
    """An icosphere with a third of its triangles flipped, written as an unwelded STL soup."""
    mesh = trimesh.creation.icosphere(subdivisions=2, radius=0.45)
    faces = mesh.faces.copy()
    rng = np.random.default_rng(7)
    flip = rng.random(len(faces)) < 0.33
    faces[flip] = faces[flip][:, ::-1]
    mesh = trimesh.Trimesh(mesh.vertices + [0, 0.8, 0], faces, process=False)
    path = directory / "soup.stl"
    mesh.export(path)
    return path


ROT_X = trimesh.transformations.rotation_matrix(-np.pi / 2, (1, 0, 0))
SHADOW_VIEW = Camera((1.6, 2.4, 2.4), (-0.6, 0.2, -0.7), (0, 1, 0), 50, W, H)

# name: (builder(dir) -> paths, lights, camera, zpass valid)
CASES = {
    "closed_spot": (lambda d: [_placed(d, MESHES / "spot.obj", "spot.ply"), _floor(d)],
                    [(1.8, 2.6, 1.4, 1)], SHADOW_VIEW, True),
    "open_bunny": (lambda d: [_placed(d, MESHES / "bunny.ply", "bunny.ply"), _floor(d)],
                   [(1.8, 2.6, 1.4, 1)], SHADOW_VIEW, True),
    "fins_spider": (lambda d: [_placed(d, MESHES / "Spider_binary.stl", "spider.stl", rotate=ROT_X), _fins(d),
                               _floor(d)], [(1.8, 2.6, 1.4, 1)], SHADOW_VIEW, True),
    "soup_multibody": (lambda d: [_placed(d, MESHES / "multibody.stl", "multi.stl"), _flipped_soup(d),
                                  _floor(d)], [(1.8, 2.6, 1.4, 1)], SHADOW_VIEW, True),
    "eye_inside_volume": (lambda d: [_box(d), _floor(d, 4)], [(1, 4, 0.5, 1)],
                          Camera((-0.1, 0.15, 0.0), (3, 0, 3), (0, 1, 0), 60, W, H, near=0.01), False),
    "near_plane_cuts_volume": (lambda d: [_box(d), _floor(d, 4)], [(1, 4, 0.5, 1)],
                               Camera((0.75, 0.2, 0.0), (-3, 0.0, 0.2), (0, 1, 0), 60, W, H, near=0.35), False),
    "light_in_caster_bbox": (lambda d: [_cup(d), _floor(d, 4)], [(0.1, 0.65, 0.05, 1)],
                             Camera((1.2, 2.2, 1.8), (0, 0.3, 0), (0, 1, 0), 50, W, H), True),
    "directional": (lambda d: [_placed(d, MESHES / "spot.obj", "spot.ply"), _fins(d), _floor(d)],
                    [(0.9, 1.2, 0.7, 0)], SHADOW_VIEW, True),
    "two_lights": (lambda d: [_placed(d, MESHES / "bunny.ply", "bunny.ply"), _floor(d)],
                   [(1.8, 2.6, 1.4, 1), (-2.0, 2.2, 0.6, 1)], Camera((1.2, 2.6, 2.6), (-0.2, 0.2, -0.4), (0, 1, 0),
                                                                     55, W, H), True),
}


@cache
def _case(name: str, directory: str):
    build, lights, camera, zpass_valid = CASES[name]
    folder = Path(directory) / name
    folder.mkdir(parents=True, exist_ok=True)
    bake = svgeom.bake([str(p) for p in build(folder)], lights)
    truths = [ground_truth(bake, camera, i) for i in range(len(lights))]
    results = {}
    with Renderer(bake) as renderer:
        for i in range(len(lights)):
            for method in METHODS:
                for backend in BACKENDS:
                    results[i, method, backend] = renderer.render(camera, method, backend, lights=[i])
        together = {b: renderer.render(camera, "auto", b) for b in BACKENDS} if len(lights) > 1 else None
    return bake, truths, results, together


@pytest.fixture(scope="module")
def case_dir(tmp_path_factory):
    return str(tmp_path_factory.mktemp("render_cases"))


@pytest.mark.parametrize("name", list(CASES))
def test_hard_case_against_ray_casting(name, case_dir):
    bake, truths, results, _ = _case(name, case_dir)
    zpass_valid = CASES[name][3]
    for i, truth in enumerate(truths):
        shadowed = int((truth.classes == 1).sum())
        assert shadowed > 50, f"{name}: the view shows too little shadow to test ({shadowed} pixels)"
        for method in METHODS:
            for backend in BACKENDS:
                report = compare(results[i, method, backend].mask, truth)
                if method == "zpass" and not zpass_valid:
                    assert report["mismatches"] > 0, f"{name}: z-pass should fail here"
                    continue
                assert report["mismatches"] == 0, (name, i, method, backend, report)


@pytest.mark.parametrize("name", list(CASES))
def test_stencil_and_counter_masks_identical(name, case_dir):
    bake, truths, results, _ = _case(name, case_dir)
    for i in range(len(truths)):
        for method in METHODS:
            stencil, counter = results[i, method, "stencil"], results[i, method, "counter"]
            assert np.array_equal(stencil.mask, counter.mask), (name, i, method)
            assert np.array_equal(stencil.counts, counter.counts % 256), (name, i, method)


@pytest.mark.parametrize("name", list(CASES))
def test_auto_picks_zpass_exactly_when_safe(name, case_dir):
    _, truths, results, _ = _case(name, case_dir)
    expected = "zpass" if CASES[name][3] else "zfail"
    for i in range(len(truths)):
        light = results[i, "auto", "stencil"].stats.lights[0]
        assert light.method == expected, light
        assert light.why


def test_camera_inside_volume_offset_is_the_eye_count(case_dir):
    _, _, results, _ = _case("eye_inside_volume", case_dir)
    light = results[0, "zpass-offset", "counter"].stats.lights[0]
    assert light.eye_count >= 1
    zpass = results[0, "zpass", "counter"].counts
    offset = results[0, "zpass-offset", "counter"].counts
    covered = results[0, "zpass", "counter"].coverage
    assert np.array_equal((offset - zpass)[covered], np.full(covered.sum(), light.eye_count))


def test_two_lights_each_counted_and_added(case_dir):
    _, truths, results, together = _case("two_lights", case_dir)
    for backend in BACKENDS:
        both = together[backend]
        assert [entry.light for entry in both.stats.lights] == [0, 1]
        assert np.array_equal(both.mask, results[0, "auto", backend].mask)  # the mask is light 0's
        assert compare(both.mask, truths[0])["mismatches"] == 0
        # light 1's contribution is added: lit-by-1-only pixels are brighter than in light 0's image alone
        alone = results[0, "auto", backend].image.astype(int).sum(axis=2)
        assert (both.image.astype(int).sum(axis=2) >= alone).all()
        assert (both.image.astype(int).sum(axis=2) > alone).mean() > 0.3
