"""One light's shadow volume: side quads where c_e ≠ 0, light caps and dark caps, in indexed form.

The in-memory form is the compact one the bake file stores: oriented silhouette edges with their
multiplicities, and the casting triangles oriented toward the light (the caps). Vertex indices refer to an
*extended* buffer of 2N vertices shared by all lights: index i < N is scene vertex i at w = 1, index N + i is
the same vertex at w = 0, pushed to infinity away from the light by the renderer's vertex shader
(``v.xyz * L.w - L.xyz``). Explicit triangles are built only on request (``indices``, ``expand()``).

Winding: every emitted triangle's ``(b - a) × (c - a)`` points out of the shadowed region. For an oriented
edge a → b of a light-facing triangle, the side quad is (a, a∞, b) + (b, a∞, b∞); a directional light sends
every vertex to the one point at infinity, so its side is the single triangle (a, ∞, b) and its dark caps
have no area and are not emitted.

Clamped volumes (``vertex_clamp``): a vertex whose object is clamped is not pushed to infinity but to the
point where its extrusion ray meets the object's clamp plane ``n · x = c`` — a finite point (w = 1). The
volume is then the infinite one cut by that half-space: still closed, with the same topology, and with
finite dark caps (also for directional lights, whose clamped sides are then true quads). A near plane
(``vertex_near``) likewise moves the near copies (indices < N) to where the rays meet it: the volume then
starts there, and its light caps are the casting triangles projected onto it.
"""

from dataclasses import dataclass, field, fields, replace
from functools import cached_property
from typing import NamedTuple

import numpy as np

from . import compiled
from .columns import any3
from .lights import Light, as_vector, extrude
from .reach import Reach

SIDE, LIGHT_CAP, DARK_CAP = 0, 1, 2
ROLE_NAMES = {SIDE: "side", LIGHT_CAP: "light cap", DARK_CAP: "dark cap"}


class Group(NamedTuple):
    """A contiguous range of ``Volume.indices`` rows (triangles) sharing a role and a multiplicity."""

    role: int
    multiplicity: int
    start: int
    count: int


@dataclass(frozen=True, eq=False)
class Volume:
    """One light's volume. ``casting``/``flipped`` say which scene triangles cast and which of those are used
    with reversed winding: the caps in implicit form (2 bits a triangle), also kept for z-pass-only bakes
    (``has_caps`` False) so that they can still be verified against ground truth. Frozen: a changed volume
    is a new one (``dataclasses.replace``, or ``evolved`` for new planes or statistics); what is derived from it
    (per-vertex planes, groups) is cached."""

    light: Light
    vertices: np.ndarray  # (N, 3) the scene's welded vertices, shared with the Bake
    faces: np.ndarray  # (F, 3) the scene's triangles, shared with the Bake
    side_edges: np.ndarray  # (S, 2) int64 oriented edges, sorted by multiplicity
    side_multiplicity: np.ndarray  # (S,) int64 >= 1
    casting: np.ndarray  # (F,) bool: the triangle's own volume is part of this light's volume
    flipped: np.ndarray  # (F,) bool: a casting triangle used with reversed winding (it faces away)
    has_caps: bool = True
    stats: dict = field(default_factory=dict)
    clamp_planes: np.ndarray | None = None  # (O, 4) far plane (n, c) per object, n = 0 where unclamped
    near_planes: np.ndarray | None = None  # (O, 4) near plane per object: the volume starts there
    reach: Reach | None = None  # per caster, the object boxes its volume may meet (``reach.Reach``)
    vertex_objects: np.ndarray | None = None  # (N,) object of each vertex; required with planes
    face_objects: np.ndarray | None = None  # (F,) object of each triangle (else read off its first vertex)
    side_ids: np.ndarray | None = None  # (S,) each side's scene edge, as the silhouette found it; None: unknown

    def __post_init__(self):
        object.__setattr__(self, "light", Light.parse(self.light))  # a 4-vector or string becomes a Light
        if self.side_ids is not None and len(self.side_ids) != len(self.side_edges):
            raise ValueError(f"{len(self.side_ids)} side ids for {len(self.side_edges)} sides")

    def evolved(self, **changes) -> "Volume":
        """A copy with new ``stats``, planes or ``reach``, which need no checking: ``dataclasses.replace``
        runs ``__init__`` and ``__post_init__`` again (5.4 µs against 2.1 µs; a culled or clamped bake does
        this twice a light). Of what is cached from this volume only what those fields cannot change is
        carried over (``_CARRIED``: the count of casting triangles, 4 µs on icosphere(6))."""
        if not changes.keys() <= _UNCHECKED_FIELDS:
            raise TypeError(f"evolved() takes only {sorted(_UNCHECKED_FIELDS)}, not {sorted(changes)}")
        copy = object.__new__(Volume)
        copy.__dict__.update({name: value for name, value in self.__dict__.items() if name in _CARRIED}, **changes)
        return copy

    def to_trimesh(self, distance: float | None = None):
        """The volume as a ``trimesh.Trimesh`` of finite triangles, for inspection: corners at infinity
        placed ``distance`` away (default: 10 scene diagonals), multiplicity and role per triangle in
        ``face_attributes`` (``export.volume_mesh``)."""
        from .export import volume_mesh  # noqa: PLC0415  (export imports this module)

        return volume_mesh(self, distance)

    def restricted(self, keep_vertices: np.ndarray) -> "Volume":
        """The volume of the objects whose vertices are kept (objects never share vertices, so each
        object's part is closed on its own): for skipping the volumes of receivers out of view."""
        sides = keep_vertices[self.side_edges[:, 0]]
        casting = self.casting & keep_vertices[self.faces[:, 0]]
        ids = None if self.side_ids is None else self.side_ids[sides]
        return replace(self, side_edges=self.side_edges[sides], side_multiplicity=self.side_multiplicity[sides],
                       side_ids=ids, casting=casting, flipped=self.flipped & casting)

    @cached_property
    def vertex_clamp(self) -> np.ndarray | None:
        """(N, 4) the far plane of each vertex's object (what the vertex shader reads per vertex)."""
        return None if self.clamp_planes is None else self.clamp_planes[self.vertex_objects]

    @cached_property
    def vertex_near(self) -> np.ndarray | None:
        """(N, 4) the near plane of each vertex's object."""
        return None if self.near_planes is None else self.near_planes[self.vertex_objects]

    @cached_property
    def clamped_objects(self) -> np.ndarray | None:
        """(O,) bool: the object's volume ends at a far plane; None where no object's does."""
        if self.clamp_planes is None:
            return None
        clamped = plane_is_set(self.clamp_planes)
        return clamped if clamped.any() else None

    @cached_property
    def clamped_vertices(self) -> np.ndarray:
        """(N,) bool: the vertex's far copy is finite (its object is clamped)."""
        if self.clamp_planes is None:
            return np.zeros(len(self.vertices), bool)
        return plane_is_set(self.clamp_planes)[self.vertex_objects]

    @property
    def triangle_count(self) -> int:
        """Rows of ``indices`` (each drawn with its group's multiplicity)."""
        per_side, dark, light = self._rows
        sides = per_side * len(self.side_edges) if isinstance(per_side, int) else int(per_side.sum())
        return sides + dark + light

    @property
    def cap_triangle_counts(self) -> tuple[int, int]:
        """(light cap, dark cap) triangles emitted."""
        _, dark, light = self._rows
        return light, dark

    @property
    def cap_faces(self) -> np.ndarray:
        """(C, 3) casting triangles wound toward the light."""
        faces = self.faces[self.casting]
        return np.where(self.flipped[self.casting][:, None], faces[:, [0, 2, 1]], faces)

    def with_caps(self) -> "Volume":
        """The same volume with its caps emitted (for verifying a z-pass-only bake); itself if it has them."""
        return self if self.has_caps else replace(self, has_caps=True)

    @property
    def directional(self) -> bool:
        return self.light.directional

    @cached_property
    def casting_count(self) -> int:
        """How many triangles cast (the light caps, where the volume has them): read by the row counts and
        the statistics, and carried by ``evolved``."""
        return int(np.count_nonzero(self.casting))

    @cached_property
    def _rows(self) -> tuple:
        """(rows per side — an int for every side alike, else (S,) —, dark cap rows, light cap rows): the
        rules of ``_layout``. A directional light's unclamped quad is one triangle and its unclamped dark cap
        is not emitted; its volume has every object clamped (the usual case), none, or some, and only the
        last looks objects up (with np.take: 2.6x the speed of indexing)."""
        caps = self.casting_count if self.has_caps else 0
        if not self.directional:
            return 2, caps, caps
        clamped = self.clamped_objects
        if clamped is not None and clamped.all():
            return 2, caps, caps
        if clamped is None:
            return 1, 0, caps
        rows = 1 + np.take(clamped, self.vertex_objects[self.side_edges[:, 0]])
        objects = self.vertex_objects[self.faces[:, 0]] if self.face_objects is None else self.face_objects
        dark = int(np.count_nonzero(self.casting & np.take(clamped, objects))) if caps else 0
        return rows, dark, caps

    @cached_property
    def groups(self) -> list[Group]:
        """Contiguous ranges of ``indices``: sides by multiplicity, then dark caps, then light caps — the
        rules of ``_layout`` (``_rows``), counted without building the indices (what the file records)."""
        per_side, dark, caps = self._rows
        values, counts = multiplicity_runs(self.side_multiplicity)
        if isinstance(per_side, int):
            counts = per_side * counts
        elif len(counts):
            counts = np.add.reduceat(per_side, np.cumsum(counts) - counts)
        groups, start = [], 0
        for value, count in zip(values.tolist(), list(counts)):
            groups.append(Group(SIDE, value, start, int(count)))
            start += int(count)
        if dark:
            groups.append(Group(DARK_CAP, 1, start, dark))
            start += dark
        if self.has_caps:
            groups.append(Group(LIGHT_CAP, 1, start, caps))
        return groups

    @cached_property
    def _layout(self) -> np.ndarray:
        n = len(self.vertices)
        a, b = self.side_edges[:, 0], self.side_edges[:, 1]
        clamped = self.clamped_vertices
        first = np.stack([a, a + n, b], axis=1)
        second = np.stack([b, a + n, b + n], axis=1)
        # Both triangles of each quad, except that a directional light's unclamped far edge is one point.
        quads = np.stack([first, second], axis=1).reshape(-1, 3)
        keep = np.ones((len(a), 2), bool)
        if self.directional:
            keep[:, 1] = clamped[a]
        blocks = [quads[keep.reshape(-1)]]
        if self.has_caps:
            caps = self.cap_faces
            dark = caps if not self.directional else caps[clamped[caps[:, 0]]]
            if len(dark):
                blocks.append(dark[:, [0, 2, 1]] + n)
            blocks.append(caps)
        return np.concatenate(blocks).astype(np.uint32)

    @property
    def indices(self) -> np.ndarray:
        """(K, 3) uint32 into the extended 2N buffer: sides by multiplicity, then dark caps, then light caps
        (the ranges of ``groups``)."""
        return self._layout

    def extended_vertices(self) -> np.ndarray:
        """(2N, 4) homogeneous positions of the extended buffer, as the vertex shader computes them."""
        return extended_vertices(self.vertices, self.light, self.vertex_clamp, self.vertex_near)

    def per_triangle(self):
        """(indices, multiplicity, role) with one row per emitted triangle."""
        indices, groups = self._layout, self.groups
        multiplicity = np.concatenate([np.full(g.count, g.multiplicity, np.int64) for g in groups] or [[]])
        role = np.concatenate([np.full(g.count, g.role, np.uint8) for g in groups] or [[]])
        return indices, multiplicity.astype(np.int64), role.astype(np.uint8)

    def expand(self):
        """(triangles (T,3,4) float64 homogeneous, multiplicity (T,) int, role (T,) uint8)."""
        indices, multiplicity, role = self.per_triangle()
        return self.extended_vertices()[indices.astype(np.int64)], multiplicity, role


#: The fields ``Volume.evolved`` may change.
_UNCHECKED_FIELDS = frozenset({"stats", "clamp_planes", "near_planes", "reach"})
#: What ``Volume.evolved`` copies: every field, and the cached values none of those fields changes.
_CARRIED = frozenset(f.name for f in fields(Volume)) | {"casting_count"}


def multiplicity_runs(multiplicity: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """(values, counts) of the runs of sorted multiplicities (a volume's sides come sorted by multiplicity):
    what ``np.unique(..., return_counts=True)`` gives, in one pass instead of a sort."""
    if not len(multiplicity):
        return multiplicity[:0], np.zeros(0, np.int64)
    ends = np.flatnonzero(multiplicity[1:] != multiplicity[:-1])  # the last index of each run but the last
    starts = np.empty(len(ends) + 1, np.int64)
    starts[0], starts[1:] = 0, ends + 1
    counts = np.empty(len(starts), np.int64)  # filled in place: np.r_ and np.diff cost twice the time here
    counts[:-1], counts[-1] = starts[1:] - starts[:-1], len(multiplicity) - starts[-1]
    return multiplicity[starts], counts


def plane_is_set(planes: np.ndarray) -> np.ndarray:
    """(K,) bool for (K, 4) planes (n, c): the convention throughout is n = 0 for "no plane" (a NaN
    component counts as set, as it does for ``!= 0``)."""
    return any3(planes[:, :3] != 0)


def extended_vertices(vertices: np.ndarray, light, vertex_clamp: np.ndarray | None = None,
                      vertex_near: np.ndarray | None = None) -> np.ndarray:
    """(2N, 4): the near copies — the scene vertices at w = 1, or where ``vertex_near`` gives a plane the
    point where their extrusion ray meets it —, then the far copies: pushed to infinity (w = 0), or where
    ``vertex_clamp`` gives a plane, the finite point where the extrusion ray meets it (w = 1)."""
    light = as_vector(light)
    direction = extrude(vertices, light)
    near = np.concatenate([vertices, np.ones((len(vertices), 1))], axis=1)
    far = np.concatenate([direction, np.zeros((len(vertices), 1))], axis=1)
    for copies, planes in ((near, vertex_near), (far, vertex_clamp)):
        if planes is None:
            continue
        moved = plane_is_set(planes)
        normal, offset = planes[moved, :3], planes[moved, 3]
        origin = np.broadcast_to(light[:3], (int(moved.sum()), 3)) if light[3] else vertices[moved]
        d = direction[moved]
        t = (offset - np.einsum("ij,ij->i", normal, origin)) / np.einsum("ij,ij->i", normal, d)
        copies[moved] = np.concatenate([origin + t[:, None] * d, np.ones((len(d), 1))], axis=1)
    return np.concatenate([near, far])


def silhouette(edges: np.ndarray, counters: np.ndarray, reference: bool = False):
    """Side edges from c_e: (oriented edges (S, 2), multiplicities |c_e| (S,), edge ids (S,)).

    Only edges with c_e ≠ 0 are kept; each is oriented the way its light caps traverse it on balance (the
    stored pair where c_e > 0, reversed where c_e < 0), and they are sorted by multiplicity, stably, so that
    equal multiplicities stay in edge order and form one contiguous group per value. Compiled
    (``kernels.silhouette_sides``) unless ``reference``: ``silhouette_reference`` is the definition.
    """
    if reference:
        return silhouette_reference(edges, counters)
    return compiled.kernels().silhouette_sides(edges, counters)


def silhouette_reference(edges: np.ndarray, counters: np.ndarray):
    """The numpy definition of ``silhouette``."""
    kept = np.flatnonzero(counters != 0)
    c = counters[kept].astype(np.int64)
    chosen = edges[kept].astype(np.int64)
    oriented = np.where((c > 0)[:, None], chosen, chosen[:, ::-1])
    multiplicity = np.abs(c)
    if len(multiplicity) and multiplicity.max() > 1:
        order = np.argsort(multiplicity, kind="stable")
        oriented, multiplicity, kept = oriented[order], multiplicity[order], kept[order]
    return oriented, multiplicity, kept
