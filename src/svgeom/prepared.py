"""The light-independent half of a bake, computed once per scene and shared by every light.

``prepare`` welds and cleans the meshes (intake), builds the edge table, the triangles' planes, the
components (closed, outward sign, padded boxes) and the objects' boxes and roles. ``bake_light`` then does
only what depends on the light. Nothing in a ``PreparedScene`` changes after it is built, so one prepared
scene can serve any number of lights, in any order, from any thread.
"""

import time
from collections.abc import Sequence
from dataclasses import dataclass, field

import numpy as np

from . import compiled
from .components import Components, classify_components
from .cull import BOX_PAD, ObjectGeometry, object_geometry
from .edges import EdgeTable, build_edge_table
from .intake import OfScene, SceneMesh, diagonal, load_scene
from .options import BakeOptions


@dataclass(frozen=True, eq=False)
class PreparedScene(OfScene):
    scene: SceneMesh
    options: BakeOptions
    table: EdgeTable
    normals: np.ndarray  # (F, 3) (b - a) × (c - a) of each triangle (lengths are taken where needed)
    plane_offsets: np.ndarray  # (F,) n · a: with the normal, the triangle's plane (the facing shortcut's)
    components: Components
    geometry: ObjectGeometry
    first_corners: np.ndarray  # (F,) int32 first vertex of each triangle: the point the facing test uses
    component_objects: np.ndarray  # (C,) the object of each component (components never span objects)
    timings: dict = field(default_factory=dict)  # seconds per stage: intake, edge table, components


def triangle_planes_reference(vertices: np.ndarray, faces: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """(normals (F, 3), offsets (F,)): the unnormalised normals as ``counters.facing`` computes them and
    their dot product with the first corner, summed x, y, z in turn — the definition ``kernels.triangle_planes``
    reproduces bit for bit."""
    a, b, c = (vertices[faces[:, k]] for k in range(3))
    normals = np.cross(b - a, c - a)
    return normals, normals[:, 0] * a[:, 0] + normals[:, 1] * a[:, 1] + normals[:, 2] * a[:, 2]


def prepare(meshes: Sequence | SceneMesh, options: BakeOptions | None = None, roles=None,
            progress=None) -> PreparedScene:
    """Load (paths or in-memory meshes, with optional per-mesh ``roles``) or take a ``SceneMesh``, and
    compute everything a light does not change (``options``: default ``BakeOptions()``).
    ``progress(stage, done, total)``: each stage as it goes (reading, welding, edge table, components)."""
    report = progress or (lambda stage, done, total: None)
    options = BakeOptions() if options is None else options
    started = time.perf_counter()
    scene = meshes if isinstance(meshes, SceneMesh) else load_scene(meshes, weld_tol=options.weld_tol, roles=roles,
                                                                     max_triangles=options.max_triangles,
                                                                     progress=report)
    timings = {"intake_s": time.perf_counter() - started}
    report("edge table", 0, 1)
    started = time.perf_counter()
    table = build_edge_table(scene.faces)
    report("edge table", 1, 1)
    report("components", 0, 1)
    timings["edge_table_s"] = time.perf_counter() - started
    started = time.perf_counter()
    if compiled.wanted(len(scene.faces)):
        normals, offsets = compiled.kernels().triangle_planes(scene.vertices, scene.faces)
    else:
        normals, offsets = triangle_planes_reference(scene.vertices, scene.faces)
    pad = BOX_PAD * diagonal(scene.vertices)
    components = classify_components(scene.vertices, scene.faces, table, pad)
    geometry = object_geometry(scene.vertices, scene.faces, scene.object_ids, scene.object_roles, indexed=True)
    component_objects = np.zeros(components.count, np.int64)
    component_objects[components.labels] = scene.object_ids
    timings["components_s"] = time.perf_counter() - started
    report("components", 1, 1)
    return PreparedScene(scene, options, table, normals, offsets, components, geometry,
                         scene.faces[:, 0].astype(np.int32), component_objects, timings)
