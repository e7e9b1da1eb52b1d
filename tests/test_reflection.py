"""Planar reflections: inside the mirror, the image equals — pixel for pixel — the scene rendered from the
reflected camera (columns reversed), shadows included; the mirror's opacity blends its own surface."""

from pathlib import Path

import numpy as np
import pytest
import trimesh

import svgeom
from svrender import Camera
from svrender.compare import render_technique
from svrender.reflection import reflected_camera
from svrender.renderer import Renderer

W, H = 160, 120
CAMERA = Camera((1.2, 1.6, 3.2), (0.0, 0.6, -2.0), (0, 1, 0), 55, W, H)
MIRROR = np.array([0.0, 0.0, 1.0, 2.0])  # the wall z = -2
LIGHT = (1.5, 2.8, 1.5, 1)


def scene(directory: Path):
    """A floor ending just short of a mirror wall, a box and a cow on it (their shadows on the floor show
    in the mirror); nothing lies behind the wall."""
    floor = np.array([[-3, 0, -1.9], [3, 0, -1.9], [3, 0, 3], [-3, 0, 3]], float)
    trimesh.Trimesh(floor, [[0, 2, 1], [0, 3, 2]], process=False).export(directory / "floor.ply")
    wall = np.array([[-3, -0.2, -2], [3, -0.2, -2], [3, 2.5, -2], [-3, 2.5, -2]], float)
    trimesh.Trimesh(wall, [[0, 1, 2], [0, 2, 3]], process=False).export(directory / "wall.ply")
    box = trimesh.creation.box((0.8, 0.8, 0.8))
    box.apply_translation((0.4, 0.7, -0.8))
    box.export(directory / "box.ply")
    cow = trimesh.load(Path(__file__).resolve().parent.parent / "data" / "meshes" / "spot.obj", force="mesh")
    cow.apply_scale(0.5)
    cow.apply_translation((-0.9, 0.75, -0.4))
    cow.export(directory / "cow.ply")
    return [str(directory / n) for n in ("box.ply", "cow.ply", "floor.ply")], str(directory / "wall.ply")


@pytest.fixture(scope="module")
def bakes(tmp_path_factory):
    objects, wall = scene(tmp_path_factory.mktemp("reflection"))
    # Culling and clamping depend on the receivers, which differ between the two bakes (the wall is one).
    # Differently clamped volumes have the same shadow state but other far vertices, which can move a
    # rasterised shadow edge by a pixel (with clamping on: 22 pixels differ, every one on a shadow edge).
    # Pixel identity is the claim here, so compare plain volumes: the bakes then differ by the wall alone.
    plain = {"cull": False, "clamp": False}
    return svgeom.bake(objects + [wall], [LIGHT], **plain), svgeom.bake(objects, [LIGHT], **plain)


@pytest.mark.parametrize("technique", ["volumes", "planar"])
def test_mirror_equals_reflected_camera(bakes, technique):
    with_mirror, without = bakes
    options = {"plane": (0, 1, 0, 0)} if technique == "planar" else {}
    with Renderer(with_mirror) as renderer:
        result = render_technique(renderer, CAMERA, technique, mirror=MIRROR, mirror_opacity=0.0, **options)
    with Renderer(without) as renderer:
        reference = render_technique(renderer, reflected_camera(CAMERA, MIRROR), technique, **options)
    inside = result.mirror_pixels
    assert inside.sum() > 3000
    expected = reference.image[:, ::-1]
    assert np.array_equal(result.image[inside], expected[inside])
    # the reflection shows shadows: shadowed floor pixels appear in it
    assert (reference.mask[:, ::-1][inside] == 1).sum() > 50
    # outside the mirror the frame is the plain frame
    with Renderer(with_mirror) as renderer:
        plain = render_technique(renderer, CAMERA, technique, **options)
    assert np.array_equal(result.image[~inside], plain.image[~inside])
    assert np.array_equal(result.mask, plain.mask)


def test_mirror_opacity_blends_the_surface(bakes):
    with_mirror, _ = bakes
    with Renderer(with_mirror) as renderer:
        clear = render_technique(renderer, CAMERA, mirror=MIRROR, mirror_opacity=0.0)
        half = render_technique(renderer, CAMERA, mirror=MIRROR, mirror_opacity=0.5)
        plain = render_technique(renderer, CAMERA)
    inside = half.mirror_pixels
    blend = 0.5 * clear.image[inside].astype(float) + 0.5 * plain.image[inside].astype(float)
    assert np.abs(half.image[inside] - blend).max() <= 1.0
    assert half.stats.mirror.pixels == int(inside.sum())


def test_shadowmap_with_mirror_runs(bakes):
    with_mirror, _ = bakes
    with Renderer(with_mirror) as renderer:
        result = render_technique(renderer, CAMERA, "shadowmap", size=512, mirror=MIRROR)
    assert result.mirror_pixels.sum() > 3000
    assert result.stats.frame.draw_calls > 0
