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

import numpy as np

from .components import triangle_solid_angles

_PAIRS_PER_CHUNK = 4_000_000


def _homogeneous(points: np.ndarray) -> np.ndarray:
    return np.concatenate([points, np.ones((len(points), 1))], axis=1)


def _plane_through(a: np.ndarray, b: np.ndarray, light: np.ndarray) -> np.ndarray:
    """Planes (F, 4) through the segments a-b and the (homogeneous) light."""
    if light[3] == 0.0:
        normal = np.cross(b - a, np.broadcast_to(light[:3], a.shape))
        return np.concatenate([normal, -np.einsum("ij,ij->i", normal, a)[:, None]], axis=1)
    normal = np.cross(a - light[:3], b - light[:3])
    return np.concatenate([normal, -(normal @ light[:3])[:, None]], axis=1)


def _crossing_planes(vertices, faces, light):
    """Triangle planes and inward-oriented light-cone edge planes, (F, 4) each, plus the facing f = T·L."""
    a, b, c = (vertices[faces[:, k]] for k in range(3))
    normal = np.cross(b - a, c - a)
    triangle = np.concatenate([normal, -np.einsum("ij,ij->i", normal, a)[:, None]], axis=1)
    facing_value = triangle @ light
    sides = []
    for p, q, opposite in ((a, b, c), (b, c, a), (c, a, b)):
        plane = _plane_through(p, q, light)
        plane *= np.sign(np.einsum("ij,ij->i", plane, _homogeneous(opposite)))[:, None]
        sides.append(plane)
    return triangle, sides, facing_value


def segment_crossings(points, light, vertices, faces, t_min: float = 0.0) -> np.ndarray:
    """(P,) number of triangles crossed by the segment point → light (ray, for a directional light).

    Only crossings farther than ``t_min`` (world units) from the point count, so a point on a surface can
    ignore the surface it lies on. Edge-on triangles (the light in their plane) are never crossed.
    """
    points = np.asarray(points, np.float64).reshape(-1, 3)
    light = np.asarray(light, np.float64)
    faces = np.asarray(faces).reshape(-1, 3)
    result = np.zeros(len(points), np.int64)
    if not len(faces) or not len(points):
        return result
    triangle, sides, facing_value = _crossing_planes(np.asarray(vertices, np.float64), faces, light)
    planes = np.concatenate([triangle] + sides, axis=1).reshape(len(faces), 4, 4)  # (F, plane, coeff)
    planes = planes.transpose(2, 0, 1).reshape(4, -1)  # (coeff, F*4)
    valid = facing_value != 0
    chunk = max(1, _PAIRS_PER_CHUNK // len(faces))
    for start in range(0, len(points), chunk):
        p = points[start:start + chunk]
        values = (_homogeneous(p) @ planes).reshape(len(p), len(faces), 4)
        at_point = values[:, :, 0]
        crossed = valid & (values[:, :, 1] > 0) & (values[:, :, 2] > 0) & (values[:, :, 3] > 0)
        crossed &= at_point * facing_value < 0
        if t_min > 0:
            crossed &= _crossing_distance(p, light, at_point, facing_value) > t_min
        result[start:start + chunk] = crossed.sum(axis=1)
    return result


def _crossing_distance(points, light, at_point, facing_value):
    """Distance from each point to where its segment to the light meets each triangle's plane."""
    with np.errstate(divide="ignore", invalid="ignore"):
        if light[3] == 0.0:
            return -at_point * np.linalg.norm(light[:3]) / facing_value
        fraction = at_point / (at_point - facing_value)
        return fraction * np.linalg.norm(light[:3] - points, axis=1)[:, None]


def volume_crossings(points, volume, t_min: float = 0.0) -> np.ndarray:
    """What the invariant says the winding number is: crossings of the triangles that cast in ``volume``."""
    return segment_crossings(points, volume.light, volume.vertices, volume.faces[volume.casting], t_min)


def plane_of(a: np.ndarray, b: np.ndarray, c: np.ndarray) -> np.ndarray:
    """(…, 4) plane vectors v with ``v · x = -det[a; b; c; x]`` for homogeneous points (w ≥ 0).

    For finite a, b, c this is ``(n, -n·a)`` with n = (b - a) × (c - a), so ``v · x > 0`` on the side the
    normal points to; a corner at infinity gives the limit of a far point along its direction, so unbounded
    triangles get the same orientation rule.
    """
    columns = [[0, 1, 2, 3][:j] + [0, 1, 2, 3][j + 1:] for j in range(4)]
    rows = np.stack([a, b, c], axis=-2)  # (..., 3, 4)
    return np.stack([(-1) ** (4 + j) * np.linalg.det(rows[..., cols]) for j, cols in enumerate(columns)], axis=-1)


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
    raise RuntimeError("no generic reference point found for the winding number")


def winding_numbers(points, volume, seed: int = 12345) -> np.ndarray:
    """(P,) integer winding numbers of points w.r.t. the volume's expanded triangles, times multiplicity.

    winding(p) = winding(q) + signed crossings of the segment q → p, for a generic reference point q whose
    winding comes from solid angles. A crossing is the point lying in the cone from q over a triangle and
    beyond the triangle's plane: four plane tests per pair, one matrix product, valid for triangles with
    corners at infinity because every test is an oriented 4×4 determinant.
    """
    if not volume.has_caps:
        volume = volume.with_caps()
    triangles, multiplicity, _ = volume.expand()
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
    weight = (side_of_q * multiplicity).astype(np.float64)
    weight[np.any([np.einsum("ij,ij->i", pl, opp) == 0 for pl, opp in zip(cone, (c, a, b))], axis=0)] = 0.0
    planes = np.stack([triangle_plane] + cone, axis=1).transpose(2, 0, 1).reshape(4, -1)
    winding = np.full(len(points), base, np.int64)
    chunk = max(1, _PAIRS_PER_CHUNK // max(1, len(triangles)))
    for start in range(0, len(points), chunk):
        p = points[start:start + chunk]
        values = (_homogeneous(p) @ planes).reshape(len(p), len(triangles), 4)
        crossed = (values[:, :, 1] > 0) & (values[:, :, 2] > 0) & (values[:, :, 3] > 0)
        crossed &= values[:, :, 0] * side_of_q < 0
        winding[start:start + chunk] += np.rint(crossed @ weight).astype(np.int64)
    return winding


def is_shadowed(points, bake, light_index: int = 0, t_min: float = 0.0) -> np.ndarray:
    """(P,) bool: the segment from the point to light ``light_index`` crosses any scene triangle."""
    light = bake.volumes[light_index].light
    return segment_crossings(points, light, bake.vertices, bake.faces, t_min) > 0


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
        import trimesh
        from trimesh.ray.ray_pyembree import RayMeshIntersector
    except ImportError:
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
