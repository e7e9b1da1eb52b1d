"""Which triangles of a draw may be seen in one view, for the snapped pipeline: its geometry shader costs
per triangle a draw submits, where llvmpipe's own clipper drops those outside the view cheaply after the
vertex shader. On zdm2's view two thirds of the volume's 220,588 triangles lie wholly outside it.

A triangle covers no pixel where all three of its corners lie beyond one side of the view frustum (x or y
past ±w in clip space) or have clip-space w below the pipeline's bound (behind the eye): every point of it
is a combination of its corners with non-negative weights in homogeneous coordinates — a point at infinity
(w = 0) included —, so it lies beyond that plane too, however it is clipped. ``triangles_in_view`` is that
test per triangle, the definition. Per frame the renderer tests ``chunks_in_view`` instead: runs of
``CHUNK`` consecutive triangles of a range, each bounded once per volume by a box of its finite corners and
one of its corners' directions at infinity (``chunk_bounds``) — a chunk is dropped only where both boxes
lie beyond one plane, so it keeps every triangle the definition keeps, in O(chunks) a frame rather than
O(vertices + triangles): on the crowd of ``bench/fill.py`` (336,466 volume triangles, nearly all in view)
the per-triangle test took 35-69 ms a frame and left out 3-6%.

A pass may also clip some ranges by a world plane of its own: z-pass-offset draws the light caps' part
between the eye and the near plane only (``CountingMethod.slab_clipped``), so a chunk of them that lies
beyond that plane draws nothing either (the geometry shader drops a triangle whose corners all lie beyond
one of its planes): ``chunks_in_view``'s ``clipped``. On the 1M-triangle bunny of ``bench/render.py``, whose
volume holds 1,043,266 light caps, that pass took 382 ms, 86 ms without them.

The chunk test's margin (``VIEW_MARGIN`` of the size of its products) covers the GPU's float32 rounding of
the clip transform; the extrusion the vertex shader does in float32 (v · L.w - L.xyz, whose rounding is
~1e-7 of |v| + |L|, not of the direction, which is small for a vertex near a point light) widens each
chunk's box of directions (``extrusion_slack``). The per-triangle definition, for the tests, has the same
relative margin on the clip coordinates only.
"""

from dataclasses import dataclass

import numpy as np

#: A triangle or chunk is dropped only where its corners lie beyond one plane by more than this fraction of
#: the size of their clip coordinates.
VIEW_MARGIN = 1e-5
#: Triangles per chunk: on zdm2's view chunks of 32 leave out 51% of the volume's triangles (the per-
#: triangle test 66%), of 16 57% (twice the chunks to test each frame), of 64 45%.
CHUNK = 32
#: A view leaves its chunks out only where they hold at least this fraction of the triangles: writing the
#: rest to the view's buffers costs ~15 ns a triangle kept, the geometry shader ~130 ns a triangle drawn
#: (zdm2's view: 113,201 left out of 220,588 saved ~15 ms; the crowd's 2-5% cost more than they saved).
MIN_LEFT_OUT = 0.25
#: A volume of fewer triangles is drawn whole, untested: the test's ~0.3 ms a frame, most of it fixed,
#: exceeds what leaving a quarter of them out saves the geometry shader (~130 ns a triangle) below ~10k
#: (the demo view's 6,132, none out of view: the test's ``view_cull_ms`` 0.3 ms of a 2-3 ms count pass).
MIN_TRIANGLES = 10_000


#: A bound on the float32 extrusion's rounding, as a fraction of |v| · |L.w| + |L.xyz| (two roundings of
#: 2^-24 each; 16 times that).
EXTRUSION_ROUNDING = 2.0 ** -19


def extrusion_slack(vertices: np.ndarray, light: np.ndarray) -> np.ndarray:
    """(2N,) how far each row of the extended buffer may lie from its float64 value on the GPU, beyond the
    relative margin: 0 for the near copies, ``EXTRUSION_ROUNDING`` of |v| · |L.w| + |L.xyz| (max norms)
    for the far copies, which the vertex shader extrudes in float32 (``shaders._POSITION``)."""
    light = np.asarray(light, np.float64)
    far = EXTRUSION_ROUNDING * (np.abs(vertices).max(axis=1) * abs(light[3]) + np.abs(light[:3]).max())
    return np.concatenate([np.zeros(len(vertices)), far])


def clip_planes(mvp: np.ndarray, w_min: float) -> np.ndarray:
    """(5, 2, 4) the view's planes in world coordinates: per plane (p, q), a finite point x lies beyond it
    where p · (x, 1) < 0 and a direction d at infinity where q · (d, 1) < 0 — the four sides (clip-space
    x + w, w - x, y + w, w - y: for a direction the same without the translation) and w >= ``w_min``,
    which a direction's clip-space w (the matrix's last row on it) must meet too."""
    m = np.asarray(mvp, np.float64)
    sides = [m[3] + m[0], m[3] - m[0], m[3] + m[1], m[3] - m[1]]
    planes = [(p, np.append(p[:3], 0.0)) for p in sides]
    planes.append((m[3] - [0, 0, 0, w_min], np.append(m[3, :3], -w_min)))
    return np.array(planes)


def triangles_in_view(mvp: np.ndarray, positions: np.ndarray, triangles: np.ndarray, w_min: float) -> np.ndarray:
    """(K,) bool for (K, 3) triangles of (V, 4) homogeneous world positions: False only where all three
    corners lie beyond one of the view's planes (``clip_planes``) by the margin."""
    clip = positions @ np.asarray(mvp, np.float64).T
    x, y, w = clip[:, 0], clip[:, 1], clip[:, 3]
    bound = np.abs(x) + np.abs(y) + np.abs(w)  # then w plus the slack: x + w < -slack is x < -bound, ...
    bound *= VIEW_MARGIN
    bound += w
    outside = np.zeros(len(clip), np.uint8)  # a bit per plane
    for bit, beyond in enumerate((x < -bound, x > bound, y < -bound, y > bound, bound < w_min)):
        outside |= beyond.view(np.uint8) << bit
    corners = outside[np.asarray(triangles, np.intp)]
    return (corners[:, 0] & corners[:, 1] & corners[:, 2]) == 0


@dataclass(frozen=True)
class Boxes:
    """Axis-aligned boxes as centres and half-extents (C, 3) — a box's support along n is then
    centre · n + half · |n|, two products a plane —, and which are empty (then centre and half are 0)."""

    centres: np.ndarray
    halves: np.ndarray
    empty: np.ndarray  # (C,) bool

    @staticmethod
    def of(low: np.ndarray, high: np.ndarray, empty: np.ndarray) -> "Boxes":
        """Boxes from their corners (an empty box's are ignored: they may be infinite)."""
        low, high = np.where(empty[:, None], 0.0, low), np.where(empty[:, None], 0.0, high)
        return Boxes(np.ascontiguousarray((low + high) / 2), np.ascontiguousarray((high - low) / 2), empty)

    def beyond(self, plane: np.ndarray) -> np.ndarray:
        """(C,) the box lies beyond ``plane`` (4,) by the margin; an empty box always does, one with a NaN
        or infinite corner never (its comparison fails)."""
        normal, offset, magnitude = plane[:3], plane[3], np.abs(plane[:3])
        with np.errstate(invalid="ignore"):
            largest = self.centres @ normal + self.halves @ magnitude + offset
            size = np.abs(self.centres) @ magnitude + self.halves @ magnitude + abs(offset)
            return self.empty | (largest < -VIEW_MARGIN * size)


@dataclass(frozen=True)
class ChunkBounds:
    """Per chunk (C,): where it starts, how many triangles it holds and the role of its range, the box of its
    finite corners and the box of its corners' directions at infinity."""

    starts: np.ndarray  # (C,) int64, in triangles
    sizes: np.ndarray  # (C,) int64
    roles: np.ndarray  # (C,) int64: its range's role (``svgeom.volumes``: SIDE, DARK_CAP, LIGHT_CAP)
    finite: Boxes
    directions: Boxes


def chunk_bounds(positions: np.ndarray, triangles: np.ndarray, ranges, slack: np.ndarray) -> ChunkBounds:
    """``CHUNK``-triangle chunks of each range (``DrawRange``: start, count, role; the ranges tile the (K, 3)
    ``triangles`` in order, as a draw list's do) of (V, 4) homogeneous positions (w = 1 finite, w = 0 a
    direction), and their bounds, each box widened by the largest ``slack`` (V,) of its corners
    (``extrusion_slack``)."""
    used = [r for r in ranges if r.count]
    if not used:
        nothing = Boxes.of(np.zeros((0, 3)), np.zeros((0, 3)), np.zeros(0, bool))
        return ChunkBounds(np.zeros(0, np.int64), np.zeros(0, np.int64), np.zeros(0, np.int64), nothing, nothing)
    firsts = [np.arange(r.start, r.start + r.count, CHUNK, dtype=np.int64) for r in used]
    starts = np.concatenate(firsts)
    roles = np.concatenate([np.full(len(f), r.role, np.int64) for f, r in zip(firsts, used)])
    sizes = np.diff(np.append(starts, len(triangles)))  # chunk i runs from starts[i] to starts[i + 1]
    positions = np.asarray(positions, np.float64)
    corners = [np.asarray(triangles[:, k], np.intp) for k in range(3)]
    points = [positions[c, :3] for c in corners]  # each corner's position, slack and whether it is a direction
    slacks = [np.asarray(slack, np.float64)[c] for c in corners]
    infinite = [positions[c, 3] == 0.0 for c in corners]
    boxes = []
    for kind in (False, True):  # the finite corners' box, then the directions'
        other = [flags != kind for flags in infinite]
        count = np.add.reduceat(sum(np.where(o, 0, 1) for o in other), starts)
        widen = np.maximum.reduceat(np.maximum.reduce([np.where(o, 0.0, s) for o, s in zip(other, slacks)]), starts)
        bounds = []
        for fill, reduce, sign in ((np.inf, np.minimum, -1.0), (-np.inf, np.maximum, 1.0)):
            masked = [np.where(o[:, None], fill, point) for point, o in zip(points, other)]
            per_triangle = reduce(reduce(masked[0], masked[1]), masked[2])
            bounds.append(reduce.reduceat(per_triangle, starts) + sign * widen[:, None])
        boxes.append(Boxes.of(*bounds, count == 0))
    return ChunkBounds(starts, sizes, roles, boxes[0], boxes[1])


def chunks_in_view(bounds: ChunkBounds, mvp: np.ndarray, w_min: float, clipped=None) -> np.ndarray:
    """(C,) bool: False only where a chunk's finite corners and its directions all lie beyond one of the
    view's planes by the margin (then so do all its triangles: it keeps what ``triangles_in_view`` keeps),
    or, for the chunks of the roles that the pass clips by a world plane of its own (``clipped``: (plane
    (4,), roles), kept where plane · (x, 1) >= 0), beyond that plane."""
    seen = np.ones(len(bounds.starts), bool)
    for point_plane, direction_plane in clip_planes(mvp, w_min):
        seen &= ~(bounds.finite.beyond(point_plane) & bounds.directions.beyond(direction_plane))
    if clipped is not None and clipped[1]:
        seen &= ~chunks_beyond(bounds, *clipped)
    return seen


def chunks_beyond(bounds: ChunkBounds, plane: np.ndarray, roles) -> np.ndarray:
    """(C,) bool: the chunk is of one of ``roles`` and lies wholly beyond the world ``plane`` (4,) — where
    plane · (x, 1) < 0 for its finite corners and plane · (d, 0) < 0 for its directions — by the margin."""
    plane = np.asarray(plane, np.float64)
    beyond = bounds.finite.beyond(plane) & bounds.directions.beyond(np.append(plane[:3], 0.0))
    return beyond & np.isin(bounds.roles, list(roles))


def triangles_to_draw(bounds: ChunkBounds, mvp: np.ndarray, w_min: float, clipped=None,
                      occluded=None) -> np.ndarray | None:
    """(K,) bool: the triangles of the chunks in view (``chunks_in_view``, with the pass's own ``clipped``)
    and not hidden (``occluded``: given the chunks in view (C,), those of them the depth pass hides, or
    None where it leaves none out: ``volumeshadows.occluded_chunks``), or None (draw them all) where the
    chunks left out hold fewer than ``MIN_LEFT_OUT`` of them, or the volume has fewer than
    ``MIN_TRIANGLES``."""
    if bounds.sizes.sum() < MIN_TRIANGLES:
        return None
    seen = chunks_in_view(bounds, mvp, w_min, clipped)
    hidden = None if occluded is None else occluded(seen)
    if hidden is not None:
        seen &= ~hidden
    if bounds.sizes[~seen].sum() < MIN_LEFT_OUT * bounds.sizes.sum():
        return None
    return np.repeat(seen, bounds.sizes)
