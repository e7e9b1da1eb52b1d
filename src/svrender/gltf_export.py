"""svkit's glTF layout: a bake as an engine can draw it (docs/FORMAT.md, "glTF export").

``svkit export BAKE.svb -o OUT.glb|.gltf`` writes the scene and, per light, the volume exactly as
``svrender`` draws it — indexed, with its points at infinity kept at infinity:

* the scene: one POSITION accessor of all N welded vertices, one mesh (one primitive) and one node per
  object, named after it, ``extras.svkit`` its object index (the renderer's colour) and role;
* the lights as ``KHR_lights_punctual`` lights on nodes (a spot or directional light shines along its node's
  −Z, as the extension says);
* per light one mesh ``light{i} volume`` over the light's *extended vertex buffer*, 2N vertices: POSITION
  is where the vertex is drawn when it is finite — the scene vertex, or where a near or clamp plane moved it
  (computed in float64) — and the custom attribute ``_EXTRUDE`` is 1 where it goes to infinity instead,
  to the point ``(p · L.w − L.xyz, 0)`` (the vertex shader's rule), 0 otherwise. One primitive per draw
  range of ``svrender.drawlist`` — sides by multiplicity (with a near-clamped caster's floating light caps),
  dark caps, light caps in the scene's own vertex order (``front_face: "cw"`` for the reversed ones) —
  each with ``extras.svkit`` {role, multiplicity, front_face}; the mesh's ``extras.svkit`` holds the light
  (vector, kind, cone) and which roles each counting method draws.

The Khronos glTF validator reports no error and no warning on these files (``tests/test_gltf_export.py``).
"""

import base64
import json
import struct

import numpy as np

from svgeom.bakefile import write_atomic
from svgeom.errors import BadInput
from svgeom.intake import ROLE_FLAGS
from svgeom.volumes import DARK_CAP, LIGHT_CAP, SIDE

from .counting import COUNTING
from .drawlist import build_drawlist

FLOAT, UNSIGNED_INT = 5126, 5125
ARRAY_BUFFER, ELEMENT_ARRAY_BUFFER = 34962, 34963
TRIANGLES = 4
ROLE_KEYS = {SIDE: "side", LIGHT_CAP: "light_cap", DARK_CAP: "dark_cap"}
#: What each counting method draws, by role key (``svrender.counting``).
METHOD_ROLES = {name: sorted(ROLE_KEYS[role] for role in method.roles) for name, method in COUNTING.items()}


class _Binary:
    """The one buffer: arrays appended 4-byte aligned, each with its buffer view and accessor."""

    def __init__(self):
        self.chunks, self.length, self.views, self.accessors = [], 0, [], []

    def add(self, array: np.ndarray, kind: str, target: int, bounds: bool = False) -> int:
        data = np.ascontiguousarray(array).tobytes()
        self.views.append({"buffer": 0, "byteOffset": self.length, "byteLength": len(data), "target": target})
        self.chunks += [data, b"\x00" * (-len(data) % 4)]
        self.length += len(data) + (-len(data) % 4)
        accessor = {"bufferView": len(self.views) - 1, "componentType": FLOAT if array.dtype == np.float32
                    else UNSIGNED_INT, "count": int(array.size // {"SCALAR": 1, "VEC3": 3}[kind]), "type": kind}
        if bounds:
            flat = array.reshape(accessor["count"], -1)
            accessor["min"] = [float(x) for x in flat.min(axis=0)]
            accessor["max"] = [float(x) for x in flat.max(axis=0)]
        self.accessors.append(accessor)
        return len(self.accessors) - 1

    def data(self) -> bytes:
        return b"".join(self.chunks)


def _rotation_to(direction: np.ndarray) -> list[float]:
    """The unit quaternion (x, y, z, w) turning −Z onto ``direction`` (a glTF light's shining axis)."""
    d = np.asarray(direction, np.float64) / np.linalg.norm(direction)
    axis = np.cross([0.0, 0.0, -1.0], d)
    cosine = float(-d[2])
    if np.linalg.norm(axis) < 1e-12:
        return [0.0, 0.0, 0.0, 1.0] if cosine > 0 else [0.0, 1.0, 0.0, 0.0]
    half = np.arccos(np.clip(cosine, -1.0, 1.0)) / 2
    axis = axis / np.linalg.norm(axis) * np.sin(half)
    return [float(axis[0]), float(axis[1]), float(axis[2]), float(np.cos(half))]


def _punctual(light, index: int) -> tuple[dict, dict]:
    """(KHR_lights_punctual light, its node) of a ``Light``."""
    record = {"type": light.kind, "color": list(light.color), "intensity": light.intensity,
              "name": light.name or f"light {index}"}
    if light.range is not None:
        record["range"] = light.range
    node = {"name": f"light {index}", "extensions": {"KHR_lights_punctual": {"light": index}}}
    if light.directional:
        node["rotation"] = _rotation_to(-light.homogeneous[:3])
    else:
        node["translation"] = [float(x) for x in light.position]
    if light.is_spot:
        record["spot"] = {"innerConeAngle": light.inner_cone, "outerConeAngle": light.outer_cone}
        node["rotation"] = _rotation_to(light.spot_axis)
    return record, node


def _volume_mesh(binary: _Binary, volume, faces: np.ndarray, index: int) -> dict:
    extended = volume.extended_vertices()
    at_infinity = extended[:, 3] == 0
    scene_copies = np.concatenate([volume.vertices, volume.vertices])
    positions = np.where(at_infinity[:, None], scene_copies, extended[:, :3]).astype(np.float32)
    attributes = {"POSITION": binary.add(positions, "VEC3", ARRAY_BUFFER, bounds=True),
                  "_EXTRUDE": binary.add(at_infinity.astype(np.float32), "SCALAR", ARRAY_BUFFER)}
    drawlist = build_drawlist(volume, faces, fans=False)  # the bake's own caps, as its format says
    primitives = []
    for draw in drawlist.ranges:
        if not draw.count:
            continue
        rows = drawlist.indices[draw.start:draw.start + draw.count]
        primitives.append({
            "attributes": attributes, "mode": TRIANGLES,
            "indices": binary.add(rows.astype(np.uint32).reshape(-1), "SCALAR", ELEMENT_ARRAY_BUFFER),
            "extras": {"svkit": {"role": ROLE_KEYS[draw.role], "multiplicity": int(draw.multiplicity),
                                 "front_face": "cw" if draw.clockwise else "ccw"}}})
    light = volume.light
    extras = {"light": index, "vector": [float(x) for x in light.homogeneous], "kind": light.kind,
              "has_caps": bool(volume.has_caps), "methods": METHOD_ROLES}
    if light.is_spot:
        extras["spot"] = {"direction": [float(x) for x in light.spot_axis], "inner_cone": light.inner_cone,
                          "outer_cone": light.outer_cone}
    return {"name": f"light{index} volume", "primitives": primitives, "extras": {"svkit": extras}}


def gltf_parts(bake, lights=None) -> tuple[dict, bytes]:
    """(glTF JSON, binary buffer) of the scene, its lights and the chosen lights' volumes (default all)."""
    chosen = list(range(len(bake.volumes))) if lights is None else [int(i) for i in lights]
    for index in chosen:
        if not 0 <= index < len(bake.volumes):
            raise BadInput(f"light {index}: the bake has {len(bake.volumes)} lights")
    binary = _Binary()
    faces = np.asarray(bake.faces, np.int64)
    scene_positions = binary.add(np.asarray(bake.vertices, np.float32), "VEC3", ARRAY_BUFFER, bounds=True)
    role_names = {flag: name for name, flag in ROLE_FLAGS.items()}
    meshes, nodes = [], []
    for obj, name in enumerate(bake.object_names):
        own = faces[np.asarray(bake.object_ids) == obj].astype(np.uint32)
        if not len(own):
            continue
        extras = {"svkit": {"object": obj, "role": role_names[int(bake.object_roles[obj])]}}
        meshes.append({"name": name, "primitives": [{
            "attributes": {"POSITION": scene_positions}, "mode": TRIANGLES,
            "indices": binary.add(own.reshape(-1), "SCALAR", ELEMENT_ARRAY_BUFFER)}], "extras": extras})
        nodes.append({"name": name, "mesh": len(meshes) - 1, "extras": extras})
    punctual = []
    for index in chosen:
        record, node = _punctual(bake.volumes[index].light, index)
        record_index = len(punctual)
        punctual.append(record)
        node["extensions"]["KHR_lights_punctual"]["light"] = record_index
        nodes.append(node)
        meshes.append(_volume_mesh(binary, bake.volumes[index], faces, index))
        nodes.append({"name": f"light{index} volume", "mesh": len(meshes) - 1})
    if not any(m["primitives"] for m in meshes[len(meshes) - len(chosen):]) and chosen:
        raise BadInput("nothing to export: the chosen lights' volumes are empty (no caster casts)")
    document = {
        "asset": {"version": "2.0", "generator": "svkit (svrender.gltf_export)"},
        "extensionsUsed": ["KHR_lights_punctual"],
        "extensions": {"KHR_lights_punctual": {"lights": punctual}},
        "scene": 0, "scenes": [{"name": "svkit bake", "nodes": list(range(len(nodes)))}],
        "nodes": nodes, "meshes": meshes,
        "accessors": binary.accessors, "bufferViews": binary.views,
        "buffers": [{"byteLength": binary.length}],
        "extras": {"svkit": {"format": "svkit-gltf", "version": 1,
                             "layout": "docs/FORMAT.md, glTF export"}},
    }
    return document, binary.data()


def glb_bytes(document: dict, data: bytes) -> bytes:
    text = json.dumps(document, separators=(",", ":")).encode()
    text += b" " * (-len(text) % 4)
    data += b"\x00" * (-len(data) % 4)
    total = 12 + 8 + len(text) + 8 + len(data)
    return (b"glTF" + struct.pack("<II", 2, total) + struct.pack("<II", len(text), 0x4E4F534A) + text
            + struct.pack("<II", len(data), 0x004E4942) + data)


def export_gltf(bake, path, lights=None) -> int:
    """Write the layout above as .glb (binary) or .gltf (JSON with the buffer embedded); returns the number
    of volume triangles written."""
    document, data = gltf_parts(bake, lights)
    if str(path).lower().endswith(".gltf"):
        document["buffers"][0]["uri"] = "data:application/octet-stream;base64," + base64.b64encode(data).decode()
        payload = json.dumps(document, indent=1).encode()
    else:
        payload = glb_bytes(document, data)
    write_atomic(path, payload)
    volume_meshes = [m for m in document["meshes"] if "extras" in m]
    return sum(document["accessors"][p["indices"]]["count"] // 3 for m in volume_meshes for p in m["primitives"])
