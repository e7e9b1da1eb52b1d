"""Checking a bake against ground truth at sample points: the invariant, exactly, per light.

For each light:

* **count** — everywhere, winding(p) (software counter over the baked triangles) equals the number of
  casting triangles the segment p → light crosses (for a clamped caster, only while p is on the light's
  side of its clamp plane);
* **shadow** — winding(p) > 0 exactly where the segment crosses any caster triangle: everywhere for a plain
  bake, inside the receivers' boxes for a culled or clamped one (outside them, culling and clamping may
  change counts by design);
* **sign** — winding(p) >= 0 everywhere.

For a spot light the shadow check is made inside its cone only (outside it the spot lights nothing, and its
bake may cull the casters and receivers there); the count and sign checks still hold everywhere.

Points are a third uniform in the scene's enlarged box (for a spot: in its cone, out to the scene), a third
just behind scene triangles as seen from the light (so that many are shadowed), and a third uniform in
receiver boxes (for a spot: the part of them in its cone, where there is one).
"""

import time

import numpy as np

from .certificate import volume_open_edges
from .cull import BOX_PAD, object_geometry
from .errors import BadInput
from .intake import SceneMesh, bounds, caster_faces, diagonal
from .lights import Light, extrude
from .reference import segment_crossings, volume_crossings, winding_numbers


def sample_points(vertices, faces, light: Light, count: int, rng, boxes=None) -> np.ndarray:
    """``count`` points: uniform in the box enlarged by 30 % of its diagonal (a spot: in its cone), just
    behind triangles, and (if ``boxes`` (B, 2, 3) are given) uniform in those boxes (a spot: in the cone)."""
    low, high = bounds(vertices)
    scale = diagonal(vertices) or 1.0
    parts = 3 if boxes is not None and len(boxes) else 2
    sizes = [count // parts + (1 if i < count % parts else 0) for i in range(parts)]
    if light.is_spot:
        uniform = points_in_cone(light, np.linalg.norm(vertices - light.position, axis=1).max() + 0.3 * scale,
                                 sizes[0], rng)
    else:
        uniform = rng.uniform(low - 0.3 * scale, high + 0.3 * scale, size=(sizes[0], 3))
    chosen = faces[rng.integers(0, len(faces), sizes[1])]
    weights = rng.dirichlet(np.ones(3), sizes[1])
    on_surface = np.einsum("pk,pki->pi", weights, vertices[chosen])
    away = extrude(on_surface, light)
    away /= np.linalg.norm(away, axis=1, keepdims=True)
    offsets = scale * 10.0 ** rng.uniform(-4, -2, size=(sizes[1], 1))
    blocks = [uniform, on_surface + away * offsets]
    if parts == 3:
        blocks.append(points_in_boxes(boxes, light, sizes[2], rng))
    return np.concatenate(blocks)


def in_any_box(points: np.ndarray, boxes: np.ndarray) -> np.ndarray:
    """(P,) bool: the point lies in (or on) at least one of the (B, 2, 3) boxes."""
    inside = np.zeros(len(points), bool)
    for low, high in boxes:
        inside |= np.all((points >= low) & (points <= high), axis=1)
    return inside


def points_in_boxes(boxes: np.ndarray, light: Light, count: int, rng, rounds: int = 20) -> np.ndarray:
    """``count`` points uniform in random ``boxes``; for a spot, points of its cone that fall in a box (drawn
    ``rounds`` times at most, topped up from the boxes), so that the shadow check has points to compare
    where the spot lights a receiver — however little of each box the cone covers."""
    def draw(size):
        box = boxes[rng.integers(0, len(boxes), size)]
        return box[:, 0] + rng.random((size, 3)) * (box[:, 1] - box[:, 0])

    if not light.is_spot:
        return draw(count)
    reach = float(np.linalg.norm(boxes.reshape(-1, 3) - light.position, axis=1).max())
    found, total = [], 0
    for _ in range(rounds):
        candidates = points_in_cone(light, reach, 8 * count, rng)
        inside = in_any_box(candidates, boxes)
        found.append(candidates[inside])
        total += int(inside.sum())
        if total >= count:
            break
    points = np.concatenate(found)[:count]
    return np.concatenate([points, draw(count - len(points))]) if len(points) < count else points


def points_in_cone(light: Light, reach: float, count: int, rng) -> np.ndarray:
    """``count`` points uniform in the spot's cone (its outer angle) up to ``reach`` from the light."""
    cos_outer = np.cos(light.outer_cone)
    cosine = rng.uniform(cos_outer, 1.0, count)  # uniform in solid angle
    sine = np.sqrt(np.clip(1 - cosine ** 2, 0, 1))
    angle = rng.uniform(0, 2 * np.pi, count)
    axis = light.spot_axis
    helper = np.array([1.0, 0, 0]) if abs(axis[0]) < 0.9 else np.array([0, 1.0, 0])
    e1 = np.cross(axis, helper)
    e1 /= np.linalg.norm(e1)
    e2 = np.cross(axis, e1)
    directions = (cosine[:, None] * axis + sine[:, None] * (np.cos(angle)[:, None] * e1 + np.sin(angle)[:, None] * e2))
    distance = reach * rng.random(count) ** (1 / 3)  # uniform in volume
    return light.position + distance[:, None] * directions


def decided_samples(scene: SceneMesh, volume, count: int, rng, boxes=None, rounds: int = 20):
    """Sample points with their ground truth and winding number, decided exactly.

    Pairs of a point and a triangle that floating point cannot decide (a point grazing an edge, lying on a
    plane or a clamp plane) are decided in rational arithmetic (``exact=True`` of the reference counts).
    Only points lying *exactly* on a boundary — where neither the count nor the winding number is
    defined — are replaced by fresh samples.

    Returns the points, their crossings of caster triangles, the count the winding number must have, their
    winding numbers, how many points were replaced, and how many needed a rational decision.
    """
    casters = caster_faces(scene.object_roles, scene.object_ids)

    def decide(points):
        crossed = segment_crossings(points, volume.light.homogeneous, scene.vertices, scene.faces, weights=casters,
                                    exact=True)
        expected = volume_crossings(points, volume, exact=True)
        winding = winding_numbers(points, volume, exact=True)
        parts = (crossed, expected, winding)
        return ([part.values for part in parts], np.any([part.ties for part in parts], axis=0),
                np.any([part.decided for part in parts], axis=0))

    points = sample_points(scene.vertices, scene.faces, volume.light, count, rng, boxes)
    values, ties, decided = decide(points)
    resampled = 0
    for _ in range(rounds):
        if not ties.any():
            break
        redo = np.flatnonzero(ties)
        resampled += len(redo)
        points[redo] = sample_points(scene.vertices, scene.faces, volume.light, len(redo), rng, boxes)
        redone, ties[redo], decided[redo] = decide(points[redo])
        for whole, part in zip(values, redone):
            whole[redo] = part
    if ties.any():
        raise BadInput(f"could not draw {count} sample points off the volume's boundaries")
    return points, *values, resampled, int(decided.sum())


def check_scene_matches(bake, scene: SceneMesh) -> None:
    """The meshes given to verify must be the ones baked: same cleaned triangles, same positions."""
    same = (
        bake.faces.shape == scene.faces.shape
        and np.array_equal(bake.faces, scene.faces)
        and np.array_equal(bake.vertices, scene.vertices)
    )
    if not same:
        raise BadInput("the meshes given do not match the bake's inputs (different triangles after welding)")


def verify_bake(bake, scene: SceneMesh, points: int = 500, seed: int = 0) -> list[dict]:
    """One report per light: open edges (closedness), points checked, shadowed, mismatches of each kind, time.

    A volume that is not closed gets no point checks (its winding number is not an integer): its report has
    ``None`` for them and counts as a failure.
    """
    check_scene_matches(bake, scene)
    rng = np.random.default_rng(seed)
    geometry = object_geometry(scene.vertices, scene.faces, scene.object_ids, scene.object_roles,
                               bake.parameters.get("box_pad", BOX_PAD))
    receiver_boxes = geometry.boxes[geometry.receivers]
    reduced = bool(bake.parameters.get("cull") or bake.parameters.get("clamp"))
    reports = []
    for index, volume in enumerate(bake.volumes):
        started = time.perf_counter()
        open_edges = volume_open_edges(volume)
        report = {"light": index, "open_edges": open_edges, "points": points, "resampled": 0,
                  "decided_exactly": 0, "shadowed": None,
                  "in_receiver_boxes": None, "compared": 0, "count_mismatches": None, "shadow_mismatches": None,
                  "negative": None}
        if not open_edges:  # an open surface has no integral winding number: nothing more to check
            samples, crossed, expected, winding, resampled, decided = decided_samples(scene, volume, points, rng,
                                                                                       receiver_boxes)
            in_boxes = in_any_box(samples, receiver_boxes)
            checked = (in_boxes if reduced else np.ones(len(samples), bool)) & volume.light.in_cone(samples)
            report.update({
                "resampled": resampled,
                "decided_exactly": decided,
                "shadowed": int((winding > 0).sum()),
                "in_receiver_boxes": int(in_boxes.sum()),
                "compared": int(checked.sum()),
                "count_mismatches": int((winding != expected).sum()),
                "shadow_mismatches": int((checked & ((winding > 0) != (crossed > 0))).sum()),
                "negative": int((winding < 0).sum()),
            })
        report["seconds"] = time.perf_counter() - started
        reports.append(report)
    return reports


#: A light's check counts only if at least this fraction of its points had their shadow state compared
#: (a culled and clamped bake is compared inside receiver boxes only): a check that compares nothing fails.
MIN_COMPARED_FRACTION = 0.1


def enough_compared(report: dict) -> bool:
    return report["compared"] >= max(1, int(MIN_COMPARED_FRACTION * report["points"]))


def all_agree(reports: list[dict]) -> bool:
    return bool(reports) and all(
        r["open_edges"] == 0 and r["count_mismatches"] == 0 and r["shadow_mismatches"] == 0 and r["negative"] == 0
        and enough_compared(r) for r in reports
    )
