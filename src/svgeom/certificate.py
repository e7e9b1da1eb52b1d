"""The closedness certificate: a bake's output must be a closed, integer-weighted surface.

On every undirected edge of the emitted triangles, the multiplicities of the triangles traversing it one way
must equal those traversing it the other way. Points at infinity are vertices like any other; for a
directional light they are all the same point, so they are merged before counting. A closed surface is what
makes the stencil count (and the winding number) independent of where counting starts, so a bake that
fails this is an error, never a file.
"""

import numpy as np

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
    keys = np.minimum(starts, ends) * (2 * vertex_count + 1) + np.maximum(starts, ends)
    unique_keys, inverse = np.unique(keys, return_inverse=True)
    sums = np.bincount(inverse.reshape(-1), weights=weight, minlength=len(unique_keys))
    return int(np.count_nonzero(np.rint(sums)))


def volume_open_edges(volume) -> int:
    indices, multiplicity, _ = volume.with_caps().per_triangle()
    return open_edge_count(indices, multiplicity, len(volume.vertices), volume.directional, volume.clamped_vertices)


def certify(volume) -> None:
    """Raise CertificateError unless the volume (with its caps) is closed."""
    bad = volume_open_edges(volume)
    if bad:
        raise CertificateError(
            f"light {volume.light.tolist()}: shadow volume is not closed ({bad} edges with unbalanced multiplicity)"
        )
