"""Writing baked volumes as ordinary meshes (PLY, OBJ, glTF binary) for MeshLab or Blender.

Points at infinity are placed at a finite distance D: for a point light at ``L + D · d/|d|`` (a sphere of
radius D around the light), for a directional light at ``centre + D · d/|d|``, where d is the extrusion
direction. Multiplicity and role are kept as face properties in PLY, as group names in OBJ and as one named
mesh per (light, role, multiplicity) in glTF. (A .glb or .gltf export is by default the indexed layout of
``svrender.gltf_export``, with points at infinity kept; this finite one is ``svkit export --finite D``.)
"""

import io
from pathlib import Path

import numpy as np

from .bakefile import write_atomic
from .errors import BadInput
from .intake import diagonal
from .volumes import ROLE_NAMES

FORMATS = (".ply", ".obj", ".glb", ".gltf")
#: The suffixes whose default export is the indexed layout (``svrender.gltf_export``), not a finite soup.
GLTF_SUFFIXES = (".glb", ".gltf")
#: Points at infinity are placed this many scene diagonals away unless a distance is given.
DEFAULT_DISTANCE_DIAGONALS = 10.0


def export_distance(vertices, distance: float | None) -> float:
    """The distance at which points at infinity are placed (default: ``DEFAULT_DISTANCE_DIAGONALS`` scene
    diagonals), checked."""
    if distance is None:
        distance = DEFAULT_DISTANCE_DIAGONALS * diagonal(vertices)
    if not (np.isfinite(distance) and distance > 0):
        raise BadInput(f"export distance {distance}: must be a finite number > 0")
    return float(distance)


def volume_mesh(volume, distance: float | None = None):
    """One light's volume as a ``trimesh.Trimesh`` for inspection (``Volume.to_trimesh``): finite triangles
    (``finite_triangles``), with ``face_attributes`` ``multiplicity`` and ``role`` per triangle."""
    import trimesh  # noqa: PLC0415  (trimesh costs ~0.3 s to import; only inspection needs it)

    positions, multiplicity, role = finite_triangles(volume, export_distance(volume.vertices, distance))
    return trimesh.Trimesh(positions.reshape(-1, 3), np.arange(3 * len(positions)).reshape(-1, 3), process=False,
                           face_attributes={"multiplicity": multiplicity, "role": role})


def finite_triangles(volume, distance: float) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(T,3,3) positions with w = 0 corners placed at ``distance``, plus multiplicity and role."""
    triangles, multiplicity, role = volume.expand()
    xyz, w = triangles[..., :3], triangles[..., 3]
    direction = xyz / np.maximum(np.linalg.norm(xyz, axis=-1, keepdims=True), 1e-300)
    anchor = volume.vertices.mean(axis=0) if volume.light.directional else volume.light.position
    placed = np.where((w == 0)[..., None], anchor + distance * direction, xyz)
    return placed, multiplicity, role


def _ply_bytes(positions, multiplicity, role, light_index) -> bytes:
    count = len(positions)
    header = (
        "ply\nformat binary_little_endian 1.0\ncomment svkit shadow volume export\n"
        f"element vertex {3 * count}\nproperty double x\nproperty double y\nproperty double z\n"
        f"element face {count}\nproperty list uchar int vertex_indices\n"
        "property int multiplicity\nproperty uchar role\nproperty int light\nend_header\n"
    ).encode()
    face = np.zeros(count, dtype=[("n", "u1"), ("v", "<i4", 3), ("m", "<i4"), ("r", "u1"), ("l", "<i4")])
    face["n"] = 3
    face["v"] = np.arange(3 * count).reshape(-1, 3)
    face["m"], face["r"], face["l"] = multiplicity, role, light_index
    return header + positions.reshape(-1, 3).astype("<f8").tobytes() + face.tobytes()


def _obj_bytes(positions, multiplicity, role, light_index) -> bytes:
    out = io.StringIO()
    out.write("# svkit shadow volume export: groups are light<i>_<role>_m<multiplicity>\n")
    np.savetxt(out, positions.reshape(-1, 3), fmt="v %.9g %.9g %.9g")
    keys = np.stack([light_index, role, multiplicity], axis=1)
    order = np.lexsort(keys.T[::-1])
    corners = np.arange(1, 3 * len(positions) + 1).reshape(-1, 3)
    groups, starts = np.unique(keys[order], axis=0, return_index=True)
    for (light, r, m), start, stop in zip(groups, starts, list(starts[1:]) + [len(order)]):
        out.write(f"g light{light}_{ROLE_NAMES[int(r)].replace(' ', '_')}_m{m}\n")
        np.savetxt(out, corners[order[start:stop]], fmt="f %d %d %d")
    return out.getvalue().encode()


def _glb_bytes(positions, multiplicity, role, light_index, file_type: str = "glb") -> bytes:
    import trimesh  # noqa: PLC0415  (trimesh costs ~0.3 s to import; only this writer needs it)

    scene = trimesh.Scene()
    keys = np.stack([light_index, role, multiplicity], axis=1)
    groups, inverse = np.unique(keys, axis=0, return_inverse=True)
    for group, (light, r, m) in enumerate(groups):
        selected = positions[inverse.reshape(-1) == group]
        mesh = trimesh.Trimesh(selected.reshape(-1, 3), np.arange(3 * len(selected)).reshape(-1, 3), process=False)
        scene.add_geometry(mesh, node_name=f"light{light}_{ROLE_NAMES[int(r)].replace(' ', '_')}_m{m}")
    exported = scene.export(file_type=file_type, embed_buffers=True) if file_type == "gltf" else \
        scene.export(file_type="glb")
    return exported["model.gltf"] if file_type == "gltf" else exported


def _gltf_bytes(positions, multiplicity, role, light_index) -> bytes:
    return _glb_bytes(positions, multiplicity, role, light_index, "gltf")


def export_volumes(bake, path, distance: float | None = None, lights=None) -> int:
    """Write the chosen lights' volumes to ``path`` (format from its suffix); returns the triangle count."""
    path = Path(path)
    suffix = path.suffix.lower()
    if suffix not in FORMATS:
        raise BadInput(f"{path}: unsupported export format {suffix or '(none)'} (use .ply, .obj, .glb or .gltf)")
    distance = export_distance(bake.vertices, distance)
    chosen = range(len(bake.volumes)) if lights is None else lights
    blocks = []
    for index in chosen:
        if not 0 <= index < len(bake.volumes):
            raise BadInput(f"light {index}: the bake has {len(bake.volumes)} lights")
        positions, multiplicity, role = finite_triangles(bake.volumes[index], distance)
        blocks.append((positions, multiplicity, role, np.full(len(role), index, np.int64)))
    positions, multiplicity, role, light_index = (np.concatenate(parts) for parts in zip(*blocks))
    if not len(positions):
        raise BadInput(f"{path}: nothing to export (the chosen lights' volumes are empty: no caster casts)")
    writer = {".ply": _ply_bytes, ".obj": _obj_bytes, ".glb": _glb_bytes, ".gltf": _gltf_bytes}[suffix]
    write_atomic(path, writer(positions, multiplicity, role, light_index))
    return len(positions)
