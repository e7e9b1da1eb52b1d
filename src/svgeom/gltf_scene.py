"""What a glTF scene brings besides its meshes: its lights (``KHR_lights_punctual``) as svkit ``Light``s,
and its perspective cameras.

trimesh flattens a glTF scene's meshes to world space but ignores lights and cameras, so the JSON is read
here: every node of the default scene, with its world transform (the node's ``matrix``, or translation ·
rotation · scale, times its parents'). A camera looks along its node's −Z with +Y up. A point light sits at the node's
origin: ``(x, y, z, 1)``. A directional light shines along the node's −Z axis, so the vector toward it is
the node's +Z axis: ``(dx, dy, dz, 0)``. A spot light sits at the node's origin and shines along its −Z
axis, with the extension's ``innerConeAngle`` (default 0) and ``outerConeAngle`` (default π/4). Colour,
intensity, range and name are kept.
"""

import json
import struct
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from .errors import BadInput
from .lights import DEFAULT_OUTER_CONE, Light

GLB_MAGIC = b"glTF"
JSON_CHUNK = 0x4E4F534A


def gltf_document(path) -> dict:
    """The glTF JSON of a .gltf or .glb file."""
    path = Path(path)
    data = path.read_bytes()
    try:
        if data[:4] == GLB_MAGIC:
            length, kind = struct.unpack_from("<II", data, 12)
            if kind != JSON_CHUNK:
                raise ValueError("first chunk is not JSON")
            return json.loads(data[20:20 + length].decode("utf-8"))
        return json.loads(data.decode("utf-8"))
    except (ValueError, UnicodeDecodeError, struct.error, RecursionError) as error:
        raise BadInput(f"{path}: not a readable glTF file ({error})") from None


def _local_matrix(node: dict) -> np.ndarray:
    if "matrix" in node:
        return np.asarray(node["matrix"], np.float64).reshape(4, 4).T  # glTF stores columns
    x, y, z, w = node.get("rotation", (0.0, 0.0, 0.0, 1.0))
    rotation = np.array([[1 - 2 * (y * y + z * z), 2 * (x * y - z * w), 2 * (x * z + y * w)],
                         [2 * (x * y + z * w), 1 - 2 * (x * x + z * z), 2 * (y * z - x * w)],
                         [2 * (x * z - y * w), 2 * (y * z + x * w), 1 - 2 * (x * x + y * y)]])
    matrix = np.eye(4)
    matrix[:3, :3] = rotation * np.asarray(node.get("scale", (1.0, 1.0, 1.0)), np.float64)[None, :]
    matrix[:3, 3] = node.get("translation", (0.0, 0.0, 0.0))
    return matrix


def _scene_nodes(path, document: dict):
    """Yield (node index, node, world matrix) for every node of the default scene, parents first."""
    nodes = document.get("nodes", [])
    scenes = document.get("scenes", [])
    children = {c for n in nodes for c in n.get("children", [])}
    roots = scenes[document.get("scene", 0)].get("nodes", []) if scenes else \
        [i for i in range(len(nodes)) if i not in children]
    stack, seen = [(int(i), np.eye(4)) for i in reversed(roots)], set()
    while stack:
        index, parent = stack.pop()
        if index in seen or not 0 <= index < len(nodes):
            raise BadInput(f"{path}: node {index} is out of range or part of a cycle")
        seen.add(index)
        node = nodes[index]
        world = parent @ _local_matrix(node)
        yield index, node, world
        stack.extend((int(c), world) for c in reversed(node.get("children", [])))


def punctual_lights(path) -> list[Light]:
    """The default scene's punctual lights, in node order (empty: none)."""
    path = Path(path)
    if path.suffix.lower() not in (".gltf", ".glb"):
        return []
    document = gltf_document(path)
    lights = document.get("extensions", {}).get("KHR_lights_punctual", {}).get("lights", [])
    if not lights:
        return []
    found = []
    for index, node, world in _scene_nodes(path, document):
        reference = node.get("extensions", {}).get("KHR_lights_punctual", {}).get("light")
        if reference is not None:
            if not isinstance(reference, int) or not 0 <= reference < len(lights):
                raise BadInput(f"{path}: node {index} names light {reference!r}, which does not exist")
            found.append(_light(path, lights[reference], reference, world))
    return found


@dataclass(frozen=True)
class SceneCamera:
    """A glTF perspective camera placed by its node: where it is, what it looks at, its vertical field of
    view in degrees and its near plane."""

    name: str
    eye: np.ndarray
    target: np.ndarray
    up: np.ndarray
    fov: float
    near: float | None


def scene_cameras(path) -> list[SceneCamera]:
    """The default scene's perspective cameras, in node order (orthographic ones are skipped: svkit's
    camera is perspective)."""
    path = Path(path)
    if path.suffix.lower() not in (".gltf", ".glb"):
        return []
    document = gltf_document(path)
    cameras = document.get("cameras", [])
    found = []
    for index, node, world in _scene_nodes(path, document):
        reference = node.get("camera")
        if reference is None:
            continue
        if not isinstance(reference, int) or not 0 <= reference < len(cameras):
            raise BadInput(f"{path}: node {index} names camera {reference!r}, which does not exist")
        camera = cameras[reference]
        if camera.get("type") != "perspective":
            continue
        perspective = camera.get("perspective", {})
        eye = world[:3, 3]
        forward, up = -world[:3, 2], world[:3, 1]
        name = camera.get("name") or node.get("name") or f"camera {reference}"
        found.append(SceneCamera(name, eye, eye + forward / max(np.linalg.norm(forward), 1e-300), up,
                                 float(np.degrees(perspective.get("yfov", np.radians(45.0)))),
                                 perspective.get("znear")))
    return found


def find_camera(paths, which: str) -> SceneCamera:
    """The camera ``which`` (a name, or an index into all cameras of ``paths`` in order) — one line naming
    the cameras there are when it is not found."""
    cameras = [camera for path in paths for camera in scene_cameras(path)]
    if which.isdigit() and int(which) < len(cameras):
        return cameras[int(which)]
    for camera in cameras:
        if camera.name == which:
            return camera
    names = ", ".join(f"{i}: {c.name}" for i, c in enumerate(cameras)) or "none"
    raise BadInput(f"--camera {which!r}: no such glTF camera in the bake's inputs (cameras: {names})")


def _light(path, light: dict, index: int, world: np.ndarray) -> Light:
    kind = light.get("type")
    name = f"light {index}" + (f" ({light['name']})" if light.get("name") else "")
    if kind not in ("point", "directional", "spot"):
        raise BadInput(f"{path}: {name} has unknown type {kind!r}")
    details = {"color": light.get("color", (1.0, 1.0, 1.0)), "intensity": float(light.get("intensity", 1.0)),
               "range": light.get("range"), "name": str(light.get("name", ""))}
    toward = world[:3, 2]  # the node's +Z: the reverse of the direction it shines along
    length = np.linalg.norm(toward)
    if kind != "point" and not length > 0:
        raise BadInput(f"{path}: {name} has a degenerate transform (no direction)")
    try:
        if kind == "point":
            return Light.point(world[:3, 3], **details)
        if kind == "directional":
            return Light.directional_toward(toward / length, **details)
        spot = light.get("spot", {})
        return Light.spot(world[:3, 3], -toward / length, float(spot.get("outerConeAngle", DEFAULT_OUTER_CONE)),
                          float(spot.get("innerConeAngle", 0.0)), **details)
    except (BadInput, TypeError, ValueError) as error:
        raise BadInput(f"{path}: {name}: {error}") from None
