"""Pixel-exact verification of a render against CPU ray casting (``svkit verify-render``).

For every pixel the primary ray of ``camera_rays`` (the renderer's exact convention) is cast into the bake's
scene triangles (``svgeom.reference.first_hits``, Embree when installed). A hit point is then classed:

* ``MISS`` — no triangle; the render must show background (mask 255);
* ``AWAY`` — the visible side of the hit triangle faces away from the light (or is edge-on): it is dark
  whatever the count says, and the count on a surface that is its own volume's boundary is a convention,
  so these pixels are reported but not compared;
* ``LIT`` / ``SHADOWED`` — the segment from the hit point to the light crosses no / some caster triangle
  (``svgeom.reference.segment_crossings`` with a small ``t_min`` so the surface itself does not count);
* ``NOT_RECEIVER`` — the hit triangle belongs to an object that is only a caster: its shadow state is not
  defined (culling and clamping may change it), so it is not compared;
* ``OUTSIDE_CONE`` — a spot light's cone does not reach the point: the count there is not defined (the bake
  culls what the cone cannot reach), but the spot must add no light: the rendered pixel must equal the
  ambient-only frame's (``lit_outside_cone``).

The boundary band is every pixel whose 3×3 neighbourhood holds more than one class, or touches a depth
discontinuity (a jump in 1/depth, which is exactly linear in screen space on a plane, so its second
difference finds silhouettes without flagging smooth or grazing surfaces). Outside the band the rendered
mask must equal the ground truth on every LIT/SHADOWED pixel and show background on every MISS pixel.
"""

from dataclasses import dataclass

import numpy as np

from svgeom import reference

from .camera import Camera, camera_rays, default_camera, scene_bounds
from .renderer import Renderer

MISS, LIT, SHADOWED, AWAY, NOT_RECEIVER, OUTSIDE_CONE = -1, 0, 1, 2, 3, 4
#: Relative second difference of 1/depth above which a pixel sits on a depth discontinuity.
DEPTH_JUMP = 5e-3
#: Crossings nearer to the hit point than this fraction of the scene diagonal are the surface itself.
SELF_TOLERANCE = 1e-6
#: Above this many point × triangle pairs the shadow test uses first hits toward the light (Embree) instead
#: of the all-pairs exact crossing count.
EXACT_PAIRS_LIMIT = 3e7


@dataclass
class GroundTruth:
    classes: np.ndarray  # (H, W) int8: MISS, LIT, SHADOWED, AWAY, NOT_RECEIVER, OUTSIDE_CONE
    band: np.ndarray  # (H, W) bool: excluded from the comparison
    depth: np.ndarray  # (H, W) float64 distance along the view direction (inf on a miss)
    face: np.ndarray  # (H, W) int64 hit triangle (−1 on a miss)
    light_index: int


def _filter3(values: np.ndarray, reduce) -> np.ndarray:
    padded = np.pad(values, 1, mode="edge")
    h, w = values.shape
    stack = [padded[1 + dy:1 + dy + h, 1 + dx:1 + dx + w] for dy in (-1, 0, 1) for dx in (-1, 0, 1)]
    return reduce(np.stack(stack), axis=0)


def depth_discontinuities(depth: np.ndarray) -> np.ndarray:
    """(H, W) bool: pixels where 1/depth is not locally linear (silhouettes, contact jumps)."""
    finite = np.isfinite(depth)
    inverse = np.where(finite, 1.0 / np.where(finite, depth, 1.0), 0.0)
    padded = np.pad(inverse, 1, mode="edge")
    h, w = depth.shape
    centre = padded[1:1 + h, 1:1 + w]
    flag = np.zeros(depth.shape, bool)
    for dy, dx in ((0, 1), (1, 0), (1, 1), (1, -1)):
        a = padded[1 + dy:1 + dy + h, 1 + dx:1 + dx + w]
        b = padded[1 - dy:1 - dy + h, 1 - dx:1 - dx + w]
        flag |= np.abs(a + b - 2 * centre) > DEPTH_JUMP * np.abs(centre)
    return flag & finite


def _embree_available() -> bool:
    try:
        import embreex  # noqa: F401, PLC0415  (probing for the optional [fast] extra)
    except ImportError:
        return False
    return True


def shadow_truth(points: np.ndarray, light: np.ndarray, vertices: np.ndarray, faces: np.ndarray,
                 tolerance: float) -> np.ndarray:
    """(P,) bool: the segment from each point to the light crosses a scene triangle farther than
    ``tolerance`` from the point.

    Small problems use the exact all-pairs count (``segment_crossings``). Large ones cast one shadow ray per
    point with Embree (``first_hits``) from ``tolerance`` along the ray; a point whose first hit is within
    ten tolerances (a possible self-hit at a grazing angle) is settled by the exact count instead.
    """
    if len(points) * len(faces) <= EXACT_PAIRS_LIMIT or not _embree_available():
        if len(points) * len(faces) > EXACT_PAIRS_LIMIT:
            reference.warn_slow_rays()
        return reference.segment_crossings(points, light, vertices, faces, t_min=tolerance) > 0
    direction = light[:3] - points * light[3]
    length = np.linalg.norm(direction, axis=1)
    direction = direction / length[:, None]
    t, _ = reference.first_hits(points + tolerance * direction, direction, vertices, faces)
    reach = np.inf if light[3] == 0 else (length - tolerance)
    shadowed = t < reach
    unsure = np.flatnonzero(t < 10 * tolerance)
    if len(unsure):
        shadowed[unsure] = reference.segment_crossings(points[unsure], light, vertices, faces,
                                                       t_min=tolerance) > 0
    return shadowed


def ground_truth(bake, camera: Camera, light_index: int = 0) -> GroundTruth:
    """Ray-cast classes and boundary band for one light (see the module docstring)."""
    vertices = np.asarray(bake.vertices, np.float64)
    faces = np.asarray(bake.faces, np.int64)
    light = bake.volumes[light_index].light
    h, w = camera.height, camera.width
    origins, directions = camera_rays(camera)
    t, face = reference.first_hits(origins, directions, vertices, faces)
    hit = face >= 0
    points = origins + np.where(hit, t, 0.0)[:, None] * directions
    a, b, c = (vertices[faces[np.where(hit, face, 0), k]] for k in range(3))
    normal = np.cross(b - a, c - a)
    normal /= np.maximum(np.linalg.norm(normal, axis=1, keepdims=True), 1e-300)
    normal *= np.where(np.einsum("ij,ij->i", normal, directions) > 0, -1.0, 1.0)[:, None]  # the visible side
    to_light = light.toward(points)
    to_light /= np.maximum(np.linalg.norm(to_light, axis=1, keepdims=True), 1e-300)
    facing = np.einsum("ij,ij->i", normal, to_light) > 1e-9
    classes = np.full(h * w, MISS, np.int8)
    classes[hit & ~facing] = AWAY
    receiver = np.asarray(bake.receiver_faces)[np.where(hit, face, 0)]
    classes[hit & ~receiver] = NOT_RECEIVER
    in_cone = light.in_cone(points)
    classes[hit & facing & receiver & ~in_cone] = OUTSIDE_CONE
    candidates = np.flatnonzero(hit & facing & receiver & in_cone)
    _, radius = scene_bounds(vertices)
    casters = faces[np.asarray(bake.caster_faces)]
    shadowed = shadow_truth(points[candidates], light.homogeneous, vertices, casters, SELF_TOLERANCE * 2 * radius)
    classes[candidates] = np.where(shadowed, SHADOWED, LIT)
    classes = classes.reshape(h, w)
    _, _, forward = camera.basis()
    along = np.einsum("ij,j->i", directions, forward)
    depth = np.where(hit, (t + camera.near / along) * along, np.inf).reshape(h, w)
    mixed = _filter3(classes, np.min) != _filter3(classes, np.max)
    band = mixed | _filter3(depth_discontinuities(depth), np.max)
    return GroundTruth(classes, band, depth, np.where(hit, face, -1).reshape(h, w), light_index)


def compare(mask: np.ndarray, truth: GroundTruth) -> dict:
    """Mismatch counts of a rendered mask (255 / 1 / 0) against the ground truth, outside the band."""
    classes, keep = truth.classes, ~truth.band
    compared = keep & ((classes == LIT) | (classes == SHADOWED))
    expected = (classes == SHADOWED).astype(np.uint8)
    false_shadow = compared & (classes == LIT) & (mask == 1)
    false_light = compared & (classes == SHADOWED) & (mask == 0)
    missing = compared & (mask == 255)
    extra = keep & (classes == MISS) & (mask != 255)
    mismatch = (compared & (mask != expected)) | extra
    return {
        "pixels": int(mask.size), "compared": int(compared.sum()), "band": int(truth.band.sum()),
        "faces_away": int((classes == AWAY).sum()), "background": int((classes == MISS).sum()),
        "shadowed": int((compared & (classes == SHADOWED)).sum()),
        "false_shadow": int(false_shadow.sum()), "false_light": int(false_light.sum()),
        "missing_geometry": int(missing.sum()), "extra_geometry": int(extra.sum()),
        "mismatches": int(mismatch.sum()),
        "band_disagreements": int((truth.band & ((classes == LIT) | (classes == SHADOWED))
                                   & (mask != expected)).sum()),
    }


def negative_counts(result, backend: str) -> np.ndarray:
    """(H, W) bool: visible pixels whose count is negative — impossible for a valid method on depth that
    agrees with coverage. The stencil holds counts modulo 256, so there 128..255 reads as negative."""
    counts = result.counts
    negative = counts < 0 if backend == "counter" else (counts >= 128) & (counts <= 255)
    return negative & result.coverage


def verify_render(bake, camera: Camera | None = None, method: str = "auto", backend: str = "stencil",
                  lights=None, depth: str = "auto", progress=None) -> dict:
    """Render each light alone and compare its mask with ray-cast ground truth; ``ok`` is False on any
    mismatch or negative count outside the boundary band, on a spot's light outside its cone, and for a
    light with no pixel to compare (nothing was checked). ``depth``: the renderer's depth mode
    (``renderer.DEPTH_MODES``). ``progress(stage, done, total)`` is told of each light checked."""
    report_progress = progress or (lambda stage, done, total: None)
    camera = camera or default_camera(bake)
    indices = list(range(len(bake.volumes))) if lights is None else [int(i) for i in lights]
    report = {"method": method, "backend": backend, "size": [camera.width, camera.height], "lights": []}
    with Renderer(bake, depth) as renderer:
        ambient = None
        for done, index in enumerate(indices):
            report_progress("checking", done, len(indices))
            result = renderer.render(camera, method, backend, lights=[index], wrap_check=True)
            truth = ground_truth(bake, camera, index)
            entry = compare(result.mask, truth)
            if bake.volumes[index].light.is_spot:
                if ambient is None:
                    ambient = renderer.render(camera, lights=[], measure=False).image
                outside = (truth.classes == OUTSIDE_CONE) & ~truth.band
                entry.update(outside_cone=int(outside.sum()),
                             lit_outside_cone=int((outside & np.any(result.image != ambient, axis=2)).sum()))
            negative = negative_counts(result, result.stats.lights[0].backend)
            entry.update(light=index, method=result.stats.lights[0].method,
                         why=result.stats.lights[0].why, warnings=result.stats.warnings,
                         negative_counts=int(negative.sum()),
                         negative_outside_band=int((negative & ~truth.band).sum()))
            report["lights"].append(entry)
        report["depth"] = renderer.depth
    report_progress("checking", len(indices), len(indices))
    report["mismatches"] = sum(e["mismatches"] for e in report["lights"])
    report["negative_outside_band"] = sum(e["negative_outside_band"] for e in report["lights"])
    report["compared"] = sum(e["compared"] for e in report["lights"])
    # a check that compares nothing must fail: every light needs compared pixels
    report["ok"] = (report["mismatches"] == 0 and report["negative_outside_band"] == 0
                    and all(e["compared"] > 0 and not e.get("lit_outside_cone") for e in report["lights"]))
    return report
