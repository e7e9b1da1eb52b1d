"""The one entry point: intake → edge table → components → per light (counters → volume → certificate).

Everything light-independent (welding, the edge table, closed-component classification) is done once;
each light then costs a facing pass, a bincount over half-edges and a certificate check.
"""

import time
from collections.abc import Callable, Sequence

import numpy as np

from .bakefile import Bake
from .certificate import certify
from .components import GENERAL, ONE_SIDED, classify_components, schemes_for_light
from .cull import BOX_PAD, clamp_planes, object_geometry, occlusion_cull, reach_and_extents
from .counters import facing, facing_signs
from .edges import build_edge_table
from .errors import BadInput
from .intake import DEFAULT_WELD_TOL, SceneMesh, caster_faces, load_scene
from .lights import parse_light
from .volumes import DARK_CAP, LIGHT_CAP, build_volume, plane_is_set

Progress = Callable[[str, int, int], None]


def casting_weights(facing_values: np.ndarray, component_scheme: np.ndarray, components) -> np.ndarray:
    """±1 (orientation toward the light) where a triangle casts, 0 where it does not.

    General components: every triangle casts, reversed where it faces away. One-sided components: only the
    triangles whose outward side faces the light cast, with their outward winding.
    """
    signs = facing_signs(facing_values).astype(np.int64)
    one_sided = component_scheme[components.labels] == ONE_SIDED
    front = facing_values * components.outward[components.labels] > 0
    return np.where(one_sided & ~front, 0, signs)


def bake(
    meshes: Sequence,
    lights: Sequence,
    *,
    weld_tol: float = DEFAULT_WELD_TOL,
    caps: bool = True,
    general: bool = False,
    roles: Sequence[str] | None = None,
    cull: bool = True,
    clamp: bool = True,
    progress: Progress | None = None,
) -> Bake:
    """Bake exact shadow volumes of ``meshes`` (paths, or one ``SceneMesh``) for every light.

    ``caps=False`` makes a z-pass-only bake (no caps emitted); ``general=True`` uses the general per-triangle
    scheme for closed components too. ``roles`` gives each mesh's role (``"both"``, ``"caster"``,
    ``"receiver"``): receivers that are not casters get no volume. ``cull`` drops casters wholly in shadow
    or unable to reach any receiver box; ``clamp`` cuts each volume beyond the receiver boxes it reaches.
    Neither changes the shadow state of any point inside a receiver's box.
    """
    report = progress or (lambda stage, done, total: None)
    timings = {}
    started = time.perf_counter()
    light_vectors = [parse_light(light) for light in lights]
    if not light_vectors:
        raise BadInput("no light given (use --light X,Y,Z,W)")
    scene = meshes if isinstance(meshes, SceneMesh) else load_scene(meshes, weld_tol=weld_tol, roles=roles)
    timings["intake_s"] = time.perf_counter() - started
    report("edge table", 0, 1)
    started = time.perf_counter()
    table = build_edge_table(scene.faces)
    timings["edge_table_s"] = time.perf_counter() - started
    started = time.perf_counter()
    components = classify_components(scene.vertices, scene.faces, table)
    geometry = object_geometry(scene.vertices, scene.faces, scene.object_ids, scene.object_roles)
    casters = caster_faces(scene.object_roles, scene.object_ids)
    timings["components_s"] = time.perf_counter() - started
    report("edge table", 1, 1)

    volumes = []
    for index, light in enumerate(light_vectors):
        report("lights", index, len(light_vectors))
        started = time.perf_counter()
        facing_values = facing(scene.vertices, scene.faces, light)
        schemes = schemes_for_light(scene.vertices, scene.faces, components, light, general)
        weights = np.where(casters, casting_weights(facing_values, schemes, components), 0)
        volume = build_volume(scene.vertices, scene.faces, table, light, weights, caps=caps)
        reduction = {"culled_by_reach": 0, "culled_by_occlusion": 0, "clamped_casters": 0,
                     "near_clamped_casters": 0,
                     "volume_triangles_plain": int(len(volume.with_caps().indices))}
        if cull or clamp:
            reach, farthest, nearest, wedges = reach_and_extents(scene.vertices, geometry, light)
            casting_objects = np.bincount(scene.object_ids, weights=weights != 0, minlength=len(geometry.roles)) > 0
            alive = casting_objects.copy()
            if cull:
                alive &= (reach & geometry.receivers[None, :]).any(axis=1)
                reduction["culled_by_reach"] = int((casting_objects & ~alive).sum())
                before = alive.sum()
                alive = occlusion_cull(volume, geometry, alive, alive)
                reduction["culled_by_occlusion"] = int(before - alive.sum())
                weights = np.where(alive[scene.object_ids], weights, 0)
            planes, near = (clamp_planes(scene.vertices, geometry, light, wedges, reach, farthest, nearest, alive)
                            if clamp else (None, None))
            if not caps:
                near = None  # a near plane's caps float in space: a z-pass-only bake has no caps to draw there
            reduction["clamped_casters"] = 0 if planes is None else int(plane_is_set(planes).sum())
            reduction["near_clamped_casters"] = 0 if near is None else int(plane_is_set(near).sum())
            volume = build_volume(scene.vertices, scene.faces, table, light, weights, caps=caps,
                                  vertex_clamp=None if planes is None else planes[geometry.vertex_objects],
                                  vertex_near=None if near is None else near[geometry.vertex_objects])
            volume.reach, volume.clamp_planes, volume.near_planes = reach, planes, near
        reduction["volume_triangles"] = int(len(volume.with_caps().indices))
        built = time.perf_counter()
        certify(volume)  # always on the capped volume: a z-pass-only bake's caps are implicit, not absent
        certified = time.perf_counter()
        volume.stats = light_statistics(volume, schemes, components, built - started, certified - built)
        volume.stats["reduction"] = reduction
        volumes.append(volume)
    report("lights", len(light_vectors), len(light_vectors))

    statistics = {
        "intake": {
            "triangles_in": scene.report.triangles_in,
            "vertices_in": scene.report.vertices_in,
            "welded_vertices": scene.report.welded_vertices,
            "triangles": int(len(scene.faces)),
            "dropped_collapsed": scene.report.collapsed_triangles,
            "dropped_zero_area": scene.report.zero_area_triangles,
            "duplicate_triangles": scene.report.duplicate_triangles,
            "objects": scene.report.objects,
        },
        "edges": {"total": int(len(table.edges)), "by_valence": table.valence_histogram()},
        "components": {"total": components.count, "closed": int(components.closed.sum())},
        "timings": timings,
    }
    parameters = {
        "weld_tol": weld_tol,
        "weld_tolerance_absolute": scene.report.weld_tolerance,
        "caps": caps,
        "general": general,
        "cull": cull,
        "clamp": clamp,
        "box_pad": BOX_PAD,
    }
    return Bake(scene.vertices, scene.faces, scene.object_ids, scene.object_names, scene.sources,
                parameters, statistics, volumes, scene.object_roles)


def light_statistics(volume, schemes, components, build_seconds, certificate_seconds) -> dict:
    multiplicities, counts = np.unique(volume.side_multiplicity, return_counts=True)
    triangles_per_component = np.bincount(components.labels, minlength=components.count)
    caps = int(volume.casting.sum())
    return {
        "schemes": {
            "one_sided_components": int((schemes == ONE_SIDED).sum()),
            "general_components": int((schemes == GENERAL).sum()),
            "one_sided_triangles": int(triangles_per_component[schemes == ONE_SIDED].sum()),
            "general_triangles": int(triangles_per_component[schemes == GENERAL].sum()),
        },
        "casting_triangles": caps,
        "silhouette_edges": int(len(volume.side_edges)),
        "side_quads": int(volume.side_multiplicity.sum()),
        "light_cap_triangles": sum(g.count for g in volume.groups if g.role == LIGHT_CAP),
        "dark_cap_triangles": sum(g.count for g in volume.groups if g.role == DARK_CAP),
        "multiplicity_histogram": {str(int(m)): int(c) for m, c in zip(multiplicities, counts)},
        "certificate": "closed",
        "time_volume_s": build_seconds,
        "time_certificate_s": certificate_seconds,
    }
