"""The bake: ``prepare`` once (everything light-independent), then ``bake_light`` per light.

Per light: the scheme of each closed component, one compiled pass over the triangles (facing → casting
weight), one over the edges (c_e), the silhouette, then — before any volume exists — culling and clamping
decide which casters stay and where their volumes end; the volume is built once and certified.
``reference=True`` runs the plain-numpy definitions of every step instead of the kernels: the tests hold
the two to identical volumes.
"""

import time
from collections.abc import Callable, Sequence
from dataclasses import replace

import numpy as np

from . import compiled
from .bakefile import Bake
from .certificate import certify, certify_reference
from .components import GENERAL, ONE_SIDED, component_modes, schemes_for_light
from .counters import edge_counters, facing, facing_certainty, facing_signs
from .cull import BOX_PAD, reduce_for_receivers
from .errors import BadInput
from .intake import CASTER, RECEIVER, SceneMesh
from .lights import Light
from .options import BakeOptions
from .prepared import PreparedScene, prepare
from .scene import Scene
from .volumes import Volume, multiplicity_runs, silhouette

Progress = Callable[[str, int, int], None]


def casting_weights(facing_values: np.ndarray, modes: np.ndarray, labels: np.ndarray) -> np.ndarray:
    """The reference for ``kernels.cast_weights``: ±1 (orientation toward the light) where a triangle casts,
    0 where it does not. General components (mode 0): every triangle casts, reversed where it faces away.
    One-sided components (mode = outward sign): only the triangles whose outward side faces the light cast."""
    signs = facing_signs(facing_values).astype(np.int64)
    mode = modes[labels]
    return np.where((mode != 0) & (signs != mode), 0, signs).astype(np.int8)


def light_weights(prepared: PreparedScene, light: Light, modes: np.ndarray, object_casts: np.ndarray,
                  reference: bool) -> np.ndarray:
    """(F,) int8 casting weight of every triangle for this light."""
    scene, labels = prepared.scene, prepared.components.labels
    if reference:
        weights = casting_weights(facing(scene.vertices, scene.faces, light), modes, labels)
        return np.where(object_casts[scene.object_ids], weights, 0).astype(np.int8)
    kernels = compiled.kernels()
    modes = np.where(object_casts[prepared.component_objects], modes, kernels.NO_CAST).astype(np.int8)
    certain = facing_certainty(*prepared.geometry.scene_box, light.homogeneous)
    return kernels.cast_weights(scene.vertices, prepared.first_corners, prepared.normals, prepared.plane_offsets,
                                light.homogeneous, certain, labels, modes)


def light_counters(prepared: PreparedScene, weights: np.ndarray, reference: bool) -> np.ndarray:
    table = prepared.table
    if reference:
        return edge_counters(table, weights)
    return compiled.kernels().edge_counters(table.edge_triangles, table.fin_edges, table.fin_triangles, weights,
                                            np.zeros(0, table.balance_dtype))


def bake_light(prepared: PreparedScene, light, *, reference: bool = False) -> Volume:
    """One light's certified volume (``light``: a ``Light``, a 4-vector or ``"x,y,z,w"``). The kernels run
    for scenes large enough to pay for them (``compiled.wanted``); ``reference=True`` forces the numpy
    definitions."""
    light = Light.parse(light)
    options, scene, components = prepared.options, prepared.scene, prepared.components
    geometry, outside_cone = geometry_for_light(prepared, light)
    reference = reference or not compiled.wanted(len(scene.faces))
    started = time.perf_counter()
    schemes = schemes_for_light(scene.vertices, scene.faces, components, light, options.general)
    weights = light_weights(prepared, light, component_modes(components, schemes), geometry.casters, reference)
    side_edges, multiplicity, side_ids = silhouette(prepared.table.edges, light_counters(prepared, weights, reference),
                                                    reference)
    volume = Volume(light, scene.vertices, scene.faces, side_edges, multiplicity, weights != 0, weights < 0,
                    options.caps, vertex_objects=geometry.vertex_objects, face_objects=geometry.face_objects,
                    side_ids=side_ids)
    reduction = {"culled_by_cone": outside_cone, "culled_by_reach": 0, "culled_by_occlusion": 0,
                 "clamped_casters": 0, "near_clamped_casters": 0,
                 "volume_triangles_plain": volume.with_caps().triangle_count}
    if options.cull or options.clamp:
        volume, counts = reduce_for_receivers(volume, geometry, options.cull, options.clamp, reference)
        reduction.update(counts)
    reduction["volume_triangles"] = volume.with_caps().triangle_count  # caps counted, as the certificate sees them
    built = time.perf_counter()
    (certify_reference if reference else certify)(volume, prepared.table)  # on the capped volume, always
    certified = time.perf_counter()
    stats = light_statistics(volume, schemes, components, built - started, certified - built)
    return volume.evolved(stats={**stats, "reduction": reduction})


def geometry_for_light(prepared: PreparedScene, light: Light):
    """(the objects' geometry as this light sees it, casters culled by its cone). A spot lights nothing
    outside its cone, and a segment from a point in the cone to the light stays in the cone: objects whose
    boxes miss it (``Light.boxes_meet_cone``) neither receive (with culling or clamping, whose volumes
    then need not reach them) nor cast (with culling) — no count inside the cone changes."""
    geometry, options = prepared.geometry, prepared.options
    if not light.is_spot or not (options.cull or options.clamp):
        return geometry, 0
    outside = ~light.boxes_meet_cone(geometry.boxes)
    dropped = RECEIVER | (CASTER if options.cull else 0)
    roles = np.where(outside, geometry.roles & ~np.uint8(dropped), geometry.roles).astype(np.uint8)
    return replace(geometry, roles=roles), int((outside & geometry.casters).sum()) if options.cull else 0


def bake(meshes: Sequence | SceneMesh | PreparedScene | Scene, lights: Sequence = (),
         options: BakeOptions | None = None, *, roles: Sequence[str] | None = None, progress: Progress | None = None,
         jobs: int = 1, scheduler: str | None = None, **option_fields) -> Bake:
    """Bake exact shadow volumes of ``meshes`` (paths, in-memory meshes — ``trimesh.Trimesh`` or
    ``trimesh.Scene`` —, a ``SceneMesh``, a prepared scene, or a scene file's ``svgeom.scene.Scene``, whose
    lights come first and whose ``[bake]`` options are the default) for every light: ``prepare`` then
    ``bake_light`` for each. Options come as a ``BakeOptions`` or as its fields (``caps=False``,
    ``cull=False``, ...); ``roles`` gives each mesh's role (``"both"``, ``"caster"``, ``"receiver"``):
    receivers that are not casters get no volume. ``jobs``: bake the lights in that many worker processes
    (None: every core when the lights are worth it, ``parallel.bake_lights``); ``scheduler``: on the Dask
    cluster there instead (``svgeom.parallel``); the bake is the same byte for byte."""
    report = progress or (lambda stage, done, total: None)
    if isinstance(meshes, Scene):
        options = options or (replace(meshes.options, **option_fields) if option_fields else meshes.options)
        meshes, lights = replace(meshes, options=options).load(), [*meshes.lights, *lights]
    light_vectors = [Light.parse(light) for light in lights]
    if not light_vectors:
        raise BadInput("no light given (use --light X,Y,Z,W)")
    if isinstance(meshes, PreparedScene):
        prepared = meshes
    else:
        prepared = prepare(meshes, options or BakeOptions(**option_fields), roles=roles, progress=report)
    from .parallel import bake_lights  # noqa: PLC0415  (parallel imports this module)

    return bake_of(prepared, bake_lights(prepared, light_vectors, jobs, scheduler, report))


def bake_of(prepared: PreparedScene, volumes: list[Volume]) -> Bake:
    """The ``Bake`` (what the file holds) of a prepared scene and its lights' volumes."""
    scene, table, components = prepared.scene, prepared.table, prepared.components
    statistics = {
        "intake": {
            "triangles_in": scene.report.triangles_in,
            "vertices_in": scene.report.vertices_in,
            "welded_vertices": scene.report.welded_vertices,
            "triangles": int(len(scene.faces)),
            "dropped_collapsed": scene.report.collapsed_triangles,
            "dropped_zero_area": scene.report.zero_area_triangles,
            "duplicate_triangles": scene.report.duplicate_triangles,
            "polygons_triangulated": scene.report.polygons_triangulated,
            "non_convex_polygons": scene.report.non_convex_polygons,
            "objects": scene.report.objects,
        },
        "edges": {"total": int(len(table.edges)), "by_valence": table.valence_histogram()},
        "components": {"total": components.count, "closed": int(components.closed.sum())},
        "timings": dict(prepared.timings),
    }
    parameters = {
        **prepared.options.as_dict(),
        "weld_tol": scene.report.weld_tol,
        "weld_tolerance_absolute": scene.report.weld_tolerance,
        "box_pad": BOX_PAD,
    }
    return Bake(scene, parameters, statistics, volumes)


def light_statistics(volume, schemes, components, build_seconds, certificate_seconds) -> dict:
    multiplicities, counts = multiplicity_runs(volume.side_multiplicity)
    sizes = components.sizes
    one_sided, general = schemes == ONE_SIDED, schemes == GENERAL
    return {
        "schemes": {
            "one_sided_components": int(np.count_nonzero(one_sided)),
            "general_components": int(np.count_nonzero(general)),
            "one_sided_triangles": int(sizes[one_sided].sum()),
            "general_triangles": int(sizes[general].sum()),
        },
        "casting_triangles": volume.casting_count,
        "silhouette_edges": int(len(volume.side_edges)),
        "side_quads": int(volume.side_multiplicity.sum()),
        "light_cap_triangles": volume.cap_triangle_counts[0],
        "dark_cap_triangles": volume.cap_triangle_counts[1],
        "multiplicity_histogram": {str(int(m)): int(c) for m, c in zip(multiplicities, counts)},
        "certificate": "closed",
        "time_volume_s": build_seconds,
        "time_certificate_s": certificate_seconds,
    }
