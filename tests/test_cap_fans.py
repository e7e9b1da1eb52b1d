"""Caps drawn as fans over the silhouette, the same counts pixel for pixel with far fewer triangles.

Dark caps (``svrender.drawlist.fanned_dark_caps``): against the bake's own, both backends and both depth
modes — clamped (on a plane), at infinity (within a hemisphere), a directional light, sides of
multiplicity 2 and 4, the eye inside a volume; a fan wound the wrong way, or one over a caster around the
light, changes the counts. Light caps (``light_cap_fans``, drawn depth-free in z-fail frames where the
object lies beyond the near plane): against the caps, the same scenes; wound the wrong way, or drawn with
a depth, they change the counts."""

import dataclasses
from pathlib import Path

import numpy as np
import pytest
import trimesh

import svgeom
import svrender.drawlist as drawlist
import svrender.viewcull as viewcull
import svrender.volumeshadows as volumeshadows
from svgeom.volumes import DARK_CAP, LIGHT_CAP
from svrender import Camera
from svrender.renderer import Renderer

MESHES = Path(__file__).resolve().parent.parent / "data" / "meshes"
LIGHT = (1.8, 2.6, 1.4, 1)
VIEW = Camera((1.6, 2.4, 2.4), (-0.6, 0.2, -0.7), (0, 1, 0), 50, 160, 120)
IN_SHADOW = Camera((-0.75, 0.1, -0.6), (0.0, 0.8, 0.0), (0, 1, 0), 70, 160, 120, near=0.01)  # eye in the volume


def _placed(name: str, size=1.0, base=0.3, at=(0.0, 0.0)) -> trimesh.Trimesh:
    """The mesh scaled to ``size``, standing ``base`` above y = 0 over (x, z) = ``at``."""
    mesh = trimesh.load(MESHES / name, force="mesh", process=False)
    lo, hi = mesh.bounds
    scale = size / np.max(hi - lo)
    mesh.apply_translation(-(lo + hi) / 2)
    mesh.apply_scale(scale)
    mesh.apply_translation((at[0], base + (hi - lo)[1] * scale / 2, at[1]))
    return mesh


def _slab(low, high) -> trimesh.Trimesh:
    slab = trimesh.creation.box(np.subtract(high, low))
    slab.apply_translation(np.add(low, high) / 2)
    return slab


def _two_casters():
    """A spot and a bunny under one light, with a wall and a platform: their volumes end on different
    clamp planes (-x, +x, -y), so each object's fans need their own apex."""
    return [_placed("spot.obj", 0.8, 1.0, (-1.8, 0.0)), _placed("bunny.ply", 0.8, 0.3, (1.5, 0.0)),
            _slab((-3.0, 0, -2), (-2.6, 3, 2)), _slab((0.5, -0.1, -1.5), (2.5, 0.0, 1.5))]


def _floor(half=3.0) -> trimesh.Trimesh:
    corners = np.array([[-half, 0, -half], [half, 0, -half], [half, 0, half], [-half, 0, half]], float)
    return trimesh.Trimesh(corners, [[0, 2, 1], [0, 3, 2]], process=False)


def _flipped_sphere() -> trimesh.Trimesh:
    """An icosphere with a third of its triangles turned over (a general component: every triangle casts)."""
    mesh = trimesh.creation.icosphere(subdivisions=3, radius=0.45)
    faces = mesh.faces.copy()
    flip = np.random.default_rng(7).random(len(faces)) < 0.33
    faces[flip] = faces[flip][:, ::-1]
    return trimesh.Trimesh(mesh.vertices + [0, 0.8, 0], faces, process=False)


def _counts(bake, camera, backend, depth, fan: bool, monkeypatch) -> np.ndarray:
    """Light 0's z-fail counts, with the volume's chunks out of view left out however small it is."""
    with monkeypatch.context() as patch:
        patch.setattr(viewcull, "MIN_TRIANGLES", 0)
        patch.setattr(viewcull, "MIN_LEFT_OUT", 0.0)
        patch.setattr(volumeshadows, "build_drawlist",
                      lambda volume, faces: drawlist.build_drawlist(volume, faces, fans=fan))
        with Renderer(bake, depth) as renderer:
            return renderer.render(camera, "zfail", backend, measure=False).counts


def _dark_triangles(bake, fan: bool) -> int:
    """The dark-cap triangles drawn (each range's rows times its multiplicity), as the stats record them."""
    lists = [drawlist.build_drawlist(volume, bake.faces, fans=fan) for volume in bake.volumes]
    drawn = [sum(r.count * r.multiplicity for r in d.ranges if r.role == DARK_CAP) for d in lists]
    assert drawn == [d.stats["dark_caps_drawn"] for d in lists]
    assert [d.stats["dark_caps_baked"] for d in lists] == [np.count_nonzero(v.casting) for v in bake.volumes]
    return sum(drawn)


SCENES = {  # name: (meshes, lights, bake options, cameras)
    "spot clamped": (lambda: [_placed("spot.obj"), _floor()], [LIGHT], {}, [VIEW, IN_SHADOW]),
    "spot at infinity": (lambda: [_placed("spot.obj"), _floor()], [LIGHT], {"clamp": False}, [VIEW, IN_SHADOW]),
    "spot directional": (lambda: [_placed("spot.obj"), _floor()], [(0.9, 1.2, 0.7, 0)], {}, [VIEW]),
    "open bunny": (lambda: [_placed("bunny.ply"), _floor()], [LIGHT], {"clamp": False}, [VIEW]),
    "flipped soup": (lambda: [_flipped_sphere(), _floor()], [LIGHT], {}, [VIEW, IN_SHADOW]),
    "two casters": (_two_casters, [(0.0, 1.6, 0.2, 1)], {},
                    [Camera((0.5, 2.5, 4.0), (-0.8, 0.6, 0.0), (0, 1, 0), 70, 240, 180),
                     Camera((-0.5, 1.0, 2.5), (-2.5, 1.2, 0.0), (0, 1, 0), 60, 240, 180)]),
}


@pytest.fixture(scope="module")
def bakes():
    return {name: svgeom.bake(meshes(), lights, **options) for name, (meshes, lights, options, _) in SCENES.items()}


@pytest.mark.parametrize("depth", ["snapped", "rasterised"])
@pytest.mark.parametrize("backend", ["stencil", "counter"])
@pytest.mark.parametrize("name", list(SCENES))
def test_fanned_dark_caps_count_what_the_bakes_own_do(bakes, name, backend, depth, monkeypatch):
    bake, cameras = bakes[name], SCENES[name][3]
    assert 4 * _dark_triangles(bake, fan=True) < _dark_triangles(bake, fan=False)
    for camera in cameras:
        fanned = _counts(bake, camera, backend, depth, True, monkeypatch)
        own = _counts(bake, camera, backend, depth, False, monkeypatch)
        assert np.count_nonzero(own) > 100 and np.array_equal(fanned, own)


def test_fans_keep_the_sides_multiplicities(bakes):
    multiplicities = {r.multiplicity for volume in bakes["open bunny"].volumes
                      for r in drawlist.build_drawlist(volume, bakes["open bunny"].faces).ranges if r.role == DARK_CAP}
    assert {1, 2, 4} <= multiplicities


def test_a_fan_wound_the_wrong_way_changes_the_counts(bakes, monkeypatch):
    bake = bakes["spot clamped"]
    real = drawlist.fanned_dark_caps
    monkeypatch.setattr(drawlist, "fanned_dark_caps", lambda volume, dark: [
        (m, rows if len(rows) == len(dark) else rows[:, [0, 2, 1]]) for m, rows in real(volume, dark)])
    fanned = _counts(bake, VIEW, "counter", "snapped", True, monkeypatch)
    own = _counts(bake, VIEW, "counter", "snapped", False, monkeypatch)
    assert not np.array_equal(fanned, own)


def test_a_caster_around_the_light_keeps_its_own_dark_caps(monkeypatch):
    """At infinity a fan stands for the caps only within a hemisphere of directions. A sphere of mixed
    winding around the light casts with every triangle and has no side at all: its dark cap covers every
    direction once, which no fan over its (empty) silhouette does. It keeps its caps, and the counts are
    right; fanning it anyway changes them."""
    bake = svgeom.bake([_flipped_sphere(), _floor(4)], [(0.05, 0.82, 0.03, 1)], clamp=False)
    volume = bake.volumes[0]
    sphere_caps = np.count_nonzero(volume.casting & (bake.object_ids == 0))
    assert sphere_caps == np.count_nonzero(bake.object_ids == 0) and not len(volume.side_edges)
    (multiplicity, rows), = drawlist.fanned_dark_caps(volume, volume.indices[_dark_rows(volume)])
    assert len(rows) == sphere_caps  # its own caps (the floor casts nothing under the light)
    own = _counts(bake, VIEW, "counter", "snapped", False, monkeypatch)
    assert np.count_nonzero(own) > 1000
    assert np.array_equal(_counts(bake, VIEW, "counter", "snapped", True, monkeypatch), own)
    monkeypatch.setattr(drawlist, "FAN_HEMISPHERE_COSINE", -2.0)  # every caster fanned
    assert not np.array_equal(_counts(bake, VIEW, "counter", "snapped", True, monkeypatch), own)


def _dark_rows(volume) -> slice:
    group = next(g for g in volume.groups if g.role == DARK_CAP)
    return slice(group.start, group.start + group.count)


def _light_fan_counts(bake, camera, backend, fans: bool, monkeypatch, change=None):
    """Light 0's snapped z-fail counts and the light caps swapped for fans, with light-cap fans (``change``:
    applied to each fanned draw list first) or without."""
    with monkeypatch.context() as patch:
        patch.setattr(viewcull, "MIN_TRIANGLES", 0)
        patch.setattr(viewcull, "MIN_LEFT_OUT", 0.0)
        if not fans:
            patch.setattr(volumeshadows.VolumeShadows, "fanned_objects", lambda *a: None)
        if change is not None:
            real = drawlist.DrawList.with_light_cap_fans
            patch.setattr(drawlist.DrawList, "with_light_cap_fans", lambda self, objects: change(real(self, objects)))
        with Renderer(bake, "snapped") as renderer:
            result = renderer.render(camera, "zfail", backend, measure=False)
    swapped = sum(p.figures.get("light_caps_fanned", 0) for p in result.stats.passes_named("count"))
    return result.counts, swapped


@pytest.mark.parametrize("backend", ["stencil", "counter"])
@pytest.mark.parametrize("name", list(SCENES))
def test_light_cap_fans_count_what_the_caps_do(bakes, name, backend, monkeypatch):
    bake, cameras = bakes[name], SCENES[name][3]
    for camera in cameras:
        fanned, swapped = _light_fan_counts(bake, camera, backend, True, monkeypatch)
        own, none = _light_fan_counts(bake, camera, backend, False, monkeypatch)
        assert swapped > 1000 and none == 0  # the caster's caps went (the floor's 2, with 4 sides, stay)
        assert np.count_nonzero(own) > 100 and np.array_equal(fanned, own)


def _flipped_fans(fanned):
    rows = fanned.indices.copy()
    for r in fanned.ranges:
        if r.role == LIGHT_CAP and r.depth_free:
            rows[r.start:r.start + r.count] = rows[r.start:r.start + r.count][:, [0, 2, 1]]
    return dataclasses.replace(fanned, indices=rows)


def _fans_with_depth(fanned):
    return dataclasses.replace(fanned, ranges=[dataclasses.replace(r, depth_free=False) for r in fanned.ranges])


@pytest.mark.parametrize("change", [_flipped_fans, _fans_with_depth])
def test_light_cap_fans_wound_wrong_or_drawn_with_depth_change_the_counts(bakes, change, monkeypatch):
    bake = bakes["spot clamped"]
    own, _ = _light_fan_counts(bake, VIEW, "counter", False, monkeypatch)
    if change is _fans_with_depth:  # (else the frame's own depth-free choice would flag them again)
        monkeypatch.setattr(volumeshadows, "depth_free_chunks", lambda *a: None)
    changed, swapped = _light_fan_counts(bake, VIEW, "counter", True, monkeypatch, change)
    assert swapped > 1000 and not np.array_equal(changed, own)


def test_each_caster_gets_its_own_fans(bakes):
    """Two casters fanned in one volume, their far copies on different clamp planes: the tests above on
    "two casters" would fail if either were fanned about the other's apex."""
    bake = bakes["two casters"]
    volume = bake.volumes[0]
    fans = drawlist.build_drawlist(volume, bake.faces).light_cap_fans
    assert fans.objects[:2].all()
    assert not np.allclose(volume.clamp_planes[0], volume.clamp_planes[1])
    dark = drawlist.fanned_dark_caps(volume, volume.indices[_dark_rows(volume)])
    fanned_objects = {int(o) for m, rows in dark if m > 0 for o in bake.vertex_objects[rows[:, 1] - len(bake.vertices)]}
    assert {0, 1} <= fanned_objects


@pytest.mark.parametrize("backend", ["stencil", "counter"])
def test_light_caps_the_near_plane_cuts_are_not_fanned(bakes, backend, monkeypatch):
    """With the near plane through the spot, its light caps keep their own ranges (some of them lie before
    the near plane, where z-fail must not count them): the counts are those of the caps, and fanning the
    spot regardless of its box changes them."""
    bake = bakes["spot clamped"]
    camera = Camera((0.0, 0.7, 0.75), (0.0, 0.6, -1.0), (0, 1, 0), 80, 200, 150, near=0.35)
    own, _ = _light_fan_counts(bake, camera, backend, False, monkeypatch)
    gated, swapped = _light_fan_counts(bake, camera, backend, True, monkeypatch)
    assert swapped == 0 and np.count_nonzero(own) > 1000 and np.array_equal(gated, own)
    monkeypatch.setattr(volumeshadows.VolumeShadows, "fanned_objects",
                        lambda self, dl, frame, method: dl.light_cap_fans.objects.copy())
    ungated, swapped = _light_fan_counts(bake, camera, backend, True, monkeypatch)
    assert swapped > 1000 and not np.array_equal(ungated, own)
