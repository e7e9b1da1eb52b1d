"""Planar shadows equal the ray-cast shadow on the receiver plane, away from edges; overlapping projections
darken once; nothing is drawn off the receiver."""

from pathlib import Path

import numpy as np
import pytest
import trimesh

import svgeom
from svgeom.errors import BadInput
from svrender import Camera
from svrender.planar import PlanarShadows, coplanar_faces, parse_plane
from svrender.renderer import Renderer
from svrender.verify import MISS, compare, ground_truth

W, H = 160, 120
CAMERA = Camera((2.2, 2.8, 3.2), (-0.4, 0.0, -0.4), (0, 1, 0), 55, W, H)
PLANE = np.array([0.0, 1.0, 0.0, 0.0])


def scene(directory: Path):
    """A floor (the receiver), a box and a cow whose projected shadows overlap, a tilted plate half below
    the floor (its part under the plane must cast nothing)."""
    floor = np.array([[-3, 0, -3], [3, 0, -3], [3, 0, 3], [-3, 0, 3]], float)
    trimesh.Trimesh(floor, [[0, 2, 1], [0, 3, 2]], process=False).export(directory / "floor.ply")
    box = trimesh.creation.box((0.8, 0.8, 0.8))
    box.apply_translation((0, 0.6, 0))
    box.export(directory / "box.ply")
    cow = trimesh.load(Path(__file__).resolve().parent.parent / "data" / "meshes" / "spot.obj", force="mesh")
    cow.apply_scale(0.6)
    cow.apply_translation((-0.9, 0.9, -0.2))
    cow.export(directory / "cow.ply")
    plate = np.array([[0.9, -0.3, 0.6], [1.5, 0.5, 0.6], [1.5, 0.5, 1.2], [0.9, -0.3, 1.2]], float)
    trimesh.Trimesh(plate, [[0, 1, 2], [0, 2, 3]], process=False).export(directory / "plate.ply")
    return [str(directory / name) for name in ("box.ply", "cow.ply", "plate.ply", "floor.ply")]


@pytest.fixture(scope="module")
def baked(tmp_path_factory):
    paths = scene(tmp_path_factory.mktemp("planar"))
    return {kind: svgeom.bake(paths, [light]) for kind, light in
            (("point", (-1.6, 3.0, -1.8, 1)), ("directional", (-0.5, 1.0, -0.6, 0)))}


@pytest.mark.parametrize("kind", ["point", "directional"])
def test_planar_equals_ray_cast_shadow_on_the_plane(baked, kind):
    bake = baked[kind]
    truth = ground_truth(bake, CAMERA)
    with Renderer(bake) as renderer, PlanarShadows(renderer, PLANE) as planar:
        result = planar.render(CAMERA)
    receivers = coplanar_faces(bake.vertices, bake.faces, PLANE)
    on_plane = (truth.face >= 0) & receivers[np.maximum(truth.face, 0)]
    plane_truth = ground_truth(bake, CAMERA)
    plane_truth.classes = np.where(on_plane, truth.classes, MISS)
    report = compare(np.where(on_plane, result.mask, 255), plane_truth)
    assert report["shadowed"] > 300, report
    assert report["mismatches"] == 0, report
    # nothing is drawn outside the receiver polygon
    assert not (result.mask[~on_plane] == 1).any()
    # overlapping projections darken once: every shadowed floor pixel has the one ambient colour
    shadowed = result.image[on_plane & (result.mask == 1)].astype(int)
    assert (shadowed.max(axis=0) - shadowed.min(axis=0)).max() <= 1
    assert result.stats.lights[0].casters > 0


def test_parse_plane_and_missing_receiver(baked):
    assert np.allclose(parse_plane("0,2,0,0"), [0, 1, 0, 0])
    for text in ("1,2,3", "0,0,0,1", "a,b,c,d"):
        with pytest.raises(BadInput):
            parse_plane(text)
    with Renderer(baked["point"]) as renderer:
        with pytest.raises(BadInput, match="no scene triangle"):
            PlanarShadows(renderer, (0, 1, 0, -5))
