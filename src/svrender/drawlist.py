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

Range order (all contiguous): sides by multiplicity ascending, dark caps, light caps with the scene's
winding, light caps with reversed winding. ``signed`` holds each triangle's multiplicity, negated for the
reversed light caps, for the counter backend's one-draw-per-range path.
"""

from dataclasses import dataclass, field, replace

import numpy as np

from svgeom.edges import triangle_classes
from svgeom.volumes import DARK_CAP, LIGHT_CAP, SIDE, plane_is_set

from .counting import COUNTING


@dataclass(frozen=True)
class DrawRange:
    role: int
    multiplicity: int
    start: int  # in triangles
    count: int
    clockwise: bool = False  # drawn with glFrontFace(GL_CW) on the stencil path
    #: Light caps that z-fail counts whatever their depth (``DrawList.in_view``'s ``depth_free``): drawn with
    #: the depth test NEVER (stencil: the depth-fail ops) or ALWAYS (counter), their depth never computed —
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

    @property
    def sides_end(self) -> int:
        return sum(r.count for r in self.ranges if r.role == SIDE)

    @property
    def light_caps_start(self) -> int:
        return next((r.start for r in self.ranges if r.role == LIGHT_CAP), len(self.indices))

    def ranges_for(self, method: str) -> list[DrawRange]:
        """The non-empty ranges of the roles ``method`` draws (``counting.COUNTING``: z-fail everything,
        z-pass the sides, z-pass-offset sides and light caps)."""
        roles = COUNTING[method].roles
        return [r for r in self.ranges if r.role in roles and r.count]

    def in_view(self, keep: np.ndarray, depth_free: np.ndarray | None = None) -> "DrawList":
        """The same ranges holding only the triangles ``keep`` (K,) marks, in their order: those that may
        cover a pixel of one view (``viewcull``); ``stats`` counts the ones left out. ``depth_free`` (K,):
        the light caps z-fail counts whatever their depth in this view (``volumeshadows``): each light-cap
        range is split in two, those first (``DrawRange.depth_free``), then the others."""
        ranges, start, pieces = [], 0, []
        for r in self.ranges:
            rows = r.start + np.flatnonzero(keep[r.start:r.start + r.count])
            parts = [(rows, False)]
            if depth_free is not None and r.role == LIGHT_CAP:
                free = depth_free[rows]
                parts = [(rows[free], True), (rows[~free], False)]
            for part, free in parts:
                ranges.append(DrawRange(r.role, r.multiplicity, start, len(part), r.clockwise, free))
                pieces.append(part)
                start += len(part)
        stats = {**self.stats, "triangles": start, "outside_view": len(self.indices) - start}
        kept = np.concatenate(pieces) if pieces else np.zeros(0, np.int64)  # taken: faster than a boolean mask
        return DrawList(self.volume, np.take(self.indices, kept, axis=0), np.take(self.signed, kept), ranges, stats,
                        self.scene_faces)

    def with_light_caps_depth_free(self) -> "DrawList":
        """The same triangles, every light-cap range depth-free (``DrawRange.depth_free``): what ``in_view``
        makes when every light cap is, without rewriting a buffer."""
        ranges = [replace(r, depth_free=True) if r.role == LIGHT_CAP else r for r in self.ranges]
        return replace(self, ranges=ranges)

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
    same signed count of both, the same far copies rasterised with the same rule. What changes is the
    work: a dark cap of one triangle per casting triangle becomes one per side (the 1M bunny's caps become
    a few thousand triangles), with more overdraw where the silhouette is far from star-shaped about p'."""
    n = len(volume.vertices)
    objects = volume.vertex_objects if volume.vertex_objects is not None else np.zeros(n, np.int64)
    count = int(objects.max()) + 1 if n else 0
    sides, multiplicity = np.asarray(volume.side_edges, np.int64), np.asarray(volume.side_multiplicity, np.int64)
    side_objects = objects[sides[:, 0]]
    cap_objects = objects[dark[:, 0].astype(np.int64) - n]
    marked = np.zeros(n, bool)
    marked[dark.reshape(-1).astype(np.int64) - n] = True
    used = np.flatnonzero(marked)  # the far copies the caps use, by object
    used = used[np.argsort(objects[used], kind="stable")]
    used_objects = objects[used]
    positions = volume.extended_vertices()[n + used]
    finite = positions[:, 3] != 0  # an object's far copies are all finite (clamped) or all at infinity
    points = np.where(finite[:, None], positions[:, :3], _unit(positions[:, :3]))
    per_object = np.bincount(used_objects, minlength=count)
    centres = np.stack([np.bincount(used_objects, points[:, k], count) for k in range(3)], axis=1)
    centres /= np.maximum(per_object, 1)[:, None]
    cosine = np.einsum("ij,ij->i", points, _unit(centres)[used_objects])
    # at infinity: every direction in the open hemisphere about the mean
    outside = ~finite & (cosine <= FAN_HEMISPHERE_COSINE)
    fits = np.bincount(used_objects[outside], minlength=count) == 0
    # The apex: the far copy nearest the object's centre (the mean point, or the mean direction).
    nearness = np.where(finite, -np.sum((points - centres[used_objects]) ** 2, axis=1), cosine)
    firsts = np.concatenate([[0], np.cumsum(per_object)[:-1]])
    apex = np.full(count, -1, np.int64)
    present = np.flatnonzero(per_object)
    if len(present):
        best = np.maximum.reduceat(nearness, firsts[present])
        chosen = np.flatnonzero(nearness == np.repeat(best, per_object[present]))
        first_chosen = np.unique(used_objects[chosen], return_index=True)[1]
        apex[present] = used[chosen[first_chosen]]
    fan_rows = np.bincount(side_objects, weights=multiplicity, minlength=count)
    cap_rows = np.bincount(cap_objects, minlength=count)
    fanned = (per_object > 0) & fits & (FAN_SAVING * fan_rows <= cap_rows)
    blocks = []
    kept = ~fanned[cap_objects]
    if kept.any():
        blocks.append((1, dark[kept]))
    chosen_sides = np.flatnonzero(fanned[side_objects])
    p = apex[side_objects[chosen_sides]]
    a, b = sides[chosen_sides, 0], sides[chosen_sides, 1]
    rows = np.stack([p, b, a], axis=1) + n
    real = (p != a) & (p != b)  # a side at the apex adds a triangle of no area
    rows, m = rows[real], multiplicity[chosen_sides][real]
    if len(m):
        values, starts = np.unique(m, return_index=True)  # sides come sorted by multiplicity
        for value, first, stop in zip(values, starts, [*starts[1:], len(m)]):
            blocks.append((int(value), rows[first:stop].astype(np.uint32)))
    return blocks


def _unit(vectors: np.ndarray) -> np.ndarray:
    length = np.sqrt(np.sum(vectors * vectors, axis=1))
    return vectors / np.where(length > 0, length, 1.0)[:, None]


#: The default of ``build_drawlist``'s ``fan_dark_caps``: False draws every bake's own dark caps (for
#: comparing the two, as ``bench/render.py --baked-dark-caps`` does).
FAN_DARK_CAPS = True


def build_drawlist(volume, faces: np.ndarray, *, fan_dark_caps: bool | None = None) -> DrawList:
    """Draw ranges for one ``svgeom`` Volume (groups: sides by multiplicity, dark caps, light caps).
    ``fan_dark_caps``: dark caps as fans over the silhouette where that is fewer triangles
    (``fanned_dark_caps``); False draws the bake's own; None: ``FAN_DARK_CAPS``."""
    fan_dark_caps = FAN_DARK_CAPS if fan_dark_caps is None else fan_dark_caps
    indices = np.asarray(volume.indices, np.uint32).reshape(-1, 3)
    blocks, ranges, signed, start = [], [], [], 0
    light_caps = []
    for group in volume.groups:
        role, multiplicity, first, count = int(group[0]), int(group[1]), int(group[2]), int(group[3])
        rows = indices[first:first + count]
        if role == LIGHT_CAP:
            light_caps.append((multiplicity, rows))
            continue
        parts = fanned_dark_caps(volume, rows) if role == DARK_CAP and fan_dark_caps else [(multiplicity, rows)]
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
                    stats, np.asarray(faces, np.int64))
