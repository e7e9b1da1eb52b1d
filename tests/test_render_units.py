"""Unit tests of the renderer's parts: camera convention, draw lists, counting on hand-made index buffers,
the z-pass safety test, caps-less bakes, and the GL-unavailable error."""

from types import SimpleNamespace

import numpy as np
import pytest
import trimesh

import svgeom
from svgeom.errors import BadInput
from svgeom.lights import Light
from svgeom.volumes import DARK_CAP, LIGHT_CAP, SIDE, extended_vertices
from svrender import Camera, camera_rays, default_camera
from svrender.drawlist import build_drawlist, match_scene_faces
from svrender.methods import volume_within
from svrender.renderer import Renderer, render
from svrender.verify import compare, ground_truth


# -- camera -------------------------------------------------------------------------------------------------
def test_pixel_rays_project_to_the_documented_ndc():
    camera = Camera((1.0, 2.0, 3.0), (0.2, 0.1, -0.5), (0, 1, 0), 50, 8, 6, near=0.1)
    origins, directions = camera_rays(camera)
    points = np.concatenate([origins + 2.5 * directions, np.ones((len(origins), 1))], axis=1)
    clip = points @ camera.mvp().T
    ndc = clip[:, :2] / clip[:, 3:]
    i, j = np.meshgrid(np.arange(8), np.arange(6))
    expected = np.stack([2 * (i.ravel() + 0.5) / 8 - 1, 1 - 2 * (j.ravel() + 0.5) / 6], axis=1)
    np.testing.assert_allclose(ndc, expected, atol=1e-12)
    _, _, forward = camera.basis()
    np.testing.assert_allclose((origins - camera.eye) @ forward, 0.1)  # on the near plane
    assert camera.near_slab() @ np.append(camera.eye, 1) == pytest.approx(0.1)


def test_infinite_far_projection_sends_points_at_infinity_to_depth_one():
    camera = Camera((0, 0, 5), (0, 0, 0), (0, 1, 0), 45, 4, 4)
    clip = camera.mvp() @ np.array([0.1, -0.2, -1.0, 0.0])
    assert clip[2] / clip[3] == pytest.approx(1.0)


def test_camera_rejects_bad_values():
    with pytest.raises(BadInput):
        Camera((0, 0, 0), (0, 0, 0))
    with pytest.raises(BadInput):
        Camera((0, 0, 1), (0, 0, 0), (0, 0, 1))
    with pytest.raises(BadInput):
        Camera((0, 0, 1), (0, 0, 0), fov=180)


def test_default_camera_sees_the_whole_scene(tmp_path):
    box = trimesh.creation.box((1, 2, 1))
    box.export(tmp_path / "box.ply")
    bake = svgeom.bake([str(tmp_path / "box.ply")], [(3, 5, 2, 1)])
    camera = default_camera(bake, size=(64, 48))
    clip = np.concatenate([bake.vertices, np.ones((len(bake.vertices), 1))], axis=1) @ camera.mvp().T
    assert (clip[:, 3] > camera.near).all()
    assert (np.abs(clip[:, :2] / clip[:, 3:]) < 1).all()


# -- draw lists ---------------------------------------------------------------------------------------------
def test_caps_are_matched_to_scene_order():
    faces = np.array([[0, 1, 2], [2, 3, 0], [4, 5, 6]])
    caps = np.array([[1, 2, 0], [2, 0, 3], [6, 5, 4], [7, 8, 9]])
    match, same = match_scene_faces(caps, faces)
    assert match.tolist() == [0, 1, 2, -1]
    assert same.tolist() == [True, False, False, False]


def _fake_volume(light, indices, groups, has_caps=True):
    return SimpleNamespace(light=Light.parse(light), indices=np.asarray(indices, np.uint32),
                           groups=[svgeom.Group(*g) for g in groups], has_caps=has_caps, reach=None,
                           vertex_clamp=None, vertex_near=None, vertex_objects=None, casting=np.zeros(2, bool))


def test_drawlist_reorders_light_caps_and_negates_reversed_ones():
    faces = np.array([[0, 1, 2], [0, 2, 3]])
    indices = [[0, 4, 1], [5, 6, 4], [0, 1, 2], [0, 3, 2]]  # two sides, two light caps (one reversed)
    volume = _fake_volume((0, 0, 5, 1), indices, [(SIDE, 2, 0, 2), (LIGHT_CAP, 1, 2, 2)])
    dl = build_drawlist(volume, faces)
    assert [(r.role, r.multiplicity, r.count, r.clockwise) for r in dl.ranges] == [
        (SIDE, 2, 2, False), (LIGHT_CAP, 1, 1, False), (LIGHT_CAP, 1, 1, True)]
    assert dl.indices[2:].tolist() == [[0, 1, 2], [0, 2, 3]]  # exactly the scene's vertex order
    assert dl.signed.tolist() == [2, 2, 1, -1]
    assert [r.role for r in dl.ranges_for("zpass")] == [SIDE]
    assert [r.role for r in dl.ranges_for("zpass-offset")] == [SIDE, LIGHT_CAP, LIGHT_CAP]
    assert DARK_CAP not in [r.role for r in dl.ranges_for("zpass-offset")]


# -- counting on hand-made index buffers ----------------------------------------------------------------------
@pytest.mark.parametrize("backend", ["stencil", "counter"])
def test_multiplicities_count_m_times_and_wrap_only_in_the_stencil(backend):
    """A floor at z = 0 seen from +z; two quads in front of it, one front-facing with multiplicity 300, one
    back-facing with multiplicity 2. z-pass counts: 300 (stencil: 300 mod 256 = 44) and −2 (stencil 254)."""
    floor = [[-2, -2, 0], [2, -2, 0], [2, 2, 0], [-2, 2, 0]]
    front = [[-1, -1, 1], [0, -1, 1], [0, 1, 1], [-1, 1, 1]]  # left half, CCW seen from +z
    back = [[0.1, -1, 1], [1, -1, 1], [1, 1, 1], [0.1, 1, 1]]  # right half, will be wound CW
    vertices = np.array(floor + front + back, float)
    faces = np.array([[0, 1, 2], [0, 2, 3]])
    indices = [[8, 10, 9], [8, 11, 10], [4, 5, 6], [4, 6, 7]]  # ranges sorted by multiplicity: 2, then 300
    volume = _fake_volume((0, 0, 10, 1), indices, [(SIDE, 2, 0, 2), (SIDE, 300, 2, 2)], has_caps=False)
    bake = SimpleNamespace(vertices=vertices, faces=faces, object_ids=np.zeros(2, np.int32), volumes=[volume],
                           object_names=["floor"], object_roles=np.array([3], np.uint8), parameters={})
    camera = Camera((0, 0, 5), (0, 0, 0), (0, 1, 0), 60, 40, 40)
    result = render(bake, camera, "zpass", backend, wrap_fallback=False)
    left, right = result.counts[20, 12], result.counts[20, 28]
    if backend == "stencil":
        assert (left, right) == (44, 254)
        exact = render(bake, camera, "zpass", backend)  # by default a light at risk of wrapping is counted exactly
        assert (exact.counts[20, 12], exact.counts[20, 28]) == (300, -2)
        assert exact.stats.lights[0].backend == "counter"
        assert result.stats.passes_named("count")[0].draw_calls == 2  # one instanced draw a range (under a batch)
    else:
        assert (left, right) == (300, -2)
        assert result.stats.passes_named("count")[0].draw_calls == 1  # one draw, multiplicities from the buffer
    assert result.mask[20, 12] == 1 and result.mask[20, 28] == 1
    assert result.counts[2, 20] == 0  # the floor outside both quads


# -- the z-pass safety test ---------------------------------------------------------------------------------
def test_volume_within_agrees_with_dense_sampling():
    rng = np.random.default_rng(3)
    light = np.array([0.3, 2.0, -0.4, 1.0])
    vertices = rng.normal(size=(30, 3))
    ext = extended_vertices(vertices, light)
    n = len(vertices)
    tris = np.array([[a, b, c] for a, b, c in rng.integers(0, n, size=(60, 3))] +
                    [[a, a + n, b] for a, b in rng.integers(0, n, size=(60, 2))] +
                    [[a, b + n, a + n] for a, b in rng.integers(0, n, size=(60, 2))])
    corner = tris % n
    tris = tris[(corner[:, 0] != corner[:, 1]) & (corner[:, 1] != corner[:, 2]) & (corner[:, 0] != corner[:, 2])]
    homogeneous = ext[tris]
    point, radius = np.array([0.1, 0.2, 0.3]), 0.8
    fast = volume_within(point, radius, homogeneous)
    # dense sampling of each (truncated far away) triangle: a sample within the radius proves "within"
    u, v = np.meshgrid(np.linspace(0, 1, 120), np.linspace(0, 1, 120))
    keep = u + v <= 1
    u, v = u[keep], v[keep]
    for k, tri in enumerate(homogeneous):
        far = point + 50 * tri[:, :3] / np.linalg.norm(tri[:, :3], axis=1, keepdims=True)
        finite = np.where(tri[:, 3:] > 0.5, tri[:, :3], far)
        pts = finite[0] + u[:, None] * (finite[1] - finite[0]) + v[:, None] * (finite[2] - finite[0])
        sampled = np.linalg.norm(pts - point, axis=1).min()
        if sampled <= radius * 0.97:
            assert fast[k], k
        if sampled >= radius * 1.5 and tri[:, 3].min() > 0.5:
            assert not fast[k], k


# -- caps-less bakes ----------------------------------------------------------------------------------------
def test_capsless_bake_refuses_zfail_and_auto_uses_the_eye_count(tmp_path):
    box = trimesh.creation.box((1, 1, 1))
    box.apply_translation((0, 0.8, 0))
    box.export(tmp_path / "box.ply")
    floor = np.array([[-4, 0, -4], [4, 0, -4], [4, 0, 4], [-4, 0, 4]], float)
    trimesh.Trimesh(floor, [[0, 2, 1], [0, 3, 2]], process=False).export(tmp_path / "floor.ply")
    bake = svgeom.bake([str(tmp_path / "box.ply"), str(tmp_path / "floor.ply")], [(1, 4, 0.5, 1)], caps=False)
    camera = Camera((-0.1, 0.15, 0.0), (3, 0, 3), (0, 1, 0), 60, 96, 72, near=0.01)  # inside the box's shadow
    with pytest.raises(BadInput, match="caps"):
        render(bake, camera, "zfail")
    truth = ground_truth(bake, camera, 0)
    with Renderer(bake) as renderer:
        for backend in ("stencil", "counter"):
            result = renderer.render(camera, "auto", backend)
            light = result.stats.lights[0]
            assert light.method == "zpass-offset" and light.eye_count >= 1, light
            assert compare(result.mask, truth)["mismatches"] == 0


def test_bad_method_backend_and_light_are_bad_input(tmp_path):
    box = trimesh.creation.box((1, 1, 1))
    box.export(tmp_path / "box.ply")
    bake = svgeom.bake([str(tmp_path / "box.ply")], [(2, 3, 1, 1)])
    camera = Camera((3, 3, 3), (0, 0, 0), (0, 1, 0), 45, 16, 12)
    for kwargs in ({"method": "zmagic"}, {"backend": "vulkan"}, {"lights": [3]}):
        with pytest.raises(BadInput):
            render(bake, camera, **kwargs)


# -- GL unavailable -----------------------------------------------------------------------------------------
def test_missing_gl_is_a_clear_error(monkeypatch):
    import moderngl

    from svrender import context

    def broken(**kwargs):
        raise Exception("libEGL.so.1: cannot open shared object file")

    monkeypatch.setattr(context, "_CONTEXT", None)
    monkeypatch.setattr(moderngl, "create_standalone_context", broken)
    with pytest.raises(context.GLUnavailable, match="libegl1 libegl-mesa0 libgl1-mesa-dri"):
        context.get_context()
    assert issubclass(context.GLUnavailable, svgeom.errors.SvkitError)


@pytest.mark.parametrize("measure", [True, False])
def test_progress_moves_pass_by_pass(measure):
    """A render tells its progress callback of every pass (depth, then per light fill, count and lit, then
    the read-back), so a terminal's bar moves within one light's frame, and ends at its total."""
    bake = svgeom.bake([trimesh.creation.icosphere(1)], [(3, 5, 2, 1), (0.3, 1, 0.2, 0)])
    calls = []
    with Renderer(bake, progress=lambda stage, done, total: calls.append((stage, done, total))) as renderer:
        renderer.render(default_camera(bake, size=(32, 24)), measure=measure)
    total = 2 + 2 * (3 if measure else 2)
    assert calls == [("drawing", done, total) for done in range(total + 1)]


def test_triangles_wholly_beyond_one_frustum_plane_are_out_of_view():
    """``viewcull.triangles_in_view`` drops a triangle only where all three corners lie beyond one plane
    (a side of the frustum, or w below the bound: behind the eye) by more than the margin; corners at
    infinity (w = 0) are directions."""
    from svrender import viewcull
    from svrender.viewcull import VIEW_MARGIN, triangles_in_view

    camera = Camera((0, 0, 5), (0, 0, 0), (0, 1, 0), 60, 40, 40)
    mvp = camera.mvp()
    edge = np.tan(np.radians(30)) * 5  # the frustum's left side crosses z = 0 at x = -edge
    points = [[0, 0, 0], [0.5, 0, 0], [0, 0.5, 0],  # in view
              [-edge - 1, 0, 0], [-edge - 2, 0, 0], [-edge - 1, 1, 0],  # beyond the left side
              [-edge * (1 + VIEW_MARGIN / 10), 0, 0], [-edge - 1, 0.2, 0], [-edge - 1, -0.2, 0],  # one: in the margin
              [-3, 0, 0], [3, 0, 0], [0, 3, 0],  # straddling the view
              [0, 0, 6], [1, 0, 7], [0, 1, 8]]  # behind the eye
    positions = np.concatenate([np.array(points, float), np.ones((len(points), 1))], axis=1)
    directions = np.array([[0, 0, 1, 0], [0.1, 0, 1, 0], [0, 0.1, 1, 0],  # at infinity behind the eye
                           [0, 0, -1, 0], [0.1, 0, -1, 0], [0, 0.1, -1, 0]], float)  # ahead, in view
    positions = np.concatenate([positions, directions])
    triangles = np.arange(len(positions)).reshape(-1, 3)
    kept = triangles_in_view(mvp, positions, triangles, 1e-6 * camera.near)
    assert kept.tolist() == [True, False, True, True, False, False, True]
    # chunks of one triangle each: the box tests decide these cases as the corner tests do
    ranges = [SimpleNamespace(start=0, count=len(triangles), role=SIDE)]
    with pytest.MonkeyPatch.context() as patch:
        patch.setattr(viewcull, "CHUNK", 1)
        bounds = viewcull.chunk_bounds(positions, triangles, ranges, np.zeros(len(positions)))
    assert viewcull.chunks_in_view(bounds, mvp, 1e-6 * camera.near).tolist() == kept.tolist()


def test_chunks_keep_every_triangle_their_definition_keeps():
    """``viewcull.chunks_in_view`` (boxes of each chunk's finite corners and of its directions, bounded once)
    keeps every triangle ``triangles_in_view`` keeps, over views from inside and outside a bake's scene,
    and still leaves some out."""
    from conftest import MESHES
    from svgeom.volumes import extended_vertices
    from svrender.drawlist import build_drawlist
    from svrender.viewcull import chunk_bounds, chunks_in_view, extrusion_slack, triangles_in_view

    lights = [(1.5, 2.0, 1.0, 1.0), (0.3, 1.0, 0.2, 0.0)]
    bakes = [svgeom.bake([MESHES / "spot.obj"], lights), svgeom.bake([MESHES / "spot.obj"], lights, clamp=False)]
    rng = np.random.default_rng(5)
    dropped = partly = 0
    for bake, volume in [(each, volume) for each in bakes for volume in each.volumes]:
        drawlist = build_drawlist(volume, bake.faces)
        positions = extended_vertices(bake.vertices, volume.light, volume.vertex_clamp, volume.vertex_near)
        bounds = chunk_bounds(positions, drawlist.indices, drawlist.ranges,
                              extrusion_slack(bake.vertices, volume.light.homogeneous))
        assert bounds.sizes.sum() == len(drawlist.indices)
        for _ in range(30):  # eyes inside and outside the volume, looking at the mesh or anywhere
            eye = rng.normal(size=3) * rng.choice([0.3, 2.0, 6.0])
            target = rng.normal(size=3) * 0.3 if rng.random() < 0.7 else eye + rng.normal(size=3)
            camera = Camera(eye, target, (0, 1, 0), rng.uniform(20, 90), 64, 48, near=0.01)
            exact = triangles_in_view(camera.mvp(), positions, drawlist.indices, 1e-6 * camera.near)
            kept = np.repeat(chunks_in_view(bounds, camera.mvp(), 1e-6 * camera.near), bounds.sizes)
            assert not (exact & ~kept).any()
            dropped += int((~kept).sum())
            partly += bool(kept.any() and not kept.all())
    assert dropped > 0 and partly > 10


def test_the_boxes_of_directions_hold_the_gpus_float32_extrusion():
    """The vertex shader extrudes in float32 (v · L.w - L.xyz): near a point light far from the origin
    that direction is off by more than a relative margin of itself. The chunks' boxes of directions are
    widened by ``extrusion_slack``, so they hold the float32 directions too."""
    from svrender.viewcull import chunk_bounds, extrusion_slack

    rng = np.random.default_rng(2)
    light = np.array([1000.0, -700.0, 300.0, 1.0])
    vertices = light[:3] + rng.normal(size=(96, 3)) * 1e-3  # a lamp's bulb: vertices a millimetre away
    n = len(vertices)
    positions = np.concatenate([np.c_[vertices, np.ones(n)], np.c_[vertices - light[:3], np.zeros(n)]])
    triangles = n + np.arange(n).reshape(-1, 3)  # far copies only: directions
    bounds = chunk_bounds(positions, triangles, [SimpleNamespace(start=0, count=len(triangles), role=SIDE)],
                          extrusion_slack(vertices, light))
    gpu = vertices.astype(np.float32) * np.float32(light[3]) - light[:3].astype(np.float32)
    box = bounds.directions
    chunk = np.arange(len(triangles)) // 32
    for k in range(3):
        corners = gpu[triangles[:, k] - n].astype(np.float64)
        assert (np.abs(corners - box.centres[chunk]) <= box.halves[chunk]).all()
    exact = np.abs(positions[triangles[:, 0], :3] - box.centres[chunk])
    assert (exact <= box.halves[chunk]).all()


def test_chunks_of_a_role_the_pass_clips_are_left_out_beyond_its_plane():
    """z-pass-offset draws the light caps clipped to the slab between the eye and the near plane
    (``CountingMethod.slab_clipped``): a chunk of light caps wholly beyond that plane by the margin draws
    nothing and is left out (``viewcull.chunks_in_view``'s ``clipped``); one with a corner in the slab, or in
    the margin, stays, and so does a side beyond the plane (sides are not clipped by it)."""
    from svrender import viewcull
    from svrender.counting import COUNTING
    from svrender.viewcull import VIEW_MARGIN

    assert COUNTING["zpass-offset"].slab_clipped == {LIGHT_CAP}
    assert COUNTING["zfail"].slab_clipped == COUNTING["zpass"].slab_clipped == frozenset()
    camera = Camera((0, 0, 5), (0, 0, 0), (0, 1, 0), 60, 40, 40, near=0.5)  # the near plane at z = 4.5
    slab = camera.near_slab()
    points = [[0, 0, 0], [0.3, 0, 0], [0, 0.3, 0],  # beyond the near plane (in view)
              [0, 0, 4.6], [0.3, 0, 0], [0, 0.3, 0],  # one corner in the slab
              [0, 0, 4.5 * (1 - VIEW_MARGIN / 10)], [0.3, 0, 0], [0, 0.3, 0],  # one in the margin
              [0, 0, 0], [0.3, 0, 0], [0, 0.3, 0]]  # beyond, but a side
    positions = np.c_[np.array(points, float), np.ones(len(points))]
    triangles = np.arange(len(points)).reshape(-1, 3)
    ranges = [SimpleNamespace(start=0, count=3, role=LIGHT_CAP), SimpleNamespace(start=3, count=1, role=SIDE)]
    with pytest.MonkeyPatch.context() as patch:
        patch.setattr(viewcull, "CHUNK", 1)
        bounds = viewcull.chunk_bounds(positions, triangles, ranges, np.zeros(len(positions)))
    mvp, w_min = camera.mvp(), 1e-6 * camera.near
    assert viewcull.chunks_in_view(bounds, mvp, w_min).all()
    clipped = viewcull.chunks_in_view(bounds, mvp, w_min, (slab, COUNTING["zpass-offset"].slab_clipped))
    assert clipped.tolist() == [False, True, True, True]
    assert viewcull.chunks_in_view(bounds, mvp, w_min, (slab, frozenset())).all()


def test_a_small_volume_is_drawn_whole_untested():
    """``viewcull.triangles_to_draw`` leaves chunks out of a volume of at least ``MIN_TRIANGLES`` triangles
    that lie behind the eye, and draws a smaller one whole (None) without testing it: its test costs more
    than it could save."""
    from svrender import viewcull

    camera = Camera((0, 0, 5), (0, 0, 0), (0, 1, 0), 60, 40, 40)
    for count, expected_whole in ((viewcull.MIN_TRIANGLES - 1, True), (viewcull.MIN_TRIANGLES, False)):
        behind = np.array([[-1.0, -1.0, 20.0], [1.0, -1.0, 20.0], [0.0, 1.0, 20.0]])  # behind the eye
        positions = np.c_[np.tile(behind, (count, 1)), np.ones(3 * count)]
        triangles = np.arange(3 * count).reshape(-1, 3)
        bounds = viewcull.chunk_bounds(positions, triangles, [SimpleNamespace(start=0, count=count, role=SIDE)],
                                       np.zeros(len(positions)))
        seen = viewcull.triangles_to_draw(bounds, camera.mvp(), 1e-6 * camera.near)
        if expected_whole:
            assert seen is None
        else:
            assert seen is not None and not seen.any()
