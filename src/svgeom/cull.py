"""Per-light reductions that never change a receiver point's shadow state: caster culling and clamping.

All tests are conservative in exact geometry, at one resolution — no depth map, no sampling:

* **Reach** — a caster's volume is the set of points behind it as seen from the light, so it lies inside
  a *wedge*: the pyramid from a point light bounding the caster's perspective footprint, or the prism along
  a directional light bounding its parallel footprint. A receiver box the wedge does not meet cannot meet
  the volume (a bounding-sphere test first, then an exact linear programme over the box and the wedge).
  A caster that reaches no receiver box is culled.
* **Occlusion** — a caster O whose (padded) box is wholly inside the volume V_S of the other remaining
  casters S is culled: every point behind O is then behind S, so V_O ⊆ V_S and removing V_O changes no
  count from 0 to > 0. "Wholly inside" is proven as: no triangle of V_S's surface meets the box (exact
  triangle–box separating-axis tests on sides truncated where they can no longer reach the box) and the
  box's centre is shadowed by S. Casters are tested one at a time against the casters not yet culled, so
  the union of all volumes never changes, whatever the order.
* **Clamping** — each remaining caster's volume is cut by one plane ``n · x <= c`` (n: the caster's axis
  away from the light) beyond the farthest point, along n, of (wedge ∩ receiver box) over the boxes it
  reaches — Lloyd et al.'s continuous clamping, bounded by the same linear programmes — and, for a caster
  whose receiver boxes all lie beyond it, also by a near plane before the nearest of them. Inside every
  receiver box the clamped volume equals the infinite one.
"""

from dataclasses import dataclass
from functools import cached_property

import numpy as np

from . import compiled
from .columns import all3, any3, max3, min3, sum3
from .intake import CASTER, RECEIVER, diagonal, group_boxes, vertex_objects
from .reach import Reach
from .spatial import SphereTree, object_spheres, sphere_tree

#: Receiver and caster boxes are padded by this fraction of the scene diagonal, so that flat receivers
#: (a floor) have thickness and points on them are strictly inside.
BOX_PAD = 1e-3
#: A point light's wedge (and so culling by reach and clamping) exists only if every vertex of the caster lies
#: within this angle of its axis (a caster that surrounds the light cannot be bounded by one pyramid).
MAX_CLAMP_ANGLE_DEG = 80.0
#: Its cosine: what the per-light tests compare cosines with.
CLAMP_COSINE = float(np.cos(np.radians(MAX_CLAMP_ANGLE_DEG)))
#: A clamp normal is ruled out before the vertex pass where a caster's bounds show a vertex whose ray from the
#: point light meets it at a cosine of at most this: half the clamp limit, a margin no rounding crosses.
RULED_OUT_COSINE = 0.5 * CLAMP_COSINE
assert CLAMP_COSINE > 0, "axis_pairs_possible rules normals out below half the clamp limit: it must be positive"


@dataclass
class ObjectGeometry:
    """Per-object boxes and the vertex → object map, computed once per bake."""

    vertex_objects: np.ndarray  # (N,) object of each vertex (objects never share vertices)
    face_objects: np.ndarray  # (F,) object of each triangle
    boxes: np.ndarray  # (O, 2, 3) padded axis-aligned boxes
    bounds: np.ndarray  # (O, 2, 3) the same boxes unpadded: each object's lowest and highest coordinates
    tree: SphereTree | None  # the spatial index over the padded boxes' spheres (built for a bake: ``indexed``)
    runs: "FaceRuns | None"  # the triangles object by object in runs with boxes (built for a bake: ``indexed``)
    roles: np.ndarray  # (O,) uint8 role flags
    scale: float  # the scene's diagonal plus its largest coordinate: what LP tolerances are relative to

    @cached_property
    def spheres(self) -> tuple[np.ndarray, np.ndarray]:
        """(centres (O, 3), radii (O,)) of the spheres around the boxes (``object_spheres``): the same for
        every light, so derived once."""
        return object_spheres(self.boxes)

    @cached_property
    def scene_box(self) -> tuple[tuple[float, ...], tuple[float, ...]]:
        """(lowest, highest) coordinates of the whole scene, as floats: what per-light bounds start from."""
        return tuple(self.bounds[:, 0].min(axis=0).tolist()), tuple(self.bounds[:, 1].max(axis=0).tolist())

    @cached_property
    def casters(self) -> np.ndarray:
        """(O,) bool, derived once: every light reads it (a new role set is a new ``ObjectGeometry``)."""
        return (self.roles & CASTER) != 0

    @cached_property
    def receivers(self) -> np.ndarray:
        """(O,) bool, derived once, as ``casters``."""
        return (self.roles & RECEIVER) != 0


def object_geometry(vertices, faces, object_ids, roles, box_pad: float = BOX_PAD,
                    indexed: bool = False) -> ObjectGeometry:
    """Boxes padded by ``box_pad`` of the scene diagonal (a bake's recorded pad, to redo its tests), and with
    ``indexed`` what culling's compiled queries walk: the sphere tree over the boxes and the triangles'
    runs (``face_runs``; ``prepare`` builds them; the renderer and ``verify``, which only read boxes, need
    not: 32 ms for the tree of 2,000 objects)."""
    objects = vertex_objects(faces, object_ids, len(vertices))
    size = diagonal(vertices)
    pad = box_pad * size
    own = np.arange(len(vertices)).reshape(-1, 1)  # each vertex is its own row
    bounds = group_boxes(vertices, own, objects, len(roles))
    boxes = bounds + np.array([-pad, pad])[None, :, None]
    scale = size + float(np.abs(vertices).max(initial=0.0))
    object_ids = np.asarray(object_ids)
    runs = face_runs(vertices, faces, object_ids, len(roles), 1e-6 * scale) if indexed else None
    return ObjectGeometry(objects, object_ids, boxes, bounds, sphere_tree(boxes) if indexed else None, runs,
                          np.asarray(roles, np.uint8), scale)


@dataclass(frozen=True, eq=False)
class FaceRuns:
    """The triangles listed object by object (``order``) and cut into runs of ``triangle_runs`` (``starts``,
    each object's first run ``object_runs``) with their boxes padded a hair (``boxes``): what occlusion
    culling walks for caps and crossings — a segment or a box that misses a run's box skips its triangles.
    It does not depend on the light, so a bake builds it once; the kernels skip the triangles a light does
    not make casting."""

    order: np.ndarray  # (F,) int32, or empty: the triangles already come object by object (the identity)
    starts: np.ndarray  # (K + 1,) int64
    object_runs: np.ndarray  # (O + 1,) int64
    boxes: np.ndarray  # (K, 2, 3)


def face_runs(vertices, faces, face_objects, count: int, pad: float) -> FaceRuns:
    """``FaceRuns`` of a scene's triangles (mesh files list an object's triangles together, so the order is
    mostly the identity, then not stored); the run boxes compiled (``kernels.run_boxes``) where
    ``compiled`` wants it."""
    if np.any(face_objects[1:] < face_objects[:-1]):
        order = np.argsort(face_objects, kind="stable").astype(np.int32)
        starts, object_runs = triangle_runs(face_objects[order], count)
    else:
        order = np.zeros(0, np.int32)  # the identity, not stored: 4 bytes per triangle
        starts, object_runs = triangle_runs(face_objects, count)
    if compiled.wanted(len(faces)):
        boxes = compiled.kernels().run_boxes(vertices, faces, order, starts, pad)
    else:
        boxes = run_boxes_reference(vertices, faces, order, starts, pad)
    return FaceRuns(order, starts, object_runs, boxes)


def box_corners(boxes: np.ndarray) -> np.ndarray:
    """(B, 8, 3) corners of (B, 2, 3) boxes."""
    pick = np.array([[i, j, k] for i in (0, 1) for j in (0, 1) for k in (0, 1)])
    return np.stack([boxes[:, pick[:, axis], axis] for axis in range(3)], axis=-1)


@dataclass
class Wedges:
    """Per caster, a convex region of space that contains its whole volume: for a point light the pyramid
    from the light bounding the caster's perspective footprint, for a directional light the prism bounding
    its parallel footprint. ``depth_axis`` is the caster's axis away from the light; ``planes`` (O, 4, 4) are
    half-spaces g · x <= h as (g, h); ``usable`` is False where no such wedge exists (the caster surrounds
    the light), and such casters are never culled or clamped."""

    depth_axis: np.ndarray  # (O, 3) unit
    origin: np.ndarray  # (O, 3): depth is measured as depth_axis · (x - origin)
    planes: np.ndarray  # (O, 4, 4)
    usable: np.ndarray  # (O,) bool
    half_angle: np.ndarray  # (O,) widest angle between a vertex's direction from a point light and the axis
    own: np.ndarray  # (O, 7) per candidate clamp normal n (clamp_normals): the caster's largest n · v
    steepest: np.ndarray  # (O, 7) per n: the smallest cosine between one of its extrusion rays and n
    inverse_cosines: np.ndarray  # (O, 7) per n: the sum of 1 / those cosines, its extrusions' length per depth
    # (0 for a pair of axis normals that ``axis_pairs_possible`` rules out: neither is usable)

    @cached_property
    def normals(self) -> np.ndarray:
        """(O, 7, 3) each caster's candidate clamp normals (``clamp_normals``), derived once per light for
        the programmes and the clamp choice."""
        return clamp_normals(self.depth_axis)


def caster_wedges(vertices, geometry: ObjectGeometry, light: np.ndarray, measured: np.ndarray,
                  reference: bool = False) -> Wedges:
    """The wedges, and the clamp extents (``own``, ``steepest``, ``inverse_cosines``) of the ``measured``
    casters, from one pass over the vertices (both read each vertex's ray from the light); (-inf, inf, 0)
    for the others (and sums of 0 for the axis pairs ``axis_pairs_possible`` rules out). Compiled, the
    frames, the pass and the planes are one call (``kernels.caster_wedges``); ``reference=True`` runs the
    numpy definitions below."""
    objects = geometry.vertex_objects
    if reference:
        axis, origin, e1, e2 = wedge_frames_reference(geometry.boxes, light)
        widest, bounds, own, steepest, inverse_cosines = wedge_footprints_reference(
            vertices, objects, origin, axis, e1, e2, light, measured, geometry.bounds, RULED_OUT_COSINE)
        usable = widest > CLAMP_COSINE if light[3] else np.ones(len(axis), bool)
        planes = wedge_planes_reference(axis, origin, e1, e2, bounds, light)
    else:
        axis, origin, planes, usable, widest, own, steepest, inverse_cosines = compiled.kernels().caster_wedges(
            geometry.boxes, vertices, objects, light, measured, geometry.bounds, RULED_OUT_COSINE, CLAMP_COSINE)
    return Wedges(axis, origin, planes, usable, np.arccos(np.minimum(np.maximum(widest, -1.0), 1.0)), own, steepest,
                  inverse_cosines)


def wedge_frames_reference(boxes, light):
    """The definition of ``kernels.wedge_frames``: per caster box, its wedge's (depth axis, origin, e1, e2) —
    the axis from a point light through the box's centre (or along a directional light), the light (or
    the world origin) and two unit directions square to the axis."""
    count = len(boxes)
    if light[3] == 0.0:  # the length as a sum of squares in order (np.linalg.norm's dot may round otherwise)
        axis = np.broadcast_to(-light[:3] / np.sqrt(np.sum(light[:3] * light[:3])), (count, 3)).copy()
        origin = np.zeros((count, 3))
    else:
        origin = np.broadcast_to(light[:3], (count, 3)).copy()
        axis = boxes.mean(axis=1) - light[:3]
        norm = np.linalg.norm(axis, axis=1, keepdims=True)
        axis /= np.maximum(norm, 1e-300)
        axis[norm[:, 0] == 0] = [0.0, 0.0, 1.0]  # the light at the box's centre (a lamp's bulb): any axis
    helper = np.where(np.abs(axis[:, :1]) < 0.9, [[1.0, 0, 0]], [[0, 1.0, 0]])
    e1 = np.cross(axis, helper)
    e1 /= np.linalg.norm(e1, axis=1, keepdims=True)
    e2 = np.cross(axis, e1)
    return axis, origin, e1, e2


def wedge_planes_reference(axis, origin, e1, e2, bounds, light):
    """The definition of ``kernels.wedge_planes``: (O, 4, 4) the half-spaces g · x <= h bounding each
    caster's footprint ``bounds`` (O, 4: low and high along e1, then e2) — a prism's sides under a
    directional light, a pyramid's from a point light."""
    footprint = [(bounds[:, 0], bounds[:, 1]), (bounds[:, 2], bounds[:, 3])]
    planes = []
    for e, (low, high) in zip((e1, e2), footprint):
        if light[3] == 0.0:  # low <= e · x <= high
            planes += [np.concatenate([e, high[:, None]], axis=1), np.concatenate([-e, -low[:, None]], axis=1)]
        else:  # low <= e · (x - L) / axis · (x - L) <= high, i.e. (e - high axis) · (x - L) <= 0, ...
            for g in (e - high[:, None] * axis, low[:, None] * axis - e):
                planes.append(np.concatenate([g, np.einsum("ij,ij->i", g, origin)[:, None]], axis=1))
    return np.stack(planes, axis=1)


def axis_pairs_possible(bounds: np.ndarray, light: np.ndarray, ruled_out: float) -> np.ndarray:
    """(O, 3) bool: whether clamp normal +e_k or -e_k may be usable for each caster under a point light, as
    its bounds (O, 2, 3), its vertices' lowest and highest coordinates, tell before its vertex pass.

    The caster has a vertex on its box's low-k face; its ray from the light runs (low_k - L_k) along +e_k and
    at least the face's distance from the light in all, so +e_k meets it at a cosine of at most
    (low_k - L_k) / that distance. Where that is at most ``ruled_out`` (``RULED_OUT_COSINE``: under the
    clamp limit with room for rounding), and likewise for -e_k and the high-k face, neither normal is
    usable, and their total extrusion (``inverse_cosines``: a division a vertex) is not needed. A light
    within the box's slab along k rules both out at once."""
    position = light[:3]
    gaps = np.maximum(np.maximum(bounds[:, 0] - position, position - bounds[:, 1]), 0.0)  # (O, 3) beside the box
    possible = np.empty((len(bounds), 3), bool)
    for k in range(3):
        b, c = (k + 1) % 3, (k + 2) % 3
        square = gaps[:, b] * gaps[:, b] + gaps[:, c] * gaps[:, c]
        beyond_low, beyond_high = bounds[:, 0, k] - position[k], position[k] - bounds[:, 1, k]
        plus_out = beyond_low <= ruled_out * np.sqrt(beyond_low * beyond_low + square)
        minus_out = beyond_high <= ruled_out * np.sqrt(beyond_high * beyond_high + square)
        possible[:, k] = ~(plus_out & minus_out)
    return possible


def wedge_footprints_reference(vertices, objects, origin, axis, e1, e2, light, measured, object_bounds,
                               ruled_out):
    """The definition of ``kernels.caster_wedges``' vertex pass (which reads the axis normals' largest n · v off the
    objects' bounds; here they come from the vertices). Under a point light the sums of 1 / cosine of a pair
    of axis normals that ``axis_pairs_possible`` rules out are left 0."""
    count = len(origin)
    q = vertices - origin[objects]
    depth = np.einsum("ij,ij->i", q, axis[objects])
    widest = np.full(count, 1.0)
    per_depth = np.ones(len(vertices))
    if light[3]:  # reciprocals, then products (the kernel's arithmetic: three divisions a vertex fewer)
        per_length = 1.0 / np.maximum(np.linalg.norm(q, axis=1), 1e-300)
        slant, rays = depth * per_length, q * per_length[:, None]
        np.minimum.at(widest, objects, slant)
        with np.errstate(divide="ignore"):
            per_depth = np.where(depth > 0, 1.0 / depth, 1.0)
    else:
        rays = np.broadcast_to(-light[:3] / max(np.linalg.norm(light[:3]), 1e-300), vertices.shape)
        slant = np.einsum("ij,ij->i", rays, axis[objects])
    bounds = np.empty((count, 4))
    for k, e in enumerate((e1, e2)):
        coordinate = np.einsum("ij,ij->i", q, e[objects]) * per_depth
        low, high = np.full(count, np.inf), np.full(count, -np.inf)
        np.minimum.at(low, objects, coordinate)
        np.maximum.at(high, objects, coordinate)
        bounds[:, 2 * k], bounds[:, 2 * k + 1] = low, high
    keep = measured[objects]
    position = np.concatenate([np.einsum("ij,ij->i", vertices, axis[objects])[:, None], vertices, -vertices], axis=1)
    cosine = np.concatenate([slant[:, None], rays, -rays], axis=1)
    own, steepest, inverse = np.full((count, 7), -np.inf), np.full((count, 7), np.inf), np.zeros((count, 7))
    np.maximum.at(own, objects[keep], position[keep])
    np.minimum.at(steepest, objects[keep], cosine[keep])
    with np.errstate(divide="ignore", invalid="ignore"):  # a zero cosine: that normal is unusable anyway
        np.add.at(inverse, objects[keep], 1.0 / cosine[keep])
    if light[3]:
        ruled = ~axis_pairs_possible(object_bounds, light, ruled_out)
        inverse[:, 1:4][ruled] = inverse[:, 4:7][ruled] = 0.0
    return widest, bounds, own, steepest, inverse


def _box_planes(boxes: np.ndarray) -> np.ndarray:
    """(B, 6, 4) half-spaces g · x <= h of (B, 2, 3) boxes."""
    eye = np.eye(3)
    planes = [np.concatenate([np.broadcast_to(eye[k], (len(boxes), 3)), boxes[:, 1, k:k + 1]], axis=1)
              for k in range(3)]
    planes += [np.concatenate([np.broadcast_to(-eye[k], (len(boxes), 3)), -boxes[:, 0, k:k + 1]], axis=1)
               for k in range(3)]
    return np.stack(planes, axis=1)


#: The triples of the 10 half-spaces (6 of the box, 4 of the wedge) whose planes may meet in one point: not
#: those holding a box plane and its opposite (k and k + 3), which are parallel — 96 of the 120.
_TRIPLES = np.array([(i, j, k) for i in range(10) for j in range(i + 1, 10) for k in range(j + 1, 10)
                     if not any(a < 3 and a + 3 in (i, j, k) for a in (i, j, k))])


#: Clamp-plane normals tried besides each caster's own axis: the six axis directions, so that a volume
#: falling on a floor or wall can end on it rather than on a plane square to the light.
AXIS_NORMALS = np.concatenate([np.eye(3), -np.eye(3)])


def farthest_extents(wedges: Wedges, boxes: np.ndarray, casters: np.ndarray, receivers: np.ndarray,
                     scale: float) -> np.ndarray:
    """(P, 7, 2): for each (caster, receiver) pair the largest and the smallest value of n · x over (the
    caster's wedge ∩ the receiver's box) for n = the caster's axis and the six axis normals; (-inf, inf)
    where they do not meet.

    A linear programme over 10 half-spaces, solved exactly by enumerating the vertices (every 3 of the
    planes) of the bounded polytope; the vertices serve every objective at once. numpy's ``det``/``solve``:
    the definition of the compiled ``kernels.reach_extents`` (Cramer's rule, reduced per caster in place)."""
    planes = np.concatenate([_box_planes(boxes[receivers]), wedges.planes[casters]], axis=1)  # (P, 10, 4)
    planes[:, :, 3] += 1e-9 * scale * np.linalg.norm(planes[:, :, :3], axis=2)  # inflate: stay conservative
    normals = wedges.normals[casters]  # (P, 7, 3)
    chosen = planes[:, _TRIPLES]  # (P, 96, 3, 4)
    matrix, rhs = chosen[..., :3], chosen[..., 3]
    determinant = np.linalg.det(matrix)
    regular = np.abs(determinant) > 1e-12 * np.abs(matrix).max(axis=(2, 3)) ** 3
    safe = np.where(regular[..., None, None], matrix, np.eye(3))
    corners = np.linalg.solve(safe, np.where(regular[..., None], rhs, 0.0)[..., None])[..., 0]  # (P, 96, 3)
    slack = np.einsum("pvi,pci->pvc", corners, planes[:, :, :3]) - planes[:, None, :, 3]
    feasible = regular & np.all(slack <= 2e-9 * scale, axis=2)
    values = np.einsum("pvi,pki->pkv", corners, normals)
    largest = np.where(feasible[:, None, :], values, -np.inf).max(axis=2)
    smallest = np.where(feasible[:, None, :], values, np.inf).min(axis=2)
    return np.stack([largest, smallest], axis=-1)


def reach_and_extents(vertices, geometry: ObjectGeometry, light: np.ndarray, measured: np.ndarray,
                      reference: bool = False):
    """(reach (a ``Reach``: per caster the boxes it may meet), farthest (O, 7), nearest (O, 7), wedges,
    rough (O, O) bool, reaching (O,) bool, listed: ``rough_reach``'s):
    caster i's volume may meet receiver j's box (exactly bounded; ``rough``: any box j, by bounding spheres;
    ``reaching``: it may meet some receiver's box — what culling by reach keeps); and per caster,
    over the receiver boxes it may meet, the largest and smallest n · x at which it can for each candidate
    clamp normal n (``farthest_extents``); the wedges carry the ``measured`` casters' own clamp extents.
    Compiled, the pairs' programmes are solved and reduced per caster in one pass (``kernels.pairs_of``,
    ``kernels.reach_extents``); ``reference=True`` reduces ``farthest_extents`` block by block (its memory
    stays O(objects) per normal); its rows and ``reaching`` come from the pairs, not from (O, O) passes,
    which on 2,000 objects took a millisecond each."""
    count = len(geometry.boxes)
    wedges = caster_wedges(vertices, geometry, light, measured, reference)
    rough, listed = rough_reach(geometry, light, wedges, reference)
    scale = geometry.scale
    if reference:
        unusable = np.flatnonzero(~wedges.usable)  # no wedge: reach is the rough reach
        reach = np.zeros_like(rough)
        reach[unusable] = rough[unusable]
        pairs = np.argwhere(rough & wedges.usable[:, None] & geometry.receivers[None, :])
        farthest, nearest = np.full((count, 7), -np.inf), np.full((count, 7), np.inf)
        for start in range(0, len(pairs), 2048):  # bounded memory: 96 candidate vertices per pair
            block = pairs[start:start + 2048]
            extents = farthest_extents(wedges, geometry.boxes, block[:, 0], block[:, 1], scale)  # (P, 7, 2)
            block, extents = block[extents[:, 0, 0] > -np.inf], extents[extents[:, 0, 0] > -np.inf]
            reach[block[:, 0], block[:, 1]] = True
            np.maximum.at(farthest, block[:, 0], extents[:, :, 0])
            np.minimum.at(nearest, block[:, 0], extents[:, :, 1])
        reaching = (reach & geometry.receivers[None, :]).any(axis=1)
        farthest[unusable], nearest[unusable] = np.inf, -np.inf  # no wedge: it may reach anything
        reach = Reach.from_matrix(reach)
    else:
        kernels = compiled.kernels()
        receivers = geometry.receivers
        pairs, runs = kernels.pairs_of(rough, wedges.usable, receivers, *listed)  # caster by caster
        farthest, nearest, reaching, offsets, boxes = kernels.reach_extents(pairs, runs, geometry.boxes,
                                                                            wedges.planes, wedges.depth_axis, scale,
                                                                            rough, wedges.usable, receivers)
        reach = Reach(offsets, boxes)
    return reach, farthest, nearest, wedges, rough, reaching, listed


def rough_reach(geometry: ObjectGeometry, light: np.ndarray, wedges: Wedges, reference: bool = False):
    """(rough, listed): (O, O) bool, caster i's volume may meet box j, by bounding spheres (conservative),
    and each caster's list of those j (``kernels.tree_reach``'s hits and their counts; None from the
    reference). A point light uses the wedges' half-angles; a directional light the wedges' four planes
    themselves (its prism's sides) and where each caster's box starts along the light (``prism_starts``).
    Compiled, the pairs come from the sphere tree (caster by caster, only the nodes its wedge may meet);
    ``reference=True`` runs the all-pairs numpy definitions below."""
    tree_reach = None if reference else compiled.kernels().tree_reach
    boxes = geometry.boxes
    centres, radii = geometry.spheres
    tree = geometry.tree
    none = np.zeros(len(boxes))
    if light[3] == 0.0:
        u = -light[:3] / np.linalg.norm(light[:3])  # away from the light
        nearest = prism_starts(boxes, u)
        margin = PRISM_MARGIN * geometry.scale
        if not reference:
            rough, *listed = tree_reach(tree.centres, tree.radii, tree.child, tree.start, tree.stop, tree.order,
                                        centres, radii, light, u, boxes, wedges.depth_axis, none, wedges.planes,
                                        nearest, margin)
            return rough, listed
        return prism_may_meet_reference(wedges.planes, u, nearest, centres, radii, margin), None
    position = light[:3]
    axis = wedges.depth_axis
    half_angle = wedges.half_angle
    if not reference:
        rough, *listed = tree_reach(tree.centres, tree.radii, tree.child, tree.start, tree.stop, tree.order, centres,
                                    radii, light, np.zeros(3), boxes, axis, half_angle, wedges.planes, none, 0.0)
        return rough, listed
    inside_own_box = np.all((boxes[:, 0] <= position) & (position <= boxes[:, 1]), axis=1)
    box_distance = np.linalg.norm(np.maximum(np.maximum(boxes[:, 0] - position, position - boxes[:, 1]), 0), axis=1)
    unsure = inside_own_box | (half_angle >= np.pi / 2)
    to_receiver = centres - position
    receiver_distance = np.linalg.norm(to_receiver, axis=1)
    light_in_sphere = receiver_distance <= radii
    angular_radius = np.arcsin(np.clip(radii / np.where(light_in_sphere, 1.0, receiver_distance), 0, 1))
    direction = to_receiver / np.where(receiver_distance > 0, receiver_distance, 1.0)[:, None]
    between = np.arccos(np.clip(axis @ direction.T, -1.0, 1.0))  # (caster, receiver)
    outside_cone = between > half_angle[:, None] + angular_radius[None, :]
    in_front = (receiver_distance + radii)[None, :] < box_distance[:, None]
    return unsure[:, None] | light_in_sphere[None, :] | ~(outside_cone | in_front), None


#: A sphere is beside a directional light's prism where it lies beyond one of its sides by more than this
#: fraction of the scene's scale (rounding: the sides are unit normals and offsets from the vertices).
PRISM_MARGIN = 1e-9


def prism_may_meet_reference(planes, away, nearest, centres, radii, margin):
    """(casters, spheres) bool: the definition of ``kernels._prism_may_meet`` over all pairs — sphere j is
    kept for caster i unless it lies beyond one of the prism's sides ``planes[i]`` (unit normals) by more
    than ``margin`` or wholly before ``nearest[i]`` along ``away``; both sums in the kernel's order."""
    planes = planes[:, None, :, :]  # (caster, 1, side, 4) against (1, sphere, 1) centres
    x, y, z = (centres[None, :, None, k] for k in range(3))
    beyond = planes[..., 0] * x + planes[..., 1] * y + planes[..., 2] * z - planes[..., 3]
    beside = (beyond > radii[None, :, None] + margin).any(axis=2)
    along = centres[:, 0] * away[0] + centres[:, 1] * away[1] + centres[:, 2] * away[2]
    in_front = (along + radii)[None, :] < nearest[:, None]
    return ~(beside | in_front)


def prism_starts(boxes: np.ndarray, away: np.ndarray) -> np.ndarray:
    """(O,) the smallest ``x · away`` over each box: under a directional light, no part of a caster's volume
    lies nearer the light than its box's nearest corner (its prism's start)."""
    return sum3(np.minimum(boxes[:, 0] * away, boxes[:, 1] * away))


def triangles_meet_box(triangles: np.ndarray, low: np.ndarray, high: np.ndarray) -> np.ndarray:
    """(T,) bool: triangle (T,3,3) overlaps the closed box [low, high] (Akenine-Möller's 13-axis SAT)."""
    centre, half = (low + high) / 2, (high - low) / 2
    v = triangles - centre
    edges = np.stack([v[:, 1] - v[:, 0], v[:, 2] - v[:, 1], v[:, 0] - v[:, 2]], axis=1)
    separated = any3(min3(v) > half) | any3(max3(v) < -half)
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
            separated |= (min3(projections) > radius) | (max3(projections) < -radius)
    return ~separated


def any_triangle_meets_box(triangles: np.ndarray, low: np.ndarray, high: np.ndarray, chunk: int = 4096) -> bool:
    """Whether any triangle overlaps the box, tested in chunks so that the first overlap ends the search."""
    return any(triangles_meet_box(triangles[start:start + chunk], low, high).any()
               for start in range(0, len(triangles), chunk))


def truncated_surface(volume, geometry: ObjectGeometry, reach_distance: float, objects: np.ndarray,
                      reference: bool = False):
    """The finite part of the volume's surface of ``objects`` (O,) bool that can come within
    ``reach_distance`` of the light (point light) or before the plane ``x · u = reach_distance``
    (directional): (T, 3, 3) triangles, their object, a flag for sides that cannot be bounded (an edge
    through the light), and the triangles' lowest and highest coordinates (T, 3) each. This numpy code is
    the reference of ``kernels.truncated_surface``, which runs unless ``reference``."""
    light = volume.light.homogeneous
    object_of_vertex = geometry.vertex_objects
    side_edges = volume.side_edges[objects[object_of_vertex[volume.side_edges[:, 0]]]]
    cap_faces = volume.faces[volume.casting & objects[geometry.face_objects]]
    if not reference:
        return compiled.kernels().truncated_surface(volume.vertices, side_edges, cap_faces, object_of_vertex, light,
                                                    reach_distance)
    a = volume.vertices[side_edges[:, 0]]
    b = volume.vertices[side_edges[:, 1]]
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
    side_objects = np.tile(object_of_vertex[side_edges[:, 0]], 2)
    caps = volume.vertices[cap_faces]
    cap_objects = object_of_vertex[cap_faces[:, 0]]
    triangles = np.concatenate([sides, caps])
    return (triangles, np.concatenate([side_objects, cap_objects]),
            np.concatenate([np.tile(unbounded, 2), np.zeros(len(caps), bool)]), *triangle_bounds(triangles))


def triangle_bounds(triangles: np.ndarray):
    """(T, 3) lowest and highest coordinates of (T, 3, 3) triangles (three elementwise passes: numpy's
    reduction over the middle axis of such an array is several times slower)."""
    a, b, c = triangles[:, 0], triangles[:, 1], triangles[:, 2]
    return np.minimum(np.minimum(a, b), c), np.maximum(np.maximum(a, b), c)


#: Triangles per run in ``triangle_runs``: small enough that a run's box is tight, large enough that the
#: box tests cost little next to the triangles they skip.
RUN_LENGTH = 32


def triangle_runs(order_objects, count: int):
    """Cut a list of triangles sorted by object (``order_objects`` their objects, of ``count``) into runs of
    at most ``RUN_LENGTH`` consecutive triangles of one object: (run starts (K+1,) into the list, first run
    of each object (count+1,)). Consecutive triangles of a mesh file are mostly neighbours, so a run's box
    (``run_boxes_reference``) is small and a segment that misses it can skip all its triangles."""
    sizes = np.bincount(order_objects, minlength=count)
    per_object = -(-sizes // RUN_LENGTH)  # runs per object (ceiling)
    object_chunks = np.concatenate([[0], np.cumsum(per_object)])
    object_starts = np.concatenate([[0], np.cumsum(sizes)])[:-1]
    run_object = np.repeat(np.arange(count), per_object)
    starts = object_starts[run_object] + (np.arange(len(run_object)) - object_chunks[run_object]) * RUN_LENGTH
    return np.append(starts, len(order_objects)).astype(np.int64), object_chunks.astype(np.int64)


def run_boxes_reference(vertices, faces, order, starts, pad: float):
    """The definition of ``kernels.run_boxes``: the box of each run's triangles ``faces[order[starts[k]:
    starts[k + 1]]]``, padded by ``pad`` (an empty ``order``: the triangles in their own order)."""
    low, high = triangle_bounds(vertices[faces[order] if len(order) else faces])
    boxes = np.empty((len(starts) - 1, 2, 3))
    if len(boxes):
        boxes[:, 0] = np.minimum.reduceat(low, starts[:-1]) - pad
        boxes[:, 1] = np.maximum.reduceat(high, starts[:-1]) + pad
    return boxes


def edge_plane_values(p, q, opposite, light, x) -> np.ndarray:
    """(T,) value at x of the plane through each triangle edge p-q and the light, oriented positive toward
    the triangle's ``opposite`` corner (0 where degenerate): the definition of ``kernels._edge_plane_value``."""
    u = q - p
    v = np.broadcast_to(light[:3], p.shape) if light[3] == 0.0 else light[:3] - p
    m = np.cross(u, v)
    side, value = np.einsum("ij,ij->i", m, opposite - p), np.einsum("ij,ij->i", m, x - p)
    return np.where(side > 0, value, np.where(side < 0, -value, 0.0))


def crossings_by_object_reference(points, light, vertices, faces, signs, face_objects, count: int) -> np.ndarray:
    """(P, count): per point, how many of the triangles ``faces`` (oriented toward the light by ``signs``; 0:
    edge-on, never crossed) of each object its segment to the light crosses — strictly beyond the
    triangle's plane and inside its light cone. The numpy definition of ``kernels.crossings_by_object``
    (which also skips the objects that cannot matter); the ray-cast ground truth,
    ``reference.segment_crossings``, is a separate implementation the tests hold it to."""
    a, b, c = (vertices[faces[:, k]] for k in range(3))
    normal = np.cross(b - a, c - a)
    result = np.zeros((len(points), count), np.int64)
    for row, x in enumerate(points):
        crossed = ((-signs * np.einsum("ij,ij->i", normal, x - a) > 0) & (edge_plane_values(a, b, c, light, x) > 0)
                   & (edge_plane_values(b, c, a, light, x) > 0) & (edge_plane_values(c, a, b, light, x) > 0))
        result[row] = np.bincount(face_objects[crossed], minlength=count)
    return result


def shaded_by_others(crossed: np.ndarray, order: np.ndarray, alive: np.ndarray, rough: np.ndarray) -> np.ndarray:
    """(C,) bool: candidate ``order[c]``'s point crosses at least one casting triangle of the other live
    casters that may reach its box (``crossed`` (C, O): crossings per object)."""
    others = alive[None, :] & rough[:, order].T
    others[np.arange(len(order)), order] = False
    return (crossed * others).sum(axis=1) > 0


def occlusion_cull(volume, geometry: ObjectGeometry, alive: np.ndarray, rough: np.ndarray, listed,
                   reference: bool = False):
    """Cull the live casters whose box lies wholly inside the other live casters' volume.

    ``alive`` (O,) marks casters whose volumes are present, each a candidate; ``rough`` (O, O) says which casters'
    volumes may meet which boxes (``rough_reach``; ``listed``: its lists of them, None from the reference). Returns
    (the updated ``alive``, how many candidates needed the exact test). Candidates one of whose box corners sees no
    other live caster's box on its way to the light are lit there and skipped before any exact test
    (``kernels.occlusion_testable``). Each exact test looks only at the casters whose volumes may meet the tested
    box: the others can neither cover it nor cross its centre, so leaving them out changes no verdict. The centre
    crossings and the verdicts are compiled (``kernels.crossings_by_object``, ``kernels.decided_by_caps``,
    ``kernels.occlusion_verdicts``): a candidate whose box meets one of the others' casting triangles, or whose
    centre is lit, is decided before any crossing is counted or any of their truncated sides built, which happens
    only for the candidates from the first one neither decides. ``reference=True`` skips the filter — every
    candidate gets the exact test, which must reach the same verdicts — and counts crossings with
    ``crossings_by_object_reference``.
    """
    if np.count_nonzero(alive) < 2:
        return alive, 0  # no other caster to be in the shadow of
    light = volume.light.homogeneous
    boxes = geometry.boxes
    kernels = None if reference else compiled.kernels()
    if not reference:
        tree = geometry.tree
        testable, keys = kernels.occlusion_testable(boxes, light, alive, rough, *listed, tree.centres,
                                                    tree.radii, tree.child, tree.start, tree.stop, tree.order)
        order = np.flatnonzero(testable)  # within alive: it tests only the candidates
        if not len(order):
            return alive, 0
    else:
        order = np.flatnonzero(alive)
        offsets = geometry.spheres[0][order] - light[:3] * light[3]
        # np.linalg.norm's arithmetic (the root of the squares summed in order), without its ~10 µs a light
        keys = np.zeros(len(boxes))
        keys[order] = -np.sqrt(sum3(offsets * offsets))
    alive = alive.copy()  # the verdicts change it
    order = order[np.argsort(keys[order])]  # farthest first
    centres = geometry.spheres[0][order]  # the boxes' centres
    tested = len(order)
    if reference:  # the casting triangles of the objects that may shadow a candidate
        face_objects = geometry.face_objects
        casting = volume.casting.view(np.int8)
        signs = (casting - 2 * volume.flipped.view(np.int8)) * casting  # -1 flipped, 1 not, 0: not casting
        used = np.flatnonzero(volume.casting & (alive & rough[:, alive].any(axis=1))[face_objects])
        crossed = crossings_by_object_reference(centres, light, volume.vertices, volume.faces[used], signs[used],
                                                face_objects[used], len(boxes))
    else:
        runs = geometry.runs
        # Most candidates keep their volume because a light cap of the others (one of their casting
        # triangles) meets the box, or because their centre is lit: decided in the same order from the
        # triangles themselves, before any crossing is counted or any side built; only the candidates from
        # the first one that neither decides go further.
        first = kernels.decided_by_caps(order, centres, light, alive, rough, boxes, volume.vertices, volume.faces,
                                        volume.casting, volume.flipped, runs.order, runs.starts, runs.object_runs,
                                        runs.boxes)
        if first == len(order):
            return alive, tested
        order, centres = order[first:], centres[first:]
        crossed = kernels.crossings_by_object(centres, order, light, volume.vertices, volume.faces, volume.casting,
                                              volume.flipped, runs.order, runs.starts, runs.object_runs, runs.boxes,
                                              alive, rough, boxes)  # (C, O)
    # A centre the live casters do not shadow now stays lit as casters are culled: drop those candidates
    # before building the truncated surface, which only the remaining ones need.
    shaded = shaded_by_others(crossed, order, alive, rough)
    order, crossed = order[shaded], crossed[shaded]
    if not len(order):
        return alive, tested
    corners = box_corners(boxes[alive]).reshape(-1, 3)  # no caster culled yet
    if light[3] == 0.0:
        reach_distance = float((corners @ (-light[:3] / np.linalg.norm(light[:3]))).max())
    else:
        reach_distance = float(np.linalg.norm(corners - light[:3], axis=1).max())
    shadowing = alive & rough[:, order].any(axis=1)
    triangles, objects, unbounded, low, high = truncated_surface(volume, geometry, reach_distance,
                                                                 shadowing, reference)
    by_object = np.argsort(objects, kind="stable")
    offsets = np.concatenate([[0], np.cumsum(np.bincount(objects, minlength=len(boxes)))])
    if not reference:
        return kernels.occlusion_verdicts(order, crossed, alive, rough, boxes, triangles, low, high, unbounded,
                                          by_object, offsets), tested
    for o, crossings in zip(order, crossed):
        others = alive & rough[:, o]
        others[o] = False
        if crossings[others].sum() <= 0:
            continue  # the box's centre is lit by the others: O is not wholly in their shadow
        rows = np.concatenate([by_object[offsets[j]:offsets[j + 1]] for j in np.flatnonzero(others)])
        box_low, box_high = boxes[o]
        rows = rows[all3(low[rows] <= box_high) & all3(high[rows] >= box_low)]
        if unbounded[rows].any():
            continue
        if not any_triangle_meets_box(triangles[rows], box_low, box_high):
            alive[o] = False
    return alive, tested


def clamp_normals(axes: np.ndarray) -> np.ndarray:
    """(O, 7, 3) the candidate clamp normals of each caster: its own axis, then the six axis directions
    (filled in place: concatenating a broadcast took three times as long, per light)."""
    normals = np.empty((len(axes), 7, 3))
    normals[:, 0], normals[:, 1:] = axes, AXIS_NORMALS
    return normals


def objects_casting_reference(casting, face_objects, count):
    """The definition of ``kernels.objects_casting``."""
    found = np.zeros(count, bool)
    found[face_objects[casting]] = True
    return found


def clamp_planes(geometry: ObjectGeometry, wedges: Wedges, reaching: np.ndarray, farthest: np.ndarray,
                 nearest: np.ndarray, alive: np.ndarray, reference: bool = False):
    """(far (O, 4), near (O, 4), how many far planes are set, how many near ones) world planes (n, c):
    caster o's volume is kept where n · x <= c_far and, if its near plane is set, n · x >= c_near; n = 0
    where a plane is not used.

    For each candidate normal n (``clamp_normals``: the caster's axis, the six axis directions) the far plane
    is put beyond the farthest point of every receiver box the volume can meet (``farthest``: exact linear
    programmes over the caster's wedge and each box) and beyond the caster itself, so inside every receiver
    box the clamped volume equals the infinite one. A normal is usable if every extrusion ray of the caster
    meets it at most 80° off; of the usable ones, the one with the shortest total extrusion is kept. When
    every receiver box the caster reaches lies wholly beyond the caster along n (the caster does not receive
    its own shadow), the volume also starts only at the nearest of them: the near plane. Only the casters
    that stay and reach a receiver (``reaching``) get planes; what they need of their vertices (extents, steepest rays,
    total extrusion per depth) came with the wedges, from the one vertex pass of ``caster_wedges``. This
    numpy code is the definition of ``kernels.clamp_choice``, which runs unless ``reference``.
    """
    count = len(geometry.boxes)
    own, steepest = wedges.own, wedges.steepest  # measured for every casting object, a superset of ``wanted``
    limit = CLAMP_COSINE
    if not reference:
        return compiled.kernels().clamp_choice(alive, reaching, own, steepest, farthest, nearest,
                                               wedges.inverse_cosines, wedges.usable, wedges.depth_axis, limit)
    normals = wedges.normals
    wanted = alive & reaching
    far = np.maximum(farthest, own)
    far = far + 1e-9 * np.abs(far) + 1e-12 * (1 + np.abs(far))  # strictly beyond
    with np.errstate(invalid="ignore"):  # inf - inf where no receiver is reached: discarded below
        before = np.where(np.isfinite(nearest), nearest - (1e-9 * np.abs(nearest) + 1e-12 * (1 + np.abs(nearest))),
                          -np.inf)
    near = np.where(before > own, before, -np.inf)  # strictly before the receivers, and past the caster
    start = np.where(np.isfinite(near), near, own)
    usable = wanted[:, None] & (steepest > limit) & np.isfinite(far)
    usable[:, 0] &= wedges.usable
    # Every vertex lies at or before ``start`` along n (``start`` is the caster's own extent or a near plane
    # past it), so each extrusion runs (far - start) / cosine: the total is (far - start) × Σ 1 / cosine.
    with np.errstate(invalid="ignore"):
        total_length = (far - start) * wedges.inverse_cosines
    usable &= np.isfinite(total_length)
    total_length = np.where(usable, total_length, np.inf)
    best = np.argmin(total_length, axis=1)
    rows = np.arange(count)
    clamped = usable[rows, best]
    far_planes, near_planes = np.zeros((count, 4)), np.zeros((count, 4))
    far_planes[clamped, :3] = normals[clamped, best[clamped]]
    far_planes[clamped, 3] = far[clamped, best[clamped]]
    starts = clamped & np.isfinite(near[rows, best])
    near_planes[starts, :3] = normals[starts, best[starts]]
    near_planes[starts, 3] = near[starts, best[starts]]
    return far_planes, near_planes, int(np.count_nonzero(clamped)), int(np.count_nonzero(starts))


def reduce_for_receivers(volume, geometry: ObjectGeometry, cull: bool, clamp: bool, reference: bool = False):
    """Culling and clamping as one step on the plain volume: (the reduced volume, counts).

    Reach and extents first, then the casters that stay (``cull``) and the planes their volumes end at
    (``clamp``); the reduced volume is the plain one without the culled objects' sides and caps (objects
    share no edges, so that is exactly the volume of the casters kept), with its planes. ``reference=True``
    runs every compiled step's numpy definition instead.
    """
    light, vertices = volume.light.homogeneous, volume.vertices
    objects = geometry.vertex_objects
    if reference:
        casting_objects = objects_casting_reference(volume.casting, geometry.face_objects, len(geometry.roles))
    else:
        runs = geometry.runs
        casting_objects = compiled.kernels().objects_casting(volume.casting, runs.order, runs.starts, runs.object_runs)
    measured = casting_objects if clamp else np.zeros_like(casting_objects)
    reach, farthest, nearest, wedges, rough, reaching, listed = reach_and_extents(vertices, geometry, light,
                                                                                  measured, reference)
    alive = casting_objects.copy()
    counts = {}
    if cull:
        alive &= reaching
        before = int(np.count_nonzero(alive))  # alive is within casting_objects: the difference was culled
        counts["culled_by_reach"] = int(np.count_nonzero(casting_objects)) - before
        alive, counts["occlusion_tests"] = occlusion_cull(volume, geometry, alive, rough, listed, reference)
        counts["culled_by_occlusion"] = before - int(np.count_nonzero(alive))
    planes = near = None
    counts["clamped_casters"] = counts["near_clamped_casters"] = 0
    if clamp:
        planes, near, counts["clamped_casters"], counts["near_clamped_casters"] = clamp_planes(
            geometry, wedges, reaching, farthest, nearest, alive, reference)
    if not volume.has_caps:  # a near plane's caps float in space: a z-pass-only bake has no caps to draw there
        near, counts["near_clamped_casters"] = None, 0
    if cull and counts["culled_by_reach"] + counts["culled_by_occlusion"]:
        volume = volume.restricted(~(casting_objects & ~alive)[objects])
    return volume.evolved(clamp_planes=planes, near_planes=near, reach=reach), counts
