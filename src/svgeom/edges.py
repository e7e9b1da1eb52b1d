"""The light-independent edge table, built once per scene and reused for every light.

Each triangle ``t = (i0, i1, i2)`` has three half-edges ``(i0,i1), (i1,i2), (i2,i0)``. Undirected edges are
the unique ``(min, max)`` pairs; each half-edge records its edge and the direction it traverses it (+1 for
``min -> max``). Any valence is allowed: 1 (open), 2, or 3+ (non-manifold fins). Per-light work is then one
pass over the half-edges (a ``bincount`` in the reference, an edge-major gather in the kernel).

The gather reads each edge's first two triangles from one (E, 2) row, the direction in the sign
(``edge_triangles``), and only the fins' further triangles from a list of their own: no loop over a
variable number of half-edges per edge. On icosphere(8)'s 2 M edges that took c_e from 6.06 to 2.60 ms
a light against a CSR of each edge's triangles and directions (one process, taking turns, the same
weights). The rows take 3 bytes a triangle less than that CSR on a closed mesh (1.5 edges a triangle) and
9 more on a soup (3 open edges a triangle).
"""

from dataclasses import dataclass
from functools import cached_property

import numpy as np

from . import compiled


def pair_keys(starts: np.ndarray, ends: np.ndarray, width: int) -> np.ndarray:
    """One int64 key per unordered vertex pair, ``min * width + max`` (``width`` above every index): the
    one way edges are hashed (the edge table, its id lookups, the certificate's definition)."""
    starts, ends = np.asarray(starts), np.asarray(ends)
    keys = np.minimum(starts, ends).astype(np.int64)  # in place from here: an edge table's keys are large
    keys *= width
    keys += np.maximum(starts, ends)
    return keys


def triangle_classes(triangles: np.ndarray) -> np.ndarray:
    """(T,) int64: the same id for triangles with the same three vertices, in any order (``np.unique`` of
    the sorted rows): the one way triangles are matched (duplicates at intake, light caps to scene faces)."""
    triangles = np.asarray(triangles, np.int64).reshape(-1, 3)
    if not len(triangles):
        return np.zeros(0, np.int64)
    _, inverse = np.unique(np.sort(triangles, axis=1), axis=0, return_inverse=True)
    return inverse.reshape(-1)


#: ``EdgeTable.edge_triangles``' second entry for an edge that only one half-edge uses.
NO_TRIANGLE = np.iinfo(np.int32).min


def signed_triangles(halfedges: np.ndarray, directions: np.ndarray) -> np.ndarray:
    """int32 triangle of each half-edge, as t where it runs its edge min -> max and ~t (-t - 1) the other way:
    ``EdgeTable``'s one encoding of an edge's triangles with their directions."""
    triangles = np.asarray(halfedges, np.int64) // 3
    return np.where(np.asarray(directions) > 0, triangles, ~triangles).astype(np.int32)


@dataclass(frozen=True)
class EdgeTable:
    edges: np.ndarray  # (E, 2) int32 (int64 in the reference), edges[:, 0] < edges[:, 1]
    halfedge_edge: np.ndarray  # (3F,) int32 (int64 in the reference): edge of half-edge 3t+k
    halfedge_direction: np.ndarray  # (3F,) int8: +1 if triangle t traverses its edge min -> max
    # The same half-edges grouped by edge (in half-edge order), for edge-major passes (the per-light c_e gather):
    edge_offsets: np.ndarray  # (E+1,) int32: edge e has edge_offsets[e + 1] - edge_offsets[e] half-edges
    edge_triangles: np.ndarray  # (E, 2) int32: its first two as ``signed_triangles``; NO_TRIANGLE if only one
    fin_edges: np.ndarray  # (X,) int32: the edge of each third or later half-edge of a fin, in edge order
    fin_triangles: np.ndarray  # (X,) int32: that half-edge as a signed triangle
    # And the edges grouped by their lower vertex (they are sorted by it):
    vertex_edges: np.ndarray  # (V+1,) int32: the edges whose lower vertex is v are vertex_edges[v]:vertex_edges[v+1]

    @property
    def valence(self) -> np.ndarray:
        """(E,) incident triangles per edge: the lengths of the edge-major lists (not stored twice)."""
        return np.diff(self.edge_offsets)

    @cached_property
    def balance_dtype(self) -> np.dtype:
        """The smallest signed integer type that holds twice the largest valence. No c_e exceeds an edge's
        valence, nor does the certificate's balance of an edge (its caps' half-edges less its sides, each
        at most the valence, or the side is counted unbalanced outright): so the per-light edge arrays can
        be int8 — a quarter of int32's bytes (icosphere(8): 2 MB, which stays in cache, instead of 8)."""
        most = 2 * int(self.valence.max()) if len(self.edge_offsets) > 1 else 0
        return np.dtype(np.int8 if most <= 127 else np.int16 if most <= 32767 else np.int32)

    def ids_of(self, pairs: np.ndarray) -> np.ndarray:
        """Edge id of each (unordered) vertex pair, -1 for a pair that is no edge, looked up among the edges
        of the pair's lower vertex (``vertex_edges``), sorted by upper vertex: compiled (``kernels.edge_ids``)
        for many pairs, else ``ids_of_reference``."""
        pairs = np.asarray(pairs, np.int64).reshape(-1, 2)
        if not compiled.wanted(self.triangle_count):
            return self.ids_of_reference(pairs)
        return compiled.kernels().edge_ids(self.edges, self.vertex_edges, pairs)

    def ids_of_reference(self, pairs: np.ndarray) -> np.ndarray:
        """The definition of ``kernels.edge_ids``: a binary search, all pairs at once, in each row."""
        pairs = np.asarray(pairs, np.int64).reshape(-1, 2)
        low, high = pairs.min(axis=1), pairs.max(axis=1)
        begin, end = np.zeros(len(pairs), np.int64), np.zeros(len(pairs), np.int64)
        known = (low >= 0) & (low < len(self.vertex_edges) - 1)
        begin[known], end[known] = self.vertex_edges[low[known]], self.vertex_edges[low[known] + 1]
        stop, uppers = end.copy(), self.edges[:, 1]
        while (searching := begin < end).any():  # narrow to the first edge whose upper vertex is >= high
            middle = (begin + end) // 2
            below = np.zeros(len(pairs), bool)
            below[searching] = uppers[middle[searching]] < high[searching]
            begin = np.where(searching & below, middle + 1, begin)
            end = np.where(searching & ~below, middle, end)
        hit = begin < stop
        hit[hit] = uppers[begin[hit]] == high[hit]
        return np.where(hit, begin, -1)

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
    faces = np.ascontiguousarray(faces, np.int64)
    vertex_count = int(faces.max()) + 1 if faces.size else 0
    return EdgeTable(*compiled.kernels().edge_table_arrays(faces, vertex_count))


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
    edge_of, signed = inverse[grouped], signed_triangles(grouped, direction[grouped])
    rank = np.arange(len(grouped)) - offsets[edge_of]  # each half-edge's place among its edge's
    first_two = rank < 2
    edge_triangles = np.full((len(unique_keys), 2), NO_TRIANGLE, np.int32)
    edge_triangles[edge_of[first_two], rank[first_two]] = signed[first_two]
    vertex_edges = np.searchsorted(edges[:, 0], np.arange(int(faces.max(initial=-1)) + 2)).astype(np.int32)
    return EdgeTable(edges, inverse.astype(np.int64), direction, offsets, edge_triangles,
                     edge_of[~first_two].astype(np.int32), signed[~first_two], vertex_edges)


def edge_connected_components(table: EdgeTable) -> np.ndarray:
    """Label per triangle: triangles sharing any edge (fins included) are in one component."""
    import scipy.sparse.csgraph  # noqa: PLC0415  (scipy costs ~0.2 s to import; only the reference needs it)

    triangles = np.arange(len(table.halfedge_edge)) // 3
    n_tri, n_edge = table.triangle_count, len(table.edges)
    incidence = scipy.sparse.coo_matrix(
        (np.ones(len(triangles), np.int8), (triangles, n_tri + table.halfedge_edge)), shape=(n_tri + n_edge,) * 2
    )
    _, labels = scipy.sparse.csgraph.connected_components(incidence, directed=False)
    _, compact = np.unique(labels[:n_tri], return_inverse=True)
    return compact.reshape(-1)
