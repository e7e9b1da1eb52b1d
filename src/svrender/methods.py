"""Which counting method to use per light, and the proofs behind the choice.

* ``zpass`` — the textbook method: count the volume faces between the near plane and the visible surface
  (front +m, back −m, on depth pass). Side faces are clipped by the near plane like the scene, so it is
  exact iff every point of the near-plane rectangle lies outside every volume.
* ``zfail`` — Carmack's reverse: count the faces *behind* the visible surface (back +m, front −m, on
  depth fail), caps included and depth clamp on so nothing at infinity is clipped; infinity is always lit,
  so it is exact for any eye and near plane. Needs a bake with caps.
* ``zpass-offset`` — z-pass with depth clamp (so the near plane clips nothing and counting starts at the
  eye itself) and the count initialised to the eye's winding number, one CPU point query per light
  (``svgeom.reference.volume_crossings``). Exact for any eye not on a volume surface; needs no caps.
* ``auto`` — z-pass when it is provably safe, else z-fail (z-pass-offset for a caps-less bake). "Provably
  safe" (the precise form of Everitt & Kilgard 2002 / Doom 3 BFG's view-inside-volume test): the eye has
  winding 0 *and* no volume surface comes within the near-plane corner distance ``r`` of the eye. The ball
  of radius ``r`` around the eye contains the near-plane rectangle, and a winding number can only change
  across a volume surface, so every point of the rectangle then has winding 0.

Distances to volume triangles with vertices at infinity are computed exactly for this test by truncating each
such triangle at a distance beyond which it cannot come back within ``r`` (see ``volume_within``).
"""

import numpy as np

from svgeom.errors import BadInput
from svgeom.reference import volume_crossings
from svgeom.volumes import DARK_CAP

from .counting import COUNTING
from .drawlist import DrawList

METHODS = ("auto", *COUNTING)  # "auto" chooses one of the counting methods per light and view


def point_triangle_distance(p: np.ndarray, a: np.ndarray, b: np.ndarray, c: np.ndarray) -> np.ndarray:
    """Exact distances (T,) from point p (3,) to triangles (a, b, c) (each (T, 3)); degenerate ones as segments."""
    def segment(u, v):
        d = v - u
        length2 = np.einsum("ij,ij->i", d, d)
        with np.errstate(divide="ignore", invalid="ignore"):
            t = np.clip(np.einsum("ij,ij->i", p - u, d) / length2, 0.0, 1.0)
        t = np.where(length2 > 0, t, 0.0)
        return np.linalg.norm(u + t[:, None] * d - p, axis=1)

    best = np.minimum(np.minimum(segment(a, b), segment(b, c)), segment(c, a))
    n = np.cross(b - a, c - a)
    norm = np.linalg.norm(n, axis=1)
    ok = norm > 0
    with np.errstate(divide="ignore", invalid="ignore"):
        unit = n / norm[:, None]
        height = np.einsum("ij,ij->i", p - a, unit)
        q = p - height[:, None] * unit
        inside = ok.copy()
        for u, v in ((a, b), (b, c), (c, a)):
            inside &= np.einsum("ij,ij->i", np.cross(v - u, q - u), n) >= 0
    return np.where(inside, np.minimum(best, np.abs(height)), best)


def volume_within(point: np.ndarray, radius: float, triangles: np.ndarray) -> np.ndarray:
    """(T,) bool: homogeneous triangles (T, 3, 4) (w = 1 finite, w = 0 at infinity) that come within
    ``radius`` of ``point``.

    A triangle with finite corners F and directions D is the convex set conv(F) + cone(D). A point of it
    within ``radius`` of ``point`` is c + Σ sᵢ dᵢ (unit dᵢ) with |Σ sᵢ dᵢ| ≤ radius + max|f − point|, and
    |Σ sᵢ dᵢ| ≥ μ Σ sᵢ with μ = 1 for one direction and cos(θ/2) for two at angle θ; so truncating every
    direction at S = (radius + max|f − point|)/μ loses no such point and adds none (the truncation is a
    subset). The truncated triangle is a triangle or a parallelogram: exact point-triangle distances follow.
    All-infinite triangles (dark caps) are at infinity and never within.
    """
    triangles = np.asarray(triangles, np.float64)
    w = triangles[:, :, 3]
    xyz = triangles[:, :, :3]
    finite = w > 0.5
    n_finite = finite.sum(axis=1)
    result = np.zeros(len(triangles), bool)
    p = np.asarray(point, np.float64)
    # all finite
    sel = np.flatnonzero(n_finite == 3)
    if len(sel):
        t = xyz[sel]
        result[sel] = point_triangle_distance(p, t[:, 0], t[:, 1], t[:, 2]) <= radius
    # two finite corners f0, f1 and one direction d: parallelogram f0, f1, f1 + S d, f0 + S d
    sel = np.flatnonzero(n_finite == 2)
    if len(sel):
        t, fin = xyz[sel], finite[sel]
        order = np.argsort(~fin, axis=1, kind="stable")  # finite corners first
        t = np.take_along_axis(t, order[:, :, None], axis=1)
        f0, f1, d = t[:, 0], t[:, 1], t[:, 2]
        d = d / np.linalg.norm(d, axis=1, keepdims=True)
        reach = radius + np.maximum(np.linalg.norm(f0 - p, axis=1), np.linalg.norm(f1 - p, axis=1))
        far0, far1 = f0 + reach[:, None] * d, f1 + reach[:, None] * d
        result[sel] = ((point_triangle_distance(p, f0, f1, far1) <= radius)
                       | (point_triangle_distance(p, f0, far1, far0) <= radius))
    # one finite corner f and two directions d1, d2: triangle f, f + S d1, f + S d2
    sel = np.flatnonzero(n_finite == 1)
    if len(sel):
        t, fin = xyz[sel], finite[sel]
        order = np.argsort(~fin, axis=1, kind="stable")
        t = np.take_along_axis(t, order[:, :, None], axis=1)
        f, d1, d2 = t[:, 0], t[:, 1], t[:, 2]
        d1 = d1 / np.linalg.norm(d1, axis=1, keepdims=True)
        d2 = d2 / np.linalg.norm(d2, axis=1, keepdims=True)
        mu = np.maximum(np.linalg.norm(d1 + d2, axis=1) / 2, 1e-9)  # cos(θ/2)
        reach = (radius + np.linalg.norm(f - p, axis=1)) / mu
        result[sel] = point_triangle_distance(p, f, f + reach[:, None] * d1, f + reach[:, None] * d2) <= radius
    return result


def eye_count(volume, eye: np.ndarray) -> int:
    """The eye's count: one CPU point query (svgeom.reference). By the invariant the winding number equals
    the number of casting triangles crossed from the eye to the light, which one matrix product gives."""
    return int(volume_crossings(np.asarray(eye, np.float64)[None, :], volume)[0])


def surfaces_near_eye(volume, drawlist: DrawList, eye: np.ndarray, radius: float) -> int:
    """How many finite-reaching volume triangles (sides and light caps) come within ``radius`` of the eye."""
    rows = np.concatenate([drawlist.indices[r.start:r.start + r.count] for r in drawlist.ranges
                           if r.role != DARK_CAP and r.count] or [np.zeros((0, 3), np.uint32)])
    if not len(rows):
        return 0
    triangles = volume.extended_vertices()[rows.astype(np.int64)]
    return int(volume_within(eye, radius, triangles).sum())


def choose_method(requested: str, volume, drawlist: DrawList, vertices: np.ndarray, camera) -> dict:
    """{'method', 'why', 'eye_count'} for one light; raises BadInput for an impossible request."""
    if requested not in METHODS:
        raise BadInput(f"method {requested!r}: expected one of {', '.join(METHODS)}")
    has_caps = drawlist.has_caps
    if requested == "zfail" and not has_caps:
        raise BadInput("method zfail needs caps, but this bake was made without them (--no-caps); "
                       "use zpass-offset or zpass")
    if requested == "zfail":
        return {"method": "zfail", "why": "requested", "eye_count": None}
    if requested == "zpass":
        return {"method": "zpass", "why": "requested (exact only if the near-plane rectangle is outside "
                "every volume)", "eye_count": None}
    count = eye_count(volume, camera.eye)
    radius = float(np.linalg.norm(camera.near_rectangle() - camera.eye, axis=1).max())
    near = surfaces_near_eye(volume, drawlist, camera.eye, radius)
    if requested == "zpass-offset":
        why = f"requested; the eye's count is {count}"
        if near:
            why += (f" ({near} volume triangle(s) pass within {radius:.4g} of the eye: exact unless the eye is "
                    "on one of them)")
        return {"method": "zpass-offset", "why": why + _capsless_note(drawlist, vertices, camera, radius),
                "eye_count": count}
    if count == 0 and near == 0:
        return {"method": "zpass", "eye_count": 0,
                "why": f"z-pass is safe: the eye is outside every volume (winding 0) and no volume surface "
                       f"comes within {radius:.4g} of it (the near-plane rectangle's corner distance)"}
    if count != 0:
        reason = f"the eye is inside the volume (winding {count})"
    else:
        reason = f"{near} volume triangle(s) come within {radius:.4g} of the eye (the near plane may cut a volume)"
    if has_caps:
        return {"method": "zfail", "eye_count": count, "why": f"z-pass unsafe: {reason}; z-fail is exact"}
    return {"method": "zpass-offset", "eye_count": count,
            "why": f"z-pass unsafe: {reason}; the bake has no caps, so z-pass with the eye's count ({count})"
                   + _capsless_note(drawlist, vertices, camera, radius)}


def _capsless_note(drawlist: DrawList, vertices, camera, radius) -> str:
    """z-pass-offset also counts the light caps of scene triangles cut away by the near plane; a caps-less
    bake cannot, so say when the near plane may cut a scene triangle (``faces`` are those of the bake)."""
    if drawlist.has_caps or drawlist.scene_faces is None:
        return ""
    finite = np.concatenate([np.asarray(vertices, np.float64), np.ones((len(vertices), 1))], axis=1)
    near = int(volume_within(camera.eye, radius, finite[drawlist.scene_faces]).sum())
    if not near:
        return ""
    return (f"; warning: {near} scene triangle(s) come within {radius:.4g} of the eye and this caps-less bake "
            "has no light caps to count them where the near plane cuts them away")
