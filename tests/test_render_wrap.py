"""Counts of 256: the 8-bit stencil wraps to 0 there. The renderer falls back to the exact counter for a
light whose fill bound reaches 256 (and says so); with the fallback off, the wrap is real and reported.

The scene is 256 parallel squares stacked above a floor under a light overhead: a floor point under the
whole stack is crossed by 256 triangles on its way to the light, so its count is exactly 256.
"""

import numpy as np
import pytest
import trimesh

import svgeom
from svrender import Camera
from svrender.renderer import Renderer
from svrender.verify import compare, ground_truth

LAYERS = 256


@pytest.fixture(scope="module")
def stack(tmp_path_factory):
    folder = tmp_path_factory.mktemp("wrap")
    vertices, faces = [], []
    for k in range(LAYERS):
        y = 0.5 + 0.002 * k
        base = len(vertices)
        vertices += [[-0.4, y, -0.4], [0.4, y, -0.4], [0.4, y, 0.4], [-0.4, y, 0.4]]
        faces += [[base, base + 2, base + 1], [base, base + 3, base + 2]]
    trimesh.Trimesh(np.array(vertices), faces, process=False).export(folder / "stack.ply")
    floor = np.array([[-2, 0, -2], [2, 0, -2], [2, 0, 2], [-2, 0, 2]], float)
    trimesh.Trimesh(floor, [[0, 2, 1], [0, 3, 2]], process=False).export(folder / "floor.ply")
    bake = svgeom.bake([str(folder / "stack.ply"), str(folder / "floor.ply")], [(0.05, 4.0, 0.02, 1)])
    camera = Camera((0.0, 1.2, 2.2), (0, 0.1, 0), (0, 1, 0), 50, 160, 120)
    truth = ground_truth(bake, camera, 0)
    with Renderer(bake) as renderer:
        results = {(m, b): renderer.render(camera, m, b) for m in ("zpass", "zfail") for b in ("stencil", "counter")}
        results.update({(m, "raw stencil"): renderer.render(camera, m, "stencil", wrap_fallback=False)
                        for m in ("zpass", "zfail")})
    return bake, truth, results


@pytest.mark.parametrize("method", ["zpass", "zfail"])
def test_counter_reaches_256_exactly(stack, method):
    _, truth, results = stack
    counter = results[method, "counter"]
    assert counter.counts.max() == LAYERS
    assert compare(counter.mask, truth)["mismatches"] == 0


@pytest.mark.parametrize("method", ["zpass", "zfail"])
def test_stencil_at_risk_falls_back_to_the_counter(stack, method):
    _, truth, results = stack
    stencil, counter = results[method, "stencil"], results[method, "counter"]
    assert np.array_equal(stencil.mask, counter.mask) and np.array_equal(stencil.counts, counter.counts)
    assert compare(stencil.mask, truth)["mismatches"] == 0
    entry = stencil.stats.lights[0]
    assert entry.backend == "counter" and entry.stencil_wrap["fallback"] == "counter"
    assert entry.stencil_wrap["pixels_at_risk"] >= int((counter.counts == LAYERS).sum())
    assert any("counted with the counter backend instead" in w for w in stencil.stats.warnings)


@pytest.mark.parametrize("method", ["zpass", "zfail"])
def test_raw_stencil_wraps_and_says_so(stack, method):
    _, truth, results = stack
    stencil, counter = results[method, "raw stencil"], results[method, "counter"]
    full = counter.counts == LAYERS
    assert full.sum() > 100
    assert (stencil.counts[full] == 0).all()  # 256 mod 256
    assert np.array_equal(stencil.counts, counter.counts % 256)  # exact modulo 256 everywhere
    report = compare(stencil.mask, truth)
    assert report["false_light"] > 0  # the wrapped pixels read as lit: the failure is real ...
    wrap = stencil.stats.lights[0].stencil_wrap
    assert wrap["pixels_at_risk"] >= full.sum()  # ... and it is reported, with the exact damage
    assert wrap["checked"] and wrap["wrapped_pixels"] == int((full & counter.coverage).sum())
    assert (truth.classes[full & counter.coverage] != -1).all()
    assert any("wrap" in w for w in stencil.stats.warnings)


def test_no_wrap_warning_for_shallow_scenes(tmp_path):
    box = trimesh.creation.box((1, 1, 1))
    box.apply_translation((0, 1, 0))
    box.export(tmp_path / "box.ply")
    bake = svgeom.bake([str(tmp_path / "box.ply")], [(1, 4, 1, 1)])
    with Renderer(bake) as renderer:
        result = renderer.render(Camera((3, 3, 3), (0, 0.5, 0), (0, 1, 0), 45, 64, 48), "zfail", "stencil")
    assert result.stats.lights[0].stencil_wrap["pixels_at_risk"] == 0
    assert result.stats.lights[0].backend == "stencil"
    assert not result.stats.warnings
