"""The closedness certificate: a bake's output must be a closed, integer-weighted surface.

On every undirected edge of the emitted triangles, the multiplicities of the triangles traversing it one way
must equal those traversing it the other way. Points at infinity are vertices like any other; for a
directional light they are all the same point, so they are merged before counting. A closed surface is what
makes the stencil count (and the winding number) independent of where counting starts, so a bake that
fails this is an error, never a file.

Two implementations: ``open_edge_count`` is the definition — any triangle list, edges keyed by packed
vertex pairs and summed after a sort — and checks the expanded index buffer a renderer draws;
``compact_open_edges`` is the linear-time check every bake runs, keyed by the prepared scene's topology
(edge ids, vertex ids) and walking the compact volume (sides and cap bitsets) face by face. The tests hold
the two to the same verdict on closed and on deliberately broken volumes.
"""

import numpy as np

from . import compiled
from .edges import pair_keys
from .errors import CertificateError


def open_edge_count(indices: np.ndarray, multiplicity: np.ndarray, vertex_count: int, directional: bool,
                    clamped: np.ndarray | None = None) -> int:
    """Number of edges whose signed multiplicity sum is not zero (0 for a closed surface).

    ``clamped`` (N,) marks vertices whose far copy is finite: for a directional light only the others are
    the one point at infinity.
    """
    ids = indices.astype(np.int64)
    if directional:
        at_infinity = ids >= vertex_count
        if clamped is not None:
            at_infinity &= ~clamped[np.where(at_infinity, ids - vertex_count, 0)]
        ids = np.where(at_infinity, vertex_count, ids)  # every w = 0 vertex is the one point at infinity
    starts = ids.reshape(-1)
    ends = ids[:, [1, 2, 0]].reshape(-1)
    weight = np.repeat(multiplicity, 3) * np.sign(ends - starts)
    keys = pair_keys(starts, ends, 2 * vertex_count + 1)
    unique_keys, inverse = np.unique(keys, return_inverse=True)
    sums = np.bincount(inverse.reshape(-1), weights=weight, minlength=len(unique_keys))
    return int(np.count_nonzero(np.rint(sums)))


def volume_open_edges(volume) -> int:
    indices, multiplicity, _ = volume.with_caps().per_triangle()
    return open_edge_count(indices, multiplicity, len(volume.vertices), volume.directional, volume.clamped_vertices)


def compact_open_edges(volume, table) -> int:
    """Unbalanced topological edges of ``volume`` (``kernels.cap_balance``): near edges by scene edge id —
    each side's id as the silhouette found it (``Volume.side_ids``), checked against the side's two
    vertices, or looked up from them in the table where the volume has none —, extrusion edges by scene
    vertex. Linear time; 0 for a closed volume."""
    ids = np.zeros(0, np.int64) if volume.side_ids is None else volume.side_ids
    return int(compiled.kernels().cap_balance(table.halfedge_edge, table.halfedge_direction, volume.casting,
                                              volume.flipped, volume.side_edges, volume.side_multiplicity, ids,
                                              table.edges, table.vertex_edges, len(volume.vertices),
                                              np.zeros(0, table.balance_dtype)))


def _raise_if_open(volume, bad: int) -> None:
    if bad:
        raise CertificateError(
            f"light {volume.light.shown}: shadow volume is not closed ({bad} edges with unbalanced multiplicity)"
        )


def certify(volume, table) -> None:
    """Raise CertificateError unless the volume (with its caps) is closed: the linear-time check."""
    _raise_if_open(volume, compact_open_edges(volume, table))


def certify_reference(volume, table=None) -> None:
    """The same verdict from the definition, on the expanded triangles (``table`` is not needed)."""
    _raise_if_open(volume, volume_open_edges(volume))
