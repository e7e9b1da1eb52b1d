"""Shadow maps against the ray-cast ground truth: right with the default bias, acne without one.

A box over a floor at 160×120, lit by a point light (cube map), a directional light (orthographic map) and a
point light high over a small scene (one perspective map). Shadow-map edges are blurred over several
screen pixels by the map's resolution, so "away from edges" here is the verify band dilated by 3 pixels.
"""

from functools import cache

import numpy as np
import pytest
import trimesh

import svgeom
from svgeom.errors import BadInput
from svrender import Camera
from svrender.renderer import Renderer
from svrender.shadowmap import ShadowMapper, plan_views
from svrender.verify import _filter3, compare, ground_truth

W, H = 160, 120
CAMERA = Camera((1.6, 2.4, 2.4), (-0.6, 0.2, -0.7), (0, 1, 0), 50, W, H)
LIGHTS = {"cube": (1.8, 2.6, 1.4, 1), "ortho": (0.9, 1.2, 0.7, 0), "perspective": (0.4, 9.0, 0.3, 1)}


def box_scene(directory, half=3.0):
    floor = np.array([[-half, 0, -half], [half, 0, -half], [half, 0, half], [-half, 0, half]], float)
    trimesh.Trimesh(floor, [[0, 2, 1], [0, 3, 2]], process=False).export(directory / "floor.ply")
    box = trimesh.creation.box((1, 1, 1))
    box.apply_translation((0, 0.8, 0))
    box.export(directory / "box.ply")
    return [str(directory / "box.ply"), str(directory / "floor.ply")]


@pytest.fixture(scope="module")
def scene_dir(tmp_path_factory):
    return tmp_path_factory.mktemp("shadowmap")


@cache
def _baked(kind, directory):
    from pathlib import Path

    folder = Path(directory) / kind
    folder.mkdir(exist_ok=True)
    bake = svgeom.bake(box_scene(folder, 1.6 if kind == "perspective" else 3.0), [LIGHTS[kind]])
    return bake, ground_truth(bake, CAMERA)


def _render(bake, **settings):
    with Renderer(bake) as renderer, ShadowMapper(renderer, **settings) as mapper:
        return mapper.render(CAMERA)


def _away_from_edges(truth, mask):
    wide = truth.band.copy()
    for _ in range(3):
        wide = _filter3(wide, np.max)
    truth.band = wide
    return compare(mask, truth)


@pytest.mark.parametrize("kind", list(LIGHTS))
def test_plan_kind(kind, scene_dir):
    bake, _ = _baked(kind, str(scene_dir))
    plan = plan_views(bake.vertices, np.asarray(bake.faces), bake.volumes[0].light, 256)
    assert plan["kind"] == kind
    assert len(plan["views"]) == (6 if kind == "cube" else 1)


@pytest.mark.parametrize("kind", list(LIGHTS))
def test_right_bias_agrees_with_ray_casting_away_from_edges(kind, scene_dir):
    bake, truth = _baked(kind, str(scene_dir))
    assert (truth.classes == 1).sum() > 100
    for pcf in (1, 3, 5):
        result = _render(bake, size=2048, pcf=pcf)
        report = _away_from_edges(ground_truth(bake, CAMERA), result.mask)
        assert report["mismatches"] == 0, (kind, pcf, report)
        assert result.counts.max() <= pcf * pcf
        assert set(np.unique(result.mask)) <= {0, 1, 255}


@pytest.mark.parametrize("kind", ["cube", "ortho"])
def test_zero_bias_shows_acne(kind, scene_dir):
    bake, _ = _baked(kind, str(scene_dir))
    biased = _away_from_edges(ground_truth(bake, CAMERA), _render(bake, size=1024, pcf=1).mask)
    unbiased = _away_from_edges(ground_truth(bake, CAMERA), _render(bake, size=1024, pcf=1, bias=0,
                                                                     slope_bias=0).mask)
    assert biased["mismatches"] == 0
    # acne: lit surfaces shadow themselves on a large share of the lit pixels
    assert unbiased["false_shadow"] > 0.1 * (unbiased["compared"] - unbiased["shadowed"]), unbiased


def test_bad_settings_are_bad_input(scene_dir):
    bake, _ = _baked("cube", str(scene_dir))
    with Renderer(bake) as renderer:
        for settings in ({"pcf": 4}, {"size": 8}, {"bias": -1.0}, {"slope_bias": float("nan")}):
            with pytest.raises(BadInput):
                ShadowMapper(renderer, **settings)
