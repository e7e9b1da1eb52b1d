"""Caster culling and clamping: what is culled, and that no receiver point or pixel changes."""

import numpy as np
import pytest
import trimesh

import svgeom
from conftest import write_ply
from svgeom.intake import load_scene
from svgeom.reference import winding_numbers
from svgeom.verify import all_agree, verify_bake
from svrender import Camera, render
from svrender.verify import LIT, SHADOWED, ground_truth

ABOVE = (0.2, 6.0, 0.3, 1.0)
SUN = (0.15, 1.0, 0.1, 0.0)


def box(path, extents, centre):
    mesh = trimesh.creation.box(extents=extents)
    mesh.apply_translation(centre)
    return write_ply(path, mesh.vertices, mesh.faces)


@pytest.fixture
def scene_files(tmp_path):
    """A floor (receiver only), a wide slab high up, a small box wholly in its shadow, a box peeking out of
    it, and a box far to the side whose shadow misses the floor."""
    return {
        "floor": box(tmp_path / "floor.ply", (4, 0.1, 4), (0, -0.05, 0)),
        "slab": box(tmp_path / "slab.ply", (2.4, 0.1, 2.4), (0, 2.5, 0)),
        "hidden": box(tmp_path / "hidden.ply", (0.4, 0.4, 0.4), (0.1, 0.8, 0.1)),
        "peeking": box(tmp_path / "peeking.ply", (0.4, 0.4, 0.4), (1.45, 0.8, 0.0)),
        "aside": box(tmp_path / "aside.ply", (0.4, 0.4, 0.4), (9.0, 0.5, 0.0)),
    }


def bake_pair(files, lights, **options):
    paths = [files[k] for k in ("slab", "hidden", "peeking", "aside", "floor")]
    roles = ["both", "both", "both", "caster", "receiver"]  # "aside" would receive its own shadow otherwise
    plain = svgeom.bake(paths, lights, roles=roles, cull=False, clamp=False, **options)
    reduced = svgeom.bake(paths, lights, roles=roles, **options)
    return plain, reduced, paths, roles


@pytest.mark.parametrize("light", [ABOVE, SUN], ids=["point", "directional"])
def test_hidden_caster_is_culled_peeking_one_is_not(scene_files, light):
    _, reduced, _, _ = bake_pair(scene_files, [light])
    volume = reduced.volumes[0]
    reduction = volume.stats["reduction"]
    object_of = {name.split(".")[0]: i for i, name in enumerate(reduced.object_names)}
    alive = np.bincount(reduced.object_ids, weights=volume.casting, minlength=len(object_of)) > 0
    assert not alive[object_of["hidden"]], "a caster wholly in the slab's shadow must be culled"
    assert alive[object_of["peeking"]], "a caster peeking out of the shadow must not be culled"
    assert alive[object_of["slab"]]
    assert not alive[object_of["floor"]]  # receivers that are not casters get no volume
    assert reduction["culled_by_occlusion"] == 1
    assert not alive[object_of["aside"]] and reduction["culled_by_reach"] == 1
    assert reduction["clamped_casters"] == 2


@pytest.mark.parametrize("light", [ABOVE, SUN], ids=["point", "directional"])
def test_shadow_state_in_receiver_boxes_is_unchanged(scene_files, light):
    plain, reduced, paths, roles = bake_pair(scene_files, [light])
    scene = load_scene(paths, roles=roles)
    assert all_agree(verify_bake(reduced, scene, points=600, seed=3))
    assert all_agree(verify_bake(plain, scene, points=300, seed=4))
    # Directly: plain and reduced bakes give the same shadow state everywhere in the floor's box,
    # including the air just above it where receivers could be.
    rng = np.random.default_rng(5)
    points = rng.uniform((-2, -0.09, -2), (2, 0.3, 2), size=(2000, 3))
    floor_box = points[:, 1] <= 0.0 + 0.004  # inside the padded floor box
    before = winding_numbers(points, plain.volumes[0]) > 0
    after = winding_numbers(points, reduced.volumes[0]) > 0
    assert floor_box.sum() > 300 and before[floor_box].any()
    assert np.array_equal(before[floor_box], after[floor_box])


def test_receiver_partly_inside_a_volume(tmp_path):
    """A tall receiver box sticking up through the slab's shadow volume."""
    files = {
        "slab": box(tmp_path / "slab.ply", (2.0, 0.1, 2.0), (0, 2.5, 0)),
        "pillar": box(tmp_path / "pillar.ply", (0.3, 3.5, 0.3), (0.9, 1.75, 0.0)),
        "floor": box(tmp_path / "floor.ply", (4, 0.1, 4), (0, -0.05, 0)),
    }
    paths = [files["slab"], files["pillar"], files["floor"]]
    roles = ["caster", "receiver", "receiver"]
    for light in (ABOVE, SUN):
        reduced = svgeom.bake(paths, [light], roles=roles)
        assert all_agree(verify_bake(reduced, load_scene(paths, roles=roles), points=600, seed=1))


CAMERAS = {
    "overview": Camera((4.0, 3.5, 5.0), (0.0, 0.0, 0.0), (0, 1, 0), 50, 96, 72),
    "low": Camera((3.0, 0.6, 2.0), (0.0, 0.2, 0.0), (0, 1, 0), 60, 96, 72),
    "eye in clamped volume": Camera((0.3, 1.5, 0.2), (1.5, 0.0, 1.0), (0, 1, 0), 70, 96, 72),
}


@pytest.mark.parametrize("light", [ABOVE, SUN], ids=["point", "directional"])
@pytest.mark.parametrize("view", list(CAMERAS))
def test_rendered_masks_identical_on_receiver_pixels(scene_files, light, view):
    plain, reduced, _, _ = bake_pair(scene_files, [light])
    camera = CAMERAS[view]
    truth = ground_truth(plain, camera)
    receivers = (truth.classes == LIT) | (truth.classes == SHADOWED)
    assert receivers.sum() > 500
    methods = ["zfail", "zpass-offset", "auto"] + ([] if view == "eye in clamped volume" else ["zpass"])
    fills = {}
    for method in methods:
        for backend in ("stencil", "counter"):
            before = render(plain, camera, method, backend)
            after = render(reduced, camera, method, backend)
            # Inside the 1-px boundary band the two volumes' edges are the same planes rasterised from
            # different vertices: a pixel whose centre lies on the shadow boundary may flip there.
            outside = receivers & ~truth.band
            assert np.array_equal(before.mask[outside], after.mask[outside]), (method, backend)
            assert (receivers & truth.band & (before.mask != after.mask)).sum() <= 0.01 * receivers.sum()
            fills[method, backend] = (before.stats, after.stats)
    if view == "eye in clamped volume":
        stats = render(reduced, camera, "auto").stats
        assert stats.lights[0].eye_count > 0 and stats.lights[0].method == "zfail"
    fill = [p.fill.volume_fragments for p in fills["zfail", "stencil"][0].passes_named("count")]
    fill_after = [p.fill.volume_fragments for p in fills["zfail", "stencil"][1].passes_named("count")]
    assert fill_after[0] < fill[0]  # culling and clamping always save fill here


@pytest.mark.parametrize("light", [ABOVE, SUN], ids=["point", "directional"])
def test_caster_only_volume_starts_at_the_receivers(tmp_path, light):
    """A caster that receives nothing and hovers over a floor: its volume is only needed inside the
    floor's box, so it gets a near plane too; shadow state and rendered masks stay the same."""
    files = {"cube": box(tmp_path / "cube.ply", (0.6, 0.6, 0.6), (0.2, 1.6, 0.1)),
             "floor": box(tmp_path / "floor.ply", (4, 0.1, 4), (0, -0.05, 0))}
    paths, roles = [files["cube"], files["floor"]], ["caster", "receiver"]
    plain = svgeom.bake(paths, [light], roles=roles, cull=False, clamp=False)
    reduced = svgeom.bake(paths, [light], roles=roles)
    assert reduced.volumes[0].stats["reduction"]["near_clamped_casters"] == 1
    assert all_agree(verify_bake(reduced, load_scene(paths, roles=roles), points=600, seed=2))
    camera = Camera((3.0, 2.5, 3.5), (0.0, 0.0, 0.0), (0, 1, 0), 50, 96, 72)
    truth = ground_truth(plain, camera)
    receivers = (truth.classes == LIT) | (truth.classes == SHADOWED)
    for method in ("zfail", "zpass-offset", "auto", "zpass"):
        before, after = render(plain, camera, method), render(reduced, camera, method)
        assert np.array_equal(before.mask[receivers & ~truth.band], after.mask[receivers & ~truth.band]), method
        fill = before.stats.passes_named("count")[0].fill.volume_fragments
        fill_after = after.stats.passes_named("count")[0].fill.volume_fragments
        assert fill_after < fill / 2, method


def test_z_pass_only_bake_gets_no_near_plane(tmp_path):
    """A near plane's caps float in space and z-pass must cross them; a bake without caps keeps none."""
    files = {"cube": box(tmp_path / "cube.ply", (0.6, 0.6, 0.6), (0.2, 1.6, 0.1)),
             "floor": box(tmp_path / "floor.ply", (4, 0.1, 4), (0, -0.05, 0))}
    paths, roles = [files["cube"], files["floor"]], ["caster", "receiver"]
    reduced = svgeom.bake(paths, [ABOVE], roles=roles, caps=False)
    assert reduced.volumes[0].stats["reduction"]["near_clamped_casters"] == 0
    assert reduced.volumes[0].stats["reduction"]["clamped_casters"] == 1
    assert all_agree(verify_bake(reduced, load_scene(paths, roles=roles), points=400, seed=3))
    plain = svgeom.bake(paths, [ABOVE], roles=roles, cull=False, clamp=False, caps=False)
    camera = Camera((3.0, 2.5, 3.5), (0.0, 0.0, 0.0), (0, 1, 0), 50, 96, 72)
    truth = ground_truth(plain, camera)
    keep = ((truth.classes == LIT) | (truth.classes == SHADOWED)) & ~truth.band
    assert np.array_equal(render(plain, camera, "zpass").mask[keep], render(reduced, camera, "zpass").mask[keep])


def test_reach_lists_answer_as_their_matrix():
    """``Reach`` keeps each caster's boxes as a list: it gives back the matrix it was made from, and the
    casters that may meet some wanted box are the matrix's rows that hold one (none for empty lists)."""
    from svgeom.reach import Reach

    rng = np.random.default_rng(3)
    matrix = rng.random((40, 40)) < 0.1
    matrix[5] = False  # a caster that meets nothing
    reach = Reach.from_matrix(matrix)
    assert np.array_equal(reach.matrix(), matrix) and reach.offsets[-1] == matrix.sum()
    for wanted in (rng.random(40) < 0.3, np.zeros(40, bool), np.ones(40, bool)):
        assert np.array_equal(reach.casters_meeting(wanted), (matrix & wanted[None, :]).any(axis=1))
    assert not reach.casters_meeting(np.ones(40, bool))[5]
