"""Which scheme each edge-connected component gets.

A component that is a closed, consistently wound 2-manifold (every edge has exactly two triangles traversing
it in opposite directions) can use the classic one-sided scheme: orient it outward by its signed volume, and
let only its light-facing triangles cast. Its silhouette edges then have multiplicity 1 and it has half the
caps of the general scheme. The count a point gets from it is the number of times the segment from the light
to the point *enters* the component, which is > 0 exactly when the segment crosses it at all — provided the
light is outside the component. A point light inside a closed component (winding number ≠ 0) therefore sends
that component back to the general scheme, which is exact for any triangles.
"""

from dataclasses import dataclass
from functools import cached_property

import numpy as np

from . import compiled
from .counters import facing
from .edges import EdgeTable, edge_connected_components
from .intake import group_boxes, group_boxes_reference
from .lights import as_vector

GENERAL, ONE_SIDED = 0, 1
SCHEME_NAMES = {GENERAL: "general", ONE_SIDED: "one-sided"}


@dataclass(frozen=True)
class Components:
    labels: np.ndarray  # (F,) int32 component per triangle
    closed: np.ndarray  # (C,) bool: closed, consistently wound, edge-manifold
    outward: np.ndarray  # (C,) int8: +1 if the stored winding is outward (positive signed volume), else -1
    boxes: np.ndarray  # (C, 2, 3) bounding boxes padded by ``pad``: a light outside one is off that surface
    face_order: np.ndarray  # (F,) triangles grouped by component ...
    face_offsets: np.ndarray  # (C+1,) ... component c's are face_order[face_offsets[c]:face_offsets[c+1]]

    @property
    def count(self) -> int:
        return len(self.closed)

    @cached_property
    def sizes(self) -> np.ndarray:
        """(C,) triangles per component (every light's statistics read them)."""
        return np.diff(self.face_offsets)

    def faces_of(self, component: int) -> np.ndarray:
        return self.face_order[self.face_offsets[component]:self.face_offsets[component + 1]]


def classify_components(vertices: np.ndarray, faces: np.ndarray, table: EdgeTable, pad: float) -> Components:
    """Components, their closedness and orientation, and padded boxes, by the compiled kernels (by the
    reference for small meshes: ``compiled.wanted``)."""
    if not compiled.wanted(len(faces)):
        return classify_components_reference(vertices, faces, table, pad)
    kernels = compiled.kernels()
    labels = kernels.triangle_components(table.halfedge_edge, len(table.edges))
    count = int(labels.max()) + 1
    has_bad_edge, signed_volume = kernels.component_closure(vertices, faces, table.halfedge_edge,
                                                            table.halfedge_direction, table.valence, labels, count)
    order, offsets = kernels.counting_order(labels, count)
    return _components(labels, has_bad_edge, signed_volume, group_boxes(vertices, faces, labels, count), pad,
                       order, offsets)


def classify_components_reference(vertices: np.ndarray, faces: np.ndarray, table: EdgeTable,
                                  pad: float) -> Components:
    """The definition in plain numpy and scipy, which ``classify_components`` must reproduce."""
    labels = edge_connected_components(table)
    count = int(labels.max()) + 1
    direction_sum = np.bincount(table.halfedge_edge, weights=table.halfedge_direction, minlength=len(table.edges))
    bad_edge = (table.valence != 2) | (direction_sum != 0)
    edge_component = np.empty(len(table.edges), np.int64)
    edge_component[table.halfedge_edge] = np.repeat(labels, 3)
    has_bad_edge = np.bincount(edge_component, weights=bad_edge, minlength=count) > 0
    a, b, c = (vertices[faces[:, k]] for k in range(3))
    signed_volume = np.bincount(labels, weights=np.einsum("ij,ij->i", a, np.cross(b, c)), minlength=count) / 6.0
    order = np.argsort(labels, kind="stable")
    offsets = np.concatenate([[0], np.cumsum(np.bincount(labels, minlength=count))])
    return _components(labels, has_bad_edge, signed_volume, group_boxes_reference(vertices, faces, labels, count),
                       pad, order, offsets)


def _components(labels, has_bad_edge, signed_volume, boxes, pad, order, offsets) -> Components:
    closed = ~has_bad_edge & (signed_volume != 0)
    return Components(labels, closed, np.where(signed_volume >= 0, 1, -1).astype(np.int8),
                      boxes + np.array([-pad, pad])[None, :, None], order, offsets)


def triangle_solid_angles(directions_a, directions_b, directions_c) -> np.ndarray:
    """Signed solid angle of triangles given the vectors from the viewpoint to their corners.

    Van Oosterom & Strackee (1983). Vectors need not be unit length, and a corner at infinity is just its
    direction, which is why the same formula measures volumes that reach to infinity.
    """
    la, lb, lc = (np.linalg.norm(v, axis=-1) for v in (directions_a, directions_b, directions_c))
    numerator = np.einsum("...i,...i->...", directions_a, np.cross(directions_b, directions_c))
    denominator = (
        la * lb * lc
        + np.einsum("...i,...i->...", directions_a, directions_b) * lc
        + np.einsum("...i,...i->...", directions_a, directions_c) * lb
        + np.einsum("...i,...i->...", directions_b, directions_c) * la
    )
    # A flat triangle (numerator exactly 0) has no area; arctan2 would give it ±2π when seen edge-on.
    return np.where(numerator == 0, 0.0, 2.0 * np.arctan2(numerator, denominator))


#: A point light within this cosine of a triangle's plane (ten thousand times the edge-on threshold the
#: facing test uses) is taken to be possibly on the surface: its component gets the general scheme.
ON_SURFACE_COSINE = 1e-8


def schemes_for_light(vertices: np.ndarray, faces: np.ndarray, components: Components, light,
                      force_general: bool) -> np.ndarray:
    """Scheme per component for one light (GENERAL or ONE_SIDED).

    One-sided is kept only where the light is *provably* outside the closed component: outside its padded
    box (then no triangle of it can be near the light), or, inside the box, with a winding number of 0 and
    no triangle of the component within ``ON_SURFACE_COSINE`` of edge-on — the same cosine the facing test
    decides casting by, so the two can never disagree about a light on the surface. Only components whose
    box contains the light are looked at triangle by triangle.
    """
    schemes = np.where(components.closed & (not force_general), ONE_SIDED, GENERAL).astype(np.int8)
    light = as_vector(light)
    if light[3] == 0.0 or not (schemes == ONE_SIDED).any():
        return schemes  # a directional light is never inside a finite component
    boxes = components.boxes
    inside = np.all((boxes[:, 0] <= light[:3]) & (light[:3] <= boxes[:, 1]), axis=1) & (schemes == ONE_SIDED)
    for component in np.flatnonzero(inside):
        own = faces[components.faces_of(component)]
        corners = [vertices[own[:, k]] - light[:3] for k in range(3)]
        winding = triangle_solid_angles(*corners).sum() * components.outward[component] / (4 * np.pi)
        # Inside (winding 1) or on the surface (a fraction: 1/2 on a face, dihedral/2π on an edge, the solid
        # angle at a vertex): the one-sided count would miss shadows, so only a clear 0 stays one-sided.
        if abs(winding) > 1e-6 or (np.abs(facing(vertices, own, light)) <= ON_SURFACE_COSINE).any():
            schemes[component] = GENERAL
    return schemes


def component_modes(components: Components, schemes: np.ndarray) -> np.ndarray:
    """(C,) int8 for the per-light kernel: 0 for the general scheme, the outward sign for one-sided."""
    return np.where(schemes == ONE_SIDED, components.outward, 0).astype(np.int8)
