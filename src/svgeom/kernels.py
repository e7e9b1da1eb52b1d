"""Compiled kernels for the hot paths, each the fast twin of a plain-numpy reference it must agree with.

| kernel | reference (the definition) |
|---|---|
| ``cast_weights`` | ``counters.facing`` + ``facing_signs`` + ``bake.casting_weights`` |
| ``edge_counters`` | ``counters.edge_counters`` (one ``bincount`` over half-edges) |
| ``cap_balance`` | ``certificate.open_edge_count`` on the expanded triangles |
| ``edge_table_arrays`` | ``edges.build_edge_table_reference`` (``np.unique`` over packed pairs) |
| ``grid_weld_labels``, ``first_use_numbering`` | ``intake.weld_reference`` (k-d tree pairs, connected components, ``np.unique``) |

numba compiles them on first use and caches the machine code beside this file (``cache=True``), so only the
first run on a machine pays the compile (``bench/perlight.py`` reports that cold start apart). The tests
compare every kernel with its reference on every shipped mesh and on hypothesis soups.

The arithmetic of ``cast_weights`` is written in the same order as the reference's numpy expressions, so
both give the same facing value bit for bit and never disagree about which triangles are edge-on.
"""

import numba
import numpy as np

from .counters import EDGE_ON_COSINE

_jit = numba.njit(cache=True, nogil=True)
_parallel = numba.njit(cache=True, nogil=True, parallel=True)


@_parallel
def cast_weights(vertices, faces, normals, normal_lengths, light, face_objects, object_casts, face_components,
                 component_modes):
    """(F,) int8: each triangle's orientation toward the light (±1) where it casts, 0 where it does not.

    ``component_modes`` (C,) int8 is 0 for a component baked with the general scheme (every triangle casts,
    reversed where it faces away) and its outward sign (±1) for a one-sided one (only the triangles whose
    outward side faces the light cast). ``object_casts`` (O,) says which objects cast at all.
    """
    count = faces.shape[0]
    weights = np.zeros(count, np.int8)
    lx, ly, lz, lw = light[0], light[1], light[2], light[3]
    for t in numba.prange(count):
        if not object_casts[face_objects[t]]:
            continue
        a = faces[t, 0]
        tx = lx - vertices[a, 0] * lw
        ty = ly - vertices[a, 1] * lw
        tz = lz - vertices[a, 2] * lw
        scale = normal_lengths[t] * np.sqrt(tx * tx + ty * ty + tz * tz)
        if not scale > 0:
            continue
        value = (normals[t, 0] * tx + normals[t, 1] * ty + normals[t, 2] * tz) / scale
        if abs(value) <= EDGE_ON_COSINE:
            continue  # edge-on: casts nothing
        sign = 1 if value > 0 else -1
        mode = component_modes[face_components[t]]
        if mode != 0 and sign != mode:
            continue  # the unlit half of a one-sided component
        weights[t] = sign
    return weights


@_parallel
def edge_counters(edge_offsets, edge_faces, edge_directions, weights):
    """(E,) int32 c_e, edge by edge: the sum over the edge's half-edges (``edge_offsets`` CSR into
    ``edge_faces``/``edge_directions``) of direction × the triangle's weight."""
    edges = edge_offsets.shape[0] - 1
    counters = np.zeros(edges, np.int32)
    for e in numba.prange(edges):
        total = 0
        for k in range(edge_offsets[e], edge_offsets[e + 1]):
            total += edge_directions[k] * weights[edge_faces[k]]
        counters[e] = total
    return counters


@_jit
def cap_balance(halfedge_edge, halfedge_direction, cap_orientation, side_ids, side_signed, side_a, side_b,
                side_multiplicity, edge_count, vertex_count):
    """Number of unbalanced edges of a volume in compact form (0 for a closed one).

    Walks the *emitted* geometry triangle by triangle — the caps (``cap_orientation`` ±1 where a triangle is
    emitted, wound toward the light) and the side quads — and sums each topological edge's signed
    multiplicity: near edges are scene edges (by id), extrusion edges are keyed by their scene vertex. It is
    a face-major scatter, a different traversal of different arrays from the edge-major gather that made
    c_e, so a fault in one is not repeated in the other. Far edges need no second sum: each dark cap is its
    light cap reversed and each quad's far edge its near edge shifted, so their balance is the near one
    negated (and for a directional light's unclamped sides they collapse to the one point at infinity).
    ``side_ids`` is -1 for a side whose endpoints are no scene edge: always unbalanced.
    """
    near = np.zeros(edge_count, np.int32)
    for t in range(cap_orientation.shape[0]):
        o = cap_orientation[t]
        if o != 0:
            for k in range(3):
                h = 3 * t + k
                near[halfedge_edge[h]] += o * halfedge_direction[h]
    unbalanced = 0
    for s in range(side_ids.shape[0]):
        if side_ids[s] < 0:
            unbalanced += 1
        else:
            near[side_ids[s]] -= side_signed[s]
    extrusion = np.zeros(vertex_count, np.int32)
    for s in range(side_a.shape[0]):
        extrusion[side_a[s]] += side_multiplicity[s]
        extrusion[side_b[s]] -= side_multiplicity[s]
    for e in range(edge_count):
        if near[e] != 0:
            unbalanced += 1
    for v in range(vertex_count):
        if extrusion[v] != 0:
            unbalanced += 1
    return unbalanced


@_jit
def edge_table_arrays(faces, vertex_count):
    """The edge table without a sort of pairs: half-edges bucketed by their lower vertex (a counting sort),
    partners found with a scratch array per bucket, each bucket's edges ordered by their upper vertex — the
    same order as the reference's ``np.unique`` of packed keys, so edge ids are identical.

    Returns (edges (E, 2), halfedge_edge (3F,), halfedge_direction (3F,), valence (E,),
    edge_offsets (E+1,), edge_faces (3F,), edge_directions (3F,)): the last three list each edge's
    half-edges (triangle, direction) contiguously for edge-major passes. Fresh memory is what costs here,
    so intermediates are int32 and ``edges`` is a view of an over-allocated buffer whose unused tail is
    never touched.
    """
    halfedges = faces.shape[0] * 3
    bucket = np.zeros(vertex_count + 1, np.int64)
    direction = np.empty(halfedges, np.int8)
    for t in range(faces.shape[0]):
        for k in range(3):
            s, e = faces[t, k], faces[t, (k + 1) % 3]
            direction[3 * t + k] = 1 if s < e else -1
            bucket[min(s, e) + 1] += 1
    for v in range(vertex_count):
        bucket[v + 1] += bucket[v]
    fill = bucket[:-1].copy()
    by_low = np.empty(halfedges, np.int32)
    for h in range(halfedges):
        t, k = h // 3, h % 3
        low = min(faces[t, k], faces[t, (k + 1) % 3])
        by_low[fill[low]] = h
        fill[low] += 1
    halfedge_edge = np.empty(halfedges, np.int32)
    pairs = np.empty((halfedges, 2), np.int64)
    local = np.full(vertex_count, -1, np.int32)
    partners = np.empty(64, np.int64)
    edges = 0
    for v in range(vertex_count):
        begin, end = bucket[v], bucket[v + 1]
        distinct = 0
        for i in range(begin, end):
            h = by_low[i]
            t, k = h // 3, h % 3
            u = max(faces[t, k], faces[t, (k + 1) % 3])
            if local[u] < 0:
                local[u] = 0
                if distinct == partners.shape[0]:
                    grown = np.empty(2 * distinct, np.int64)
                    grown[:distinct] = partners
                    partners = grown
                partners[distinct] = u
                distinct += 1
        for j in range(1, distinct):  # insertion sort: a vertex has a handful of partners
            u = partners[j]
            i = j - 1
            while i >= 0 and partners[i] > u:
                partners[i + 1] = partners[i]
                i -= 1
            partners[i + 1] = u
        for j in range(distinct):
            local[partners[j]] = edges + j
            pairs[edges + j, 0] = v
            pairs[edges + j, 1] = partners[j]
        for i in range(begin, end):
            h = by_low[i]
            t, k = h // 3, h % 3
            halfedge_edge[h] = local[max(faces[t, k], faces[t, (k + 1) % 3])]
        for j in range(distinct):
            local[partners[j]] = -1
        edges += distinct
    edge_offsets = np.zeros(edges + 1, np.int64)
    for h in range(halfedges):
        edge_offsets[halfedge_edge[h] + 1] += 1
    valence = np.empty(edges, np.int64)
    for e in range(edges):
        valence[e] = edge_offsets[e + 1]
        edge_offsets[e + 1] += edge_offsets[e]
    fill = edge_offsets[:-1].copy()
    edge_faces = np.empty(halfedges, np.int32)
    edge_directions = np.empty(halfedges, np.int8)
    for h in range(halfedges):
        e = halfedge_edge[h]
        edge_faces[fill[e]] = h // 3
        edge_directions[fill[e]] = direction[h]
        fill[e] += 1
    return pairs[:edges], halfedge_edge, direction, valence, edge_offsets, edge_faces, edge_directions


@_jit
def _find(parent, i):
    root = i
    while parent[root] != root:
        root = parent[root]
    while parent[i] != root:  # path compression
        parent[i], i = root, parent[i]
    return root


@_jit
def _mix(a, b, c):
    """A 64-bit hash of three integers (splitmix64's finaliser over a combination)."""
    key = np.uint64(a) * np.uint64(0x9E3779B97F4A7C15)
    key = (key ^ np.uint64(b)) * np.uint64(0xBF58476D1CE4E5B9)
    key = (key ^ np.uint64(c)) * np.uint64(0x94D049BB133111EB)
    return key ^ (key >> np.uint64(31))


@_jit
def _table_size(count):
    size = 16
    while size < 2 * count:
        size *= 2
    return size


@_jit
def _exact_representatives(bits):
    """(P,) the lowest index of a point at exactly the same position, by hashing the coordinates' bits."""
    count = bits.shape[0]
    size = _table_size(count)
    mask = np.uint64(size - 1)
    slots = np.full(size, -1, np.int32)
    representative = np.empty(count, np.int32)
    for i in range(count):
        slot = _mix(bits[i, 0], bits[i, 1], bits[i, 2]) & mask
        while True:
            j = slots[slot]
            if j < 0:
                slots[slot] = i
                representative[i] = i
                break
            if bits[j, 0] == bits[i, 0] and bits[j, 1] == bits[i, 1] and bits[j, 2] == bits[i, 2]:
                representative[i] = j
                break
            slot = (slot + np.uint64(1)) & mask
    return representative


@_jit
def grid_weld_labels(points, bits, tolerance):
    """(P,) cluster label per point: points closer than ``tolerance`` (distance <= tolerance, as the
    reference's k-d tree ``query_pairs``) are merged transitively; ``tolerance`` 0 merges exact duplicates.

    ``bits`` is ``(points + 0.0).view(int64)`` (so -0.0 and 0.0 are one position). Exact duplicates are
    merged first by hashing those bits; the distinct positions are then hashed to cubic cells of side
    ``tolerance``, and each is compared with the points of its own cell and of the 13 cells on one side of
    it (the other 13 find it in their turn), merged by union-find. Labels are consistent cluster ids.
    """
    count = points.shape[0]
    representative = _exact_representatives(bits)
    parent = np.arange(count).astype(np.int32)
    if tolerance > 0 and count > 1:
        origin = np.empty(3)
        for k in range(3):
            origin[k] = points[:, k].min()
        cells = np.empty((count, 3), np.int64)
        distinct = 0
        for i in range(count):
            if representative[i] == i:
                distinct += 1
                for k in range(3):
                    cells[i, k] = np.int64(np.floor((points[i, k] - origin[k]) / tolerance))
        size = _table_size(distinct)
        mask = np.uint64(size - 1)
        heads = np.full(size, -1, np.int32)  # open addressing: slot -> first point of a cell
        chain = np.full(count, -1, np.int32)  # next point of the same cell
        for i in range(count):
            if representative[i] != i:
                continue
            slot = _mix(cells[i, 0], cells[i, 1], cells[i, 2]) & mask
            while True:
                head = heads[slot]
                if head < 0:
                    heads[slot] = i
                    break
                if cells[head, 0] == cells[i, 0] and cells[head, 1] == cells[i, 1] and cells[head, 2] == cells[i, 2]:
                    chain[i] = chain[head]
                    chain[head] = i
                    break
                slot = (slot + np.uint64(1)) & mask
        limit = tolerance * tolerance
        for i in range(count):
            if representative[i] != i:
                continue
            for offset in range(14):  # own cell (offset 0), then the 13 with (dx, dy, dz) > 0 lexicographically
                dx, dy, dz = _HALF_NEIGHBOURS[offset, 0], _HALF_NEIGHBOURS[offset, 1], _HALF_NEIGHBOURS[offset, 2]
                cx, cy, cz = cells[i, 0] + dx, cells[i, 1] + dy, cells[i, 2] + dz
                slot = _mix(cx, cy, cz) & mask
                while True:
                    j = heads[slot]
                    if j < 0:
                        break
                    if cells[j, 0] == cx and cells[j, 1] == cy and cells[j, 2] == cz:
                        while j >= 0:
                            if (offset > 0 or j < i) and _within(points, i, j, limit):
                                ri, rj = _find(parent, i), _find(parent, j)
                                if ri != rj:
                                    parent[max(ri, rj)] = min(ri, rj)
                            j = chain[j]
                        break
                    slot = (slot + np.uint64(1)) & mask
    labels = np.empty(count, np.int32)
    for i in range(count):
        labels[i] = _find(parent, representative[i])
    return labels


@_jit
def first_use_numbering(labels, label_count):
    """(new id per point, the point each new id is first seen at): clusters numbered in order of first
    appearance, as the reference weld numbers them (``np.unique`` with ``return_index``, ranked)."""
    new_id = np.full(label_count, -1, np.int64)
    numbering = np.empty(labels.shape[0], np.int64)
    first = np.empty(labels.shape[0], np.int64)
    clusters = 0
    for i in range(labels.shape[0]):
        label = labels[i]
        if new_id[label] < 0:
            new_id[label] = clusters
            first[clusters] = i
            clusters += 1
        numbering[i] = new_id[label]
    return numbering, first[:clusters]


_HALF_NEIGHBOURS = np.array([(0, 0, 0)] + [(dx, dy, dz) for dx in (-1, 0, 1) for dy in (-1, 0, 1)
                                             for dz in (-1, 0, 1) if (dx, dy, dz) > (0, 0, 0)], np.int64)


@_jit
def _within(points, i, j, limit):
    dx = points[i, 0] - points[j, 0]
    dy = points[i, 1] - points[j, 1]
    dz = points[i, 2] - points[j, 2]
    return dx * dx + dy * dy + dz * dz <= limit
