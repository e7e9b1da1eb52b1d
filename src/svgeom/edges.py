"""The light-independent edge table, built once per scene and reused for every light.

Each triangle ``t = (i0, i1, i2)`` has three half-edges ``(i0,i1), (i1,i2), (i2,i0)``. Undirected edges are
the unique ``(min, max)`` pairs; each half-edge records its edge and the direction it traverses it (+1 for
``min -> max``). Any valence is allowed: 1 (open), 2, or 3+ (non-manifold fins). Per-light work is then one
pass over the half-edges (a ``bincount`` in the reference, an edge-major gather in the kernel).
"""

from dataclasses import dataclass
from functools import cached_property

import numpy as np
import scipy.sparse
import scipy.sparse.csgraph

from . import compiled


def pair_keys(starts: np.ndarray, ends: np.ndarray, width: int) -> np.ndarray:
    """One int64 key per unordered vertex pair, ``min * width + max`` (``width`` above every index): the
    one way edges are hashed (the edge table, its id lookups, the certificate's definition)."""
    starts, ends = np.asarray(starts, np.int64), np.asarray(ends, np.int64)
    return np.minimum(starts, ends) * width + np.maximum(starts, ends)


def triangle_classes(triangles: np.ndarray) -> np.ndarray:
    """(T,) int64: the same id for triangles with the same three vertices, in any order (``np.unique`` of
    the sorted rows): the one way triangles are matched (duplicates at intake, light caps to scene faces)."""
    triangles = np.asarray(triangles, np.int64).reshape(-1, 3)
    if not len(triangles):
        return np.zeros(0, np.int64)
    _, inverse = np.unique(np.sort(triangles, axis=1), axis=0, return_inverse=True)
    return inverse.reshape(-1)


@dataclass(frozen=True)
class EdgeTable:
    edges: np.ndarray  # (E, 2) int64, edges[:, 0] < edges[:, 1]
    halfedge_edge: np.ndarray  # (3F,) int32 (int64 in the reference): edge of half-edge 3t+k
    halfedge_direction: np.ndarray  # (3F,) int8: +1 if triangle t traverses its edge min -> max
    valence: np.ndarray  # (E,) int32 (int64 in the reference): incident triangles per edge
    # The same half-edges grouped by edge, for edge-major passes (the per-light c_e gather):
    edge_offsets: np.ndarray  # (E+1,) int32: edge e's half-edges are edge_faces[edge_offsets[e]:edge_offsets[e+1]]
    edge_faces: np.ndarray  # (3F,) int32: the triangle of each half-edge, grouped by edge
    edge_directions: np.ndarray  # (3F,) int8: its direction, grouped by edge

    @cached_property
    def _packed(self) -> tuple[int, np.ndarray]:
        """(width, keys): ``low * width + high`` per edge, ascending because edges are sorted by (low, high)."""
        width = int(self.edges.max(initial=0)) + 1
        return width, pair_keys(self.edges[:, 0], self.edges[:, 1], width)

    def ids_of(self, pairs: np.ndarray) -> np.ndarray:
        """Edge id of each (unordered) vertex pair by binary search; -1 for a pair that is no edge."""
        width, keys = self._packed
        high = np.maximum(pairs[:, 0], pairs[:, 1])
        if not len(keys):
            return np.full(len(pairs), -1, np.int64)
        wanted = pair_keys(pairs[:, 0], pairs[:, 1], width)
        found = np.minimum(np.searchsorted(keys, wanted), len(keys) - 1)
        return np.where((high < width) & (keys[found] == wanted), found, -1)

    @property
    def triangle_count(self) -> int:
        return len(self.halfedge_edge) // 3

    def incident(self, edge: int):
        """(triangles, directions) of one edge: for inspection and tests, not hot paths."""
        halfedges = np.flatnonzero(self.halfedge_edge == edge)
        return halfedges // 3, self.halfedge_direction[halfedges]

    def valence_histogram(self) -> dict[str, int]:
        return {
            "1": int((self.valence == 1).sum()),
            "2": int((self.valence == 2).sum()),
            ">=3": int((self.valence >= 3).sum()),
        }


def build_edge_table(faces: np.ndarray) -> EdgeTable:
    """The edge table by the compiled counting-sort kernel (``kernels.edge_table_arrays``): linear time;
    small meshes by the reference (``compiled.wanted``)."""
    if not compiled.wanted(len(faces)):
        return build_edge_table_reference(faces)
    from .kernels import edge_table_arrays  # noqa: PLC0415  (numba loads only when a bake needs it)

    faces = np.ascontiguousarray(faces, np.int64)
    vertex_count = int(faces.max()) + 1 if faces.size else 0
    return EdgeTable(*edge_table_arrays(faces, vertex_count))


def build_edge_table_reference(faces: np.ndarray) -> EdgeTable:
    """The definition: unique packed (min, max) pairs by a sort; the kernel must give the same table."""
    starts = faces.reshape(-1)
    ends = np.roll(faces, -1, axis=1).reshape(-1)
    low, high = np.minimum(starts, ends), np.maximum(starts, ends)
    keys = pair_keys(starts, ends, int(faces.max()) + 1)
    unique_keys, inverse = np.unique(keys, return_inverse=True)
    inverse = inverse.reshape(-1)
    first = np.zeros(len(unique_keys), np.int64)
    first[inverse[::-1]] = np.arange(len(keys))[::-1]
    edges = np.stack([low[first], high[first]], axis=1)
    direction = np.where(starts < ends, 1, -1).astype(np.int8)
    valence = np.bincount(inverse, minlength=len(unique_keys))
    grouped = np.argsort(inverse, kind="stable")
    offsets = np.concatenate([[0], np.cumsum(valence)]).astype(np.int64)
    return EdgeTable(edges, inverse.astype(np.int64), direction, valence, offsets,
                     (grouped // 3).astype(np.int32), direction[grouped])


def edge_connected_components(table: EdgeTable) -> np.ndarray:
    """Label per triangle: triangles sharing any edge (fins included) are in one component."""
    triangles = np.arange(len(table.halfedge_edge)) // 3
    n_tri, n_edge = table.triangle_count, len(table.edges)
    incidence = scipy.sparse.coo_matrix(
        (np.ones(len(triangles), np.int8), (triangles, n_tri + table.halfedge_edge)), shape=(n_tri + n_edge,) * 2
    )
    _, labels = scipy.sparse.csgraph.connected_components(incidence, directed=False)
    _, compact = np.unique(labels[:n_tri], return_inverse=True)
    return compact.reshape(-1)
