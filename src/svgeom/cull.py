"""Per-light reductions that never change a receiver point's shadow state: caster culling and clamping.

All tests are conservative in exact geometry, at one resolution — no depth map, no sampling:

* **Reach** — a caster's volume is the set of points behind it as seen from the light, so it lies inside
  the light's cone (point light) or prism (directional light) around the caster, and farther from the light
  than the caster's box. A receiver box whose bounding sphere lies outside that cone, or wholly nearer than
  the caster, cannot meet the volume. A caster that reaches no receiver box is culled.
* **Occlusion** — a caster O whose (padded) box is wholly inside the volume V_S of the other remaining
  casters S is culled: every point behind O is then behind S, so V_O ⊆ V_S and removing V_O changes no
  count from 0 to > 0. "Wholly inside" is proven as: no triangle of V_S's surface meets the box (exact
  triangle–box separating-axis tests on sides truncated where they can no longer reach the box) and the
  box's centre is shadowed by S. Casters are tested one at a time against the casters not yet culled, so
  the union of all volumes never changes, whatever the order.
* **Clamping** — each remaining caster's volume is cut by one plane beyond the farthest receiver box it
  reaches: ``n · x <= c`` with n the direction from the light to the caster (the light direction for a
  directional light). Inside every receiver box the clamped volume equals the infinite one.
"""

from dataclasses import dataclass

import numpy as np

from .intake import CASTER, RECEIVER
from .reference import segment_crossings

#: Receiver and caster boxes are padded by this fraction of the scene diagonal, so that flat receivers
#: (a floor) have thickness and points on them are strictly inside.
BOX_PAD = 1e-3
#: A point light's clamp plane is used only if every vertex of the caster lies within this angle of the
#: axis (a caster that surrounds the light cannot be cut by one plane).
MAX_CLAMP_ANGLE_DEG = 80.0


@dataclass
class ObjectGeometry:
    """Per-object boxes and the vertex → object map, computed once per bake."""

    vertex_objects: np.ndarray  # (N,) object of each vertex (objects never share vertices)
    boxes: np.ndarray  # (O, 2, 3) padded axis-aligned boxes
    roles: np.ndarray  # (O,) uint8 role flags

    @property
    def casters(self) -> np.ndarray:
        return (self.roles & CASTER) != 0

    @property
    def receivers(self) -> np.ndarray:
        return (self.roles & RECEIVER) != 0


def object_geometry(vertices, faces, object_ids, roles) -> ObjectGeometry:
    vertex_objects = np.zeros(len(vertices), np.int64)
    vertex_objects[faces.reshape(-1)] = np.repeat(object_ids, 3)
    count = len(roles)
    low = np.full((count, 3), np.inf)
    high = np.full((count, 3), -np.inf)
    np.minimum.at(low, vertex_objects, vertices)
    np.maximum.at(high, vertex_objects, vertices)
    pad = BOX_PAD * float(np.linalg.norm(vertices.max(axis=0) - vertices.min(axis=0)))
    return ObjectGeometry(vertex_objects, np.stack([low - pad, high + pad], axis=1), np.asarray(roles, np.uint8))


def _box_corners(boxes: np.ndarray) -> np.ndarray:
    """(B, 8, 3) corners of (B, 2, 3) boxes."""
    pick = np.array([[i, j, k] for i in (0, 1) for j in (0, 1) for k in (0, 1)])
    return np.stack([boxes[:, pick[:, axis], axis] for axis in range(3)], axis=-1)


def reach_matrix(vertices, geometry: ObjectGeometry, light: np.ndarray) -> np.ndarray:
    """(O, O) bool: caster i's volume may meet receiver j's box (conservative: True when unsure)."""
    boxes = geometry.boxes
    centres = boxes.mean(axis=1)
    radii = np.linalg.norm(boxes[:, 1] - boxes[:, 0], axis=1) / 2
    objects = geometry.vertex_objects
    count = len(boxes)
    if light[3] == 0.0:
        u = -light[:3] / np.linalg.norm(light[:3])  # away from the light
        offset = vertices - centres[objects]
        perpendicular = np.linalg.norm(offset - np.outer(offset @ u, u), axis=1)
        footprint = np.zeros(count)
        np.maximum.at(footprint, objects, perpendicular)
        nearest = np.full(count, np.inf)
        np.minimum.at(nearest, objects, vertices @ u)
        gap = centres[None, :, :] - centres[:, None, :]  # caster i -> receiver j
        axis_distance = np.linalg.norm(gap - (gap @ u)[..., None] * u, axis=2)
        beside = axis_distance > footprint[:, None] + radii[None, :]
        in_front = (centres @ u + radii)[None, :] < nearest[:, None]
        return ~(beside | in_front)
    position = light[:3]
    axis = centres - position
    axis_length = np.linalg.norm(axis, axis=1)
    axis = axis / np.where(axis_length > 0, axis_length, 1.0)[:, None]
    to_vertex = vertices - position
    vertex_distance = np.linalg.norm(to_vertex, axis=1)
    cosine = np.einsum("ij,ij->i", to_vertex, axis[objects]) / np.where(vertex_distance > 0, vertex_distance, 1.0)
    widest = np.full(count, 1.0)
    np.minimum.at(widest, objects, cosine)
    half_angle = np.arccos(np.clip(widest, -1.0, 1.0))
    inside_own_box = np.all((boxes[:, 0] <= position) & (position <= boxes[:, 1]), axis=1)
    box_distance = np.linalg.norm(np.maximum(np.maximum(boxes[:, 0] - position, position - boxes[:, 1]), 0), axis=1)
    to_receiver = centres - position
    receiver_distance = np.linalg.norm(to_receiver, axis=1)
    light_in_sphere = receiver_distance <= radii
    angular_radius = np.arcsin(np.clip(radii / np.where(light_in_sphere, 1.0, receiver_distance), 0, 1))
    direction = to_receiver / np.where(receiver_distance > 0, receiver_distance, 1.0)[:, None]
    between = np.arccos(np.clip(axis @ direction.T, -1.0, 1.0))  # (caster, receiver)
    outside_cone = between > half_angle[:, None] + angular_radius[None, :]
    in_front = (receiver_distance + radii)[None, :] < box_distance[:, None]
    unsure = inside_own_box | (half_angle >= np.pi / 2)
    return unsure[:, None] | light_in_sphere[None, :] | ~(outside_cone | in_front)


def triangles_meet_box(triangles: np.ndarray, low: np.ndarray, high: np.ndarray) -> np.ndarray:
    """(T,) bool: triangle (T,3,3) overlaps the closed box [low, high] (Akenine-Möller's 13-axis SAT)."""
    centre, half = (low + high) / 2, (high - low) / 2
    v = triangles - centre
    edges = np.stack([v[:, 1] - v[:, 0], v[:, 2] - v[:, 1], v[:, 0] - v[:, 2]], axis=1)
    separated = np.any(v.min(axis=1) > half, axis=1) | np.any(v.max(axis=1) < -half, axis=1)
    normal = np.cross(edges[:, 0], edges[:, 1])
    plane_radius = np.abs(normal) @ half
    plane_offset = np.einsum("ij,ij->i", normal, v[:, 0])
    separated |= np.abs(plane_offset) > plane_radius
    basis = np.eye(3)
    for k in range(3):
        for axis in basis:
            a = np.cross(edges[:, k], axis)  # (T, 3)
            projections = np.einsum("tij,tj->ti", v, a)
            radius = np.abs(a) @ half
            separated |= (projections.min(axis=1) > radius) | (projections.max(axis=1) < -radius)
    return ~separated


def truncated_surface(volume, vertex_objects, reach_distance: float):
    """The finite part of a volume's surface that can come within ``reach_distance`` of the light (point
    light) or before the plane ``x · u = reach_distance`` (directional): (T, 3, 3) triangles, their object,
    and a flag for sides that cannot be bounded (an edge through the light)."""
    light = volume.light
    a = volume.vertices[volume.side_edges[:, 0]]
    b = volume.vertices[volume.side_edges[:, 1]]
    if light[3] == 0.0:
        u = -light[:3] / np.linalg.norm(light[:3])
        far_a = a + np.maximum(reach_distance - a @ u, 0)[:, None] * u
        far_b = b + np.maximum(reach_distance - b @ u, 0)[:, None] * u
        unbounded = np.zeros(len(a), bool)
    else:
        position = light[:3]
        edge = b - a
        t = np.clip(np.einsum("ij,ij->i", position - a, edge) / np.maximum(np.einsum("ij,ij->i", edge, edge), 1e-300),
                    0, 1)
        height = np.linalg.norm(a + t[:, None] * edge - position, axis=1)
        unbounded = height <= 1e-12 * reach_distance
        scale = np.maximum(reach_distance / np.where(unbounded, 1.0, height), 1.0)[:, None]
        far_a, far_b = position + scale * (a - position), position + scale * (b - position)
    sides = np.concatenate([np.stack([a, far_a, b], axis=1), np.stack([b, far_a, far_b], axis=1)])
    side_objects = np.tile(vertex_objects[volume.side_edges[:, 0]], 2)
    caps = volume.vertices[volume.faces[volume.casting]]
    cap_objects = vertex_objects[volume.faces[volume.casting][:, 0]]
    return (np.concatenate([sides, caps]), np.concatenate([side_objects, cap_objects]),
            np.concatenate([np.tile(unbounded, 2), np.zeros(len(caps), bool)]))


def occlusion_cull(volume, geometry: ObjectGeometry, candidates: np.ndarray, alive: np.ndarray) -> np.ndarray:
    """Cull the candidate casters whose box lies wholly inside the other remaining casters' volume.

    ``alive`` (O,) marks casters whose volumes are present; returns the updated ``alive``.
    """
    alive = alive.copy()
    if not candidates.any() or alive.sum() < 2:
        return alive  # nothing to cull, or no other caster to be in the shadow of
    light = volume.light
    boxes = geometry.boxes
    corners = _box_corners(boxes[alive | candidates]).reshape(-1, 3)
    if light[3] == 0.0:
        reach_distance = float((corners @ (-light[:3] / np.linalg.norm(light[:3]))).max())
    else:
        reach_distance = float(np.linalg.norm(corners - light[:3], axis=1).max())
    triangles, objects, unbounded = truncated_surface(volume, geometry.vertex_objects, reach_distance)
    low, high = triangles.min(axis=1), triangles.max(axis=1)
    face_objects = geometry.vertex_objects[volume.faces[:, 0]]
    order = np.flatnonzero(candidates)
    for o in order[np.argsort(-np.linalg.norm(boxes[order].mean(axis=1) - light[:3] * light[3], axis=1))]:
        others = alive.copy()
        others[o] = False
        if not others.any():
            continue
        box_low, box_high = boxes[o]
        centre = (box_low + box_high) / 2
        weights = volume.casting & others[face_objects]
        if segment_crossings(centre[None], light, volume.vertices, volume.faces, weights=weights)[0] <= 0:
            continue  # the box's centre is lit by the others: O is not wholly in their shadow
        nearby = others[objects] & np.all(low <= box_high, axis=1) & np.all(high >= box_low, axis=1)
        if (nearby & unbounded).any():
            continue
        if not triangles_meet_box(triangles[nearby], box_low, box_high).any():
            alive[o] = False
    return alive


def clamp_planes(vertices, geometry: ObjectGeometry, light: np.ndarray, reach: np.ndarray,
                 alive: np.ndarray) -> np.ndarray:
    """(O, 4) world planes (n, c): caster o's volume is kept where n · x <= c. n = 0: not clamped."""
    count = len(geometry.boxes)
    planes = np.zeros((count, 4))
    receivers = geometry.receivers
    corners = _box_corners(geometry.boxes)  # (O, 8, 3)
    objects = geometry.vertex_objects
    if light[3] == 0.0:
        normals = np.broadcast_to(-light[:3] / np.linalg.norm(light[:3]), (count, 3)).copy()
        origins = np.zeros((count, 3))
        usable = np.ones(count, bool)
    else:
        origins = np.broadcast_to(light[:3], (count, 3))
        axis = geometry.boxes.mean(axis=1) - light[:3]
        normals = axis / np.maximum(np.linalg.norm(axis, axis=1, keepdims=True), 1e-300)
        to_vertex = vertices - light[:3]
        cosine = np.einsum("ij,ij->i", to_vertex, normals[objects]) / np.maximum(
            np.linalg.norm(to_vertex, axis=1), 1e-300)
        widest = np.full(count, 1.0)
        np.minimum.at(widest, objects, cosine)
        usable = widest > np.cos(np.radians(MAX_CLAMP_ANGLE_DEG))
    own = np.full(count, -np.inf)
    np.maximum.at(own, objects, np.einsum("ij,ij->i", vertices - origins[objects], normals[objects]))
    # Depth along each caster's normal of every receiver corner: (caster, receiver, corner).
    depth = np.einsum("rki,oi->ork", corners, normals) - np.einsum("oi,oi->o", origins, normals)[:, None, None]
    reached = reach & receivers[None, :]
    farthest = np.where(reached, depth.max(axis=2), -np.inf).max(axis=1)
    clamped = alive & usable & reached.any(axis=1)
    far = np.maximum(farthest, own)
    far = far + 1e-9 * np.abs(far) + 1e-12  # strictly beyond the last receiver corner
    planes[clamped, :3] = normals[clamped]
    planes[clamped, 3] = far[clamped] + np.einsum("oi,oi->o", normals, origins)[clamped]
    return planes
