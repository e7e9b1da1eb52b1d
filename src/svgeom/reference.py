"""CPU ground truth and the software counter, independent of how the volumes were built.

* ``segment_crossings``: how many scene triangles the segment from a point to the light crosses (the ray
  toward a directional light). A triangle is crossed when the point lies in the triangle's light cone (or
  prism) and on the far side of its plane: four plane tests per pair, done as one matrix product.
* ``winding_numbers``: the winding number of points with respect to a bake's expanded volume triangles,
  weighted by multiplicity: signed crossings along segments from a generic reference point, whose own
  winding comes from signed solid angles. Corners at infinity are handled exactly (oriented projective
  determinants, directions in the solid angles), never by placing them far away. It never looks at the
  light, so it checks the volume's geometry independently of how it was built.

The invariant svkit rests on is ``winding_numbers(p, volume) == volume_crossings(p, volume)`` for every p,
and ``winding > 0`` exactly where ``segment_crossings(p) > 0``.
"""

import sys
from typing import NamedTuple

import numpy as np

from .components import triangle_solid_angles
from .counters import facing, facing_signs
from .errors import BadInput
from .exact import extended_vertex, segment_crosses, segment_enters
from .lights import as_vector
from .volumes import plane_is_set

_PAIRS_PER_CHUNK = 4_000_000
#: Triangles per block of ``_inside_all``'s products: a chunk's values for one block (~8 points × 4,096
#: float64) stay within a core's L2 cache.
_FACES_PER_BLOCK = 4096


def _homogeneous(points: np.ndarray) -> np.ndarray:
    return np.concatenate([points, np.ones((len(points), 1))], axis=1)


def _plane_through(a: np.ndarray, b: np.ndarray, light: np.ndarray) -> np.ndarray:
    """Planes (F, 4) through the segments a-b and the (homogeneous) light.

    Both the normal and the offset are taken at the edge, from the short vector b - a (for a point light
    (b - a) × (L - a), equal to (a - L) × (b - L) in exact arithmetic): with a light far from the scene
    the long vectors to it would cancel and put points near the cone's boundary on the wrong side."""
    toward = np.broadcast_to(light[:3], a.shape) if light[3] == 0.0 else light[:3] - a
    normal = np.cross(b - a, toward)
    return np.concatenate([normal, -np.einsum("ij,ij->i", normal, a)[:, None]], axis=1)


def _crossing_planes(vertices, faces, light):
    """Four planes per triangle, (4, F, 4).

    Plane 0 is the triangle's plane oriented so that it is positive *beyond* the triangle as seen from the
    light; planes 1-3 bound the light's cone (prism, for a directional light) over the triangle and are
    positive inside it. A point's segment to the light crosses the triangle exactly where all four are
    positive. Each plane is normalised so its value is a signed distance. Edge-on triangles get a plane
    that is negative everywhere.
    """
    a, b, c = (vertices[faces[:, k]] for k in range(3))
    normal = np.cross(b - a, c - a)
    triangle = np.concatenate([normal, -np.einsum("ij,ij->i", normal, a)[:, None]], axis=1)
    signs = facing_signs(facing(vertices, faces, light))
    triangle *= -signs[:, None]
    triangle[signs == 0] = (0.0, 0.0, 0.0, -1.0)
    planes = [triangle]
    for p, q, opposite in ((a, b, c), (b, c, a), (c, a, b)):
        plane = _plane_through(p, q, light)
        plane *= np.sign(np.einsum("ij,ij->i", plane, _homogeneous(opposite)))[:, None]
        planes.append(plane)
    planes = np.stack(planes)
    lengths = np.linalg.norm(planes[:, :, :3], axis=2, keepdims=True)
    return planes / np.where(lengths > 0, lengths, 1.0)


def _inside_all(points, planes):
    """Yield (slice, m) over chunks of points: m (p, F) is the smallest of each triangle's plane values
    (``planes`` is (k, F, 4)), so the point passes all k tests exactly where m > 0 and is on a test's
    boundary where m ≈ 0. The k products and their minimum go a block of triangles at a time, so that each
    block's values are still in the cache for the minimum (all k × F values of a chunk, then their minimum,
    went through memory: 11.7 -> 8.7 s of SheenCloth's ``verify_bake`` under cProfile)."""
    count, faces = planes.shape[0], planes.shape[1]
    chunk = max(1, _PAIRS_PER_CHUNK // max(1, faces))
    for start in range(0, len(points), chunk):
        p = _homogeneous(points[start:start + chunk])
        smallest = np.empty((len(p), faces))
        for first in range(0, faces, _FACES_PER_BLOCK):
            block = slice(first, first + _FACES_PER_BLOCK)
            values = p @ planes[0, block].T
            for k in range(1, count):
                np.minimum(values, p @ planes[k, block].T, out=values)
            smallest[:, block] = values
        yield slice(start, start + len(p)), smallest


def _near_zero(smallest: np.ndarray, margin: float, counted: np.ndarray):
    """(point, triangle) pairs, in ``np.argwhere``'s order, whose smallest plane value is within ``margin``
    of 0, for the ``counted`` (F,) triangles: what floating point cannot decide. Found in the flattened
    mask, which takes a third of ``np.argwhere``'s time over (p, F)."""
    near = np.abs(smallest) < margin
    near &= counted
    return zip(*np.divmod(np.flatnonzero(near), smallest.shape[1]))


class Decided(NamedTuple):
    """What the exact variants of the counts return: the counts, with every pair floating point could not
    decide decided in rational arithmetic (``exact``); which points lie exactly on a boundary, where the
    count is not defined (``ties``); and which points needed a rational decision at all (``decided``)."""

    values: np.ndarray
    ties: np.ndarray
    decided: np.ndarray


def _weight_row(weights, face: int) -> np.ndarray:
    return weights.getrow(face).toarray().ravel() if hasattr(weights, "tocsr") else np.asarray(weights[face])


def segment_crossings(points, light, vertices, faces, t_min: float = 0.0, weights=None, keep_planes=None,
                      exact: bool = False):
    """(P,) number of triangles crossed by the segment point → light (ray, for a directional light).

    Only crossings farther than ``t_min`` (world units) from the point count, so a point on a surface can
    ignore the surface it lies on. Edge-on triangles (the light in their plane) are never crossed.
    ``weights`` (F,) or (F, K), dense or scipy sparse, counts weighted crossings instead (K counts at once:
    one pass for several subsets of the triangles). ``keep_planes`` (k, F, 4), half-spaces g · x <= h with
    g = 0 for none, counts a triangle only for points inside all of them: the winding of a clamped volume.

    With ``exact`` (and ``t_min`` 0) the result is a ``Decided``: every (point, triangle) pair whose test
    values lie within a relative 1e-9 of zero — a segment grazing an edge, a point on a plane, floating
    point cannot tell — is decided in rational arithmetic (``exact.segment_crosses``) instead.
    """
    points = np.asarray(points, np.float64).reshape(-1, 3)
    light = as_vector(light)
    faces = np.asarray(faces).reshape(-1, 3)
    vertices = np.asarray(vertices, np.float64)
    if exact and t_min > 0:
        raise ValueError("exact crossings are defined for t_min = 0 only")
    if weights is None:
        weights = np.ones(len(faces))
    elif not hasattr(weights, "tocsr"):  # a scipy sparse (F, K) matrix stays sparse
        weights = np.asarray(weights, np.float64)
    result = np.zeros((len(points),) + weights.shape[1:], np.int64)
    ties, decided = np.zeros(len(points), bool), np.zeros(len(points), bool)
    counted = (np.diff(weights.tocsr().indptr) > 0 if hasattr(weights, "tocsr")
               else np.any(weights.reshape(len(faces), -1) != 0, axis=1))
    if not counted.all():  # triangles of weight 0 change no count: leave them out (and their exact tests)
        faces, weights = faces[counted], weights[counted]
        keep_planes = None if keep_planes is None else keep_planes[:, counted]
    if len(faces) and len(points):
        planes = _crossing_planes(vertices, faces, light)
        edge_on = np.all(planes[0, :, :3] == 0, axis=1)  # never crossed, by definition: nothing to decide
        if keep_planes is not None:
            for keep in keep_planes:  # as "positive inside" planes (-g, h), or +inf (never a boundary) where g = 0
                inside = np.where(plane_is_set(keep)[:, None],
                                  np.concatenate([-keep[:, :3], keep[:, 3:]], axis=1), (0, 0, 0, np.inf))
                lengths = np.linalg.norm(inside[:, :3], axis=1, keepdims=True)
                planes = np.concatenate([planes, (inside / np.where(lengths > 0, lengths, 1.0))[None]])
        scale = max(float(np.ptp(vertices, axis=0).max()), float(np.abs(points).max()), 1e-300)
        margin = 1e-9 * scale
        for rows, smallest in _inside_all(points, planes):
            crossed = smallest > 0
            if t_min > 0:
                beyond = _homogeneous(points[rows]) @ planes[0].T  # each point's distance past each plane
                crossed &= _crossing_distance(points[rows], light, beyond, planes[0, :, :3]) > t_min
            result[rows] = np.rint(np.asarray(crossed @ weights)).astype(np.int64)
            if not exact:
                continue
            for i, f in _near_zero(smallest, margin, ~edge_on):
                p = rows.start + i
                keep = () if keep_planes is None else keep_planes[:, f]
                verdict = segment_crosses(points[p], light, vertices[faces[f]], keep)
                decided[p] = True
                if verdict is None:
                    ties[p] = True
                elif verdict != crossed[i, f]:
                    result[p] += np.rint((verdict - int(crossed[i, f])) * _weight_row(weights, f)).astype(np.int64)
    return Decided(result, ties, decided) if exact else result


def _crossing_distance(points, light, beyond, unit_normals):
    """Distance from each point to where its segment toward the light meets each triangle's plane:
    the point's distance past the plane over the cosine between the segment and the plane's normal."""
    direction = light[:3] - points * light[3]
    direction = direction / np.linalg.norm(direction, axis=1, keepdims=True)
    return beyond / np.abs(direction @ unit_normals.T).clip(1e-300)


def face_keep_planes(volume):
    """(k, F, 4) half-spaces g · x <= h that each scene triangle's volume is cut to (None: not clamped):
    its object's clamp plane n · x <= c and, if it has one, its near plane n · x >= c."""
    keep = []
    if volume.vertex_clamp is not None:
        keep.append(volume.vertex_clamp[volume.faces[:, 0]])
    if volume.vertex_near is not None:
        keep.append(-volume.vertex_near[volume.faces[:, 0]])
    return np.stack(keep) if keep else None


def volume_crossings(points, volume, t_min: float = 0.0, exact: bool = False):
    """What the invariant says the winding number is: crossings of the triangles that cast in ``volume``
    (for a clamped object only while the point is between its near and clamp planes)."""
    return segment_crossings(points, volume.light.homogeneous, volume.vertices, volume.faces, t_min,
                             weights=volume.casting, keep_planes=face_keep_planes(volume), exact=exact)


def plane_of(a: np.ndarray, b: np.ndarray, c: np.ndarray) -> np.ndarray:
    """(…, 4) plane vectors v with ``v · x = -det[a; b; c; x]`` for homogeneous points (w ≥ 0).

    For finite a, b, c this is ``(n, -n·a)`` with n = (b - a) × (c - a), so ``v · x > 0`` on the side the
    normal points to; a corner at infinity gives the limit of a far point along its direction, so unbounded
    triangles get the same orientation rule.
    """
    return np.stack([(-1) ** (4 + j) * _minor(a, b, c, *(k for k in range(4) if k != j)) for j in range(4)],
                    axis=-1)


def _minor(a: np.ndarray, b: np.ndarray, c: np.ndarray, i: int, j: int, k: int) -> np.ndarray:
    """det[a; b; c] of the (..., 4) rows' columns i, j, k, by cofactors: ``np.linalg.det`` of the gathered
    3×3 matrices (LAPACK, one at a time) took ~4× as long over a volume's triangles, to the same
    rounding-level values."""
    return (a[..., i] * (b[..., j] * c[..., k] - b[..., k] * c[..., j])
            - a[..., j] * (b[..., i] * c[..., k] - b[..., k] * c[..., i])
            + a[..., k] * (b[..., i] * c[..., j] - b[..., j] * c[..., i]))


def _reference_point(volume, triangles, multiplicity, rng):
    """A generic point whose winding number is known (by solid angles) to be safely integral."""
    finite = volume.vertices
    centre, size = finite.mean(axis=0), np.ptp(finite, axis=0).max() + 1.0
    for _ in range(20):
        q = centre + rng.normal(size=3) * size
        corners = [triangles[:, k, :3] - triangles[:, k, 3:] * q for k in range(3)]
        raw = float(triangle_solid_angles(*corners) @ multiplicity) / (4 * np.pi)
        if abs(raw - round(raw)) < 1e-6:
            return q, int(round(raw))
    raise BadInput("no generic reference point found for the winding number (is the volume degenerate?)")


def winding_numbers(points, volume, seed: int = 12345, exact: bool = False):
    """(P,) integer winding numbers of points w.r.t. the volume's expanded triangles, times multiplicity.

    winding(p) = winding(q) + signed crossings of the segment q → p, for a generic reference point q whose
    winding comes from solid angles. A crossing is the point lying in the cone from q over a triangle and
    beyond the triangle's plane: four plane tests per pair, one matrix product, valid for triangles with
    corners at infinity because every test is an oriented 4×4 determinant. With ``exact`` the result is a
    ``Decided``: pairs whose test values lie within a relative 1e-9 of zero are decided in rational
    arithmetic on the ideal volume (``exact.segment_enters``, ``exact.extended_vertex``).
    """
    volume = volume.with_caps()
    indices, multiplicity, _ = volume.per_triangle()
    indices = indices.astype(np.int64)
    triangles = volume.extended_vertices()[indices]
    points = np.asarray(points, np.float64).reshape(-1, 3)
    q, base = _reference_point(volume, triangles, multiplicity, np.random.default_rng(seed))
    qh = np.append(q, 1.0)
    a, b, c = triangles[:, 0], triangles[:, 1], triangles[:, 2]
    triangle_plane = plane_of(a, b, c)
    side_of_q = np.sign(triangle_plane @ qh)
    cone = []
    for p, r, opposite in ((a, b, c), (b, c, a), (c, a, b)):
        plane = plane_of(np.broadcast_to(qh, p.shape), p, r)
        cone.append(plane * np.sign(np.einsum("ij,ij->i", plane, opposite))[:, None])
    # Entering through a triangle (q on its outer side) adds its multiplicity; leaving subtracts it.
    weight = (side_of_q * multiplicity).astype(np.float64)
    weight[np.any([np.einsum("ij,ij->i", pl, opp) == 0 for pl, opp in zip(cone, (c, a, b))], axis=0)] = 0.0
    planes = np.stack([triangle_plane * -side_of_q[:, None]] + cone)  # plane 0 > 0: past the triangle from q
    lengths = np.linalg.norm(planes[:, :, :3], axis=2, keepdims=True)
    planes = planes / np.where(lengths > 0, lengths, 1.0)  # values become signed distances
    winding = np.full(len(points), base, np.int64)
    ties, decided = np.zeros(len(points), bool), np.zeros(len(points), bool)
    scale = max(float(np.ptp(volume.vertices, axis=0).max()), float(np.abs(points).max(initial=0.0)),
                float(np.abs(q).max()), 1e-300)
    corners = {}
    for rows, smallest in _inside_all(points, planes):
        entered = smallest > 0
        winding[rows] += np.rint(entered @ weight).astype(np.int64)
        if not exact:
            continue
        for i, t in _near_zero(smallest, 1e-9 * scale, weight != 0):
            p = rows.start + i
            for k in indices[t]:
                if k not in corners:
                    corners[k] = extended_vertex(volume, int(k))
            verdict = segment_enters(q, points[p], [corners[k] for k in indices[t]], multiplicity[t])
            decided[p] = True
            if verdict is None:
                ties[p] = True
            else:
                winding[p] += verdict - int(entered[i, t] * weight[t])
    return Decided(winding, ties, decided) if exact else winding


def first_hits(origins, directions, vertices, faces):
    """Nearest hit of each ray: (t (R,) float64, inf on a miss; face (R,) int64, -1 on a miss).

    Uses Embree (``embreex``) when installed, else a chunked Möller–Trumbore; t is recomputed in float64
    from the hit triangle's plane either way.
    """
    origins = np.asarray(origins, np.float64).reshape(-1, 3)
    directions = np.asarray(directions, np.float64).reshape(-1, 3)
    faces = np.asarray(faces, np.int64).reshape(-1, 3)
    vertices = np.asarray(vertices, np.float64)
    try:
        import trimesh  # noqa: PLC0415  (Embree is optional: the [fast] extra)
        from trimesh.ray.ray_pyembree import RayMeshIntersector  # noqa: PLC0415  (needs embreex)
    except ImportError:
        warn_slow_rays()
        face = _first_hits_numpy(origins, directions, vertices, faces)
    else:
        mesh = trimesh.Trimesh(vertices, faces, process=False, validate=False)
        face = np.asarray(RayMeshIntersector(mesh).intersects_first(origins, directions), np.int64)
    t = np.full(len(origins), np.inf)
    hit = face >= 0
    if hit.any():
        a, b, c = (vertices[faces[face[hit], k]] for k in range(3))
        normal = np.cross(b - a, c - a)
        t[hit] = np.einsum("ij,ij->i", normal, a - origins[hit]) / np.einsum("ij,ij->i", normal, directions[hit])
    return t, face


_warned_slow_rays: list = []


def warn_slow_rays() -> None:
    """Say once per process, on stderr, that ray casting runs without Embree (about 300× slower on the
    README's verify-render example): embreex is a dependency wherever it has wheels, so this is a platform
    without them, or an install that skipped it."""
    if not _warned_slow_rays:
        _warned_slow_rays.append(True)
        sys.stderr.write("svkit: embreex (Embree) is not installed: ray casting uses the slow numpy path "
                         "(pip install embreex)\n")


def _first_hits_numpy(origins, directions, vertices, faces):
    a, b, c = (vertices[faces[:, k]] for k in range(3))
    edge1, edge2 = b - a, c - a
    face = np.full(len(origins), -1, np.int64)
    chunk = max(1, _PAIRS_PER_CHUNK // max(1, len(faces)))
    for start in range(0, len(origins), chunk):
        o, d = origins[start:start + chunk, None, :], directions[start:start + chunk, None, :]
        pvec = np.cross(d, edge2[None])
        det = np.einsum("rfi,fi->rf", pvec, edge1)
        with np.errstate(divide="ignore", invalid="ignore"):
            inv = 1.0 / det
            tvec = o - a[None]
            u = np.einsum("rfi,rfi->rf", tvec, pvec) * inv
            qvec = np.cross(tvec, edge1[None])
            v = np.einsum("rfi,rfi->rf", np.broadcast_to(d, qvec.shape), qvec) * inv
            t = np.einsum("rfi,fi->rf", qvec, edge2) * inv
        ok = (det != 0) & (u >= 0) & (v >= 0) & (u + v <= 1) & (t > 0)
        t = np.where(ok, t, np.inf)
        best = np.argmin(t, axis=1)
        found = np.isfinite(t[np.arange(len(best)), best])
        face[start:start + chunk] = np.where(found, best, -1)
    return face
