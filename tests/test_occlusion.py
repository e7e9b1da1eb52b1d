"""Occlusion culling of volume chunks against the depth pass (``svrender.occlusion``, the snapped pipeline):
the depth pyramid's bounds, and counts unchanged where the chunks that cannot count are left out."""

import sys
from pathlib import Path

import numpy as np
import pytest

from svrender import occlusion
from svrender.renderer import Renderer

sys.path.insert(0, str(Path(__file__).resolve().parent.parent / "bench"))


def test_the_pyramid_bounds_the_largest_depth_of_every_rectangle():
    """``DepthPyramid.largest`` is at least the largest depth over the rectangle (it reads blocks that
    contain it), exactly it for a single pixel, and on odd sizes reads no value the image does not hold."""
    rng = np.random.default_rng(3)
    for height, width in ((135, 240), (1, 1), (7, 13), (64, 64), (270, 480)):
        depth = rng.random((height, width)).astype(np.float32)
        pyramid = occlusion.depth_pyramid(depth)
        assert pyramid.highest[-1].shape == (1, 1) and pyramid.highest[-1][0, 0] == depth.max()
        x0, y0 = rng.integers(0, width, 500), rng.integers(0, height, 500)
        x1 = np.minimum(width - 1, x0 + rng.integers(0, width, 500) // rng.integers(1, 9, 500))
        y1 = np.minimum(height - 1, y0 + rng.integers(0, height, 500) // rng.integers(1, 9, 500))
        largest = pyramid.largest(x0, y0, x1, y1)
        exact = np.array([depth[c:d + 1, a:b + 1].max() for a, b, c, d in zip(x0, x1, y0, y1)])
        assert (largest >= exact).all() and np.isin(largest, depth).all()
        assert np.array_equal(pyramid.largest(x0, y0, x0, y0), depth[y0, x0])


@pytest.fixture(scope="module")
def zdm2_view():
    """bench/compare.py's zdm2 view at 240×135: the eye in a room whose walls hide much of the volume."""
    import depth  # noqa: PLC0415  (bench/depth.py)

    return depth.compare_view("zdm2", (240, 135))


def left_out(result) -> int:
    return sum(p.figures["triangles_occluded"] for p in result.stats.passes_named("count"))


@pytest.mark.parametrize("method,backend", [("zpass-offset", "stencil"), ("zpass-offset", "counter"),
                                            ("zpass", "counter")])
def test_leaving_out_the_chunks_the_depth_pass_hides_changes_no_count(zdm2_view, method, backend, monkeypatch):
    """On zdm2's view z-pass-offset and z-pass leave out thousands of volume triangles that lie wholly
    behind the surfaces they would be seen over, and every count and colour is that of drawing them; leaving
    out also the chunks up to 0.01 in front of those surfaces changes counts (the test has teeth)."""
    bake, (camera,) = zdm2_view
    with Renderer(bake, "snapped") as renderer:
        culled = renderer.render(camera, method, backend, measure=False)
        monkeypatch.setattr(occlusion, "OCCLUSION", False)
        whole = renderer.render(camera, method, backend, measure=False)
        monkeypatch.setattr(occlusion, "OCCLUSION", True)
        monkeypatch.setattr(occlusion, "DEPTH_QUANTUM", -0.01)
        too_many = renderer.render(camera, method, backend, measure=False)
    assert left_out(culled) > 2000 and left_out(whole) == 0 and left_out(too_many) > left_out(culled)
    assert np.array_equal(culled.counts, whole.counts) and np.array_equal(culled.image, whole.image)
    assert not np.array_equal(too_many.counts, whole.counts)


def behind_depth_free(result) -> int:
    return sum(p.figures["triangles_behind_depth_free"] for p in result.stats.passes_named("count"))


@pytest.mark.parametrize("backend", ["stencil", "counter"])
def test_zfail_draws_the_chunks_the_depth_pass_hides_depth_free(zdm2_view, backend, monkeypatch):
    """z-fail counts every fragment behind the surfaces: the chunks wholly behind them are drawn depth-free
    (the test NEVER or ALWAYS, no depth computed), none left out, every count and colour that of drawing
    them with their depths; taking also the chunks up to 0.01 in front of those surfaces for hidden changes
    counts (the test has teeth)."""
    bake, (camera,) = zdm2_view
    with Renderer(bake, "snapped") as renderer:
        free = renderer.render(camera, "zfail", backend, measure=False)
        monkeypatch.setattr(occlusion, "OCCLUSION", False)
        tested = renderer.render(camera, "zfail", backend, measure=False)
        monkeypatch.setattr(occlusion, "OCCLUSION", True)
        monkeypatch.setattr(occlusion, "DEPTH_QUANTUM", -0.01)
        too_many = renderer.render(camera, "zfail", backend, measure=False)
    assert left_out(free) == 0 and behind_depth_free(free) > 2000 and behind_depth_free(tested) == 0
    assert behind_depth_free(too_many) > behind_depth_free(free)
    assert np.array_equal(free.counts, tested.counts) and np.array_equal(free.image, tested.image)
    assert not np.array_equal(too_many.counts, tested.counts)
