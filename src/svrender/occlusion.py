"""Which volume chunks the depth pass hides from a count in front, for the snapped pipeline: occlusion
culling against the depth buffer, exact.

z-pass and z-pass-offset change a pixel's count only where a volume fragment passes the depth test ``<``:
in front of the visible surface. On the snapped pipeline a fragment's depth is the plane of its snapped
triangle at the pixel centre, inside that triangle (``shaders.SNAPPED_GEOMETRY``): a convex combination of
its corners' depths, each a point of the original triangle, clipped; so it lies between the smallest and
the largest depth of the chunk's corners (its box of finite corners and its box of directions,
``viewcull.ChunkBounds``), and at a pixel whose centre is within a hair of the projection of those corners.
A chunk whose every fragment lies behind the largest scene depth over that footprint changes no count:
``chunks_occluded`` leaves it out, and every count stays what it was. (The rasteriser's own depth is not
bounded so — it extrapolates a plane through the unsnapped corners —, so the standard pipeline draws every
chunk.)

The scene's depths come back from the depth pass once a frame (``DepthPyramid``: per level the largest over
blocks of 2^k × 2^k pixels, so that a footprint's largest depth is bounded from four values). Only sides
and dark caps are tested: z-pass-offset's light caps lie at depth 0 in the slab before the near plane, where
they always count. On zdm2's view half the volume's triangles in view are left out so (``bench/depth.py``).
z-fail counts behind the surface, so the same chunks count every fragment there: it draws them depth-free
(``VolumeShadows.snapped_view``: the depth test NEVER or ALWAYS decides, no depth is computed and the test
runs before the fragment shader), the counts unchanged. (Leaving out the chunks wholly *in front* of the
surface instead would have left out 0 and 1.7% of zdm2's views' triangles: its sides run from their casters
far behind the surfaces.)
"""

from dataclasses import dataclass

import numpy as np

from svgeom.volumes import DARK_CAP, SIDE

from .viewcull import VIEW_MARGIN, ChunkBounds

#: Whether the snapped pipeline tests chunks against the depth pass (``volumeshadows.occluded_chunks``:
#: z-pass and z-pass-offset leave the hidden ones out, z-fail draws them depth-free): the switch for A/B
#: runs and the tests, which compare the counts with and without.
OCCLUSION = True
#: Only a chunk whose corners all lie at least this fraction of the near-plane distance in front of the eye
#: (clip-space w) is tested: nearer, its projection grows without bound.
W_FRACTION = 0.5
#: Pixels added on each side of a chunk's projected footprint: its pixel centres lie within half a pixel of
#: it, and the snapped corners within 1/512 pixel of theirs.
FOOTPRINT_PIXELS = 1.0
#: A chunk is left out only where its depths clear the scene's by this much: the depth buffer holds 24-bit
#: fixed-point depths, and a fragment's is rounded to one of them before the test (2^-24 apart; twice that,
#: for the read-back's own rounding to float).
DEPTH_QUANTUM = 2.0 ** -23


@dataclass(frozen=True)
class DepthPyramid:
    """The depth pass's window depths (level 0), and per level k the largest over each block of 2^k × 2^k
    pixels (GL row order, row 0 at the bottom)."""

    highest: list

    @property
    def shape(self) -> tuple[int, int]:
        return self.highest[0].shape

    def largest(self, x0: np.ndarray, y0: np.ndarray, x1: np.ndarray, y1: np.ndarray) -> np.ndarray:
        """(C,) the largest depth over each rectangle of pixels [x0, x1] × [y0, y1] (inclusive, within the
        image) or over a few more: from the level whose blocks are at least as wide as the rectangle, where
        it spans at most two blocks each way."""
        span = np.maximum(x1 - x0, y1 - y0)  # + 1 pixels
        level = np.frexp(span.astype(np.float64))[1]  # the bit length of span: 2^level > span
        highest = np.empty(len(span))
        for k in np.unique(level):
            at = np.flatnonzero(level == k)
            a, b, c, d = x0[at] >> k, x1[at] >> k, y0[at] >> k, y1[at] >> k
            block = self.highest[k]
            highest[at] = np.maximum(np.maximum(block[c, a], block[c, b]), np.maximum(block[d, a], block[d, b]))
        return highest


def depth_pyramid(depth: np.ndarray) -> DepthPyramid:
    """The ``DepthPyramid`` of (H, W) window depths: each level halves the last, an odd row or column
    repeated (so that every block's largest depth is one of its own pixels')."""
    highest = [depth]
    while highest[-1].shape != (1, 1):
        a = highest[-1]
        if a.shape[0] % 2:
            a = np.concatenate([a, a[-1:]], axis=0)
        if a.shape[1] % 2:
            a = np.concatenate([a, a[:, -1:]], axis=1)
        highest.append(np.maximum(np.maximum(a[0::2, 0::2], a[1::2, 0::2]), np.maximum(a[0::2, 1::2], a[1::2, 1::2])))
    return DepthPyramid(highest)


def chunk_footprints(bounds: ChunkBounds, at: np.ndarray, mvp: np.ndarray, w_floor: float,
                     shape: tuple[int, int]):
    """Per chunk of ``at`` (indices): (bounded (C,) bool — every corner of its boxes at clip-space
    w > ``w_floor`` —, its pixel rectangle x0, y0, x1, y1 (C,) int, clipped to the (H, W) image, empty
    where x0 > x1 or y0 > y1, and its depth range low, high (C,), clipped to [0, 1] as the fragments'
    depths are): the extremes of its boxes' projected corners, each corner's clip coordinates taken to be
    off by ``VIEW_MARGIN`` of their size as the view test takes them; the rectangle widened by
    ``FOOTPRINT_PIXELS``. The corners go one at a time over all chunks, each clip coordinate a row of its
    own: numpy over (C, 8, 4) arrays took 23 ms on zdm2's 6,883 chunks. (Bounding each box's clip
    coordinates as intervals instead, and dividing them as such, left out a quarter as many triangles of
    that view.)"""
    height, width = shape
    count = len(at)
    m = np.asarray(mvp, np.float64)
    low, high = np.full((3, count), np.inf), np.full((3, count), -np.inf)
    bounded = np.ones(count, bool)
    for boxes, w in ((bounds.finite, 1.0), (bounds.directions, 0.0)):
        used, centres, halves = ~boxes.empty[at], boxes.centres[at], boxes.halves[at]
        middle = m[:, :3] @ centres.T + w * m[:, 3:]  # (4, C) the centres' clip coordinates
        along = [m[:, axis:axis + 1] * halves[:, axis] for axis in range(3)]  # each half-extent's
        for signs in range(8):
            clip = middle.copy()
            for axis in range(3):
                clip += along[axis] if signs >> axis & 1 else -along[axis]
            bounded &= ~used | (clip[3] > w_floor)
            with np.errstate(divide="ignore", invalid="ignore"):  # an unbounded chunk's values are discarded
                per_w = 1.0 / clip[3]
                slack = (2 * VIEW_MARGIN) * (np.abs(clip[0]) + np.abs(clip[1]) + np.abs(clip[2]) + np.abs(clip[3]))
                slack *= per_w
                ndc = clip[:3] * per_w
            low = np.where(used, np.fmin(low, ndc - slack), low)
            high = np.where(used, np.fmax(high, ndc + slack), high)
    bounded &= np.isfinite(low).all(axis=0) & np.isfinite(high).all(axis=0)
    scale = np.array([[width / 2], [height / 2], [0.5]])
    low = np.where(bounded, (low + 1.0) * scale, 0.0)  # window x, y in pixels and depth
    high = np.where(bounded, (high + 1.0) * scale, 0.0)
    x0 = np.maximum(np.floor(low[0] - FOOTPRINT_PIXELS), 0).astype(np.int64)
    x1 = np.minimum(np.floor(high[0] + FOOTPRINT_PIXELS), width - 1).astype(np.int64)
    y0 = np.maximum(np.floor(low[1] - FOOTPRINT_PIXELS), 0).astype(np.int64)
    y1 = np.minimum(np.floor(high[1] + FOOTPRINT_PIXELS), height - 1).astype(np.int64)
    return bounded, x0, y0, x1, y1, np.clip(low[2], 0.0, 1.0), np.clip(high[2], 0.0, 1.0)


def chunks_occluded(bounds: ChunkBounds, mvp: np.ndarray, w_floor: float, pyramid: DepthPyramid,
                    candidates: np.ndarray) -> np.ndarray:
    """(C,) bool: the ``candidates`` (C,) chunk of sides or dark caps can change no count in front of the
    visible surface: every fragment lies behind the largest scene depth over its footprint, by
    ``DEPTH_QUANTUM``. Chunks not bounded (``chunk_footprints``), over no pixel, or of light caps are kept."""
    occluded = np.zeros(len(bounds.starts), bool)
    at = np.flatnonzero(candidates & np.isin(bounds.roles, (SIDE, DARK_CAP)))
    bounded, x0, y0, x1, y1, low, _ = chunk_footprints(bounds, at, mvp, w_floor, pyramid.shape)
    tested = bounded & (x0 <= x1) & (y0 <= y1)
    scene = pyramid.largest(x0[tested], y0[tested], x1[tested], y1[tested])
    occluded[at[tested]] = low[tested] - DEPTH_QUANTUM > scene
    return occluded
