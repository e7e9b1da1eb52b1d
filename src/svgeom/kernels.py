"""Compiled kernels for the hot paths, each the fast twin of a plain-numpy reference it must agree with.

| kernel | reference (the definition) |
|---|---|
| ``cast_weights`` | ``counters.facing`` + ``facing_signs`` + ``bake.casting_weights`` |
| ``edge_counters`` | ``counters.edge_counters`` (one ``bincount`` over half-edges) |
| ``silhouette_sides`` | ``volumes.silhouette_reference`` |
| ``cap_balance`` | ``certificate.open_edge_count`` on the expanded triangles |
| ``edge_table_arrays`` | ``edges.build_edge_table_reference`` (``np.unique`` over packed pairs) |
| ``edge_ids`` | ``edges.EdgeTable.ids_of_reference`` |
| ``triangle_planes`` | ``prepared.triangle_planes_reference`` (``np.cross``) |
| ``duplicate_triangle_count`` | ``intake.count_duplicate_triangles_reference`` |
| ``triangle_components`` | ``edges.edge_connected_components`` (scipy connected components) |
| ``group_boxes`` | ``intake.group_boxes_reference`` (``np.minimum.at`` / ``np.maximum.at``) |
| ``grid_weld_labels``, ``first_use_numbering`` | ``intake.weld_reference`` (k-d tree pairs, components) |
| ``component_closure``, ``counting_order``, ``doubled_areas`` | the numpy paths of ``components`` |
| ``objects_casting`` | ``cull.objects_casting_reference`` |
| ``clamp_choice`` | ``cull.clamp_planes(reference=True)`` |
| ``caster_wedges`` (with ``wedge_frames``, ``wedge_planes``) | ``cull.caster_wedges(reference=True)`` |
| ``reach_extents`` | ``cull.reach_and_extents(reference=True)`` (``farthest_extents``' numpy path) |
| ``tree_reach``, ``pairs_of`` | the numpy path of ``cull.rough_reach``, ``np.argwhere`` |
| ``occlusion_testable``, ``crossings_by_object`` | ``cull.occlusion_cull(reference=True)`` |
| ``decided_by_caps``, ``occlusion_verdicts`` | the same: its loop of exact tests |
| ``truncated_surface``, ``run_boxes`` | ``cull.truncated_surface(reference=True)``, ``cull.run_boxes_reference`` |

numba compiles them on first use and caches the machine code beside this file (``cache=True``), so only the
first run on a machine pays the compile (``bench/perlight.py`` reports that cold start apart). The tests
compare every kernel with its reference on every shipped mesh and on hypothesis soups.

``cast_weights`` decides most triangles from their planes, where the bound of ``counters.facing_certainty``
says that no rounding can change the sign or make them edge-on; the rest by squares where their cosine is
clearly off the edge-on threshold, and within a millionth of it by the cosine computed in the same order as
the reference's numpy expressions, bit for bit: the two never disagree about which triangles are edge-on.
"""

import sys
import types

import numba
import numpy as np

from .counters import EDGE_ON_COSINE
from .edges import NO_TRIANGLE


def _load_numba_without_blas_probe() -> None:
    """Load numba's array typing now, telling its BLAS probe that there is none. ``numba.np.arraymath``
    checks at import whether ``np.dot`` can have a BLAS by importing ``scipy.linalg`` — 0.2 s of every
    process that runs a kernel, a tenth of a one-shot bake — and no kernel here uses BLAS. While the probe
    runs, ``scipy.linalg`` reads as absent; afterwards it imports as usual for whoever needs it."""
    if "numba.np.arraymath" in sys.modules or "scipy.linalg" in sys.modules:
        return  # already probed, or scipy.linalg already paid for: nothing to save
    sys.modules["scipy.linalg"] = None  # an import of it (or below it) raises ImportError
    try:
        import numba.np.arraymath  # noqa: F401, PLC0415  (the probe, answered "no BLAS")
    finally:
        del sys.modules["scipy.linalg"]


_load_numba_without_blas_probe()

_jit = numba.njit(cache=True, nogil=True)
#: The decorator of the small helpers the kernels call in their inner loops (a sphere test, a box corner, an
#: edge lookup): numba inlines them into each caller's own code. Left to LLVM, a helper was sometimes kept
#: as a call, its array arguments passed as structures: ``tree_reach`` on the 2,000-object level took
#: 4.1 ms a point light so and 1.8 ms with its two sphere tests inlined.
_inlined = numba.njit(cache=True, nogil=True, inline="always")


def _threaded(function):
    """Compile ``function`` with only its ``prange`` loop over numba's threads. With ``parallel=True`` numba
    also turns each whole-array expression (an ``np.zeros``, a slice assignment, an ``np.minimum`` of two
    rows) into a parallel region of its own, and each region's start costs more than such small work: on the
    200-object level the vertex pass of ``caster_wedges``, with its eleven regions, was no faster on two
    threads than on one. The options are a new dict per kernel: numba empties the dict it is given."""
    only_prange = {"comprehension": False, "reduction": False, "inplace_binop": False, "setitem": False,
                   "numpy": False, "stencil": False, "fusion": False, "prange": True}
    return numba.njit(cache=True, nogil=True, parallel=only_prange)(function)


#: Whether this process runs every ``_parallel`` kernel as its one-thread twin (``run_in_one_thread``).
_one_thread = False


class _ParallelKernel:
    """A ``prange`` kernel compiled twice: over every core (numba's OpenMP threads) and as a plain loop.

    A worker process forked from a process whose OpenMP threads have run cannot start OpenMP again (numba
    stops it: GNU OpenMP does not survive a fork), so forked workers run the plain twin
    (``run_in_one_thread``); being forked, they share the prepared scene and every loaded kernel with
    their parent instead of importing and receiving them. The twin is the same code, so it gives the same
    bits (the kernels' reductions do not depend on the thread count). It is compiled — or loaded from its
    own cache entry: numba keys a cache by the function's name, not by its flags — on first use only.

    It is not always as fast: numba compiles the threaded build's loop body as a function whose arrays do
    not alias (``noalias``), the twin as a plain function whose stores may alias any array, so an inner
    loop that reads the same array elements again after each store (a row's values, a running count)
    reloads them there. Hold such values in scalars (``tree_reach``: its twin took 9.4 ms a point light on
    the 2,000-object level against 5.3 ms for the threaded build on one thread, until it did).

    A kernel given ``items`` (the number of objects, candidates or pairs its threads would share, from its
    arguments) runs as its twin for fewer than ``_FEW_ITEMS`` of them, where starting the threads costs more
    than the work: on icosphere(6) + floor (2 objects) ``pairs_of`` took 10.5 µs threaded and 2.0 µs as its
    twin, and the six such kernels of a light's culling and clamping 40 µs against 17 µs.
    """

    def __init__(self, function, items=None):
        self.threaded = _threaded(function)
        self._function = function
        self._items = items
        self._plain = None
        self.__name__, self.__qualname__, self.__doc__ = function.__name__, function.__qualname__, function.__doc__

    @property
    def plain(self):
        if self._plain is None:
            function = self._function
            twin = types.FunctionType(function.__code__, function.__globals__, function.__name__,
                                      function.__defaults__, function.__closure__)
            twin.__qualname__ = f"{function.__qualname__}__one_thread"
            self._plain = _jit(twin)
        return self._plain

    def __call__(self, *args):
        few = self._items is not None and self._items(*args) < _FEW_ITEMS
        return (self.plain if _one_thread or few else self.threaded)(*args)


#: Below this many items a ``_parallel`` kernel given ``items`` runs in one thread (``_ParallelKernel``).
_FEW_ITEMS = 16


def _parallel(function=None, *, items=None):
    """The decorator of every ``prange`` kernel (``_ParallelKernel``): ``@_parallel``, or
    ``@_parallel(items=...)`` with the count of items its threads share, ``items(*arguments)``."""
    if function is None:
        return lambda function: _ParallelKernel(function, items)
    return _ParallelKernel(function, items)


def run_in_one_thread() -> None:
    """From now on this process runs every threaded kernel as its plain twin: for worker processes forked
    after the kernels' OpenMP threads started (``svgeom.parallel``)."""
    global _one_thread
    _one_thread = True


#: ``component_modes`` value of a component whose object casts no shadow (a receiver only, or culled).
NO_CAST = 2
_EDGE_ON_SQUARED = EDGE_ON_COSINE * EDGE_ON_COSINE


@_parallel
def cast_weights(vertices, first_corners, normals, offsets, light, certain, face_components, component_modes):
    """(F,) int8: each triangle's orientation toward the light (±1) where it casts, 0 where it does not.

    ``component_modes`` (C,) int8 is 0 for a component baked with the general scheme (every triangle casts,
    reversed where it faces away), its outward sign (±1) for a one-sided one (only the triangles whose
    outward side faces the light cast), and ``NO_CAST`` for a component of an object that casts nothing.

    Most triangles are decided from their plane alone (``normals``, ``offsets``: n · a for the first
    corner a): n · L - w (n · a) is the facing dot product rounded another way, and where it exceeds
    ``certain`` · |n|₁ (``counters.facing_certainty``: both roundings' error and twice the edge-on
    threshold over the whole scene) the reference's dot product has its sign and is far from edge-on. The
    rest — near edge-on, or of magnitudes where the bound could fail — take the reference's arithmetic
    from the first corner (``first_corners``), which is then the only vertex read: the common case streams
    the planes and gathers no vertex.
    """
    count = first_corners.shape[0]
    weights = np.zeros(count, np.int8)
    lx, ly, lz, lw = light[0], light[1], light[2], light[3]
    for t in numba.prange(count):
        mode = component_modes[face_components[t]]
        if mode == NO_CAST:
            continue
        nx, ny, nz = normals[t, 0], normals[t, 1], normals[t, 2]
        planar = nx * lx + ny * ly + nz * lz - lw * offsets[t]
        size = abs(nx) + abs(ny) + abs(nz)
        margin = certain * size
        # the bound holds while the reference's squares neither underflow nor overflow (it calls such a
        # triangle edge-on: a scale of 0 or inf)
        if 1e-150 < size < 1e150 and margin > 1e-280 and abs(planar) > margin:
            sign = 1 if planar > 0 else -1
        else:
            sign = _facing_sign(vertices, first_corners[t], nx, ny, nz, lx, ly, lz, lw)
            if sign == 0:
                continue
        if mode != 0 and sign != mode:
            continue  # the unlit half of a one-sided component
        weights[t] = sign
    return weights


@_jit
def _facing_sign(vertices, a, nx, ny, nz, lx, ly, lz, lw):
    """±1 as the triangle of normal n and first corner ``a`` faces toward / away from the light, 0 where it
    is edge-on, in the reference's arithmetic (``counters.facing``, ``counters.facing_signs``)."""
    tx = lx - vertices[a, 0] * lw
    ty = ly - vertices[a, 1] * lw
    tz = lz - vertices[a, 2] * lw
    dot = nx * tx + ny * ty + nz * tz
    squares = nx * nx + ny * ny + nz * nz
    distances = tx * tx + ty * ty + tz * tz
    # |cosine| against the threshold as squares first: only a triangle within a millionth of it (or out of
    # the squares' range) pays for the reference's two roots and division, which decide it
    bound = _EDGE_ON_SQUARED * (squares * distances)
    if 1e-290 < bound < 1e290 and abs(dot * dot - bound) > 1e-6 * bound:
        if dot * dot < bound:
            return 0
        return 1 if dot > 0 else -1
    scale = np.sqrt(squares) * np.sqrt(distances)
    if not scale > 0:
        return 0
    value = dot / scale
    if abs(value) <= EDGE_ON_COSINE:
        return 0
    return 1 if value > 0 else -1


@_inlined
def _signed_weight(weights, triangle):
    """The weight of a signed triangle (``edges.signed_triangles``): its own, negated where ~t."""
    return np.int64(weights[triangle]) if triangle >= 0 else -np.int64(weights[~triangle])


@_parallel
def edge_counters(edge_triangles, fin_edges, fin_triangles, weights, like):
    """(E,) c_e of ``like``'s dtype (``EdgeTable.balance_dtype``: int8 for ordinary meshes, a quarter of the
    bytes to write and for the silhouette to read): per edge the sum over its half-edges of direction × the
    triangle's weight — its first two from its row of ``edge_triangles`` (the second NO_TRIANGLE for an
    open edge), in parallel; then, serially, the further half-edges of the fins (``fin_edges``,
    ``fin_triangles``: few, and several may add to one edge)."""
    edges = edge_triangles.shape[0]
    counters = np.empty(edges, like.dtype)
    for e in numba.prange(edges):
        first, second = edge_triangles[e, 0], edge_triangles[e, 1]
        total = _signed_weight(weights, first)
        if second != NO_TRIANGLE:
            total += _signed_weight(weights, second)
        counters[e] = total
    for k in range(fin_edges.shape[0]):
        counters[fin_edges[k]] += _signed_weight(weights, fin_triangles[k])
    return counters


#: Parts of the edge list ``silhouette_sides`` scans, each in one thread: enough for any core count.
_EDGE_PARTS = 64


#: Chunks a threaded kernel cuts its vertices or casters into (``_chunk``): per-object reductions keep a
#: partial result per chunk, and per-caster loops allocate their scratch once per chunk, not once per item.
_CHUNKS = 8


@_jit
def _chunk(index, count, parts=_CHUNKS):
    """(start, stop): the items of part ``index`` of ``parts`` contiguous parts of ``count`` items."""
    step = (count + parts - 1) // parts
    return index * step, min((index + 1) * step, count)


@_inlined
def _words(values):
    """(``values`` — an integer array of 1 to 8 bytes an element — read as uint64 words, elements per word),
    its whole words only: a word that is 0 has no nonzero element, and a volume's nonzero counters and
    balances are a few thousand among millions, so the scans below skip them a word at a time. The
    elements of a nonzero word are read from ``values`` itself, in index order, whatever the byte order."""
    per_word = 8 // values.itemsize
    words = values.shape[0] // per_word
    return values[:words * per_word].view(np.uint64), per_word


@_inlined
def _nonzero_in(values, start, stop):
    """Nonzero elements of ``values`` among its elements ``start``–``stop``."""
    n = 0
    for e in range(start, stop):
        n += values[e] != 0
    return n


@_inlined
def _nonzero_in_words(values, packed, per_word, start, stop):
    """Nonzero elements of ``values`` in the words ``start``–``stop`` of ``packed`` (``_words``)."""
    n = 0
    for w in range(start, stop):
        if packed[w] != 0:
            n += _nonzero_in(values, w * per_word, (w + 1) * per_word)
    return n


@_inlined
def _list_nonzero(values, start, stop, kept, k):
    """Write the indices of ``values``' nonzero elements among ``start``–``stop`` to ``kept`` from slot
    ``k`` on, in index order; returns the next free slot."""
    for e in range(start, stop):
        if values[e] != 0:
            kept[k] = e
            k += 1
    return k


@_parallel
def silhouette_sides(edges, counters):
    """``volumes.silhouette_reference`` (the definition) in two passes over the counters, a part of the edges
    per thread, eight bytes at a time (``_words``): the edges with c_e ≠ 0 counted, then listed in edge
    order; then, serially over those few, each oriented (reversed where c_e < 0) and put in place by a
    stable counting sort on |c_e| — the reference's stable argsort, without the sort. Returns (oriented
    edges (S, 2), multiplicities (S,), edge ids (S,)). Reading words took it from 2.41 to 0.56 ms a light
    on icosphere(8)'s 2 M counters (one process, taking turns with the byte-by-byte scan)."""
    count = counters.shape[0]
    packed, per_word = _words(counters)
    words = packed.shape[0]
    found = np.zeros(_EDGE_PARTS + 2, np.int64)  # per part, then the tail past the whole words
    for part in numba.prange(_EDGE_PARTS):
        start, stop = _chunk(part, words, _EDGE_PARTS)
        found[part + 1] = _nonzero_in_words(counters, packed, per_word, start, stop)
    found[_EDGE_PARTS + 1] = _nonzero_in(counters, words * per_word, count)
    for part in range(_EDGE_PARTS + 1):
        found[part + 1] += found[part]
    sides = found[_EDGE_PARTS + 1]
    kept = np.empty(sides, np.int64)
    for part in numba.prange(_EDGE_PARTS):
        k = found[part]
        for w in range(*_chunk(part, words, _EDGE_PARTS)):
            if packed[w] != 0:
                k = _list_nonzero(counters, w * per_word, (w + 1) * per_word, kept, k)
    _list_nonzero(counters, words * per_word, count, kept, found[_EDGE_PARTS])
    largest = 0
    for s in range(sides):
        largest = max(largest, abs(np.int64(counters[kept[s]])))
    first_slot = np.zeros(largest + 2, np.int64)  # by multiplicity: where its sides start
    for s in range(sides):
        first_slot[abs(np.int64(counters[kept[s]])) + 1] += 1
    for m in range(largest + 1):
        first_slot[m + 1] += first_slot[m]
    oriented = np.empty((sides, 2), np.int64)
    multiplicity = np.empty(sides, np.int64)
    ids = np.empty(sides, np.int64)
    for s in range(sides):
        e = kept[s]
        c = np.int64(counters[e])  # int8 counters: abs(-128) must not wrap
        m = abs(c)
        slot = first_slot[m]
        first_slot[m] += 1
        oriented[slot, 0], oriented[slot, 1] = (edges[e, 0], edges[e, 1]) if c > 0 else (edges[e, 1], edges[e, 0])
        multiplicity[slot], ids[slot] = m, e
    return oriented, multiplicity, ids


@_jit
def cap_balance(halfedge_edge, halfedge_direction, casting, flipped, side_edges, side_multiplicity, side_ids,
                edges, vertex_edges, vertex_count, like):
    """Number of unbalanced edges of a volume in compact form (0 for a closed one).

    Walks the *emitted* geometry triangle by triangle — the caps (the ``casting`` triangles, reversed where
    ``flipped``, as the file's bitsets say) and the side quads — and sums each topological edge's signed
    multiplicity: near edges are scene edges (by id), extrusion edges are keyed by their scene vertex. It is
    a face-major scatter, a different traversal of different arrays from the edge-major gather that made
    c_e, so a fault in one is not repeated in the other. Far edges need no second sum: each dark cap is its
    light cap reversed and each quad's far edge its near edge shifted, so their balance is the near one
    negated (and for a directional light's unclamped sides they collapse to the one point at infinity).
    Each side's scene edge is its entry of ``side_ids`` (the silhouette's), taken only if that edge's two
    vertices are the side's, or, where ``side_ids`` is empty, looked up from its two vertices in the table
    (``edges``, ``vertex_edges``: ``_edge_id``; a lookup cost 30 ns a side, 1.5 ms on the 2,000-object
    level); a side whose endpoints are no scene edge, or not its id's, is always unbalanced.

    The near sums are of ``like``'s dtype (``EdgeTable.balance_dtype``: twice the largest valence fits,
    so a closed volume's sums always do): a side that would take its edge's sum out of that range is more
    than the edge's caps can balance, so it is counted unbalanced instead of summed, and no sum wraps
    round to a false 0. (Only sides of one edge that cancel each other could be called open wrongly by
    this; the silhouette emits one side per edge.)
    """
    limit = np.iinfo(like.dtype).max
    edge_count = edges.shape[0]
    near = np.zeros(edge_count, like.dtype)
    for t in range(casting.shape[0]):
        if casting[t]:
            o = -1 if flipped[t] else 1
            for k in range(3):
                h = 3 * t + k
                near[halfedge_edge[h]] += o * halfedge_direction[h]
    unbalanced = 0
    extrusion = np.zeros(vertex_count, np.int32)
    for s in range(side_edges.shape[0]):
        a, b, m = side_edges[s, 0], side_edges[s, 1], side_multiplicity[s]
        extrusion[a] += m
        extrusion[b] -= m
        e = _checked_edge_id(side_ids[s], edges, a, b) if side_ids.shape[0] else _edge_id(edges, vertex_edges, a, b)
        if e < 0:
            unbalanced += 1
            continue
        value = np.int64(near[e]) - (m if edges[e, 0] == a else -m)  # the side runs a -> b
        if abs(value) > limit:
            unbalanced += 1
        else:
            near[e] = value
    for e in range(edge_count):
        if near[e] != 0:
            unbalanced += 1
    for v in range(vertex_count):
        if extrusion[v] != 0:
            unbalanced += 1
    return unbalanced


@_parallel
def edge_ids(edges, vertex_edges, pairs):
    """(P,) the edge id of each vertex pair (either order), -1 where it is no edge: a scan of the lower
    vertex's row of edges (``vertex_edges``; a handful, sorted by upper vertex) — reference:
    ``edges.EdgeTable.ids_of_reference``."""
    ids = np.empty(pairs.shape[0], np.int64)
    for i in numba.prange(pairs.shape[0]):
        ids[i] = _edge_id(edges, vertex_edges, pairs[i, 0], pairs[i, 1])
    return ids


@_inlined
def _checked_edge_id(e, edges, a, b):
    """``e`` if it is the id of the edge a-b (either order), else -1."""
    if e < 0 or e >= edges.shape[0]:
        return -1
    low, high = min(a, b), max(a, b)
    return e if edges[e, 0] == low and edges[e, 1] == high else -1


@_inlined
def _edge_id(edges, vertex_edges, a, b):
    """The id of the edge a-b (either order), -1 where it is no edge (``edge_ids``)."""
    low, high = min(a, b), max(a, b)
    if low < 0 or low >= vertex_edges.shape[0] - 1:
        return -1
    for e in range(vertex_edges[low], vertex_edges[low + 1]):
        if edges[e, 1] >= high:
            return e if edges[e, 1] == high else -1
    return -1


@_jit
def _halfedge_buckets(faces, vertex_count):
    """Half-edges bucketed by their lower vertex (a counting sort, stable in half-edge order): (bucket
    offsets (V+1,), each slot's half-edge (3F,) int32 and upper vertex (3F,) int32, directions (3F,) int8:
    +1 where the triangle runs low -> high). Both passes read the triangles in order."""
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
    slot_halfedge = np.empty(halfedges, np.int32)
    slot_upper = np.empty(halfedges, np.int32)
    for t in range(faces.shape[0]):
        for k in range(3):
            s, e = faces[t, k], faces[t, (k + 1) % 3]
            low = min(s, e)
            slot_halfedge[fill[low]] = 3 * t + k
            slot_upper[fill[low]] = max(s, e)
            fill[low] += 1
    return bucket, slot_halfedge, slot_upper, direction


@_jit
def _sort_bucket(upper, halfedge, begin, end):
    """Order one bucket's slots by upper vertex, stably (half-edge order among equals): an insertion sort
    for the handful of partners a vertex has, a merge sort for a vertex at the hub of a large fan."""
    if end - begin <= 32:
        for j in range(begin + 1, end):
            u, h = upper[j], halfedge[j]
            i = j - 1
            while i >= begin and upper[i] > u:
                upper[i + 1], halfedge[i + 1] = upper[i], halfedge[i]
                i -= 1
            upper[i + 1], halfedge[i + 1] = u, h
        return
    order = np.argsort(upper[begin:end], kind="mergesort")
    upper[begin:end] = upper[begin:end][order]
    halfedge[begin:end] = halfedge[begin:end][order]


@_parallel
def edge_table_arrays(faces, vertex_count):
    """The edge table without a sort of pairs: half-edges bucketed by their lower vertex (a counting sort),
    each bucket ordered by upper vertex (``_sort_bucket``) — the order of the reference's ``np.unique`` of
    packed keys, so edge ids are identical. A sorted bucket is already its edges' stretch of the edge-major
    lists: its runs of one upper vertex are its edges, in id order, their half-edges in half-edge order.
    The buckets are sorted and numbered in parallel.

    Returns (edges (E, 2), halfedge_edge (3F,), halfedge_direction (3F,), edge_offsets (E+1,),
    edge_triangles (E, 2), fin_edges (X,), fin_triangles (X,), vertex_edges (V+1,)): the edge-major
    half-edges of ``edges.EdgeTable``; the last is each vertex's first edge as the lower vertex. Fresh
    memory is what costs here, so the intermediates and the edges are int32.
    """
    halfedges = faces.shape[0] * 3
    bucket, slot_halfedge, slot_upper, direction = _halfedge_buckets(faces, vertex_count)
    distinct = np.zeros(vertex_count + 1, np.int64)
    fins = np.zeros(vertex_count + 1, np.int64)  # half-edges past an edge's second, per lower vertex
    for v in numba.prange(vertex_count):
        begin, end = bucket[v], bucket[v + 1]
        _sort_bucket(slot_upper, slot_halfedge, begin, end)
        runs = extra = rank = 0
        for i in range(begin, end):
            rank = 0 if i == begin or slot_upper[i] != slot_upper[i - 1] else rank + 1
            runs += rank == 0
            extra += rank >= 2
        distinct[v + 1], fins[v + 1] = runs, extra
    first_edge, first_fin = np.cumsum(distinct), np.cumsum(fins)
    edges = first_edge[vertex_count]
    pairs = np.empty((edges, 2), np.int32)
    edge_offsets = np.empty(edges + 1, np.int32)
    edge_offsets[edges] = halfedges
    halfedge_edge = np.empty(halfedges, np.int32)
    edge_triangles = np.empty((edges, 2), np.int32)
    fin_edges = np.empty(first_fin[vertex_count], np.int32)
    fin_triangles = np.empty(first_fin[vertex_count], np.int32)
    for v in numba.prange(vertex_count):
        begin, end = bucket[v], bucket[v + 1]
        e, fin, rank = first_edge[v] - 1, first_fin[v], 0
        for i in range(begin, end):
            h = slot_halfedge[i]
            signed = h // 3 if direction[h] > 0 else ~(h // 3)
            if i == begin or slot_upper[i] != slot_upper[i - 1]:
                e += 1
                pairs[e, 0], pairs[e, 1] = v, slot_upper[i]
                edge_offsets[e] = i
                edge_triangles[e, 0], edge_triangles[e, 1] = signed, NO_TRIANGLE
                rank = 0
            else:
                rank += 1
                if rank == 1:
                    edge_triangles[e, 1] = signed
                else:
                    fin_edges[fin], fin_triangles[fin] = e, signed
                    fin += 1
            halfedge_edge[h] = e
    return (pairs, halfedge_edge, direction, edge_offsets, edge_triangles, fin_edges, fin_triangles,
            first_edge.astype(np.int32))


@_inlined
def _find(parent, i):
    root = i
    while parent[root] != root:
        root = parent[root]
    while parent[i] != root:  # path compression
        parent[i], i = root, parent[i]
    return root


@_inlined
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


def grid_weld_labels(points, bits, tolerance, cell_size):
    """(P,) cluster label per point: points closer than ``tolerance`` (distance <= tolerance, as the
    reference's k-d tree ``query_pairs``) are merged transitively; ``tolerance`` 0 merges exact duplicates.

    ``bits`` is ``(points + 0.0).view(int64)`` (so -0.0 and 0.0 are one position). Exact duplicates are
    merged first by hashing those bits; the distinct positions are then put in cubic cells of side
    ``cell_size`` >= ``tolerance`` and sorted by cell (one 63-bit key per cell: 21 bits per axis, so fewer
    than 2^21 cells across — ``intake.GRID_WELD_MAX_CELLS``), so that a cell's points lie side by side and
    are visited in memory order. A point is compared with those after it in its cell and with those of the
    13 neighbour cells on one side of it (the other 13 find it in their turn) — but only with the
    neighbours it lies within ``tolerance`` of, so that with cells much larger than the tolerance almost
    every point looks at its own cell only. Merged by union-find, each cluster's root its lowest index, so
    the labels do not depend on the order of the merges (nor of a cell's points).
    (Sorted rather than hashed: 226 -> 121 ms on icosphere(8)'s 655,362 vertices, same clusters. The sort
    is numpy's, between two compiled halves: numba's ``argsort`` took 124 ms on 655k random keys, numpy's
    47 ms.)
    """
    representative, origin, cells, keys, members = _weld_cells(points, bits, tolerance, cell_size)
    order = np.argsort(keys)
    return _weld_merge(points, representative, origin, cells, keys[order], members[order], tolerance, cell_size)


@_jit
def _weld_cells(points, bits, tolerance, cell_size):
    """``grid_weld_labels``' first half: each point's exact representative, and for the representatives
    (all but exact duplicates; none where nothing is merged by distance) their cells (P, 3), the cells'
    keys and the points they hold, unsorted."""
    count = points.shape[0]
    representative = _exact_representatives(bits)
    origin = np.zeros(3)
    cells = np.empty((count, 3), np.int64)
    keys = np.empty(count, np.int64)
    members = np.empty(count, np.int32)
    m = 0
    if tolerance > 0 and count > 1:
        for k in range(3):
            origin[k] = points[:, k].min()
        for i in range(count):
            if representative[i] == i:
                for k in range(3):
                    cells[i, k] = np.int64(np.floor((points[i, k] - origin[k]) / cell_size)) + 1
                keys[m] = _cell_key(cells[i, 0], cells[i, 1], cells[i, 2])
                members[m] = i
                m += 1
    return representative, origin, cells, keys[:m], members[:m]


@_jit
def _weld_merge(points, representative, origin, cells, sorted_keys, sorted_members, tolerance, cell_size):
    """``grid_weld_labels``' second half: the merges over the cells sorted by key, then the labels."""
    count = points.shape[0]
    parent = np.arange(count).astype(np.int32)
    m = sorted_keys.shape[0]
    limit = tolerance * tolerance
    margin = tolerance * 1.001 + 1e-9 * cell_size
    near = np.empty((3, 2), np.bool_)
    for p in range(m):
        i = sorted_members[p]
        q = p + 1
        while q < m and sorted_keys[q] == sorted_keys[p]:
            j = sorted_members[q]
            _merge_if_within(parent, points, i, j, limit)
            q += 1
        any_near = False
        for k in range(3):
            within = points[i, k] - origin[k] - (cells[i, k] - 1) * cell_size
            near[k, 0] = within <= margin
            near[k, 1] = cell_size - within <= margin
            any_near = any_near or near[k, 0] or near[k, 1]
        if not any_near:
            continue
        for offset in range(1, 14):
            reachable = True
            for k in range(3):
                d = _HALF_NEIGHBOURS[offset, k]
                if (d < 0 and not near[k, 0]) or (d > 0 and not near[k, 1]):
                    reachable = False
            if not reachable:
                continue
            key = _cell_key(cells[i, 0] + _HALF_NEIGHBOURS[offset, 0], cells[i, 1] + _HALF_NEIGHBOURS[offset, 1],
                            cells[i, 2] + _HALF_NEIGHBOURS[offset, 2])
            q = np.searchsorted(sorted_keys, key)
            while q < m and sorted_keys[q] == key:
                _merge_if_within(parent, points, i, sorted_members[q], limit)
                q += 1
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


@_inlined
def _cell_key(x, y, z):
    """One int64 per grid cell: 21 bits per (non-negative) cell coordinate."""
    return (x << 42) | (y << 21) | z


@_jit
def _merge_if_within(parent, points, i, j, limit):
    """Union-find: join the clusters of points i and j if they lie within sqrt(``limit``) of each other."""
    if _within(points, i, j, limit):
        ri, rj = _find(parent, i), _find(parent, j)
        if ri != rj:
            parent[max(ri, rj)] = min(ri, rj)


@_inlined
def _within(points, i, j, limit):
    dx = points[i, 0] - points[j, 0]
    dy = points[i, 1] - points[j, 1]
    dz = points[i, 2] - points[j, 2]
    return dx * dx + dy * dy + dz * dz <= limit


@_inlined
def _normal(vertices, faces, t):
    """(b - a) × (c - a) of triangle t, in ``np.cross``'s order of operations."""
    a, b, c = faces[t, 0], faces[t, 1], faces[t, 2]
    ux = vertices[b, 0] - vertices[a, 0]
    uy = vertices[b, 1] - vertices[a, 1]
    uz = vertices[b, 2] - vertices[a, 2]
    vx = vertices[c, 0] - vertices[a, 0]
    vy = vertices[c, 1] - vertices[a, 1]
    vz = vertices[c, 2] - vertices[a, 2]
    return uy * vz - uz * vy, uz * vx - ux * vz, ux * vy - uy * vx


@_parallel
def triangle_planes(vertices, faces):
    """(normals (F, 3), offsets (F,)): (b - a) × (c - a) per triangle, in the same arithmetic and order as
    ``np.cross``, and its dot product with the first corner a, summed x, y, z in turn (reference:
    ``prepared.triangle_planes_reference``)."""
    count = faces.shape[0]
    normals = np.empty((count, 3))
    offsets = np.empty(count)
    for t in numba.prange(count):
        nx, ny, nz = _normal(vertices, faces, t)
        normals[t, 0], normals[t, 1], normals[t, 2] = nx, ny, nz
        a = faces[t, 0]
        offsets[t] = nx * vertices[a, 0] + ny * vertices[a, 1] + nz * vertices[a, 2]
    return normals, offsets


@_jit
def duplicate_triangle_count(faces):
    """Triangles on the same three vertices as an earlier one, either winding (reference:
    ``intake.count_duplicate_triangles_reference``, ``np.unique`` of sorted rows)."""
    count = faces.shape[0]
    size = _table_size(count)
    mask = np.uint64(size - 1)
    slots = np.full(size, -1, np.int32)
    duplicates = 0
    for t in range(count):
        a, b, c = faces[t, 0], faces[t, 1], faces[t, 2]
        low, high = min(a, b, c), max(a, b, c)
        middle = a + b + c - low - high
        slot = _mix(low, middle, high) & mask
        while True:
            s = slots[slot]
            if s < 0:
                slots[slot] = t
                break
            sa, sb, sc = faces[s, 0], faces[s, 1], faces[s, 2]
            slow, shigh = min(sa, sb, sc), max(sa, sb, sc)
            if slow == low and shigh == high and sa + sb + sc - slow - shigh == middle:
                duplicates += 1
                break
            slot = (slot + np.uint64(1)) & mask
    return duplicates


@_jit
def triangle_components(halfedge_edge, edge_count):
    """(F,) label per triangle: triangles sharing an edge are one component, labelled in order of their
    first triangle — the numbering of the reference (``edges.edge_connected_components``, scipy's
    connected components over the triangle–edge graph)."""
    triangles = halfedge_edge.shape[0] // 3
    parent = np.arange(triangles).astype(np.int32)
    first = np.full(edge_count, -1, np.int32)  # the first triangle seen on each edge
    for h in range(halfedge_edge.shape[0]):
        t = h // 3
        e = halfedge_edge[h]
        if first[e] < 0:
            first[e] = t
        else:
            ri, rj = _find(parent, t), _find(parent, first[e])
            if ri != rj:
                parent[max(ri, rj)] = min(ri, rj)
    labels = np.empty(triangles, np.int32)
    number = np.full(triangles, -1, np.int64)
    components = 0
    for t in range(triangles):
        root = _find(parent, t)
        if number[root] < 0:
            number[root] = components
            components += 1
        labels[t] = number[root]
    return labels


@_jit
def group_boxes(vertices, corners, groups, group_count):
    """(G, 2, 3) axis-aligned bounds of each group's vertices: row r of ``corners`` lists vertices (one per
    vertex for objects, the three corners of a triangle for components) that belong to group ``groups[r]``
    (inf/-inf for an empty group). Reference: ``intake.group_boxes_reference``."""
    boxes = np.empty((group_count, 2, 3))
    boxes[:, 0, :] = np.inf
    boxes[:, 1, :] = -np.inf
    for r in range(corners.shape[0]):
        g = groups[r]
        for corner in range(corners.shape[1]):
            for k in range(3):
                value = vertices[corners[r, corner], k]
                if value < boxes[g, 0, k]:
                    boxes[g, 0, k] = value
                if value > boxes[g, 1, k]:
                    boxes[g, 1, k] = value
    return boxes


@_jit
def component_closure(vertices, faces, halfedge_edge, halfedge_direction, valence, labels, count):
    """Per component: (has an open, non-manifold or inconsistently wound edge (C,) bool, signed volume
    (C,)): the reference is the numpy in ``components.classify_components_reference``."""
    direction_sum = np.zeros(valence.shape[0], np.int64)
    for h in range(halfedge_edge.shape[0]):
        direction_sum[halfedge_edge[h]] += halfedge_direction[h]
    bad = np.zeros(count, np.bool_)
    for h in range(halfedge_edge.shape[0]):
        e = halfedge_edge[h]
        if valence[e] != 2 or direction_sum[e] != 0:
            bad[labels[h // 3]] = True
    volume = np.zeros(count)
    for t in range(faces.shape[0]):
        a, b, c = vertices[faces[t, 0]], vertices[faces[t, 1]], vertices[faces[t, 2]]
        cross0 = b[1] * c[2] - b[2] * c[1]
        cross1 = b[2] * c[0] - b[0] * c[2]
        cross2 = b[0] * c[1] - b[1] * c[0]
        volume[labels[t]] += a[0] * cross0 + a[1] * cross1 + a[2] * cross2
    return bad, volume / 6.0


@_jit
def counting_order(labels, group_count):
    """(order, offsets): indices grouped by label, stably (a counting sort; ``np.argsort(kind="stable")``)."""
    offsets = np.zeros(group_count + 1, np.int64)
    for i in range(labels.shape[0]):
        offsets[labels[i] + 1] += 1
    for g in range(group_count):
        offsets[g + 1] += offsets[g]
    fill = offsets[:-1].copy()
    order = np.empty(labels.shape[0], np.int32)
    for i in range(labels.shape[0]):
        order[fill[labels[i]]] = i
        fill[labels[i]] += 1
    return order, offsets


@_inlined
def _segment_meets_box(point, light, boxes, j):
    """Whether the segment from ``point`` to a point light (the ray toward a directional light) meets the
    closed box j of ``boxes`` (B, 2, 3; [low, high]): the slab test."""
    t0, t1 = 0.0, 1.0 if light[3] != 0.0 else np.inf
    for k in range(3):
        d = light[k] - point[k] if light[3] != 0.0 else light[k]
        if d == 0.0:
            if point[k] < boxes[j, 0, k] or point[k] > boxes[j, 1, k]:
                return False
            continue
        a, b = (boxes[j, 0, k] - point[k]) / d, (boxes[j, 1, k] - point[k]) / d
        if a > b:
            a, b = b, a
        t0, t1 = max(t0, a), min(t1, b)
        if t0 > t1:
            return False
    return True


@_inlined
def _expand(stack, top, node, tree_child):
    """One step of a depth-first walk of the sphere tree at ``node``: an inner node's two children go on
    ``stack``; returns the new top, or -1 for a leaf (whose objects the caller tests)."""
    if tree_child[node] < 0:
        return -1
    stack[top], stack[top + 1] = tree_child[node], tree_child[node] + 1
    return top + 2


@_inlined
def _segment_meets_sphere(point, light, spheres, radii, n):
    """Whether the segment from ``point`` to a point light (the ray toward a directional light) comes
    within ``radii[n]`` of ``spheres[n]``, a hair inclusive."""
    radius = radii[n]
    if light[3] != 0.0:
        dx, dy, dz = light[0] - point[0], light[1] - point[1], light[2] - point[2]
    else:
        dx, dy, dz = light[0], light[1], light[2]
    cx, cy, cz = spheres[n, 0] - point[0], spheres[n, 1] - point[1], spheres[n, 2] - point[2]
    squared = dx * dx + dy * dy + dz * dz
    t = (cx * dx + cy * dy + cz * dz) / squared if squared > 0 else 0.0
    t = max(t, 0.0) if light[3] == 0.0 else min(max(t, 0.0), 1.0)
    ex, ey, ez = cx - t * dx, cy - t * dy, cz - t * dz
    return np.sqrt(ex * ex + ey * ey + ez * ez) <= radius * (1 + 1e-9) + 1e-12


@_jit
def _casters_by_box(alive, hits, hit_counts):
    """(offsets (O + 1,), casters, unlisted): for each box o, the live casters whose lists (``hits``,
    ``hit_counts``: ``tree_reach``'s) hold it, ``casters[offsets[o]:offsets[o + 1]]``; and the live casters
    without a list (more than ``_HITS`` boxes, or a whole row: ``tree_reach``'s count -1), whose rows of
    ``rough`` must be read instead."""
    count = alive.shape[0]
    offsets = np.zeros(count + 1, np.int64)
    unlisted_count = 0
    for j in range(count):
        if alive[j]:
            if hit_counts[j] < 0:
                unlisted_count += 1
            for k in range(max(hit_counts[j], 0)):
                offsets[hits[j, k] + 1] += 1
    for o in range(count):
        offsets[o + 1] += offsets[o]
    casters, fill = np.empty(offsets[count], np.int64), offsets[:count].copy()
    unlisted = np.empty(unlisted_count, np.int64)
    unlisted_count = 0
    for j in range(count):
        if alive[j]:
            if hit_counts[j] < 0:
                unlisted[unlisted_count] = j
                unlisted_count += 1
            for k in range(max(hit_counts[j], 0)):
                o = hits[j, k]
                casters[fill[o]] = j
                fill[o] += 1
    return offsets, casters, unlisted


@_jit
def _corners_covered(boxes, light, rough, o, offsets, casters, unlisted, corner):
    """Whether each of box o's 8 corners has its segment to the light meet the box of a live caster other
    than o that may reach o (``_casters_by_box``'s lists, and the ``unlisted`` casters whose ``rough``
    row says so); ``corner`` (3,) is scratch."""
    for index in range(8):
        corner[0] = boxes[o, (index >> 2) & 1, 0]
        corner[1] = boxes[o, (index >> 1) & 1, 1]
        corner[2] = boxes[o, index & 1, 2]
        covered = False
        for k in range(offsets[o], offsets[o + 1] + unlisted.shape[0]):
            j = casters[k] if k < offsets[o + 1] else unlisted[k - offsets[o + 1]]
            if j != o and rough[j, o] and _segment_meets_box(corner, light, boxes, j):
                covered = True
                break
        if not covered:
            return False
    return True


@_parallel(items=lambda boxes, *rest: boxes.shape[0])
def occlusion_testable(boxes, light, alive, rough, hits, hit_counts, tree_centres, tree_radii,
                       tree_child, tree_start, tree_stop, tree_order):
    """(O,) bool: the live caster's box may lie wholly in the others' shadow (each live caster is a
    candidate); and the sort keys.

    A point is in the shadow of caster j only if its segment to the light meets j's box, so a box can be
    wholly in the others' shadow only if each of its 8 corners sees some other live caster's box on its
    way to the light. Candidates failing this are lit somewhere and need no exact test; this is a
    conservative filter in front of the exact one, never a substitute for it. Only casters j whose volume
    may meet the box at all (``rough[j, o]``) are looked at: read from the casters' lists of the boxes
    they may meet (``hits``, ``hit_counts``: ``tree_reach``'s), turned into each box's list of casters —
    a handful, where the segment of a lit corner crosses a long way of the sphere tree on a large level
    (2,000 objects: 1.7 ms a light through the tree) —, or, where more than ``_HITS`` live casters have no
    list, found through the sphere tree (``spatial.SphereTree``: a node whose sphere the segment misses
    holds no box it meets).

    Also (O,) the order the exact tests take, as keys (``_farthest_first_keys``)."""
    count = boxes.shape[0]
    testable = np.zeros(count, np.bool_)
    offsets, casters, unlisted = _casters_by_box(alive, hits, hit_counts)
    if unlisted.shape[0] <= _HITS:
        for chunk in numba.prange(_CHUNKS):
            corner = np.empty(3)
            for o in range(*_chunk(chunk, count)):
                if alive[o]:
                    testable[o] = _corners_covered(boxes, light, rough, o, offsets, casters, unlisted, corner)
        return testable, _farthest_first_keys(testable, boxes, light)
    for chunk in numba.prange(_CHUNKS):  # scratch allocated once a chunk, not once an object
        corner = np.empty(3)
        stack = np.empty(128, np.int64)
        keys, order = np.empty(8), np.empty(8, np.int64)
        for o in range(*_chunk(chunk, count)):
            if not alive[o]:
                continue
            every_corner = True
            # The corners nearest the light first: the likeliest to be lit, which ends the search.
            for index in range(8):
                x, y, z = boxes[o, (index >> 2) & 1, 0], boxes[o, (index >> 1) & 1, 1], boxes[o, index & 1, 2]
                if light[3] != 0.0:
                    keys[index] = (x - light[0]) ** 2 + (y - light[1]) ** 2 + (z - light[2]) ** 2
                else:  # along the light's direction of travel, -d
                    keys[index] = -(x * light[0] + y * light[1] + z * light[2])
                position = index
                while position > 0 and keys[order[position - 1]] > keys[index]:
                    order[position] = order[position - 1]
                    position -= 1
                order[position] = index
            for rank in range(8):
                index = order[rank]
                corner[0] = boxes[o, (index >> 2) & 1, 0]
                corner[1] = boxes[o, (index >> 1) & 1, 1]
                corner[2] = boxes[o, index & 1, 2]
                covered = False
                stack[0] = 0
                top = 1 if tree_child.shape[0] > 0 else 0
                while top > 0 and not covered:
                    top -= 1
                    n = stack[top]
                    if not _segment_meets_sphere(corner, light, tree_centres, tree_radii, n):
                        continue
                    pushed = _expand(stack, top, n, tree_child)
                    if pushed >= 0:
                        top = pushed
                        continue
                    for k in range(tree_start[n], tree_stop[n]):
                        j = tree_order[k]
                        if j != o and alive[j] and rough[j, o] and _segment_meets_box(corner, light, boxes, j):
                            covered = True
                            break
                if not covered:
                    every_corner = False
                    break
            testable[o] = every_corner
    return testable, _farthest_first_keys(testable, boxes, light)


@_inlined
def _farthest_first_keys(testable, boxes, light):
    """(O,) per testable box minus its centre's distance from the light (0 elsewhere): ``np.argsort`` of
    them is the order ``cull.occlusion_cull`` tests in, farthest first. The centre as ``spheres`` has it
    (the mean of the box's corners), the distance as numpy gave it there (squares summed x, y, z)."""
    keys = np.zeros(boxes.shape[0])
    for o in range(boxes.shape[0]):
        if testable[o]:
            squares = 0.0
            for k in range(3):
                offset = (boxes[o, 0, k] + boxes[o, 1, k]) / 2 - light[k] * light[3]
                squares += offset * offset
            keys[o] = -np.sqrt(squares)
    return keys


@_inlined
def _inverse(cosine):
    """1 / cosine, ±inf for ±0 (a ray square to the normal, which makes that normal unusable anyway), as
    numpy gives it: said here, since numba's error model outside a parallel loop would raise instead."""
    return 1.0 / cosine if cosine != 0.0 else np.copysign(np.inf, cosine)


@_inlined
def _unit(x, y, z):
    length = max(np.sqrt(x * x + y * y + z * z), 1e-300)
    return x / length, y / length, z / length


@_inlined
def _away(light):
    """A directional light's unit direction of travel, -d."""
    return _unit(-light[0], -light[1], -light[2])


_BLOCK = 64  # vertices whose values ``caster_wedges`` computes together before reducing them


@_inlined
def _axis_pair_possible(bounds, o, k, light, ruled_out):
    """Whether ``cull.axis_pairs_possible`` (the reference) leaves clamp normal +e_k or -e_k possible for caster o
    (``bounds`` (O, 2, 3): its lowest and highest vertex coordinates) under the point light, in its
    arithmetic (``ruled_out``: ``cull.RULED_OUT_COSINE``)."""
    b, c = (k + 1) % 3, (k + 2) % 3
    gb = max(bounds[o, 0, b] - light[b], light[b] - bounds[o, 1, b], 0.0)
    gc = max(bounds[o, 0, c] - light[c], light[c] - bounds[o, 1, c], 0.0)
    beyond_low, beyond_high = bounds[o, 0, k] - light[k], light[k] - bounds[o, 1, k]
    square = gb * gb + gc * gc
    plus_out = beyond_low <= ruled_out * np.sqrt(beyond_low * beyond_low + square)
    minus_out = beyond_high <= ruled_out * np.sqrt(beyond_high * beyond_high + square)
    return not (plus_out and minus_out)


@_jit
def wedge_frames(boxes, light):
    """``cull.wedge_frames_reference`` (the definition) in its arithmetic: per caster box (axis, origin,
    e1, e2) of its wedge."""
    count = boxes.shape[0]
    axis, origin = np.empty((count, 3)), np.zeros((count, 3))
    e1, e2 = np.empty((count, 3)), np.empty((count, 3))
    length = np.sqrt(light[0] * light[0] + light[1] * light[1] + light[2] * light[2])
    for o in range(count):
        if light[3] == 0.0:
            for k in range(3):
                axis[o, k] = -light[k] / length
        else:
            for k in range(3):
                origin[o, k] = light[k]
                axis[o, k] = (boxes[o, 0, k] + boxes[o, 1, k]) / 2 - light[k]
            norm = np.sqrt(axis[o, 0] * axis[o, 0] + axis[o, 1] * axis[o, 1] + axis[o, 2] * axis[o, 2])
            if norm == 0.0:  # the light at the box's centre (a lamp's bulb): any axis; this one is +z
                axis[o, 0], axis[o, 1], axis[o, 2] = 0.0, 0.0, 1.0
            else:
                norm = max(norm, 1e-300)
                for k in range(3):
                    axis[o, k] /= norm
        hx, hy = (1.0, 0.0) if abs(axis[o, 0]) < 0.9 else (0.0, 1.0)
        ax, ay, az = axis[o, 0], axis[o, 1], axis[o, 2]
        cx, cy, cz = ay * 0.0 - az * hy, az * hx - ax * 0.0, ax * hy - ay * hx  # axis × (hx, hy, 0)
        norm = np.sqrt(cx * cx + cy * cy + cz * cz)
        cx, cy, cz = cx / norm, cy / norm, cz / norm
        e1[o, 0], e1[o, 1], e1[o, 2] = cx, cy, cz
        e2[o, 0], e2[o, 1], e2[o, 2] = ay * cz - az * cy, az * cx - ax * cz, ax * cy - ay * cx
    return axis, origin, e1, e2


@_jit
def wedge_planes(axis, origin, e1, e2, bounds, light):
    """``cull.wedge_planes_reference`` (the definition) in its arithmetic: (O, 4, 4) half-spaces."""
    count = axis.shape[0]
    planes = np.empty((count, 4, 4))
    for o in range(count):
        for side in range(2):
            e = e1[o] if side == 0 else e2[o]
            low, high = bounds[o, 2 * side], bounds[o, 2 * side + 1]
            for sign in range(2):
                row = planes[o, 2 * side + sign]
                if light[3] == 0.0:
                    for k in range(3):
                        row[k] = e[k] if sign == 0 else -e[k]
                    row[3] = high if sign == 0 else -low
                else:
                    for k in range(3):
                        row[k] = e[k] - high * axis[o, k] if sign == 0 else low * axis[o, k] - e[k]
                    row[3] = row[0] * origin[o, 0] + row[1] * origin[o, 1] + row[2] * origin[o, 2]
    return planes


@_parallel
def caster_wedges(boxes, vertices, objects, light, measured, object_bounds, ruled_out, clamp_cosine):
    """``cull.caster_wedges`` in one call: each caster's frame (``wedge_frames`` of its box), the pass over
    the vertices below, and the wedge's planes (``wedge_planes``): (axis, origin, planes, usable — a point
    light's widest cosine over ``clamp_cosine`` —, widest, own, steepest, inverse_cosines). One call
    instead of three and the numpy between them: ~5 µs a light on icosphere(6) + floor.

    The pass: per object, in one pass over the vertices: (the smallest cosine between a vertex's direction from
    the light and the object's axis (1 for a directional light); the low/high of its vertices' footprint
    coordinates along e1 and e2 — divided by the depth along the axis for a point light); and for the
    ``measured`` objects their clamp extents (O, 7) three times: per candidate normal (``cull.clamp_normals``)
    the largest n · v, the smallest cosine between an extrusion ray and n, and the sum of 1 / that cosine
    over the vertices; (-inf, inf, 0) where not measured. The sums for -x, -y, -z are those for +x, +y, +z
    negated; under a point light they are 0 for a pair of axis normals that the object's bounds rule out
    (``cull.axis_pairs_possible``, ``ruled_out`` its cosine: neither is usable), whose divisions are skipped.
    For the six axis normals the largest n · v is a bound of the object (``object_bounds`` (O, 2, 3): lowest
    and highest coordinates), read rather than recomputed. Minima and maxima per vertex chunk, then over
    the chunks: the same values in any order; within a chunk, a run of one object's vertices keeps its
    sums and bounds in registers (17% faster on icosphere(6) than updating them in memory per vertex).
    A run goes in blocks of ``_BLOCK`` vertices: first each vertex's values into the block's rows — for a
    point light in loops without a reduction over contiguous rows, which the compiler vectorises (its
    square root and up to six divisions a vertex are most of the work: 3.8 -> 2.9 ms on icosphere(8)'s 655k
    vertices; 1 / slant as the length times the footprint's 1 / depth, a division fewer, took 183 -> 173 µs
    on icosphere(6), but broke the exact tie between the axis normal and an axis normal it equals, which
    the choice resolves by its order) —, then the reductions over them in vertex order, as before: the
    same sums, bit for bit; each kind (bounds, cosines, the largest n · v, sums) in a loop of its own, so
    that no loop carries a branch.
    Reference: ``cull.wedge_footprints_reference``."""
    axis, origin, e1, e2 = wedge_frames(boxes, light)
    count = origin.shape[0]
    point_light = light[3] != 0.0
    widest = np.ones((_CHUNKS, count))
    bounds = np.empty((_CHUNKS, count, 4))
    bounds[:, :, 0] = np.inf
    bounds[:, :, 1] = -np.inf
    bounds[:, :, 2] = np.inf
    bounds[:, :, 3] = -np.inf
    own = np.full((_CHUNKS, count, 7), -np.inf)
    steepest = np.full((_CHUNKS, count, 7), np.inf)
    inverse = np.zeros((_CHUNKS, count, 4))
    for chunk in numba.prange(_CHUNKS):
        dx, dy, dz = _away(light)
        # per vertex of a block: slant, rx, ry, rz, first, second, and the four inverses (1 / the cosines)
        block = np.empty((10, _BLOCK))
        divides = np.empty(3, np.bool_)
        if not point_light:  # rows 1-3 and 7-9 are the same for every vertex, rows 0 and 6 for every object
            for i in range(_BLOCK):
                block[1, i], block[2, i], block[3, i] = dx, dy, dz
                block[7, i] = _inverse(dx)
                block[8, i] = _inverse(dy)
                block[9, i] = _inverse(dz)
        v, stop = _chunk(chunk, vertices.shape[0])
        while v < stop:
            o, end = objects[v], v
            while end < stop and objects[end] == o:
                end += 1
            ox, oy, oz, a0, a1, a2 = origin[o, 0], origin[o, 1], origin[o, 2], axis[o, 0], axis[o, 1], axis[o, 2]
            f0, f1, f2 = e1[o, 0], e1[o, 1], e1[o, 2]
            s0, s1, s2 = e2[o, 0], e2[o, 1], e2[o, 2]
            cosine = widest[chunk, o]
            b0, b1, b2, b3 = bounds[chunk, o, 0], bounds[chunk, o, 1], bounds[chunk, o, 2], bounds[chunk, o, 3]
            h0 = own[chunk, o, 0]
            l0, l1, l2, l3 = steepest[chunk, o, 0], steepest[chunk, o, 1], steepest[chunk, o, 2], steepest[chunk, o, 3]
            l4, l5, l6 = steepest[chunk, o, 4], steepest[chunk, o, 5], steepest[chunk, o, 6]
            u0, u1, u2, u3 = inverse[chunk, o, 0], inverse[chunk, o, 1], inverse[chunk, o, 2], inverse[chunk, o, 3]
            keep = measured[o]
            summed_per_vertex = point_light and keep  # a directional light's 1 / r_k are the chunk's constants
            for k in range(3):  # which of those 1 / r_k this run needs: the sums of the possible pairs
                divides[k] = summed_per_vertex and _axis_pair_possible(object_bounds, o, k, light, ruled_out)
                if summed_per_vertex and not divides[k]:  # the row stays zero for the run: the sum stays 0
                    block[7 + k, :] = 0.0
            if not point_light:
                slant = dx * a0 + dy * a1 + dz * a2
                for i in range(_BLOCK):
                    block[0, i] = slant
                    block[6, i] = _inverse(slant)
            for start in range(v, end, _BLOCK):
                size = min(_BLOCK, end - start)
                if point_light:
                    for i in range(size):  # the block's offsets from the origin, coordinate by coordinate
                        w = start + i
                        block[0, i], block[1, i], block[2, i] = (vertices[w, 0] - ox, vertices[w, 1] - oy,
                                                                 vertices[w, 2] - oz)
                    for i in range(size):  # no reduction, contiguous rows: vectorised (the reference's arithmetic)
                        qx, qy, qz = block[0, i], block[1, i], block[2, i]
                        depth = qx * a0 + qy * a1 + qz * a2
                        length = np.sqrt(qx * qx + qy * qy + qz * qz)
                        per_length = 1.0 / (length if length > 1e-300 else 1e-300)
                        per_depth = 1.0 / depth if depth > 0 else 1.0
                        rx, ry, rz = qx * per_length, qy * per_length, qz * per_length
                        slant = depth * per_length
                        block[4, i] = (qx * f0 + qy * f1 + qz * f2) * per_depth
                        block[5, i] = (qx * s0 + qy * s1 + qz * s2) * per_depth
                        block[0, i], block[1, i], block[2, i], block[3, i] = slant, rx, ry, rz
                        block[6, i] = _inverse(slant)
                    for k in range(3):  # each pair's divisions in a vectorised loop of their own, if needed
                        if divides[k]:
                            for i in range(size):
                                block[7 + k, i] = _inverse(block[1 + k, i])
                else:
                    for i in range(size):  # one direction: only the footprint coordinates change
                        w = start + i
                        qx, qy, qz = vertices[w, 0] - ox, vertices[w, 1] - oy, vertices[w, 2] - oz
                        block[4, i] = qx * f0 + qy * f1 + qz * f2
                        block[5, i] = qx * s0 + qy * s1 + qz * s2
                # The reductions, each quantity in vertex order, each kind in a loop of its own (no branch inside).
                for i in range(size):
                    first, second = block[4, i], block[5, i]
                    b0, b1, b2, b3 = min(b0, first), max(b1, first), min(b2, second), max(b3, second)
                if point_light:
                    for i in range(size):
                        cosine = min(cosine, block[0, i])
                if keep:
                    for i in range(size):
                        slant, rx, ry, rz = block[0, i], block[1, i], block[2, i], block[3, i]
                        l0, l1, l2, l3 = min(l0, slant), min(l1, rx), min(l2, ry), min(l3, rz)
                        l4, l5, l6 = min(l4, -rx), min(l5, -ry), min(l6, -rz)
                    for i in range(size):
                        w = start + i
                        h0 = max(h0, vertices[w, 0] * a0 + vertices[w, 1] * a1 + vertices[w, 2] * a2)
                    for i in range(size):
                        u0 += block[6, i]
                        u1 += block[7, i]
                        u2 += block[8, i]
                        u3 += block[9, i]
            widest[chunk, o] = cosine
            bounds[chunk, o, 0], bounds[chunk, o, 1], bounds[chunk, o, 2], bounds[chunk, o, 3] = b0, b1, b2, b3
            if keep:
                own[chunk, o, 0] = h0
                steepest[chunk, o, 0], steepest[chunk, o, 1], steepest[chunk, o, 2] = l0, l1, l2
                steepest[chunk, o, 3], steepest[chunk, o, 4] = l3, l4
                steepest[chunk, o, 5], steepest[chunk, o, 6] = l5, l6
                inverse[chunk, o, 0], inverse[chunk, o, 1], inverse[chunk, o, 2], inverse[chunk, o, 3] = u0, u1, u2, u3
            v = end
    smallest, extent, largest, steepest_ray = widest[0].copy(), bounds[0].copy(), own[0].copy(), steepest[0].copy()
    summed = inverse[0].copy()
    for chunk in range(1, _CHUNKS):  # loops, not np.minimum: a ufunc here would be compiled as parallel again
        for o in range(count):
            smallest[o] = min(smallest[o], widest[chunk, o])
            for k in range(4):
                extent[o, k] = max(extent[o, k], bounds[chunk, o, k]) if k % 2 else min(extent[o, k],
                                                                                       bounds[chunk, o, k])
                summed[o, k] += inverse[chunk, o, k]
            for k in range(7):
                largest[o, k] = max(largest[o, k], own[chunk, o, k])
                steepest_ray[o, k] = min(steepest_ray[o, k], steepest[chunk, o, k])
    inverse_cosines = np.empty((count, 7))
    for o in range(count):
        inverse_cosines[o, 0] = summed[o, 0]
        for k in range(3):
            inverse_cosines[o, 1 + k], inverse_cosines[o, 4 + k] = summed[o, 1 + k], -summed[o, 1 + k]
    for o in range(count):
        if measured[o]:
            for k in range(3):
                largest[o, 1 + k], largest[o, 4 + k] = object_bounds[o, 1, k], -object_bounds[o, 0, k]
    usable = np.ones(count, np.bool_)
    if point_light:
        for o in range(count):
            usable[o] = smallest[o] > clamp_cosine
    planes = wedge_planes(axis, origin, e1, e2, extent, light)
    return axis, origin, planes, usable, smallest, largest, steepest_ray, inverse_cosines


@_parallel(items=lambda casting, face_order, run_starts, object_runs: object_runs.shape[0] - 1)
def objects_casting(casting, face_order, run_starts, object_runs):
    """(O,) bool: the objects with at least one casting triangle (``casting`` (F,) bool), their triangles
    read object by object in the runs of ``cull.FaceRuns`` (``face_order`` empty: the identity) up to the
    first that casts — usually one of the first few: an object is rarely all in its own shadow. Reference:
    ``cull.objects_casting_reference``."""
    count = object_runs.shape[0] - 1
    found = np.zeros(count, np.bool_)
    for o in numba.prange(count):
        for r in range(run_starts[object_runs[o]], run_starts[object_runs[o + 1]]):
            if casting[face_order[r] if face_order.shape[0] else r]:
                found[o] = True
                break
    return found


#: The triples of wedge planes (rows 6–9) that meet in the wedge's corners.
_WEDGE_TRIPLES = np.array([[7, 8, 9], [6, 8, 9], [6, 7, 9], [6, 7, 8]])


@_jit
def _solve3(planes, i, j, m):
    """(regular, x, y, z): where the planes i, j, m of ``planes`` (H, 4) (g · x = h) meet, by Cramer's rule;
    regular as the reference has it (|det| > 1e-12 × the largest coefficient cubed)."""
    a0, a1, a2, b0 = planes[i, 0], planes[i, 1], planes[i, 2], planes[i, 3]
    c0, c1, c2, b1 = planes[j, 0], planes[j, 1], planes[j, 2], planes[j, 3]
    e0, e1, e2, b2 = planes[m, 0], planes[m, 1], planes[m, 2], planes[m, 3]
    largest = max(abs(a0), abs(a1), abs(a2), abs(c0), abs(c1), abs(c2), abs(e0), abs(e1), abs(e2))
    m0, m1, m2 = c1 * e2 - c2 * e1, c2 * e0 - c0 * e2, c0 * e1 - c1 * e0
    determinant = a0 * m0 + a1 * m1 + a2 * m2
    if not abs(determinant) > 1e-12 * largest ** 3:
        return False, 0.0, 0.0, 0.0
    # x = (b0 (c × e) + b1 (e × a) + b2 (a × c)) / det
    x = (b0 * m0 + b1 * (e1 * a2 - e2 * a1) + b2 * (a1 * c2 - a2 * c1)) / determinant
    y = (b0 * m1 + b1 * (e2 * a0 - e0 * a2) + b2 * (a2 * c0 - a0 * c2)) / determinant
    z = (b0 * m2 + b1 * (e0 * a1 - e1 * a0) + b2 * (a0 * c1 - a1 * c0)) / determinant
    return True, x, y, z


@_inlined
def _wedge_depth(planes, h, point):
    """g · point - c for the half-space row h of ``planes`` (g · x <= c): positive outside it."""
    return planes[h, 0] * point[0] + planes[h, 1] * point[1] + planes[h, 2] * point[2] - planes[h, 3]


@_inlined
def _in_wedge(planes, point, slack):
    """Whether ``point`` is within ``slack`` of the four wedge half-spaces, rows 6–9 of ``planes``."""
    for h in range(6, 10):
        if _wedge_depth(planes, h, point) > slack:
            return False
    return True


@_inlined
def _in_box(bounds, point, slack, skip):
    """Whether ``point`` is within ``slack`` of the box ``bounds`` (2, 3: low, high) along every axis but
    ``skip``."""
    for k in range(3):
        if k != skip and (point[k] - bounds[1, k] > slack or bounds[0, k] - point[k] > slack):
            return False
    return True


@_inlined
def _visit(result, axis, point):
    """Widen the extents ``result`` (2, 4: the largest, then the smallest, of the objectives) to the
    polytope vertex ``point``. The objectives are the caster's ``axis`` (1, 3) · x, then x, y and z: of the
    clamp normals (``cull.clamp_normals``) the axis directions' values are the coordinates, and those of
    -x, -y, -z are the negated extents of x, y, z (``reach_extents`` fills them in at the end)."""
    value = axis[0, 0] * point[0] + axis[0, 1] * point[1] + axis[0, 2] * point[2]
    result[0, 0] = max(result[0, 0], value)
    result[1, 0] = min(result[1, 0], value)
    for k in range(3):
        result[0, 1 + k] = max(result[0, 1 + k], point[k])
        result[1, 1 + k] = min(result[1, 1 + k], point[k])


@_inlined
def _widens(largest, largest_row, smallest, smallest_row, axis, low, high):
    """Whether some point of the box ``low``–``high`` lies beyond the extents ``largest[largest_row]`` /
    ``smallest[smallest_row]`` (4 objectives each, ``_visit``'s) along one of the objectives."""
    top, bottom = _box_support(axis, 0, low, high)
    if top > largest[largest_row, 0] or bottom < smallest[smallest_row, 0]:
        return True
    for k in range(3):
        if high[k] > largest[largest_row, 1 + k] or low[k] < smallest[smallest_row, 1 + k]:
            return True
    return False


@_inlined
def _one_side(depths, c0, c1, c2, c3, h, margins):
    """Whether the box corners c0–c3 (indices into ``depths`` (8, 4): each corner's g · x - h per wedge plane)
    all lie on one side of wedge plane 6 + h, farther than ``margins[h]`` from it."""
    m = margins[h]
    d0, d1, d2, d3 = depths[c0, h], depths[c1, h], depths[c2, h], depths[c3, h]
    return (d0 > m and d1 > m and d2 > m and d3 > m) or (d0 < -m and d1 < -m and d2 < -m and d3 < -m)


@_jit
def _corner_vertices(planes, axis, slack, result, point, bounds, depths, margins, any_only):
    """The box's 8 corners within ``slack`` of the wedge (``planes`` as in ``_box_wedge_vertices``), each
    widening ``result`` (``_visit``: the objectives of the caster's ``axis``) unless ``any_only``; keeps each
    corner's depth beyond each wedge plane in ``depths`` (8, 4) and the box's bounds in ``bounds`` (2, 3). Returns
    (found, complete): complete where no other vertex can change the answer — with ``any_only``, one was
    found; a box whose corners all lie inside every wedge plane by more than ``margins`` has its corners
    for vertices (the enumeration's own answer); and where, for every objective, the corner that is best
    over the whole box is a vertex, no other vertex does better than the box itself (exact, where the
    enumeration could still accept a vertex up to ``slack`` outside the box, its rounding allowance; a
    caster's own box usually ends so: 147 of the 199 on the 200-object level under its first point
    light)."""
    low, high = bounds[0], bounds[1]
    for k in range(3):
        low[k], high[k] = -planes[3 + k, 3], planes[k, 3]
    found = False
    inside = True  # every corner deep inside every wedge plane
    for corner in range(8):  # three box planes
        for k in range(3):
            point[k] = high[k] if (corner >> k) & 1 else low[k]
        feasible = True  # _in_wedge, keeping the depths
        for h in range(4):
            depths[corner, h] = _wedge_depth(planes, 6 + h, point)
            feasible = feasible and not depths[corner, h] > slack
            inside = inside and depths[corner, h] < -margins[h]
        if feasible:
            found = True
            if any_only:
                return True, True
            _visit(result, axis, point)
    if inside:
        return found, True
    if found:  # complete unless the box reaches beyond the corners found; else every best corner is a vertex
        return True, not _widens(result, 0, result, 1, axis, low, high)
    return False, False


@_jit
def _apex_vertices(planes, apexes, apex_found, axis, slack, result, point, bounds, any_only):
    """The wedge's own corners (``apexes`` where ``apex_found``: three of its planes meet) within ``slack``
    of the box ``bounds`` (2, 3) and of the fourth plane: whether there is one; each widens ``result``
    (``_visit``), or with ``any_only`` the first ends the search."""
    found = False
    for t in range(4):
        if apex_found[t]:
            for k in range(3):
                point[k] = apexes[t, k]
            if _in_box(bounds, point, slack, -1) and _in_wedge(planes, point, slack):
                found = True
                if any_only:
                    return True
                _visit(result, axis, point)
    return found


@_jit
def _box_wedge_vertices(planes, apexes, apex_found, axis, slack, result, point, bounds, depths, margins,
                        any_only):
    """The vertices of (box ∩ wedge): ``planes`` (10, 4) are the box's six half-spaces (x_k <= high_k, then
    -x_k <= -low_k) and the wedge's four, all pushed out already. Every vertex where three planes meet —
    the box's 8 corners (``_corner_vertices``), its 12 edges against each wedge plane, its 6 faces against
    each line of two wedge planes, the wedge's own 4 corners (``apexes``, found once per caster) — kept
    when regular and within ``slack`` of every half-space: the enumeration of ``cull.farthest_extents``
    (the reference), each kind solved in the few operations its unit box rows leave. With ``any_only``,
    returns at the first vertex; else widens ``result`` (``_visit``: the objectives of the caster's
    ``axis``) at each. Returns whether there is one.

    A vertex on wedge plane w lies within the slack of the box only if the box's corners are not all on
    one side of w, farther than ``margins`` (4, per plane: 4 slack |g|_1, more than the slack can move
    g · x over): an edge whose two ends, a face whose four corners, lie so have no vertex on w. Those are
    skipped, with the same answers.
    ``point`` (3,), ``bounds`` (2, 3) and ``depths`` (8, 4) are the caller's scratch, and shared arrays are
    indexed, not sliced: in a thread, each allocation or view of a shared array is a lock or an atomic
    reference count that the other threads contend for."""
    found, complete = _corner_vertices(planes, axis, slack, result, point, bounds, depths, margins, any_only)
    if complete:
        return found
    low, high = bounds[0], bounds[1]
    for a in range(3):  # two box planes (an edge along axis a) and a wedge plane
        b, c = (a + 1) % 3, (a + 2) % 3
        for side in range(4):
            point[b] = high[b] if side & 1 else low[b]
            point[c] = high[c] if side & 2 else low[c]
            start = ((side & 1) << b) | (((side >> 1) & 1) << c)  # the edge's two corners
            end = start | (1 << a)
            for w in range(6, 10):
                if _one_side(depths, start, end, start, end, w - 6, margins):
                    continue
                largest = max(1.0, abs(planes[w, 0]), abs(planes[w, 1]), abs(planes[w, 2]))
                if not abs(planes[w, a]) > 1e-12 * largest ** 3:
                    continue
                point[a] = (planes[w, 3] - planes[w, b] * point[b] - planes[w, c] * point[c]) / planes[w, a]
                if _in_box(bounds, point, slack, -1) and _in_wedge(planes, point, slack):
                    found = True
                    if any_only:
                        return True
                    _visit(result, axis, point)
    for a in range(3):  # a box plane (x_a at a bound) and two wedge planes
        b, c = (a + 1) % 3, (a + 2) % 3
        for side in range(2):
            point[a] = high[a] if side else low[a]
            c0 = side << a  # the face's four corners
            c1, c2, c3 = c0 | (1 << b), c0 | (1 << c), c0 | (1 << b) | (1 << c)
            for p in range(6, 10):
                if _one_side(depths, c0, c1, c2, c3, p - 6, margins):
                    continue
                for q in range(p + 1, 10):
                    if _one_side(depths, c0, c1, c2, c3, q - 6, margins):
                        continue
                    largest = max(1.0, abs(planes[p, 0]), abs(planes[p, 1]), abs(planes[p, 2]), abs(planes[q, 0]),
                                  abs(planes[q, 1]), abs(planes[q, 2]))
                    determinant = planes[p, b] * planes[q, c] - planes[p, c] * planes[q, b]  # ± det of (e_a, g, h)
                    if not abs(determinant) > 1e-12 * largest ** 3:
                        continue
                    rg, rh = planes[p, 3] - planes[p, a] * point[a], planes[q, 3] - planes[q, a] * point[a]
                    point[b] = (rg * planes[q, c] - planes[p, c] * rh) / determinant
                    point[c] = (planes[p, b] * rh - rg * planes[q, b]) / determinant
                    if _in_box(bounds, point, slack, a) and _in_wedge(planes, point, slack):
                        found = True
                        if any_only:
                            return True
                        _visit(result, axis, point)
    return _apex_vertices(planes, apexes, apex_found, axis, slack, result, point, bounds, any_only) or found


@_jit
def _wedge_lines(planes, lines, limits, slack):
    """The lines where the wedge's planes (rows 6–9 of ``planes``, pushed out) meet two by two, for
    ``_clipped_vertices``: per pair p < q, a point on both planes and their direction g_p × g_q (``lines``
    (6, 6)), and the part of the line inside the other two planes, as the line's parameters from and to
    (``limits`` (6, 2); from > to where no part is). Pairs of exactly parallel planes (a prism's opposite
    sides) have no line and are left empty. Returns False where a line's point misses its two planes by
    more than a tenth of ``slack``: two nearly parallel planes (the opposite sides of a point light's
    thin wedge: the point's error grows as 1 / width², 7e-7 at a width of 1e-4 on a scene of size 10)
    make it ill-conditioned, and the caster's pairs are then enumerated instead."""
    pair = 0
    for p in range(6, 10):
        for q in range(p + 1, 10):
            gx, gy, gz, hp = planes[p, 0], planes[p, 1], planes[p, 2], planes[p, 3]
            kx, ky, kz, hq = planes[q, 0], planes[q, 1], planes[q, 2], planes[q, 3]
            dx, dy, dz = gy * kz - gz * ky, gz * kx - gx * kz, gx * ky - gy * kx
            dd = dx * dx + dy * dy + dz * dz
            gg, kk, gk = gx * gx + gy * gy + gz * gz, kx * kx + ky * ky + kz * kz, gx * kx + gy * ky + gz * kz
            limits[pair, 0], limits[pair, 1] = 1.0, 0.0
            if dd == 0.0:
                pair += 1
                continue
            a, b = (hp * kk - hq * gk) / dd, (hq * gg - hp * gk) / dd  # a g + b k is on both planes
            px, py, pz = a * gx + b * kx, a * gy + b * ky, a * gz + b * kz
            if not (abs(gx * px + gy * py + gz * pz - hp) <= 0.1 * slack
                    and abs(kx * px + ky * py + kz * pz - hq) <= 0.1 * slack):
                return False  # (a nan, from a dd that underflows, fails too)
            lines[pair, 0], lines[pair, 1], lines[pair, 2] = px, py, pz
            lines[pair, 3], lines[pair, 4], lines[pair, 5] = dx, dy, dz
            start, stop = -np.inf, np.inf
            for r in range(6, 10):
                if r == p or r == q:
                    continue
                offset = (planes[r, 0] * lines[pair, 0] + planes[r, 1] * lines[pair, 1]
                          + planes[r, 2] * lines[pair, 2] - planes[r, 3])
                slope = planes[r, 0] * dx + planes[r, 1] * dy + planes[r, 2] * dz
                if slope > 0.0:
                    stop = min(stop, -offset / slope)
                elif slope < 0.0:
                    start = max(start, -offset / slope)
                elif offset > 0.0:
                    start, stop = 1.0, 0.0
            limits[pair, 0], limits[pair, 1] = start, stop
            pair += 1
    return True


@_jit
def _clipped_vertices(planes, apexes, apex_found, lines, limits, axis, slack, result, point, bounds, depths,
                      margins):
    """(box ∩ wedge)'s vertices by clipping instead of by enumerating triples of planes: the box's corners within
    ``slack`` of the wedge (``_corner_vertices``, with its shortcuts and ``margins``), its 12 edges clipped to the
    wedge's four planes (the ends inside an edge lie on a wedge plane), and the wedge's lines (``_wedge_lines``:
    each already cut to the part inside the wedge) clipped to the box (their ends lie on a box face, or are the
    wedge's own corners). Every vertex of the polytope is one of those: where three box planes, two and a wedge
    plane, one and two wedge planes, or three wedge planes meet. Widens ``result`` over the objectives of the
    caster's ``axis`` (``_visit``) at each, and returns whether there was one; where there is none the caller
    enumerates, so that a box the wedge only touches within the slack is decided as the enumeration decides it. A
    few operations per candidate where the enumeration solves and checks ten planes. The points are the polytope's
    vertices to rounding, besides the box's corners and the wedge's own corners (``apexes``), taken within the slack
    as the enumeration takes them (near the light of a thin wedge, a corner of three planes can lie within the slack
    of the fourth yet far from the polytope: 4.7e-5 on zdm2, whose slack is 3e-6); the enumeration also takes edge
    and face points up to the slack outside, so the extents lie between the polytope's and the enumeration's, to
    rounding. ``bounds`` (2, 3) and ``depths`` (8, 4) are scratch, and the box is ``planes``' rows 0–5."""
    found, complete = _corner_vertices(planes, axis, slack, result, point, bounds, depths, margins, False)
    if complete:
        return found
    found = _apex_vertices(planes, apexes, apex_found, axis, slack, result, point, bounds, False) or found
    for a in range(3):  # an edge along axis a, from its low corner c0 to its high corner c1
        b, c = (a + 1) % 3, (a + 2) % 3
        low, high = -planes[3 + a, 3], planes[a, 3]
        for side in range(4):
            c0 = ((side & 1) << b) | (((side >> 1) & 1) << c)
            c1 = c0 | (1 << a)
            start, stop = 0.0, 1.0
            for h in range(4):
                d0, d1 = depths[c0, h], depths[c1, h]
                if d0 > 0.0 and d1 > 0.0:
                    start = 2.0
                    break
                if d0 > 0.0:
                    start = max(start, d0 / (d0 - d1))
                elif d1 > 0.0:
                    stop = min(stop, d0 / (d0 - d1))
            if not start <= stop:
                continue
            point[b] = planes[b, 3] if side & 1 else -planes[3 + b, 3]
            point[c] = planes[c, 3] if side & 2 else -planes[3 + c, 3]
            for t in (start, stop):
                if 0.0 < t < 1.0:
                    point[a] = low + t * (high - low)
                    found = True
                    _visit(result, axis, point)
    for pair in range(6):
        start, stop = limits[pair, 0], limits[pair, 1]
        for k in range(3):
            if not start <= stop:
                break
            origin, direction = lines[pair, k], lines[pair, 3 + k]
            low, high = -planes[3 + k, 3], planes[k, 3]
            if direction == 0.0:
                if origin < low or origin > high:
                    start = np.inf
            else:
                enter, leave = (low - origin) / direction, (high - origin) / direction
                if enter > leave:
                    enter, leave = leave, enter
                start, stop = max(start, enter), min(stop, leave)
        if not start <= stop:
            continue
        for t in (start, stop):
            for k in range(3):
                point[k] = lines[pair, k] + t * lines[pair, 3 + k]
            found = True
            _visit(result, axis, point)
    return found


@_inlined
def _box_support(n, row, low, high):
    """(largest, smallest) of n · x over the box ``low``–``high``, n the first three numbers of ``n[row]``
    ((R, >= 3); indexed, not sliced: see ``_box_wedge_vertices``)."""
    largest = smallest = 0.0
    for k in range(3):
        if n[row, k] > 0:
            largest += n[row, k] * high[k]
            smallest += n[row, k] * low[k]
        else:
            largest += n[row, k] * low[k]
            smallest += n[row, k] * high[k]
    return largest, smallest


@_parallel(items=lambda pairs, runs, *rest: runs.shape[0] - 1)  # the casters with pairs: what its threads share
def reach_extents(pairs, runs, boxes, wedge_planes, axes, scale, rough, usable, receivers):
    """The compiled ``cull.reach_and_extents`` after its pairs: for each (caster i, receiver j) pair,
    whether the caster's wedge meets the receiver's box, and per caster the largest and smallest n · x over
    (wedge ∩ box) of its pairs' boxes for each of its 7 clamp normals (``cull.clamp_normals`` of its
    wedge's depth axis, ``axes`` (O, 3)): (farthest (O, 7), nearest (O, 7), reaching (O,) bool: a pair of
    the caster's met, and the boxes each caster may meet as lists — offsets (O + 1,) into boxes (M,) int32,
    ``reach.Reach``'s), -inf / inf for a caster without such a pair. A caster without a wedge (``usable``
    False) may reach what its rough reach says (``rough`` (O, O): its row's boxes are its list; it reaches
    if that holds a ``receivers`` box) and anything along any normal (inf / -inf).
    The 10 half-spaces of a pair are those of ``cull.farthest_extents`` (the box's six, the wedge's four,
    each pushed out by 1e-9 ``scale``); the pairs come caster by caster, ``runs`` (R + 1,) cutting them into
    one run per caster, each reduced by one thread.

    A pair's programme is solved by listing the vertices of (wedge ∩ box), after three shortcuts. Every
    vertex the enumeration can accept lies in the box widened by ``margin`` (its push plus the feasibility
    slack, and a hair more for rounding), so a pair whose widened box lies beyond one wedge plane (by more
    than the slack) meets nothing; a pair whose widened box cannot move its caster's extents past the
    values already found needs only whether it meets, which the first vertex found answers; and the box's
    corners may settle the rest (``_corner_vertices``). The vertices are then found by clipping the box's
    edges to the wedge and the wedge's edges to the box (``_clipped_vertices``), and only where that finds
    none by enumerating every triple of planes within the slack (``_box_wedge_vertices``, the reference's
    method), so that which pairs meet is the reference's answer, and the extents lie between the
    polytope's own and the reference's (which takes points up to the slack outside it), to rounding. In one
    process on the same pairs, one thread, clipping took zdm2's point light from 2.3 to 1.1 ms and the
    200-object level's from 0.6-0.8 to 0.27 ms. The programmes track four objectives (``_visit``), the
    axis and x, y, z, and -x, -y, -z are theirs negated: on the 200-object level's pairs, 336 -> 289 µs a
    light against seven dot products a vertex, with the same bits."""
    casters = axes.shape[0]
    reaching = np.zeros(casters, np.bool_)
    met = np.zeros(pairs.shape[0], np.bool_)
    farthest = np.full((casters, 4), -np.inf)  # the four objectives of ``_visit``
    nearest = np.full((casters, 4), np.inf)
    inflate, slack = 1e-9 * scale, 2e-9 * scale
    margin = inflate + slack + 1e-9 * scale
    for chunk in numba.prange(_CHUNKS):  # a chunk of runs, its scratch allocated once: see _box_wedge_vertices
        planes = np.empty((10, 4))
        extents = np.empty((2, 4))
        low, high, point, bounds = np.empty(3), np.empty(3), np.empty(3), np.empty((2, 3))
        depths, margins = np.empty((8, 4)), np.empty(4)
        apexes, apex_found = np.empty((4, 3)), np.zeros(4, np.bool_)
        axis = np.empty((1, 3))  # this thread's own copy of the caster's
        lines, limits = np.empty((6, 6)), np.empty((6, 2))
        for k in range(3):  # the box's six normals: x_k <= high_k, then -x_k <= -low_k
            for m in range(3):
                planes[k, m] = 1.0 if m == k else 0.0
                planes[3 + k, m] = -1.0 if m == k else 0.0
        for run in range(*_chunk(chunk, runs.shape[0] - 1)):
            i = pairs[runs[run], 0]
            axis[0, 0], axis[0, 1], axis[0, 2] = axes[i, 0], axes[i, 1], axes[i, 2]
            for h in range(4):
                g0, g1, g2 = wedge_planes[i, h, 0], wedge_planes[i, h, 1], wedge_planes[i, h, 2]
                g3 = wedge_planes[i, h, 3]
                planes[6 + h, 0], planes[6 + h, 1], planes[6 + h, 2] = g0, g1, g2
                planes[6 + h, 3] = g3 + inflate * np.sqrt(g0 * g0 + g1 * g1 + g2 * g2)
                margins[h] = 4 * slack * (abs(g0) + abs(g1) + abs(g2))
            for t in range(4):  # the wedge's own corners: the planes other than 6 + t
                i0, i1, i2 = _WEDGE_TRIPLES[t, 0], _WEDGE_TRIPLES[t, 1], _WEDGE_TRIPLES[t, 2]
                apex_found[t], apexes[t, 0], apexes[t, 1], apexes[t, 2] = _solve3(planes, i0, i1, i2)
            clippable = _wedge_lines(planes, lines, limits, slack)
            for p in range(runs[run], runs[run + 1]):
                j = pairs[p, 1]
                for k in range(3):
                    low[k], high[k] = boxes[j, 0, k] - margin, boxes[j, 1, k] + margin
                separated = False
                for h in range(6, 10):
                    if _box_support(planes, h, low, high)[1] - planes[h, 3] > 2 * slack:
                        separated = True
                if separated:
                    continue
                bounded = not _widens(farthest, i, nearest, i, axis, low, high)
                for k in range(3):  # the box's offsets (its normals are the chunk's: set once)
                    planes[k, 3] = boxes[j, 1, k] + inflate
                    planes[3 + k, 3] = -boxes[j, 0, k] + inflate
                if bounded:
                    if _box_wedge_vertices(planes, apexes, apex_found, axis, slack, extents, point, bounds, depths,
                                           margins, True):
                        met[p] = reaching[i] = True  # caster i is this thread's alone
                    continue
                for k in range(4):
                    extents[0, k], extents[1, k] = -np.inf, np.inf
                clipped = clippable and _clipped_vertices(planes, apexes, apex_found, lines, limits, axis, slack,
                                                          extents, point, bounds, depths, margins)
                if clipped or _box_wedge_vertices(planes, apexes, apex_found, axis, slack, extents, point, bounds,
                                                  depths, margins, False):
                    met[p] = reaching[i] = True
                    for k in range(4):
                        farthest[i, k] = max(farthest[i, k], extents[0, k])
                        nearest[i, k] = min(nearest[i, k], extents[1, k])
    largest, smallest = np.empty((casters, 7)), np.empty((casters, 7))  # per clamp normal
    for i in range(casters):
        for k in range(4):
            largest[i, k], smallest[i, k] = farthest[i, k], nearest[i, k]
        for k in range(1, 4):  # -x, -y, -z
            largest[i, 3 + k], smallest[i, 3 + k] = -nearest[i, k], -farthest[i, k]
    offsets = np.zeros(casters + 1, np.int64)  # the lists: the pairs met, in their (caster, box) order
    for p in range(pairs.shape[0]):
        offsets[pairs[p, 0] + 1] += met[p]
    for i in range(casters):  # no wedge: its pairs were not listed; its rough row is its list
        if not usable[i]:
            for j in range(casters):
                reaching[i] = reaching[i] or (rough[i, j] and receivers[j])
                offsets[i + 1] += rough[i, j]
            for k in range(7):
                largest[i, k], smallest[i, k] = np.inf, -np.inf
    for i in range(casters):
        offsets[i + 1] += offsets[i]
    boxes = np.empty(offsets[casters], np.int32)
    at = offsets[:-1].copy()  # where each caster's next box goes
    for p in range(pairs.shape[0]):
        if met[p]:
            i = pairs[p, 0]
            boxes[at[i]] = pairs[p, 1]
            at[i] += 1
    for i in range(casters):
        if not usable[i]:
            for j in range(casters):
                if rough[i, j]:
                    boxes[at[i]] = j
                    at[i] += 1
    return largest, smallest, reaching, offsets, boxes


@_jit
def clamp_choice(alive, reaching, own, steepest, farthest, nearest, inverse_cosines, wedge_usable, axes, cos_limit):
    """``cull.clamp_planes`` (the numpy reference) caster by caster, in its arithmetic: (far planes (O, 4),
    near planes (O, 4), how many of each are set) of the normal with the shortest total extrusion among the
    usable ones, normal k of caster o being ``cull.clamp_normals``' (its axis ``axes[o]``, then +x, +y, +z,
    -x, -y, -z), read without building them. Serial: a few operations per caster, where a parallel kernel
    would cost more to start (and to load) than it saves."""
    count, candidates = own.shape[0], own.shape[1]
    far_planes = np.zeros((count, 4))
    near_planes = np.zeros((count, 4))
    clamped_count = near_count = 0
    normal = np.empty(3)
    for o in range(count):
        if not (alive[o] and reaching[o]):  # culled, or it meets no receiver box: no plane
            continue
        best, best_length = 0, np.inf
        best_far = best_near = 0.0
        clamped = False
        for k in range(candidates):
            far = max(farthest[o, k], own[o, k])
            far = far + 1e-9 * abs(far) + 1e-12 * (1 + abs(far))  # strictly beyond
            near = -np.inf
            if np.isfinite(nearest[o, k]):
                before = nearest[o, k] - (1e-9 * abs(nearest[o, k]) + 1e-12 * (1 + abs(nearest[o, k])))
                if before > own[o, k]:
                    near = before  # strictly before the receivers, and past the caster
            start = near if np.isfinite(near) else own[o, k]
            usable = steepest[o, k] > cos_limit and np.isfinite(far) and (k > 0 or wedge_usable[o])
            length = (far - start) * inverse_cosines[o, k]
            if usable and np.isfinite(length) and length < best_length:
                best, best_length, best_far, best_near, clamped = k, length, far, near, True
        if clamped:
            for axis in range(3):  # off its axis -x, -y, -z have -0.0, as ``-np.eye`` gives the reference
                normal[axis] = axes[o, axis] if best == 0 else (1.0 if best < 4 else -1.0) * (axis == (best - 1) % 3)
            for axis in range(3):
                far_planes[o, axis] = normal[axis]
            far_planes[o, 3] = best_far
            clamped_count += 1
            if np.isfinite(best_near):
                for axis in range(3):
                    near_planes[o, axis] = normal[axis]
                near_planes[o, 3] = best_near
                near_count += 1
    return far_planes, near_planes, clamped_count, near_count


@_inlined
def _cone_may_meet(spheres, radii, n, ax, ay, az, cos_half, sin_half, box_distance, px, py, pz, margin):
    """Whether a caster's cone from the point light at (px, py, pz) (axis (ax, ay, az), half-angle h given as
    its cosine and sine, beyond ``box_distance``) may meet sphere n (centre ``spheres[n]``, radius
    ``radii[n]``; indexed, not sliced: see ``_box_wedge_vertices``): not wholly in front of the caster, nor
    outside the cone — the angle to the axis above h + a, a the sphere's angular radius (sin a = radius /
    distance), compared as cosines with ``margin`` (a hair inclusive, so that the test never rejects a pair
    the reference's arccos form keeps): cos(h + a) = cos h cos a - sin h sin a, without an arcsin and a
    cosine per sphere (a third of ``tree_reach``'s time). A sphere around the light meets everything.
    The caster's numbers come as scalars, not as rows of arrays: see ``tree_reach``."""
    radius = radii[n]
    gx, gy, gz = spheres[n, 0] - px, spheres[n, 1] - py, spheres[n, 2] - pz
    distance = np.sqrt(gx * gx + gy * gy + gz * gz)
    if distance <= radius:
        return True
    if distance + radius < box_distance:
        return False
    sin_a = min(radius / distance, 1.0)
    if cos_half <= 0.0 and sin_a >= sin_half:
        return True  # h + a >= pi (a and pi - h both in [0, pi / 2], where the sine grows)
    cosine = (ax * gx + ay * gy + az * gz) / distance
    return not cosine < cos_half * np.sqrt(1.0 - sin_a * sin_a) - sin_half * sin_a - margin


@_inlined
def _prism_may_meet(i, spheres, radii, n, planes, away, nearest, margin):
    """Whether caster i's prism under a directional light (its wedge's four sides ``planes[i]``, unit
    normals; beyond ``nearest`` along ``away``) may meet sphere n (``spheres[n]``, ``radii[n]``): not beyond
    a side by more than ``margin``, nor wholly in front of the caster (reference:
    ``cull.prism_may_meet_reference``)."""
    radius = radii[n]
    sx, sy, sz = spheres[n, 0], spheres[n, 1], spheres[n, 2]
    for h in range(4):
        if planes[i, h, 0] * sx + planes[i, h, 1] * sy + planes[i, h, 2] * sz - planes[i, h, 3] > radius + margin:
            return False
    return not sx * away[0] + sy * away[1] + sz * away[2] + radius < nearest[i]


@_parallel(items=lambda *arguments: arguments[6].shape[0])  # the casters (``centres``)
def tree_reach(tree_centres, tree_radii, tree_child, tree_start, tree_stop, tree_order, centres, radii, light,
               away, boxes, axis, half_angle, planes, nearest, margin):
    """(O, O) bool: caster i's volume may meet object j's bounding sphere (``centres``, ``radii``) — the
    pair test of ``cull.rough_reach`` (its numpy form is the reference), asked of the sphere tree
    (``spatial.SphereTree``) caster by caster. A point light's casters are cones (``axis``, ``half_angle``,
    beyond the light's distance to their box — ``boxes`` —; one whose box holds the light, or whose cone
    is a half-space or wider, may meet anything), a directional light's prisms (the wedges' four sides
    ``planes``, beyond ``nearest`` along ``away``). A node whose sphere the caster misses (a cone tested with
    a wider margin; a node's sphere reaches past its objects' by the tree's slack) holds no object it meets;
    the leaves test each object as the all-pairs form does.

    Also (hits (O, ``_HITS``) int32, hit counts (O,)): each caster's objects met, in the order found, so that
    ``pairs_of`` need not scan the caster's row of the (O, O) matrix for its few pairs (on 2,000 objects
    that scan was a millisecond a light); a count of -1 where a row met more than ``_HITS``, or is True
    throughout (a caster whose box holds the light, or whose cone is a half-space): then scanned."""
    count = centres.shape[0]
    result = np.zeros((count, count), np.bool_)
    hits = np.empty((count, _HITS), np.int32)
    hit_counts = np.zeros(count, np.int64)
    point_light = light[3] != 0.0
    px, py, pz = light[0], light[1], light[2]
    for chunk in numba.prange(_CHUNKS):  # the stack allocated once a chunk, not once a caster
        stack = np.empty(128, np.int64)  # depth-first: at most one pending sibling per level
        for i in range(*_chunk(chunk, count)):
            distance_to_box = 0.0
            if point_light:
                inside, squares = True, 0.0  # np.linalg.norm's order: the reference's bits
                for k in range(3):
                    low, high = boxes[i, 0, k], boxes[i, 1, k]
                    inside = inside and low <= light[k] <= high
                    gap = max(max(low - light[k], light[k] - high), 0.0)
                    squares += gap * gap
                distance_to_box = np.sqrt(squares)
                if inside or half_angle[i] >= np.pi / 2:
                    for j in range(count):  # a loop: a slice of the shared matrix is an atomic reference count
                        result[i, j] = True
                    hit_counts[i] = -1
                    continue
            # The caster's numbers as scalars and its count of hits as a local, for the one-thread twin:
            # the walk stores to the stack, the matrix and the lists (see ``_ParallelKernel``).
            ax, ay, az = axis[i, 0], axis[i, 1], axis[i, 2]
            found = 0
            stack[0] = 0
            top = 1 if tree_child.shape[0] > 0 else 0
            cos_half, sin_half = np.cos(half_angle[i]), np.sin(half_angle[i])
            while top > 0:
                top -= 1
                n = stack[top]
                if point_light:
                    meets = _cone_may_meet(tree_centres, tree_radii, n, ax, ay, az, cos_half, sin_half,
                                           distance_to_box, px, py, pz, 1e-9)
                else:
                    meets = _prism_may_meet(i, tree_centres, tree_radii, n, planes, away, nearest, margin)
                if not meets:
                    continue
                pushed = _expand(stack, top, n, tree_child)
                if pushed >= 0:
                    top = pushed
                    continue
                for k in range(tree_start[n], tree_stop[n]):
                    j = tree_order[k]
                    if point_light:
                        met = _cone_may_meet(centres, radii, j, ax, ay, az, cos_half, sin_half, distance_to_box,
                                             px, py, pz, 1e-12)
                    else:
                        met = _prism_may_meet(i, centres, radii, j, planes, away, nearest, margin)
                    result[i, j] = met
                    if met and found >= 0:
                        if found < _HITS:
                            hits[i, found] = j
                            found += 1
                        else:
                            found = -1
            hit_counts[i] = found
    return result, hits, hit_counts


#: Objects per caster that ``tree_reach`` lists for ``pairs_of`` (more: the caster's row is scanned).
_HITS = 32


@_parallel(items=lambda matrix, *rest: matrix.shape[0])
def pairs_of(matrix, rows, columns, hits, hit_counts):
    """(pairs, runs): (P, 2) int64 the (i, j) where ``matrix[i, j]`` and ``rows[i]`` and ``columns[j]``, row
    by row — what ``np.argwhere(matrix & rows[:, None] & columns[None, :])`` gives, without the three (O, O)
    passes —, and (R + 1,) int64 where each row's run of pairs starts, then P (R: the rows with a pair).
    A row with a list of its True columns (``hits``, ``hit_counts`` ≥ 0: ``tree_reach``'s) is read from the
    list, sorted into column order; the others (-1) are scanned."""
    count = matrix.shape[0]
    per_row = np.zeros(count + 1, np.int64)
    for i in numba.prange(count):
        if rows[i]:
            total = 0
            if hit_counts[i] >= 0:
                _sort_hits(hits, i, hit_counts[i])
                for k in range(hit_counts[i]):
                    total += columns[hits[i, k]]
            else:
                for j in range(matrix.shape[1]):
                    total += matrix[i, j] & columns[j]  # branch-free: the compiler's vector loop
            per_row[i + 1] = total
    offsets = np.cumsum(per_row)
    pairs = np.empty((offsets[count], 2), np.int64)
    for i in numba.prange(count):
        if rows[i]:
            at = offsets[i]
            if hit_counts[i] >= 0:
                for k in range(hit_counts[i]):
                    if columns[hits[i, k]]:
                        pairs[at, 0], pairs[at, 1] = i, hits[i, k]
                        at += 1
            else:
                for j in range(matrix.shape[1]):
                    if matrix[i, j] and columns[j]:
                        pairs[at, 0], pairs[at, 1] = i, j
                        at += 1
    starts = 0
    for i in range(count):
        starts += per_row[i + 1] > 0
    runs = np.empty(starts + 1, np.int64)
    r = 0
    for i in range(count):
        if per_row[i + 1] > 0:
            runs[r] = offsets[i]
            r += 1
    runs[starts] = offsets[count]
    return pairs, runs


@_jit
def _sort_hits(hits, i, count):
    """Row i's first ``count`` hits into increasing order, in place (an insertion sort: a handful of them)."""
    for k in range(1, count):
        value = hits[i, k]
        m = k - 1
        while m >= 0 and hits[i, m] > value:
            hits[i, m + 1] = hits[i, m]
            m -= 1
        hits[i, m + 1] = value


@_parallel
def doubled_areas(vertices, faces):
    """(F,) |(b - a) × (c - a)|, as ``cast_weights`` takes it (``np.linalg.norm``'s order), without keeping
    the normals."""
    count = faces.shape[0]
    lengths = np.empty(count)
    for t in numba.prange(count):
        nx, ny, nz = _normal(vertices, faces, t)
        lengths[t] = np.sqrt(nx * nx + ny * ny + nz * nz)
    return lengths


@_inlined
def _edge_plane_value(p, q, opposite, light, x):
    """Value at x of the plane through the edge p-q and the light, oriented positive toward ``opposite``
    (0 where degenerate) — reference: ``cull.edge_plane_values``."""
    ux, uy, uz = q[0] - p[0], q[1] - p[1], q[2] - p[2]
    if light[3] == 0.0:
        vx, vy, vz = light[0], light[1], light[2]
    else:
        vx, vy, vz = light[0] - p[0], light[1] - p[1], light[2] - p[2]
    mx, my, mz = uy * vz - uz * vy, uz * vx - ux * vz, ux * vy - uy * vx
    side = mx * (opposite[0] - p[0]) + my * (opposite[1] - p[1]) + mz * (opposite[2] - p[2])
    value = mx * (x[0] - p[0]) + my * (x[1] - p[1]) + mz * (x[2] - p[2])
    return value if side > 0 else (-value if side < 0 else 0.0)


@_jit
def _point_crossings(x, o, light, vertices, faces, casting, flipped, face_order, chunk_starts, object_chunks,
                     chunk_boxes, alive, rough, boxes, row, first_only):
    """``crossings_by_object`` for one point x (the centre of o's box): the crossings per object added
    into ``row`` (O,); returns their total, or with ``first_only`` stops at the first and returns 1 (x is
    shaded), leaving ``row`` (then any array, even an empty one) untouched."""
    total = 0
    for j in range(alive.shape[0]):
        if not (alive[j] and rough[j, o] and j != o):
            continue
        if not _segment_meets_box(x, light, boxes, j):
            continue
        for k in range(object_chunks[j], object_chunks[j + 1]):
            if not _segment_meets_box(x, light, chunk_boxes, k):
                continue
            for r in range(chunk_starts[k], chunk_starts[k + 1]):
                f = face_order[r] if face_order.shape[0] else r  # empty: the identity
                if not casting[f]:
                    continue
                s = -1 if flipped[f] else 1
                a, b, d = vertices[faces[f, 0]], vertices[faces[f, 1]], vertices[faces[f, 2]]
                nx, ny, nz = _normal(vertices, faces, f)
                beyond = -s * (nx * (x[0] - a[0]) + ny * (x[1] - a[1]) + nz * (x[2] - a[2]))
                if not beyond > 0:
                    continue
                if (_edge_plane_value(a, b, d, light, x) > 0 and _edge_plane_value(b, d, a, light, x) > 0
                        and _edge_plane_value(d, a, b, light, x) > 0):
                    if first_only:
                        return 1
                    row[j] += 1
                    total += 1
    return total


@_parallel
def crossings_by_object(points, point_objects, light, vertices, faces, casting, flipped, face_order, chunk_starts,
                        object_chunks, chunk_boxes, alive, rough, boxes):
    """(P, O) int: for point p (the centre of object ``point_objects[p]``'s box), how many casting
    triangles of each live object j that may reach that box (``rough[j, o]``) its segment to the light
    crosses. ``casting`` and ``flipped`` (F,) bool are the volume's: a casting triangle is oriented toward the
    light (reversed where flipped); the others are never crossed. ``face_order`` lists the triangles object
    by object (empty: in their own order; those not casting are skipped), cut into runs: run k is
    ``face_order[chunk_starts[k]:chunk_starts[k + 1]]``, object j owns runs ``object_chunks[j]`` to
    ``object_chunks[j + 1]``, and ``chunk_boxes[k]`` (2, 3) is a padded box around run k's triangles.
    Crossed where the point is strictly beyond the triangle's plane and inside its light cone: the four
    plane tests of ``cull.crossings_by_object_reference``, the reference. An object's box, then a run's
    box, that the segment misses holds no crossed triangle, so its triangles are never looked at."""
    result = np.zeros((points.shape[0], alive.shape[0]), np.int64)
    for c in numba.prange(points.shape[0]):
        _point_crossings(points[c], point_objects[c], light, vertices, faces, casting, flipped, face_order,
                         chunk_starts, object_chunks, chunk_boxes, alive, rough, boxes, result[c], False)
    return result


@_jit
def _triangle_meets_box(p, q, r, centre, half):
    """Whether the triangle p, q, r overlaps the closed box (centre, half sizes): Akenine-Möller's 13-axis
    separating-axis test, as ``cull.triangles_meet_box`` (the reference) computes it (in scalars: no array
    is allocated per call)."""
    ax, ay, az = p[0] - centre[0], p[1] - centre[1], p[2] - centre[2]
    bx, by, bz = q[0] - centre[0], q[1] - centre[1], q[2] - centre[2]
    cx, cy, cz = r[0] - centre[0], r[1] - centre[1], r[2] - centre[2]
    hx, hy, hz = half[0], half[1], half[2]
    if (min(ax, bx, cx) > hx or max(ax, bx, cx) < -hx or min(ay, by, cy) > hy or max(ay, by, cy) < -hy
            or min(az, bz, cz) > hz or max(az, bz, cz) < -hz):
        return False
    e0x, e0y, e0z = bx - ax, by - ay, bz - az
    e1x, e1y, e1z = cx - bx, cy - by, cz - bz
    e2x, e2y, e2z = ax - cx, ay - cy, az - cz
    nx = e0y * e1z - e0z * e1y
    ny = e0z * e1x - e0x * e1z
    nz = e0x * e1y - e0y * e1x
    if abs(nx * ax + ny * ay + nz * az) > abs(nx) * hx + abs(ny) * hy + abs(nz) * hz:
        return False
    for e in range(3):
        if e == 0:
            ex, ey, ez = e0x, e0y, e0z
        elif e == 1:
            ex, ey, ez = e1x, e1y, e1z
        else:
            ex, ey, ez = e2x, e2y, e2z
        for axis in range(3):
            # the axis e × basis[axis]
            if axis == 0:
                ux, uy, uz = 0.0, ez, -ey
            elif axis == 1:
                ux, uy, uz = -ez, 0.0, ex
            else:
                ux, uy, uz = ey, -ex, 0.0
            p0 = ax * ux + ay * uy + az * uz
            p1 = bx * ux + by * uy + bz * uz
            p2 = cx * ux + cy * uy + cz * uz
            radius = abs(ux) * hx + abs(uy) * hy + abs(uz) * hz
            if min(p0, p1, p2) > radius or max(p0, p1, p2) < -radius:
                return False
    return True


@_jit
def _lit_by_others(crossings, o, alive, rough):
    """Whether the centre of candidate o's box, with ``crossings`` (O,) per object, is crossed by none of
    the live casters other than o that may reach the box: then it is lit, and o is not in their shadow."""
    total = 0
    for j in range(alive.shape[0]):
        if alive[j] and rough[j, o] and j != o:
            total += crossings[j]
    return total <= 0


@_inlined
def _apart(low, high, box):
    """Whether the box ``low``–``high`` and ``box`` (2, 3) are disjoint along one of the axes."""
    return (low[0] > box[1, 0] or high[0] < box[0, 0] or low[1] > box[1, 1] or high[1] < box[0, 1]
            or low[2] > box[1, 2] or high[2] < box[0, 2])


@_jit
def _surface_meets(o, box, alive, rough, triangles, low, high, unbounded, by_object, offsets):
    """Whether a truncated surface triangle of a live caster other than o that may reach o's ``box`` meets
    it (or cannot be bounded)."""
    centre, half = (box[0] + box[1]) / 2, (box[1] - box[0]) / 2
    for j in range(alive.shape[0]):
        if alive[j] and rough[j, o] and j != o:
            for r in range(offsets[j], offsets[j + 1]):
                t = by_object[r]
                if not _apart(low[t], high[t], box) and (
                        unbounded[t] or _triangle_meets_box(triangles[t, 0], triangles[t, 1], triangles[t, 2],
                                                            centre, half)):
                    return True
    return False


@_jit
def occlusion_verdicts(order, crossed, alive, rough, boxes, triangles, low, high, unbounded, by_object, offsets):
    """The exact stage of ``cull.occlusion_cull`` for candidates ``order`` (farthest first), with their
    centres' crossings per object ``crossed`` (C, O): a candidate is culled where its centre is crossed by
    the live casters that may reach its box and no triangle of their truncated volume surface meets the
    box. Returns the updated ``alive``. Reference: the numpy loop of ``occlusion_cull(reference=True)``."""
    alive = alive.copy()
    for c in range(order.shape[0]):
        o = order[c]
        if not _lit_by_others(crossed[c], o, alive, rough) and not _surface_meets(
                o, boxes[o], alive, rough, triangles, low, high, unbounded, by_object, offsets):
            alive[o] = False
    return alive


@_jit
def _cap_meets(o, box, alive, rough, vertices, faces, casting, face_order, chunk_starts, object_chunks, chunk_boxes):
    """Whether a casting triangle of a live caster other than o that may reach o's ``box``
    meets it, decided as the reference decides a surface triangle: its bounds against the box exactly, then
    the separating-axis test (which on its own, in rounded arithmetic, can call a corner one ulp outside
    the box inside). The runs of ``crossings_by_object`` whose boxes miss the box are skipped whole."""
    centre, half = (box[0] + box[1]) / 2, (box[1] - box[0]) / 2
    for j in range(alive.shape[0]):
        if alive[j] and rough[j, o] and j != o:
            for k in range(object_chunks[j], object_chunks[j + 1]):
                if not _apart(chunk_boxes[k, 0], chunk_boxes[k, 1], box):
                    for r in range(chunk_starts[k], chunk_starts[k + 1]):
                        f = face_order[r] if face_order.shape[0] else r
                        if not casting[f]:
                            continue
                        p, q, t = vertices[faces[f, 0]], vertices[faces[f, 1]], vertices[faces[f, 2]]
                        if not _triangle_apart(p, q, t, box) and _triangle_meets_box(p, q, t, centre, half):
                            return True
    return False


@_inlined
def _triangle_apart(p, q, t, box):
    """``_apart`` of the triangle p, q, t's bounds and ``box``, in scalars (no array per triangle)."""
    for axis in range(3):
        if (min(p[axis], q[axis], t[axis]) > box[1, axis] or max(p[axis], q[axis], t[axis]) < box[0, axis]):
            return True
    return False


@_parallel(items=lambda order, *rest: order.shape[0])
def decided_by_caps(order, centres, light, alive, rough, boxes, vertices, faces, casting, flipped, face_order,
                    chunk_starts, object_chunks, chunk_boxes):
    """The first, cheap half of ``occlusion_verdicts``: how many of the candidates ``order``, from the first,
    keep their volume because their box meets a casting triangle of the others (part of the others' volume
    surface: its light cap) or their box's centre (``centres``) is lit by the others — decided without the
    truncated sides, and since none of them is culled, ``alive`` stays as it is for the candidates after
    them. The caps are tested first (only the runs near the box), the centre's segment only then, and only
    up to its first crossing. The casting triangles come in the runs of ``crossings_by_object``.

    The candidates are independent until the first undecided one, so they are decided over the threads in
    blocks that double in size (16, 32, ...): a block's launch is paid a few times, not per candidate, and
    the work done past the first undecided candidate is at most about the work before it."""
    count = order.shape[0]
    decided = np.empty(count, np.bool_)
    no_row = np.zeros(0, np.int64)  # the crossings are not counted: only whether there is one
    start, block = 0, 16
    while start < count:
        stop = min(start + block, count)
        for c in numba.prange(start, stop):
            o = order[c]
            decided[c] = _cap_meets(o, boxes[o], alive, rough, vertices, faces, casting, face_order, chunk_starts,
                                    object_chunks, chunk_boxes) or _point_crossings(
                centres[c], o, light, vertices, faces, casting, flipped, face_order, chunk_starts, object_chunks,
                chunk_boxes, alive, rough, boxes, no_row, True) == 0  # the box's centre is lit by the others
        for c in range(start, stop):
            if not decided[c]:
                return c
        start, block = stop, 2 * block
    return count


@_parallel
def truncated_surface(vertices, side_edges, cap_faces, object_of_vertex, light, reach_distance):
    """``cull.truncated_surface`` (the reference) after its selection of objects: (T, 3, 3) triangles —
    two per side edge (a, far a, b) and (b, far a, far b), all first halves before all second halves, then
    the caps —, their objects, their "cannot be bounded" flags, and their lowest and highest coordinates."""
    sides, caps = side_edges.shape[0], cap_faces.shape[0]
    count = 2 * sides + caps
    triangles = np.empty((count, 3, 3))
    objects = np.empty(count, np.int64)
    unbounded = np.zeros(count, np.bool_)
    directional = light[3] == 0.0
    u = np.zeros(3)
    if directional:
        length = np.sqrt(light[0] * light[0] + light[1] * light[1] + light[2] * light[2])
        for k in range(3):
            u[k] = -light[k] / length
    for s in numba.prange(sides):
        a, b = vertices[side_edges[s, 0]], vertices[side_edges[s, 1]]
        first, second = triangles[s], triangles[sides + s]
        if directional:
            move_a = max(reach_distance - (a[0] * u[0] + a[1] * u[1] + a[2] * u[2]), 0.0)
            move_b = max(reach_distance - (b[0] * u[0] + b[1] * u[1] + b[2] * u[2]), 0.0)
            for k in range(3):
                first[1, k] = second[1, k] = a[k] + move_a * u[k]
                second[2, k] = b[k] + move_b * u[k]
        else:
            ex, ey, ez = b[0] - a[0], b[1] - a[1], b[2] - a[2]
            along = (light[0] - a[0]) * ex + (light[1] - a[1]) * ey + (light[2] - a[2]) * ez
            t = min(max(along / max(ex * ex + ey * ey + ez * ez, 1e-300), 0.0), 1.0)
            hx = a[0] + t * ex - light[0]
            hy = a[1] + t * ey - light[1]
            hz = a[2] + t * ez - light[2]
            height = np.sqrt(hx * hx + hy * hy + hz * hz)
            flat = height <= 1e-12 * reach_distance
            unbounded[s] = unbounded[sides + s] = flat
            scale = max(reach_distance / (1.0 if flat else height), 1.0)
            for k in range(3):
                first[1, k] = second[1, k] = light[k] + scale * (a[k] - light[k])
                second[2, k] = light[k] + scale * (b[k] - light[k])
        for k in range(3):
            first[0, k], first[2, k], second[0, k] = a[k], b[k], b[k]
        objects[s] = objects[sides + s] = object_of_vertex[side_edges[s, 0]]
    for c in numba.prange(caps):
        for i in range(3):
            for k in range(3):
                triangles[2 * sides + c, i, k] = vertices[cap_faces[c, i], k]
        objects[2 * sides + c] = object_of_vertex[cap_faces[c, 0]]
    low = np.empty((count, 3))
    high = np.empty((count, 3))
    for t in numba.prange(count):
        for k in range(3):
            low[t, k] = min(triangles[t, 0, k], triangles[t, 1, k], triangles[t, 2, k])
            high[t, k] = max(triangles[t, 0, k], triangles[t, 1, k], triangles[t, 2, k])
    return triangles, objects, unbounded, low, high


@_parallel
def run_boxes(vertices, faces, order, starts, pad):
    """``cull.run_boxes_reference`` (the reference): for each run ``order[starts[k]:starts[k + 1]]`` the
    box of its triangles' corners, padded by ``pad`` (an empty ``order``: the identity)."""
    runs = starts.shape[0] - 1
    boxes = np.empty((runs, 2, 3))
    for k in numba.prange(runs):
        for axis in range(3):
            boxes[k, 0, axis] = np.inf
            boxes[k, 1, axis] = -np.inf
        for r in range(starts[k], starts[k + 1]):
            for i in range(3):
                v = faces[order[r] if order.shape[0] else r, i]
                for axis in range(3):
                    boxes[k, 0, axis] = min(boxes[k, 0, axis], vertices[v, axis])
                    boxes[k, 1, axis] = max(boxes[k, 1, axis], vertices[v, axis])
        for axis in range(3):
            boxes[k, 0, axis] -= pad
            boxes[k, 1, axis] += pad
    return boxes
