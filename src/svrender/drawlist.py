"""A light's volume as GPU draw ranges: the bake's index buffer, with light caps re-expressed in scene order.

Why re-express the light caps: a light cap *is* a scene triangle, and z-fail relies on the cap failing the
``GL_LESS`` depth test against the very surface it lies on (so a lit surface is not inside its own volume).
GL's invariance rules make that exact only when the two are the *same primitive*: same vertices, same
order, same vertex transform. llvmpipe interpolates depth from the first vertex, so a rotated or reversed
triangle can come out one depth step nearer on some pixels (measured: ~0.5 % of pixels), which would speckle
lit surfaces with false shadow. So every light cap is drawn with exactly the vertex order of the scene
triangle it covers; caps whose winding is the reverse of the scene's are drawn as a separate range with
``glFrontFace(GL_CW)`` (stencil) or a negative multiplicity (counter) — the same facing, the same pixels,
the same depths as the depth pass. A light cap drawn this way always has depth >= the depth buffer, hence
always counts as "behind the visible surface", which is what makes z-fail exact on lit surfaces.

Range order (all contiguous) of a light's draw list: sides by multiplicity ascending, dark caps, light caps
with the scene's winding, light caps with reversed winding (a view's, ``DrawList.in_view``, puts its
depth-free parts first; no count depends on the order: counts are sums). ``signed`` holds each triangle's
multiplicity, negated for the reversed light caps, for the counter backend's one-draw-per-range path.
"""

from dataclasses import dataclass, field, replace

import numpy as np

from svgeom.edges import triangle_classes
from svgeom.volumes import DARK_CAP, LIGHT_CAP, SIDE, extended_vertices, plane_is_set

from .counting import COUNTING


@dataclass(frozen=True)
class DrawRange:
    role: int
    multiplicity: int
    start: int  # in triangles
    count: int
    clockwise: bool = False  # drawn with glFrontFace(GL_CW) on the stencil path
    #: Triangles that z-fail counts whatever their depth (``DrawList.in_view``'s ``depth_free``: light caps
    #: beyond the near plane, sides and dark caps wholly behind the visible surfaces): drawn with the depth
    #: test NEVER (stencil: the depth-fail ops) or ALWAYS (counter), their depth never computed —
    #: not with the test off, under which the stencil would take the depth-pass ops (keep, in z-fail).
    depth_free: bool = False


@dataclass
class DrawList:
    volume: object  # the svgeom Volume these ranges draw: the light and whether it has caps are its facts
    indices: np.ndarray  # (K, 3) uint32 into the extended 2N vertex buffer
    signed: np.ndarray  # (K,) int32
    ranges: list[DrawRange]
    stats: dict = field(default_factory=dict)
    scene_faces: np.ndarray | None = None  # (F, 3) the bake's scene triangles (for caps-less checks)
    light_cap_fans: "LightCapFans | None" = None  # what may stand for its light caps (``light_cap_fans``)

    @property
    def light(self):
        """The volume's ``svgeom.lights.Light``."""
        return self.volume.light

    @property
    def has_caps(self) -> bool:
        return bool(self.volume.has_caps)

    @property
    def directional(self) -> bool:
        return self.volume.light.directional

    def ranges_for(self, method: str) -> list[DrawRange]:
        """The non-empty ranges of the roles ``method`` draws (``counting.COUNTING``: z-fail everything,
        z-pass the sides, z-pass-offset sides and light caps)."""
        roles = COUNTING[method].roles
        return [r for r in self.ranges if r.role in roles and r.count]

    def in_view(self, keep: np.ndarray, depth_free: np.ndarray | None = None) -> "DrawList":
        """The same ranges holding only the triangles ``keep`` (K,) marks, in their order: those that may
        cover a pixel of one view (``viewcull``); ``stats`` counts the ones left out. ``depth_free`` (K,):
        the triangles z-fail counts whatever their depth in this view (``VolumeShadows.snapped_view``): each
        range is split in two, its depth-free rows (``DrawRange.depth_free``) in a range among the
        depth-free ones, all of those first, so that the counter draws them in as few draws as the others."""
        ranges, kept = self._kept(keep, depth_free)
        stats = {**self.stats, "triangles": len(kept), "outside_view": len(self.indices) - len(kept)}
        return DrawList(self.volume, np.take(self.indices, kept, axis=0), np.take(self.signed, kept), ranges, stats,
                        self.scene_faces)

    def _kept(self, keep: np.ndarray, depth_free: np.ndarray | None = None):
        """(the ranges of the rows ``keep`` (K,) marks, renumbered; where ``depth_free`` (K,) is given, each
        range that is not already depth-free split into its depth-free rows and the others, the depth-free
        ranges first; those rows, in that order)."""
        parts = []  # (rows, range, depth-free)
        for r in self.ranges:
            rows = r.start + np.flatnonzero(keep[r.start:r.start + r.count])
            if depth_free is not None and not r.depth_free:
                free = depth_free[rows]
                parts += [(rows[free], r, True), (rows[~free], r, False)]
            else:
                parts.append((rows, r, r.depth_free))
        if depth_free is not None:
            parts.sort(key=lambda part: not part[2])  # stable: each group in the ranges' order
        ranges, start = [], 0
        for rows, r, free in parts:
            ranges.append(DrawRange(r.role, r.multiplicity, start, len(rows), r.clockwise, free))
            start += len(rows)
        pieces = [rows for rows, _, _ in parts]
        return ranges, np.concatenate(pieces) if pieces else np.zeros(0, np.int64)  # taken: faster than a mask

    def with_light_cap_fans(self, objects: np.ndarray) -> "DrawList":
        """The same ranges with the light caps of ``objects`` (O,) bool — which must lie wholly beyond the
        near plane; those without a fan (``light_cap_fans.objects``) keep their caps — replaced by their
        fans, in depth-free ranges after the others; ``stats`` counts the caps and fan triangles swapped."""
        fans = self.light_cap_fans
        objects = objects & fans.objects
        keep = np.ones(len(self.indices), bool)
        for r in self.ranges:
            if r.role == LIGHT_CAP:
                rows = self.indices[r.start:r.start + r.count, 0].astype(np.int64)
                keep[r.start:r.start + r.count] = ~objects[self.volume.vertex_objects[rows]]
        ranges, kept = self._kept(keep)
        start = len(kept)
        chosen = objects[fans.row_objects]
        blocks = _by_multiplicity(fans.rows[chosen], fans.multiplicity[chosen])
        for multiplicity, rows in blocks:
            ranges.append(DrawRange(LIGHT_CAP, multiplicity, start, len(rows), depth_free=True))
            start += len(rows)
        indices = np.concatenate([np.take(self.indices, kept, axis=0), *(rows for _, rows in blocks)])
        signed = np.concatenate([np.take(self.signed, kept), *(np.full(len(rows), m, np.int32) for m, rows in blocks)])
        stats = {**self.stats, "triangles": len(indices), "light_caps_fanned": len(self.indices) - len(kept),
                 "light_cap_fan_triangles": int(chosen.sum())}
        return replace(self, indices=np.ascontiguousarray(indices, np.uint32), signed=signed, ranges=ranges,
                       stats=stats)

    def with_light_caps_depth_free(self) -> "DrawList":
        """The same triangles, every light-cap range depth-free (``DrawRange.depth_free``): what ``in_view``
        makes when every light cap is, without rewriting a buffer."""
        ranges = [replace(r, depth_free=True) if r.role == LIGHT_CAP else r for r in self.ranges]
        return replace(self, ranges=ranges)

    def without_roles(self, roles) -> "DrawList":
        """The same triangles with the ranges of ``roles`` not drawn: what ``in_view`` makes when it leaves
        all of them out (z-pass-offset's light caps when every one lies beyond the slab before the near plane
        that it clips them to), without rewriting a buffer; ``stats`` counts them as out of view."""
        left_out = sum(r.count for r in self.ranges if r.role in roles)
        stats = {**self.stats, "outside_view": self.stats.get("outside_view", 0) + left_out}
        return replace(self, ranges=[r for r in self.ranges if r.role not in roles], stats=stats)

    @property
    def max_multiplicity(self) -> int:
        return max((r.multiplicity for r in self.ranges if r.count), default=0)


def match_scene_faces(caps: np.ndarray, faces: np.ndarray):
    """For each cap triangle: the index of a scene face with the same three vertices (−1 if none) and
    whether the cap's cyclic order equals that face's (True) or is its reverse (False)."""
    caps = np.asarray(caps, np.int64).reshape(-1, 3)
    faces = np.asarray(faces, np.int64).reshape(-1, 3)
    if not len(caps):
        return np.zeros(0, np.int64), np.zeros(0, bool)
    inverse = triangle_classes(np.concatenate([faces, caps]))
    face_key, cap_key = inverse[:len(faces)], inverse[len(faces):]
    face_of_key = np.full(inverse.max() + 1, -1, np.int64)
    face_of_key[face_key] = np.arange(len(faces))
    match = face_of_key[cap_key]
    found = match >= 0
    scene = faces[np.where(found, match, 0)]
    # Rotate the scene face so that it starts at the cap's first vertex; same winding iff the seconds agree.
    shift = np.argmax(scene == caps[:, :1], axis=1)
    second = scene[np.arange(len(caps)), (shift + 1) % 3]
    same = second == caps[:, 1]
    return np.where(found, match, -1), same & found


#: An object's dark caps are fanned only where the fan has this many times fewer triangles: a fan's
#: triangles are long and overlap (more fill), which a small saving does not pay for (zdm2's soup: 5% fewer
#: triangles, 1-10% slower z-fail count passes).
FAN_SAVING = 2

#: A point light's unclamped dark caps (at infinity) are fanned only if every direction they use is within
#: this cosine's angle of the object's mean direction: in one open hemisphere, with room to spare.
FAN_HEMISPHERE_COSINE = 1e-3


def fanned_dark_caps(volume, dark: np.ndarray) -> list[tuple[int, np.ndarray]]:
    """The dark caps ``dark`` (rows into the extended buffer) as (multiplicity, rows) blocks, with each
    object's caps replaced by a fan over its silhouette where that takes fewer triangles.

    Why it is the same volume: an object's dark cap D is its light caps' far copies, reversed; its boundary
    is the far edges of its side quads (side (a, b) with multiplicity m: b' -> a', m times), since objects
    share no edges. The fan F — for each such side the triangle (p', b', a') with multiplicity m, p' one
    far copy of the object — has that boundary too (its spokes cancel: the sides' boundary is closed). D and
    F lie in one plane (the object's clamp plane) or, at infinity, in one open hemisphere of directions
    (checked, ``FAN_HEMISPHERE_COSINE``), where a 2-chain is fixed by its boundary: every pixel covers the
    same signed count of both, the same far copies rasterised with the same rule. For z-fail they must
    also agree on the depth test: the clamp plane lies beyond where the caster's wedge (the light's cone
    through it) meets the padded receiver boxes (``svgeom.cull``), and the fan lies in the wedge, so no
    visible receiver is near it. What changes is the work: a dark cap of one triangle per casting
    triangle becomes one per side (the 1M bunny's 1,043,266 caps become 12,480 triangles), with more
    overdraw where the silhouette is far from star-shaped about p'."""
    n = len(volume.vertices)
    objects, count = _objects(volume)
    used, used_objects, per_object = _copies_used(dark.astype(np.int64) - n, objects, count)
    clamp = None if volume.vertex_clamp is None else volume.vertex_clamp[used]
    positions = extended_vertices(volume.vertices[used], volume.light, clamp)[len(used):]  # their far copies
    finite = positions[:, 3] != 0  # an object's far copies are all finite (clamped) or all at infinity
    points = np.where(finite[:, None], positions[:, :3], _unit(positions[:, :3]))
    centres = _means(points, used_objects, per_object)
    cosine = np.einsum("ij,ij->i", points, _unit(centres)[used_objects])
    # at infinity: every direction in the open hemisphere about the mean
    outside = ~finite & (cosine <= FAN_HEMISPHERE_COSINE)
    fits = np.bincount(used_objects[outside], minlength=count) == 0
    # The apex: the far copy nearest the object's centre (the mean point, or the mean direction).
    nearness = np.where(finite, -np.sum((points - centres[used_objects]) ** 2, axis=1), cosine)
    apex = _apexes(used, used_objects, per_object, nearness)
    cap_objects = objects[dark[:, 0].astype(np.int64) - n]
    fanned = (per_object > 0) & fits & _fan_pays(volume, objects, cap_objects, count)
    blocks = []
    kept = ~fanned[cap_objects]
    if kept.any():
        blocks.append((1, dark[kept]))
    rows, multiplicity, _ = _silhouette_fans(volume, objects, fanned, apex, far=True)
    return blocks + _by_multiplicity(rows, multiplicity)


@dataclass(frozen=True)
class LightCapFans:
    """Fans over the silhouette that stand for light caps in a z-fail frame where the object's caps all
    lie beyond the near plane (``light_cap_fans``): (p, a, b) for each side (a, b) of multiplicity m, p one
    of the object's cap vertices, rows of near copies sorted by multiplicity."""

    objects: np.ndarray  # (O,) bool: the object's light caps have a fan here
    rows: np.ndarray  # (R, 3) uint32
    multiplicity: np.ndarray  # (R,) int64, ascending
    row_objects: np.ndarray  # (R,) the object of each row


def light_cap_fans(volume, caps: np.ndarray) -> LightCapFans | None:
    """The fans that may stand for the light caps ``caps`` (rows of near copies): None where the volume
    does not say which object a vertex is of.

    Why only depth-free: z-fail counts a light cap wherever it is drawn beyond the near plane (it lies on
    its own scene triangle, never in front of what the depth pass kept: ``volumeshadows.depth_free_chunks``),
    so there its count at a pixel is the signed cover of the caps' projection, whatever their depth. The
    object's caps L have the near edges of its sides as boundary (a -> b, m times), and so has the fan F;
    projected onto the screen (every vertex beyond the near plane, so in front of the eye) both are 2-chains
    of the plane with one boundary, which fixes them: drawn depth-free, F counts what L does at every pixel.
    Drawn with its depth, F would be wrong (it is not on the surface), so its ranges are always depth-free."""
    if volume.vertex_objects is None:
        return None
    objects, count = _objects(volume)
    caps = caps.astype(np.int64)
    used, used_objects, per_object = _copies_used(caps, objects, count)
    points = np.asarray(volume.vertices, np.float64)[used]
    centres = _means(points, used_objects, per_object)
    apex = _apexes(used, used_objects, per_object, -np.sum((points - centres[used_objects]) ** 2, axis=1))
    fanned = (per_object > 0) & _fan_pays(volume, objects, objects[caps[:, 0]], count)
    rows, multiplicity, row_objects = _silhouette_fans(volume, objects, fanned, apex, far=False)
    return LightCapFans(fanned, rows.astype(np.uint32), multiplicity, row_objects)


def _objects(volume) -> tuple[np.ndarray, int]:
    """(the object of each vertex — all 0 where the volume does not say —, how many objects)."""
    n = len(volume.vertices)
    objects = volume.vertex_objects if volume.vertex_objects is not None else np.zeros(n, np.int64)
    return objects, int(objects.max()) + 1 if n else 0


def _copies_used(rows: np.ndarray, objects: np.ndarray, count: int):
    """(the vertices ``rows`` use, grouped by object; their objects; how many of each object's)."""
    marked = np.zeros(len(objects), bool)
    marked[rows.reshape(-1)] = True
    used = np.flatnonzero(marked)
    used = used[np.argsort(objects[used], kind="stable")]
    return used, objects[used], np.bincount(objects[used], minlength=count)


def _means(points: np.ndarray, point_objects: np.ndarray, per_object: np.ndarray) -> np.ndarray:
    """(O, 3) the mean of each object's points (0 for an object with none)."""
    count = len(per_object)
    sums = np.stack([np.bincount(point_objects, points[:, k], count) for k in range(3)], axis=1)
    return sums / np.maximum(per_object, 1)[:, None]


def _apexes(used: np.ndarray, used_objects: np.ndarray, per_object: np.ndarray, nearness: np.ndarray) -> np.ndarray:
    """(O,) per object the first of its ``used`` vertices (grouped by object) of greatest ``nearness``; -1
    for an object with none."""
    apex = np.full(len(per_object), -1, np.int64)
    present = np.flatnonzero(per_object)
    if len(present):
        firsts = np.concatenate([[0], np.cumsum(per_object)[:-1]])
        best = np.maximum.reduceat(nearness, firsts[present])
        chosen = np.flatnonzero(nearness == np.repeat(best, per_object[present]))
        apex[present] = used[chosen[np.unique(used_objects[chosen], return_index=True)[1]]]
    return apex


def _fan_pays(volume, objects: np.ndarray, cap_objects: np.ndarray, count: int) -> np.ndarray:
    """(O,) bool: the object's fan has at most 1 / ``FAN_SAVING`` of its caps' triangles."""
    sides = objects[np.asarray(volume.side_edges, np.int64)[:, 0]]
    fan_rows = np.bincount(sides, weights=volume.side_multiplicity, minlength=count)
    return FAN_SAVING * fan_rows <= np.bincount(cap_objects, minlength=count)


def _silhouette_fans(volume, objects: np.ndarray, fanned: np.ndarray, apex: np.ndarray, far: bool):
    """(rows (R, 3), multiplicities (R,), objects (R,)) of the ``fanned`` objects' fans: for each side
    (a, b) the triangle (p', b', a') of far copies (``far``) or (p, a, b) of near ones, in the sides' order
    (by multiplicity); a side at the apex adds a triangle of no area and is left out."""
    n = len(volume.vertices)
    sides, multiplicity = np.asarray(volume.side_edges, np.int64), np.asarray(volume.side_multiplicity, np.int64)
    chosen = np.flatnonzero(fanned[objects[sides[:, 0]]])
    side_objects = objects[sides[chosen, 0]]
    p, a, b = apex[side_objects], sides[chosen, 0], sides[chosen, 1]
    rows = np.stack([p, b, a], axis=1) + n if far else np.stack([p, a, b], axis=1)
    real = (p != a) & (p != b)
    return rows[real], multiplicity[chosen][real], side_objects[real]


def _by_multiplicity(rows: np.ndarray, multiplicity: np.ndarray) -> list[tuple[int, np.ndarray]]:
    """(multiplicity, rows) blocks of rows sorted by multiplicity."""
    if not len(multiplicity):
        return []
    values, starts = np.unique(multiplicity, return_index=True)
    return [(int(value), rows[first:stop].astype(np.uint32))
            for value, first, stop in zip(values, starts, [*starts[1:], len(multiplicity)])]


def _unit(vectors: np.ndarray) -> np.ndarray:
    length = np.sqrt(np.sum(vectors * vectors, axis=1))
    return vectors / np.where(length > 0, length, 1.0)[:, None]


#: The default of ``build_drawlist``'s ``fans``: False draws every bake's own caps (for comparing the two,
#: as ``bench/render.py --baked-caps`` does).
FAN_CAPS = True


def build_drawlist(volume, faces: np.ndarray, *, fans: bool | None = None) -> DrawList:
    """Draw ranges for one ``svgeom`` Volume (groups: sides by multiplicity, dark caps, light caps).
    ``fans``: dark caps as fans over the silhouette where that is fewer triangles (``fanned_dark_caps``),
    and the fans that may stand for the light caps (``light_cap_fans``); False: the bake's own caps only;
    None: ``FAN_CAPS``."""
    fans = FAN_CAPS if fans is None else fans
    indices = np.asarray(volume.indices, np.uint32).reshape(-1, 3)
    blocks, ranges, signed, start = [], [], [], 0
    light_caps = []
    for group in volume.groups:
        role, multiplicity, first, count = int(group[0]), int(group[1]), int(group[2]), int(group[3])
        rows = indices[first:first + count]
        if role == LIGHT_CAP:
            light_caps.append((multiplicity, rows))
            continue
        parts = fanned_dark_caps(volume, rows) if role == DARK_CAP and fans else [(multiplicity, rows)]
        for multiplicity, rows in parts:
            blocks.append(rows)
            ranges.append(DrawRange(role, multiplicity, start, len(rows)))
            signed.append(np.full(len(rows), multiplicity, np.int32))
            start += len(rows)
    # A near-clamped caster's light caps float at its near plane, away from every scene surface: they are
    # part of the surface that z-pass crosses between the eye and a visible point, so they are drawn with
    # the sides (in every method), in their own orientation.
    near = volume.vertex_near
    if near is not None:
        moved = plane_is_set(near)
        surface_caps = []
        for multiplicity, rows in light_caps:
            floating = moved[rows[:, 0].astype(np.int64)]
            if floating.any():
                blocks.append(rows[floating])
                ranges.append(DrawRange(SIDE, multiplicity, start, int(floating.sum())))
                signed.append(np.full(int(floating.sum()), multiplicity, np.int32))
                start += int(floating.sum())
            surface_caps.append((multiplicity, rows[~floating]))
        light_caps = surface_caps
    surface = np.concatenate([rows for _, rows in light_caps]) if light_caps else np.zeros((0, 3), np.uint32)
    cap_fans = light_cap_fans(volume, surface) if fans and len(surface) else None
    unmatched = 0
    for multiplicity, rows in light_caps:
        match, same = match_scene_faces(rows, faces)
        found = match >= 0
        unmatched += int((~found).sum())
        ordered = np.where(found[:, None], np.asarray(faces, np.int64)[np.where(found, match, 0)], rows)
        # A cap with no matching scene face keeps its own order and winding (counted in stats).
        keep_winding = same | ~found
        for clockwise, select in ((False, keep_winding), (True, ~keep_winding)):
            part = ordered[select].astype(np.uint32)
            if not len(part):
                continue
            blocks.append(part)
            ranges.append(DrawRange(LIGHT_CAP, multiplicity, start, len(part), clockwise))
            signed.append(np.full(len(part), -multiplicity if clockwise else multiplicity, np.int32))
            start += len(part)
    all_indices = np.ascontiguousarray(np.concatenate(blocks) if blocks else np.zeros((0, 3), np.uint32), np.uint32)
    stats = {"triangles": int(len(all_indices)), "light_caps_unmatched": unmatched,
             "light_caps_reversed": int(sum(r.count for r in ranges if r.clockwise)),
             "dark_caps_baked": sum(int(g[3]) for g in volume.groups if g[0] == DARK_CAP),
             "dark_caps_drawn": sum(r.count * r.multiplicity for r in ranges if r.role == DARK_CAP)}
    return DrawList(volume, all_indices, np.concatenate(signed) if signed else np.zeros(0, np.int32), ranges,
                    stats, np.asarray(faces, np.int64), cap_fans)
