"""Checking a bake against ground truth at sample points: the invariant, exactly, per light.

For each light: winding(p) (software counter over the baked triangles) must equal the number of casting
triangles the segment p → light crosses, and winding(p) > 0 must hold exactly where the segment crosses any
scene triangle. Points are drawn half uniformly in the scene's enlarged box and half just behind scene
triangles as seen from the light, so that many of them are shadowed.
"""

import time

import numpy as np

from .certificate import open_edge_count
from .errors import BadInput
from .intake import SceneMesh
from .lights import extrude
from .reference import segment_crossings, winding_numbers


def sample_points(vertices, faces, light, count: int, rng, behind_fraction: float = 0.5) -> np.ndarray:
    """``count`` points: uniform in the box enlarged by 30 % of its diagonal, and just behind triangles."""
    low, high = vertices.min(axis=0), vertices.max(axis=0)
    diagonal = float(np.linalg.norm(high - low)) or 1.0
    behind = int(round(count * behind_fraction))
    uniform = rng.uniform(low - 0.3 * diagonal, high + 0.3 * diagonal, size=(count - behind, 3))
    chosen = faces[rng.integers(0, len(faces), behind)]
    weights = rng.dirichlet(np.ones(3), behind)
    on_surface = np.einsum("pk,pki->pi", weights, vertices[chosen])
    away = extrude(on_surface, light)
    away /= np.linalg.norm(away, axis=1, keepdims=True)
    offsets = diagonal * 10.0 ** rng.uniform(-4, -2, size=(behind, 1))
    return np.concatenate([uniform, on_surface + away * offsets])


def unambiguous_samples(scene: SceneMesh, volume, count: int, rng, rounds: int = 20):
    """Sample points whose ground truth floating point decides: points grazing a triangle's edge or lying on
    its plane (see ``segment_crossings``) are replaced by fresh samples.

    Returns the points, their crossing counts (column 0: all scene triangles, column 1: the volume's casting
    triangles, i.e. what the winding number must be), and how many points were replaced.
    """
    weights = np.stack([np.ones(len(scene.faces)), volume.casting], axis=1)

    def crossings(points):
        return segment_crossings(points, volume.light, scene.vertices, scene.faces, weights=weights,
                                 return_ambiguous=True)

    points = sample_points(scene.vertices, scene.faces, volume.light, count, rng)
    crossed, ambiguous = crossings(points)
    resampled = 0
    for _ in range(rounds):
        if not ambiguous.any():
            break
        redo = np.flatnonzero(ambiguous)
        resampled += len(redo)
        points[redo] = sample_points(scene.vertices, scene.faces, volume.light, len(redo), rng)
        crossed[redo], ambiguous[redo] = crossings(points[redo])
    if ambiguous.any():
        raise BadInput(f"could not draw {count} sample points away from triangle edges")
    return points, crossed, resampled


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
    reports = []
    for index, volume in enumerate(bake.volumes):
        started = time.perf_counter()
        indices, multiplicity, _ = volume.with_caps().per_triangle()
        open_edges = open_edge_count(indices, multiplicity, len(volume.vertices), volume.directional)
        report = {"light": index, "open_edges": open_edges, "points": points, "resampled": 0, "shadowed": None,
                  "count_mismatches": None, "shadow_mismatches": None, "negative": None}
        if not open_edges:  # an open surface has no integral winding number: nothing more to check
            samples, crossed, resampled = unambiguous_samples(scene, volume, points, rng)
            winding = winding_numbers(samples, volume)
            expected, crossed_any = crossed[:, 1], crossed[:, 0] > 0
            report.update({
                "resampled": resampled,
                "shadowed": int((winding > 0).sum()),
                "count_mismatches": int((winding != expected).sum()),
                "shadow_mismatches": int(((winding > 0) != crossed_any).sum()),
                "negative": int((winding < 0).sum()),
            })
        report["seconds"] = time.perf_counter() - started
        reports.append(report)
    return reports


def all_agree(reports: list[dict]) -> bool:
    return all(
        r["open_edges"] == 0 and r["count_mismatches"] == 0 and r["shadow_mismatches"] == 0 and r["negative"] == 0
        for r in reports
    )
