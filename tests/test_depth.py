"""Depth that agrees with coverage (the snapped pipeline, default on llvmpipe): the crowd view whose
single-pixel sparkle and 19 impossible negative counts the research traced to llvmpipe's depth set-up,
and a property test — volume sides seen almost edge-on over a receiver, rendered counts against exact
rational counts at every compared pixel."""

import sys
import tempfile
from pathlib import Path

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

import svgeom
from conftest import soup
from svgeom.reference import first_hits, volume_crossings
from svrender import Camera
from svrender.camera import camera_rays
from svrender.renderer import Renderer, snapped_depth_wanted
from svrender.verify import LIT, SHADOWED, ground_truth, negative_counts

sys.path.insert(0, str(Path(__file__).resolve().parent.parent / "bench"))
import fill  # noqa: E402  (the crowd scene and its orbit views are the benchmark's own)


@pytest.fixture(scope="module")
def crowd():
    """bench/fill.py's crowd, plain bake (no culling or clamping), and its 20 orbit views at 480×270."""
    with tempfile.TemporaryDirectory() as folder:
        files, roles, lights, centre, radius = fill.crowd(Path(folder))
        bake = svgeom.bake(files, lights, roles=roles, cull=False, clamp=False)
    return bake, fill.views(centre, radius, 20, (480, 270), inside=False)


def test_auto_depth_is_snapped_on_llvmpipe():
    from svrender.context import gl_info

    assert snapped_depth_wanted("auto") == ("llvmpipe" in gl_info()["GL_RENDERER"].lower())
    assert snapped_depth_wanted("snapped") and not snapped_depth_wanted("rasterised")


def wrong_outside_band(result, truth) -> int:
    receivers = (truth.classes == LIT) | (truth.classes == SHADOWED)
    expected = (truth.classes == SHADOWED).astype(np.uint8)
    return int((receivers & ~truth.band & (result.mask != expected)).sum())


def test_the_crowd_sparkle_is_gone(crowd):
    """View 19: row 111, column 140 is lit, and llvmpipe's own depth counts it 1 there (every method);
    snapped depth gets every pixel outside the band right."""
    bake, cameras = crowd
    camera = cameras[19]
    truth = ground_truth(bake, camera)
    assert truth.classes[111, 140] == LIT and not truth.band[111, 140]
    with Renderer(bake, "rasterised") as renderer:
        rasterised = renderer.render(camera, "zfail", "counter", measure=False)
    with Renderer(bake, "snapped") as renderer:
        snapped = [renderer.render(camera, method, backend, measure=False)
                   for method in ("auto", "zfail", "zpass-offset") for backend in ("stencil", "counter")]
    if "llvmpipe" in rasterised.stats.gl["GL_RENDERER"].lower():
        assert rasterised.counts[111, 140] == 1  # the reproduction still reproduces: the test has teeth
    for result in snapped:
        assert result.stats.settings["depth"] == "snapped"
        assert result.counts[111, 140] == 0
        assert wrong_outside_band(result, truth) == 0


def test_no_negative_counts_over_the_crowd_views(crowd):
    """z-fail (auto picks z-pass here, with a CPU eye query per view; the negatives are the same for every
    method), the counter backend, all 20 views."""
    bake, cameras = crowd

    def negatives(renderer):
        return sum(int(negative_counts(renderer.render(c, "zfail", "counter", measure=False), "counter").sum())
                   for c in cameras)

    with Renderer(bake, "snapped") as snapped, Renderer(bake, "rasterised") as rasterised:
        negative, before = negatives(snapped), negatives(rasterised)
    assert negative == 0
    if "llvmpipe" in snapped.ctx.info["GL_RENDERER"].lower():
        assert before > 0  # llvmpipe's own depth does produce them here (19 at the time of writing)


def edge_on_scene(seed: int, offset: float):
    """A card over a floor under a point light, and an eye ``offset`` (relative) off the plane of one of
    the card's side quads: that side is seen almost edge-on, a sliver across the shadow."""
    rng = np.random.default_rng(seed)
    card = rng.uniform([-1, 0.6, -1], [1, 1.4, 1], (3, 3))
    light = np.array([*rng.uniform(-1, 1, 1), rng.uniform(3, 4), *rng.uniform(-1, 1, 1), 1.0])
    floor = soup([[-6, 0, -6], [6, 0, -6], [6, 0, 6], [-6, 0, 6]], [[0, 2, 1], [0, 3, 2]])
    a, b = card[0], card[1]
    normal = np.cross(b - a, light[:3] - a)
    normal /= np.linalg.norm(normal)
    along = (b - a) / np.linalg.norm(b - a)
    up = np.cross(normal, along)
    up *= np.sign(up[1]) or 1.0
    eye = (a + b) / 2 + along * rng.uniform(-3, 3) + up * rng.uniform(0.5, 2.0) + (a - light[:3]) * 0.2
    eye = eye + rng.uniform(3, 5) * np.cross(up, normal) + offset * 5.0 * normal
    eye[1] = max(eye[1], 0.3)
    shadow = light[:3] + (card.mean(axis=0) - light[:3]) * (light[1] / (light[1] - card.mean(axis=0)[1]))
    bake = svgeom.bake([soup(card, [[0, 1, 2]]), floor], [light], roles=["caster", "receiver"],
                       cull=False, clamp=False)
    return bake, Camera(eye, shadow, (0, 1, 0), 50, 160, 120)


@settings(max_examples=12, deadline=None, derandomize=True, suppress_health_check=[HealthCheck.too_slow])
@given(seed=st.integers(0, 10_000), offset=st.sampled_from([0.0, 1e-9, 1e-7, 1e-5, 1e-3]),
       method=st.sampled_from(["zfail", "zpass-offset", "auto"]), raster_scale=st.sampled_from([4, 1]))
def test_edge_on_sides_count_exactly(seed, offset, method, raster_scale):
    """A side seen almost edge-on across a shadow: the rendered count is the exact rational count at every
    compared pixel, in the snapped pipeline's wide raster viewport (``passes.RASTER_SCALE``: the floor and
    the sides that cross the view's edges are drawn whole) and in one the size of the view (each of them
    clipped to it: what a GL whose viewports can be no wider gets)."""
    import svrender.passes as passes

    bake, camera = edge_on_scene(seed, offset)
    default, passes.RASTER_SCALE = passes.RASTER_SCALE, raster_scale
    try:
        with Renderer(bake, "snapped") as renderer:
            result = renderer.render(camera, method, "counter", measure=False)
    finally:
        passes.RASTER_SCALE = default
    truth = ground_truth(bake, camera)
    origins, directions = camera_rays(camera)
    t, face = first_hits(origins, directions, bake.vertices, bake.faces)
    compared = (((truth.classes == LIT) | (truth.classes == SHADOWED)) & ~truth.band).reshape(-1)
    assert compared.sum() > 1000  # the floor fills much of the view
    points = origins[compared] + t[compared, None] * directions[compared]
    exact = volume_crossings(points, bake.volumes[0], exact=True)
    defined = ~exact.ties
    rendered = result.counts.reshape(-1)[compared]
    assert np.array_equal(rendered[defined], exact.values[defined])
    assert not negative_counts(result, "counter").any()


def test_the_raster_viewport_is_wider_than_the_view_and_centred_on_it():
    """``passes.raster_viewport``: ``RASTER_SCALE`` times the view each way, whole pixels either side of it,
    within the GL's largest viewport (down to the view itself where that leaves no room)."""
    import svrender.passes as passes

    assert passes.RASTER_SCALE == 4
    assert passes.raster_viewport(480, 270, (16384, 16384)) == (-720, -405, 1920, 1080)
    assert passes.raster_viewport(481, 271, (16384, 16384)) == (-721, -406, 1923, 1083)
    assert passes.raster_viewport(8000, 100, (16384, 16384)) == (-4192, -150, 16384, 400)
    assert passes.raster_viewport(16384, 100, (16384, 16384)) == (0, -150, 16384, 400)


def test_a_snapped_frame_leaves_every_target_with_its_own_viewport(zdm2_view, monkeypatch):
    """The snapped passes draw in the wide raster viewport (``gl_pass`` sets it on their target); each gives
    its target back the viewport of its size, so read-backs, clears and the passes of other techniques
    (shadow maps, planar shadows: the standard pipeline) see the view, and the GL's own viewport is the
    view's after a frame."""
    import svrender.passes as passes

    bake, cameras = zdm2_view
    camera = cameras[0]
    seen = []
    real = passes.set_uniform
    with Renderer(bake, "snapped") as renderer:

        def recording(program, name, value):  # the viewport each snapped program draws in, as set
            if name == "u_raster":
                seen.append(tuple(renderer.ctx.viewport))
            real(program, name, value)

        monkeypatch.setattr(passes, "set_uniform", recording)
        for method, backend in (("zfail", "stencil"), ("zpass-offset", "counter")):
            renderer.render(camera, method, backend, measure=True)
        monkeypatch.undo()
        targets = renderer._targets
        size = (0, 0, camera.width, camera.height)
        framebuffers = [targets.color, targets.count, targets.fill, targets.scene]
        assert all(tuple(fbo.viewport) == size for fbo in framebuffers)
        assert tuple(renderer.ctx.viewport) == size
    wide = passes.raster_viewport(camera.width, camera.height, (16384, 16384))
    assert seen and set(seen) == {wide}  # every snapped program drew in the wide one


@pytest.mark.parametrize("backend", ["stencil", "counter"])
def test_light_caps_fail_against_their_own_surface(backend):
    """z-fail counts a light cap as behind the surface it lies on: with snapped depth the cap's depth is
    that surface's bit for bit (same triangle, same shader code), so every lit pixel of a box's sunlit top
    and of the floor counts 0 — none is speckled with false shadow — and the shadowed ones count 1."""
    box = soup([[x, y, z] for x in (-1, 1) for y in (0, 1) for z in (-1, 1)],
               [[0, 1, 3], [0, 3, 2], [4, 6, 7], [4, 7, 5], [0, 4, 5], [0, 5, 1],
                [2, 3, 7], [2, 7, 6], [0, 2, 6], [0, 6, 4], [1, 5, 7], [1, 7, 3]])
    floor = soup([[-6, 0, -6], [6, 0, -6], [6, 0, 6], [-6, 0, 6]], [[0, 2, 1], [0, 3, 2]])
    bake = svgeom.bake([box, floor], [(0.6, 1.0, 0.5, 0.0)], cull=False, clamp=False)
    camera = Camera((-3.0, 4.5, -4.0), (0.0, 0.5, 0.0), (0, 1, 0), 50, 160, 120)
    with Renderer(bake, "snapped") as renderer:
        result = renderer.render(camera, "zfail", backend, measure=False)
    truth = ground_truth(bake, camera)
    lit, shadowed = (truth.classes == LIT) & ~truth.band, (truth.classes == SHADOWED) & ~truth.band
    assert lit.sum() > 3000 and shadowed.sum() > 200
    assert (result.counts[lit] == 0).all() and (result.counts[shadowed] == 1).all()


@pytest.mark.parametrize("method,backend", [("zfail", "stencil"), ("zfail", "counter"), ("auto", "stencil"),
                                            ("zpass-offset", "counter")])
def test_drawing_only_the_volume_triangles_in_view_changes_no_count(crowd, method, backend, monkeypatch):
    """The snapped pipeline draws only the volume triangles that may be in view (``viewcull``: its geometry
    shader costs per triangle drawn); the counts are those of drawing every triangle."""
    import svrender.viewcull as viewcull
    import svrender.volumeshadows as volumeshadows

    bake, cameras = crowd
    dropped = 0
    monkeypatch.setattr(viewcull, "MIN_LEFT_OUT", 0.0)  # (on these views the chunks out of view are few)
    # One renderer for each way, over all the views: a renderer's first frame uploads the bake (~2 s here).
    with Renderer(bake, "snapped") as culling, Renderer(bake, "snapped") as drawing_all:
        for camera in cameras[::5]:
            culled = culling.render(camera, method, backend, measure=False)
            dropped += sum(p.figures["triangles_outside_view"] for p in culled.stats.passes_named("count"))
            with monkeypatch.context() as patch:
                patch.setattr(volumeshadows, "triangles_to_draw", lambda *arguments: None)
                patch.setattr(volumeshadows, "wholly_beyond_the_slab", lambda *arguments: False)
                whole = drawing_all.render(camera, method, backend, measure=False)
            assert sum(p.figures["triangles_outside_view"] for p in whole.stats.passes_named("count")) == 0
            assert np.array_equal(culled.counts, whole.counts) and np.array_equal(culled.image, whole.image)
    assert dropped > 0


@pytest.fixture(scope="module")
def zdm2_view():
    """bench/compare.py's zdm2 view (a non-manifold level: multiplicities above 1) at 240×135."""
    import depth  # noqa: PLC0415  (bench/depth.py, beside fill)

    return depth.compare_view("zdm2", (240, 135))


@pytest.mark.parametrize("method,backend", [("zfail", "stencil"), ("zfail", "counter"), ("auto", "stencil")])
def test_drawing_in_batches_changes_no_count_or_colour(zdm2_view, method, backend, monkeypatch):
    """The snapped pipeline submits its passes in batches, each handed to the rasteriser (``passes._batches``);
    cut into small batches (97 triangles: ranges and multiplicities split unevenly), the counts and images
    (the scene's colours read per-face data at each batch's offset, the deferred lit pass at the triangle
    the depth pass kept) are those of drawing each range whole."""
    import svrender.passes as passes
    import svrender.rawgl as rawgl

    bake, cameras = zdm2_view
    flushes = []
    real_flush = rawgl.flush
    monkeypatch.setattr(rawgl, "flush", lambda: (flushes.append(1), real_flush()))
    with Renderer(bake, "snapped") as renderer:  # measure=True: the fill pass and every query too
        monkeypatch.setattr(passes, "SNAPPED_BATCH_TRIANGLES", 97)
        cut = renderer.render(cameras[0], method, backend, measure=True)
        monkeypatch.setattr(passes, "SNAPPED_BATCH_TRIANGLES", 10**12)
        whole = renderer.render(cameras[0], method, backend, measure=True)
    draws = [sum(p.draw_calls for p in result.stats.passes_named("count")) for result in (cut, whole)]
    assert draws[0] > 10 * draws[1]  # many batches a range: the split is exercised
    # the depth pass too (the per-face data and the triangle it keeps for the lit pass at each batch's offset);
    # the lit pass is deferred: one triangle over the screen, shading the triangles the depth pass kept
    scene_draws = {p.name: p.draw_calls for p in cut.stats.passes if p.name in ("depth+ambient", "lit")}
    assert scene_draws["depth+ambient"] > 10 and scene_draws["lit"] == 1
    # handed over about every 97 triangles (instances counted): at least one flush per 3 draws of the cut frame
    assert 3 * len(flushes) > sum(p.draw_calls for p in cut.stats.passes)
    assert np.array_equal(cut.counts, whole.counts) and np.array_equal(cut.image, whole.image)
    assert cut.counts.max() > 0
    assert [p.name for p in cut.stats.passes] == [p.name for p in whole.stats.passes]
    assert "fill" in [p.name for p in cut.stats.passes]
    for a, b in zip(cut.stats.passes, whole.stats.passes):  # samples passed, fragments, count updates
        assert {k: v for k, v in a.figures.items() if not k.endswith("_ms")} == \
            {k: v for k, v in b.figures.items() if not k.endswith("_ms")}


@pytest.mark.parametrize("start,count,instances", [(0, 0, 1), (5, 1, 1), (3, 100, 1), (7, 1000, 3), (0, 10, 500)])
def test_batches_tile_the_range(start, count, instances, monkeypatch):
    """``passes._batches`` cuts [start, start + count) into consecutive pieces with no gap or overlap,
    each of ``SNAPPED_BATCH_TRIANGLES // instances`` triangles (at least one) but the last; the standard
    pipeline gets the range whole."""
    from types import SimpleNamespace

    import svrender.passes as passes

    monkeypatch.setattr(passes, "SNAPPED_BATCH_TRIANGLES", 97)
    pieces = passes._batches(SimpleNamespace(snapped=True), start, count, instances)
    assert sum(size for _, size in pieces) == count
    assert all(a + n == b for (a, n), (b, _) in zip(pieces, pieces[1:])) and (not pieces or pieces[0][0] == start)
    assert all(size == max(1, 97 // instances) for _, size in pieces[:-1])
    assert passes._batches(SimpleNamespace(snapped=False), start, count, instances) == [(start, count)]


@pytest.mark.parametrize("method,backend", [("zfail", "stencil"), ("auto", "counter")])
def test_the_deferred_lit_pass_shades_what_drawing_the_scene_again_would(zdm2_view, method, backend):
    """The snapped pipeline's lit pass reads the triangle and depth the depth pass kept at each pixel
    (``shaders.LIT_DEFERRED``) instead of drawing the scene again with depth test ``==``: the same pixels lit,
    bit for bit the same colours (zdm2 has no coplanar ties to be lit twice), the same counts."""
    bake, cameras = zdm2_view
    with Renderer(bake, "snapped") as renderer:
        programs = renderer.volume_programs
        deferred = renderer.render(cameras[0], method, backend, measure=False)
        kept, programs.lit_deferred = programs.lit_deferred, None  # the scene drawn again, depth ==
        try:
            drawn = renderer.render(cameras[0], method, backend, measure=False)
        finally:
            programs.lit_deferred = kept
    assert [p.draw_calls for p in deferred.stats.passes_named("lit")] == [1]
    assert [p.draw_calls for p in drawn.stats.passes_named("lit")] != [1]
    lit = (deferred.image != renderer_ambient(bake, cameras[0])).any(axis=2)
    assert lit.sum() > 1000  # a test of lit pixels, not of an unlit frame
    assert np.array_equal(deferred.image, drawn.image) and np.array_equal(deferred.counts, drawn.counts)


def renderer_ambient(bake, camera):
    """The frame with no light (ambient only), rows top-first."""
    with Renderer(bake, "snapped") as renderer:
        return renderer.render(camera, lights=[], measure=False).image


@pytest.fixture(scope="module")
def near_plane_cut():
    """test_render_cases' ``near_plane_cuts_volume`` (the near plane cuts a box over a floor) with both
    subdivided: light caps wholly beyond the near plane in many chunks, and some the near plane cuts."""

    bake = svgeom.bake([_subdivided_box(), _grid_floor(24, upward=True)], [(1, 4, 0.5, 1)])
    return bake, Camera((0.75, 0.2, 0.0), (-3, 0.0, 0.2), (0, 1, 0), 60, 160, 120, near=0.35)


def _subdivided_box():
    """A unit box over the floor, its faces cut into 16 triangles each."""
    import trimesh

    box = trimesh.creation.box((1, 1, 1)).subdivide().subdivide()
    box.apply_translation((0, 0.8, 0))
    return box


def _grid_floor(n: int, upward: bool):
    """The floor y = 0 over [-4, 4]^2 as an n x n grid of quads, two triangles each, wound to face up (or
    down)."""
    ticks = np.linspace(-4.0, 4.0, n + 1)
    x, z = np.meshgrid(ticks, ticks, indexing="ij")
    grid = np.stack([x.ravel(), np.zeros(x.size), z.ravel()], axis=1)
    corner = (np.arange(n)[:, None] * (n + 1) + np.arange(n)[None, :]).ravel()
    quads = np.stack([corner, corner + 1, corner + n + 2, corner + n + 1], axis=1)
    halves = ([0, 1, 2], [0, 2, 3]) if upward else ([0, 2, 1], [0, 3, 2])
    return soup(grid, np.concatenate([quads[:, halves[0]], quads[:, halves[1]]]))


def _left_out(result) -> int:
    return sum(p.figures["triangles_outside_view"] for p in result.stats.passes_named("count"))


@pytest.mark.parametrize("backend", ["stencil", "counter"])
def test_light_caps_beyond_the_near_plane_are_left_out_of_zpass_offset(near_plane_cut, backend, monkeypatch):
    """z-pass-offset counts the light caps' part between the eye and the near plane only; the snapped
    pipeline leaves out the chunks of them wholly beyond it (``viewcull``'s ``clipped``): more than the view
    alone leaves out, and the counts are those of drawing every triangle; the caps the near plane cuts
    still count (leaving every light cap out changes the counts)."""
    import svrender.viewcull as viewcull
    import svrender.volumeshadows as volumeshadows
    from svgeom.volumes import LIGHT_CAP

    bake, camera = near_plane_cut
    monkeypatch.setattr(viewcull, "MIN_TRIANGLES", 0)
    monkeypatch.setattr(viewcull, "MIN_LEFT_OUT", 0.0)
    real = volumeshadows.triangles_to_draw
    with Renderer(bake, "snapped") as renderer:
        culled = renderer.render(camera, "zpass-offset", backend, measure=False)
        with monkeypatch.context() as patch:
            patch.setattr(volumeshadows, "triangles_to_draw",  # the view's planes only
                          lambda bounds, mvp, w_min, clipped, occluded: real(bounds, mvp, w_min,
                                                                             (clipped[0], frozenset()), occluded))
            view_only = renderer.render(camera, "zpass-offset", backend, measure=False)
            patch.setattr(volumeshadows, "triangles_to_draw", lambda *arguments: None)
            whole = renderer.render(camera, "zpass-offset", backend, measure=False)
            patch.setattr(volumeshadows, "triangles_to_draw",  # every light cap left out
                          lambda bounds, *rest: np.repeat(bounds.roles != LIGHT_CAP, bounds.sizes))
            capless = renderer.render(camera, "zpass-offset", backend, measure=False)
    assert _left_out(culled) > _left_out(view_only) + 500  # the near plane's own test left caps out
    assert np.array_equal(culled.counts, whole.counts) and np.array_equal(view_only.counts, whole.counts)
    assert not np.array_equal(capless.counts, whole.counts)  # the caps in the slab count: the test has teeth


@pytest.mark.parametrize("backend", ["stencil", "counter"])
def test_zfail_light_caps_beyond_the_near_plane_are_drawn_depth_free(near_plane_cut, backend, monkeypatch):
    """A z-fail light cap fails GL_LESS against its own surface wherever it is drawn, so the snapped pipeline
    draws the caps wholly beyond the near plane with no depth of their own (``volumeshadows.depth_free_chunks``,
    ``DrawRange.depth_free``): the counts, images and fill figures are those of drawing them with their
    depth — where the near plane cuts the box (the buffers rewritten, each light-cap range split) and from
    afar (every cap depth-free: the volume's own buffers, its ranges flagged). The caps the near plane cuts
    keep their depth (their part before the near plane must be dropped): drawing every cap depth-free
    there changes the counts. (The caps themselves: from afar they would be drawn as fans,
    ``tests/test_cap_fans.py``.)"""
    import svrender.passes as passes
    import svrender.viewcull as viewcull
    import svrender.volumeshadows as volumeshadows
    from svgeom.volumes import LIGHT_CAP

    bake, near = near_plane_cut
    afar = Camera((5.0, 4.0, 6.0), (0.0, 0.5, 0.0), (0, 1, 0), 45, 160, 120)
    monkeypatch.setattr(viewcull, "MIN_TRIANGLES", 0)  # (a small volume is drawn whole, depth and all)
    monkeypatch.setattr(volumeshadows.VolumeShadows, "fanned_objects", lambda *a: None)
    real, chosen, flagged = volumeshadows.depth_free_chunks, [], []
    monkeypatch.setattr(volumeshadows, "depth_free_chunks",
                        lambda bounds, *rest: chosen.append((bounds, real(bounds, *rest))) or chosen[-1][1])
    whole = passes.GpuVolume.with_light_caps_depth_free
    monkeypatch.setattr(passes.GpuVolume, "with_light_caps_depth_free", lambda self: flagged.append(1) or whole(self))
    with Renderer(bake, "snapped") as renderer:
        free = [renderer.render(camera, "zfail", backend, measure=True) for camera in (near, afar)]
        with monkeypatch.context() as patch:
            patch.setattr(volumeshadows, "depth_free_chunks", lambda *a: None)
            with_depth = [renderer.render(camera, "zfail", backend, measure=True) for camera in (near, afar)]
            patch.setattr(volumeshadows, "depth_free_chunks",  # every light cap, the cut ones too
                          lambda bounds, frame, method, drawlist: bounds.roles == LIGHT_CAP)
            all_free = renderer.render(near, "zfail", backend, measure=False)
    (bounds, cut), (_, from_afar) = chosen
    caps = bounds.roles == LIGHT_CAP
    assert 0 < cut[caps].sum() < caps.sum() and from_afar[caps].all()  # some caps free up close, all from afar
    assert flagged == [1]  # from afar: the whole volume's own buffers
    for a, b in zip(free, with_depth):
        assert np.array_equal(a.counts, b.counts) and np.array_equal(a.image, b.image)
        figures = [[(p.name, p.fill, p.figures.get("volume_fragments_weighted")) for p in result.stats.passes
                    if p.name in ("fill", "count")] for result in (a, b)]
        assert figures[0] == figures[1]
    assert not np.array_equal(all_free.counts, with_depth[0].counts)


@pytest.mark.parametrize("backend", ["stencil", "counter"])
def test_depth_free_caps_of_reversed_winding_and_two_lights_count_the_same(near_plane_cut, backend, monkeypatch):
    """The depth-free light caps (above) with the floor wound the other way — its caps drawn in reversed
    ranges (glFrontFace(GL_CW), negative multiplicities) — and two lights in one frame: the same counts,
    images and fill figures as drawing them with their depth."""
    import svrender.viewcull as viewcull
    import svrender.volumeshadows as volumeshadows
    from svgeom.volumes import LIGHT_CAP
    from svrender.drawlist import build_drawlist

    _, camera = near_plane_cut
    bake = svgeom.bake([_subdivided_box(), _grid_floor(16, upward=False)], [(1, 4, 0.5, 1), (-2, 3, 1, 1)])
    monkeypatch.setattr(viewcull, "MIN_TRIANGLES", 0)  # (a small volume is drawn whole, depth and all)
    assert all(build_drawlist(volume, bake.faces).stats["light_caps_reversed"] > 100 for volume in bake.volumes)
    real, chosen, results = volumeshadows.depth_free_chunks, [], []
    for depth_free in (lambda bounds, *rest: chosen.append((bounds, real(bounds, *rest))) or chosen[-1][1],
                       lambda *a: None):
        monkeypatch.setattr(volumeshadows, "depth_free_chunks", depth_free)
        with Renderer(bake, "snapped") as renderer:
            results.append(renderer.render(camera, "zfail", backend, measure=True))
    free, with_depth = results
    assert len(chosen) == 2  # both lights' caps, in chunks of 32
    assert all(c is not None and c[b.roles == LIGHT_CAP].sum() > 3 for b, c in chosen)
    assert np.array_equal(free.counts, with_depth.counts) and np.array_equal(free.image, with_depth.image)
    figures = [[(p.name, p.light, p.fill) for p in result.stats.passes if p.name in ("fill", "count")]
               for result in results]
    assert figures[0] == figures[1]


@pytest.mark.parametrize("backend", ["stencil", "counter"])
def test_zpass_offset_skips_its_light_caps_only_when_all_lie_beyond_the_near_slab(near_plane_cut, backend,
                                                                                  monkeypatch):
    """z-pass-offset draws only the light caps' part in the slab before the near plane; where every cap
    chunk lies beyond it (the demo's view: a volume drawn whole, under ``viewcull.MIN_TRIANGLES``) the
    volume is drawn without them (``volumeshadows.wholly_beyond_the_slab``), with the counts of drawing
    them; where the near plane cuts a box the test says so, and the caps are drawn."""
    import depth  # noqa: PLC0415  (bench/depth.py)
    import svrender.viewcull as viewcull
    import svrender.volumeshadows as volumeshadows

    bake, (camera,) = depth.compare_view("demo", (240, 135))
    with Renderer(bake, "snapped") as renderer:
        skipped = renderer.render(camera, "zpass-offset", backend, measure=False)
        monkeypatch.setattr(volumeshadows, "wholly_beyond_the_slab", lambda *arguments: False)
        drawn = renderer.render(camera, "zpass-offset", backend, measure=False)
    assert _left_out(skipped) > 1000 and _left_out(drawn) == 0
    assert np.array_equal(skipped.counts, drawn.counts) and np.array_equal(skipped.image, drawn.image)
    monkeypatch.undo()
    cut_bake, cut_camera = near_plane_cut
    seen = {}
    real = volumeshadows.wholly_beyond_the_slab
    monkeypatch.setattr(volumeshadows, "wholly_beyond_the_slab",
                        lambda *arguments: seen.setdefault("beyond", real(*arguments)))
    monkeypatch.setattr(viewcull, "MIN_LEFT_OUT", 2.0)
    with Renderer(cut_bake, "snapped") as renderer:
        renderer.render(cut_camera, "zpass-offset", backend, measure=False)
    assert seen == {"beyond": False}
